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

from typing import TYPE_CHECKING

from gymnasium.envs.registration import register, registry

from exo_envs.lazy import lazy_exports
from exo_envs.suite import SUITE_SPECS

if TYPE_CHECKING:  # the classes load on first use (PEP 562): ``import exo_envs`` stays cheap
    from exo_envs.arm.env import DistractorArmConfig, DistractorArmEnv
    from exo_envs.cart.env import PeriodicCartEnv
    from exo_envs.core import ExoBMDPEnv
    from exo_envs.cycles.env import TabularCyclesEnv
    from exo_envs.house.env import HouseNavConfig, HouseNavEnv
    from exo_envs.house.layout import HouseLayout
    from exo_envs.maze.env import MultiMazeConfig, MultiMazeEnv, NineMazeEnv, ResetMazeEnv
    from exo_envs.maze.layout import MazeLayout

_LAZY: dict[str, str] = {
    "DistractorArmConfig": "exo_envs.arm.env",
    "DistractorArmEnv": "exo_envs.arm.env",
    "ExoBMDPEnv": "exo_envs.core",
    "HouseLayout": "exo_envs.house.layout",
    "HouseNavConfig": "exo_envs.house.env",
    "HouseNavEnv": "exo_envs.house.env",
    "MazeLayout": "exo_envs.maze.layout",
    "MultiMazeConfig": "exo_envs.maze.env",
    "MultiMazeEnv": "exo_envs.maze.env",
    "NineMazeEnv": "exo_envs.maze.env",
    "ResetMazeEnv": "exo_envs.maze.env",
    "PeriodicCartEnv": "exo_envs.cart.env",
    "TabularCyclesEnv": "exo_envs.cycles.env",
}

__all__ = [
    "ENV_SPECS",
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
    "PeriodicCartEnv",
    "ResetMazeEnv",
    "TabularCyclesEnv",
    "register_envs",
]


__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())


__version__ = "0.1.0"

ENV_SPECS: dict[str, dict] = {
    "ExoEnvs/NineMaze-v0": {"entry_point": "exo_envs.maze.env:NineMazeEnv"},
    "ExoEnvs/NineMazeGoal-v0": {
        "entry_point": "exo_envs.maze.env:NineMazeEnv",
        "kwargs": {"start": [0, 0], "goal": [5, 5]},
        "max_episode_steps": 100,
    },
    "ExoEnvs/ResetMaze-v0": {"entry_point": "exo_envs.maze.env:ResetMazeEnv"},
    "ExoEnvs/ResetMazeGoal-v0": {
        "entry_point": "exo_envs.maze.env:ResetMazeEnv",
        "kwargs": {"goal": [9, 9]},
        "max_episode_steps": 200,
    },
    "ExoEnvs/HouseNav-v0": {"entry_point": "exo_envs.house.env:HouseNavEnv"},
    "ExoEnvs/HouseNavGoal-v0": {
        "entry_point": "exo_envs.house.env:HouseNavEnv",
        "kwargs": {"goal": 33},
        "max_episode_steps": 100,
    },
    "ExoEnvs/DistractorArm-v0": {"entry_point": "exo_envs.arm.env:DistractorArmEnv"},
    "ExoEnvs/DistractorArmSmall-v0": {
        "entry_point": "exo_envs.arm.env:DistractorArmEnv",
        "kwargs": {"image_size": 64},
    },
    "ExoEnvs/DistractorArmGoal-v0": {
        "entry_point": "exo_envs.arm.env:DistractorArmEnv",
        "kwargs": {"image_size": 64, "goal": 0},
        "max_episode_steps": 50,
    },
    "ExoEnvs/PeriodicCycles-v0": {
        "entry_point": "exo_envs.cycles.env:TabularCyclesEnv",
        "kwargs": {"construction": "periodic"},
    },
    "ExoEnvs/SinglePrimeCycles-v0": {
        "entry_point": "exo_envs.cycles.env:TabularCyclesEnv",
        "kwargs": {"construction": "single_prime"},
    },
    "ExoEnvs/DoublePrimeCycles-v0": {
        "entry_point": "exo_envs.cycles.env:TabularCyclesEnv",
        "kwargs": {"construction": "double_prime"},
    },
    "ExoEnvs/PeriodicCart-v0": {"entry_point": "exo_envs.cart.env:PeriodicCartEnv"},
}
"""Every registered id and its registration arguments (kwargs are JSON-serialisable)."""
ENV_SPECS.update(SUITE_SPECS)  # stock envs with exogenous noise (exo_envs/suite.py)


def register_envs() -> None:
    """Register every id in :data:`ENV_SPECS` with Gymnasium (idempotent)."""
    for env_id, spec in ENV_SPECS.items():
        if env_id not in registry:
            register(id=env_id, **spec)


register_envs()
