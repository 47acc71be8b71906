"""Config section ``vision``: the deck's fiducial, the child's camera, the detector and the frame renderers.

One source for the marker and camera geometry: the MuJoCo model draws the deck texture and
places the child camera from here, the fast renderer projects with the same intrinsics, and the
detector (:mod:`skydock.autonomy.vision`) estimates the pose with the same marker size. Where
the paper gives a value (a QR-code fiducial, an OpenMV camera, "up to 30 fps") it is labelled;
everything else is skydock's choice and says so. Kept in its own module (like
:mod:`skydock.vehicles_config`) so the autonomy package can import it without the root config.
"""

from __future__ import annotations

from dataclasses import dataclass

from skydock.config_base import SEC_HW, param, section, validate_section

__all__ = [
    "FAMILIES",
    "RENDERERS",
    "CameraConfig",
    "DetectorConfig",
    "FiducialConfig",
    "RenderConfig",
    "VisionConfig",
]

FAMILIES: tuple[str, ...] = ("qr", "apriltag", "aruco")
RENDERERS: tuple[str, ...] = ("fast", "mujoco")


@dataclass(frozen=True)
class FiducialConfig:
    """The marker printed on the deck (``vision.fiducial.*``)."""

    family: str = param(
        "qr",
        unit="-",
        choices=FAMILIES,
        paper=SEC_HW,
        doc="Fiducial family: the paper's QR code, or AprilTag 36h11 / ArUco (OpenCV generates all three).",
    )
    marker_id: int = param(
        0, unit="-", lo=0, hi=586, doc="Tag ID (apriltag: 36h11 has 587; aruco: the dictionary's size)."
    )
    qr_text: str = param("skydock-deck-0", unit="-", doc="Payload of the QR code (the detector checks it).")
    aruco_dictionary: str = param(
        "DICT_4X4_50",
        unit="-",
        choices=("DICT_4X4_50", "DICT_5X5_50", "DICT_6X6_50", "DICT_ARUCO_ORIGINAL"),
        doc="OpenCV ArUco dictionary of the aruco family.",
    )
    size_m: float = param(
        0.40,
        unit="m",
        lo=0.02,
        hi=5.0,
        doc="Side of the marker's black square (QR: the symbol without its quiet zone; tags: the outer black "
        "border), the length the pose is scaled by. A choice: the largest square that leaves the 0.95 m deck a "
        "rim, so the marker stays decodable from the top of the terminal region at QVGA.",
    )
    quiet_zone_modules: int = param(
        2,
        unit="modules",
        lo=0,
        hi=8,
        doc="White margin around the symbol in modules (cells) of the code: QR asks for 4, a printed deck 2 "
        "(the white deck continues it).",
    )
    offset_x_m: float = param(
        0.0, unit="m", lo=-2.0, hi=2.0, doc="Marker centre on the deck, carrier body x (forward) from the deck centre."
    )
    offset_y_m: float = param(
        0.0, unit="m", lo=-2.0, hi=2.0, doc="Marker centre on the deck, carrier body y (left) from the deck centre."
    )
    yaw_deg: float = param(
        0.0, unit="deg", lo=-180.0, hi=180.0, doc="Marker rotation about the deck normal (0: top edge towards +x)."
    )
    texture_px: int = param(
        512, unit="px", lo=64, hi=4096, doc="Side of the generated marker texture (quiet zone included)."
    )

    def __post_init__(self) -> None:
        validate_section(self, "vision.fiducial.")


