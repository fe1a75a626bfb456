"""Exogenous Block MDP environments for Gymnasium.

``import exo_envs`` registers every environment under the ``ExoEnvs/`` namespace; code
you cannot edit (SB3, RL-Zoo, CleanRL) can take ``"exo_envs:ExoEnvs/NineMaze-v0"``,
which imports this package first.

Example:
    >>> import gymnasium as gym
    >>> env = gym.make("exo_envs:ExoEnvs/ResetMaze-v0", obs_type="grid")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["agent_pos"], env.unwrapped.num_endo_states
    ((11, 99), (1, 1), 68)
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from exo_envs.arm import DistractorArmConfig, DistractorArmEnv
from exo_envs.core import ExoBMDPEnv
from exo_envs.house import HouseNavConfig, HouseNavEnv
from exo_envs.house_layout import HouseLayout
from exo_envs.maze import MazeLayout
from exo_envs.multi_maze import MultiMazeConfig, MultiMazeEnv, NineMazeEnv, ResetMazeEnv

__all__ = [
    "DistractorArmConfig",
    "DistractorArmEnv",
    "ExoBMDPEnv",
    "HouseLayout",
    "HouseNavConfig",
    "HouseNavEnv",
    "MazeLayout",
    "MultiMazeConfig",
    "MultiMazeEnv",
    "NineMazeEnv",
    "ResetMazeEnv",
    "register_envs",
]

__version__ = "0.1.0"

ENV_SPECS: dict[str, dict] = {
    "ExoEnvs/NineMaze-v0": {"entry_point": "exo_envs.multi_maze:NineMazeEnv"},
    "ExoEnvs/NineMazeGoal-v0": {
        "entry_point": "exo_envs.multi_maze:NineMazeEnv",
        "kwargs": {"start": [0, 0], "goal": [5, 5]},
        "max_episode_steps": 100,
    },
    "ExoEnvs/ResetMaze-v0": {"entry_point": "exo_envs.multi_maze:ResetMazeEnv"},
    "ExoEnvs/ResetMazeGoal-v0": {
        "entry_point": "exo_envs.multi_maze:ResetMazeEnv",
        "kwargs": {"goal": [9, 9]},
        "max_episode_steps": 200,
    },
    "ExoEnvs/HouseNav-v0": {"entry_point": "exo_envs.house:HouseNavEnv"},
    "ExoEnvs/HouseNavGoal-v0": {
        "entry_point": "exo_envs.house:HouseNavEnv",
        "kwargs": {"goal": 33},
        "max_episode_steps": 100,
    },
    "ExoEnvs/DistractorArm-v0": {"entry_point": "exo_envs.arm:DistractorArmEnv"},
    "ExoEnvs/DistractorArmSmall-v0": {
        "entry_point": "exo_envs.arm:DistractorArmEnv",
        "kwargs": {"image_size": 64},
    },
    "ExoEnvs/DistractorArmGoal-v0": {
        "entry_point": "exo_envs.arm:DistractorArmEnv",
        "kwargs": {"image_size": 64, "goal": 0},
        "max_episode_steps": 50,
    },
}
"""Every registered id and its registration arguments (kwargs are JSON-serialisable)."""


def register_envs() -> None:
    """Register every id in :data:`ENV_SPECS` with Gymnasium (idempotent)."""
    for env_id, spec in ENV_SPECS.items():
        if env_id not in registry:
            register(id=env_id, **spec)


register_envs()
