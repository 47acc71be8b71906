"""Controllers with the interface of a policy: observation (N, 12) in, action (N, 3) in [-1, 1] out.

The names below are loaded on first use (PEP 562), so that :mod:`skydock.config` can import the
section :mod:`skydock.controllers.mpc_config` without importing the controllers, which import the
config themselves.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from skydock.controllers.base import Controller
    from skydock.controllers.mpc import MPCController
    from skydock.controllers.pd import PDController
    from skydock.controllers.policy import MLPPolicy, load_policy
    from skydock.controllers.teacher import TeacherController

__all__ = ["Controller", "MLPPolicy", "MPCController", "PDController", "TeacherController", "load_policy"]

_WHERE = {
    "Controller": "base",
    "MLPPolicy": "policy",
    "MPCController": "mpc",
    "PDController": "pd",
    "TeacherController": "teacher",
    "load_policy": "policy",
}


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value
