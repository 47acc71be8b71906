"""The typed, frozen configuration tree of skydock.

Every number of the paper is a default here, written once, with its unit and the
paper section it comes from. Where the paper is silent the choice is marked
``paper="(choice)"`` and explained in ``doc``. The tree loads from TOML and takes
``key=value`` overrides; every value is validated against its allowed range, and a
bad key or value raises :class:`~skydock.errors.ConfigError` with one line that names
the key, the value and the allowed range.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from skydock.config_base import (
    CHOICE,
    SEC_FAIL,
    SEC_GATE,
    SEC_HW,
    SEC_OBS,
    SEC_PPO,
    SEC_SIM,
    _range_text,
    _type_hints,
    derived_from,
    get_value,
    iter_params,
    param,
    section,
    validate_section,
)
from skydock.controllers.mpc_config import MPCConfig
from skydock.deploy.config import DeployConfig
from skydock.errors import ConfigError
from skydock.evaluation.failure_classes import FailureClassConfig
from skydock.fieldlog.config import FieldLogConfig
from skydock.mission.config import MissionConfig
from skydock.sim.rigid.config import RigidConfig
from skydock.sim.rigid.world_config import RigidWorldConfig
from skydock.vehicles_config import VehiclesConfig
from skydock.vision_config import VisionConfig

T = TypeVar("T")

MARKER_MODELS: tuple[str, ...] = ("paper", "fitted", "rendered")


# --------------------------------------------------------------------------- timing


@dataclass(frozen=True)
class TimingConfig:
    """Simulation and control clocks."""

    physics_dt_s: float = param(0.004, unit="s", lo=1e-4, hi=0.02, paper=SEC_SIM, doc="Physics time step.")
    control_dt_s: float = param(
        0.05, unit="s", lo=0.01, hi=0.2, paper=SEC_SIM, doc="Navigation/control period (20 Hz)."
    )


# --------------------------------------------------------------------------- sensors


@dataclass(frozen=True)
class RTKConfig:
    """RTK-GNSS per vehicle: white Gaussian position and velocity noise."""

    sigma_horizontal_m: float = param(
        0.02, unit="m", lo=0.0, hi=5.0, paper=SEC_SIM, doc="Horizontal position noise std per axis."
    )
    sigma_vertical_m: float = param(0.04, unit="m", lo=0.0, hi=5.0, paper=SEC_SIM, doc="Vertical position noise std.")
    velocity_sigma_m_s: float = param(
        0.03,
        unit="m/s",
        lo=0.0,
        hi=2.0,
        doc="Velocity noise std per axis of each vehicle's navigation velocity (RTK/EKF); typical u-blox F9P figure.",
    )


@dataclass(frozen=True)
class RelativeBiasConfig:
    """Slowly varying bias of the RTK relative state (carrier minus child), per horizontal axis."""

    initial_sigma_m: float = param(
        0.03,
        unit="m",
        lo=0.0,
        hi=2.0,
        paper=SEC_PPO,
        doc="Std of the per-episode initial horizontal relative-state bias (paper: 'randomizes relative-state bias'; magnitude a choice).",
    )
    walk_sigma_m_sqrt_s: float = param(
        0.005,
        unit="m/sqrt(s)",
        lo=0.0,
        hi=1.0,
        doc="Random-walk intensity of the horizontal relative-state bias.",
    )
    vertical_initial_sigma_m: float = param(
        0.03, unit="m", lo=0.0, hi=2.0, doc="Std of the per-episode vertical relative-state bias."
    )


@dataclass(frozen=True)
class MarkerConfig:
    """Downward camera + fiducial detector on the child: frame rate, latency, dropout, noise, drifting bias, cone.

    Frames are captured at the detector's own rate (paper: "up to 30 fps"), decoupled from the
    20 Hz control step; each frame is delivered ``latency`` control steps after its capture and
    carries its capture time. Dropout probability and noise level are drawn per episode around
    the paper's nominal values (the paper's trainer "randomizes camera visibility and marker
    measurement noise").
    """

    latency_min_steps: int = param(
        1,
        unit="control steps",
        lo=0,
        hi=64,
        paper=SEC_SIM,
        doc="Smallest detection latency (sampled per episode).",
    )
    latency_max_steps: int = param(
        8,
        unit="control steps",
        lo=0,
        hi=64,
        paper=SEC_SIM,
        doc="Largest detection latency (1-8 steps = 50-400 ms).",
    )
    frame_rate_min_hz: float = param(
        20.0,
        unit="Hz",
        lo=1.0,
        hi=240.0,
        doc="Lowest detector frame rate (sampled per episode): an OpenMV QR detector at QVGA runs 20-30 fps "
        "depending on the scene; the paper gives only the upper value.",
    )
    frame_rate_max_hz: float = param(
        30.0,
        unit="Hz",
        lo=1.0,
        hi=240.0,
        paper=SEC_HW,
        doc="Highest detector frame rate ('QR-code fiducial detector at up to 30 fps').",
    )
    dropout_prob: float = param(
        0.15,
        unit="1",
        lo=0.0,
        hi=1.0,
        paper=SEC_SIM,
        doc="Nominal per-frame dropout probability (blur, partial occlusion).",
    )
    dropout_prob_spread: float = param(
        0.10,
        unit="1",
        lo=0.0,
        hi=1.0,
        doc="Per-episode dropout probability uniform in [nominal - spread, nominal + spread], clipped to [0, 1] "
        "(camera visibility randomised per episode; width a choice).",
    )
    noise_sigma_m: float = param(
        0.015,
        unit="m",
        lo=0.0,
        hi=1.0,
        paper=SEC_SIM,
        doc="Nominal additive Gaussian noise std of marker x-y.",
    )
    noise_sigma_spread: float = param(
        0.5,
        unit="1",
        lo=0.0,
        hi=1.0,
        doc="Per-episode noise std uniform in nominal x [1 - spread, 1 + spread] (measurement noise randomised "
        "per episode; width a choice).",
    )
    bias_walk_sigma_m_s: float = param(
        0.005,
        unit="m/s",
        lo=0.0,
        hi=1.0,
        paper=SEC_SIM,
        doc="Random walk of the marker x-y bias in the paper's unit (0.5 cm/s): each control step the bias "
        "moves by N(0, (sigma dt)^2) per axis, so after T seconds its std is sigma sqrt(T dt), which depends on "
        "the control period (the paper's 20 Hz; 0.35 cm after 10 s).",
    )
    bias_walk_sigma_m_sqrt_s: float = param(
        0.0,
        unit="m/sqrt(s)",
        lo=0.0,
        hi=1.0,
        doc="Optional extra diffusion of the marker bias, N(0, sigma^2 dt) per step (the earlier 0.5 cm/sqrt(s) "
        "reading of the paper's walk; off by default).",
    )
    fov_half_angle_deg: float = param(
        35.0,
        unit="deg",
        lo=1.0,
        hi=89.0,
        doc="Half-angle of the detection cone about the camera's down axis (OpenMV with its standard ~70 deg lens).",
    )
    max_range_m: float = param(6.0, unit="m", lo=0.1, hi=100.0, doc="Farthest distance at which the marker is decoded.")
    min_range_m: float = param(0.0, unit="m", lo=0.0, hi=10.0, doc="Nearest distance at which the marker is decoded.")
    camera_height_m: float = param(
        0.12,
        unit="m",
        lo=0.0,
        hi=2.0,
        doc="Camera's optical centre above the child's landing-gear reference point, along the body z axis "
        "(mounted under the body): the detection cone starts there, not at the feet.",
    )
    model: str = param(
        "paper",
        unit="-",
        choices=MARKER_MODELS,
        doc="Where marker measurements come from: paper (this statistical model with the paper's constants), "
        "fitted (the same model with the dropout, noise and bias fitted by skydock vision characterize, read "
        "from fitted_file), rendered (camera frames rendered from the simulated poses and read by the real "
        "detector, rigid world only; see docs/vision.md).",
    )
    fitted_file: str = param(
        "",
        unit="-",
        doc="Fitted marker model (JSON from skydock vision characterize) for model = fitted; empty: the shipped "
        "fit for vision.fiducial.family.",
    )


@dataclass(frozen=True)
class RangeSensorConfig:
    """1-D downward range sensor (LiDAR) on each vehicle."""

    noise_sigma_m: float = param(0.02, unit="m", lo=0.0, hi=1.0, paper=SEC_SIM, doc="Gaussian noise std.")
    dropout_prob: float = param(
        0.04, unit="1", lo=0.0, hi=1.0, paper=SEC_SIM, doc="Random dropout probability per sample."
    )
    max_range_m: float = param(12.0, unit="m", lo=0.1, hi=200.0, doc="Maximum range (TFmini-class LiDAR).")


@dataclass(frozen=True)
class TelemetryConfig:
    """Carrier-to-child state broadcast (used by the mission; in the terminal phase it gives v_M and tilt)."""

    carrier_velocity_sigma_m_s: float = param(
        0.03,
        unit="m/s",
        lo=0.0,
        hi=2.0,
        doc="Noise std of the broadcast carrier velocity per axis.",
    )
    carrier_tilt_sigma_deg: float = param(
        0.2, unit="deg", lo=0.0, hi=10.0, doc="Noise std of the broadcast carrier roll/pitch."
    )


@dataclass(frozen=True)
class SensorsConfig:
    """All sensor models."""

    rtk: RTKConfig = section(RTKConfig)
    relative_bias: RelativeBiasConfig = section(RelativeBiasConfig)
    marker: MarkerConfig = section(MarkerConfig)
    range: RangeSensorConfig = section(RangeSensorConfig)
    telemetry: TelemetryConfig = section(TelemetryConfig)


# --------------------------------------------------------------------------- disturbances


@dataclass(frozen=True)
class WakeConfig:
    """Carrier-wake surrogate s(r, h) = k_dw exp(-r^2 / (2 sigma_r^2)) exp(-h / h0)."""

    sigma_r_m: float = param(0.40, unit="m", lo=0.01, hi=10.0, paper=SEC_SIM, doc="Radial length scale.")
    h0_m: float = param(0.60, unit="m", lo=0.01, hi=10.0, paper=SEC_SIM, doc="Vertical decay length.")
    k_dw_min_n: float = param(
        0.5,
        unit="N",
        lo=0.0,
        hi=50.0,
        paper=SEC_SIM,
        doc="Lower bound of the per-episode gain k_dw.",
    )
    k_dw_max_n: float = param(
        2.0,
        unit="N",
        lo=0.0,
        hi=50.0,
        paper=SEC_SIM,
        doc="Upper bound of the per-episode gain k_dw.",
    )
    direction: str = param(
        "down",
        unit="-",
        choices=("down", "up"),
        doc="Direction of the wake force on the child: the carrier rotors' inflow draws air down through the region above the deck.",
    )
    lateral_fraction: float = param(
        0.25,
        unit="1",
        lo=0.0,
        hi=1.0,
        doc="Radial-outward force as a fraction of s(r,h): recirculation near the deck edge pushes the child off-centre.",
    )


@dataclass(frozen=True)
class GustConfig:
    """Ornstein-Uhlenbeck gust force per vehicle and axis."""

    sigma_max_n: float = param(
        1.5,
        unit="N",
        lo=0.0,
        hi=50.0,
        paper=SEC_SIM,
        doc="Stationary std at full curriculum difficulty ('standard deviation up to 1.5 N at full curriculum "
        "difficulty': read as the level at difficulty 1, scaled by the difficulty below it).",
    )
    level_min_fraction: float = param(
        1.0,
        unit="1",
        lo=0.0,
        hi=1.0,
        doc="Per-episode gust std uniform in [fraction, 1] x difficulty x sigma_max_n: 1 (default) is the paper's "
        "reading (every episode at the full level); 0 draws the level uniformly in [0, sigma_max_n] (the earlier reading).",
    )
    correlation_time_s: float = param(1.0, unit="s", lo=0.01, hi=100.0, doc="OU correlation time.")
    vertical_fraction: float = param(
        0.5, unit="1", lo=0.0, hi=1.0, doc="Vertical gust std as a fraction of the horizontal one."
    )


@dataclass(frozen=True)
class CarrierMotionConfig:
    """Carrier (deck) motion during the terminal phase: drift, acceleration and attitude."""

    deck_velocity_max_m_s: float = param(
        0.50,
        unit="m/s",
        lo=0.0,
        hi=10.0,
        paper=SEC_PPO,
        doc="Per-axis horizontal deck velocity, uniform in [-v, v].",
    )
    accel_sigma_m_s2: float = param(
        0.15,
        unit="m/s^2",
        lo=0.0,
        hi=10.0,
        paper=SEC_PPO,
        doc="Largest std of the carrier's random (OU) acceleration; per episode uniform in [0, this] x difficulty "
        "(paper: 'randomizes carrier acceleration'; magnitude a choice).",
    )
    accel_correlation_time_s: float = param(
        2.0, unit="s", lo=0.01, hi=100.0, doc="Correlation time of the carrier acceleration."
    )
    velocity_hold_time_s: float = param(
        3.0,
        unit="s",
        lo=0.1,
        hi=100.0,
        doc="The carrier's position hold pulls its velocity perturbation back with this time constant.",
    )
    vertical_velocity_sigma_m_s: float = param(
        0.03, unit="m/s", lo=0.0, hi=2.0, doc="Std of the carrier's altitude-hold velocity wander."
    )
    tilt_static_sigma_deg: float = param(
        2.0,
        unit="deg",
        lo=0.0,
        hi=30.0,
        paper=SEC_FAIL,
        doc="Std of the per-episode static roll/pitch (wind trim); half-normal magnitude, so tilts above 7 deg (class 2) are rare.",
    )
    tilt_osc_amplitude_max_deg: float = param(
        1.5,
        unit="deg",
        lo=0.0,
        hi=30.0,
        paper=SEC_FAIL,
        doc="Largest attitude oscillation amplitude.",
    )
    tilt_osc_freq_min_hz: float = param(
        2.0,
        unit="Hz",
        lo=0.0,
        hi=10.0,
        paper=SEC_FAIL,
        doc="Lowest attitude oscillation frequency.",
    )
    tilt_osc_freq_max_hz: float = param(
        5.0,
        unit="Hz",
        lo=0.0,
        hi=10.0,
        paper=SEC_FAIL,
        doc="Highest attitude oscillation frequency.",
    )


@dataclass(frozen=True)
class DisturbancesConfig:
    """Aerodynamic disturbance models."""

    wake: WakeConfig = section(WakeConfig)
    gust: GustConfig = section(GustConfig)


# --------------------------------------------------------------------------- episode


@dataclass(frozen=True)
class InitialConditionsConfig:
    """Initial-condition ranges of a terminal episode at full curriculum difficulty."""

    planar_radius_min_m: float = param(
        0.30,
        unit="m",
        lo=0.0,
        hi=20.0,
        paper=SEC_PPO,
        doc="Smallest initial planar child-to-deck radius.",
    )
    planar_radius_max_m: float = param(
        1.80, unit="m", lo=0.0, hi=20.0, paper=SEC_PPO, doc="Largest initial planar radius."
    )
    height_min_m: float = param(
        1.50,
        unit="m",
        lo=0.1,
        hi=50.0,
        paper=SEC_PPO,
        doc="Smallest initial height above the deck.",
    )
    height_max_m: float = param(
        3.50, unit="m", lo=0.1, hi=50.0, paper=SEC_PPO, doc="Largest initial height above the deck."
    )
    velocity_sigma_m_s: float = param(
        0.15,
        unit="m/s",
        lo=0.0,
        hi=5.0,
        paper=SEC_PPO,
        doc="Std of the initial child velocity (relative to the deck) per axis.",
    )
    time_constant_min_s: float = param(
        0.16,
        unit="s",
        lo=0.01,
        hi=5.0,
        paper=SEC_PPO,
        doc="Shortest velocity-response time constant.",
    )
    time_constant_max_s: float = param(
        0.32,
        unit="s",
        lo=0.01,
        hi=5.0,
        paper=SEC_PPO,
        doc="Longest velocity-response time constant.",
    )


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the paper's reward (Eq. reward)."""

    planar_error: float = param(1.50, unit="1/m", lo=0.0, hi=100.0, paper=SEC_PPO, doc="Weight of -r_xy.")
    planar_speed: float = param(0.32, unit="s/m", lo=0.0, hi=100.0, paper=SEC_PPO, doc="Weight of -v_xy.")
    height_error: float = param(0.30, unit="1/m", lo=0.0, hi=100.0, paper=SEC_PPO, doc="Weight of -|e_z|.")
    action_effort: float = param(0.018, unit="1", lo=0.0, hi=100.0, paper=SEC_PPO, doc="Weight of -||a||^2.")
    closing_rate: float = param(0.30, unit="s/m", lo=0.0, hi=100.0, paper=SEC_PPO, doc="Weight of +clip(rho, -1, 1).")
    visibility: float = param(0.08, unit="1", lo=0.0, hi=100.0, paper=SEC_PPO, doc="Weight of +s_V.")
    success_bonus: float = param(35.0, unit="1", lo=0.0, hi=1e4, paper=SEC_PPO, doc="Bonus at successful capture.")


