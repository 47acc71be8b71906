"""Contact outcomes of the rigid-body world: hard contact, tip-over, bounce-off.

Tracked per pair at every physics step from MuJoCo's contact lists (feet against decks;
one list per shard model), and reported with each finished episode:

* ``contact_hard``: the first foot contact came with a relative vertical speed above
  ``success.vertical_speed_max_m_s`` (the capture envelope's 0.35 m/s);
* ``contact_tip_over``: while a foot was on the deck, the child's tilt relative to the deck
  normal exceeded ``tip_over_deg`` (the legs can no longer hold it); a tilt in the air after
  a bounce is not a tip-over;
* ``contact_bounce``: after touching, the feet left the deck for longer than
  ``bounce_s`` while the child was not captured;
* ``impact_speed_m_s``: the relative vertical speed at the first contact (NaN if none).
"""

from __future__ import annotations

import mujoco
import numpy as np

from skydock.sim.rigid import kernels as kn

CONTACT_EPISODE_FIELDS = ("contact_hard", "contact_tip_over", "contact_bounce", "impact_speed_m_s")


class ContactMonitor:
    """Per-pair contact bookkeeping for N pairs stepped in one or more MuJoCo models (shards).

    ``models[s]`` holds the pairs ``rows[s]`` (a slice of the N rows, in order; its pair ``k``
    has the geoms ``foot{k}_*``). Each shard is updated on its own (:meth:`update`, also from
    the shard's worker thread: it writes only its rows; the arithmetic is one numba kernel that
    releases the GIL).
    """

    def __init__(
        self,
        models: list[mujoco.MjModel],
        rows: list[slice],
        hard_speed_m_s: float,
        tip_over_deg: float = 30.0,
        bounce_s: float = 0.02,
    ) -> None:
        self.n = rows[-1].stop if rows else 0
        self.hard_speed = hard_speed_m_s
        self.cos_tip = float(np.cos(np.radians(tip_over_deg)))
        self.bounce_s = bounce_s
        self.rows = rows
        self.foot_row: list[np.ndarray] = []  # per shard: geom id -> the shard's local pair index (-1: no foot)
        for model, sl in zip(models, rows, strict=True):
            foot = np.full(model.ngeom, -1, dtype=np.int64)
            for i in range(sl.stop - sl.start):
                for k in range(4):
                    foot[model.geom(f"foot{i}_{k}").id] = i
            self.foot_row.append(foot)
        n = self.n
        self.touched = np.zeros(n, dtype=bool)
        self.in_contact = np.zeros(n, dtype=bool)
        self.air_after_touch_s = np.zeros(n)
        self.fields = {f: np.zeros(n) for f in CONTACT_EPISODE_FIELDS}
        self.fields["impact_speed_m_s"][:] = np.nan
        self._touched_any = [False] * len(rows)  # per shard: touched.any() of its rows

    def reset(self, idx: np.ndarray) -> None:
        self.touched[idx] = False
        self.in_contact[idx] = False
        self.air_after_touch_s[idx] = 0.0
        for f, arr in self.fields.items():
            arr[idx] = np.nan if f == "impact_speed_m_s" else 0.0
        self._touched_any = [bool(self.touched[sl].any()) for sl in self.rows]

    def active(self, shard: int, data: mujoco.MjData) -> bool:
        """Whether shard ``shard`` needs an update after this step (contacts now, or touched before)."""
        return bool(data.ncon) or self._touched_any[shard]

    def update(
        self, shard: int, data: mujoco.MjData, qpos: np.ndarray, qvel: np.ndarray, eq_ids: np.ndarray, dt_s: float
    ) -> None:
        """After an ``mj_step`` of shard ``shard``: ``qpos`` (k, 2, 7), ``qvel`` (k, 2, 6) its pairs' free-joint
        states (carrier 0, child 1), ``eq_ids`` (k,) their capture welds in ``data`` (one kernel call, no GIL)."""
        sl = self.rows[shard]
        ncon = data.ncon
        c = data.contact
        geom1 = np.ascontiguousarray(c.geom1[:ncon], dtype=np.int32)
        geom2 = np.ascontiguousarray(c.geom2[:ncon], dtype=np.int32)
        f = self.fields
        self._touched_any[shard] = kn.contact_update_kernel(
            geom1,
            geom2,
            self.foot_row[shard],
            qpos,
            qvel,
            data.eq_active,
            eq_ids,
            self.hard_speed,
            self.cos_tip,
            self.bounce_s,
            dt_s,
            self.touched[sl],
            self.in_contact[sl],
            self.air_after_touch_s[sl],
            f["contact_hard"][sl],
            f["impact_speed_m_s"][sl],
            f["contact_tip_over"][sl],
            f["contact_bounce"][sl],
        )

    def episode_fields(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        return {f: arr[rows].copy() for f, arr in self.fields.items()}
