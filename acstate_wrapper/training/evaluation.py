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
  :func:`diagnose` measures it, with the scores of :mod:`acstate_wrapper.code_consistency`.
"""

from __future__ import annotations

import copy
import math
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from acstate_wrapper.code_consistency import (
    MAX_COUNTED_GAP,
    MIN_BLOCK_AGREEMENT,
    MIN_SEED_AGREEMENT,
    Transitions,
    block_agreement,
    counted_inverse_loss,
)
from acstate_wrapper.data import eligible_steps
from acstate_wrapper.markov_check import (
    DETERMINISM_THRESHOLD,
    CodedSteps,
    RarelySeenPairs,
    TwoStepExcess,
    check_steps,
    merges_states,
)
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


def at_chance(loss: float, chance: float) -> bool:
    """Whether an inverse ``loss`` explains less of the action than
    :data:`MIN_ACTION_INFORMATION` of its entropy ``chance`` (``log n_actions``)."""
    return chance - loss < MIN_ACTION_INFORMATION * chance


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
        block_agreement: whether the codes mean the same in the training and the held-out
            block, from 0 to 1 (:func:`~acstate_wrapper.code_consistency.block_agreement`
            of their one-step transitions; None before the codebook starts).
        counted_loss: the held-out one-step inverse loss that the codes' counted latent
            MDP predicts (:func:`~acstate_wrapper.code_consistency.counted_inverse_loss`).
        head_loss: the inverse head's loss on the same held-out pairs (None for objectives
            that do not train it).
        seed_agreement: the adjusted Rand index between the held-out codes of this model
            and of one trained with another seed (None unless asked for: it costs a
            second training; see ``discover(agreement_seeds=2)``).
        determinism: the held-out block's share of one-step transitions that go to their
            (code, action) pair's likeliest next code, counted on the training block
            (:func:`~acstate_wrapper.markov_check.check_steps`; None before the codebook
            starts, or when no pair was seen often enough to tell).
        history_gain: how much better the step before predicts the held-out next codes
            (:func:`~acstate_wrapper.markov_check.history_gain`, counted on the training
            block); with ``determinism`` below the Markov check's threshold, whether
            the spread comes from merged states
            (:func:`~acstate_wrapper.markov_check.merges_states`); ``history_gain_error``
            its standard error.
        two_step: how much more often the held-out codes two steps on are where the
            training block's counted latent MDP predicts than it predicts, with its
            standard error (:func:`~acstate_wrapper.markov_check.two_step_excess`); with
            ``determinism`` below the threshold and no merged states, whether codes change
            at random (:func:`~acstate_wrapper.markov_check.changes_at_random`) rather
            than follow stochastic dynamics.
        rarely_seen: the training block's (code, action) pairs seen too seldom for
            ``determinism``, against the others
            (:class:`~acstate_wrapper.markov_check.RarelySeenPairs`; None before the
            codebook starts or without such pairs): whether the codes of rarely seen
            states spread.
    """

    short_horizon_loss: float | None
    chance_loss: float
    gate_weight: float | None
    memorised: bool
    block_agreement: float | None = None
    counted_loss: float | None = None
    head_loss: float | None = None
    seed_agreement: float | None = None
    determinism: float | None = None
    history_gain: float | None = None
    history_gain_error: float | None = None
    two_step: TwoStepExcess | None = None
    rarely_seen: RarelySeenPairs | None = None

    @property
    def problems(self) -> list[str]:
        """One sentence per problem found; empty when nothing looks wrong."""
        return list(self.problems_by_kind.values())

    @property
    def problems_by_kind(self) -> dict[str, str]:
        """:attr:`problems` keyed by kind: ``"chance"``, ``"gate"``, ``"memorised"``,
        ``"blocks"``, ``"counted"``, ``"markov"``, ``"random"``, ``"rare"``,
        ``"seeds"``."""
        loss, chance, gap = self.short_horizon_loss, self.chance_loss, self.counted_gap
        agreement, seeds, gate = self.block_agreement, self.seed_agreement, self.gate_weight
        determinism, gain, rare = self.determinism, self.history_gain, self.rarely_seen
        rare_text = rare.message() if rare is not None and rare.spread else ""
        checks: list[tuple[str, bool, Callable[[], str]]] = [
            (
                "chance",
                loss is not None and at_chance(loss, chance),
                lambda: (
                    f"the codes predict the agent's actions hardly better than chance on "
                    f"held-out data (inverse loss {loss:.3f} nats at short horizons, chance "
                    f"{chance:.3f}): the encoder may follow exogenous noise (a distractor's "
                    "tile, say) rather than the agent; collect more samples"
                ),
            ),
            (
                "gate",
                gate is not None and gate < GATE_SETTLED,
                lambda: (
                    f"the tile selection gate has not settled (largest weight {gate:.2f} "
                    f"< {GATE_SETTLED}): the code may mix tiles; train longer or collect more "
                    "samples"
                ),
            ),
            (
                "memorised",
                self.memorised,
                lambda: (
                    "the held-out loss pulled away from the training loss (memorisation): "
                    "codes may be time stamps; collect more samples"
                ),
            ),
            (
                "blocks",
                agreement is not None and agreement < MIN_BLOCK_AGREEMENT,
                lambda: (
                    "the codes do not mean the same in the training and held-out blocks "
                    f"(agreement {agreement:.2f} < {MIN_BLOCK_AGREEMENT}: the training "
                    "block's counted latent MDP predicts the held-out transitions worse than "
                    "transitions drawn at random from both blocks): codes may follow time or "
                    "exogenous noise; collect more samples"
                ),
            ),
            (
                "counted",
                gap is not None and abs(gap) > MAX_COUNTED_GAP * chance,
                lambda: (
                    "the inverse head does not agree with the codes' own counted latent "
                    f"MDP (held-out one-step loss {self.head_loss:.3f} nats, the counted MDP "
                    f"predicts {self.counted_loss:.3f}): training has not settled (train "
                    "longer), the head has memorised the training block, or the codes are too "
                    "many for the samples to count"
                ),
            ),
            (
                "markov",
                determinism is not None
                and merges_states(determinism, gain, gain_error=self.history_gain_error),
                lambda: (
                    "the codes' latent MDP is not Markov on the held-out block: "
                    f"{100 * determinism:.1f}% of its one-step transitions go to their "
                    "(code, action) pair's likeliest next code, and the step before "
                    f"predicts {100 * (gain or 0.0):.1f}% more of them, so codes merge states "
                    "with different futures; retrain with `--objective acdf` or collect "
                    "more samples"
                ),
            ),
            (
                "random",
                determinism is not None
                and determinism < DETERMINISM_THRESHOLD
                and not merges_states(determinism, gain, gain_error=self.history_gain_error),
                lambda: self._random_codes_text(),
            ),
            (
                "rare",
                bool(rare_text),
                lambda: rare_text,
            ),
            (
                "seeds",
                seeds is not None and seeds < MIN_SEED_AGREEMENT,
                lambda: (
                    f"another seed finds other codes on the same data (adjusted Rand "
                    f"index {seeds:.2f} < {MIN_SEED_AGREEMENT}): the result depends on the "
                    "seed; collect more samples or train longer"
                ),
            ),
        ]
        return {kind: message() for kind, failed, message in checks if failed}

    def _random_codes_text(self) -> str:
        """The ``"random"`` problem: spread next codes that the step before does not
        predict, with the two-step evidence where it is clear."""
        spread = (
            "the codes' latent MDP is not deterministic on the held-out block: "
            f"{100 * (self.determinism or 0.0):.1f}% of its one-step transitions go to their "
            "(code, action) pair's likeliest next code, and the step before predicts no "
            "more of them beyond chance"
        )
        fix = (
            "the encoder is wrong on part of the frames, often under exogenous noise; "
            "collect more samples"
        )
        step = self.two_step  # the spread is not from merged states here
        if step is not None and step.codes_change_at_random:
            return (
                f"{spread}; two steps on, the codes are where the counted latent MDP "
                f"predicts {100 * step.excess:.1f}% more often than it "
                "predicts (a frame coded wrongly, the next one right), which stochastic "
                f"dynamics do not do: the codes change at random; {fix}"
            )
        return (
            f"{spread}: AC-State assumes deterministic controllable dynamics, and there "
            f"such spread means codes that change at random ({fix}); in an env whose "
            "controllable dynamics are stochastic it may be the env's own"
        )

    @property
    def counted_gap(self) -> float | None:
        """:attr:`head_loss` minus :attr:`counted_loss` (nats), when both were measured."""
        if self.head_loss is None or self.counted_loss is None:
            return None
        return self.head_loss - self.counted_loss

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "counted_gap": self.counted_gap, "problems": self.problems}


