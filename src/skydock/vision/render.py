"""Fast camera renderer: the child camera's image of the planar deck by its exact homography.

The deck is a plane, so the pinhole image of a deck point ``(x, y, 0)`` in the deck frame D is
``pixel ~ K [r1 r2 t] (x, y, 1)`` with ``R_C_D = R_D_C^T`` (columns ``r1, r2``) and
``t = -R_C_D p_D_C``. One texture (built once) holds the deck: the fiducial of
:func:`~skydock.autonomy.vision.fiducial.marker_image` at :func:`~skydock.autonomy.vision.fiducial.marker_pose_deck`
on a disc of ``vehicles.deck_diameter_m`` with reflectance ``vision.render.deck_gray``, and
``vision.render.background_gray`` beyond it (the ground far below, flat). The texture's axes are
the marker's (x right, y up as printed), so the marker's cells are pasted texel for texel at any
``yaw_deg``. A frame is ``cv2.warpPerspective`` (bilinear) of the texture level with 1 to 2
texels per image pixel at the marker (along its more compressed axis): a ``cv2.pyrDown``
pyramid, so a distant marker is its pre-filtered image, not a moiré of nearest samples. Only
the bounding box of the texture's image is warped; the rest of the canvas is background.

Per frame, on the ideal pinhole canvas:

* rays that miss the deck plane in front of the camera (beyond the horizon, or a camera at or
  below the deck surface) see the background;
* the child's shadow: its body box projected along the light onto the deck, clipped to the
  disc, scales the deck's illumination by ``vision.render.shadow_illumination`` (the light is
  taken along the deck's -z: a carrier level enough that its tilt does not move the shadow);
* motion blur over the exposure: when the deck's image motion is a translation (to within
  1 px over the canvas, the usual case over a few ms), one warp at the mid-exposure pose
  convolved with the motion's line segment (the exposure integral); otherwise the average of
  ``vision.render.blur_samples`` warps at poses spread uniformly in time (midpoints of equal
  sub-intervals; positions linear, attitudes along the geodesic), fewer when the image moves
  less than a pixel per sample (at least 2). One warp at the mid-exposure
  pose with ``blur_samples = 1``, one at the given pose when no end pose is given. The child's
  shadow is not blurred on the convolution path (it moves with the camera).

Then lens distortion (``CameraModel.dist`` non-zero: the ideal canvas, made large enough, is
remapped to the distorted image with maps from ``cv2.undistortPointsIter``), the landing legs
and feet (rigid in the camera frame: a coverage mask computed once from exact ray-capsule
distances, 3 x 3 rays per pixel; the legs run from the hub's bottom centre, 5 mm above the
optical centre, so they are clipped at :data:`NEAR_CLIP_M`; with the default lens none is in
view),
photometry (gray level = reflectance x ``illumination`` x :data:`NOMINAL_WHITE_DN`, so an
illumination above about 1.1 saturates white) and, when a generator is given, sensor noise
(shot noise of std ``sqrt(shot_noise_gain x signal)`` and Gaussian read noise
``read_noise_dn``, one Gaussian draw per pixel, by a 2^16-entry inverse-CDF table: tails cut at
4.3 sigma), clipped to 0..255 and rounded to uint8.

Pixel coordinates are OpenCV's (integer values at pixel centres), the same as
:class:`~skydock.autonomy.vision.camera.CameraModel` and ``cv2.projectPoints``. Thread-safe:
nothing mutable is shared between calls (the recovery loop renders on worker threads).
"""

from __future__ import annotations

import copy
import functools
import math
from statistics import NormalDist
from typing import TYPE_CHECKING

import cv2
import numpy as np

from skydock.autonomy.vision.camera import R_B_C, CameraModel, CameraMount
from skydock.autonomy.vision.fiducial import marker_corners_M, marker_image, marker_pose_deck
from skydock.config import SkydockConfig

if TYPE_CHECKING:
    from skydock.sim.rigid.vehicles import VehicleParams

__all__ = ["FOOT_GRAY", "LEG_GRAY", "LEG_RADIUS_M", "NEAR_CLIP_M", "NOMINAL_WHITE_DN", "FastRenderer", "camera_pose"]

NOMINAL_WHITE_DN = 230.0  # gray level of reflectance 1 at illumination 1 (a nominal exposure, skydock's choice)
LEG_RADIUS_M = 0.006  # the leg capsules of skydock.sim.rigid.model
LEG_GRAY = 0.5  # reflectance of the legs: MuJoCo's default geom gray (model.py gives them no rgba)
FOOT_GRAY = 0.1  # reflectance of the feet: their rgba in skydock.sim.rigid.model
NEAR_CLIP_M = 0.01  # near clipping plane for the occluders (MuJoCo's default znear for a 1 m model)
_LEG_SUPERSAMPLE = 3  # rays per pixel side for the leg coverage mask
_MIN_LEVEL_PX = 16  # the coarsest pyramid level is at least this many texels across
_MAX_TEXTURE_PX = 4096  # the finest level at most this many texels across (the marker is resampled to fit)
_DISC_VERTICES = 64  # polygon of the deck disc the shadow is clipped to
_UNIFORM_SHIFT_TOL_PX = 1.0  # blur by one warp and a convolution when the image motion varies less than this