@dataclass(frozen=True)
class SuccessConfig:
    """Capture envelope and episode-ending geometry."""

    planar_radius_max_m: float = param(0.16, unit="m", lo=0.0, hi=5.0, paper=SEC_PPO, doc="r_xy below this at capture.")
    planar_speed_max_m_s: float = param(
        0.28, unit="m/s", lo=0.0, hi=5.0, paper=SEC_PPO, doc="Relative v_xy below this at capture."
    )
    vertical_speed_max_m_s: float = param(
        0.35, unit="m/s", lo=0.0, hi=5.0, paper=SEC_PPO, doc="Relative |v_z| below this at capture."
    )
    seated_corridor_m: float = param(
        0.05,
        unit="m",
        lo=0.0,
        hi=1.0,
        doc="Seated-height corridor: capture is evaluated once the landing-gear gap to the deck is below this "
        "(the paper names the corridor but gives no height).",
    )
    abort_radius_m: float = param(
        3.0,
        unit="m",
        lo=0.1,
        hi=100.0,
        doc="Planar radius beyond which the child has left the recovery region.",
    )
    abort_height_m: float = param(
        6.0,
        unit="m",
        lo=0.1,
        hi=100.0,
        doc="Height above the deck beyond which the child has left the recovery region.",
    )


@dataclass(frozen=True)
class EpisodeConfig:
    """One terminal-recovery episode."""

    time_limit_s: float = param(
        20.0,
        unit="s",
        lo=0.5,
        hi=600.0,
        doc="Time limit of a terminal episode; docking must happen within it (the paper's failures are gate "
        "time-outs, but it gives no value). About twice a typical approach (median ~9 s for the teacher in "
        "MuJoCo); `skydock sweep --param time_limit_s=...` shows 6-20 s.",
    )
    tau_v_cap_s: float = param(
        2.0,
        unit="s",
        lo=0.1,
        hi=100.0,
        doc="Marker staleness tau_V saturates here in the observation (never-seen marker).",
    )


