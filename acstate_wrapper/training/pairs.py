"""Training pairs ``(x_t, x_{t+k}, a_t, k)`` drawn from one part of a trajectory."""

from __future__ import annotations

import numpy as np
import torch

from acstate_wrapper.data import Trajectory, eligible_steps, sample_pairs
from acstate_wrapper.nn.model import ACStateModel
from acstate_wrapper.training.objectives import PairBatch

PREPARED_CACHE_BYTES = 1 << 30
"""The most memory :class:`PairSource` spends on prepared encoder inputs for one part."""


class PairSource:
    """Pairs ``(x_t, x_{t+k}, a_t, k)`` from one part of the trajectory.

    When the objective reads no raw observations (``cache``), the encoder's
    parameter-free input preparation (scaling, channels first, pooling image tiles) runs
    once over the part and the batches carry its output (if it fits in
    :data:`PREPARED_CACHE_BYTES`): on NineMaze pixels, preparing each batch afresh cost
    ten times the network's forward and backward pass. Over the budget, each batch is
    prepared afresh into the cache's contiguous layout: the CNN's channels-first input
    is otherwise a permuted view of channels-last frames, and convolutions over the two
    layouts round differently (1e-8 in the output, 1e-5 in the gradients), so a run
    would train apart from the same run below the budget.
    """

    def __init__(self, part: Trajectory, model: ACStateModel, cache: bool) -> None:
        self.part, self.device = part, model.device
        self.cache = cache
        self.encoder = model.encoder  # its preparation has no parameters
        self.inputs = prepared_inputs(model, part.observations) if cache else None
        self.features = False

    @torch.no_grad()
    def freeze(self, model: ACStateModel, chunk: int = 1024) -> None:
        """From now on batches carry the encoder's output for every step, computed once
        here: call it when the encoder stops learning (then only the bottleneck and the
        heads train, and a step costs no encoder pass). The output is small (``out_dim``
        floats a step), so it is kept where the prepared inputs did not fit
        :data:`PREPARED_CACHE_BYTES` too, prepared a chunk at a time: the default house
        (16,000 training frames of 12 views, 2.4 GB prepared) otherwise ran the encoder
        forward and backward at every step of its quantizing phase, at a learning rate
        of 0. Not for an objective that reads raw observations, nor past that budget."""
        if not self.cache or self.features:
            return
        was_training = model.training
        model.eval()
        first = model.encoder_output(self._prepared(0, 1), from_prepared=True)
        if not _fits_cache(first, len(self.part.observations)):
            model.train(was_training)
            return
        self.inputs = torch.cat(
            [
                model.encoder_output(self._prepared(start, start + chunk), True)
                for start in range(0, len(self.part.observations), chunk)
            ]
        )
        model.train(was_training)
        self.features = True

    def _prepared(self, start: int, stop: int) -> torch.Tensor:
        """The prepared encoder inputs of steps ``start .. stop-1`` (from the cache where
        they fit it)."""
        if self.inputs is not None:
            return self.inputs[start:stop]
        return prepare(self.encoder, self.part.observations[start:stop], self.device)

    def batch(self, t: np.ndarray, k: np.ndarray) -> PairBatch:
        source = self.part.observations
        if self.inputs is not None:
            now, later = self.inputs[t], self.inputs[t + k]
        elif self.cache:  # over the budget
            now = prepare(self.encoder, source[t], self.device)
            later = prepare(self.encoder, source[t + k], self.device)
        else:
            now, later = torch.from_numpy(source[t]), torch.from_numpy(source[t + k])
        return PairBatch(
            now=now.to(self.device),
            later=later.to(self.device),
            actions=torch.from_numpy(self.part.actions[t]).to(self.device),
            k=torch.from_numpy(k).to(self.device),
            prepared=self.cache and not self.features,
            features=self.features,
        )

    def sample(self, n_pairs: int, max_k: int, rng: np.random.Generator) -> PairBatch:
        return self.batch(*sample_pairs(self.part, n_pairs, max_k, rng))

    def mixed_horizons(
        self, n_pairs: int, n_short: int, short_k: int, max_k: int, rng: np.random.Generator
    ) -> PairBatch:
        """``n_short`` pairs with ``k <= short_k``, the rest with ``k <= max_k``."""
        t_short, k_short = sample_pairs(self.part, n_short, short_k, rng)
        t_long, k_long = sample_pairs(self.part, n_pairs - n_short, max_k, rng)
        return self.batch(np.concatenate([t_short, t_long]), np.concatenate([k_short, k_long]))

    def prepared_rows(self, t: np.ndarray) -> torch.Tensor:
        """The encoder's prepared input of the observations at steps ``t`` (from the cache
        while it holds prepared inputs)."""
        if self.inputs is not None and not self.features:
            return self.inputs[torch.from_numpy(t).to(self.inputs.device)]
        return prepare(self.encoder, self.part.observations[t], self.device)

    def spread_steps(self, n_sample: int) -> np.ndarray:
        """Up to ``n_sample`` evenly spaced random-action steps of the part."""
        steps = eligible_steps(self.part)
        return steps[np.linspace(0, len(steps) - 1, min(n_sample, len(steps))).astype(np.int64)]

    def spread_sample(self, n_sample: int = 4096, raw: bool = False) -> torch.Tensor:
        """Encoder inputs (prepared when :attr:`prepared`, raw observations with ``raw``) of
        up to ``n_sample`` evenly spaced random-action steps."""
        index = self.spread_steps(n_sample)
        if self.inputs is None or raw:
            return torch.from_numpy(self.part.observations[index]).to(self.device)
        return self.inputs[index]

    @property
    def prepared(self) -> bool:
        """Whether the part's prepared inputs are cached (then :meth:`spread_sample` gives
        them rather than raw observations)."""
        return self.inputs is not None


@torch.no_grad()
def prepare(
    encoder: torch.nn.Module, observations: np.ndarray, device: torch.device
) -> torch.Tensor:
    """``encoder.prepared`` of raw observations, contiguous as the cache holds them: the
    CNN's channels-first input is otherwise a permuted view of channels-last frames."""
    return encoder.prepared(torch.from_numpy(observations).to(device)).contiguous()


@torch.no_grad()
def prepared_inputs(
    model: ACStateModel, observations: np.ndarray, chunk: int = 256
) -> torch.Tensor | None:
    """``model.encoder.prepared`` of every observation, or None if over the budget."""
    first = prepare(model.encoder, observations[:1], model.device)
    if not _fits_cache(first, len(observations)):
        return None
    inputs = torch.empty(
        (len(observations), *first.shape[1:]), dtype=first.dtype, device=first.device
    )
    for start in range(0, len(observations), chunk):
        inputs[start : start + chunk] = prepare(
            model.encoder, observations[start : start + chunk], model.device
        )
    return inputs


def _fits_cache(first: torch.Tensor, steps: int) -> bool:
    """Whether ``steps`` rows like ``first`` (one step's, batched) fit
    :data:`PREPARED_CACHE_BYTES`: the one budget of the prepared inputs and of the frozen
    encoder's output."""
    return first.numel() * first.element_size() * steps <= PREPARED_CACHE_BYTES