@dataclass(frozen=True)
class CameraConfig:
    """The child's downward camera (``vision.camera.*``): pinhole intrinsics in OpenCV's form, mount, exposure.

    Default: an OpenMV Cam H7 at QVGA with its standard 2.8 mm lens (about 70.8 x 55.6 deg), as the
    paper's child carries; square pixels, principal point at the centre, no distortion (the
    simulated lens is an ideal pinhole; a real camera's calibration replaces these, see
    ``docs/vision.md``). The camera axes follow OpenCV (x right, y down, z along the optical axis);
    mounted looking along the child's body -z with image x along body +x and image y along body -y.
    """

    width_px: int = param(320, unit="px", lo=16, hi=4096, paper=SEC_HW, doc="Image width (OpenMV QVGA).")
    height_px: int = param(240, unit="px", lo=16, hi=4096, paper=SEC_HW, doc="Image height (OpenMV QVGA).")
    fovy_deg: float = param(
        55.6,
        unit="deg",
        lo=5.0,
        hi=170.0,
        doc="Vertical field of view (OpenMV 2.8 mm lens on a 1/4 inch sensor); fx = fy from it (square pixels).",
    )
    position_z_B_m: float = param(
        -0.0685,
        unit="m",
        lo=-1.0,
        hi=1.0,
        doc="Camera optical centre along the child's body z from its centre of mass (under the hub, 5 mm below "
        "the body box of the rigid child).",
    )
    exposure_s: float = param(
        0.004,
        unit="s",
        lo=0.0,
        hi=0.1,
        doc="Exposure time: motion blur is the image motion during it (an outdoor auto-exposure of a few ms).",
    )
    read_noise_dn: float = param(
        2.0, unit="DN", lo=0.0, hi=64.0, doc="Gaussian read noise std per pixel (8-bit digital numbers)."
    )
    shot_noise_gain: float = param(
        0.05,
        unit="DN",
        lo=0.0,
        hi=10.0,
        doc="Shot noise: std = sqrt(gain x signal) DN (Poisson-like, signal-dependent).",
    )

    def __post_init__(self) -> None:
        validate_section(self, "vision.camera.")


@dataclass(frozen=True)
class DetectorConfig:
    """The fiducial detector and pose estimate (``vision.detector.*``)."""

    refine_corners: bool = param(True, unit="-", doc="Refine the four corners with cv2.cornerSubPix.")
    refine_window_px: int = param(
        5,
        unit="px",
        lo=1,
        hi=20,
        doc="Half-size of the corner refinement window, capped by the detector at 0.4 of a marker cell. Measured on "
        "50 noisy fast-rendered ArUco frames at 1 m: median rotation error 0.88 / 0.75 / 0.53 / 0.70 deg with 2 / 3 "
        "/ 5 / 7 px.",
    )
    apriltag_decimate: float = param(
        2.0,
        unit="1",
        lo=1.0,
        hi=8.0,
        doc="pupil-apriltags quad_decimate: quads are found on a 2x decimated image and their edges refined at full "
        "resolution. Measured on noisy QVGA frames (50 per height, tilts up to 10 deg): with quad_sigma 0.8 the same "
        "50/50 detections and median position error at 1, 2.5 and 3.5 m as full resolution (0.09, 0.23, 0.49 cm), "
        "5-8x faster (sensor noise makes full-resolution segmentation slow).",
    )
    apriltag_full_resolution_pass: bool = param(
        True,
        unit="-",
        doc="AprilTag: after the decimated pass finds the tag, read it again at full resolution in the crop around "
        "it for the corners (median rotation error at 1 m on near-frontal noisy QVGA frames 0.75 instead of 1.04 deg; "
        "detection 6.8 instead of 3.4 ms a frame).",
    )
    apriltag_quad_sigma: float = param(
        0.8,
        unit="px",
        lo=0.0,
        hi=5.0,
        doc="pupil-apriltags quad_sigma: Gaussian blur of the segmentation image against sensor noise (see "
        "apriltag_decimate; 0: none).",
    )
    qr_require_payload: bool = param(
        True,
        unit="-",
        doc="QR: a located code counts only when it decodes to vision.fiducial.qr_text (false: a located code "
        "whose payload cannot be read counts too, with its corners from the finder patterns: measured at QVGA "
        "with 0.7 px blur, the 0.40 m code is read in 22/30 frames at 1.5 m and 1/30 at 2 m but located in 30/30 "
        "and 28/30; any QR code, or a pattern like one, would then be taken for the deck).",
    )
    min_contrast_dn: float = param(
        16.0,
        unit="DN",
        lo=0.0,
        hi=255.0,
        doc="A frame whose brightest and darkest pixels differ by less than this is blank or saturated: no "
        "detection is tried.",
    )
    max_reprojection_px: float = param(
        2.0,
        unit="px",
        lo=0.1,
        hi=50.0,
        doc="A pose whose RMS corner reprojection error exceeds this is rejected (a wrong quad, not a marker).",
    )
    roi_margin: float = param(
        0.3,
        unit="1",
        lo=0.0,
        hi=10.0,
        doc="Simulation only (rendered marker in the loop): the detector reads the crop of the frame around where "
        "the marker projects, enlarged by this fraction of its size on each side (plus 8 px), with the camera "
        "matrix shifted to the crop, as an ROI tracker on the vehicle would; 0 reads whole frames. A speed choice: "
        "the detections are those of the whole frame and the pose agrees within 2 mm (tests/vision/test_in_loop.py; AprilTag "
        "reads 7x faster). QR frames are always read whole: OpenCV's QR detectors are not crop-invariant.",
    )
    processing_time_s: float = param(
        0.0,
        unit="s",
        lo=-1.0,
        hi=1.0,
        doc="Frame-to-measurement processing time added to a rendered frame's latency in simulation: a value >= 0 "
        "is used as given (deterministic runs); -1 uses the time measured per frame on this machine.",
    )

    def __post_init__(self) -> None:
        validate_section(self, "vision.detector.")


