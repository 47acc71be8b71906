"""MJCF of the carrier/child pairs, generated from the config (MuJoCo's own XML).

One ``MjModel`` holds ``n_envs`` independent carrier/child pairs, laid out on a grid far
enough apart that they never touch, so one ``mj_step`` advances every environment (the
batched path; MuJoCo's broad phase skips the distant pairs). Per pair:

* ``carrier{i}``: free body, the hexarotor's mass and inertia; visual hub, arms and
  rotor discs; the recovery deck, a ``deck_diameter_m`` cylinder above the rotor plane
  (the only carrier geom that collides); a visual deck plate of reflectance
  ``vision.render.deck_gray``; the fiducial marker (below); an upward range-sensor site at
  the deck centre.
* ``child{i}``: free body, the quadrotor's mass and inertia; visual hub, arms, rotors
  and legs; four landing-leg feet (spheres, the only child geoms that collide, and only
  with the deck); the downward camera ``child_cam{i}`` and a downward range-sensor site.
* ``capture{i}``: a weld equality between the two bodies, inactive until capture.

``visuals=False`` leaves out every geom that neither collides nor has mass (hub, arms,
rotor discs, legs, deck plate, marker): the dynamics are the same, and with many pairs
``mj_step`` is ~40 % cheaper (MuJoCo still computes the pose and bounding box of every
geom). The world builds without them unless ``rigid_world.visual_geoms`` is on. The
integrator is ``rigid_world.integrator`` (semi-implicit Euler by default: no joint
damping, so nothing for an implicit integrator to do). The model has no passive
damping at all, so MuJoCo's damper stage is switched off (``<flag damper="disable"/>``,
identical results, ~6 % of ``mj_step``); contact and weld damping are constraint terms
and unaffected.

Marker and camera (one source: the ``vision`` config). The marker is the image of
:func:`skydock.autonomy.vision.fiducial.marker_image` (quiet zone included, ``side_m`` square)
as a 2-D texture on a thin visual box whose top face lies in the deck's top surface at
:func:`~skydock.autonomy.vision.fiducial.marker_pose_deck` (the visual deck plate is lowered
by the box's thickness so the two never z-fight; the collision deck is unchanged). The PNG is
not a file: :func:`mjcf_assets` gives it, to be passed to the compiler
(``mujoco.MjModel.from_xml_string(xml, assets=...)``, or :func:`compile_mjcf`). Without a
``vision`` config the marker is a procedural checker stand-in of the same size, so the XML
compiles on its own. ``child_cam{i}`` has the intrinsics of
``CameraModel.from_config(vision.camera)`` (focal length from ``vision.camera.fovy_deg``, principal
point, as MuJoCo's ``focalpixel`` / ``principalpixel``) and sits at the optical centre
``(0, 0, vision.camera.position_z_B_m)`` with the identity orientation: MuJoCo's camera looks
along its -z with image up its +y, which (rows top first) is OpenCV's ``R_B_C = diag(1, -1, -1)``
of :mod:`skydock.autonomy.vision.camera`.

Collision filter: deck ``contype=1, conaffinity=0``; feet ``contype=0, conaffinity=1``,
so feet touch decks and nothing else touches anything. Rotor thrust, drag, wake and gusts
are applied by the world as the free joints' generalized forces (``qfrc_applied``: world
force at the CoM, body-frame torque), which for these bodies (CoM at the body origin) is
the wrench ``xfrc_applied`` would apply.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from skydock.rotations import quat_from_rotmat
from skydock.sim.rigid.world_config import RigidWorldConfig
from skydock.vision_config import VisionConfig

if TYPE_CHECKING:
    from skydock.sim.rigid.vehicles import VehicleParams

MARKER_ASSET = "skydock_marker.png"  # name of the marker texture in the compiler's assets
MARKER_HALF_THICKNESS_M = 0.0005  # the marker box; the visual deck plate is lowered by its thickness


def _f(x: float) -> str:
    return f"{x:.6g}"


def _vec(v: np.ndarray | tuple[float, ...]) -> str:
    return " ".join(_f(float(a)) for a in v)


def _inertial(p: VehicleParams) -> str:
    J = p.inertia_B_kg_m2
    full = (J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2])
    return f'<inertial pos="0 0 0" mass="{_f(p.mass_kg)}" fullinertia="{_vec(full)}"/>'


def _vehicle_visuals(p: VehicleParams, rgba: str, visuals: bool) -> str:
    if not visuals:
        return ""
    hx, hy, hz = (0.5 * np.asarray(p.body_size_m)).tolist()
    cx, cy, cz = np.asarray(p.body_center_B_m).tolist()
    out = [
        f'<geom type="box" pos="{_vec((cx, cy, cz))}" size="{_vec((hx, hy, hz))}" rgba="{rgba}" '
        f'contype="0" conaffinity="0" mass="0" group="1"/>'
    ]
    radius = 0.5 * p.prop_diameter_m
    for x, y, z in np.asarray(p.rotor_pos_B_m):
        out.append(
            f'<geom type="capsule" fromto="0 0 0 {_f(x)} {_f(y)} {_f(z)}" size="{_f(0.02 if radius > 0.2 else 0.01)}" '
            f'rgba="0.2 0.2 0.2 1" contype="0" conaffinity="0" mass="0" group="1"/>'
        )
        out.append(
            f'<geom type="cylinder" pos="{_f(x)} {_f(y)} {_f(z + 0.01)}" size="{_f(radius)} 0.003" '
            f'rgba="0.6 0.6 0.6 0.35" contype="0" conaffinity="0" mass="0" group="2"/>'
        )
    return "\n        ".join(out)


CAMERA_PIXEL_PITCH_M = 1e-6  # nominal sensor pixel size: MuJoCo needs a sensor size, only the ratios matter


def _camera_intrinsics(vision: VisionConfig) -> str:
    """MJCF camera intrinsics equal to ``CameraModel.from_config(vision.camera)``'s K (OpenCV pixel centres).

    MuJoCo's principal offset moves the image content by minus the offset, from an optical axis at the
    pixel boundary (W/2, H/2), which is OpenCV's ((W - 1) / 2, (H - 1) / 2); hence the half pixel.
    """
    from skydock.autonomy.vision.camera import CameraModel

    cam = CameraModel.from_config(vision.camera)
    K, w, h = cam.K, cam.width, cam.height
    offset = (0.5 * (w - 1) - K[0, 2], 0.5 * (h - 1) - K[1, 2])
    return (
        f'resolution="{w} {h}" sensorsize="{_vec((w * CAMERA_PIXEL_PITCH_M, h * CAMERA_PIXEL_PITCH_M))}" '
        f'focalpixel="{K[0, 0]:.10g} {K[1, 1]:.10g}" principalpixel="{offset[0]:.10g} {offset[1]:.10g}"'
    )


def _marker_geom(i: int, deck_top_m: float, vision: VisionConfig, side_m: float) -> str:
    """The marker box: top face in the deck top at the marker pose, the texture's top edge along marker +y."""
    from skydock.autonomy.vision.fiducial import marker_pose_deck

    R_D_M, p_D_M = marker_pose_deck(vision.fiducial)
    quat = quat_from_rotmat(R_D_M)
    h = MARKER_HALF_THICKNESS_M
    pos = (p_D_M[0], p_D_M[1], deck_top_m - h)

    def exact(v: Any) -> str:  # the marker's geometry to round-off (it scales the measured pose)
        return " ".join(f"{float(a):.12g}" for a in v)

    return (
        f'<geom name="marker{i}" type="box" pos="{exact(pos)}" quat="{exact(quat)}" '
        f'size="{exact((0.5 * side_m, 0.5 * side_m, h))}" material="marker" '
        f'contype="0" conaffinity="0" mass="0" group="1"/>'
    )


