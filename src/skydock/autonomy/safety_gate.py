"""Deterministic safety gate, independent of the policy (paper, "Safety gate control").

Four conditions are evaluated every navigation step:

1. lateral alignment  r_xy < r_gate
2. estimate freshness tau_V < tau_max
3. carrier tilt       |roll|, |pitch| < tilt_max
4. relative speed     |v_z| < vz_max and v_xy < vxy_max

Descent is authorised only after all four have held continuously for ``dwell_s``. Any
failure withdraws authorisation at once (and restarts the dwell): the child then holds
its height until all recover (an active hold, see :func:`vertical_floor` and
:meth:`SafetyGate.supervise`). A closed
gate holds the child ``hold_margin_m`` above ``gate_height_m``; above that the child may
descend, but not past it.

Two additions of skydock's (config values, not the paper's) make the gate prevent every
unsafe contact rather than only pause an unsafe descent:

* **contact conditions**: below ``contact_height_m`` the lateral and speed conditions
  tighten to ``contact_radius_m`` and ``contact_vxy_max_m_s``, inside the capture envelope
  (r < 0.16 m, v_xy < 0.28 m/s; the paper's r_gate = 0.20 m and 0.30 m/s lie outside it),
  and a pause there climbs back to ``contact_height_m`` instead of hovering over the deck;
* **final approach** (off by default): below ``final_approach_height_m`` the freshness condition is
  waived, as PX4's precision landing allows a final approach without the target below
  ``PLD_FAPPR_ALT``: a marker large enough to be read from the top of the terminal region no
  longer fits in the camera's view there (measured with rendered frames, ``docs/vision.md``);
* **descent-speed governor** (:meth:`SafetyGate.supervise`): authorised descent is limited
  to ``descent_speed_max_m_s``, and a PI law on the *measured* relative vertical speed keeps
  the child from sinking faster than the limit (or than the hold law while closed) when the
  carrier's wake and gusts pull it down, whatever the velocity loop's own disturbance
  rejection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skydock.config import GateConfig

CONDITION_NAMES = ("lateral", "fresh", "tilt", "speed")


@dataclass
class GateStatus:
    conditions: np.ndarray  # (N, 4) bool, in CONDITION_NAMES order
    all_ok: np.ndarray  # (N,) bool
    authorized: np.ndarray  # (N,) bool: descent below the gate height allowed
    dwell_steps: np.ndarray  # (N,) consecutive steps with all conditions true


def gate_conditions(
    r_xy_m: np.ndarray,
    tau_v_s: np.ndarray,
    carrier_tilt_rad: np.ndarray,
    v_rel_z_m_s: np.ndarray,
    v_rel_xy_m_s: np.ndarray,
    cfg: GateConfig,
    gap_hat_m: np.ndarray | None = None,
) -> np.ndarray:
    """(N, 4) truth table of the four conditions; ``carrier_tilt_rad`` is (N, 2) roll, pitch.

    With ``gap_hat_m`` (estimated landing-gear gap, m), rows below ``contact_height_m`` use the
    contact conditions: the radius, enlarged by ``contact_motion_margin * tau_V * v_xy`` (how far
    the child may have moved since the frame the estimate rests on), below ``contact_radius_m``,
    and the lateral speed below ``contact_vxy_max_m_s`` (the tighter of each pair).
    """
    tilt_max = math.radians(cfg.tilt_max_deg)
    r_max: float | np.ndarray = cfg.r_gate_m
    vxy_max: float | np.ndarray = cfg.vxy_max_m_s
    r_check = r_xy_m
    if gap_hat_m is not None:
        low = gap_hat_m < cfg.contact_height_m
        r_max = np.where(low, min(cfg.r_gate_m, cfg.contact_radius_m), cfg.r_gate_m)
        vxy_max = np.where(low, min(cfg.vxy_max_m_s, cfg.contact_vxy_max_m_s), cfg.vxy_max_m_s)
        margin = cfg.contact_motion_margin * np.minimum(tau_v_s, cfg.tau_max_s) * v_rel_xy_m_s
        r_check = np.where(low, r_xy_m + margin, r_xy_m)
    out = np.empty((r_xy_m.shape[0], 4), dtype=bool)
    out[:, 0] = r_check < r_max
    out[:, 1] = tau_v_s < cfg.tau_max_s
    if gap_hat_m is not None and cfg.final_approach_height_m > 0.0:
        # final approach (PX4 precision landing's PLD_FAPPR_ALT): so close to the deck the marker no longer fits
        # in the camera's view, so freshness is waived; lateral and speed conditions still rest on the estimate
        out[:, 1] |= gap_hat_m < cfg.final_approach_height_m
    out[:, 2] = (np.abs(carrier_tilt_rad[:, 0]) < tilt_max) & (np.abs(carrier_tilt_rad[:, 1]) < tilt_max)
    out[:, 3] = (np.abs(v_rel_z_m_s) < cfg.vz_max_m_s) & (v_rel_xy_m_s < vxy_max)
    return out


class SafetyGate:
    """Batched gate with dwell counting (in whole control steps)."""

    def __init__(self, n: int, cfg: GateConfig, dt_s: float) -> None:
        self.cfg = cfg
        # steps needed so that the conditions have held for at least dwell_s
        self.required_steps = max(math.ceil(cfg.dwell_s / dt_s - 1e-9), 0)
        self.dwell_steps = np.zeros(n, dtype=np.int64)
        self.authorized = np.zeros(n, dtype=bool)
        self.hold_top_m = cfg.gate_height_m + cfg.hold_margin_m
        # height (gap above the deck, m) a closed gate holds each row at: the hold height (gate height
        # + margin), or, when authorisation was withdrawn below the gate height, the height it happened at
        self.hold_height_m = np.full(n, self.hold_top_m)
        self.dt = dt_s
        # integral term of the descent-speed governor (upward correction, m/s)
        self.governor_m_s = np.zeros(n)

    def _hold_for(self, gap_hat_m: np.ndarray) -> np.ndarray:
        """Hold height for a pause at ``gap_hat_m``: where it is below the gate height, else the hold height.

        A child paused between the gate height and the hold height climbs back to the hold height
        rather than hovering on the gate plane, where noise alone would carry it across; one paused
        below the contact height climbs back to the contact height rather than hovering over the deck.
        """
        c = self.cfg
        below = np.maximum(gap_hat_m, c.contact_height_m)
        return np.where(gap_hat_m < c.gate_height_m, below, self.hold_top_m)

    def reset(self, idx: np.ndarray, gap_hat_m: np.ndarray | None = None) -> None:
        """Rows ``idx`` start unauthorised, held per :meth:`_hold_for` (the hold height if no gap is given)."""
        self.dwell_steps[idx] = 0
        self.authorized[idx] = False
        self.governor_m_s[idx] = 0.0
        self.hold_height_m[idx] = self.hold_top_m if gap_hat_m is None else self._hold_for(gap_hat_m)

    def update(self, conditions: np.ndarray, gap_hat_m: np.ndarray | None = None) -> GateStatus:
        """Advance with this step's (N, 4) condition table (and the estimated gap, m, for the hold height)."""
        all_ok = conditions[:, 0] & conditions[:, 1] & conditions[:, 2] & conditions[:, 3]
        self.dwell_steps = np.where(all_ok, self.dwell_steps + 1, 0)
        # dwell_steps counts this step too: k steps true span (k - 1) periods + this one
        was = self.authorized
        self.authorized = all_ok & (self.dwell_steps > self.required_steps)
        if gap_hat_m is not None:
            closed_now = was & ~self.authorized
            self.hold_height_m = np.where(
                self.authorized,
                self.hold_top_m,
                np.where(closed_now, self._hold_for(gap_hat_m), self.hold_height_m),
            )
        return GateStatus(conditions, all_ok, self.authorized.copy(), self.dwell_steps.copy())

    def supervise(self, v_rel_z_cmd_m_s: np.ndarray, gap_hat_m: np.ndarray, v_rel_z_meas_m_s: np.ndarray) -> np.ndarray:
        """The gate applied to a commanded relative vertical velocity (N,), m/s up positive, with the governor.

        The allowed minimum (:func:`vertical_floor`) is enforced on the command and, through a PI
        law on the measured relative vertical speed ``v_rel_z_meas_m_s`` falling below it, on the
        child's actual motion: when the wake or a gust makes the child sink faster than allowed, the
        command is raised until the measured speed is back at the limit. Call once per control step.
        """
        c = self.cfg
        floor = vertical_floor(gap_hat_m, self.authorized, c, self.hold_height_m)
        excess = floor - v_rel_z_meas_m_s  # > 0: sinking faster than allowed
        # The integral term is a disturbance estimate (the sink the wake and gusts cause), so it is kept when
        # the floor changes (gate opening or closing): the new floor is then met at once.
        self.governor_m_s = np.clip(
            self.governor_m_s + c.speed_governor_ki_1_s * excess * self.dt, 0.0, c.speed_governor_max_m_s
        )
        governed = floor + c.speed_governor_kp * np.maximum(excess, 0.0) + self.governor_m_s
        return np.maximum(v_rel_z_cmd_m_s, governed)


def vertical_floor(
    gap_hat_m: np.ndarray,
    authorized: np.ndarray,
    cfg: GateConfig,
    hold_height_m: np.ndarray | None = None,
) -> np.ndarray:
    """Lowest relative vertical velocity (m/s, up positive) the gate allows, per row.

    Authorised: ``-descent_speed_max_m_s``. Closed: the hold law towards ``hold_height_m`` (the
    gate height plus ``hold_margin`` if not given): ``-approach_gain * (gap - hold)`` above the hold
    height (a limited descent that settles on it) and ``hold_gain * (hold - gap)`` below it (a climb).
    """
    hold = cfg.gate_height_m + cfg.hold_margin_m if hold_height_m is None else hold_height_m
    above = gap_hat_m - hold
    closed = np.where(above >= 0.0, -cfg.approach_gain_1_s * above, -cfg.hold_gain_1_s * above)
    return np.where(authorized, -cfg.descent_speed_max_m_s, closed)
