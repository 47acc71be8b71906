"""Observation and action spaces of the terminal-recovery task."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from skydock.autonomy.observation import OBS_DIM

# Physical bounds with margin: positions and velocities are far inside +-50 m and +-50 m/s in
# any episode (the recovery region ends at a few metres); tau_V is capped; flags and
# normalised quantities live in [0, 1] or [-1, 1].
_LOW = np.array([-50, -50, -50, -50, -50, -50, 0, 0, -50, -50, 0, -1], dtype=np.float32)
_HIGH = np.array([50, 50, 50, 50, 50, 50, 1e3, 1, 50, 50, 1, 1], dtype=np.float32)


def observation_space() -> spaces.Box:
    """The 12-d observation (see :mod:`skydock.autonomy.observation`), float32."""
    assert _LOW.shape == (OBS_DIM,)
    return spaces.Box(low=_LOW, high=_HIGH, dtype=np.float32)


def action_space() -> spaces.Box:
    """Normalised carrier-relative velocity command in [-1, 1]^3."""
    return spaces.Box(low=-1.0, high=1.0, shape=(3,), dtype=np.float32)