def _rotation_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return Rz @ Ry @ Rx


def camera_pose(
    x_m: float, y_m: float, z_m: float, roll_rad: float = 0.0, pitch_rad: float = 0.0, yaw_rad: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(R_D_C, p_D_C_m): a camera whose optical centre is at (x, y, z) in the deck frame D, on a child whose body
    has ZYX Euler angles (roll, pitch, yaw) relative to D; R_D_C = R_D_B @ R_B_C (R_B_C from autonomy.vision.camera).
    """
    return _rotation_zyx(roll_rad, pitch_rad, yaw_rad) @ R_B_C, np.array([x_m, y_m, z_m], dtype=np.float64)


def _undistort(pixels: np.ndarray, cam: CameraModel, P: np.ndarray | None) -> np.ndarray:
    """Ideal (undistorted) coordinates of distorted pixels (N, 1, 2): normalised, or pixels of ``P``.

    Iterated to convergence: ``cv2.undistortPoints``' default 5 iterations leave a strong lens
    tenths of a pixel off.
    """
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    eye = np.eye(3)
    return cv2.undistortPointsIter(pixels, cam.K, cam.dist, eye, eye if P is None else P, criteria)


def _adjugate(M: np.ndarray) -> np.ndarray:
    """Adjugate of a 3x3 matrix: its inverse times its determinant (enough for a homography, defined up to scale)."""
    (a, b, c), (d, e, f), (g, h, i) = M.tolist()
    return np.array(
        [
            [e * i - f * h, c * h - b * i, b * f - c * e],
            [f * g - d * i, a * i - c * g, c * d - a * f],
            [d * h - e * g, b * g - a * h, a * e - b * d],
        ]
    )


def interpolate_rotation(R0: np.ndarray, R1: np.ndarray, lam: float) -> np.ndarray:
    """The rotation a fraction ``lam`` along the geodesic from ``R0`` to ``R1`` (slerp)."""
    rvec, _ = cv2.Rodrigues(R0.T @ R1)
    step, _ = cv2.Rodrigues(lam * rvec)
    return R0 @ step


def _clip_polygon_near(points_C: np.ndarray, near_m: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a closed polygon (N, 3) in the camera frame to ``z >= near_m``."""
    out: list[np.ndarray] = []
    n = len(points_C)
    for k in range(n):
        a, b = points_C[k], points_C[(k + 1) % n]
        a_in, b_in = a[2] >= near_m, b[2] >= near_m
        if a_in:
            out.append(a)
        if a_in != b_in:
            out.append(a + (near_m - a[2]) / (b[2] - a[2]) * (b - a))
    return np.array(out).reshape(-1, 3)


def _clip_polygon_halfplane(points: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Clip a closed 2-D polygon (N, 2) to ``normal[0] x + normal[1] y + normal[2] >= 0``."""
    out: list[np.ndarray] = []
    n = len(points)
    side = points @ normal[:2] + normal[2]
    for k in range(n):
        j = (k + 1) % n
        if side[k] >= 0.0:
            out.append(points[k])
        if (side[k] >= 0.0) != (side[j] >= 0.0):
            out.append(points[k] + side[k] / (side[k] - side[j]) * (points[j] - points[k]))
    return np.array(out).reshape(-1, 2)


def _ray_segment_distance(rays: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each ray ``{s d, s >= 0}`` (unit d: (N, 3), from the origin) to the segment ``[a, b]``, m,
    and the ray parameter ``s`` of the closest point (inf where the segment lies behind the ray).

    ``dist^2(t) = |a + t u|^2 - (d . (a + t u))^2`` (u = b - a) is a convex quadratic in t, minimised in
    closed form and clipped to [0, 1]; a segment point behind the ray's origin is never the closest one of
    a segment that lies in front of the near plane.
    """
    u = b - a
    uu = float(u @ u)
    du = rays @ u
    da = rays @ a
    if uu > 0.0:
        den = uu - du * du
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(den > 1e-15 * uu, (da * du - float(u @ a)) / den, 0.0)
        t = np.clip(t, 0.0, 1.0)
    else:
        t = np.zeros(len(rays))
    s = da + t * du
    p2 = float(a @ a) + 2.0 * t * float(u @ a) + t * t * uu
    dist = np.sqrt(np.maximum(p2 - s * s, 0.0))
    behind = s < 0.0
    return np.where(behind, np.inf, dist), np.where(behind, np.inf, s)


class FastRenderer:
    """The child camera's frames of the deck, drawn by the exact homography of the deck plane.

    ``camera``: the intrinsics to render with (default ``CameraModel.from_config(cfg.vision.camera)``,
    an ideal pinhole; a calibration's model with distortion is rendered distorted). Attributes:
    ``camera``, ``mount`` (the camera on the child), ``cfg``.
    """

    def __init__(self, cfg: SkydockConfig, camera: CameraModel | None = None) -> None:
        from skydock.sim.rigid.vehicles import child_params

        self.cfg = cfg
        vision = cfg.vision
        self.camera = camera if camera is not None else CameraModel.from_config(vision.camera)
        self.mount = CameraMount.from_config(vision.camera, cfg.rigid_world.seated_com_height_m)
        render = vision.render
        self._white_dn = NOMINAL_WHITE_DN * render.illumination
        self._read_var = vision.camera.read_noise_dn**2
        self._shot_gain = vision.camera.shot_noise_gain
        self._blur_samples = int(render.blur_samples)
        self._background_u8 = float(round(255.0 * render.background_gray))

        self.R_D_M, self.p_D_M = marker_pose_deck(vision.fiducial)
        self._corners_D = (self.R_D_M @ marker_corners_M(vision.fiducial.size_m).T).T + self.p_D_M
        self._build_texture(cfg)
        self._build_canvas()
        self._K_canvas_inv = np.linalg.inv(self._K_canvas)
        self._build_shadow(cfg, child_params(cfg.rigid))
        self._build_legs(cfg, child_params(cfg.rigid))
        _normal_table()  # built once per process, here rather than in the first noisy frame

    # ------------------------------------------------------------------ precomputation

    def _build_texture(self, cfg: SkydockConfig) -> None:
        """The deck texture pyramid in marker axes, and each level's texel -> marker-plane affine."""
        mi = marker_image(cfg.vision.fiducial)
        marker = mi.image
        half = 0.5 * mi.side_m
        radius = 0.5 * cfg.vehicles.deck_diameter_m
        centre = (self.R_D_M.T @ (np.zeros(3) - self.p_D_M))[:2]  # the deck centre in marker coordinates
        xmin, xmax = min(centre[0] - radius, -half), max(centre[0] + radius, half)
        ymin, ymax = min(centre[1] - radius, -half), max(centre[1] + radius, half)
        extent_m = max(xmax - xmin, ymax - ymin)
        if extent_m / (mi.side_m / marker.shape[0]) > _MAX_TEXTURE_PX:  # a fine marker far off the deck centre
            side_px = max(8, int(_MAX_TEXTURE_PX * mi.side_m / extent_m))
            marker = cv2.resize(marker, (side_px, side_px), interpolation=cv2.INTER_AREA)
        n = marker.shape[0]
        texel = mi.side_m / n
        extent_px = extent_m / texel
        levels = max(0, math.floor(math.log2(max(extent_px, 1.0) / _MIN_LEVEL_PX)))
        pad = 2 + 2**levels  # background margin: every level's border stays background under pyrDown
        left = math.ceil((-half - xmin) / texel) + pad
        right = math.ceil((xmax - half) / texel) + pad
        top = math.ceil((ymax - half) / texel) + pad
        bottom = math.ceil((-half - ymin) / texel) + pad
        width, height = left + n + right, top + n + bottom
        x0 = -half + 0.5 * texel - left * texel  # marker-plane x of texel column 0 (centre)
        y0 = half - 0.5 * texel + top * texel  # marker-plane y of texel row 0 (rows go down, y up)
        xs = x0 + texel * np.arange(width)
        ys = y0 - texel * np.arange(height)
        dist = np.hypot(xs[None, :] - centre[0], ys[:, None] - centre[1])
        coverage = np.clip((radius - dist) / texel + 0.5, 0.0, 1.0)  # antialiased disc edge
        r = cfg.vision.render
        tex = r.background_gray + (r.deck_gray - r.background_gray) * coverage
        tex[top : top + n, left : left + n] = marker / 255.0
        level0 = np.clip(np.rint(255.0 * tex), 0, 255).astype(np.uint8)
        self._levels = [level0]
        for _ in range(levels):
            self._levels.append(cv2.pyrDown(self._levels[-1], borderType=cv2.BORDER_REPLICATE))
        # level-L pixel (j, i) is level-0 pixel (2^L j, 2^L i) (pyrDown's kernel is centred on the even pixels)
        A0 = np.array([[texel, 0.0, x0], [0.0, -texel, y0], [0.0, 0.0, 1.0]])
        self._M_from_level = [A0 @ np.diag([2.0**L, 2.0**L, 1.0]) for L in range(levels + 1)]
        self._deck_radius_m = radius

    def _build_canvas(self) -> None:
        """The ideal-pinhole canvas and, with lens distortion, the maps from it to the distorted image."""
        cam = self.camera
        self._remap: tuple[np.ndarray, np.ndarray] | None = None
        if not np.any(cam.dist):
            self._K_canvas = cam.K.copy()
            self._canvas_size = (cam.width, cam.height)
            return
        u, v = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
        pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        ideal = _undistort(pts, cam, cam.K).reshape(cam.height, cam.width, 2)
        ox = math.floor(float(ideal[..., 0].min())) - 2
        oy = math.floor(float(ideal[..., 1].min())) - 2
        w = math.ceil(float(ideal[..., 0].max())) + 3 - ox
        h = math.ceil(float(ideal[..., 1].max())) + 3 - oy
        self._K_canvas = cam.K.copy()
        self._K_canvas[0, 2] -= ox
        self._K_canvas[1, 2] -= oy
        self._canvas_size = (w, h)
        mx = (ideal[..., 0] - ox).astype(np.float32)
        my = (ideal[..., 1] - oy).astype(np.float32)
        self._remap = cv2.convertMaps(mx, my, cv2.CV_16SC2)

    def _build_shadow(self, cfg: SkydockConfig, child: VehicleParams) -> None:
        """The child's body box corners relative to the camera (body axes), and the deck disc polygon."""
        self._shadow_u8 = float(round(255.0 * cfg.vision.render.shadow_illumination))
        w, h = self._canvas_size
        self._full_light = np.full((h, w), 255, dtype=np.uint8)  # read only: the light of a sample without shadow
        centre = np.asarray(child.body_center_B_m, dtype=np.float64)
        size = np.asarray(child.body_size_m, dtype=np.float64)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        self._box_B = centre + 0.5 * signs * size - self.mount.p_B_m  # from the optical centre, body axes
        ang = 2.0 * np.pi * np.arange(_DISC_VERTICES) / _DISC_VERTICES
        # circumscribed polygon: the clipped shadow covers the disc out to its edge
        r = self._deck_radius_m / math.cos(math.pi / _DISC_VERTICES)
        self._disc_D = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1).astype(np.float32)

    def _build_legs(self, cfg: SkydockConfig, child: VehicleParams) -> None:
        """Coverage (H, W) of the landing legs and feet in the (distorted) image; None when none is in view."""
        self._leg_keep: np.ndarray | None = None
        self._leg_add: np.ndarray | None = None
        if not cfg.vision.render.legs_in_view:
            return
        g = cfg.rigid_world
        hub_bottom = float(child.body_center_B_m[2] - 0.5 * child.body_size_m[2])
        R_C_B = self.mount.R_B_C.T
        top_B = np.array([0.0, 0.0, hub_bottom])
        capsules: list[tuple[np.ndarray, np.ndarray, float, float]] = []  # (a, b, radius, gray), camera frame
        for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
            foot_B = np.array([sx * g.foot_offset_m, sy * g.foot_offset_m, -g.leg_length_m])
            foot_C = R_C_B @ (foot_B - self.mount.p_B_m)
            clipped = self._clip_segment(R_C_B @ (top_B - self.mount.p_B_m), foot_C)
            if clipped is not None:
                capsules.append((clipped[0], clipped[1], LEG_RADIUS_M, LEG_GRAY))
            if foot_C[2] >= NEAR_CLIP_M + g.foot_radius_m:
                capsules.append((foot_C, foot_C, g.foot_radius_m, FOOT_GRAY))
        cam = self.camera

        def unit_rays(u: np.ndarray, v: np.ndarray) -> np.ndarray:
            pts = np.stack([u, v], axis=1).reshape(-1, 1, 2)
            xy = _undistort(pts, cam, None).reshape(-1, 2)
            rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
            return rays / np.linalg.norm(rays, axis=1, keepdims=True)

        # pass 1, one ray per pixel centre: candidates within a pixel and a half of a capsule
        vv, uu = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float64)
        rays = unit_rays(uu.ravel(), vv.ravel())
        px_rad = 1.0 / min(float(cam.K[0, 0]), float(cam.K[1, 1]))  # angle of a pixel at the centre (the largest)
        near = np.zeros(len(rays), dtype=bool)
        for a, b, radius, _ in capsules:
            dist, s = _ray_segment_distance(rays, a, b)
            near |= dist < radius + 1.5 * px_rad * s
        flat = np.zeros(cam.width * cam.height, dtype=np.float32)
        flat_gray = np.zeros(cam.width * cam.height, dtype=np.float32)
        idx = np.flatnonzero(near)
        if len(idx):
            # pass 2: k x k rays per candidate pixel, coverage = the fraction that hits a capsule
            k = _LEG_SUPERSAMPLE
            offsets = (np.arange(k) + 0.5) / k - 0.5
            du, dv = (a.ravel() for a in np.meshgrid(offsets, offsets))
            sub = unit_rays((uu.ravel()[idx, None] + du).ravel(), (vv.ravel()[idx, None] + dv).ravel())
            # per ray the nearest capsule it hits gives its gray
            depth = np.full(len(sub), np.inf)
            gray = np.zeros(len(sub))
            for a, b, radius, g_ in capsules:
                dist, s = _ray_segment_distance(sub, a, b)
                nearer = (dist < radius) & (s < depth)
                depth[nearer] = s[nearer]
                gray[nearer] = g_
            hit = np.isfinite(depth)
            flat[idx] = hit.reshape(len(idx), k * k).mean(axis=1)
            flat_gray[idx] = gray.reshape(len(idx), k * k).mean(axis=1)
        coverage = flat.reshape(cam.height, cam.width)
        if not np.any(coverage):
            return
        self._leg_keep = 1.0 - coverage
        self._leg_add = flat_gray.reshape(cam.height, cam.width)  # sum of gray x coverage over the rays

    @staticmethod
    def _clip_segment(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The part of segment [a, b] (camera frame) in front of the near plane, or None."""
        if a[2] < NEAR_CLIP_M and b[2] < NEAR_CLIP_M:
            return None
        if a[2] < NEAR_CLIP_M:
            a = a + (NEAR_CLIP_M - a[2]) / (b[2] - a[2]) * (b - a)
        elif b[2] < NEAR_CLIP_M:
            b = b + (NEAR_CLIP_M - b[2]) / (a[2] - b[2]) * (a - b)
        return a, b

    @property
    def leg_coverage(self) -> np.ndarray:
        """(H, W) fraction of each pixel covered by the landing legs and feet (all zero when none is in view)."""
        if self._leg_keep is None:
            return np.zeros((self.camera.height, self.camera.width), dtype=np.float32)
        return 1.0 - self._leg_keep

    def photometric_variant(
        self,
        *,
        illumination: float | None = None,
        read_noise_dn: float | None = None,
        shot_noise_gain: float | None = None,
        shadow_illumination: float | None = None,
    ) -> FastRenderer:
        """A renderer sharing this one's geometry (texture, legs, lens) with other photometry (None: keep).

        Cheap (a shallow copy): for sweeps over lighting and noise, where a new renderer per condition
        would rebuild the texture and the leg mask. ``cfg`` stays this renderer's.
        """
        v = copy.copy(self)
        if illumination is not None:
            v._white_dn = NOMINAL_WHITE_DN * float(illumination)
        if read_noise_dn is not None:
            v._read_var = float(read_noise_dn) ** 2
        if shot_noise_gain is not None:
            v._shot_gain = float(shot_noise_gain)
        if shadow_illumination is not None:
            v._shadow_u8 = float(round(255.0 * float(shadow_illumination)))
        return v

    # ------------------------------------------------------------------ per frame

    def marker_in_frame(self, R_D_C: np.ndarray, p_D_C_m: np.ndarray) -> bool:
        """All four marker corners in front of the camera and inside the image (camera above the deck)."""
        p = np.asarray(p_D_C_m, dtype=np.float64)
        if p[2] <= 0.0:
            return False
        corners_C = (np.asarray(R_D_C, dtype=np.float64).T @ (self._corners_D - p).T).T
        if np.any(corners_C[:, 2] <= NEAR_CLIP_M):
            return False
        px = self.camera.project(corners_C)
        cam = self.camera
        return bool(
            np.all(px[:, 0] >= -0.5)
            and np.all(px[:, 0] <= cam.width - 0.5)
            and np.all(px[:, 1] >= -0.5)
            and np.all(px[:, 1] <= cam.height - 0.5)
        )

    def _marker_homography(self, R_D_C: np.ndarray, p_D_C: np.ndarray) -> np.ndarray:
        """Canvas pixel ~ H (x_M, y_M, 1) for points of the deck plane in marker coordinates."""
        R_C_D = R_D_C.T
        E = R_C_D @ self.R_D_M  # columns r1, r2 (r3 unused: the plane z_M = 0) ...
        E[:, 2] = R_C_D @ (self.p_D_M - p_D_C)  # ... and t
        return self._K_canvas @ E

    def _level(self, H_M: np.ndarray) -> int:
        """Pyramid level whose texels are about one canvas pixel (at the marker centre, else the image centre)."""
        G = _adjugate(H_M @ self._M_from_level[0])  # canvas pixel -> level-0 texel (up to scale)
        w, h = self._canvas_size
        for p in ((H_M @ np.array([0.0, 0.0, 1.0])), np.array([0.5 * w, 0.5 * h, 1.0])):
            if p[2] > 0.0:
                px = p / p[2]
                if 0.0 <= px[0] <= w and 0.0 <= px[1] <= h:
                    q = G @ px
                    if q[2] == 0.0:
                        continue
                    J = (G[:2, :2] * q[2] - np.outer(q[:2], G[2, :2])) / q[2] ** 2
                    rho = max(float(np.hypot(*J[:, 0])), float(np.hypot(*J[:, 1])))
                    if rho > 0.0 and math.isfinite(rho):
                        return int(np.clip(math.floor(math.log2(rho)), 0, len(self._levels) - 1))
        return 0

    def _deck_sample(
        self, R_D_C: np.ndarray, p_D_C: np.ndarray, level: int
    ) -> tuple[np.ndarray, np.ndarray | None, tuple[int, int, int, int]]:
        """One pose's canvas: deck reflectance x 255 (uint8), the shadow's illumination x 255 (uint8 or None) and
        the rectangle ``(x0, y0, x1, y1)`` outside which the canvas is background."""
        w, h = self._canvas_size
        if p_D_C[2] <= 0.0:  # at or below the deck surface: its top is not seen
            return np.full((h, w), self._background_u8, dtype=np.uint8), None, (0, 0, 0, 0)
        H_M = self._marker_homography(R_D_C, p_D_C)
        H = H_M @ self._M_from_level[level]
        texture = self._levels[level]
        # the texture's outline one texel out (bilinear support) in the canvas: all else is the border value
        th, tw = texture.shape
        outline = np.array([[-1.0, -1.0, 1.0], [tw, -1.0, 1.0], [tw, th, 1.0], [-1.0, th, 1.0]]) @ H.T
        x0, y0, x1, y1 = 0, 0, w, h
        if np.all(outline[:, 2] > 0.0):  # in front of the camera: its image is the quad's bounding box
            xy = outline[:, :2] / outline[:, 2:3]
            x0, y0 = max(0, math.floor(float(xy[:, 0].min()))), max(0, math.floor(float(xy[:, 1].min())))
            x1, y1 = min(w, math.ceil(float(xy[:, 0].max())) + 1), min(h, math.ceil(float(xy[:, 1].max())) + 1)
        if (x0, y0, x1, y1) == (0, 0, w, h):
            image = cv2.warpPerspective(
                texture,
                H,
                (w, h),
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=self._background_u8,
            )
        else:
            image = np.full((h, w), self._background_u8, dtype=np.uint8)
            if x1 > x0 and y1 > y0:
                shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
                image[y0:y1, x0:x1] = cv2.warpPerspective(
                    texture,
                    shift @ H,
                    (x1 - x0, y1 - y0),
                    flags=cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=self._background_u8,
                )
            else:
                x0, y0, x1, y1 = 0, 0, 0, 0
        # canvas pixels whose ray goes up (d_D z >= 0) do not meet the deck plane in front of the camera
        n = (R_D_C @ self._K_canvas_inv)[2]
        rect = np.array([[-1.0, -1.0], [w, -1.0], [w, h], [-1.0, h]])
        if np.any(rect @ n[:2] + n[2] >= 0.0):
            sky = _clip_polygon_halfplane(rect, n)
            if len(sky) >= 3:
                cv2.fillConvexPoly(image, np.rint(sky * 16).astype(np.int32), self._background_u8, cv2.LINE_8, 4)
        return image, self._shadow(R_D_C, p_D_C), (x0, y0, x1, y1)

    def _shadow(self, R_D_C: np.ndarray, p_D_C: np.ndarray) -> np.ndarray | None:
        """Illumination x 255 on the canvas with the child's shadow drawn in, or None (no shadow in view)."""
        if self._shadow_u8 >= 255.0:
            return None
        R_D_B = R_D_C @ self.mount.R_B_C.T
        box_D = (R_D_B @ self._box_B.T).T + p_D_C
        if np.all(box_D[:, 2] <= 0.0):
            return None
        hull = cv2.convexHull(box_D[:, :2].astype(np.float32))
        area, poly = cv2.intersectConvexConvex(hull, self._disc_D)
        if area <= 0.0 or poly is None:
            return None
        poly_D = np.concatenate([poly.reshape(-1, 2).astype(np.float64), np.zeros((len(poly), 1))], axis=1)
        poly_C = _clip_polygon_near((R_D_C.T @ (poly_D - p_D_C).T).T, NEAR_CLIP_M)
        if len(poly_C) < 3:
            return None
        px = (self._K_canvas @ poly_C.T).T
        px = px[:, :2] / px[:, 2:3]
        w, h = self._canvas_size
        if px[:, 0].max() < -1 or px[:, 1].max() < -1 or px[:, 0].min() > w or px[:, 1].min() > h:
            return None
        px = np.clip(px, -4.0 * (w + h), 4.0 * (w + h))  # keep fixed-point coordinates in range
        light = np.full((h, w), 255, dtype=np.uint8)
        cv2.fillConvexPoly(light, np.rint(px * 16).astype(np.int32), self._shadow_u8, cv2.LINE_AA, 4)
        return light

    def _image_motion(
        self, R0: np.ndarray, p0: np.ndarray, R1: np.ndarray, p1: np.ndarray
    ) -> tuple[np.ndarray | None, float]:
        """The deck's image motion over the exposure, from the canvas corners and centre: its mean (2,), px, when
        it is a translation of the whole canvas to within :data:`_UNIFORM_SHIFT_TOL_PX` (else None), and its
        largest magnitude, px (inf where a ray misses the deck plane)."""
        if p0[2] <= 0.0 or p1[2] <= 0.0:
            return None, math.inf
        w, h = self._canvas_size
        pts = np.array([[0.0, 0.0, 1.0], [w - 1.0, 0.0, 1.0], [w - 1.0, h - 1.0, 1.0], [0.0, h - 1.0, 1.0]])
        pts = np.vstack([pts, [0.5 * (w - 1.0), 0.5 * (h - 1.0), 1.0]])
        K_inv = self._K_canvas_inv
        for R in (R0, R1):
            if np.any(pts @ (R @ K_inv)[2] >= 0.0):  # a ray that misses the deck plane
                return None, math.inf
        H0 = self._marker_homography(R0, p0)
        adj = _adjugate(H0)
        det = float(adj[0] @ H0[:, 0])  # adj(H) H = det(H) I: the sign keeps in-front points at w > 0
        F = self._marker_homography(R1, p1) @ (adj if det > 0.0 else -adj)
        moved = pts @ F.T
        if np.any(moved[:, 2] <= 0.0):
            return None, math.inf
        shift = moved[:, :2] / moved[:, 2:3] - pts[:, :2]
        mean = shift.mean(axis=0)
        largest = float(np.max(np.hypot(*shift.T)))
        if float(np.max(np.hypot(*(shift - mean).T))) > _UNIFORM_SHIFT_TOL_PX:
            return None, largest
        return mean, largest

    def _shift_kernel(self, shift_px: np.ndarray) -> np.ndarray:
        """Correlation kernel of a uniform image motion ``shift_px`` over the exposure: its line segment, as
        bilinear splats at least 4 per pixel of motion (the exposure integral of the bilinear mid-exposure image)."""
        n = max(self._blur_samples, 4 * math.ceil(float(np.hypot(*shift_px))) + 1)
        offsets = ((np.arange(n) + 0.5) / n - 0.5)[:, None] * shift_px[None, :]  # about the mid-exposure image
        half = math.ceil(float(np.abs(offsets).max())) + 1
        kernel = np.zeros((2 * half + 1, 2 * half + 1), dtype=np.float32)
        for ox, oy in -offsets:  # sample k shows the mid image moved by +offset: it reads the pixel at -offset
            x, y = half + ox, half + oy
            x0, y0 = math.floor(x), math.floor(y)
            fx, fy = x - x0, y - y0
            kernel[y0, x0] += (1 - fx) * (1 - fy) / n
            kernel[y0, x0 + 1] += fx * (1 - fy) / n
            kernel[y0 + 1, x0] += (1 - fx) * fy / n
            kernel[y0 + 1, x0 + 1] += fx * fy / n
        return kernel

    def _reflectance(
        self, R0: np.ndarray, p0: np.ndarray, R1: np.ndarray | None, p1: np.ndarray | None
    ) -> tuple[np.ndarray, float]:
        """The canvas of the exposure and the factor that makes it reflectance x illumination: ``(image, scale)``,
        ``image`` uint8 (one sharp warp, no shadow) or float32."""
        if R1 is None or p1 is None:
            n, R_mid, p_mid = 1, R0, p0
        else:
            n = self._blur_samples
            R_mid, p_mid = interpolate_rotation(R0, R1, 0.5), 0.5 * (p0 + p1)
        level = self._level(self._marker_homography(R_mid, p_mid)) if p_mid[2] > 0.0 else 0
        shift: np.ndarray | None = None
        if n > 1 and R1 is not None and p1 is not None:
            shift, largest = self._image_motion(R0, p0, R1, p1)
            if shift is None:  # samples closer than a pixel apart change nothing visible
                n = max(2, min(n, math.ceil(largest)))
        if n == 1 or shift is not None:
            # one warp; a uniform image motion integrated over the exposure is a convolution
            deck, light, (x0, y0, x1, y1) = self._deck_sample(R_mid, p_mid, level)
            if shift is not None and float(np.hypot(*shift)) > 1e-3:
                kernel = self._shift_kernel(shift)
                blurred = np.full(deck.shape, self._background_u8, dtype=np.float32)
                m = kernel.shape[0] // 2 + 1  # beyond the deck's rectangle and this margin the canvas stays uniform
                h, w = deck.shape
                y0, y1, x0, x1 = max(0, y0 - m), min(h, y1 + m), max(0, x0 - m), min(w, x1 + m)
                if x1 > x0 and y1 > y0:
                    blurred[y0:y1, x0:x1] = cv2.filter2D(
                        deck[y0:y1, x0:x1], cv2.CV_32F, kernel, borderType=cv2.BORDER_REPLICATE
                    )
                deck = blurred
            if light is None:
                return deck, 1.0 / 255.0
            return np.multiply(deck, light, dtype=np.float32), 1.0 / (255.0 * 255.0)
        assert R1 is not None and p1 is not None
        fractions = (np.arange(n) + 0.5) / n
        poses = [(interpolate_rotation(R0, R1, float(s)), p0 + float(s) * (p1 - p0)) for s in fractions]
        samples = [self._deck_sample(R, p, level)[:2] for R, p in poses]
        shaded = any(light is not None for _, light in samples)
        w, h = self._canvas_size
        acc = np.zeros((h, w), dtype=np.float32)
        for image, light in samples:
            if shaded:
                cv2.accumulateProduct(image, self._full_light if light is None else light, acc)
            else:
                cv2.accumulate(image, acc)
        return acc, 1.0 / (255.0 * n * (255.0 if shaded else 1.0))

    def render(
        self,
        R_D_C: np.ndarray,
        p_D_C_m: np.ndarray,
        rng: np.random.Generator | None = None,
        R_D_C_end: np.ndarray | None = None,
        p_D_C_end_m: np.ndarray | None = None,
        window: tuple[int, int, int, int] | None = None,
    ) -> np.ndarray:
        """(H, W) uint8 gray frame of the camera at ``(R_D_C, p_D_C_m)`` (deck frame D) at the exposure start.

        ``R_D_C_end``, ``p_D_C_end_m``: the pose at the exposure end (motion blur; either may be
        omitted: that part of the pose does not change). ``rng`` None: no sensor noise (deterministic).
        ``window`` ``(x0, y0, x1, y1)`` px: only that part of the frame, ``(y1 - y0, x1 - x0)``, as a detector
        reading a region of interest sees it (the same optics; the sensor noise, drawn for the window's
        pixels only, is another draw of the same distribution than in the whole frame's crop).
        """
        R0 = np.asarray(R_D_C, dtype=np.float64)
        p0 = np.asarray(p_D_C_m, dtype=np.float64)
        R1: np.ndarray | None = None
        p1: np.ndarray | None = None
        if R_D_C_end is not None or p_D_C_end_m is not None:
            R1 = R0 if R_D_C_end is None else np.asarray(R_D_C_end, dtype=np.float64)
            p1 = p0 if p_D_C_end_m is None else np.asarray(p_D_C_end_m, dtype=np.float64)
        image, scale = self._reflectance(R0, p0, R1, p1)
        if self._remap is not None:
            image = cv2.remap(image, self._remap[0], self._remap[1], cv2.INTER_LINEAR)
        leg_keep, leg_add = self._leg_keep, self._leg_add
        if window is not None:
            x0, y0, x1, y1 = window
            w, h = self.camera.width, self.camera.height
            if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
                raise ValueError(f"window {window} is not inside the {w}x{h} frame")
            image = image[y0:y1, x0:x1]
            if leg_keep is not None and leg_add is not None:
                leg_keep, leg_add = leg_keep[y0:y1, x0:x1], leg_add[y0:y1, x0:x1]
        to_dn = scale * self._white_dn
        if rng is None and leg_keep is None:
            return cv2.convertScaleAbs(image, alpha=to_dn)  # rounded to nearest and saturated at 255
        signal = np.multiply(image, np.float32(to_dn), dtype=np.float32)
        if leg_keep is not None and leg_add is not None:
            signal *= leg_keep
            signal += leg_add * np.float32(self._white_dn)
        if rng is not None:
            std = signal * np.float32(self._shot_gain)  # signal >= 0: reflectances are
            std += np.float32(self._read_var)
            np.sqrt(std, out=std)
            std *= _standard_normal(rng, signal.shape)
            signal += std
            np.maximum(signal, 0.0, out=signal)
        return cv2.convertScaleAbs(signal)  # rounded to nearest (ties to even) and saturated at 255


_NORMAL_LEVELS = 1 << 16


@functools.cache
def _normal_table() -> np.ndarray:
    """Quantiles of N(0, 1) at the midpoints of 2^16 equal-probability bins (float32)."""
    inv_cdf = NormalDist().inv_cdf
    return np.array([inv_cdf((k + 0.5) / _NORMAL_LEVELS) for k in range(_NORMAL_LEVELS)], dtype=np.float32)


def _standard_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """float32 N(0, 1) draws from ``rng`` by table inverse CDF (about 3x faster than its float32 normals).

    16-bit resolution: the tails are cut at 4.3 sigma and the variance is 1 to 1e-5.
    """
    index = rng.integers(0, _NORMAL_LEVELS, size=int(np.prod(shape)), dtype=np.uint16)
    return np.take(_normal_table(), index).reshape(shape)
