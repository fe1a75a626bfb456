"""The warm-up's weights averaged over its last steps, for the codebook to start from.

The encoder is frozen once the codebook starts (``TrainConfig.finetune_lr`` 0), so its
features are those of one step of a noisy optimisation, stopped where the held-out loss
stops falling, just before it would memorise the exogenous noise. An exponential moving
average of the weights (Polyak averaging; as :class:`torch.optim.swa_utils.AveragedModel`
does, but on the parameters alone, with no walk of the modules at each step of the hot
loop) is that optimisation's mean over its last steps: the same features with the step-to-step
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
    >>> _ = model.weight.data.fill_(0.0)
    >>> average = WeightAverage(model, decay=0.5)
    >>> for value in (3.0, 6.0):
    ...     _ = model.weight.data.fill_(value)
    ...     average.update()
    >>> average.copy_to(model)
    >>> model.weight.item()
    4.0
"""

from __future__ import annotations

import torch


class WeightAverage:
    """An exponential moving average of a model's parameters, from their values now."""

    def __init__(self, model: torch.nn.Module, decay: float) -> None:
        self.decay = decay
        self.names = [name for name, _ in model.named_parameters()]
        self.parameters = [parameter.detach() for parameter in model.parameters()]
        self.averaged = [parameter.clone() for parameter in self.parameters]
        self.count = 1  # the steps averaged in

    @torch.no_grad()
    def update(self) -> None:
        """Average in the parameters' current values: by ``2 / (t + 1)`` at the ``t``-th
        step, at least by ``1 - decay``."""
        weight = max(1.0 - self.decay, 2.0 / (self.count + 2.0))
        for average, value in zip(self.averaged, self.parameters, strict=True):
            average.lerp_(value, weight)
        self.count += 1

    def named(self, prefix: str = "") -> list[torch.Tensor]:
        """The averaged parameters whose names start with ``prefix``, in the model's order."""
        return [
            a for name, a in zip(self.names, self.averaged, strict=True) if name.startswith(prefix)
        ]

    @torch.no_grad()
    def copy_to(self, model: torch.nn.Module) -> None:
        """Set the model's parameters to the average."""
        for average, parameter in zip(self.averaged, model.parameters(), strict=True):
            parameter.copy_(average)
