"""The deck's fiducial marker: its image (generated with OpenCV) and its geometry on the deck.

Marker frame M: origin at the centre of the black square, x to the right of the printed image,
y towards its top edge, z out of the deck (towards a camera above it). ``size_m`` is the side of
the black square (QR: the symbol without its quiet zone; AprilTag / ArUco: the outer black
border), which is what the pose is scaled by. The generated texture adds the quiet zone, so its
physical side is ``size_m * texture_side / symbol_side``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from skydock.errors import SkydockError
from skydock.vision_config import FiducialConfig

__all__ = ["MarkerImage", "marker_corners_M", "marker_image", "marker_pose_deck"]


@dataclass(frozen=True)
class MarkerImage:
    """A marker texture: ``image`` (S, S) uint8, 0 black / 255 white, and its physical side (m)."""

    image: np.ndarray
    side_m: float  # physical side of the whole texture, quiet zone included
    symbol_m: float  # side of the black square (the config's size_m)
    modules: int  # cells across the symbol (QR modules, tag bits incl. the black border)


def _symbol_bits(cfg: FiducialConfig) -> np.ndarray:
    """The symbol as a (m, m) array of 0 (black) / 1 (white) cells, without any quiet zone."""
    if cfg.family == "qr":
        img = cv2.QRCodeEncoder.create().encode(cfg.qr_text)
        if img is None or img.size == 0:
            raise SkydockError(f"vision.fiducial.qr_text {cfg.qr_text!r}: OpenCV cannot encode it as a QR code")
        ys, xs = np.nonzero(img < 128)
        sym = img[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]
        return (sym >= 128).astype(np.uint8)
    if cfg.family == "apriltag":
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    else:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, cfg.aruco_dictionary))
    n_ids = int(dictionary.bytesList.shape[0])
    if cfg.marker_id >= n_ids:
        raise SkydockError(
            f"vision.fiducial.marker_id = {cfg.marker_id}: the {cfg.family} dictionary has IDs 0..{n_ids - 1}"
        )
    m = int(dictionary.markerSize) + 2  # data bits plus the one-bit black border
    img = dictionary.generateImageMarker(cfg.marker_id, m, borderBits=1)
    return (img >= 128).astype(np.uint8)


def marker_image(cfg: FiducialConfig) -> MarkerImage:
    """The marker texture of ``cfg``: the symbol plus ``quiet_zone_modules`` white cells, ``texture_px`` wide.

    Cells are drawn with nearest-neighbour scaling, so edges are sharp at any size (the texture
    side is rounded down to a whole number of pixels per cell).
    """
    bits = _symbol_bits(cfg)
    m = bits.shape[0]
    q = cfg.quiet_zone_modules
    total = m + 2 * q
    per = max(1, cfg.texture_px // total)
    padded = np.ones((total, total), dtype=np.uint8)
    padded[q : q + m, q : q + m] = bits
    img = np.kron(padded, np.ones((per, per), dtype=np.uint8)) * 255
    return MarkerImage(image=img, side_m=cfg.size_m * total / m, symbol_m=cfg.size_m, modules=m)


def marker_corners_M(size_m: float) -> np.ndarray:
    """(4, 3) corners of the black square in the marker frame, in the order ``cv2.SOLVEPNP_IPPE_SQUARE`` needs.

    Top-left, top-right, bottom-right, bottom-left as the marker is printed (x right, y up).
    """
    h = 0.5 * size_m
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def marker_pose_deck(cfg: FiducialConfig) -> tuple[np.ndarray, np.ndarray]:
    """The marker frame in the deck frame D (carrier body axes, origin at the deck centre, z up).

    Returns ``R_D_M`` (3, 3; columns: the marker axes in D) and ``p_D_M`` (3,), m. With
    ``yaw_deg`` = 0 the printed top edge points along the carrier's +x: marker y = D x, marker
    x = -D y.
    """
    yaw = math.radians(cfg.yaw_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    y_m = np.array([c, s, 0.0])
    z_m = np.array([0.0, 0.0, 1.0])
    x_m = np.cross(y_m, z_m)
    return np.column_stack([x_m, y_m, z_m]), np.array([cfg.offset_x_m, cfg.offset_y_m, 0.0])
