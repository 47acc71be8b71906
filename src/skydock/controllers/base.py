"""The controller interface shared by the teacher, the PD baseline and learned policies."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Controller(Protocol):
    """Maps a batch of observations (N, 12) to normalised actions (N, 3) in [-1, 1]."""

    name: str

    def act(self, obs: np.ndarray) -> np.ndarray: ...
