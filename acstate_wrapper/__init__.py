"""AC-State: discover an agent's control-endogenous latent state from raw observations.

The multi-step inverse model with an information bottleneck (Lamb et al.) learns an
encoder whose discrete codes keep what the agent's actions control and discard the
exogenous noise. This package holds data collection, the encoder and its training,
metrics against ground truth, a count-based latent MDP with a planner, and wrappers
that give any Gymnasium env's latent state to Stable-Baselines3 agents.

The layers and what each may import: ``docs/architecture.md``.

Example:
    >>> from acstate_wrapper import TrainConfig
    >>> TrainConfig().objective
    'acstate'
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:  # loaded on first use (PEP 562): ``import acstate_wrapper`` skips torch
    from acstate_wrapper.checkpoint import CheckpointError, load_model, save_model
    from acstate_wrapper.data import Trajectory, collect_random
    from acstate_wrapper.integrations.gym_wrappers import (
        ACStateObservation,
        ACStateVectorObservation,
    )
    from acstate_wrapper.integrations.pretraining import pretrain_encoder
    from acstate_wrapper.integrations.sb3 import ACStateFeaturesExtractor, VecACStateObservation
    from acstate_wrapper.jobs.discover import discover
    from acstate_wrapper.jobs.explore import ExploreConfig, explore
    from acstate_wrapper.metrics import DiscoveryMetrics, evaluate_codes
    from acstate_wrapper.nn.code_memo import CodeMemo
    from acstate_wrapper.nn.model import ACStateModel
    from acstate_wrapper.planning.agent import TabularPlannerAgent
    from acstate_wrapper.planning.latent_mdp import LatentMDP
    from acstate_wrapper.planning.planner import Planner
    from acstate_wrapper.training.trainer import TrainConfig, TrainResult, train

_LAZY: dict[str, str] = {
    "ACStateFeaturesExtractor": "acstate_wrapper.integrations.sb3",
    "ACStateModel": "acstate_wrapper.nn.model",
    "ACStateObservation": "acstate_wrapper.integrations.gym_wrappers",
    "ACStateVectorObservation": "acstate_wrapper.integrations.gym_wrappers",
    "CheckpointError": "acstate_wrapper.checkpoint",
    "CodeMemo": "acstate_wrapper.nn.code_memo",
    "DiscoveryMetrics": "acstate_wrapper.metrics",
    "ExploreConfig": "acstate_wrapper.jobs.explore",
    "LatentMDP": "acstate_wrapper.planning.latent_mdp",
    "Planner": "acstate_wrapper.planning.planner",
    "TabularPlannerAgent": "acstate_wrapper.planning.agent",
    "TrainConfig": "acstate_wrapper.training.trainer",
    "TrainResult": "acstate_wrapper.training.trainer",
    "Trajectory": "acstate_wrapper.data",
    "VecACStateObservation": "acstate_wrapper.integrations.sb3",
    "collect_random": "acstate_wrapper.data",
    "discover": "acstate_wrapper.jobs.discover",
    "evaluate_codes": "acstate_wrapper.metrics",
    "explore": "acstate_wrapper.jobs.explore",
    "load_model": "acstate_wrapper.checkpoint",
    "pretrain_encoder": "acstate_wrapper.integrations.pretraining",
    "save_model": "acstate_wrapper.checkpoint",
    "train": "acstate_wrapper.training.trainer",
}

__all__ = [
    "ACStateFeaturesExtractor",
    "ACStateModel",
    "ACStateObservation",
    "ACStateVectorObservation",
    "CheckpointError",
    "CodeMemo",
    "DiscoveryMetrics",
    "ExploreConfig",
    "LatentMDP",
    "Planner",
    "TabularPlannerAgent",
    "TrainConfig",
    "TrainResult",
    "Trajectory",
    "VecACStateObservation",
    "__version__",
    "collect_random",
    "discover",
    "evaluate_codes",
    "explore",
    "load_model",
    "pretrain_encoder",
    "save_model",
    "train",
]


# the same as exo_envs.lazy.lazy_exports, written out: importing exo_envs here would make
# ``import acstate_wrapper`` import gymnasium (5 ms -> ~150 ms)
def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'acstate_wrapper' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
