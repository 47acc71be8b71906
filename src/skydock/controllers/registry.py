"""Controllers by name, for the command line and the evaluation."""

from __future__ import annotations

from pathlib import Path

from skydock.config import SkydockConfig
from skydock.controllers.base import Controller
from skydock.controllers.pd import PDController
from skydock.controllers.policy import load_policy, shipped_policy_path
from skydock.controllers.teacher import TeacherController
from skydock.errors import SkydockError

CONTROLLER_NAMES = ("ppo", "pd", "teacher")


def make_controller(name: str, cfg: SkydockConfig, policy_path: str | Path | None = None) -> Controller:
    """``ppo`` (from ``policy_path`` or the shipped policy), ``pd`` or ``teacher``."""
    if name == "ppo":
        return load_policy(policy_path if policy_path is not None else shipped_policy_path(), name="ppo")
    if name == "pd":
        return PDController(cfg.autonomy)
    if name == "teacher":
        return TeacherController(cfg.autonomy)
    raise SkydockError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLER_NAMES)}")
