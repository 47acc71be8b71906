"""MJCF builder options: visual geoms and integrator."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from skydock.config import SkydockConfig
from skydock.sim.rigid.model import build_mjcf
from skydock.sim.rigid.world import RigidRecoveryWorld
from skydock.sim.rigid.world_config import RigidWorldConfig

from ._rigid_helpers import VEHICLES

P_M, P_C = VEHICLES["carrier"][0], VEHICLES["child"][0]


def _model(n: int, world: RigidWorldConfig, visuals: bool) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(build_mjcf(n, P_M, P_C, world, 0.004, visuals=visuals))


def test_visuals_off_keeps_mass_inertia_and_colliders() -> None:
    world = RigidWorldConfig()
    full, bare = _model(3, world, True), _model(3, world, False)
    np.testing.assert_array_equal(full.body_mass, bare.body_mass)
    np.testing.assert_array_equal(full.body_inertia, bare.body_inertia)
    np.testing.assert_array_equal(full.body_ipos, bare.body_ipos)
    assert bare.ngeom < full.ngeom / 3
    # every geom that collides is kept, and nothing but those (and the ground plane) remains
    collide = (full.geom_contype | full.geom_conaffinity) > 0
    assert int(collide.sum()) == 3 * 5
    assert bare.ngeom == 3 * 5 + 1
    assert int(((bare.geom_contype | bare.geom_conaffinity) > 0).sum()) == 3 * 5
    # cameras and sites stay
    assert (bare.ncam, bare.nsite) == (full.ncam, full.nsite)


def test_integrator_is_configurable() -> None:
    for name, value in (
        ("Euler", mujoco.mjtIntegrator.mjINT_EULER),
        ("implicitfast", mujoco.mjtIntegrator.mjINT_IMPLICITFAST),
    ):
        m = _model(1, RigidWorldConfig(integrator=name), False)
        assert m.opt.integrator == value
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_DAMPER  # no passive damping in the model
    assert RigidWorldConfig().integrator == "Euler"
    assert RigidWorldConfig().visual_geoms is False


def _run(**world_kw: object) -> tuple[np.ndarray, np.ndarray, int]:
    cfg = SkydockConfig()
    cfg = dataclasses.replace(cfg, rigid_world=dataclasses.replace(cfg.rigid_world, **world_kw))
    w = RigidRecoveryWorld(3, cfg, seed=3, difficulty=0.5)
    g = np.random.default_rng(0)
    for _ in range(30):
        w.step(g.uniform(-1, 1, (3, 3)))
    return w.data.qpos.copy(), w.data.qvel.copy(), w.model.ngeom


def test_world_dynamics_do_not_depend_on_the_visual_geoms() -> None:
    q0, v0, n0 = _run()
    q1, v1, n1 = _run(visual_geoms=True)
    assert n1 > n0
    np.testing.assert_array_equal(q0, q1)
    np.testing.assert_array_equal(v0, v1)
