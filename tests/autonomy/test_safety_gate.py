"""Safety gate: four strict conditions, a 0.3 s dwell before descent, immediate withdrawal, vertical supervision."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skydock.autonomy.safety_gate import CONDITION_NAMES, SafetyGate, gate_conditions, vertical_floor
from skydock.config import GateConfig

DT = 0.05
ALL_TRUE = (True, True, True, True)

# Paper, "Safety gate control" (written here independently of the config)
R_GATE, TAU_MAX, TILT_MAX_DEG, VZ_MAX, VXY_MAX, DWELL = 0.20, 0.60, 8.0, 0.35, 0.30, 0.3


def supervise_vertical(
    cmd: np.ndarray, gap: np.ndarray, auth: np.ndarray, cfg: GateConfig, hold_height_m: np.ndarray | None = None
) -> np.ndarray:
    """The gate's supervision (SafetyGate.supervise) of a child that moves exactly at the allowed minimum
    vertical speed, so the governor adds nothing: the command limit alone."""
    gate = SafetyGate(cmd.shape[0], cfg, DT)
    gate.authorized[:] = auth
    gate.hold_height_m[:] = cfg.gate_height_m + cfg.hold_margin_m if hold_height_m is None else hold_height_m
    meas = vertical_floor(gap, gate.authorized, cfg, gate.hold_height_m)
    return gate.supervise(cmd, gap, meas)


def reference_authorized(all_ok: list[bool], dwell_s: float, dt_s: float) -> list[bool]:
    """Authorised at sample k iff all conditions have held at every sample of [t_k - dwell, t_k]."""
    out, start = [], None
    for k, ok in enumerate(all_ok):
        if not ok:
            start = None
            out.append(False)
            continue
        if start is None:
            start = k
        out.append((k - start) * dt_s >= dwell_s - 1e-9)
    return out


def run_gate(table: np.ndarray, cfg: GateConfig, dt_s: float) -> np.ndarray:
    """Feed a (T, N, 4) condition table to a fresh gate; returns the (T, N) authorisation history."""
    gate = SafetyGate(table.shape[1], cfg, dt_s)
    gate.reset(np.arange(table.shape[1]))
    return np.array([gate.update(table[t]).authorized for t in range(table.shape[0])])


failing_row = st.tuples(st.booleans(), st.booleans(), st.booleans(), st.booleans()).filter(lambda r: not all(r))


@st.composite
def condition_sequence(draw: st.DrawFn, max_len: int = 60) -> list[tuple[bool, bool, bool, bool]]:
    """Runs of all-true rows (0-12 long) separated by rows where at least one condition fails."""
    seq: list[tuple[bool, bool, bool, bool]] = []
    while len(seq) < max_len:
        seq += [ALL_TRUE] * draw(st.integers(0, 12))
        if draw(st.booleans()):
            seq.append(draw(failing_row))
        if draw(st.integers(0, 4)) == 0:
            break
    return seq[:max_len] or [ALL_TRUE]


@st.composite
def condition_table(draw: st.DrawFn) -> np.ndarray:
    """A (T, N, 4) table: N independent rows of random condition sequences, padded with failures."""
    n = draw(st.integers(1, 4))
    seqs = [draw(condition_sequence()) for _ in range(n)]
    t = max(len(s) for s in seqs)
    seqs = [s + [(False, True, True, True)] * (t - len(s)) for s in seqs]
    return np.array(seqs, dtype=bool).transpose(1, 0, 2)


# ----------------------------------------------------------------------------- dwell semantics


def test_defaults_are_paper_thresholds() -> None:
    """GateConfig defaults: r_gate 0.20 m, tau_max 0.60 s, tilt 8 deg, |v_z| 0.35, v_xy 0.30 m/s, dwell 0.3 s."""
    cfg = GateConfig()
    assert (cfg.r_gate_m, cfg.tau_max_s, cfg.tilt_max_deg) == (R_GATE, TAU_MAX, TILT_MAX_DEG)
    assert (cfg.vz_max_m_s, cfg.vxy_max_m_s, cfg.dwell_s) == (VZ_MAX, VXY_MAX, DWELL)
    assert CONDITION_NAMES == ("lateral", "fresh", "tilt", "speed")


def test_paper_dwell_needs_seven_consecutive_samples_at_20hz() -> None:
    """0.3 s at 20 Hz: samples 1-6 of an all-true run are not authorised, the 7th is (6 periods = 0.3 s)."""
    gate = SafetyGate(1, GateConfig(), DT)
    assert gate.required_steps == 6  # samples after the first one
    auth, dwell = [], []
    for _ in range(10):
        st_ = gate.update(np.ones((1, 4), dtype=bool))
        auth.append(bool(st_.authorized[0]))
        dwell.append(int(st_.dwell_steps[0]))
    assert auth == [False] * 6 + [True] * 4
    assert dwell == list(range(1, 11))


def test_one_failure_restarts_the_full_dwell() -> None:
    """A single failing sample withdraws authorisation that very step and the dwell starts again from zero."""
    gate = SafetyGate(1, GateConfig(), DT)
    ok, bad = np.ones((1, 4), dtype=bool), np.array([[True, True, False, True]])
    seq = [ok] * 8 + [bad] + [ok] * 8
    auth = [bool(gate.update(c).authorized[0]) for c in seq]
    assert auth == [False] * 6 + [True] * 2 + [False] + [False] * 6 + [True] * 2


@settings(max_examples=200, deadline=None)
@given(table=condition_table())
def test_gate_matches_dwell_reference_on_random_sequences(table: np.ndarray) -> None:
    """On random condition tables the gate authorises exactly when all four held for >= 0.3 s (7 samples)."""
    auth = run_gate(table, GateConfig(), DT)
    all_ok = table.all(axis=2)
    for row in range(table.shape[1]):
        assert auth[:, row].tolist() == reference_authorized(all_ok[:, row].tolist(), DWELL, DT)


@settings(max_examples=200, deadline=None)
@given(table=condition_table())
def test_never_authorised_while_a_condition_fails(table: np.ndarray) -> None:
    """Authorisation implies all four conditions true now and at the 6 samples before (same-step withdrawal)."""
    auth = run_gate(table, GateConfig(), DT)
    all_ok = table.all(axis=2)
    assert not np.any(auth & ~all_ok)
    t_idx, r_idx = np.nonzero(auth)
    for t, r in zip(t_idx, r_idx):
        assert t >= 6
        assert all_ok[t - 6 : t + 1, r].all()


@settings(max_examples=200, deadline=None)
@given(
    table=condition_table(),
    dwell_cs=st.integers(0, 100),
    dt_s=st.sampled_from([0.01, 0.02, 0.025, 0.04, 0.05, 0.1, 0.2]),
)
def test_dwell_semantics_for_other_dwells_and_rates(table: np.ndarray, dwell_cs: int, dt_s: float) -> None:
    """For any dwell (multiples of 10 ms) and control period, authorisation = all held for >= dwell_s."""
    dwell = dwell_cs / 100
    cfg = dataclasses.replace(GateConfig(), dwell_s=dwell)
    auth = run_gate(table, cfg, dt_s)
    all_ok = table.all(axis=2)
    for row in range(table.shape[1]):
        assert auth[:, row].tolist() == reference_authorized(all_ok[:, row].tolist(), dwell, dt_s)


def test_zero_dwell_authorises_on_the_first_good_sample() -> None:
    """dwell_s = 0: authorised exactly on the samples where all conditions hold."""
    cfg = dataclasses.replace(GateConfig(), dwell_s=0.0)
    table = np.array([[ALL_TRUE], [(True, False, True, True)], [ALL_TRUE]], dtype=bool)
    assert run_gate(table, cfg, DT)[:, 0].tolist() == [True, False, True]


def test_reset_restarts_dwell_and_withdraws() -> None:
    """reset(idx) withdraws authorisation and restarts the dwell of those rows only."""
    gate = SafetyGate(3, GateConfig(), DT)
    ok = np.ones((3, 4), dtype=bool)
    for _ in range(7):
        status = gate.update(ok)
    assert status.authorized.all()
    gate.reset(np.array([1]))
    assert gate.authorized.tolist() == [True, False, True]
    status = gate.update(ok)
    assert status.authorized.tolist() == [True, False, True]
    assert status.dwell_steps.tolist() == [8, 1, 8]


def test_status_reports_conditions_and_all_ok() -> None:
    """GateStatus carries the table, its row-wise AND, and copies of the gate state."""
    gate = SafetyGate(2, GateConfig(), DT)
    table = np.array([ALL_TRUE, (True, True, True, False)])
    status = gate.update(table)
    np.testing.assert_array_equal(status.conditions, table)
    assert status.all_ok.tolist() == [True, False]
    status.authorized[:] = True  # a copy: mutating it does not open the gate
    assert not gate.authorized.any()


# ----------------------------------------------------------------------------- thresholds


def inputs(n: int = 1, **kw: float) -> dict[str, np.ndarray]:
    """gate_conditions inputs that pass every condition, with ``kw`` replacing some of them."""
    base = dict(r=0.0, tau=0.0, roll=0.0, pitch=0.0, vz=0.0, vxy=0.0)
    base.update(kw)
    return dict(
        r_xy_m=np.full(n, base["r"]),
        tau_v_s=np.full(n, base["tau"]),
        carrier_tilt_rad=np.tile([base["roll"], base["pitch"]], (n, 1)),
        v_rel_z_m_s=np.full(n, base["vz"]),
        v_rel_xy_m_s=np.full(n, base["vxy"]),
    )


TILT = math.radians(TILT_MAX_DEG)
BOUNDARIES = [
    ("r", R_GATE, 0),
    ("tau", TAU_MAX, 1),
    ("roll", TILT, 2),
    ("roll", -TILT, 2),
    ("pitch", TILT, 2),
    ("pitch", -TILT, 2),
    ("vz", VZ_MAX, 3),
    ("vz", -VZ_MAX, 3),
    ("vxy", VXY_MAX, 3),
]


@pytest.mark.parametrize(("name", "limit", "col"), BOUNDARIES)
def test_thresholds_are_strict(name: str, limit: float, col: int) -> None:
    """At exactly the paper threshold the condition fails; one ulp inside it holds; beyond it fails."""
    inside = float(np.nextafter(limit, 0.0))
    beyond = limit * 1.01
    for value, expected in ((limit, False), (inside, True), (beyond, False)):
        c = gate_conditions(**inputs(**{name: value}), cfg=GateConfig())[0]
        assert c[col] is np.bool_(expected), (name, value)
        others = np.delete(c, col)
        assert others.all()


def test_nan_inputs_fail_their_condition() -> None:
    """A NaN estimate never passes a condition (fail-safe)."""
    for name, col in (("r", 0), ("tau", 1), ("roll", 2), ("pitch", 2), ("vz", 3), ("vxy", 3)):
        c = gate_conditions(**inputs(**{name: math.nan}), cfg=GateConfig())[0]
        assert not c[col], name


THRESHOLDS = (R_GATE, TAU_MAX, TILT, TILT, VZ_MAX, VXY_MAX)  # r, tau, roll, pitch, v_z, v_xy


@st.composite
def physical_inputs(draw: st.DrawFn) -> tuple[np.ndarray, ...]:
    """(T, N) gate inputs: mostly inside the envelope, with hypothesis-chosen excursions at or near a threshold."""
    t, n = draw(st.integers(1, 50)), draw(st.integers(1, 3))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    frac = rng.uniform(0.0, 0.999, size=(6, t, n))
    sign = np.where(rng.random((6, t, n)) < 0.5, -1.0, 1.0)
    sign[[0, 1, 5]] = 1.0  # r, tau and v_xy are non-negative
    q = frac * sign * np.array(THRESHOLDS)[:, None, None]
    for _ in range(draw(st.integers(0, 6))):
        which = draw(st.integers(0, 5))
        k, row = draw(st.integers(0, t - 1)), draw(st.integers(0, n - 1))
        limit = THRESHOLDS[which]
        value = draw(
            st.sampled_from([limit, float(np.nextafter(limit, 0.0)), float(np.nextafter(limit, 1.0))])
            | st.floats(0.9 * limit, 1.1 * limit)
        )
        q[which, k, row] = value if which in (0, 1, 5) or draw(st.booleans()) else -value
    return q[0], q[1], np.stack([q[2], q[3]], axis=-1), q[4], q[5]


@settings(max_examples=200, deadline=None)
@given(data=physical_inputs())
def test_never_authorised_unless_paper_inequalities_held_for_dwell(data: tuple[np.ndarray, ...]) -> None:
    """From raw inputs: authorised only if r<0.20, tau<0.60, |roll|,|pitch|<8 deg, |vz|<0.35, vxy<0.30 held 7 samples."""
    r, tau, tilt, vz, vxy = data
    cfg = GateConfig()
    gate = SafetyGate(r.shape[1], cfg, DT)
    ok_hist, auth_hist = [], []
    for t in range(r.shape[0]):
        cond = gate_conditions(r[t], tau[t], tilt[t], vz[t], vxy[t], cfg)
        ok = (r[t] < 0.20) & (tau[t] < 0.60) & np.all(np.abs(tilt[t]) < TILT, axis=1)
        ok &= (np.abs(vz[t]) < 0.35) & (vxy[t] < 0.30)
        np.testing.assert_array_equal(cond.all(axis=1), ok)
        ok_hist.append(ok)
        auth_hist.append(gate.update(cond).authorized)
    ok_a, auth_a = np.array(ok_hist), np.array(auth_hist)
    assert not np.any(auth_a & ~ok_a)
    for row in range(r.shape[1]):
        assert auth_a[:, row].tolist() == reference_authorized(ok_a[:, row].tolist(), DWELL, DT)


# ----------------------------------------------------------------------------- vertical supervision


@settings(max_examples=200, deadline=None)
@given(cmd=st.floats(-3, 3), gap=st.floats(-0.5, 6.0), authorized=st.booleans())
def test_supervise_vertical_pointwise(cmd: float, gap: float, authorized: bool) -> None:
    """Authorised: descent limited to 0.20 m/s, everything else untouched. Not: never more descent than
    commanded, no descent below the hold height (gate height + hold margin) but a climb back to it, and above
    it no command that would cross it within one control period."""
    cfg = GateConfig()
    out = float(supervise_vertical(np.array([cmd]), np.array([gap]), np.array([authorized]), cfg)[0])
    if authorized:
        assert out == (cmd if cmd >= -0.20 else -0.20)
        return
    assert out >= cmd
    hold = cfg.gate_height_m + cfg.hold_margin_m  # a closed gate holds the child this high
    if cmd >= 0.0 and gap >= hold:
        assert out == cmd  # climbing above the hold height is never changed
    gain = cfg.approach_gain_1_s if gap >= hold else cfg.hold_gain_1_s  # stiffer when restoring from below
    assert out == max(cmd, gain * (hold - gap))
    if gap <= hold:
        assert out >= 0.0  # no descent; below the hold height it climbs back (active hold)
    else:
        assert gap + out * DT >= hold - 1e-12


@settings(max_examples=200, deadline=None)
@given(
    gap0=st.floats(0.0, 4.0),
    cmds=st.lists(st.floats(-3.0, 1.0), min_size=1, max_size=120),
)
def test_unauthorised_child_never_descends_below_gate_height(gap0: float, cmds: list[float]) -> None:
    """Closed loop with a perfectly tracked command: while not authorised the gap never falls below
    the gate height (or below its start, if it started below the gate height)."""
    cfg = GateConfig()
    floor = min(gap0, cfg.gate_height_m)
    gap = gap0
    for c in cmds:
        v = supervise_vertical(np.array([c]), np.array([gap]), np.array([False]), cfg)[0]
        gap = gap + float(v) * DT
        assert gap >= floor - 1e-9


def test_supervise_vertical_batched_and_uses_config() -> None:
    """Rows are supervised independently; the gate height and approach gain come from GateConfig."""
    cfg = dataclasses.replace(GateConfig(), gate_height_m=1.0, approach_gain_1_s=2.0, hold_margin_m=0.0)
    cmd = np.array([-1.0, -1.0, -1.0, -1.0, 0.4])
    gap = np.array([0.5, 1.0, 1.2, 3.0, 0.2])
    auth = np.array([False, False, False, False, False])
    np.testing.assert_allclose(supervise_vertical(cmd, gap, auth, cfg), [1.0, 0.0, -0.4, -1.0, 1.6], atol=1e-15)
    # authorised: only the descent speed is limited (descent_speed_max_m_s)
    np.testing.assert_allclose(supervise_vertical(cmd, gap, ~auth, cfg), [-0.2, -0.2, -0.2, -0.2, 0.4])
    fast = dataclasses.replace(cfg, descent_speed_max_m_s=5.0)
    np.testing.assert_array_equal(supervise_vertical(cmd, gap, ~auth, fast), cmd)
    # the hold margin raises the height a closed gate settles at
    cfg_m = dataclasses.replace(cfg, hold_margin_m=0.1)
    np.testing.assert_allclose(supervise_vertical(cmd, gap, auth, cfg_m), [1.2, 0.2, -0.2, -1.0, 1.8], atol=1e-15)
    # a per-row hold height (where authorisation was withdrawn) replaces the default
    held = supervise_vertical(cmd, gap, auth, cfg, hold_height_m=np.array([0.5, 0.9, 1.0, 1.0, 0.2]))
    np.testing.assert_allclose(held, [0.0, -0.2, -0.4, -1.0, 0.4], atol=1e-15)


def test_gate_hold_height_follows_withdrawals() -> None:
    """A closed gate holds the gap of a withdrawal below the gate height, else gate height + margin."""
    cfg = GateConfig()
    gate = SafetyGate(2, cfg, DT)
    top = cfg.gate_height_m + cfg.hold_margin_m
    gate.reset(np.arange(2), np.array([0.3, 2.0]))
    np.testing.assert_allclose(gate.hold_height_m, [0.3, top])
    ok = np.ones((2, 4), dtype=bool)
    for _ in range(gate.required_steps + 1):
        gate.update(ok, np.array([0.3, 0.2]))
    assert gate.authorized.all()
    np.testing.assert_allclose(gate.hold_height_m, [top, top])
    bad = ok.copy()
    bad[:, 1] = False  # the marker goes stale: immediate pause
    gate.update(bad, np.array([0.25, cfg.gate_height_m + 0.01]))  # paused below / just above the gate height
    np.testing.assert_allclose(gate.hold_height_m, [0.25, top])  # the second climbs back to the hold height
    gate.update(bad, np.array([0.1, 0.7]))  # pushed down while closed: the hold height stays
    np.testing.assert_allclose(gate.hold_height_m, [0.25, top])


# ----------------------------------------------------------------------------- contact conditions and governor


def test_contact_conditions_tighten_below_the_contact_height() -> None:
    """Below contact_height_m the lateral condition needs r_hat + tau_V v_xy < 0.14 m and v_xy < 0.25 m/s."""
    cfg = GateConfig()
    assert (cfg.contact_height_m, cfg.contact_radius_m, cfg.contact_vxy_max_m_s) == (0.12, 0.14, 0.25)
    tilt = np.zeros((6, 2))
    r = np.array([0.15, 0.15, 0.13, 0.13, 0.10, 0.10])
    tau = np.array([0.2, 0.2, 0.2, 0.2, 0.5, 0.5])
    vxy = np.array([0.05, 0.05, 0.05, 0.05, 0.26, 0.05])
    gap = np.array([0.30, 0.10, 0.10, 0.10, 0.10, 0.10])
    vz = np.zeros(6)
    c = gate_conditions(r, tau, tilt, vz, vxy, cfg, gap)
    # row 0 above the contact height: the paper's r_gate = 0.20 m; row 1: 0.15 m fails the contact radius
    assert c[0, 0] and not c[1, 0]
    # row 2: 0.13 + 0.2 * 0.05 = 0.14 is not below 0.14; row 3 identical without tau*v margin
    assert not c[2, 0]
    no_margin = dataclasses.replace(cfg, contact_motion_margin=0.0)
    assert gate_conditions(r, tau, tilt, vz, vxy, no_margin, gap)[3, 0]
    # row 4: 0.26 m/s fails the contact speed (0.25) though it passes the paper's 0.30; row 5 passes both
    assert not c[4, 3] and c[5, 3] and c[5, 0]
    # without the gap argument the paper's four conditions alone are evaluated
    np.testing.assert_array_equal(gate_conditions(r, tau, tilt, vz, vxy, cfg)[:, 0], r < 0.20)


def test_pause_below_the_contact_height_climbs_back_to_it() -> None:
    """Authorisation withdrawn at gap 0.05 m: the hold height becomes the contact height, not the gap."""
    cfg = GateConfig()
    gate = SafetyGate(3, cfg, DT)
    gate.reset(np.arange(3), np.array([0.3, 0.3, 0.3]))
    ok = np.ones((3, 4), dtype=bool)
    for _ in range(gate.required_steps + 1):
        gate.update(ok, np.full(3, 0.3))
    assert gate.authorized.all()
    gate.update(np.zeros((3, 4), dtype=bool), np.array([0.05, 0.30, 0.55]))
    np.testing.assert_allclose(gate.hold_height_m, [0.12, 0.30, cfg.gate_height_m + cfg.hold_margin_m])
    # the hold law then climbs: at 0.05 m with a hold at 0.12 m the floor is +2/s * 0.07 m
    v = gate.supervise(np.full(3, -1.0), np.array([0.05, 0.30, 0.55]), np.zeros(3))
    assert v[0] == pytest.approx(2.0 * 0.07 + 1.0 * 0.14 + 4.0 * 0.14 * DT)


def _first_order_touchdown(
    gate: SafetyGate, cmds: list[float], tau: float, f_n: float, gap0: float, v0: float, noise: list[float]
) -> float | None:
    """Vertical child motion (first-order velocity response, force ``f_n`` + wake) under the gate; touchdown speed."""
    m, wake = 1.9, 2.0
    gap, v = gap0, v0
    for k in range(400):
        cmd = cmds[k % len(cmds)]
        meas = v + noise[k % len(noise)]
        ref = float(gate.supervise(np.array([cmd]), np.array([gap]), np.array([meas]))[0])
        f = f_n - wake * math.exp(-max(gap, 0.0) / 0.6)  # the carrier wake pulls down, strongest at the deck
        a = math.exp(-DT / tau)
        v_ss = ref + tau * f / m
        gap += v_ss * DT + (v - v_ss) * tau * (1.0 - a)
        v = v_ss + (v - v_ss) * a
        if gap <= 0.0:
            return v
    return None


@settings(max_examples=150, deadline=None)
@given(
    cmds=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=40),
    tau=st.floats(0.16, 0.32),
    gust_n=st.floats(-1.5, 1.5),
    gap0=st.floats(0.45, 0.8),
    v0=st.floats(-0.34, 0.1),
    noise=st.lists(st.floats(-0.06, 0.06), min_size=1, max_size=20),
)
def test_governor_bounds_the_touchdown_speed_under_maximum_wake(
    cmds: list[float], tau: float, gust_n: float, gap0: float, v0: float, noise: list[float]
) -> None:
    """Authorised throughout from around the gate height (where descent is authorised) with |v_z| below the
    gate's 0.35 m/s, any command sequence, the strongest wake (k_dw = 2 N at the deck), a steady vertical gust
    of up to 2 sigma (1.5 N) either way, the slowest or fastest velocity response and bounded
    velocity-measurement noise: every touchdown is slower than the capture envelope's 0.35 m/s."""
    gate = SafetyGate(1, GateConfig(), DT)
    gate.authorized[:] = True
    v_td = _first_order_touchdown(gate, cmds, tau, gust_n, gap0, v0, noise)
    if max(cmds) <= -0.2:  # the policy always asks for at least the limit: the gate must let it land
        assert v_td is not None
    if v_td is not None:
        assert abs(v_td) < 0.35


