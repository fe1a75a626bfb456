"""How much each input element's change depends on the action: the encoder's input weights.

In an Ex-BMDP the exogenous noise evolves whatever the agent does, so an input element
that only noise drives changes the same way under every action, and one the agent
drives does not. For every element of the encoder's prepared input, a one-way analysis
of variance of its change ``x_{t+k} - x_t`` (and of the change's size) across the
random first actions ``a_t`` gives an F statistic: about 1 where the action makes no
difference, large where it does (the largest over ``k = 1 .. max_k``, so an element the
action moves only a few steps later, through momentum, counts too).

:meth:`ActionDependence.weights` turns it into a weight per element, ``sqrt(F /
F_max)`` with the floor :data:`MIN_INPUT_WEIGHT`: the square root of a signal-to-noise
ratio is a matched filter's weight (the encoder has standardised each element already),
and an element independent of the action (F near 1) is read at ``sqrt(1 / F_max)``, so
the clearer the agent's signal, the harder the noise is turned down. Where no element
passes the F that an independent one passes by chance :data:`SIGNIFICANCE` (over all
elements and horizons at once), every weight is 1. So the encoder starts out reading
the agent and barely the noise, and can still learn to read any element. F also grows
with how often the agent is somewhere, so a cell it seldom visits starts out read
weakly too (tried: weights against the median F of the dependent elements, which read
such cells in full, left the warm-up of the case below at chance).

The inverse model's gradient comes from the action signal in its input; under large
distractors over a small agent that signal starts tiny against the noise and the
warm-up can sit at chance for thousands of steps.
``MiniGridEmpty8x8Overlay-v0``, 20,000 samples: unweighted, seed 0's narrow warm-up
stayed at chance for 1,800 steps, and 2 of 5 seeds left chance; weighted at the narrow
restart (the trainer's default), 4 of 5 did (see ``benchmarks/results/NOTES.md``,
"Inputs weighted by their action dependence").

Example:
    >>> import numpy as np, torch
    >>> from acstate_wrapper.data import Trajectory
    >>> rng = np.random.default_rng(0)
    >>> actions = rng.integers(2, size=400)
    >>> x = np.zeros((401, 2), np.float32)
    >>> x[1:, 0] = np.cumsum(actions)  # the agent: moves with action 1
    >>> x[:, 1] = rng.random(401)  # exogenous noise
    >>> part = Trajectory(x, actions, 2, np.ones(400, bool), np.arange(400, 0, -1))
    >>> rows = lambda t: torch.from_numpy(x[t])
    >>> weights = action_dependence(part, rows, max_k=1).weights()
    >>> bool(weights[0] == 1.0 and weights[1] < 0.2)
    True
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from scipy.stats import f as f_distribution

from acstate_wrapper.data import Trajectory, eligible_steps

Rows = Callable[[np.ndarray], torch.Tensor]
"""Steps of a trajectory part -> the encoder's prepared input of their observations."""

MIN_INPUT_WEIGHT = 0.05
"""The least weight: an element whose change looks independent of the action is read at
a twentieth of its standardised scale, not dropped (the encoder can still learn to read
it, e.g. an endogenous element the statistic misses)."""
SIGNIFICANCE = 1e-3
"""The chance that any element independent of the action passes the critical F."""


@dataclass(frozen=True)
class ActionDependence:
    """Each input element's F statistic against the first action, and the critical F.

    Attributes:
        statistic: the largest F over the horizons, shaped like one prepared input.
        critical: the F that an element independent of the action passes with chance
            :data:`SIGNIFICANCE` at most, over every element and horizon.
    """

    statistic: torch.Tensor
    critical: float

    @property
    def dependent_share(self) -> float:
        """The share of elements whose change depends on the action."""
        return float((self.statistic > self.critical).double().mean())

    def weights(self, floor: float = MIN_INPUT_WEIGHT) -> torch.Tensor:
        """``float32`` weights in ``[floor, 1]`` (see the module docstring); all 1 where no
        element depends on the action (then there is nothing to prefer)."""
        top = float(self.statistic.max()) if self.statistic.numel() else 0.0
        if not top > self.critical:
            return torch.ones(self.statistic.shape, dtype=torch.float32)
        signal = self.statistic.clamp(min=0.0) / top
        return signal.sqrt().clamp(min=floor).to(torch.float32)


@torch.no_grad()
def action_dependence(
    part: Trajectory, rows: Rows, max_k: int, chunk: int = 1024
) -> ActionDependence:
    """Every input element's F statistic against the first action, the largest over
    ``k = 1 .. max_k`` (``rows(t)``: the encoder's prepared input of the observations at
    steps ``t`` of ``part``). Only random-action steps whose segment reaches ``t + k``
    count, as for training pairs.
    """
    steps = eligible_steps(part)
    best: torch.Tensor | None = None
    degrees, tests = (1, 1), 0
    for k in range(1, max_k + 1):
        reach = steps[part.horizon[steps] >= k]
        if len(np.unique(part.actions[reach])) < 2:
            continue
        statistic, k_degrees = _f_statistic(rows, reach, k, part, chunk)
        best = statistic if best is None else torch.maximum(best, statistic)
        degrees = degrees if tests else k_degrees  # the shortest horizon has the most pairs
        tests += 2 * statistic.numel()  # the signed change and its size
    if best is None:
        return ActionDependence(torch.zeros(rows(steps[:1]).shape[1:], dtype=torch.float64), np.inf)
    return ActionDependence(best, float(f_distribution.isf(SIGNIFICANCE / tests, *degrees)))


def _f_statistic(
    rows: Rows, steps: np.ndarray, k: int, part: Trajectory, chunk: int
) -> tuple[torch.Tensor, tuple[int, int]]:
    """One-way ANOVA across ``a_t`` of every element's change ``x_{t+k} - x_t`` and of
    its size ``|x_{t+k} - x_t|``: the larger F of the two (the signed change tells a
    step left from one right, the size a move from a stay) and its degrees of freedom."""
    n_actions = part.n_actions
    sums = squares = None
    counts = torch.zeros(n_actions, dtype=torch.float64)
    for start in range(0, len(steps), chunk):
        t = steps[start : start + chunk]
        change = rows(t + k).cpu().double() - rows(t).cpu().double()
        both = torch.stack([change, change.abs()], 1)  # [B, 2, ...]
        if sums is None or squares is None:
            sums = torch.zeros((n_actions, *both.shape[1:]), dtype=torch.float64)
            squares = torch.zeros(both.shape[1:], dtype=torch.float64)
        actions = torch.from_numpy(part.actions[t])
        sums.index_add_(0, actions, both)
        counts += torch.bincount(actions, minlength=n_actions).to(torch.float64)
        squares += both.square().sum(0)
    assert sums is not None and squares is not None  # steps is never empty here
    total, seen = counts.sum(), counts > 0
    groups = int(seen.sum())
    mean = sums.sum(0) / total
    shape = (-1,) + (1,) * (sums.dim() - 1)
    between = (sums[seen].square() / counts[seen].view(shape)).sum(0) - total * mean.square()
    between = between.clamp(min=0.0)
    within = (squares - total * mean.square() - between).clamp(min=0.0)
    degrees = (groups - 1, max(1, int(total) - groups))
    between_mean, within_mean = between / degrees[0], within / degrees[1]
    tiny = 1e-12 * float(within_mean.max() + between_mean.max() + 1e-30)
    return (between_mean / (within_mean + tiny)).amax(0), degrees
