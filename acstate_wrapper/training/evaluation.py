"""What the training loop measures between gradient steps, and what it decides from it.

* :class:`HeldOutProbe`: the objective's main loss on a fixed set of pairs in evaluation
  mode (codes without noise), the per-tile losses that point the tile-selection gate,
  and the bottleneck's noise scale (the merge radius of the codebook);
* :class:`EarlyStopping`: keeps the best checkpoint by validation loss and says when
  ``patience`` validations brought no improvement (cf. SB3's
  ``StopTrainingOnNoModelImprovement``);
* :class:`MemorisationMonitor`: warns once when the held-out loss pulls away from the
  training loss (codes acting as time stamps rather than agent states);
* :class:`TrainDiagnosis`: after training, what says (without ground truth) that the
  codes are not to be trusted; a :class:`DiscoveryWarning` names each problem.
"""

from __future__ import annotations

import copy
import warnings
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from acstate_wrapper.nn.model import ACStateModel
from acstate_wrapper.training.objectives import ObjectiveSpec, encode_pair, per_token_nll
from acstate_wrapper.training.pairs import PairSource


class MemorisationWarning(UserWarning):
    """The encoder fits the training block far better than the held-out block."""


class DiscoveryWarning(UserWarning):
    """The trained codes should not be trusted (see :attr:`TrainDiagnosis.problems`)."""


MIN_ACTION_INFORMATION = 0.05
"""The least fraction of the action's entropy (``log n_actions``) that codes of the agent's
state must explain at short horizons on held-out data. Codes of exogenous noise explain
none of it: NineMaze at 1,000 samples selected a distractor's tile, and its held-out loss
(1.50 nats) exceeded chance (log 4 = 1.39)."""
GATE_SETTLED = 0.9
"""The selection gate has settled when one tile holds at least this weight."""


@dataclass(frozen=True)
class TrainDiagnosis:
    """Signs, measured without ground truth, that the codes are not the agent's state.

    Attributes:
        short_horizon_loss: the multi-step inverse loss at ``k <= warmup_k`` on held-out
            pairs (None for objectives that do not train the inverse model).
        chance_loss: ``log(n_actions)``, the loss of codes that say nothing about actions.
        gate_weight: the selected tile's weight (None without a tile-token encoder).
        memorised: the memorisation check fired during training.
    """

    short_horizon_loss: float | None
    chance_loss: float
    gate_weight: float | None
    memorised: bool

    @property
    def problems(self) -> list[str]:
        """One sentence per problem found; empty when nothing looks wrong."""
        return list(self.problems_by_kind.values())

    @property
    def problems_by_kind(self) -> dict[str, str]:
        """:attr:`problems` keyed by kind: ``"chance"``, ``"gate"``, ``"memorised"``."""
        found = {}
        loss, chance = self.short_horizon_loss, self.chance_loss
        if loss is not None and chance - loss < MIN_ACTION_INFORMATION * chance:
            found["chance"] = (
                f"the codes predict the agent's actions hardly better than chance on held-out "
                f"data (inverse loss {loss:.3f} nats at short horizons, chance "
                f"{chance:.3f}): the encoder may follow exogenous noise (a distractor's "
                "tile, say) rather than the agent; collect more samples"
            )
        if self.gate_weight is not None and self.gate_weight < GATE_SETTLED:
            found["gate"] = (
                f"the tile selection gate has not settled (largest weight "
                f"{self.gate_weight:.2f} < {GATE_SETTLED}): the code may mix tiles; train "
                "longer or collect more samples"
            )
        if self.memorised:
            found["memorised"] = (
                "the held-out loss pulled away from the training loss (memorisation): "
                "codes may be time stamps; collect more samples"
            )
        return found

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "problems": self.problems}


