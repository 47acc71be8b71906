"""The reference points the autonomy uses, from the body-origin position an autopilot reports.

PX4 reports each vehicle's body origin (its centre of mass in skydock's models) in
LOCAL_POSITION_NED / GLOBAL_POSITION_INT. The autonomy stack works with two other points, as
the simulated worlds define them (:mod:`skydock.sim.rigid.world`):

* the carrier's **deck centre** ``p_M``: the body origin plus the deck offset along the body z
  axis, ``p_M = p_B + R_W_B (0, 0, rigid.carrier.deck_height_m)``;
* the child's **landing-gear point** ``p_C``: the body origin minus the seated height along the
  world vertical, ``p_C = p_B - (0, 0, rigid_world.seated_com_height_m)`` (the simulator's
  definition, which the policy was trained with; so ``e = p_M - p_C`` is zero when the child
  sits on the centre of a level deck, whatever the child's attitude).

Frames: ``p_body_W`` in any world frame whose z axis is up (ENU; convert NED with
:func:`skydock.deploy.px4.ned_to_enu` first), ``R_W_B`` body FLU -> that frame. Batched over
leading axes. Imports no simulator (the companion runs it on the vehicle).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from skydock.config import SkydockConfig

__all__ = ["body_from_deck_centre", "body_from_gear", "deck_centre_from_body", "gear_from_body"]


def _deck_offset_B(cfg: SkydockConfig) -> np.ndarray:
    return np.array([0.0, 0.0, float(cfg.rigid.carrier.deck_height_m)])


def _seat_offset_W(cfg: SkydockConfig) -> np.ndarray:
    return np.array([0.0, 0.0, float(cfg.rigid_world.seated_com_height_m)])


def deck_centre_from_body(p_body_W: np.ndarray, R_W_B: np.ndarray, cfg: SkydockConfig) -> np.ndarray:
    """The carrier's deck centre (..., 3), m, from its body origin (..., 3) and attitude (..., 3, 3)."""
    p = np.asarray(p_body_W, dtype=np.float64)
    R = np.asarray(R_W_B, dtype=np.float64)
    out: np.ndarray = p + np.einsum("...ij,j->...i", R, _deck_offset_B(cfg))
    return out


def gear_from_body(p_body_W: np.ndarray, R_W_B: np.ndarray | None, cfg: SkydockConfig) -> np.ndarray:
    """The child's landing-gear point (..., 3), m, from its body origin (..., 3).

    ``R_W_B`` is accepted for symmetry with :func:`deck_centre_from_body` and not used: the point
    lies the seated height below the body origin along the world vertical (the simulator's
    definition, see the module docstring).
    """
    del R_W_B
    out: np.ndarray = np.asarray(p_body_W, dtype=np.float64) - _seat_offset_W(cfg)
    return out


def body_from_deck_centre(p_deck_W: np.ndarray, R_W_B: np.ndarray, cfg: SkydockConfig) -> np.ndarray:
    """Inverse of :func:`deck_centre_from_body`: the body origin that puts the deck centre at ``p_deck_W``."""
    p = np.asarray(p_deck_W, dtype=np.float64)
    out: np.ndarray = p - np.einsum("...ij,j->...i", np.asarray(R_W_B, dtype=np.float64), _deck_offset_B(cfg))
    return out


def body_from_gear(p_gear_W: np.ndarray, cfg: SkydockConfig) -> np.ndarray:
    """Inverse of :func:`gear_from_body`: the body origin of a child whose landing-gear point is ``p_gear_W``."""
    out: np.ndarray = np.asarray(p_gear_W, dtype=np.float64) + _seat_offset_W(cfg)
    return out
