"""The numpy reference integrator against a MuJoCo free body driven by the same rotor/drag model."""

from __future__ import annotations

import numpy as np
import pytest

from skydock.sim.rigid.flight_control import CascadedController
from skydock.sim.rigid.rigid_body import RigidBodySim, quat_to_rotmat, rotate_W_to_B
from skydock.sim.rigid.vehicles import VehicleParams, drag_force_B, motor_lag_step, rotor_wrench_B

from ._rigid_helpers import DT_S, VEHICLES

mujoco = pytest.importorskip("mujoco")


def _mjcf(p: VehicleParams) -> str:
    J = np.diag(p.inertia_B_kg_m2)
    return f"""
<mujoco>
  <option timestep="{DT_S}" integrator="Euler" gravity="0 0 {-p.gravity_m_s2}"/>
  <worldbody>
    <body name="v" pos="0 0 0">
      <freejoint/>
      <inertial pos="0 0 0" mass="{p.mass_kg}" diaginertia="{J[0]} {J[1]} {J[2]}"/>
    </body>
  </worldbody>
</mujoco>"""


@pytest.mark.parametrize("name", ["carrier", "child"])
def test_reference_integrator_matches_mujoco(name: str) -> None:
    p, cfg = VEHICLES[name]
    model = mujoco.MjModel.from_xml_string(_mjcf(p))
    data = mujoco.MjData(model)
    sim = RigidBodySim(p, 1)
    ctl_np = CascadedController(p, cfg, 1)
    ctl_mj = CascadedController(p, cfg, 1)
    omega_mj = np.full((1, p.n_rotors), p.omega_hover_rad_s)
    v_ref = np.array([[0.8, -0.5, 0.3]])
    f_ext = np.array([[0.05, 0.0, -0.02]]) * p.weight_N
    for k in range(500):  # 2 s of a velocity and yaw manoeuvre with a side force
        yaw = 0.6 if k > 100 else 0.0
        w = ctl_np.update(sim.p_W, sim.v_W, sim.q_WB, sim.omega_B, v_ref, yaw, DT_S)
        sim.step(w, DT_S, f_ext_W=f_ext)

        pos, quat = data.qpos[None, :3].copy(), data.qpos[None, 3:7].copy()
        v_W, omega_B = data.qvel[None, :3].copy(), data.qvel[None, 3:6].copy()  # free joint: body-frame rate
        w = ctl_mj.update(pos, v_W, quat, omega_B, v_ref, yaw, DT_S)
        omega_mj = motor_lag_step(omega_mj, w, p, DT_S)
        f_B, tau_B = rotor_wrench_B(p, omega_mj)
        R = quat_to_rotmat(quat)
        f_B = f_B + drag_force_B(p, rotate_W_to_B(R, v_W))
        data.xfrc_applied[1, :3] = (R @ f_B[0])[0] + f_ext[0]
        data.xfrc_applied[1, 3:] = (R @ tau_B[0])[0]
        mujoco.mj_step(model, data)
    assert np.linalg.norm(sim.v_W[0]) > 0.3  # it did move
    np.testing.assert_allclose(data.qpos[:3], sim.p_W[0], atol=1e-9)
    np.testing.assert_allclose(data.qvel[:3], sim.v_W[0], atol=1e-9)
    np.testing.assert_allclose(data.qvel[3:], sim.omega_B[0], atol=1e-9)
    q_mj = data.qpos[3:7] * np.sign(data.qpos[3])
    np.testing.assert_allclose(q_mj, sim.q_WB[0] * np.sign(sim.q_WB[0, 0]), atol=1e-9)