@dataclass(frozen=True)
class CurriculumConfig:
    """Curriculum difficulty in [0, 1]: scales initial spread and disturbance levels."""

    start_difficulty: float = param(0.0, unit="1", lo=0.0, hi=1.0, doc="Difficulty at the first PPO update.")
    ramp_fraction: float = param(
        0.45,
        unit="1",
        lo=0.0,
        hi=1.0,
        paper=SEC_PPO,
        doc="Fraction of PPO updates over which difficulty rises to 1.",
    )


# --------------------------------------------------------------------------- autonomy


@dataclass(frozen=True)
class ActionConfig:
    """Mapping of the normalised action to a carrier-relative velocity reference."""

    scale_xy_m_s: float = param(
        1.5,
        unit="m/s",
        lo=0.0,
        hi=20.0,
        paper=SEC_OBS,
        doc="Horizontal scale of diag(1.5, 1.5, 1.0).",
    )
    scale_z_m_s: float = param(
        1.0,
        unit="m/s",
        lo=0.0,
        hi=20.0,
        paper=SEC_OBS,
        doc="Vertical scale of diag(1.5, 1.5, 1.0).",
    )
    feedforward_carrier_velocity: bool = param(
        True,
        unit="-",
        doc="Add the broadcast carrier velocity to the commanded relative velocity (the command is carrier-relative).",
    )


