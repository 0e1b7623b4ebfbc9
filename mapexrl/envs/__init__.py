"""Gymnasium environments, registered on import of this package.

| id | class |
|---|---|
| ``mapexrl/FrontierExploration-v0`` | :class:`~mapexrl.envs.frontier.FrontierExplorationEnv` |
| ``mapexrl/MotionPrimitive-v0`` | :class:`~mapexrl.envs.motion.MotionPrimitiveEnv` |
"""
from gymnasium.envs.registration import register, registry

from .frontier import FrontierExplorationEnv
from .motion import MotionPrimitiveEnv

FRONTIER_ENV_ID = "mapexrl/FrontierExploration-v0"
MOTION_ENV_ID = "mapexrl/MotionPrimitive-v0"

if FRONTIER_ENV_ID not in registry:
    register(id=FRONTIER_ENV_ID, entry_point="mapexrl.envs.frontier:FrontierExplorationEnv")
if MOTION_ENV_ID not in registry:
    register(id=MOTION_ENV_ID, entry_point="mapexrl.envs.motion:MotionPrimitiveEnv")

__all__ = ["FrontierExplorationEnv", "MotionPrimitiveEnv", "FRONTIER_ENV_ID", "MOTION_ENV_ID"]
