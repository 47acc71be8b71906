"""The one-quaternion ENU/FLU <-> NED/FRD conversion against the batched one."""

from __future__ import annotations

import numpy as np

from skydock.rotations import quat_flu_enu_to_frd_ned, quat_flu_enu_to_frd_ned_one


def test_the_float_path_equals_the_batched_path_and_is_an_involution() -> None:
    q = np.random.default_rng(3).normal(size=(1000, 4))
    batched = quat_flu_enu_to_frd_ned(q)
    one = np.array([quat_flu_enu_to_frd_ned_one(row) for row in q])
    assert np.allclose(one, batched, atol=1e-15)
    assert np.all(one[:, 0] >= 0.0)
    back = np.array([quat_flu_enu_to_frd_ned_one(row) for row in one])
    unit = q / np.linalg.norm(q, axis=1, keepdims=True)
    assert np.allclose(np.abs(np.sum(back * unit, axis=1)), 1.0)  # the same rotation (q ~ -q)
    # nose north, level: PX4's identity
    assert np.allclose(quat_flu_enu_to_frd_ned_one((np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5))), [1.0, 0.0, 0.0, 0.0])
