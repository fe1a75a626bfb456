"""The warm-up's weights averaged over its last steps, for the codebook to start from.

The encoder is frozen once the codebook starts (``TrainConfig.finetune_lr`` 0), so its
features are those of one step of a noisy optimisation, stopped where the held-out loss
stops falling, just before it would memorise the exogenous noise. An exponential moving
average of the weights (Polyak averaging, here :class:`torch.optim.swa_utils.AveragedModel`)
is that optimisation's mean over its last steps: the same features with the step-to-step
noise averaged out, which generalise better to frames the training run never showed.
Early on the average weighs the steps so far polynomially (``2 / (t + 1)`` for the
``t``-th step, Shamir and Zhang's polynomial-decay averaging), so a short warm-up is not
anchored to its initial weights; from then on each step weighs ``1 - decay``.

Measured (``benchmarks/results/NOTES.md``, session 35, 5 seeds a case): the held-out
short-horizon loss at the codebook's start falls on every run probed (FrozenLakeOverlay
seeds 0-4 by 0.010-0.028 nats); DistractorArmSmall at 14,000 samples meets the paper's
figures on every seed (worst 99.97% held out, 0.14% DDE, against 99.70% and 1.22% from
the last weights); CliffWalkingOverlay's worst seed gives 99.33% and 13.15% DDE, against
98.90% and 16.88%; FrozenLakeOverlay meets on 3 seeds of 5, against 2, though its worst
DDE rises from 1.92% to 2.73% (a frame or two of 3,000).

Example:
    >>> import torch
    >>> model = torch.nn.Linear(1, 1, bias=False)
    >>> average = WeightAverage(model, decay=0.5)
    >>> for value in (0.0, 3.0, 6.0):
    ...     _ = model.weight.data.fill_(value)
    ...     average.update(model)
    >>> average.copy_to(model)
    >>> model.weight.item()
    4.0
"""

from __future__ import annotations

import torch
from torch.optim.swa_utils import AveragedModel


class WeightAverage:
    """An exponential moving average of a model's parameters (buffers follow the model)."""

    def __init__(self, model: torch.nn.Module, decay: float) -> None:
        self.decay = decay
        self.averaged = AveragedModel(model, multi_avg_fn=self._average)

    def _average(
        self, averaged: list[torch.Tensor], current: list[torch.Tensor], n_averaged: torch.Tensor
    ) -> None:
        """Move the average towards the current weights: by ``2 / (t + 1)`` at the
        ``t``-th update, at least by ``1 - decay``."""
        weight = max(1.0 - self.decay, 2.0 / (float(n_averaged) + 2.0))
        for average, value in zip(averaged, current, strict=True):
            average.lerp_(value, weight)

    def update(self, model: torch.nn.Module) -> None:
        """Average in the model's current parameters."""
        self.averaged.update_parameters(model)

    @torch.no_grad()
    def copy_to(self, model: torch.nn.Module) -> None:
        """Set the model's parameters to the average."""
        for average, parameter in zip(
            self.averaged.module.parameters(), model.parameters(), strict=True
        ):
            parameter.copy_(average)
