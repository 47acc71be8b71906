"""``MissionConfig``: the full deploy–sortie–return–recover–descend mission (``mission.*``).

Paper: "Autonomous mission and docking verification", "Continuous RTK return and
vision-aided alignment", Experiments 1 and 2. The paper gives the phase sequence, the
0.5 s docking dwell, the deployment altitude (~7.6 m AGL, ~8.2 m after release), the
near-region carrier drift (~1.65 m) and the ~44 m sortie; speeds, link figures,
tolerances and retry counts are engineering choices (``(choice)``) explained in ``doc``
and in ``docs/mission.md``.

Waypoints and carrier paths are strings ``"x,y,z; x,y,z; ..."`` (metres, ENU, relative
to the release point; z relative to the deployment altitude) so that a TOML file or
``--set`` can give any list.
"""

from __future__ import annotations

from dataclasses import dataclass

from skydock.config_base import SEC_MISSION, param, section, validate_section
from skydock.errors import ConfigError

SCENARIOS = ("near", "translating")
_EXP1 = "Experiment 1"
_EXP2 = "Experiment 2"


def parse_points(text: str, key: str) -> tuple[tuple[float, float, float], ...]:
    """``"x,y,z; x,y,z"`` -> tuple of 3-tuples; a malformed list is a :class:`ConfigError` naming ``key``."""
    pts = []
    for chunk in (c.strip() for c in text.split(";")):
        if not chunk:
            continue
        parts = [p.strip() for p in chunk.split(",")]
        try:
            xyz = tuple(float(p) for p in parts)
        except ValueError:
            raise ConfigError(f"{key} = {text!r}: {chunk!r} is not three numbers 'x,y,z'") from None
        if len(xyz) != 3 or not all(abs(v) < 1e5 for v in xyz):
            raise ConfigError(f"{key} = {text!r}: {chunk!r} is not three finite numbers 'x,y,z' (m)")
        pts.append((xyz[0], xyz[1], xyz[2]))
    return tuple(pts)


@dataclass(frozen=True)
class ScenarioConfig:
    """One outdoor condition: the child's sortie and the carrier's path (``mission.<scenario>.*``)."""

    sortie_waypoints_enu_m: str = param(
        "22,12,3; 40,18,3; 30,-8,3",
        unit="m",
        doc="Child sortie waypoints 'x,y,z; ...' (ENU, relative to the release point; z above the deployment "
        "altitude). A scenario input, not a paper value: sized so the logs show ~44 m horizontal separation "
        "(paper: 44.11 m).",
    )
    carrier_path_enu_m: str = param(
        "1.2,1.13,0.6",
        unit="m",
        doc="Carrier waypoints after release 'x,y,z; ...' (relative to the release point). A scenario input sized "
        "to the paper's near region: ~1.65 m drift and a climb to ~8.2 m AGL.",
    )
    carrier_speed_m_s: float = param(
        0.15, unit="m/s", lo=0.0, hi=10.0, doc="Carrier speed along its path after release."
    )
    carrier_path_delay_s: float = param(
        4.0, unit="s", lo=0.0, hi=600.0, doc="Time after release before the carrier starts along its path."
    )
    loiter_s: float = param(
        14.0,
        unit="s",
        lo=0.0,
        hi=600.0,
        doc="Child hover time at each sortie waypoint (its 'task' there); a scenario input that sets the "
        "independent flight time (paper: ~87 s near, 63.5 s translating).",
    )
    bearing_jitter_deg: float = param(
        180.0,
        unit="deg",
        lo=0.0,
        hi=180.0,
        doc="Each trial rotates the sortie and the carrier path by a uniform bearing in +-this (randomised missions).",
    )
    scale_jitter: float = param(
        0.15, unit="1", lo=0.0, hi=0.9, doc="Each trial scales the sortie by a uniform factor in 1 +- this."
    )


