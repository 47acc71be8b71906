"""The child camera's frames from MuJoCo's offscreen renderer: the reference the fast path is checked against.

One carrier/child pair of :func:`skydock.sim.rigid.model.build_mjcf` with its visual geoms
(the deck plate, the fiducial texture, the child's legs and body: the same code and config
as every MuJoCo world), rendered from ``child_cam0`` at ``vision.camera`` width x height.
:meth:`MujocoCameraRenderer.render` takes the camera pose in the deck frame D, levels the
carrier and places the child so that its camera has that pose (the mount of
:class:`~skydock.autonomy.vision.camera.CameraMount`), and returns the frame as grayscale
uint8, top row first.

Photometry (to match :mod:`skydock.vision.render`): one directional light straight down and an
ambient-only headlight (what lights the shadow), no specular highlights or reflections, so a level surface of reflectance r renders at
``r * vision.render.illumination * WHITE_DN`` DN, and at ``vision.render.shadow_illumination``
of that in the shadow of the child's body box, the one geom that casts a shadow (as in the fast
path: the arms', legs' and rotors' thin shadows are left out of both); the ground below the
deck is a uniform ``vision.render.background_gray``. Sites (the range-sensor markers) are hidden. Offscreen
OpenGL is EGL (``MUJOCO_GL=egl`` unless set), on Mesa's software rasteriser where there is no GPU.

The camera's intrinsics are ``CameraModel.from_config(vision.camera)``'s K in OpenCV's pixel
convention (pixel i centred on i): the model sets MuJoCo's principal offset for it, since a
MuJoCo camera without one has its optical axis at the pixel boundary (W/2, H/2), half a pixel
left of and above OpenCV's (W/2, H/2).
"""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np

from skydock.autonomy.vision.camera import CameraModel, CameraMount
from skydock.config import SkydockConfig
from skydock.errors import SkydockError

__all__ = ["WHITE_DN", "MujocoCameraRenderer"]

WHITE_DN = 230.0  # a white surface (reflectance 1) at illumination 1, 8-bit digital numbers
_NEAR_CLIP_M = 0.01  # the camera sees the deck from >= ~0.15 m (seated)
_SHADOW_HALF_WIDTH_M = 2.0  # shadows are drawn within +-this (x, y) of the deck centre (MuJoCo's shadow map square)


def _import_mujoco() -> Any:
    from skydock.mission.render import _import_mujoco as import_for_offscreen

    return import_for_offscreen()


