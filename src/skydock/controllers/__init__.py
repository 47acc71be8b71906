"""Controllers with the interface of a policy: observation (N, 12) in, action (N, 3) in [-1, 1] out."""

from skydock.controllers.base import Controller
from skydock.controllers.pd import PDController
from skydock.controllers.policy import MLPPolicy, load_policy
from skydock.controllers.teacher import TeacherController

__all__ = ["Controller", "MLPPolicy", "PDController", "TeacherController", "load_policy"]