@dataclass(frozen=True)
class EstimatorConfig:
    """RTK-vision relative-state estimator."""

    rtk_gain: float = param(
        0.35,
        unit="1",
        lo=0.0,
        hi=1.0,
        doc="Correction gain of the RTK relative-position filter (predicted with the relative velocity).",
    )
    marker_gain: float = param(
        0.5,
        unit="1",
        lo=0.0,
        hi=1.0,
        doc="Gain with which a new marker observation updates the vision offset on top of RTK.",
    )
    range_gain: float = param(
        0.5,
        unit="1",
        lo=0.0,
        hi=1.0,
        doc="Gain with which a valid range sample updates the vertical offset.",
    )
    range_gate_m: float = param(
        0.5,
        unit="m",
        lo=0.01,
        hi=10.0,
        doc="Range samples further than this from the RTK height are rejected (beam off the deck).",
    )
    latency_compensation: bool = param(
        False,
        unit="-",
        doc="skydock's improvement, off in the paper's configuration: compare a marker detection with the RTK "
        "estimate at its capture time (frames are time-stamped). Off, a delivered detection is compared with the "
        "current RTK estimate and the staleness (s_V, tau_V) is left to the policy, as in the paper.",
    )


@dataclass(frozen=True)
class GateConfig:
    """Deterministic safety gate: four conditions held for a dwell before descent."""

    r_gate_m: float = param(0.20, unit="m", lo=0.0, hi=5.0, paper=SEC_GATE, doc="Lateral alignment threshold.")
    tau_max_s: float = param(0.60, unit="s", lo=0.0, hi=10.0, paper=SEC_GATE, doc="Marker staleness threshold.")
    tilt_max_deg: float = param(
        8.0, unit="deg", lo=0.0, hi=45.0, paper=SEC_GATE, doc="Carrier roll and pitch threshold."
    )
    vz_max_m_s: float = param(
        0.35, unit="m/s", lo=0.0, hi=5.0, paper=SEC_GATE, doc="Vertical approach speed threshold."
    )
    vxy_max_m_s: float = param(
        0.30, unit="m/s", lo=0.0, hi=5.0, paper=SEC_GATE, doc="Lateral relative speed threshold."
    )
    dwell_s: float = param(
        0.30,
        unit="s",
        lo=0.0,
        hi=10.0,
        paper=SEC_GATE,
        doc="Time all conditions must hold before descent.",
    )
    gate_height_m: float = param(
        0.50,
        unit="m",
        lo=0.0,
        hi=10.0,
        doc="Gap above the deck below which descent needs gate authorisation; above it the child may descend freely to it.",
    )
    approach_gain_1_s: float = param(
        0.75,
        unit="1/s",
        lo=0.0,
        hi=20.0,
        doc="Above the gate height while closed, descent is limited to this gain times the gap to the hold height. "
        "0.75/s <= 1/(4 tau) for the slowest velocity response (tau = 0.32 s): the approach does not overshoot.",
    )
    hold_gain_1_s: float = param(
        2.0,
        unit="1/s",
        lo=0.0,
        hi=20.0,
        doc="While closed, a child pushed below its hold height (gust, wake) climbs back at this gain times the "
        "deficit: a stiff height hold (overshoot is upwards, away from the deck).",
    )
    hold_margin_m: float = param(
        0.10,
        unit="m",
        lo=0.0,
        hi=1.0,
        doc="While the gate is closed the child settles this far above the gate height (margin for the height "
        "estimate's error and the velocity loop's overshoot), so it never crosses the gate height unauthorised.",
    )
    descent_speed_max_m_s: float = param(
        0.20,
        unit="m/s",
        lo=0.01,
        hi=5.0,
        doc="Authorised descent is limited to this relative speed, whatever the policy commands: the gate bounds "
        "the touchdown speed below the 0.35 m/s capture limit with margin for the wake and gusts.",
    )
    speed_governor_kp: float = param(
        1.0,
        unit="1",
        lo=0.0,
        hi=20.0,
        doc="Proportional gain of the gate's descent-speed governor on the measured relative vertical speed "
        "below the allowed minimum (closed: the hold law's; open: -descent_speed_max).",
    )
    speed_governor_ki_1_s: float = param(
        4.0,
        unit="1/s",
        lo=0.0,
        hi=100.0,
        doc="Integral gain of the descent-speed governor: removes the steady sink that the wake and gusts cause "
        "through a velocity loop without integral action (damping ~0.9 with tau = 0.32 s).",
    )
    speed_governor_max_m_s: float = param(
        1.0,
        unit="m/s",
        lo=0.0,
        hi=10.0,
        doc="Largest upward correction of the governor's integral term (anti-windup).",
    )
    contact_height_m: float = param(
        0.12,
        unit="m",
        lo=0.0,
        hi=5.0,
        doc="Below this estimated gap the last part of the descent needs the contact conditions (estimated radius "
        "below contact_radius_m, lateral speed below contact_vxy_max_m_s), so no touchdown happens outside the "
        "capture envelope (r < 0.16 m, v_xy < 0.28 m/s); a pause there climbs back to this height.",
    )
    contact_radius_m: float = param(
        0.14,
        unit="m",
        lo=0.0,
        hi=5.0,
        doc="Estimated planar radius the contact conditions require (inside the 0.16 m capture radius, margin for "
        "the estimate's error).",
    )
    contact_motion_margin: float = param(
        1.0,
        unit="1",
        lo=0.0,
        hi=10.0,
        doc="In the contact conditions the estimated radius is enlarged by this times tau_V times the measured "
        "lateral speed: how far the child may have moved since the marker frame the estimate rests on.",
    )
    final_approach_height_m: float = param(
        0.0,
        unit="m",
        lo=0.0,
        hi=5.0,
        doc="Below this estimated gap the freshness condition is waived (a final approach on the estimate, as PX4 "
        "precision landing's PLD_FAPPR_ALT): a camera this close sees too little of a marker sized for the top of the "
        "terminal region. 0 (default): the paper's gate, freshness required down to the deck; with rendered vision "
        "a value of about the height where the marker leaves the view is needed (docs/vision.md).",
    )
    contact_vxy_max_m_s: float = param(
        0.25,
        unit="m/s",
        lo=0.0,
        hi=5.0,
        doc="Measured lateral relative speed the contact conditions require (inside the 0.28 m/s capture limit).",
    )


