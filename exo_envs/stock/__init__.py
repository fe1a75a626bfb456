"""Stock Gymnasium envs as Ex-BMDPs: ground-truth adapters and the env that owns the stack.

* :class:`~exo_envs.stock.ground_truth.GroundTruth`: ``info["endo_state"]`` from your own
  state function;
* :class:`~exo_envs.stock.toy_text.ToyTextGroundTruth` (FrozenLake, CliffWalking, Taxi)
  and :class:`~exo_envs.stock.minigrid_adapter.MiniGridGroundTruth`: ready adapters;
* :class:`~exo_envs.stock.env.StockExoEnv`: the registered suite's env class.

The modules load on first use (PEP 562).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from exo_envs.lazy import lazy_exports

if TYPE_CHECKING:
    from exo_envs.stock.env import StockExoEnv
    from exo_envs.stock.ground_truth import GroundTruth
    from exo_envs.stock.minigrid_adapter import MiniGridGroundTruth
    from exo_envs.stock.toy_text import ToyTextGroundTruth

_LAZY: dict[str, str] = {
    "GroundTruth": "exo_envs.stock.ground_truth",
    "MiniGridGroundTruth": "exo_envs.stock.minigrid_adapter",
    "StockExoEnv": "exo_envs.stock.env",
    "ToyTextGroundTruth": "exo_envs.stock.toy_text",
}

__all__ = [
    "GroundTruth",
    "MiniGridGroundTruth",
    "StockExoEnv",
    "ToyTextGroundTruth",
]


__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())