class MujocoCameraRenderer:
    """Grayscale frames of the child camera rendered by MuJoCo (one pair, carrier level at the origin)."""

    def __init__(self, cfg: SkydockConfig) -> None:
        mujoco = _import_mujoco()
        from skydock.sim.rigid.model import build_mjcf, compile_mjcf
        from skydock.sim.rigid.vehicles import carrier_params, child_params

        self.cfg = cfg
        self._mujoco = mujoco
        vision = cfg.vision
        self.camera = CameraModel.from_config(vision.camera)
        self.mount = CameraMount.from_config(vision.camera, cfg.rigid_world.seated_com_height_m)
        carrier = carrier_params(cfg.rigid)
        xml = build_mjcf(
            1, carrier, child_params(cfg.rigid), cfg.rigid_world, cfg.timing.physics_dt_s, visuals=True, vision=vision
        )
        self.model = m = compile_mjcf(xml, vision)
        self.data = mujoco.MjData(m)
        mujoco.mj_kinematics(m, self.data)
        self._carrier_qpos = self.data.qpos[0:7]
        self._child_qpos = self.data.qpos[7:14]
        self._p_W_D = self.data.qpos[0:3] + np.array([0.0, 0.0, carrier.deck_height_m])  # carrier level at its cell
        self._carrier_qpos[3:] = (1.0, 0.0, 0.0, 0.0)
        self._camera_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "child_cam0")
        assert np.allclose(m.cam_pos[self._camera_id], self.mount.p_B_m), "child_cam0 sits at the mount's centre"
        self._light(m)
        w, h = self.camera.width, self.camera.height
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), w)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), h)
        m.vis.map.znear = _NEAR_CLIP_M / m.stat.extent
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0
        try:
            self._renderer = mujoco.Renderer(m, height=h, width=w)
        except Exception as exc:  # no EGL / OSMesa / display: MuJoCo raises several types here
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise SkydockError(
                f"MuJoCo offscreen rendering unavailable (MUJOCO_GL={_gl_name()}): {first}; "
                "use vision.render.renderer = fast"
            ) from None

    def _light(self, m: Any) -> None:
        """The fast path's exposure: light straight down, the child's body box its only shadow, no highlights.

        MuJoCo's shadow removes all of a light's contribution, its ambient term too, so the shadow's light
        is the headlight's ambient term: ``headlight ambient = shadow_illumination x level`` and the light's
        diffuse term the rest (the deck's normal is along the light); no specularity or reflection; a uniform
        ground.
        """
        mujoco = self._mujoco
        r = self.cfg.vision.render
        level = min(1.0, r.illumination * WHITE_DN / 255.0)
        m.light_dir[:] = (0.0, 0.0, -1.0)
        m.light_castshadow[:] = r.shadow_illumination < 1.0  # a shadow pass costs ~2x on a software rasteriser
        m.light_ambient[:] = 0.0
        m.light_diffuse[:] = level * (1.0 - r.shadow_illumination)
        m.light_specular[:] = 0.0
        m.vis.headlight.ambient[:] = level * r.shadow_illumination
        m.vis.headlight.diffuse[:] = 0.0
        m.vis.headlight.specular[:] = 0.0
        m.mat_specular[:] = 0.0
        m.mat_shininess[:] = 0.0
        m.mat_reflectance[:] = 0.0
        child = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "child0")
        hub = np.flatnonzero((m.geom_bodyid == child) & (m.geom_type == mujoco.mjtGeom.mjGEOM_BOX))
        assert hub.size == 1, "the child's one visual box is its body"
        m.geom_castshadow[:] = 0
        m.geom_castshadow[hub] = 1
        m.vis.map.shadowclip = _SHADOW_HALF_WIDTH_M / m.stat.extent  # the square around the deck that has shadows
        m.vis.quality.shadowsize = max(int(m.vis.quality.shadowsize), 2048)  # 2 mm texels
        ground = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ground")
        m.geom_matid[ground] = -1
        m.geom_rgba[ground] = (r.background_gray, r.background_gray, r.background_gray, 1.0)

    def place(self, R_D_C: np.ndarray, p_D_C_m: np.ndarray) -> None:
        """Put the child where its camera has the pose (``R_D_C``, ``p_D_C_m``) in the deck frame, carrier level."""
        mujoco = self._mujoco
        R_D_C = np.asarray(R_D_C, dtype=np.float64).reshape(3, 3)
        R_W_B = R_D_C @ self.mount.R_B_C.T  # deck level and unrotated: D and W share their axes
        p_W_com = self._p_W_D + np.asarray(p_D_C_m, dtype=np.float64).reshape(3) - R_W_B @ self.mount.p_B_m
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R_W_B).ravel())
        self._child_qpos[:3] = p_W_com
        self._child_qpos[3:] = quat
        mujoco.mj_forward(self.model, self.data)

    def render(self, R_D_C: np.ndarray, p_D_C_m: np.ndarray) -> np.ndarray:
        """(H, W) uint8 grayscale frame of the child camera at pose (``R_D_C``, ``p_D_C_m``), top row first."""
        self.place(R_D_C, p_D_C_m)
        self._renderer.update_scene(self.data, camera=self._camera_id, scene_option=self._option)
        rgb = self._renderer.render()  # (H, W, 3), already flipped to top row first
        # the scene is gray, so the channels agree; take the mean to stay exact under any colour weights
        return np.asarray(rgb.mean(axis=2).round(), dtype=np.uint8)

    def close(self) -> None:
        """Free the OpenGL context."""
        renderer = getattr(self, "_renderer", None)
        if renderer is not None:
            renderer.close()
            self._renderer = None

    def __del__(self) -> None:  # free the context before the model (garbage collection's order is arbitrary)
        with contextlib.suppress(Exception):  # at interpreter shutdown MuJoCo may be gone already
            self.close()

    def __enter__(self) -> MujocoCameraRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def fovy_deg(self) -> float:
        """The MuJoCo camera's vertical field of view (deg)."""
        return float(self.model.cam_fovy[self._camera_id])


def _gl_name() -> str:
    import os

    return os.environ.get("MUJOCO_GL", "")
