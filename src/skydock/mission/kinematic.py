"""A kinematic (physics-free) synthetic :class:`~skydock.mission.trace.MissionTrace` of a whole mission.

For the renderer's tests and benchmark (:mod:`skydock.mission.render`) when no simulated
trace is at hand: smooth position profiles through the seven phases, attitude tilted
with the horizontal acceleration (a multirotor's small-angle response, ``tan(tilt) = a/g``),
no dynamics, no sensor noise (the range readings are the exact foot height above the deck or ground).

Timeline (fractions of ``duration_s``): ground 0-4 %, carrier takeoff to
``rigid_world.altitude_m`` 4-18 %, release (child climbs 1.5 m off the deck) 18-23 %,
sortie out to ``sortie_m`` and a hold 23-50 %, return to the stand-off point 50-70 %,
terminal descent onto the deck 70-80 %, verification 80-84 %, recovered-stack descent
84-96 %, landed to the end. Frames: world ENU, z up, metres; the carrier CoM starts
``ground_com_height_m`` above the ground at the origin.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from skydock.autonomy.mission import Phase
from skydock.mission.trace import MissionTrace, PhaseTransition, VehicleTrace

if TYPE_CHECKING:
    from skydock.config import SkydockConfig

__all__ = ["kinematic_mission_trace"]

_G = 9.80665


def _smooth(x: np.ndarray) -> np.ndarray:
    """Quintic smoothstep on [0, 1] (zero velocity and acceleration at both ends)."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def _segment(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    return _smooth((t - t0) / max(t1 - t0, 1e-9))


def _tilt_quat(p: np.ndarray, dt: float, yaw_rad: float) -> np.ndarray:
    """Attitude (wxyz) tilted towards the horizontal acceleration of the path ``p`` (T, 3), fixed yaw."""
    a = np.gradient(np.gradient(p, dt, axis=0), dt, axis=0)
    thrust = np.column_stack([a[:, 0], a[:, 1], a[:, 2] + _G])
    z_b = thrust / np.linalg.norm(thrust, axis=1, keepdims=True)
    z_w = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z_w, z_b)
    s = np.linalg.norm(axis, axis=1)
    c = z_b[:, 2]
    ang = np.arctan2(s, c)
    axis = np.where(s[:, None] > 1e-12, axis / np.maximum(s, 1e-12)[:, None], 0.0)
    q_tilt = np.column_stack([np.cos(0.5 * ang), axis * np.sin(0.5 * ang)[:, None]])
    q_yaw = np.array([np.cos(0.5 * yaw_rad), 0.0, 0.0, np.sin(0.5 * yaw_rad)])
    w1, x1, y1, z1 = q_tilt.T
    w2, x2, y2, z2 = q_yaw
    return np.column_stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _vehicle(
    p: np.ndarray,
    q: np.ndarray,
    dt: float,
    phase: np.ndarray,
    n_rotors: int,
    armed: np.ndarray,
    range_m: np.ndarray,
    range_valid: np.ndarray,
    orientation: str,
) -> VehicleTrace:
    T = p.shape[0]
    return VehicleTrace(
        p_W_m=p,
        v_W_m_s=np.gradient(p, dt, axis=0),
        quat_wxyz=q,
        omega_B_rad_s=np.zeros((T, 3)),
        motor_thrust_frac=np.where(armed[:, None], 0.45, 0.0) * np.ones((T, n_rotors)),
        armed=armed,
        range_m=range_m,
        range_valid=range_valid,
        phase=phase.astype(np.uint8),
        range_orientation=orientation,
    )