class HeldOutProbe:
    """A fixed set of pairs of one part, scored in evaluation mode."""

    def __init__(
        self, pairs: PairSource, max_k: int, n_pairs: int, seed: int, warmup_k: int = 4
    ) -> None:
        self.pairs = pairs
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


class Plateau:
    """Whether a held-out loss has stopped falling: ``patience`` validations in a row
    without a fall of at least ``tolerance`` below the best so far (the warm-up's end;
    whether the head has learned what it can before the merge test)."""

    def __init__(self, patience: int, tolerance: float) -> None:
        self.patience, self.tolerance = patience, tolerance
        self.best, self.stale = float("inf"), 0

    def update(self, loss: float) -> bool:
        """Count ``loss``; True when it is a new best (by more than ``tolerance``)."""
        if loss < self.best - self.tolerance:
            self.best, self.stale = loss, 0
            return True
        self.stale += 1
        return False

    @property
    def plateaued(self) -> bool:
        return self.stale >= self.patience


class EarlyStopping:
    """The best state so far by validation loss, and whether patience has run out (a
    :class:`Plateau` with no tolerance: any fall counts)."""

    def __init__(self, model: ACStateModel, patience: int) -> None:
        self.plateau = Plateau(patience, 0.0)
        self.best_step = 0
        self.best_state: dict[str, Any] = copy.deepcopy(model.state_dict())

    def update(self, model: ACStateModel, step: int, val_loss: float) -> None:
        if self.plateau.update(val_loss):
            self.best_step = step
            self.best_state = copy.deepcopy(model.state_dict())

    @property
    def should_stop(self) -> bool:
        return self.plateau.plateaued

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