def test_governor_is_needed_without_it_the_wake_makes_a_hard_touchdown() -> None:
    """The same worst case without the governor's feedback (kp = ki = 0) touches down faster than 0.35 m/s."""
    cfg = dataclasses.replace(GateConfig(), speed_governor_kp=0.0, speed_governor_ki_1_s=0.0)
    gate = SafetyGate(1, cfg, DT)
    gate.authorized[:] = True
    v_td = _first_order_touchdown(gate, [-1.0], 0.32, -1.5, 0.5, -0.2, [0.0])
    assert v_td is not None and abs(v_td) > 0.35


def test_governor_integral_unwinds_when_the_child_is_slower_than_allowed() -> None:
    """The integral term only corrects sinking: measured speeds above the floor bleed it back to zero."""
    gate = SafetyGate(1, GateConfig(), DT)
    gate.authorized[:] = True
    for _ in range(20):  # sinking at 0.5 m/s: the integral builds
        gate.supervise(np.array([-1.0]), np.array([0.3]), np.array([-0.5]))
    assert gate.governor_m_s[0] > 0.5
    for _ in range(60):  # now hovering (0 m/s > -0.2 m/s floor): it unwinds to 0
        out = gate.supervise(np.array([-1.0]), np.array([0.3]), np.array([0.0]))
    assert gate.governor_m_s[0] == 0.0
    assert out[0] == pytest.approx(-0.2)
    gate.reset(np.array([0]))
    assert gate.governor_m_s[0] == 0.0


def test_final_approach_waives_freshness_only_below_its_height() -> None:
    cfg = dataclasses.replace(GateConfig(), final_approach_height_m=0.30)
    stale = np.array([2.0, 2.0, 2.0])  # s: far past tau_max
    gap = np.array([0.29, 0.30, 0.50])  # m: just below, at and above the final-approach height
    out = gate_conditions(np.zeros(3), stale, np.zeros((3, 2)), np.zeros(3), np.zeros(3), cfg, gap_hat_m=gap)
    assert out[:, 1].tolist() == [True, False, False]
    # off (the paper's gate, the default): stale is stale at any height
    off = gate_conditions(np.zeros(3), stale, np.zeros((3, 2)), np.zeros(3), np.zeros(3), GateConfig(), gap_hat_m=gap)
    assert not off[:, 1].any()
    assert GateConfig().final_approach_height_m == 0.0