@dataclass(frozen=True)
class BlendConfig:
    """Lateral blend of the policy with a stabilising visual servo (rigid-body transfer)."""

    policy_weight: float = param(
        0.85,
        unit="1",
        lo=0.0,
        hi=1.0,
        paper=SEC_GATE,
        doc="Weight of the policy's lateral command.",
    )
    servo_gain_1_s: float = param(
        1.0, unit="1/s", lo=0.0, hi=20.0, doc="Visual-servo gain on the estimated lateral error."
    )


@dataclass(frozen=True)
class TeacherConfig:
    """Stabilising velocity-feedback teacher (the warm-start expert); hand-tuned on training seeds."""

    kp_xy_1_s: float = param(4.0, unit="1/s", lo=0.0, hi=20.0, doc="Lateral position gain.")
    kd_xy: float = param(
        2.0,
        unit="1",
        lo=0.0,
        hi=5.0,
        doc="Lateral relative-velocity damping: at least k_p times the largest marker latency (0.4 s), because "
        "without latency compensation the estimate lags by about that latency times the relative velocity "
        "(tuned in MuJoCo on training seeds at kp = 4 /s: kd 2.0 best of 1.5-3.0; kd 0.2 docks under half).",
    )
    vxy_max_m_s: float = param(1.2, unit="m/s", lo=0.0, hi=20.0, doc="Lateral relative speed limit.")
    descend_radius_m: float = param(
        0.12,
        unit="m",
        lo=0.0,
        hi=5.0,
        doc="Below the gate height, descend only while the estimated radius is inside this.",
    )
    funnel_slope: float = param(
        0.5,
        unit="m/m",
        lo=0.0,
        hi=10.0,
        doc="Above the gate height the allowed radius widens by this per metre of height.",
    )
    align_softness_m: float = param(
        0.02, unit="m", lo=1e-3, hi=1.0, doc="Width of the smooth (logistic) descent switch on the radius."
    )
    approach_descent_m_s: float = param(0.7, unit="m/s", lo=0.0, hi=5.0, doc="Descent speed above the gate height.")
    final_descent_m_s: float = param(0.2, unit="m/s", lo=0.0, hi=5.0, doc="Descent speed below the gate height.")
    height_gain_1_s: float = param(
        1.0, unit="1/s", lo=0.0, hi=20.0, doc="Height-proportional slowing near the gate height."
    )
    vertical_feedback: float = param(
        2.0, unit="1", lo=0.0, hi=10.0, doc="Gain on the vertical speed error: rejects the steady wake pull."
    )
    climb_gain_1_s: float = param(
        1.0,
        unit="1/s",
        lo=0.0,
        hi=20.0,
        doc="Misaligned below the gate height, climb back towards it at this gain times the height deficit.",
    )


@dataclass(frozen=True)
class PDConfig:
    """PD baseline: lateral PD on the estimate, scheduled descent. Gains are tuned in `skydock tune`."""

    kp_xy_1_s: float = param(1.0, unit="1/s", lo=0.0, hi=20.0, doc="Lateral proportional gain.")
    kd_xy: float = param(0.3, unit="1", lo=0.0, hi=5.0, doc="Lateral derivative gain (on relative velocity).")
    kp_z_1_s: float = param(0.8, unit="1/s", lo=0.0, hi=20.0, doc="Vertical proportional gain on the estimated gap.")
    vz_max_m_s: float = param(
        0.3, unit="m/s", lo=0.0, hi=5.0, doc="Descent speed limit (below the 0.35 m/s capture limit)."
    )
    descend_radius_m: float = param(0.3, unit="m", lo=0.0, hi=5.0, doc="Descend only within this estimated radius.")
    vz_min_m_s: float = param(
        0.1, unit="m/s", lo=0.0, hi=5.0, doc="Descent speed added to k_pz * gap so the child reaches the deck."
    )


