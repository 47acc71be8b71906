"""A small kinematic :class:`MissionTrace` with known events, for the simulated-mission log tests.

120 s at 20 Hz, world ENU (origin on the ground below the carrier), bodies FLU. The carrier
(6 rotors, nose north) takes off at 5 s with the child (4 rotors, nose east) seated 0.5 m above
its CoM, climbs to 7.6 m AGL, the latch opens at 20 s (RELEASE) and the child spools up and lifts
off; the carrier climbs to 8.2 m and translates 1.8 m; the child flies 35.6 m out and back,
touches down on the deck at 89.5 s (VERIFY), cuts its motors, docking is verified at 91.5 s
(DESCENT), the stack descends from 96 s and lands at 108 s. The carrier's mean motor thrust is
mass-proportional, ``T = T_hover (m_eff / m_stack) |a + g| / g``, with ``m_eff`` the carrier plus
the share of the child's weight on the deck, through a 0.3 s lag (the altitude controller), so
the thrust falls by 1.9 / 15.9 at release and rises by 1.9 / 14 at docking.

``redock=False``: two failed terminal attempts (ABORT_CLIMB), SAFE_HOLD from 100 s with the
child hovering; the carrier descends alone from 100 s.

``retry=True``: the retried mission of issue 11 (two terminal attempts that both reach the deck).
Terminal from 62 s; the child touches down at 69 s (VERIFY) and its motors stop, docking is not
confirmed and it lifts off at 73 s (ABORT_CLIMB, motors restart), climbs to 2.5 m, the second
attempt starts at 76 s and touches down at 81.5 s (VERIFY), verified at 83.5 s (DESCENT); the
stack descends from 96 s and lands at 108 s as in the nominal mission. ``docked_idle_s`` delays
the child's motor stop after the final touchdown (an autopilot's disarm delay).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from skydock.autonomy.mission import Phase
from skydock.mission.trace import MissionTrace, PhaseTransition, VehicleTrace

G = 9.80665
DT_S = 0.05
DURATION_S = 120.0
M_CARRIER_KG, M_CHILD_KG = 14.0, 1.9
HOVER_STACK, HOVER_CHILD = 0.55, 0.45  # mean motor thrust fraction in hover (stack, child alone)
IDLE = 0.08
Z_CARRIER_REST_M = 0.25  # carrier CoM above the ground at rest
SEAT_M = 0.5  # child CoM above the carrier CoM when seated
DECK_GAP_M = 0.06  # range from the child's downward sensor to the deck when seated
DEPLOY_AGL_M, POST_AGL_M = 7.6, 8.2
CARRIER_MOVE_EN_M = (1.5, 1.0)
EXCURSION_EN_M = (28.0, -22.0)
RELEASE_S = 20.0  # latch opens: RELEASE
CONTACT_S = 89.5  # child on the deck: VERIFY
VERIFIED_S = 91.5  # docking verified: DESCENT
RETRY_CONTACTS_S = (69.0, 81.5)  # retry=True: touchdowns (VERIFY entries)
RETRY_LIFTOFF_S = 73.0  # retry=True: the first touchdown's abort (ABORT_CLIMB), motors restart
RETRY_VERIFIED_S = 83.5  # retry=True: docking verified (DESCENT)
UTC_START_US = 1_718_000_000_000_000
META: dict[str, Any] = {
    "origin_lat_deg": 36.3720,
    "origin_lon_deg": 127.3620,
    "origin_alt_m": 85.0,
    "geoid_undulation_m": 25.0,
    "utc_start_us": UTC_START_US,
    "scenario": "test-kinematic",
    "seed": 5,
    "trial": 0,
}


def _path(t: np.ndarray, knots: list[tuple[float, Any]]) -> np.ndarray:
    """Piecewise smoothstep between ``(t_k, value_k)`` knots; held outside."""
    vals = [np.atleast_1d(np.asarray(v, dtype=np.float64)) for _, v in knots]
    out = np.tile(vals[0], (t.size, 1))
    for (t0, _), (t1, _), v0, v1 in zip(knots[:-1], knots[1:], vals[:-1], vals[1:]):
        s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
        s = s * s * (3.0 - 2.0 * s)
        k = t >= t0
        out[k] = v0 + (v1 - v0) * s[k, None]
    return out


def _lag(x: np.ndarray, tau_s: float) -> np.ndarray:
    a = DT_S / (tau_s + DT_S)
    y = np.empty_like(x)
    acc = x[0]
    for i in range(x.size):
        acc += a * (x[i] - acc)
        y[i] = acc
    return y


def _ramp(t: np.ndarray, t0: float, t1: float, v0: float, v1: float) -> np.ndarray:
    return v0 + (v1 - v0) * np.clip((t - t0) / (t1 - t0), 0.0, 1.0)


def quat_from_yaw(yaw_enu_rad: float, n: int) -> np.ndarray:
    """Level attitude (body FLU -> world ENU, wxyz) with the nose ``yaw_enu_rad`` counter-clockwise from east."""
    q = np.zeros((n, 4))
    q[:, 0], q[:, 3] = np.cos(yaw_enu_rad / 2), np.sin(yaw_enu_rad / 2)
    return q


def _attitude(acc_W: np.ndarray, yaw_enu_rad: float) -> np.ndarray:
    """Body z along the specific force ``a + g z``, heading ``yaw_enu_rad``: ``q_tilt * q_yaw`` (wxyz)."""
    f = acc_W + np.array([0.0, 0.0, G])
    d = f / np.linalg.norm(f, axis=1, keepdims=True)
    axis = np.stack([-d[:, 1], d[:, 0], np.zeros(d.shape[0])], axis=1)  # z x d
    s = np.linalg.norm(axis, axis=1)
    ang = np.arctan2(s, d[:, 2])
    u = np.where(s[:, None] > 1e-12, axis / np.maximum(s, 1e-12)[:, None], 0.0)
    q_tilt = np.concatenate([np.cos(ang / 2)[:, None], u * np.sin(ang / 2)[:, None]], axis=1)
    cy, sy = np.cos(yaw_enu_rad / 2), np.sin(yaw_enu_rad / 2)
    w, x, y, z = q_tilt.T
    return np.stack([w * cy - z * sy, x * cy + y * sy, y * cy - x * sy, z * cy + w * sy], axis=1)


def _phases(t: np.ndarray, spans: list[tuple[float, Phase]]) -> np.ndarray:
    out = np.zeros(t.size, dtype=np.uint8)
    for t0, ph in spans:
        out[t >= t0 - 1e-9] = int(ph)
    return out


def _transitions(t: np.ndarray, phase: np.ndarray, vehicle: str) -> list[PhaseTransition]:
    idx = np.flatnonzero(np.diff(phase.astype(np.int64))) + 1
    return [
        PhaseTransition(
            float(t[i]), vehicle, Phase(phase[i - 1]).name.lower(), Phase(phase[i]).name.lower(), "scripted test"
        )
        for i in idx
    ]


def make_trace(redock: bool = True, seed: int = 5, *, retry: bool = False, docked_idle_s: float = 1.0) -> MissionTrace:
    """The test mission (see the module docstring); ``retry`` needs ``redock``.

    ``docked_idle_s``: the child's motors idle this long after the final touchdown before they
    stop (an autopilot's disarm delay).
    """
    assert redock or not retry
    rng = np.random.default_rng(seed)
    contact_s = RETRY_CONTACTS_S[1] if retry else CONTACT_S
    verified_s = RETRY_VERIFIED_S if retry else VERIFIED_S
    t = np.arange(0.0, DURATION_S, DT_S)
    n = t.size
    z0 = Z_CARRIER_REST_M
    land_t0 = 96.0 if redock else 100.0
    # carrier
    c_z = _path(
        t,
        [
            (5.0, z0),
            (13.0, z0 + DEPLOY_AGL_M),
            (25.0, z0 + DEPLOY_AGL_M),
            (30.0, z0 + POST_AGL_M),
            (land_t0, z0 + POST_AGL_M),
            (land_t0 + 12.0, z0),
        ],
    )[:, 0]
    c_xy = _path(t, [(30.0, (0.0, 0.0)), (45.0, CARRIER_MOVE_EN_M)])
    p_c = np.column_stack([c_xy, c_z])
    # child relative to the carrier while not seated
    if retry:
        c1, c2 = RETRY_CONTACTS_S
        rel_knots: list[tuple[float, Any]] = [
            (RELEASE_S + 0.5, (0.0, 0.0, SEAT_M)),
            (24.0, (0.0, 0.0, SEAT_M + 3.0)),
            (36.0, (*EXCURSION_EN_M, 4.0)),
            (52.0, (*EXCURSION_EN_M, 4.0)),
            (62.0, (0.0, 0.0, 3.0)),
            (66.0, (0.0, 0.0, 2.0)),
            (c1, (0.0, 0.0, SEAT_M)),
            (RETRY_LIFTOFF_S, (0.0, 0.0, SEAT_M)),
            (76.0, (0.0, 0.0, 2.5)),
            (78.0, (0.0, 0.0, 2.0)),
            (c2, (0.0, 0.0, SEAT_M)),
        ]
    elif redock:
        rel_knots = [
            (RELEASE_S + 0.5, (0.0, 0.0, SEAT_M)),
            (24.0, (0.0, 0.0, SEAT_M + 3.0)),
            (36.0, (*EXCURSION_EN_M, 4.0)),
            (52.0, (*EXCURSION_EN_M, 4.0)),
            (70.0, (0.0, 0.0, 3.0)),
            (78.0, (0.0, 0.0, 2.0)),
            (CONTACT_S, (0.0, 0.0, SEAT_M)),
        ]
    else:
        rel_knots = [
            (RELEASE_S + 0.5, (0.0, 0.0, SEAT_M)),
            (24.0, (0.0, 0.0, SEAT_M + 3.0)),
            (36.0, (*EXCURSION_EN_M, 4.0)),
            (52.0, (*EXCURSION_EN_M, 4.0)),
            (70.0, (0.0, 0.0, 3.0)),
            (78.0, (0.0, 0.0, 1.5)),
            (84.0, (0.0, 0.0, 3.0)),
            (92.0, (0.0, 0.0, 1.5)),
            (98.0, (0.0, 0.0, 3.0)),
        ]
    rel = _path(t, rel_knots)
    seated = t < RELEASE_S + 0.5
    if redock:
        seated |= t >= contact_s
    if retry:
        seated |= (t >= RETRY_CONTACTS_S[0]) & (t < RETRY_LIFTOFF_S)
    p_ch = p_c + np.where(seated[:, None], np.array([0.0, 0.0, SEAT_M]), rel)
    if not redock:  # SAFE_HOLD: the child holds where it is while the carrier lands
        k_hold = t >= 98.0
        p_ch[k_hold] = p_ch[np.flatnonzero(k_hold)[0]]
    v_c, v_ch = np.gradient(p_c, t, axis=0), np.gradient(p_ch, t, axis=0)
    a_c, a_ch = np.gradient(v_c, t, axis=0), np.gradient(v_ch, t, axis=0)
    # child thrust and arming
    ch_armed = t >= 17.0
    f_ch = np.linalg.norm(a_ch + np.array([0.0, 0.0, G]), axis=1) / G
    t_ch = HOVER_CHILD * f_ch
    t_ch = np.where(t < RELEASE_S, IDLE, t_ch)
    t_ch = np.where(
        (t >= RELEASE_S) & (t < RELEASE_S + 0.5), _ramp(t, RELEASE_S, RELEASE_S + 0.5, IDLE, HOVER_CHILD), t_ch
    )
    if redock:
        t_ch = np.where(t >= contact_s, _ramp(t, contact_s, contact_s + 0.5, HOVER_CHILD, IDLE), t_ch)
        ch_armed &= t < contact_s + docked_idle_s
    if retry:  # first touchdown: spool down, motors stop; restart at the abort and spool up
        c1, lift = RETRY_CONTACTS_S[0], RETRY_LIFTOFF_S
        t_ch = np.where((t >= c1) & (t < lift), _ramp(t, c1, c1 + 0.5, HOVER_CHILD, IDLE), t_ch)
        t_ch = np.where((t >= lift) & (t < lift + 0.5), _ramp(t, lift, lift + 0.5, IDLE, HOVER_CHILD), t_ch)
        ch_armed &= ~((t >= c1 + 1.0) & (t < lift))
    t_ch = np.where(ch_armed, t_ch, 0.0)
    # share of the child's weight on the carrier's deck
    share = np.where(seated, np.clip(1.0 - t_ch / HOVER_CHILD, 0.0, 1.0), 0.0)
    m_eff = _lag(M_CARRIER_KG + M_CHILD_KG * share, 0.3)
    m_stack = M_CARRIER_KG + M_CHILD_KG
    # carrier thrust and arming
    c_armed = (t >= 3.0) & (t < land_t0 + 15.0)
    f_c = np.linalg.norm(a_c + np.array([0.0, 0.0, G]), axis=1) / G
    t_c = HOVER_STACK * (m_eff / m_stack) * f_c
    t_c = np.where(t < 5.0, _ramp(t, 4.0, 5.0, 0.10, HOVER_STACK), t_c)
    t_c = np.where(t >= land_t0 + 12.0, 0.10, t_c)
    t_c = np.where(c_armed, t_c, 0.0)
    motors_c = t_c[:, None] + np.array([0.01, -0.01, 0.01, -0.01, 0.01, -0.01]) * c_armed[:, None]
    motors_c = np.clip(motors_c + rng.normal(0.0, 0.003, (n, 6)) * c_armed[:, None], 0.0, 1.0)
    motors_ch = np.clip(t_ch[:, None] + rng.normal(0.0, 0.003, (n, 4)) * ch_armed[:, None], 0.0, 1.0)
    # attitude: carrier nose north, child nose east; the seated child tilts with the carrier
    q_c = _attitude(a_c, np.pi / 2)
    q_ch = _attitude(np.where(seated[:, None], a_c, a_ch), 0.0)
    # ranges: the child's downward sensor (0.1 m below its CoM) and the carrier's upward one (deck centre)
    horiz = np.hypot(*(p_ch[:, :2] - p_c[:, :2]).T)
    over_deck = horiz < 0.45
    above_deck = p_ch[:, 2] - p_c[:, 2] - SEAT_M + DECK_GAP_M
    r_ch = np.where(over_deck & (above_deck > 0), above_deck, p_ch[:, 2] - 0.1) + rng.normal(0.0, 0.003, n)
    r_ch_ok = (r_ch > 0.02) & (r_ch < 12.0)
    r_c = np.where(over_deck, above_deck, 0.0) + rng.normal(0.0, 0.003, n) * over_deck
    r_c_ok = over_deck & (r_c > 0.02) & (r_c < 12.0)
    r_c = np.where(r_c_ok, r_c, 0.0)
    # phases
    spans_ch: list[tuple[float, Phase]] = [
        (0.0, Phase.GROUND),
        (3.0, Phase.TAKEOFF),
        (RELEASE_S, Phase.RELEASE),
        (24.0, Phase.SORTIE),
        (52.0, Phase.RETURN),
        (70.0, Phase.TERMINAL),
    ]
    if retry:
        c1, c2 = RETRY_CONTACTS_S
        spans_ch[-1] = (62.0, Phase.TERMINAL)
        spans_c = [*spans_ch, (c1, Phase.VERIFY), (RETRY_LIFTOFF_S, Phase.TERMINAL)]
        spans_ch += [(c1, Phase.VERIFY), (RETRY_LIFTOFF_S, Phase.ABORT_CLIMB), (76.0, Phase.TERMINAL)]
        tail = [(c2, Phase.VERIFY), (verified_s, Phase.DESCENT), (108.5, Phase.LANDED)]
        spans_ch += tail
        spans_c += tail
    elif redock:
        spans_ch += [(CONTACT_S, Phase.VERIFY), (VERIFIED_S, Phase.DESCENT), (108.5, Phase.LANDED)]
        spans_c = list(spans_ch)
    else:
        spans_ch += [
            (78.0, Phase.ABORT_CLIMB),
            (84.0, Phase.TERMINAL),
            (92.0, Phase.ABORT_CLIMB),
            (98.0, Phase.SAFE_HOLD),
        ]
        spans_c = [*spans_ch[:6], (land_t0, Phase.DESCENT), (land_t0 + 12.5, Phase.LANDED)]
    ph_ch, ph_c = _phases(t, spans_ch), _phases(t, spans_c)
    attempt = np.zeros(n, dtype=np.int64)
    attempt[t >= 70.0] = 1
    gate = (t >= 80.0) & (t < CONTACT_S)
    if retry:
        attempt[t >= 62.0] = 1
        attempt[t >= 76.0] = 2
        gate = ((t >= 66.0) & (t < RETRY_CONTACTS_S[0])) | ((t >= 78.0) & (t < contact_s))
    if not redock:
        attempt[t >= 84.0] = 2
        gate = np.zeros(n, dtype=bool)
    q_child = seated & (t >= contact_s) if redock else np.zeros(n, dtype=bool)
    q_carrier = (t >= contact_s + 0.1) & q_child
    q_dock = t >= verified_s if redock else np.zeros(n, dtype=bool)

    def vehicle(p: np.ndarray, v: np.ndarray, q: np.ndarray, motors: np.ndarray, armed: np.ndarray, **kw: Any) -> Any:
        rtk = p + rng.normal(0.0, 1.0, p.shape) * np.array([0.01, 0.01, 0.02])
        return VehicleTrace(
            p_W_m=p,
            v_W_m_s=v,
            quat_wxyz=q,
            omega_B_rad_s=np.zeros((n, 3)),
            motor_thrust_frac=motors,
            armed=armed,
            rtk_p_W_m=rtk,
            **kw,
        )

    carrier = vehicle(
        p_c, v_c, q_c, motors_c, c_armed, range_m=r_c, range_valid=r_c_ok, phase=ph_c, range_orientation="up"
    )
    child = vehicle(
        p_ch, v_ch, q_ch, motors_ch, ch_armed, range_m=r_ch, range_valid=r_ch_ok, phase=ph_ch, range_orientation="down"
    )
    trace = MissionTrace(
        t_s=t,
        carrier=carrier,
        child=child,
        transitions=_transitions(t, ph_c, "carrier") + _transitions(t, ph_ch, "child"),
        flags={
            "gate_open": gate,
            "q_child": q_child,
            "q_carrier": q_carrier,
            "q_dock": q_dock,
            "link_up": np.ones(n, dtype=bool),
            "attempt": attempt,
        },
        meta=dict(META, redock=redock, retry=retry, contact_s=contact_s),
    )
    trace.check()
    return trace


def truth(trace: MissionTrace) -> dict[str, float]:
    """Ground truth of the metrics from the trace (between latch opening and docking contact)."""
    t, pc, pch = trace.t_s, trace.carrier.p_W_m, trace.child.p_W_m
    contact_s = float(trace.meta.get("contact_s", CONTACT_S))
    end = contact_s if trace.meta.get("redock", True) else t[-1]
    k = (t >= RELEASE_S) & (t <= end)
    sep = np.hypot(pch[:, 0] - pc[:, 0], pch[:, 1] - pc[:, 1])
    agl = pc[:, 2] - pc[0, 2]
    return {
        "max_horizontal_separation_m": float(sep[k].max()),
        "carrier_agl_at_deployment_m": float(np.interp(RELEASE_S, t, agl)),
        "post_deployment_max_agl_m": float(agl[k].max()),
        "carrier_displacement_m": float(
            np.hypot(*(pc[np.searchsorted(t, contact_s), :2] - pc[np.searchsorted(t, RELEASE_S), :2]))
        ),
    }