class HeldOutProbe:
    """A fixed set of pairs of one part, scored in evaluation mode."""

    def __init__(
        self, pairs: PairSource, max_k: int, n_pairs: int, seed: int, warmup_k: int = 4
    ) -> None:
        rng = np.random.default_rng(seed)
        self.batch = pairs.sample(n_pairs, max_k, rng)
        self.short = pairs.sample(n_pairs, min(warmup_k, max_k), rng)

    @torch.no_grad()
    def token_losses(self, model: ACStateModel) -> torch.Tensor:
        """``[n_tiles]`` inverse loss of each tile's own code at short horizons."""
        model.eval()
        now, later = encode_pair(model, self.short)
        logits = model.inverse_logits(now.quantized.vectors, later.quantized.vectors, self.short.k)
        model.train()
        return per_token_nll(logits, self.short.actions)

    @torch.no_grad()
    def short_inverse_loss(self, model: ACStateModel) -> float:
        """Multi-step inverse loss of the codes at short horizons (``k <= warmup_k``)."""
        model.eval()
        now, later = encode_pair(model, self.short)
        logits = model.inverse_logits(now.quantized.vectors, later.quantized.vectors, self.short.k)
        model.train()
        if model.per_token:  # no codebook yet: the gate's choice of tile
            return float(per_token_nll(logits, self.short.actions)[model.encoder.selected_token()])
        return float(F.cross_entropy(logits, self.short.actions))

    @torch.no_grad()
    def noise_std(self, model: ACStateModel) -> float:
        """Mean standard deviation of the Gaussian bottleneck's noise on these steps."""
        model.eval()
        log_var = self.batch.encode(model, self.batch.now).log_var
        model.train()
        return float((0.5 * log_var).exp().mean())

    @torch.no_grad()
    def loss(self, model: ACStateModel, objective: ObjectiveSpec) -> tuple[float, torch.Tensor]:
        """The objective's main loss and the codes of the pairs' first observations."""
        model.eval()
        terms = objective(model, self.batch)
        codes = self.batch.encode(model, self.batch.now).quantized.codes
        model.train()
        return float(terms[objective.main_loss]), codes


class EarlyStopping:
    """The best state so far by validation loss, and whether patience has run out."""

    def __init__(self, model: ACStateModel, patience: int) -> None:
        self.patience = patience
        self.best_loss, self.best_step = float("inf"), 0
        self.best_state: dict[str, Any] = copy.deepcopy(model.state_dict())
        self.stale = 0

    def update(self, model: ACStateModel, step: int, val_loss: float) -> None:
        if val_loss < self.best_loss:
            self.best_loss, self.best_step = val_loss, step
            self.best_state = copy.deepcopy(model.state_dict())
            self.stale = 0
        else:
            self.stale += 1

    @property
    def should_stop(self) -> bool:
        return self.stale >= self.patience

    def restore_best(self, model: ACStateModel) -> None:
        model.load_state_dict(self.best_state)


class MemorisationMonitor:
    """Warns (once) when held-out minus training loss exceeds ``gap`` nats."""

    def __init__(self, gap: float) -> None:
        self.gap = gap
        self.memorised = False

    def check(self, step: int, val_loss: float, train_loss: float) -> None:
        if val_loss - train_loss <= self.gap or self.memorised:
            return
        self.memorised = True
        warnings.warn(
            MemorisationWarning(
                f"at step {step} the held-out inverse loss ({val_loss:.3f}) is "
                f"{val_loss - train_loss:.2f} nats above the training loss "
                f"({train_loss:.3f}): the encoder is memorising the trajectory (codes "
                "act as time stamps, not agent states). Use more data, a stronger "
                "bottleneck (fewer codes, higher kl_weight) or the tiles encoder."
            ),
            stacklevel=4,
        )


class WarmUpPlateau:
    """Whether the warm-up's held-out loss has stopped falling: ``patience`` validations
    in a row without a fall of at least ``tolerance`` below the best so far."""

    def __init__(self, patience: int, tolerance: float) -> None:
        self.patience, self.tolerance = patience, tolerance
        self.best, self.stale = float("inf"), 0

    def update(self, loss: float) -> None:
        if loss < self.best - self.tolerance:
            self.best, self.stale = loss, 0
        else:
            self.stale += 1

    @property
    def plateaued(self) -> bool:
        return self.stale >= self.patience
