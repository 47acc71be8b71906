"""Telemetry link: period, latency, newest-packet receiver, packet age, loss, scripted outages, reset, seeding."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skydock.sensors.telemetry import TelemetryLink, steps_for

DT = 0.05


def make_link(
    n: int = 3,
    rate_hz: float = 10.0,
    latency_s: float = 0.1,
    loss_prob: float = 0.0,
    seed: int = 0,
    dim: int = 2,
) -> TelemetryLink:
    return TelemetryLink(n, dim, rate_hz, latency_s, loss_prob, DT, np.random.default_rng(seed))


def stamp(link: TelemetryLink) -> np.ndarray:
    """Payload that identifies its send step: column 0 the step index, column 1 the row index."""
    k = link.step_count
    return np.column_stack([np.full(link.n, float(k)), np.arange(link.n, dtype=float)])


def run(link: TelemetryLink, steps: int, blocked=None) -> tuple[np.ndarray, np.ndarray]:
    """Step ``steps`` times with stamped payloads; (steps, N) received send step and (steps, N) age (s)."""
    rx, age = [], []
    for _ in range(steps):
        link.step(stamp(link), None if blocked is None else blocked(link.step_count))
        rx.append(link.payload[:, 0].copy())
        age.append(link.age_s())
    return np.array(rx), np.array(age)


@pytest.mark.parametrize(
    ("rate_hz", "latency_s", "period", "latency"),
    [(10.0, 0.1, 2, 2), (10.0, 0.0, 2, 0), (20.0, 0.05, 1, 1), (5.0, 0.15, 4, 3), (10.0, 0.35, 2, 7)],
)
def test_period_latency_and_newest_packet(rate_hz: float, latency_s: float, period: int, latency: int) -> None:
    link = make_link(rate_hz=rate_hz, latency_s=latency_s)
    assert (link.period_steps, link.latency_steps) == (period, latency)
    rx, age = run(link, 40)
    for k in range(40):
        # the newest packet sent on a send step at least `latency` steps ago
        sent = [s for s in range(0, k + 1) if s % period == 0 and s + latency <= k]
        if not sent:
            assert np.all(age[k] > 1e6), k  # nothing received yet: huge age
            continue
        s = max(sent)
        np.testing.assert_array_equal(rx[k], s, err_msg=f"step {k}")
        np.testing.assert_allclose(age[k], (k - s) * DT, atol=1e-12, err_msg=f"step {k}")
    np.testing.assert_array_equal(link.payload[:, 1], np.arange(3))  # each row gets its own row


def test_delivery_exactly_latency_steps_after_sending() -> None:
    link = make_link(rate_hz=5.0, latency_s=0.15)  # send every 4 steps, deliver 3 later
    rx, _ = run(link, 30)
    arrivals = [k for k in range(1, 30) if rx[k, 0] != rx[k - 1, 0]]
    assert arrivals == [s + 3 for s in range(0, 30, 4) if s + 3 < 30 and s > 0]
    _, age = run(make_link(rate_hz=5.0, latency_s=0.15), 4)
    assert np.all(age[:3] > 1e6)  # nothing before the first packet's latency has passed
    np.testing.assert_allclose(age[3], 0.15)


def test_age_right_after_delivery_is_the_latency() -> None:
    link = make_link(latency_s=0.1)
    _, age = run(link, 6)
    # packets sent at 0, 2, 4 arrive at 2, 4, 6: just after arrival the age is the latency, one step later +dt
    np.testing.assert_allclose(age[2], 0.1)
    np.testing.assert_allclose(age[3], 0.15)
    np.testing.assert_allclose(age[4], 0.1)


def test_payload_is_copied_at_sending() -> None:
    link = make_link(n=1, latency_s=0.1)
    buf = np.array([[1.0, 2.0]])
    link.step(buf)
    buf[:] = -5.0  # the sender's buffer changes while the packet is in flight
    link.step(buf)
    link.step(buf)
    np.testing.assert_array_equal(link.payload, [[1.0, 2.0]])


def test_loss_probability_statistics() -> None:
    p, n, steps = 0.3, 2000, 40
    link = make_link(n=n, rate_hz=20.0, latency_s=0.0, loss_prob=p, seed=7)  # send and deliver every step
    _, age = run(link, steps)
    received = np.isclose(age, 0.0)  # (steps, N): this step's packet arrived
    lost = 1.0 - received.mean()
    se = math.sqrt(p * (1.0 - p) / (n * steps))
    assert abs(lost - p) < 5 * se, (lost, se)
    # rows lose independently: the loss indicators of two rows are uncorrelated
    r = np.corrcoef(received[:, : n // 2].ravel(), received[:, n // 2 :].ravel())[0, 1]
    assert abs(r) < 5 / math.sqrt(n // 2 * steps)
    # and over time: a loss says nothing about the next packet
    r_t = np.corrcoef(received[:-1].ravel(), received[1:].ravel())[0, 1]
    assert abs(r_t) < 5 / math.sqrt((steps - 1) * n)


def test_zero_and_full_loss() -> None:
    _, age = run(make_link(loss_prob=0.0, latency_s=0.0), 20)
    assert np.all(age[::2] == 0.0)  # every send step delivers
    _, age = run(make_link(loss_prob=1.0), 20)
    assert np.all(age > 1e6)


def test_blocked_rows_lose_their_packets_others_do_not() -> None:
    outage = range(10, 30)

    def blocked(k: int) -> np.ndarray:
        return np.array([False, k in outage, False])

    rx, age = run(make_link(latency_s=0.1), 50, blocked)
    ref_rx, ref_age = run(make_link(latency_s=0.1), 50)
    # rows 0 and 2 are untouched by row 1's outage
    np.testing.assert_array_equal(rx[:, [0, 2]], ref_rx[:, [0, 2]])
    np.testing.assert_array_equal(age[:, [0, 2]], ref_age[:, [0, 2]])
    # row 1: the last packet before the outage (sent at 8, arrived at 10) is kept until the first after it
    assert rx[9, 1] == 6.0 and np.all(rx[10:32, 1] == 8.0)
    assert rx[32, 1] == 30.0  # sent at 30, delivered at 32
    np.testing.assert_allclose(age[31, 1], (31 - 8) * DT)
    assert np.all(rx[:10, 1] == ref_rx[:10, 1])


def test_blocked_with_loss_uses_the_same_random_stream() -> None:
    """An outage in one row does not shift the loss draws of the others (common random numbers)."""
    rx, _ = run(make_link(n=4, loss_prob=0.4, seed=3), 60, lambda k: np.array([False, 20 <= k < 40, False, False]))
    ref, _ = run(make_link(n=4, loss_prob=0.4, seed=3), 60)
    np.testing.assert_array_equal(rx[:, [0, 2, 3]], ref[:, [0, 2, 3]])


def test_up_turns_false_after_timeout_and_true_when_packets_resume() -> None:
    timeout = 0.5  # 10 steps
    outage = range(10, 40)
    link = make_link(n=2, latency_s=0.1)
    up = []
    for _ in range(60):
        k = link.step_count
        link.step(stamp(link), np.array([k in outage, False]))
        up.append(link.up(timeout))
    up = np.array(up)
    assert np.all(up[:, 1][2:])  # the unblocked row stays up once its first packet arrived
    assert not up[0, 0] and not up[1, 0]  # nothing received yet
    # row 0: last packet before the outage sent at 8 -> up while k - 8 <= 10, i.e. through step 18
    assert np.all(up[2:19, 0])
    assert not np.any(up[19:42, 0])
    assert up[42, 0]  # sent at 40, delivered at 42
    assert np.all(up[42:, 0])


def test_up_timeout_boundary_is_inclusive() -> None:
    link = make_link(n=1, rate_hz=0.5, latency_s=0.0)  # one packet per 40 steps
    ages, ups = [], []
    for _ in range(40):
        link.step(stamp(link))
        ages.append(float(link.age_s()[0]))
        ups.append(bool(link.up(0.15)[0]))
    assert ups[:4] == [True, True, True, True]  # ages 0, 0.05, 0.10, 0.15 (float: 3 * 0.05 != 0.15)
    assert not any(ups[4:])


def test_reset_with_payload() -> None:
    link = make_link(n=3, latency_s=0.1)
    run(link, 5)  # packets sent at 0, 2, 4; the one sent at 4 is still in flight
    link.reset(np.array([0]), np.array([[99.0, 99.0]]))
    np.testing.assert_array_equal(link.payload[0], [99.0, 99.0])
    np.testing.assert_array_equal(link.payload[1:, 0], [2.0, 2.0])  # other rows keep theirs
    link.step(stamp(link))  # step 5: no delivery
    assert link.age_s()[0] == 0.0 and link.up(0.0)[0]
    np.testing.assert_allclose(link.age_s()[1:], 3 * DT)
    link.step(stamp(link))  # step 6: the packet sent at 4 (before the reset) arrives
    assert link.payload[0, 0] == 99.0, "a packet sent before the reset replaced the reset payload"
    np.testing.assert_allclose(link.age_s()[0], DT)
    assert np.all(link.payload[1:, 0] == 4.0)
    run(link, 2)  # step 8: the packet sent at 6 arrives in every row
    assert np.all(link.payload[:, 0] == 6.0)


def test_reset_without_payload() -> None:
    link = make_link(n=3, latency_s=0.1)
    run(link, 5)
    link.reset(np.array([1, 2]))
    assert np.all(link.age_s()[1:] > 1e6) and not np.any(link.up(30.0)[1:])
    assert link.up(1.0)[0]
    link.step(stamp(link))
    link.step(stamp(link))  # step 6: the packet sent before the reset is not delivered to the reset rows
    assert link.payload[0, 0] == 4.0
    assert not np.any(link.up(30.0)[1:])
    run(link, 2)  # the first packet sent after the reset (at 6) arrives at 8
    assert np.all(link.payload[:, 0] == 6.0)
    np.testing.assert_allclose(link.age_s(), 2 * DT)


def test_rows_are_independent() -> None:
    """A scripted outage or a reset of one row leaves the others exactly as without it."""
    a, b = make_link(n=3, loss_prob=0.2, seed=11), make_link(n=3, loss_prob=0.2, seed=11)
    for k in range(60):
        a.step(stamp(a), np.array([False, 15 <= k < 35, False]))
        b.step(stamp(b))
        if k == 40:
            a.reset(np.array([1]))
        np.testing.assert_array_equal(a.payload[[0, 2]], b.payload[[0, 2]])
        np.testing.assert_array_equal(a.age_s()[[0, 2]], b.age_s()[[0, 2]])
    # and each row receives its own data
    np.testing.assert_array_equal(a.payload[:, 1], np.arange(3))


def test_same_seed_identical_different_seed_differs() -> None:
    def history(seed: int) -> tuple[np.ndarray, np.ndarray]:
        return run(make_link(n=8, loss_prob=0.3, seed=seed), 100)

    rx1, age1 = history(5)
    rx2, age2 = history(5)
    np.testing.assert_array_equal(rx1, rx2)
    np.testing.assert_array_equal(age1, age2)
    rx3, _ = history(6)
    assert not np.array_equal(rx1, rx3)


def test_quantisation_and_steps_for() -> None:
    link = TelemetryLink(1, 3, 1000.0, 0.01, 0.0, DT, np.random.default_rng(0))
    assert link.period_steps == 1  # faster than the control rate: every step
    assert link.latency_steps == 0
    assert steps_for(0.5, DT) == 10
    assert steps_for(0.51, DT) == 11
    assert steps_for(0.0, DT) == 0
    assert steps_for(-1.0, DT) == 0