@dataclass(frozen=True)
class AutonomyConfig:
    """The autonomy stack shared by every world."""

    action: ActionConfig = section(ActionConfig)
    estimator: EstimatorConfig = section(EstimatorConfig)
    gate: GateConfig = section(GateConfig)
    blend: BlendConfig = section(BlendConfig)
    teacher: TeacherConfig = section(TeacherConfig)
    pd: PDConfig = section(PDConfig)
    mpc: MPCConfig = section(MPCConfig)


# --------------------------------------------------------------------------- simulators


@dataclass(frozen=True)
class TerminalSimConfig:
    """Batched terminal-recovery simulator."""

    carrier_agl_m: float = param(
        7.6,
        unit="m",
        lo=0.5,
        hi=500.0,
        paper="Experiment 1",
        doc="Carrier height above ground: where the child's range beam misses the deck it reads the ground this far below.",
    )
    use_blend: bool = param(
        False,
        unit="-",
        paper=SEC_GATE,
        doc="Apply the 85/15 lateral blend in the surrogate. The paper uses it in its rigid-body (MuJoCo) "
        "implementation, where skydock applies it in training and evaluation alike (rigid_world.use_blend); the "
        "surrogate's first-order response needs no stabilising servo.",
    )
    prefetch_min_envs: int = param(
        1024,
        unit="envs",
        lo=1,
        hi=10**9,
        doc="From this batch size on, the next step's noise is drawn on a worker thread while the current step runs.",
    )
    gate_enabled: bool = param(True, unit="-", paper=SEC_GATE, doc="Supervise descent with the safety gate.")


# --------------------------------------------------------------------------- learning


@dataclass(frozen=True)
class BCConfig:
    """Behaviour-cloning warm start of the actor (and critic) from the teacher."""

    updates: int = param(350, unit="updates", lo=0, hi=100_000, paper=SEC_PPO, doc="Supervised updates of the actor.")
    batch_size: int = param(2048, unit="transitions", lo=16, hi=1_000_000, doc="Minibatch of one supervised update.")
    learning_rate: float = param(1e-3, unit="1", lo=1e-6, hi=1.0, doc="Adam learning rate of the warm start.")
    rounds: int = param(
        3,
        unit="rounds",
        lo=1,
        hi=100,
        doc="Data rounds (DAgger): round 0 rolls out the teacher, later rounds the student, always labelled by the teacher.",
    )
    envs_per_round: int = param(256, unit="envs", lo=1, hi=100_000, doc="Episodes collected per round (one per env).")
    value_updates: int = param(
        350,
        unit="updates",
        lo=0,
        hi=100_000,
        doc="Critic warm-start updates on the rollouts' discounted returns, so PPO's first advantages are informative.",
    )


@dataclass(frozen=True)
class PPOConfig:
    """PPO (stable-baselines3) with the paper's settings."""

    n_envs: int = param(128, unit="envs", lo=1, hi=100_000, paper=SEC_PPO, doc="Parallel environments.")
    n_steps: int = param(
        128, unit="steps", lo=1, hi=100_000, paper=SEC_PPO, doc="Rollout length per environment and update."
    )
    updates: int = param(
        24, unit="updates", lo=0, hi=100_000, paper=SEC_PPO, doc="PPO updates (24 x 128 x 128 = 393,216 transitions)."
    )
    epochs: int = param(4, unit="epochs", lo=1, hi=100, paper=SEC_PPO, doc="Epochs per update.")
    minibatch_size: int = param(2048, unit="transitions", lo=1, hi=10_000_000, paper=SEC_PPO, doc="Minibatch size.")
    learning_rate: float = param(8e-5, unit="1", lo=1e-8, hi=1.0, paper=SEC_PPO, doc="Adam learning rate.")
    gamma: float = param(0.992, unit="1", lo=0.0, hi=1.0, paper=SEC_PPO, doc="Discount.")
    gae_lambda: float = param(0.95, unit="1", lo=0.0, hi=1.0, paper=SEC_PPO, doc="GAE parameter.")
    clip_range: float = param(0.18, unit="1", lo=0.0, hi=1.0, paper=SEC_PPO, doc="Clipping parameter.")
    hidden_units: int = param(
        64, unit="units", lo=1, hi=4096, paper=SEC_PPO, doc="Units of each of the two tanh hidden layers."
    )
    log_std_init: float = param(
        -2.0,
        unit="1",
        lo=-10.0,
        hi=2.0,
        doc="Initial log std of the Gaussian head (normalised action); small, so exploration does not undo the warm start.",
    )
    ent_coef: float = param(0.0, unit="1", lo=0.0, hi=1.0, doc="Entropy bonus (SB3 default).")
    vf_coef: float = param(0.5, unit="1", lo=0.0, hi=10.0, doc="Value-loss weight (SB3 default).")
    max_grad_norm: float = param(0.5, unit="1", lo=0.0, hi=100.0, doc="Gradient clipping (SB3 default).")


@dataclass(frozen=True)
class TrainingConfig:
    """A training run: warm start, PPO, curriculum and checkpoint evaluation."""

    seed: int = param(
        0, unit="-", lo=0, hi=2**31 - 1, doc="Training seed (simulator streams in the training seed space, torch)."
    )
    world: str = param(
        "rigid",
        unit="-",
        choices=("rigid", "terminal"),
        paper=SEC_SIM,
        doc="World the warm start and PPO run in: the MuJoCo rigid-body world, as the paper ('All training and "
        "policy transfer take place inside a MuJoCo physics environment'), or the fast first-order surrogate.",
    )
    bc: BCConfig = section(BCConfig)
    ppo: PPOConfig = section(PPOConfig)
    checkpoint_episodes: int = param(
        256,
        unit="episodes",
        lo=0,
        hi=1_000_000,
        doc="Episodes of each deterministic checkpoint evaluation, on independent episodes at full difficulty "
        "(own seed space, not the held-out set; the paper evaluates checkpoints but gives no count).",
    )
    checkpoint_every: int = param(
        4,
        unit="updates",
        lo=1,
        hi=100_000,
        doc="Checkpoint evaluation after every this many PPO updates (and always after the warm start and the last update).",
    )
    bootstrap_time_limit: bool = param(
        False,
        unit="-",
        doc="Bootstrap PPO's value at the episode time limit. Off: the time limit is part of the task (a time-out "
        "is the paper's failure, docking must happen within it, and the normalised time t_n is observed), so a "
        "time-out ends the return (Pardo et al. 2018); on, it is treated as an arbitrary cut-off.",
    )
    select: str = param(
        "final",
        unit="-",
        choices=("best", "final"),
        doc="Policy kept: the final one (as the paper reports), or the best checkpoint success on independent episodes (ties go to the later one).",
    )
    torch_threads: int = param(
        1,
        unit="threads",
        lo=1,
        hi=256,
        doc="torch CPU threads; one is fastest for this small MLP on a shared 2-core machine.",
    )