@torch.no_grad()
def one_step_codes(
    model: ACStateModel, pairs: PairSource, chunk: int = 1024
) -> tuple[Transitions, float]:
    """The codes of every random-action step of a part, its action and the next step's
    code, with the inverse head's mean loss on them at ``k = 1`` (evaluation mode)."""
    steps = eligible_steps(pairs.part)
    model.eval()
    now, later, loss = [], [], 0.0
    for start in range(0, len(steps), chunk):
        t = steps[start : start + chunk]
        batch = pairs.batch(t, np.ones(len(t), dtype=np.int64))
        first, second = encode_pair(model, batch)
        logits = model.inverse_logits(first.quantized.vectors, second.quantized.vectors, batch.k)
        loss += float(F.cross_entropy(logits, batch.actions, reduction="sum"))
        now.append(first.quantized.codes.cpu().numpy())
        later.append(second.quantized.codes.cpu().numpy())
    model.train()
    codes = Transitions(np.concatenate(now), pairs.part.actions[steps], np.concatenate(later))
    return codes, loss / len(steps)


def diagnose(
    model: ACStateModel,
    train_pairs: PairSource,
    val_probe: HeldOutProbe,
    memorised: bool,
    trains_inverse: bool,
) -> TrainDiagnosis:
    """Every check of :class:`TrainDiagnosis` but the seeds' on a trained model: the
    held-out inverse loss, the gate, and the one-step codes of both time blocks."""
    n_actions = model.config.n_actions
    diagnosis = TrainDiagnosis(
        short_horizon_loss=val_probe.short_inverse_loss(model) if trains_inverse else None,
        chance_loss=math.log(n_actions),
        gate_weight=float(model.encoder.token_weights().max()) if model.tokenised else None,
        memorised=memorised,
    )
    if model.per_token:  # no codebook yet: no codes to count
        return diagnosis
    fitted, _ = one_step_codes(model, train_pairs)
    held_out, head_loss = one_step_codes(model, val_probe.pairs)
    markov = check_steps(
        CodedSteps.at(held_out, eligible_steps(val_probe.pairs.part)),
        n_actions,
        fitted=CodedSteps.at(fitted, eligible_steps(train_pairs.part)),
    )
    return replace(
        diagnosis,
        block_agreement=block_agreement(fitted, held_out, n_actions),
        counted_loss=counted_inverse_loss(fitted, held_out, n_actions),
        head_loss=head_loss if trains_inverse else None,
        determinism=None if markov.markov is None else markov.determinism,
        history_gain=markov.history_gain,
        history_gain_error=markov.history_gain_error,
        two_step=markov.two_step,
        rarely_seen=markov.rarely_seen,
    )
