"""Gymnasium environments of graspmoduli, registered on import.

``import graspmoduli.envs`` registers ``graspmoduli/HapticExploration-v0``
(:class:`~graspmoduli.envs.haptic.HapticExplorationEnv`); then
``gymnasium.make("graspmoduli/HapticExploration-v0", object_set="train")`` builds it.
"""

import gymnasium as _gym

from graspmoduli.envs.haptic import HapticExplorationEnv

ENV_ID = "graspmoduli/HapticExploration-v0"

if ENV_ID not in _gym.registry:
    _gym.register(id=ENV_ID, entry_point="graspmoduli.envs.haptic:HapticExplorationEnv")

__all__ = ["ENV_ID", "HapticExplorationEnv"]
