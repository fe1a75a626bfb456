"""Training objectives: the AC-State multi-step inverse loss.

An objective takes the model and a batch of pairs ``(x_t, x_{t+k}, a_t, k)`` and returns
named loss terms; the trainer adds the bottleneck terms on both ends and sums them.
Baselines plug in here under their own names, sharing the encoder and bottleneck.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from acstate_wrapper.model import ACStateModel, Encoded


@dataclass
class PairBatch:
    """A training batch: observations at ``t`` and ``t+k``, the action at ``t`` and ``k``."""

    now: torch.Tensor
    later: torch.Tensor
    actions: torch.Tensor
    k: torch.Tensor


def encode_pair(model: ACStateModel, batch: PairBatch) -> tuple[Encoded, Encoded]:
    """Encode both ends of each pair in one pass through the encoder."""
    both = model.forward_encode(torch.cat([batch.now, batch.later]))
    half = len(batch.now)
    return both.rows(slice(0, half)), both.rows(slice(half, None))


def multi_step_inverse(model: ACStateModel, batch: PairBatch) -> dict[str, torch.Tensor]:
    """``-log P(a_t | f(x_t), f(x_{t+k}), k)`` (paper, equation 1)."""
    now, later = encode_pair(model, batch)
    logits = model.inverse_logits(now.quantized.vectors, later.quantized.vectors, batch.k)
    return {
        "inverse": inverse_nll(model, logits, batch.actions),
        "kl": (now.kl + later.kl).mean(),
        "commitment": (now.quantized.commitment + later.quantized.commitment).mean(),
    }


def inverse_nll(model: ACStateModel, logits: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Mean negative log-likelihood of the actions.

    Per-token logits ``[B, n_tiles, A]``: each token predicts on its own, and the loss
    is the selection gate's weighted average of the per-token losses, so every token's
    predictor stays an honest model of its own tile (the trainer moves the gate).
    """
    if logits.dim() == 2:
        return F.cross_entropy(logits, actions)
    return (per_token_nll(logits, actions) * model.encoder.token_weights()).sum()


def per_token_nll(logits: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """``[n_tiles]`` mean negative log-likelihood of each token's own prediction."""
    n_tokens = logits.shape[1]
    return (
        F.cross_entropy(
            logits.reshape(-1, logits.shape[-1]),
            actions.repeat_interleave(n_tokens),
            reduction="none",
        )
        .reshape(-1, n_tokens)
        .mean(0)
    )


Objective = Callable[[ACStateModel, PairBatch], dict[str, torch.Tensor]]

OBJECTIVES: dict[str, Objective] = {"acstate": multi_step_inverse}
"""Objectives by name, selectable in :class:`~acstate_wrapper.training.TrainConfig`."""


def get_objective(name: str) -> Objective:
    if name not in OBJECTIVES:
        raise ValueError(f"unknown objective {name!r}; choose one of {sorted(OBJECTIVES)}")
    return OBJECTIVES[name]
