"""Dual docking verification: q_C and q_M condition by condition, the dwell, interruptions, a property test."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skydock.autonomy.docking import DockingVerifier, carrier_confirmation, child_confirmation
from skydock.mission.config import DockingConfig

CFG = DockingConfig()
DT = 0.05
SEATED = 0.12  # seated range reading (m), both sides
DECK = np.array([3.0, -2.0, 10.0])  # deck centre, ENU


# ---------------------------------------------------------------------------------------------- q_C


def child_inputs(n: int) -> dict[str, np.ndarray]:
    """Nominal seated child readings for ``n`` rows: every condition comfortably true."""
    return {
        "range_m": np.full(n, SEATED + 0.01),
        "range_ok": np.ones(n, bool),
        "e_hat_xy_m": np.tile([0.05, -0.04], (n, 1)),
        "v_rel_z_m_s": np.full(n, 0.02),
    }


def q_child(inp: dict[str, np.ndarray], cfg: DockingConfig = CFG) -> np.ndarray:
    return child_confirmation(inp["range_m"], inp["range_ok"], inp["e_hat_xy_m"], inp["v_rel_z_m_s"], SEATED, cfg)


CHILD_CASES = {
    "nominal": lambda d: None,
    "range high": lambda d: d["range_m"].__setitem__(0, SEATED + 1.1 * CFG.range_tolerance_m),
    "range low": lambda d: d["range_m"].__setitem__(0, SEATED - 1.1 * CFG.range_tolerance_m),
    "range invalid": lambda d: d["range_ok"].__setitem__(0, False),
    "range NaN": lambda d: d["range_m"].__setitem__(0, np.nan),
    "planar x": lambda d: d["e_hat_xy_m"].__setitem__((0, 0), 1.05 * CFG.planar_max_m),
    "planar diagonal": lambda d: d["e_hat_xy_m"].__setitem__(0, [0.75 * CFG.planar_max_m, -0.75 * CFG.planar_max_m]),
    "estimate missing": lambda d: d["e_hat_xy_m"].__setitem__(0, [np.inf, np.inf]),
    "vz up": lambda d: d["v_rel_z_m_s"].__setitem__(0, 1.1 * CFG.vz_max_m_s),
    "vz down": lambda d: d["v_rel_z_m_s"].__setitem__(0, -1.1 * CFG.vz_max_m_s),
}


@pytest.mark.parametrize("case", list(CHILD_CASES))
def test_child_confirmation_each_condition(case: str) -> None:
    inp = child_inputs(3)
    CHILD_CASES[case](inp)  # perturbs row 0 only
    q = q_child(inp)
    assert q.dtype == bool and q.shape == (3,)
    assert q[0] == (case == "nominal")
    assert q[1] and q[2]  # the other rows are untouched


def test_child_confirmation_inside_tolerances() -> None:
    inp = child_inputs(4)
    inp["range_m"][:] = SEATED + np.array([0.9, -0.9, 0.0, 0.0]) * CFG.range_tolerance_m
    inp["e_hat_xy_m"][2] = [0.0, 0.95 * CFG.planar_max_m]
    inp["v_rel_z_m_s"][3] = -0.9 * CFG.vz_max_m_s
    assert np.all(q_child(inp))


def test_child_confirmation_follows_config() -> None:
    inp = child_inputs(1)
    inp["e_hat_xy_m"][0] = [0.25, 0.0]
    assert q_child(inp)[0]
    assert not q_child(inp, dataclasses.replace(CFG, planar_max_m=0.2))[0]


# ---------------------------------------------------------------------------------------------- q_M


def carrier_inputs(n: int) -> dict[str, np.ndarray]:
    """Nominal carrier-side readings: the shared child state fresh, over the deck, at the seated height."""
    return {
        "range_m": np.full(n, SEATED - 0.01),
        "range_ok": np.ones(n, bool),
        "p_child_shared_W": np.tile(DECK + np.array([0.05, 0.05, 0.02]), (n, 1)),
        "v_child_shared_W": np.tile([1.0, 0.5, -0.3], (n, 1)),  # moving with the deck
        "shared_age_s": np.full(n, 0.15),
        "p_deck_W": np.tile(DECK, (n, 1)),
        "v_deck_W": np.tile([1.0, 0.5, -0.28], (n, 1)),
    }


def q_carrier(inp: dict[str, np.ndarray], cfg: DockingConfig = CFG) -> np.ndarray:
    return carrier_confirmation(**inp, seated_range_m=SEATED, cfg=cfg)


def _set(key: str, index, value):
    return lambda d: d[key].__setitem__(index, value)


CARRIER_CASES = {
    "nominal": lambda d: None,
    "range high": _set("range_m", 0, SEATED + 1.1 * CFG.range_tolerance_m),
    "range low": _set("range_m", 0, SEATED - 1.1 * CFG.range_tolerance_m),
    "range invalid": _set("range_ok", 0, False),
    "range NaN": _set("range_m", 0, np.nan),
    "shared state stale": _set("shared_age_s", 0, 1.1 * CFG.shared_max_age_s),
    "shared state never received": _set("shared_age_s", 0, 1e9),
    "shared off deck x": _set("p_child_shared_W", (0, 0), DECK[0] + 1.05 * CFG.shared_planar_max_m),
    "shared off deck y": _set("p_child_shared_W", (0, 1), DECK[1] - 1.05 * CFG.shared_planar_max_m),
    "shared too high": _set("p_child_shared_W", (0, 2), DECK[2] + 1.1 * CFG.shared_height_tolerance_m),
    "shared too low": _set("p_child_shared_W", (0, 2), DECK[2] - 1.1 * CFG.shared_height_tolerance_m),
    "shared vz": _set("v_child_shared_W", (0, 2), -0.28 + 1.1 * CFG.vz_max_m_s),
}


@pytest.mark.parametrize("case", list(CARRIER_CASES))
def test_carrier_confirmation_each_condition(case: str) -> None:
    inp = carrier_inputs(3)
    CARRIER_CASES[case](inp)
    q = q_carrier(inp)
    assert q.dtype == bool and q.shape == (3,)
    assert q[0] == (case == "nominal")
    assert q[1] and q[2]


def test_carrier_confirmation_inside_tolerances_and_independent_of_child_estimate() -> None:
    inp = carrier_inputs(4)
    inp["range_m"][:] = SEATED + np.array([0.9, -0.9, 0.0, 0.0]) * CFG.range_tolerance_m
    inp["shared_age_s"][1] = 0.9 * CFG.shared_max_age_s
    inp["p_child_shared_W"][2] = DECK + np.array(
        [0.0, -0.95 * CFG.shared_planar_max_m, 0.9 * CFG.shared_height_tolerance_m]
    )
    inp["p_child_shared_W"][3, 2] = DECK[2] - 0.9 * CFG.shared_height_tolerance_m
    assert np.all(q_carrier(inp))


def test_shared_planar_uses_the_horizontal_distance() -> None:
    inp = carrier_inputs(2)
    r = CFG.shared_planar_max_m
    inp["p_child_shared_W"][0, :2] = DECK[:2] + 0.75 * r  # each axis inside, the distance (1.06 r) outside
    inp["p_child_shared_W"][1, :2] = DECK[:2] + 0.65 * r  # 0.92 r
    np.testing.assert_array_equal(q_carrier(inp), [False, True])


# ---------------------------------------------------------------------------------------------- dwell


def feed(v: DockingVerifier, qc, qm, active=None) -> tuple[np.ndarray, np.ndarray]:
    """Run a verifier over sequences (T, N); returns (T, N) q_dock and verified."""
    qc, qm = np.asarray(qc, bool), np.asarray(qm, bool)
    active = np.ones_like(qc) if active is None else np.asarray(active, bool)
    out = [v.update(qc[k], qm[k], active[k]) for k in range(qc.shape[0])]
    return np.array([o[0] for o in out]), np.array([o[1] for o in out])


def test_required_steps_for_the_paper_dwell() -> None:
    v = DockingVerifier(1, CFG, DT)
    assert CFG.dwell_s == 0.5
    assert v.required_steps == 11  # 11 consecutive samples span 10 dt = 0.5 s


def test_verified_exactly_at_the_eleventh_sample() -> None:
    v = DockingVerifier(1, CFG, DT)
    ones = np.ones((15, 1), bool)
    q_dock, verified = feed(v, ones, ones)
    assert np.all(q_dock)
    assert not verified[:10].any()  # 10 samples span only 0.45 s
    assert verified[10, 0]  # the 11th sample: 0.5 s
    assert verified[10:].all()


def test_held_s() -> None:
    v = DockingVerifier(2, CFG, DT)
    np.testing.assert_array_equal(v.held_s(), [0.0, 0.0])
    held = []
    for k in range(12):
        v.update(np.array([True, k >= 5]), np.array([True, True]), np.array([True, True]))
        held.append(v.held_s().copy())
    held = np.array(held)
    np.testing.assert_allclose(held[:, 0], np.arange(12) * DT)  # one sample held: 0 s
    np.testing.assert_allclose(held[:, 1], np.maximum(np.arange(12) - 5, 0) * DT)
    np.testing.assert_allclose(held[10, 0], CFG.dwell_s)
    v.update(np.array([False, True]), np.array([True, True]), np.array([True, True]))
    assert v.held_s()[0] == 0.0


@pytest.mark.parametrize("which", ["q_C", "q_M", "active"])
@pytest.mark.parametrize("at", [0, 5, 9, 10])
def test_any_interruption_restarts_the_dwell(which: str, at: int) -> None:
    T = 30
    qc, qm, act = (np.ones((T, 1), bool) for _ in range(3))
    {"q_C": qc, "q_M": qm, "active": act}[which][at, 0] = False
    v = DockingVerifier(1, CFG, DT)
    q_dock, verified = feed(v, qc, qm, act)
    assert not q_dock[at, 0]
    # the count restarts after the false sample (at = 10: the one that would have verified): verified 11 later
    assert not verified[: at + 11].any()
    assert verified[at + 11 :].all()


def test_q_C_and_q_M_must_hold_together() -> None:
    """Alternating q_C and q_M each hold half the time but never together: never verified."""
    T = 40
    qc = (np.arange(T) % 2 == 0)[:, None]
    v = DockingVerifier(1, CFG, DT)
    q_dock, verified = feed(v, qc, ~qc)
    assert not q_dock.any() and not verified.any()


def test_rows_are_independent_and_reset() -> None:
    T = 14
    qc = np.ones((T, 3), bool)
    qc[3, 1] = False  # row 1 interrupted
    v = DockingVerifier(3, CFG, DT)
    _, verified = feed(v, qc, np.ones((T, 3), bool), np.ones((T, 3), bool) & np.array([True, True, False]))
    np.testing.assert_array_equal(verified[10], [True, False, False])
    np.testing.assert_array_equal(verified[13], [True, False, False])
    v.reset(np.array([0]))
    np.testing.assert_array_equal(v.held_steps, [0, 10, 0])
    _, ver = v.update(np.ones(3, bool), np.ones(3, bool), np.ones(3, bool))
    np.testing.assert_array_equal(ver, [False, True, False])  # row 1: the 11th sample after its interruption


def test_zero_dwell_verifies_on_the_first_sample() -> None:
    v = DockingVerifier(1, dataclasses.replace(CFG, dwell_s=0.0), DT)
    assert v.required_steps == 1
    _, ver = v.update(np.array([True]), np.array([True]), np.array([True]))
    assert ver[0]


def _reference(all_true: list[bool], required: int) -> list[bool]:
    out, run = [], 0
    for ok in all_true:
        run = run + 1 if ok else 0
        out.append(run >= required)
    return out


@settings(max_examples=150, deadline=None)
@given(
    samples=st.lists(st.tuples(st.booleans(), st.booleans(), st.booleans()), min_size=1, max_size=60),
    bias=st.integers(min_value=0, max_value=3),
    dwell=st.sampled_from([0.0, 0.05, 0.3, 0.5, 0.75]),
    dt=st.sampled_from([0.05, 0.02, 0.1]),
)
def test_property_verified_implies_the_last_samples_all_true(
    samples: list[tuple[bool, bool, bool]], bias: int, dwell: float, dt: float
) -> None:
    # bias the draws towards True so long runs (and verification) actually occur
    arr = np.array(samples, bool)
    if bias:
        arr = arr | (np.arange(arr.shape[0])[:, None] % (bias + 1) != 0)
    qc, qm, act = arr[:, 0:1], arr[:, 1:2], arr[:, 2:3]
    v = DockingVerifier(1, dataclasses.replace(CFG, dwell_s=dwell), dt)
    q_dock, verified = feed(v, qc, qm, act)
    all_true = arr.all(axis=1)
    R = v.required_steps
    assert (R - 1) * dt >= dwell - 1e-9 and (R - 2) * dt < dwell - 1e-9  # the fewest samples spanning the dwell
    np.testing.assert_array_equal(q_dock[:, 0], all_true)
    for k in np.flatnonzero(verified[:, 0]):
        assert k + 1 >= R and all_true[k + 1 - R : k + 1].all()
    np.testing.assert_array_equal(verified[:, 0], _reference(list(all_true), R))  # and the converse