@dataclass(frozen=True)
class TuningConfig:
    """Search of the PD baseline's gains (Optuna TPE) on tuning seeds at full difficulty."""

    world: str = param(
        "rigid",
        unit="-",
        choices=("rigid", "terminal"),
        doc="World the PD gains are tuned in: the same as the policy's training world (matched baseline).",
    )
    seed: int = param(0, unit="-", lo=0, hi=2**31 - 1, doc="Tuning seed (episodes in the tuning seed space; sampler).")
    trials: int = param(40, unit="trials", lo=1, hi=100_000, doc="Gain sets tried.")
    episodes_per_trial: int = param(
        100,
        unit="episodes",
        lo=1,
        hi=1_000_000,
        doc="Episodes per trial; trials x episodes is about the PPO run's episode count (same budget).",
    )


@dataclass(frozen=True)
class EvaluationConfig:
    """Held-out evaluation."""

    world: str = param(
        "rigid",
        unit="-",
        choices=("rigid", "terminal"),
        paper=SEC_SIM,
        doc="World of the held-out evaluation (the paper evaluates in MuJoCo); `skydock evaluate --world` overrides it.",
    )
    episodes: int = param(
        2000, unit="episodes", lo=1, hi=10_000_000, paper=SEC_PPO, doc="Held-out episodes per controller."
    )
    seed: int = param(
        0, unit="-", lo=0, hi=2**31 - 1, doc="Evaluation seed (held-out seed space, disjoint from training and tuning)."
    )
    difficulty: float = param(
        1.0, unit="1", lo=0.0, hi=1.0, paper=SEC_PPO, doc="Curriculum difficulty of the held-out episodes."
    )
    failure_classes: FailureClassConfig = section(FailureClassConfig)


# --------------------------------------------------------------------------- root


@dataclass(frozen=True)
class SkydockConfig:
    """Root of the config tree."""

    timing: TimingConfig = section(TimingConfig)
    vehicles: VehiclesConfig = section(VehiclesConfig)
    sensors: SensorsConfig = section(SensorsConfig)
    disturbances: DisturbancesConfig = section(DisturbancesConfig)
    carrier: CarrierMotionConfig = section(CarrierMotionConfig)
    initial: InitialConditionsConfig = section(InitialConditionsConfig)
    reward: RewardConfig = section(RewardConfig)
    success: SuccessConfig = section(SuccessConfig)
    episode: EpisodeConfig = section(EpisodeConfig)
    curriculum: CurriculumConfig = section(CurriculumConfig)
    autonomy: AutonomyConfig = section(AutonomyConfig)
    terminal: TerminalSimConfig = section(TerminalSimConfig)
    training: TrainingConfig = section(TrainingConfig)
    tuning: TuningConfig = section(TuningConfig)
    evaluation: EvaluationConfig = section(EvaluationConfig)
    fieldlog: FieldLogConfig = section(FieldLogConfig)
    rigid: RigidConfig = section(RigidConfig)
    rigid_world: RigidWorldConfig = section(RigidWorldConfig)
    mission: MissionConfig = section(MissionConfig)
    vision: VisionConfig = section(VisionConfig)
    deploy: DeployConfig = section(DeployConfig)

    def __post_init__(self) -> None:
        validate_section(self.vehicles, "vehicles.")  # the source of the derived leaves, checked first
        for f in dataclasses.fields(self):
            sub = getattr(self, f.name)
            filled = _fill_derived(sub, self)
            if filled is not sub:
                object.__setattr__(self, f.name, filled)
        validate(self)


def _fill_derived(obj: Any, root: Any) -> Any:
    """``obj`` with every derived leaf (:func:`~skydock.config_base.derived`) set from its source key in
    ``root``; the same object when nothing changes."""
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            new = _fill_derived(v, root)
            if new is not v:
                changes[f.name] = new
        else:
            source = derived_from(f)
            if source is not None:
                want = get_value(root, source)
                if want != v:
                    changes[f.name] = want
    return dataclasses.replace(obj, **changes) if changes else obj


# --------------------------------------------------------------------------- machinery

_CROSS_CHECKS: tuple[tuple[str, str], ...] = (
    ("sensors.marker.latency_min_steps", "sensors.marker.latency_max_steps"),
    ("sensors.marker.min_range_m", "sensors.marker.max_range_m"),
    ("sensors.marker.frame_rate_min_hz", "sensors.marker.frame_rate_max_hz"),
    ("autonomy.gate.contact_height_m", "autonomy.gate.gate_height_m"),
    ("disturbances.wake.k_dw_min_n", "disturbances.wake.k_dw_max_n"),
    ("carrier.tilt_osc_freq_min_hz", "carrier.tilt_osc_freq_max_hz"),
    ("initial.planar_radius_min_m", "initial.planar_radius_max_m"),
    ("initial.height_min_m", "initial.height_max_m"),
    ("initial.time_constant_min_s", "initial.time_constant_max_s"),
)

# The gate's contact limits must lie inside the capture envelope, or it could authorise an unsafe contact.
_STRICTLY_INSIDE: tuple[tuple[str, str], ...] = (
    ("autonomy.gate.contact_radius_m", "success.planar_radius_max_m"),
    ("autonomy.gate.contact_vxy_max_m_s", "success.planar_speed_max_m_s"),
    ("autonomy.gate.descent_speed_max_m_s", "success.vertical_speed_max_m_s"),
)

