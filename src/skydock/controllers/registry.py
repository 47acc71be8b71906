"""Controllers by name, for the command line and the evaluation.

* ``ppo``: the PPO policy at the paper's budget (24 updates; a file, or the shipped one);
* ``ppo_long``: PPO at a longer budget (shipped; see ``data/policies/README.md``);
* ``bc``: the behaviour-cloning warm start alone (0 PPO updates, the same training run as ``ppo``);
* ``pd``: the PD baseline with the config's gains (``skydock evaluate`` puts the shipped tuned gains
  there unless the user gives gains);
* ``teacher``: the stabilising velocity-feedback teacher the warm start imitates.
"""

from __future__ import annotations

from pathlib import Path

from skydock.config import SkydockConfig
from skydock.controllers.base import Controller
from skydock.controllers.pd import PDController
from skydock.controllers.policy import SHIPPED_POLICIES, load_policy, shipped_policy_path
from skydock.controllers.teacher import TeacherController
from skydock.errors import SkydockError

CONTROLLER_NAMES = ("ppo", "ppo_long", "bc", "pd", "teacher")
POLICY_CONTROLLERS = tuple(SHIPPED_POLICIES)


def make_controller(name: str, cfg: SkydockConfig, policy_path: str | Path | None = None) -> Controller:
    """The controller ``name``; a learned one from ``policy_path`` or its shipped file."""
    if name in POLICY_CONTROLLERS:
        return load_policy(policy_path if policy_path is not None else shipped_policy_path(name), name=name)
    if name == "pd":
        return PDController(cfg.autonomy)
    if name == "teacher":
        return TeacherController(cfg.autonomy)
    raise SkydockError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLER_NAMES)}")
