"""Controllers by name, for the command line and the evaluation.

* ``ppo``: the PPO policy at the paper's budget (24 updates; a file, or the shipped one);
* ``ppo_long``: PPO at a longer budget (shipped; see ``data/policies/README.md``);
* ``bc``: the behaviour-cloning warm start alone (0 PPO updates, the same training run as ``ppo``);
* ``pd``: the PD baseline with the config's gains (``skydock evaluate`` puts the shipped tuned gains
  there unless the user gives gains);
* ``mpc``: the receding-horizon QP baseline (:mod:`skydock.controllers.mpc`) with the config's
  ``autonomy.mpc`` where the user set it, else the shipped tuned parameters
  (``data/policies/mpc_default.toml``, from ``skydock tune-mpc``; :func:`resolve_mpc_params`);
* ``teacher``: the stabilising velocity-feedback teacher the warm start imitates.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from skydock.config import SkydockConfig, with_overrides
from skydock.controllers.base import Controller
from skydock.controllers.mpc import MPCController
from skydock.controllers.mpc_config import MPCConfig
from skydock.controllers.pd import PDController
from skydock.controllers.policy import SHIPPED_DIR, SHIPPED_POLICIES, load_policy, shipped_policy_path
from skydock.controllers.teacher import TeacherController
from skydock.errors import InputFileError, SkydockError

CONTROLLER_NAMES = ("ppo", "ppo_long", "bc", "pd", "mpc", "teacher")
POLICY_CONTROLLERS = tuple(SHIPPED_POLICIES)
SHIPPED_MPC_PARAMS = "mpc_default.toml"


def shipped_mpc_params_path() -> Path:
    """The MPC parameters tuned with ``skydock tune-mpc`` on built-in defaults, shipped beside the policies."""
    return SHIPPED_DIR / SHIPPED_MPC_PARAMS


def mpc_config_from_file(path: str | Path, cfg: SkydockConfig) -> SkydockConfig:
    """``cfg`` with the ``[autonomy.mpc]`` table of a ``mpc_params.toml`` file (bad files: :class:`InputFileError`)."""
    p = Path(path)
    if not p.is_file():
        raise InputFileError(f"MPC parameters file {p} does not exist or is not a regular file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
        table = data["autonomy"]["mpc"]
    except OSError as exc:
        raise InputFileError(f"cannot read MPC parameters file {p}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InputFileError(f"MPC parameters file {p} is not UTF-8 text") from None
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        raise InputFileError(f"MPC parameters file {p} has no [autonomy.mpc] table") from None
    if not isinstance(table, dict):
        raise InputFileError(f"MPC parameters file {p}: [autonomy.mpc] must be a table of key = value")
    return with_overrides(cfg, {f"autonomy.mpc.{k}": v for k, v in table.items()})


def resolve_mpc_params(cfg: SkydockConfig) -> tuple[SkydockConfig, str]:
    """The config with the MPC parameters to run, and where they came from.

    Parameters the user set (``autonomy.mpc`` differs from the built-in defaults) are kept; else the
    shipped tuned ones, where the file exists; else the built-in defaults (untuned).
    """
    if cfg.autonomy.mpc != MPCConfig():
        return cfg, "config parameters (set by the user)"
    shipped = shipped_mpc_params_path()
    if shipped.is_file():
        return mpc_config_from_file(shipped, cfg), f"shipped tuned parameters ({shipped.name})"
    return cfg, "config parameters (built-in defaults, untuned)"


def make_controller(name: str, cfg: SkydockConfig, policy_path: str | Path | None = None) -> Controller:
    """The controller ``name``; a learned one from ``policy_path`` or its shipped file."""
    if name in POLICY_CONTROLLERS:
        return load_policy(policy_path if policy_path is not None else shipped_policy_path(name), name=name)
    if name == "pd":
        return PDController(cfg.autonomy)
    if name == "mpc":
        resolved, source = resolve_mpc_params(cfg)
        mpc = MPCController(resolved.autonomy, dt_s=resolved.timing.control_dt_s)
        mpc.params_source = source
        return mpc
    if name == "teacher":
        return TeacherController(cfg.autonomy)
    raise SkydockError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLER_NAMES)}")
