"""skydock.deploy.geometry against the MuJoCo world's own deck centre and landing-gear point."""

from __future__ import annotations

import numpy as np

from skydock.config import SkydockConfig
from skydock.deploy.geometry import body_from_deck_centre, body_from_gear, deck_centre_from_body, gear_from_body
from skydock.deploy.sitl_world import SitlWorld
from skydock.rotations import quat_to_rotmat


def test_reference_points_match_the_world() -> None:
    cfg = SkydockConfig()
    w = SitlWorld(cfg, "near", seed=3, trial=1)
    try:
        w.release_latch()
        tilted = False
        for k in range(60):  # the carrier accelerates sideways (tilted), the child climbs off the deck
            v_C = np.array([0.0, 0.0, 1.0 if k < 30 else 0.0])
            w.sitl_step(np.full(3, np.nan), np.array([2.0, -1.0, 0.5]), v_C + np.array([1.0, 0.5, 0.0]), True)
            st = w._true_state()
            body = w.qpos[0, :, :3] - w.origin[0]
            p_M_body, p_C_body = body[0], body[1]
            R_M, R_C = quat_to_rotmat(w.qpos[0, 0, 3:]), quat_to_rotmat(w.qpos[0, 1, 3:])
            tilted |= bool(np.degrees(np.arccos(np.clip(R_M[2, 2], -1, 1))) > 3.0)
            assert np.allclose(deck_centre_from_body(p_M_body, R_M, cfg), st["p_M"][0], atol=1e-9)
            assert np.allclose(gear_from_body(p_C_body, R_C, cfg), st["p_C"][0], atol=1e-9)
            assert np.allclose(body_from_deck_centre(st["p_M"][0], R_M, cfg), p_M_body, atol=1e-9)
            assert np.allclose(body_from_gear(st["p_C"][0], cfg), p_C_body, atol=1e-9)
        assert tilted
    finally:
        w.close()


def test_batched() -> None:
    cfg = SkydockConfig()
    p = np.zeros((4, 3))
    R = np.tile(np.eye(3), (4, 1, 1))
    R[1] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # rolled 90 deg: the deck to -y
    out = deck_centre_from_body(p, R, cfg)
    h = cfg.rigid.carrier.deck_height_m
    assert out.shape == (4, 3) and np.allclose(out[0], [0, 0, h]) and np.allclose(out[1], [0, -h, 0])
    assert np.allclose(gear_from_body(p, None, cfg)[:, 2], -cfg.rigid_world.seated_com_height_m)