def kinematic_mission_trace(
    cfg: SkydockConfig | None = None,
    *,
    duration_s: float = 60.0,
    sortie_m: float = 44.0,
    rate_hz: float = 20.0,
    ground_com_height_m: float = 0.35,
) -> MissionTrace:
    """A synthetic mission of ``duration_s`` (s) sampled at ``rate_hz``, the child flying ``sortie_m`` (m) out."""
    from skydock.config import SkydockConfig
    from skydock.sim.rigid.vehicles import carrier_params

    cfg = cfg or SkydockConfig()
    deck_h = float(carrier_params(cfg.rigid).deck_height_m)
    seat_dz = deck_h + cfg.rigid_world.seated_com_height_m  # child CoM above carrier CoM when seated
    alt = float(cfg.rigid_world.altitude_m)
    dt = 1.0 / rate_hz
    n = round(duration_s * rate_hz) + 1
    t = np.arange(n) * dt
    D = float(duration_s)
    f = {k: v * D for k, v in dict(takeoff=0.04, release=0.18, sortie=0.23, hold=0.38, ret=0.50, term=0.70,
                                   verify=0.80, descent=0.84, landed=0.96).items()}  # fmt: skip

    z_carrier = ground_com_height_m + (alt - ground_com_height_m) * (
        _segment(t, f["takeoff"], f["release"]) - _segment(t, f["descent"], f["landed"])
    )
    p_carrier = np.column_stack([np.zeros(n), np.zeros(n), z_carrier])

    standoff = 1.5
    heading = np.deg2rad(30.0)
    out = sortie_m * (_segment(t, f["sortie"], f["hold"]) - _segment(t, f["ret"], f["term"]))
    lift = standoff * (_segment(t, f["release"], f["sortie"]) - _segment(t, f["term"], f["verify"] - 0.02 * D))
    climb = 4.0 * (_segment(t, f["sortie"], f["hold"]) - _segment(t, f["ret"], f["term"]))
    p_child = p_carrier + np.column_stack(
        [out * np.cos(heading), out * np.sin(heading), np.full(n, seat_dz) + lift + climb]
    )

    edges = [0.0, f["takeoff"], f["release"], f["sortie"], f["ret"], f["term"], f["verify"], f["descent"], f["landed"]]
    phases = [
        Phase.GROUND,
        Phase.TAKEOFF,
        Phase.RELEASE,
        Phase.SORTIE,
        Phase.RETURN,
        Phase.TERMINAL,
        Phase.VERIFY,
        Phase.DESCENT,
        Phase.LANDED,
    ]
    k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(phases) - 1)
    phase = np.array([int(phases[i]) for i in k])
    carrier_phase = phase.copy()
    carrier_phase[(phase == Phase.RETURN) | (phase == Phase.TERMINAL)] = int(Phase.SORTIE)  # the carrier holds

    transitions = []
    for name, ph in (("carrier", carrier_phase), ("child", phase)):
        for i in np.flatnonzero(np.diff(ph)) + 1:
            transitions.append(
                PhaseTransition(
                    float(t[i]), name, Phase(ph[i - 1]).name.lower(), Phase(ph[i]).name.lower(), "kinematic"
                )
            )
    transitions.sort(key=lambda tr: tr.t_s)

    terminal = (t >= f["term"]) & (t < f["verify"])
    docked = t >= f["verify"] - 0.02 * D
    flags = {
        "gate_open": terminal & (t >= f["term"] + 0.03 * D),
        "q_child": docked,
        "q_carrier": docked,
        "q_dock": docked,  # held from the touchdown through the dwell into the descent, as the supervisor logs it
        "link_up": np.ones(n, bool),
        "attempt": np.where(t >= f["term"], 1, 0).astype(np.int32),
    }
    q_carrier = _tilt_quat(p_carrier, dt, 0.0)
    q_child = _tilt_quat(p_child, dt, 0.0)
    armed_carrier = (t >= f["takeoff"]) & (t < f["landed"])
    armed_child = (t >= f["release"]) & (t < f["verify"])
    deck_z = p_carrier[:, 2] + deck_h
    over_deck = np.hypot(*(p_child[:, :2] - p_carrier[:, :2]).T) < 0.5 * cfg.rigid.carrier.deck_diameter_m
    child_foot_z = p_child[:, 2] - cfg.rigid_world.seated_com_height_m
    child_range = np.where(over_deck, child_foot_z - deck_z, child_foot_z)  # downward sensor: deck or ground
    carrier_range = np.where(over_deck, child_foot_z - deck_z, np.nan)  # upward sensor at the deck centre
    trace = MissionTrace(
        t_s=t,
        carrier=_vehicle(p_carrier, q_carrier, dt, carrier_phase, 6, armed_carrier, carrier_range, over_deck, "up"),
        child=_vehicle(p_child, q_child, dt, phase, 4, armed_child, child_range, np.ones(n, bool), "down"),
        transitions=transitions,
        flags=flags,
        qpos=np.column_stack([p_carrier, q_carrier, p_child, q_child]),
        meta={"scenario": "kinematic", "seed": 0, "duration_s": D, "sortie_m": sortie_m},
    )
    trace.check()
    return trace
