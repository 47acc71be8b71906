"""The contact bookkeeping kernel: first-contact speed, bounce, and tip-over only while touching the deck."""

from __future__ import annotations

import math

import numpy as np

from skydock.sim.rigid import kernels as kn


def _quat_about_x(deg: float) -> list[float]:
    h = math.radians(deg) / 2.0
    return [math.cos(h), math.sin(h), 0.0, 0.0]


def _step(touching: bool, child_tilt_deg: float, state: dict[str, np.ndarray], vz_rel: float = -0.2) -> None:
    qpos = np.zeros((1, 2, 7))
    qpos[0, 0, 3:] = [1.0, 0.0, 0.0, 0.0]  # carrier level
    qpos[0, 1, 3:] = _quat_about_x(child_tilt_deg)
    qvel = np.zeros((1, 2, 6))
    qvel[0, 1, 2] = vz_rel
    foot_row = np.array([-1, 0], dtype=np.int64)  # geom 1 is pair 0's foot, geom 0 the deck
    # the argument types the world passes (MuJoCo's contact geoms as int32, eq_active bool): one compiled kernel
    geom1 = np.array([0] if touching else [], dtype=np.int32)
    geom2 = np.array([1] if touching else [], dtype=np.int32)
    kn.contact_update_kernel(
        geom1, geom2, foot_row, qpos, qvel, np.zeros(1, dtype=bool), np.zeros(1, dtype=np.int64),
        0.35, math.cos(math.radians(30.0)), 0.02, 0.004,
        state["touched"], state["in_contact"], state["air"], state["hard"], state["impact"], state["tip"],
        state["bounce"],
    )  # fmt: skip


def _fresh() -> dict[str, np.ndarray]:
    s = {k: np.zeros(1) for k in ("air", "hard", "impact", "tip", "bounce")}
    s["impact"][:] = np.nan
    s["touched"] = np.zeros(1, dtype=bool)
    s["in_contact"] = np.zeros(1, dtype=bool)
    return s


def test_a_tilt_in_the_air_after_a_bounce_is_not_a_tip_over() -> None:
    s = _fresh()
    _step(True, 5.0, s)  # a foot touches, child nearly level
    assert s["touched"][0] and s["impact"][0] == 0.2 and s["hard"][0] == 0.0
    for _ in range(10):  # bounced off and manoeuvring 40 deg tilted in the air
        _step(False, 40.0, s)
    assert s["tip"][0] == 0.0
    assert s["bounce"][0] == 1.0  # off the deck for 40 ms > 20 ms before a capture
    _step(True, 40.0, s)  # tilted 40 deg with a foot on the deck: the legs cannot hold it
    assert s["tip"][0] == 1.0


def test_first_contact_faster_than_the_envelope_is_hard() -> None:
    s = _fresh()
    _step(False, 0.0, s, vz_rel=-0.6)
    assert np.isnan(s["impact"][0])
    _step(True, 0.0, s, vz_rel=-0.5)
    _step(True, 0.0, s, vz_rel=-0.1)  # later contacts do not overwrite the first one
    assert s["impact"][0] == 0.5 and s["hard"][0] == 1.0
