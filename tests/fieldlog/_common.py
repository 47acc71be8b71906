"""Shared constants of the fieldlog tests: the real logs and small synthetic trials with known truth."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from skydock.fieldlog.synthetic import SyntheticTrial, write_pair

# Real PX4 logs next to the repository: ../shared/data/px4_logs (CI has ../shared, read-only). The
# tests that need them call require_shared: they fail in CI (the CI environment variable is set)
# when the folder is missing, and skip with the reason elsewhere (README, "Tests").
SHARED_LOGS = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "px4_logs"
REAL_FLIGHT = SHARED_LOGS / "sample_log_small.ulg"  # PX4 v1.11.2, CubeOrange, legacy GNSS layout
REAL_SITL = SHARED_LOGS / "sample_logging_tagged_and_default_params.ulg"  # SITL, sensor_gps + vehicle_gps_position

# A short trial at reduced rates (keeps the suite fast; the benchmark uses PX4 rates and 20 min).
SMALL = SyntheticTrial(
    duration_s=170.0,
    takeoff_s=10.0,
    release_s=35.0,
    independent_flight_s=80.0,
    child_log_start_s=-8.0,
    gps_hz=5.0,
    attitude_hz=50.0,
    thrust_hz=50.0,
    mag_hz=25.0,
    local_hz=25.0,
    range_hz=10.0,
)

# Experiment-2-like: the carrier translates 21.5 m; formats and topics swapped against SMALL.
TRANSLATING = SMALL.replace(
    carrier_displacement_ne_m=(20.0, 8.0),
    child_excursion_ne_m=(-12.0, 9.0),
    carrier_gps_topic="sensor_gps",
    carrier_gps_layout="v115",
    child_gps_topic="vehicle_gps_position",
    child_gps_layout="legacy",
    carrier_thrust_topic="actuator_motors",
    child_thrust_topic="actuator_outputs",
    carrier_mag_topic="sensor_mag",
    child_mag_topic="vehicle_magnetometer",
    independent_flight_s=63.48,
    seed=7,
)

# Tiny trial for the fuzz test.
TINY = SyntheticTrial(
    duration_s=90.0,
    takeoff_s=5.0,
    release_s=22.0,
    independent_flight_s=40.0,
    child_log_start_s=-3.0,
    gps_hz=5.0,
    attitude_hz=20.0,
    thrust_hz=20.0,
    mag_hz=10.0,
    local_hz=10.0,
    range_hz=5.0,
    seed=3,
)


def require_shared(path: Path) -> Path:
    """``path`` (a real log under ../shared); fail loudly in CI when it is missing, skip with the reason elsewhere."""
    if path.is_file():
        return path
    reason = (
        f"real PX4 log {path.name} not found in {SHARED_LOGS} (the ../shared folder next to the repository; "
        "see the README, 'Tests')"
    )
    if os.environ.get("CI"):
        pytest.fail(f"CI is set but {reason}", pytrace=False)
    pytest.skip(reason)


def make_pair(root: Path, trial: SyntheticTrial, name: str) -> tuple[Path, Path]:
    return write_pair(trial, root / name)