@dataclass(frozen=True)
class TranslatingScenarioConfig(ScenarioConfig):
    """Experiment 2: the carrier translates away from the release point while the child is away."""

    sortie_waypoints_enu_m: str = param(
        "15,-15,3; 25,-5,3",
        unit="m",
        doc="Child sortie waypoints 'x,y,z; ...' (ENU, relative to the release point; z above the deployment altitude).",
    )
    carrier_path_enu_m: str = param(
        "30,0,0.6",
        unit="m",
        doc="Carrier waypoints after release 'x,y,z; ...': it translates forward (~30 m), so a memorised release "
        "point would be an obsolete target.",
    )
    carrier_speed_m_s: float = param(
        1.0,
        unit="m/s",
        lo=0.0,
        hi=10.0,
        doc="Carrier speed along its path after release (a scenario input: the paper says only "
        "that the carrier translates forward).",
    )
    loiter_s: float = param(
        16.0,
        unit="s",
        lo=0.0,
        hi=600.0,
        doc="Child hover time at each sortie waypoint; a scenario input that sets the independent flight time "
        "(paper: 63.48 s).",
    )


@dataclass(frozen=True)
class LinkConfig:
    """Carrier -> child telemetry broadcast of the carrier's RTK state (``mission.link.*``)."""

    rate_hz: float = param(10.0, unit="Hz", lo=0.5, hi=50.0, doc="Broadcast rate of the carrier's navigation state.")
    latency_s: float = param(0.1, unit="s", lo=0.0, hi=2.0, doc="One-way latency of a broadcast packet.")
    loss_prob: float = param(0.05, unit="1", lo=0.0, hi=0.95, doc="Independent packet-loss probability.")
    timeout_s: float = param(
        1.0,
        unit="s",
        lo=0.1,
        hi=30.0,
        doc="The link counts as lost when the newest received packet is older than this: the child then holds at "
        "a safe stand-off and resumes when packets arrive again.",
    )
    outage_start_s: float = param(
        0.0,
        unit="s",
        lo=0.0,
        hi=3600.0,
        doc="Scripted outage: start, seconds after the release (with outage_duration_s > 0).",
    )
    outage_duration_s: float = param(
        0.0, unit="s", lo=0.0, hi=3600.0, doc="Scripted outage length (0: none). All packets in it are lost."
    )
    child_state_rate_hz: float = param(
        10.0, unit="Hz", lo=0.5, hi=50.0, doc="Rate of the child's state sent back to the carrier (for q_M)."
    )


@dataclass(frozen=True)
class DockingConfig:
    """Dual docking verification q_dock = q_C and q_M (``mission.docking.*``)."""

    dwell_s: float = param(
        0.5, unit="s", lo=0.0, hi=10.0, paper=SEC_MISSION, doc="q_C and q_M must hold together this long."
    )
    range_tolerance_m: float = param(
        0.07,
        unit="m",
        lo=0.005,
        hi=0.5,
        doc="Both range sensors must read their seated value within this (child: deck below its hub; carrier: "
        "child hub above its deck): 3.5 standard deviations of the range noise (sensors.range.noise_sigma_m).",
    )
    vz_max_m_s: float = param(
        0.15, unit="m/s", lo=0.0, hi=2.0, doc="Relative vertical speed below this (RTK-measured) for q_C and q_M."
    )
    planar_max_m: float = param(
        0.3, unit="m", lo=0.01, hi=2.0, doc="q_C: estimated planar offset from the deck centre below this."
    )
    shared_planar_max_m: float = param(
        0.35, unit="m", lo=0.01, hi=2.0, doc="q_M: shared child RTK position within this of the deck centre."
    )
    shared_height_tolerance_m: float = param(
        0.15, unit="m", lo=0.01, hi=2.0, doc="q_M: shared child RTK height within this of the seated height."
    )
    shared_max_age_s: float = param(
        0.5, unit="s", lo=0.05, hi=10.0, doc="q_M: the shared child state must be younger than this."
    )
    verify_timeout_s: float = param(
        4.0,
        unit="s",
        lo=0.5,
        hi=60.0,
        doc="After touchdown, q_dock must be confirmed within this, else the attempt is aborted (retry).",
    )