@dataclass(frozen=True)
class RenderConfig:
    """How simulated camera frames are formed (``vision.render.*``)."""

    renderer: str = param(
        "fast",
        unit="-",
        choices=RENDERERS,
        doc="fast: the planar deck drawn by the exact camera homography (campaigns); mujoco: MuJoCo's offscreen "
        "renderer with MUJOCO_GL=egl (about 20 frames/s here; the reference the fast path is checked against).",
    )
    deck_gray: float = param(0.85, unit="1", lo=0.0, hi=1.0, doc="Deck surface reflectance (white composite).")
    background_gray: float = param(
        0.35, unit="1", lo=0.0, hi=1.0, doc="What lies beyond the deck edge (the ground far below), mean reflectance."
    )
    illumination: float = param(
        1.0,
        unit="1",
        lo=0.0,
        hi=4.0,
        doc="Scene brightness relative to a nominal exposure (1: white paper at ~230 DN); > 1 saturates.",
    )
    blur_samples: int = param(
        5,
        unit="-",
        lo=1,
        hi=32,
        doc="Poses averaged over the exposure for motion blur (1: no blur, the mid-exposure frame). The fast "
        "renderer integrates an image motion that is a uniform translation (within 1 px) by one warp and a line "
        "convolution instead.",
    )
    legs_in_view: bool = param(
        True,
        unit="-",
        doc="Draw the child's landing legs and feet as occluders (rigid in the camera frame; with the default "
        "lens and rigid child they lie outside the field of view, a wider lens sees them in the corners).",
    )
    shadow_illumination: float = param(
        1.0,
        unit="1",
        lo=0.0,
        hi=1.0,
        doc="Fast renderer: illumination of the deck in the child's shadow (its body box projected straight down), "
        "relative to the lit deck. A choice: 1 (no shadow) matches skydock's MuJoCo renderer (flat ambient "
        "exposure); about 0.4 is MuJoCo's default scene lit from above with shadows (its headlight, ambient 0.1 + "
        "diffuse 0.4, remains where the directional light, diffuse 0.7, is blocked: 0.5 / 1.2).",
    )

    def __post_init__(self) -> None:
        validate_section(self, "vision.render.")


@dataclass(frozen=True)
class VisionConfig:
    """The vision pipeline: fiducial, camera, detector, renderer."""

    fiducial: FiducialConfig = section(FiducialConfig)
    camera: CameraConfig = section(CameraConfig)
    detector: DetectorConfig = section(DetectorConfig)
    render: RenderConfig = section(RenderConfig)