# The failure classes' touchdown limits are the capture envelope's.
_FAILURE_LIMITS: tuple[tuple[str, str], ...] = (
    ("evaluation.failure_classes.touchdown_vz_m_s", "success.vertical_speed_max_m_s"),
    ("evaluation.failure_classes.touchdown_r_m", "success.planar_radius_max_m"),
    ("evaluation.failure_classes.touchdown_vxy_m_s", "success.planar_speed_max_m_s"),
)


def validate(cfg: SkydockConfig) -> None:
    """Check every leaf's type and range, and the min <= max pairs."""
    validate_section(cfg)
    for lo_key, hi_key in _CROSS_CHECKS:
        lo_v, hi_v = get_value(cfg, lo_key), get_value(cfg, hi_key)
        if lo_v > hi_v:
            raise ConfigError(f"{lo_key} = {lo_v!r} must not exceed {hi_key} = {hi_v!r}")
    for in_key, env_key in _STRICTLY_INSIDE:
        in_v, env_v = get_value(cfg, in_key), get_value(cfg, env_key)
        if not in_v < env_v:
            raise ConfigError(
                f"{in_key} = {in_v!r} must be below {env_key} = {env_v!r} (the gate must not authorise a contact "
                "outside the capture envelope)"
            )
    for a_key, b_key in _FAILURE_LIMITS:
        a_v, b_v = get_value(cfg, a_key), get_value(cfg, b_key)
        if abs(a_v - b_v) > 1e-9 * max(1.0, abs(a_v)):
            raise ConfigError(f"{a_key} = {a_v!r} must equal {b_key} = {b_v!r} (the capture envelope); set both")


def _build(cls: type[T], data: Mapping[str, Any], prefix: str) -> T:
    """Build a (nested) dataclass from a mapping, naming unknown keys."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{prefix.rstrip('.') or '<root>'} must be a table, got {data!r}")
    hints = _type_hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for k, v in data.items():
        if k not in names or derived_from(names[k]) is not None:
            if k in names:
                source = derived_from(names[k])
                raise ConfigError(
                    f"{prefix}{k} is not a config key (any more): it is taken from {source}, the one source of "
                    f"the vehicle masses and deck; set {source} instead"
                )
            allowed = ", ".join(sorted(n for n, f in names.items() if derived_from(f) is None))
            raise ConfigError(f"unknown config key {prefix}{k}; allowed keys here: {allowed}")
        sub = hints[k]
        if dataclasses.is_dataclass(sub):
            kwargs[k] = _build(sub, v, f"{prefix}{k}.")  # type: ignore[arg-type]
        else:
            if sub is float and isinstance(v, int) and not isinstance(v, bool):
                v = float(v)
            kwargs[k] = v
    return cls(**kwargs)


def _tree_to_dict(obj: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = _tree_to_dict(v)
        elif derived_from(f) is None:
            out[f.name] = v
    return out


def to_dict(cfg: Any) -> dict[str, Any]:
    """The config as a nested plain dict of its keys (derived leaves left out: they are not keys)."""
    return _tree_to_dict(cfg)


def _parse_scalar(text: str) -> Any:
    """Parse an override value as TOML (numbers, booleans, quoted strings), else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_overrides(items: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """Turn ``["a.b=1", "c.d=true"]`` into a nested mapping."""
    nested: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like section.key=value")
        key, text = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ConfigError(f"override {item!r} has an empty key")
        node = nested
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r} conflicts with another override")
        node[parts[-1]] = _parse_scalar(text.strip())
    return nested


def _merge(base: dict[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in extra.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> SkydockConfig:
    """Load the config: built-in defaults, then a TOML file, then ``key=value`` overrides."""
    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"cannot read config file {p}: {exc.strerror or exc}") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"config file {p} is not UTF-8 text (byte {exc.start})") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {p} is not valid TOML: {exc}") from None
    data = _merge(data, parse_overrides(list(overrides)))
    return _build(SkydockConfig, data, "")


def with_overrides(cfg: SkydockConfig, overrides: Mapping[str, Any]) -> SkydockConfig:
    """A copy of ``cfg`` with dotted-key values replaced (validated)."""
    nested: dict[str, Any] = {}
    for key, value in overrides.items():
        node = nested
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return _build(SkydockConfig, _merge(to_dict(cfg), nested), "")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


def to_toml(cfg: Any) -> str:
    """Serialise the resolved config as TOML (readable back by :func:`load_config`)."""
    lines: list[str] = []

    def emit(obj: Any, prefix: str) -> None:
        scalars = [(f.name, getattr(obj, f.name)) for f in dataclasses.fields(obj) if derived_from(f) is None]
        leaf = [(n, v) for n, v in scalars if not dataclasses.is_dataclass(v)]
        if prefix and leaf:
            lines.append(f"[{prefix}]")
        for n, v in leaf:
            lines.append(f"{n} = {_toml_value(v)}")
        if leaf:
            lines.append("")
        for n, v in scalars:
            if dataclasses.is_dataclass(v):
                emit(v, f"{prefix}.{n}" if prefix else n)

    emit(cfg, "")
    return "\n".join(lines).rstrip() + "\n"


def parameter_reference(cfg: SkydockConfig | None = None) -> str:
    """Markdown table of every parameter: name, unit, default, allowed range, paper section."""
    cfg = cfg or SkydockConfig()
    rows = [
        "# Parameter reference",
        "",
        "Generated from the config tree by `skydock docs --out docs/parameters.md` (`make docs`); do not edit by hand.",
        "Paper section `(choice)` marks a value the paper does not give; the description says why it was chosen.",
        "",
        "| key | unit | default | allowed | paper section | description |",
        "|---|---|---|---|---|---|",
    ]
    derived_rows: list[str] = []
    for key, f, value in iter_params(cfg):
        m = f.metadata
        if derived_from(f) is not None:
            derived_rows.append(f"`{key}` (from `{derived_from(f)}`)")
            continue
        rows.append(
            f"| `{key}` | {m.get('unit', '')} | `{_toml_value(value)}` | {_range_text(m)} | "
            f"{m.get('paper', CHOICE)} | {m.get('doc', '').replace('|', '/')} |"
        )
    if derived_rows:
        rows += [
            "",
            "Derived values, not keys (one source: set the key they come from; a file or override that sets them "
            "is refused): " + ", ".join(derived_rows) + ".",
        ]
    return "\n".join(rows) + "\n"