@dataclass(frozen=True)
class MissionConfig:
    """The full mission (``mission.*``)."""

    deploy_altitude_m: float = param(
        7.6,
        unit="m",
        lo=2.0,
        hi=120.0,
        paper=_EXP1,
        doc="Carrier altitude at deployment above its take-off level (the AGL a flight log reports).",
    )
    takeoff_speed_m_s: float = param(1.0, unit="m/s", lo=0.1, hi=5.0, doc="Carrier climb rate at takeoff.")
    descent_speed_m_s: float = param(
        0.6, unit="m/s", lo=0.1, hi=3.0, doc="Recovered-stack descent rate (slows to a quarter in the last 0.6 m)."
    )
    settle_s: float = param(
        3.0, unit="s", lo=0.0, hi=60.0, doc="Carrier hover at the deployment altitude before the release."
    )
    spool_up_s: float = param(
        1.0, unit="s", lo=0.0, hi=10.0, doc="The child arms and spools up this long before the latch opens."
    )
    clear_height_m: float = param(
        2.5,
        unit="m",
        lo=0.5,
        hi=20.0,
        doc="After the release the child climbs straight up to this height above the deck before its sortie.",
    )
    clear_speed_m_s: float = param(1.0, unit="m/s", lo=0.1, hi=5.0, doc="Climb rate clearing the deck.")
    cruise_speed_m_s: float = param(
        4.0, unit="m/s", lo=0.5, hi=15.0, doc="Child's horizontal speed limit in the sortie and the return."
    )
    vertical_speed_m_s: float = param(1.0, unit="m/s", lo=0.1, hi=5.0, doc="Child's vertical speed limit en route.")
    position_gain_1_s: float = param(
        0.8, unit="1/s", lo=0.05, hi=5.0, doc="Child's position-to-velocity gain towards a waypoint or stand-off point."
    )
    waypoint_radius_m: float = param(1.0, unit="m", lo=0.1, hi=20.0, doc="A waypoint is reached within this.")
    standoff_height_m: float = param(
        2.0,
        unit="m",
        lo=0.5,
        hi=10.0,
        doc="Stand-off point above the deck: where the return ends, the terminal phase starts and a retry climbs "
        "back to (inside the terminal policy's training range of initial heights).",
    )
    terminal_entry_radius_m: float = param(
        0.8,
        unit="m",
        lo=0.1,
        hi=5.0,
        doc="The terminal phase starts when the estimated planar offset is below this at the stand-off height.",
    )
    terminal_entry_speed_m_s: float = param(
        0.4, unit="m/s", lo=0.05, hi=5.0, doc="... and the relative speed (RTK + broadcast) is below this."
    )
    terminal_timeout_s: float = param(
        20.0,
        unit="s",
        lo=1.0,
        hi=300.0,
        doc="A terminal attempt that has not touched down by then is aborted (climb back to the stand-off point); "
        "the terminal episode's time limit (episode.time_limit_s), so the policy's normalised time t_n stays in "
        "the range it was trained on.",
    )
    abort_height_m: float = param(
        4.0,
        unit="m",
        lo=0.5,
        hi=20.0,
        doc="A terminal attempt is aborted if the estimated height above the deck exceeds this ...",
    )
    abort_radius_m: float = param(3.0, unit="m", lo=0.5, hi=20.0, doc="... or the estimated planar offset this.")
    max_retries: int = param(2, unit="-", lo=0, hi=20, doc="Terminal attempts after the first before a safe hold.")
    link_standoff_radius_m: float = param(
        5.0,
        unit="m",
        lo=1.0,
        hi=100.0,
        doc="Link lost: the child holds at least this far horizontally from the last known carrier position and "
        "at least stand-off height above it.",
    )
    time_limit_s: float = param(
        400.0, unit="s", lo=10.0, hi=7200.0, doc="A mission not landed by then ends as a failure (timeout)."
    )
    ground_altitude_m: float = param(
        0.0, unit="m", lo=-100.0, hi=100.0, doc="Ground height in the world frame (the ENU origin is on the ground)."
    )
    origin_lat_deg: float = param(
        47.397742,
        unit="deg",
        lo=-90.0,
        hi=90.0,
        doc="WGS-84 latitude of the ENU origin (any site; the paper's is not given).",
    )
    origin_lon_deg: float = param(8.545594, unit="deg", lo=-180.0, hi=180.0, doc="WGS-84 longitude of the ENU origin.")
    origin_alt_m: float = param(
        488.0, unit="m", lo=-500.0, hi=9000.0, doc="WGS-84 ellipsoidal height of the ENU origin."
    )
    utc_start_s: float = param(
        1.78e9,
        unit="s since 1970",
        lo=1.0e9,
        hi=4.0e9,
        doc="UTC of the first mission's start; trial k starts k * 600 s later (each mission has its own clock).",
    )
    spacing_m: float = param(
        400.0,
        unit="m",
        lo=100.0,
        hi=5000.0,
        doc="Extent of each mission's ground plane (each mission has a MuJoCo model of its own, so that a trial "
        "does not depend on the others in its batch).",
    )
    batch: int = param(
        50,
        unit="-",
        lo=1,
        hi=512,
        doc="Missions simulated together (each in its own MuJoCo model, stepped on rigid_world.threads threads); "
        "bounds memory only: a trial's result does not depend on it.",
    )
    trials: int = param(
        100,
        unit="missions",
        lo=1,
        hi=100_000,
        doc="Randomised missions per scenario of a campaign (`skydock mission --trials`; its range is the allowed "
        "range of the option: 100,000 missions are days of MuJoCo time).",
    )
    trace_hz: float = param(20.0, unit="Hz", lo=1.0, hi=20.0, doc="Sample rate of the recorded trace and logs.")
    child_disc_radius_m: float = param(
        0.2, unit="m", lo=0.02, hi=1.0, doc="Radius of the child's underside seen by the carrier's upward range sensor."
    )
    range_max_m: float = param(
        12.0, unit="m", lo=1.0, hi=100.0, doc="Range sensors' maximum distance (no return beyond)."
    )
    gate_invariant_allowance_s: float = param(
        1.0,
        unit="s",
        lo=0.0,
        hi=5.0,
        doc="Gate invariant: a downward crossing of the gate height with the gate closed is a violation unless the "
        "gate was open within this time before (the velocity loop's stopping time after an immediate pause, ~3x "
        "the slowest response constant 0.32 s). Crossings inside the allowance are counted and reported apart.",
    )
    near: ScenarioConfig = section(ScenarioConfig)
    translating: TranslatingScenarioConfig = section(TranslatingScenarioConfig)
    link: LinkConfig = section(LinkConfig)
    docking: DockingConfig = section(DockingConfig)

    def __post_init__(self) -> None:
        validate_section(self, "mission.")
        for name in SCENARIOS:
            sc = self.scenario(name)
            if not parse_points(sc.sortie_waypoints_enu_m, f"mission.{name}.sortie_waypoints_enu_m"):
                raise ConfigError(f"mission.{name}.sortie_waypoints_enu_m is empty; give at least one 'x,y,z'")
            parse_points(sc.carrier_path_enu_m, f"mission.{name}.carrier_path_enu_m")

    def scenario(self, name: str) -> ScenarioConfig:
        if name not in SCENARIOS:
            raise ConfigError(f"unknown mission scenario {name!r}; choose from {', '.join(SCENARIOS)}")
        sc: ScenarioConfig = getattr(self, name)
        return sc