def _pair_xml(
    i: int,
    origin: tuple[float, float, float],
    carrier: VehicleParams,
    child: VehicleParams,
    g: RigidWorldConfig,
    visuals: bool,
    vision: VisionConfig,
    marker_side_m: float,
    camera_intrinsics: str,
    ground_contact: bool = False,
) -> str:
    x0, y0, z0 = origin
    deck_top = carrier.deck_height_m
    deck_r = 0.5 * carrier.deck_diameter_m
    child_z = z0 + deck_top + g.seated_com_height_m + 1.0
    hub_bottom = float(child.body_center_B_m[2] - 0.5 * child.body_size_m[2])
    friction = f"{_f(g.foot_friction)} 0.01 0.001"
    solref = f"{_f(g.contact_timeconst_s)} 1"
    corners = ((1, 1), (-1, 1), (-1, -1), (1, -1))
    feet = "\n        ".join(
        f'<geom name="foot{i}_{k}" type="sphere" size="{_f(g.foot_radius_m)}" '
        f'pos="{_f(sx * g.foot_offset_m)} {_f(sy * g.foot_offset_m)} {_f(-g.leg_length_m)}" '
        f'contype="0" conaffinity="1" condim="3" friction="{friction}" solref="{solref}" mass="0" rgba="0.1 0.1 0.1 1"/>'
        for k, (sx, sy) in enumerate(corners)
    )
    legs = "\n        ".join(
        f'<geom type="capsule" fromto="0 0 {_f(hub_bottom)} {_f(sx * g.foot_offset_m)} {_f(sy * g.foot_offset_m)} '
        f'{_f(-g.leg_length_m)}" size="0.006" contype="0" conaffinity="0" mass="0" group="1"/>'
        for sx, sy in corners
        if visuals
    )
    gear = ""
    if ground_contact:  # carrier landing gear: feet that touch only the ground (the mission world)
        gear = "\n      ".join(
            f'<geom name="gear{i}_{k}" type="sphere" size="0.02" '
            f'pos="{_f(sx * g.carrier_gear_offset_m)} {_f(sy * g.carrier_gear_offset_m)} {_f(-g.carrier_gear_height_m)}" '
            f'contype="0" conaffinity="2" condim="3" friction="1 0.01 0.001" solref="0.02 1" mass="0" '
            f'rgba="0.1 0.1 0.1 1"/>'
            for k, (sx, sy) in enumerate(corners)
        )
        if visuals:
            gear += "\n      " + "\n      ".join(
                f'<geom type="capsule" fromto="0 0 0 {_f(sx * g.carrier_gear_offset_m)} '
                f'{_f(sy * g.carrier_gear_offset_m)} {_f(-g.carrier_gear_height_m)}" size="0.01" '
                f'contype="0" conaffinity="0" mass="0" rgba="0.2 0.2 0.2 1" group="1"/>'
                for sx, sy in corners
            )
    gray = _f(vision.render.deck_gray)
    plate_top = deck_top - 2.0 * MARKER_HALF_THICKNESS_M
    deck_visuals = (
        f"""<geom name="deck_plate{i}" type="cylinder" pos="0 0 {_f(plate_top - g.deck_plate_half_m)}"
            size="{_f(deck_r)} {_f(g.deck_plate_half_m)}" contype="0" conaffinity="0" mass="0"
            material="deck" rgba="{gray} {gray} {gray} 1"/>
      {_marker_geom(i, deck_top, vision, marker_side_m)}"""
        if visuals
        else ""
    )
    return f"""
    <body name="carrier{i}" pos="{_f(x0)} {_f(y0)} {_f(z0)}">
      <freejoint name="carrier{i}_free"/>
      {_inertial(carrier)}
        {_vehicle_visuals(carrier, "0.3 0.3 0.35 1", visuals)}
      <geom name="deck{i}" type="cylinder" pos="0 0 {_f(deck_top - g.deck_collision_half_m)}"
            size="{_f(deck_r)} {_f(g.deck_collision_half_m)}" contype="1" conaffinity="0" condim="3"
            friction="{friction}" solref="{solref}" mass="0" rgba="0.85 0.85 0.85 0" group="3"/>
      {deck_visuals}
      {gear}
      <site name="carrier_range{i}" pos="0 0 {_f(deck_top)}" size="0.01"/>
    </body>
    <body name="child{i}" pos="{_f(x0)} {_f(y0)} {_f(child_z)}">
      <freejoint name="child{i}_free"/>
      {_inertial(child)}
        {_vehicle_visuals(child, "0.8 0.35 0.1 1", visuals)}
        {legs}
        {feet}
      <camera name="child_cam{i}" pos="0 0 {_f(vision.camera.position_z_B_m)}" {camera_intrinsics}/>
      <site name="child_range{i}" pos="0 0 {_f(hub_bottom)}" size="0.01" euler="180 0 0"/>
    </body>"""


