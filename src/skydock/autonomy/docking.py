"""Dual docking verification q_dock = q_C and q_M with a dwell (paper, "Autonomous mission and docking verification").

* q_C (child side): the child's downward range reads its seated value, the terminal
  estimate puts it over the deck centre, and its RTK vertical speed relative to the
  broadcast carrier velocity is small.
* q_M (carrier side, independent): the carrier's upward range at the deck centre reads
  the seated child's underside, and the child state shared over the link (its RTK
  position, fresh) is over the deck at the seated height.

Recovery is accepted only when q_C and q_M have held *together* for ``dwell_s``; any
interruption restarts the dwell. Only then may the carrier start coupled descent.
"""

from __future__ import annotations

import math

import numpy as np

from skydock.mission.config import DockingConfig


def child_confirmation(
    range_m: np.ndarray,
    range_ok: np.ndarray,
    e_hat_xy_m: np.ndarray,
    v_rel_z_m_s: np.ndarray,
    seated_range_m: float,
    cfg: DockingConfig,
) -> np.ndarray:
    """q_C (N,) from the child's range (m), estimate (N, 2, deck minus child) and relative vertical speed (m/s)."""
    r = np.sqrt(e_hat_xy_m[:, 0] ** 2 + e_hat_xy_m[:, 1] ** 2)
    return (
        range_ok
        & (np.abs(range_m - seated_range_m) <= cfg.range_tolerance_m)
        & (r < cfg.planar_max_m)
        & (np.abs(v_rel_z_m_s) < cfg.vz_max_m_s)
    )


def carrier_confirmation(
    range_m: np.ndarray,
    range_ok: np.ndarray,
    p_child_shared_W: np.ndarray,
    v_child_shared_W: np.ndarray,
    shared_age_s: np.ndarray,
    p_deck_W: np.ndarray,
    v_deck_W: np.ndarray,
    seated_range_m: float,
    cfg: DockingConfig,
) -> np.ndarray:
    """q_M (N,) from the carrier's upward range and the child's shared RTK state (landing-gear point, ENU)."""
    d = p_child_shared_W - p_deck_W
    r = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    return (
        range_ok
        & (np.abs(range_m - seated_range_m) <= cfg.range_tolerance_m)
        & (shared_age_s <= cfg.shared_max_age_s)
        & (r < cfg.shared_planar_max_m)
        & (np.abs(d[:, 2]) < cfg.shared_height_tolerance_m)
        & (np.abs(v_child_shared_W[:, 2] - v_deck_W[:, 2]) < cfg.vz_max_m_s)
    )


class DockingVerifier:
    """Counts consecutive steps with q_C and q_M; ``verified`` once they span ``dwell_s``."""

    def __init__(self, n: int, cfg: DockingConfig, dt_s: float) -> None:
        # k consecutive true samples span (k - 1) dt; require at least dwell_s
        self.required_steps = math.ceil(cfg.dwell_s / dt_s - 1e-9) + 1
        self.held_steps = np.zeros(n, dtype=np.int64)
        self.dt = dt_s

    def reset(self, idx: np.ndarray) -> None:
        self.held_steps[idx] = 0

    def update(self, q_child: np.ndarray, q_carrier: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance rows where ``active``; returns (q_dock, verified), both (N,) bool."""
        q_dock = q_child & q_carrier & active
        self.held_steps = np.where(q_dock, self.held_steps + 1, 0)
        return q_dock, self.held_steps >= self.required_steps

    def held_s(self) -> np.ndarray:
        """(N,) how long q_dock has held, s (0 when it does not hold)."""
        return np.maximum(self.held_steps - 1, 0) * self.dt
