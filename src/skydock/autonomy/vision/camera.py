"""The child's camera: OpenCV pinhole intrinsics with distortion, its mount on the child, calibration files.

Frames: the camera frame follows OpenCV (x right, y down, z along the optical axis). The camera
looks along the child's body -z; image x is body +x and image y is body -y, so
``R_B_C = diag(1, -1, -1)`` (columns: the camera axes in body coordinates). MuJoCo's camera
with an identity orientation in the child body has exactly this view (it looks along its -z
with image up along its +y). Body frame B: the child's, origin at its centre of mass (ENU
world, z up, as everywhere in skydock).

Calibration files: OpenCV's own YAML/XML (``camera_matrix``, ``distortion_coefficients``,
``image_width``, ``image_height``, as written by OpenCV's calibration sample and
:meth:`CameraModel.save`) or JSON with the same keys.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from skydock.errors import SkydockError
from skydock.vision_config import CameraConfig

__all__ = ["R_B_C", "CameraModel", "CameraMount"]

R_B_C = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics: image size (px), camera matrix ``K`` (3, 3) and distortion ``dist`` (k1, k2, p1, p2, k3)."""

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray

    @classmethod
    def from_config(cls, cfg: CameraConfig) -> CameraModel:
        """The ideal pinhole of ``cfg``: fx = fy from the vertical field of view, centred principal point."""
        f = 0.5 * cfg.height_px / math.tan(math.radians(0.5 * cfg.fovy_deg))
        K = np.array([[f, 0.0, 0.5 * cfg.width_px], [0.0, f, 0.5 * cfg.height_px], [0.0, 0.0, 1.0]])
        return cls(int(cfg.width_px), int(cfg.height_px), K, np.zeros(5))

    @property
    def fovy_deg(self) -> float:
        return math.degrees(2.0 * math.atan(0.5 * self.height / self.K[1, 1]))

    @property
    def fovx_deg(self) -> float:
        return math.degrees(2.0 * math.atan(0.5 * self.width / self.K[0, 0]))

    def project(self, points_C_m: np.ndarray) -> np.ndarray:
        """(N, 2) pixel coordinates of camera-frame points (N, 3), m, with the lens distortion."""
        pts = np.asarray(points_C_m, dtype=np.float64).reshape(-1, 1, 3)
        px, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.K, self.dist)
        return px.reshape(-1, 2)

    @classmethod
    def load(cls, path: str | Path) -> CameraModel:
        """A calibration file (OpenCV YAML/XML or JSON); a bad file raises :class:`SkydockError` (one line)."""
        p = Path(path)
        if not p.is_file():
            raise SkydockError(f"calibration file {p}: not found")
        try:
            if p.suffix.lower() == ".json":
                data = json.loads(p.read_text())
                K = np.asarray(data["camera_matrix"], dtype=np.float64)
                dist = np.asarray(data.get("distortion_coefficients", np.zeros(5)), dtype=np.float64).ravel()
                width, height = int(data["image_width"]), int(data["image_height"])
            else:
                fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
                if not fs.isOpened():
                    raise ValueError("not an OpenCV YAML/XML file")
                K_node = fs.getNode("camera_matrix").mat()
                d = fs.getNode("distortion_coefficients").mat()
                width, height = int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())
                fs.release()
                if K_node is None:
                    raise ValueError("no camera_matrix")
                K = np.asarray(K_node, dtype=np.float64)
                dist = np.zeros(5) if d is None else np.asarray(d, dtype=np.float64).ravel()
        except (KeyError, ValueError, TypeError, cv2.error, json.JSONDecodeError) as exc:
            raise SkydockError(
                f"calibration file {p}: unreadable ({str(exc).splitlines()[0] if str(exc) else exc!r})"
            ) from None
        return cls.checked(K, dist, width, height, str(p))

    @classmethod
    def checked(cls, K: np.ndarray, dist: np.ndarray, width: int, height: int, where: str = "camera") -> CameraModel:
        """A model from raw arrays after checking their shapes and values (one-line :class:`SkydockError`)."""
        K = np.asarray(K, dtype=np.float64)
        dist = np.asarray(dist, dtype=np.float64).ravel()
        if K.shape != (3, 3):
            raise SkydockError(f"{where}: camera_matrix must be 3x3, got shape {K.shape}")
        if dist.size not in (4, 5, 8, 12, 14):
            raise SkydockError(f"{where}: distortion_coefficients must have 4, 5, 8, 12 or 14 values, got {dist.size}")
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist))):
            raise SkydockError(f"{where}: camera_matrix and distortion_coefficients must be finite")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[2, 2] - 1.0) > 1e-9 or K[1, 0] or K[2, 0] or K[2, 1]:
            raise SkydockError(f"{where}: camera_matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        if width < 1 or height < 1:
            raise SkydockError(f"{where}: image_width and image_height must be positive, got {width}x{height}")
        return cls(int(width), int(height), K, dist)

    def save(self, path: str | Path) -> None:
        """Write an OpenCV YAML (or, for a ``.json`` name, JSON) calibration file."""
        p = Path(path)
        if p.suffix.lower() == ".json":
            p.write_text(
                json.dumps(
                    {
                        "image_width": self.width,
                        "image_height": self.height,
                        "camera_matrix": self.K.tolist(),
                        "distortion_coefficients": self.dist.tolist(),
                    },
                    indent=1,
                )
            )
            return
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", self.width)
        fs.write("image_height", self.height)
        fs.write("camera_matrix", self.K)
        fs.write("distortion_coefficients", self.dist.reshape(1, -1))
        fs.release()


@dataclass(frozen=True)
class CameraMount:
    """Where the camera sits on the child: ``R_B_C`` (3, 3) and its optical centre ``p_B_m`` (3,) from the CoM.

    ``gear_below_com_m``: the child's landing-gear reference point (the foot bottoms, where
    skydock's relative state ``e = p_deck - p_gear`` starts) below its centre of mass along the
    world vertical, m (the rigid child's leg length plus foot radius).
    """

    R_B_C: np.ndarray
    p_B_m: np.ndarray
    gear_below_com_m: float

    @classmethod
    def from_config(cls, cfg: CameraConfig, gear_below_com_m: float) -> CameraMount:
        return cls(R_B_C.copy(), np.array([0.0, 0.0, cfg.position_z_B_m]), float(gear_below_com_m))


def camera_in_deck(
    R_W_B: np.ndarray, p_W_com_m: np.ndarray, R_W_D: np.ndarray, p_W_D_m: np.ndarray, mount: CameraMount
) -> tuple[np.ndarray, np.ndarray]:
    """The camera's pose in the deck frame D from the vehicles' poses in the world (batched or single).

    ``R_W_B`` (..., 3, 3) child attitude, ``p_W_com_m`` (..., 3) its centre of mass; ``R_W_D`` (..., 3, 3)
    and ``p_W_D_m`` (..., 3) the deck frame (carrier attitude, deck centre on its top surface).
    Returns ``R_D_C`` (..., 3, 3; columns: camera axes in D) and ``p_D_C_m`` (..., 3), the optical centre in D.
    """
    R_W_C = R_W_B @ mount.R_B_C
    p_W_C = p_W_com_m + np.einsum("...ij,j->...i", R_W_B, mount.p_B_m)
    R_D_W = np.swapaxes(R_W_D, -1, -2)
    return R_D_W @ R_W_C, np.einsum("...ij,...j->...i", R_D_W, p_W_C - p_W_D_m)
