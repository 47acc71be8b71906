"""Gymnasium environments over the simulators, and the stable-baselines3 adapter.

``skydock/TerminalRecovery-v0`` is registered with gymnasium on import of this package.
"""

import gymnasium

from skydock.envs.single import TerminalRecoveryEnv
from skydock.envs.vector import TerminalRecoveryVectorEnv

ENV_ID = "skydock/TerminalRecovery-v0"
if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="skydock.envs.single:TerminalRecoveryEnv")

__all__ = ["ENV_ID", "TerminalRecoveryEnv", "TerminalRecoveryVectorEnv"]
