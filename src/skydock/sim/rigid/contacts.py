"""Contact outcomes of the rigid-body world: hard contact, tip-over, bounce-off.

Tracked per pair at every physics step from MuJoCo's contact list (feet against decks),
and reported with each finished episode:

* ``contact_hard``: the first foot contact came with a relative vertical speed above
  ``success.vertical_speed_max_m_s`` (the capture envelope's 0.35 m/s);
* ``contact_tip_over``: after touching the deck, the child's tilt relative to the deck
  normal exceeded ``tip_over_deg`` (the legs can no longer hold it);
* ``contact_bounce``: after touching, the feet left the deck for longer than
  ``bounce_s`` while the child was not captured;
* ``impact_speed_m_s``: the relative vertical speed at the first contact (NaN if none).
"""

from __future__ import annotations

import mujoco
import numpy as np

CONTACT_EPISODE_FIELDS = ("contact_hard", "contact_tip_over", "contact_bounce", "impact_speed_m_s")


class ContactMonitor:
    """Per-pair contact bookkeeping for one batched model."""

    def __init__(
        self,
        model: mujoco.MjModel,
        n: int,
        hard_speed_m_s: float,
        tip_over_deg: float = 30.0,
        bounce_s: float = 0.02,
    ) -> None:
        self.n = n
        self.hard_speed = hard_speed_m_s
        self.cos_tip = float(np.cos(np.radians(tip_over_deg)))
        self.bounce_s = bounce_s
        self.foot_env = np.full(model.ngeom, -1, dtype=np.int64)
        for i in range(n):
            for k in range(4):
                self.foot_env[model.geom(f"foot{i}_{k}").id] = i
        self.touched = np.zeros(n, dtype=bool)
        self.in_contact = np.zeros(n, dtype=bool)
        self.air_after_touch_s = np.zeros(n)
        self.fields = {f: np.zeros(n) for f in CONTACT_EPISODE_FIELDS}
        self.fields["impact_speed_m_s"][:] = np.nan

    def reset(self, idx: np.ndarray) -> None:
        self.touched[idx] = False
        self.in_contact[idx] = False
        self.air_after_touch_s[idx] = 0.0
        for f, arr in self.fields.items():
            arr[idx] = np.nan if f == "impact_speed_m_s" else 0.0

    def update(
        self,
        data: mujoco.MjData,
        v_rel_z_m_s: np.ndarray,
        z_child_W: np.ndarray,
        z_carrier_W: np.ndarray,
        captured: np.ndarray,
        dt_s: float,
    ) -> None:
        """After an ``mj_step``: ``v_rel_z`` (N,) child minus carrier vertical speed; ``z_*_W`` (N, 3) body z axes."""
        ncon = data.ncon
        now = np.zeros(self.n, dtype=bool)
        if ncon:
            g1 = data.contact.geom1[:ncon]
            g2 = data.contact.geom2[:ncon]
            env = np.maximum(self.foot_env[g1], self.foot_env[g2])
            now[env[env >= 0]] = True
        first = now & ~self.touched
        if first.any():
            speed = np.abs(v_rel_z_m_s[first])
            self.fields["impact_speed_m_s"][first] = speed
            self.fields["contact_hard"][first] = (speed > self.hard_speed).astype(float)
        self.touched |= now
        cos_rel = np.einsum("ij,ij->i", z_child_W, z_carrier_W)
        tipped = self.touched & (cos_rel < self.cos_tip)
        self.fields["contact_tip_over"][tipped] = 1.0
        self.air_after_touch_s = np.where(self.touched & ~now & ~captured, self.air_after_touch_s + dt_s, 0.0)
        self.fields["contact_bounce"][self.air_after_touch_s > self.bounce_s] = 1.0
        self.in_contact = now

    def episode_fields(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        return {f: arr[rows].copy() for f, arr in self.fields.items()}