def build_mjcf(
    n_envs: int,
    carrier: VehicleParams,
    child: VehicleParams,
    world: RigidWorldConfig | None = None,
    physics_dt_s: float = 0.004,
    *,
    visuals: bool = True,
    ground_contact: bool = False,
    spacing_m: float | None = None,
    altitude_m: float | None = None,
    cells_xy: np.ndarray | None = None,
    vision: VisionConfig | None = None,
) -> str:
    """MJCF text for ``n_envs`` pairs (carrier CoM at ``world.altitude_m``, child 1 m above its seat).

    ``visuals=False`` omits the non-colliding, massless visual geoms (same dynamics, cheaper ``mj_step``).
    ``ground_contact=True`` (the mission world) gives the carrier landing-gear feet and makes the ground
    plane collide with them (``contype=2``; gear ``conaffinity=2``; the child's feet still touch only decks).
    ``spacing_m`` / ``altitude_m`` override the world config's grid spacing and carrier start altitude.
    ``cells_xy`` (n_envs, 2) places the pairs (their carriers' start x, y, m) instead of the square grid of
    ``spacing_m`` (a shard of a larger world keeps its pairs' cells).
    ``vision`` places the child camera and draws the deck and its fiducial; with visuals on, the XML then
    names the marker texture :data:`MARKER_ASSET`, which the compiler reads from :func:`mjcf_assets`
    (see :func:`compile_mjcf`). ``None``: the default camera and a procedural checker stand-in for the
    marker (the XML compiles on its own).
    """
    g = world or RigidWorldConfig()
    vis = vision or VisionConfig()
    if visuals and vision is not None:
        from skydock.autonomy.vision.fiducial import marker_image

        marker_side = marker_image(vision.fiducial).side_m
        marker_texture = f'<texture name="marker_tex" type="2d" file="{MARKER_ASSET}" colorspace="linear"/>'
        marker_repeat = "1 1"
    else:  # a checker of the marker's side: no asset needed
        marker_side = vis.fiducial.size_m
        marker_texture = (
            '<texture name="marker_tex" type="2d" builtin="checker" rgb1="0 0 0" rgb2="1 1 1" width="64" height="64"/>'
        )
        marker_repeat = "3 3"
    spacing = g.spacing_m if spacing_m is None else spacing_m
    alt = g.altitude_m if altitude_m is None else altitude_m
    side = int(np.ceil(np.sqrt(n_envs)))
    if cells_xy is None:
        cells = [(spacing * (i % side), spacing * (i // side)) for i in range(n_envs)]
        extent = spacing * side
    else:
        xy = np.asarray(cells_xy, dtype=np.float64).reshape(n_envs, 2)
        cells = [(float(x), float(y)) for x, y in xy]
        extent = float(np.abs(xy).max()) + spacing
    intrinsics = _camera_intrinsics(vis)
    pairs = "".join(
        _pair_xml(i, (x, y, alt), carrier, child, g, visuals, vis, marker_side, intrinsics, ground_contact)
        for i, (x, y) in enumerate(cells)
    )
    welds = "\n    ".join(
        f'<weld name="capture{i}" body1="carrier{i}" body2="child{i}" active="false"/>' for i in range(n_envs)
    )
    return f"""<mujoco model="skydock_pairs">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="{_f(physics_dt_s)}" gravity="0 0 -9.80665" integrator="{g.integrator}">
    <flag damper="disable"/>
  </option>
  <visual><global offwidth="640" offheight="480"/><quality shadowsize="2048"/></visual>
  <asset>
    {marker_texture}
    <material name="marker" texture="marker_tex" texrepeat="{marker_repeat}" specular="0" shininess="0" reflectance="0"/>
    <material name="deck" specular="0" shininess="0" reflectance="0"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.45 0.3" rgb2="0.3 0.4 0.27" width="256" height="256"/>
    <material name="ground" texture="grid" texrepeat="{_f(extent / 4)} {_f(extent / 4)}"/>
  </asset>
  <worldbody>
    <light pos="0 0 50" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" pos="0 0 0" size="{_f(extent + 50)} {_f(extent + 50)} 0.1" material="ground" contype="{2 if ground_contact else 0}" conaffinity="0"/>
    {pairs}
  </worldbody>
  <equality>
    {welds}
  </equality>
</mujoco>
"""


def mjcf_assets(vision: VisionConfig) -> dict[str, bytes]:
    """The compiler assets of :func:`build_mjcf`'s XML with ``vision``: the marker texture as a PNG (3-channel)."""
    import cv2

    from skydock.autonomy.vision.fiducial import marker_image

    image = marker_image(vision.fiducial).image
    ok, png = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_GRAY2BGR))
    assert ok, "OpenCV encodes a uint8 image as PNG"
    return {MARKER_ASSET: png.tobytes()}


def compile_mjcf(xml: str, vision: VisionConfig | None = None) -> Any:
    """``mujoco.MjModel`` of :func:`build_mjcf`'s XML, with the marker asset of ``vision`` (None: no assets)."""
    import mujoco

    return mujoco.MjModel.from_xml_string(xml, assets=None if vision is None else mjcf_assets(vision))
