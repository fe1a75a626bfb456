"""Is the discovered latent MDP Markov? A check on held-out codes, with the fix to try.

AC-State's multi-step inverse loss can tie between the true encoder and one that merges
states whose futures differ (Levine, Stone and Zhang, 2024; see
:mod:`acstate_wrapper.exact_losses`). The merged codes then make a latent MDP that is
not Markov: in an environment whose controllable dynamics are deterministic, the
counted transitions of a ``(code, action)`` pair spread over several next codes, and
plans in that MDP go astray. :func:`markov_check` measures how deterministic the
held-out transitions are (against the training codes' counted successors, where
given; and, given one, how well a forward model predicts them) and says when to
retrain with ``--objective acdf``. Stochastic dynamics, and codes that
change at random on held-out frames, spread a pair's next codes too; given the training
codes, :func:`history_gain` tells merged states apart from both: only for merged states
does the step before predict the next code better. The pairs seen too seldom to count
in that figure are weighed apart (:class:`RarelySeenPairs`): where their transitions
spread more than the others', the codes of rarely seen states are not to be trusted.

Example:
    >>> codes = np.array([0, 1, 0, 1, 0, 1, 0])     # 0 -> 1 -> 0 ...: deterministic
    >>> actions = np.zeros(6, dtype=np.int64)
    >>> markov_check(codes, actions, min_count=1).markov
    True
    >>> merged = np.array([0, 0, 1, 0, 0, 1, 0])    # 0 goes on to 0 or to 1
    >>> report = markov_check(merged, actions, min_count=1)
    >>> report.markov, round(report.determinism, 3)
    (False, 0.667)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy import sparse

from acstate_wrapper.code_consistency import Transitions, lookup

DETERMINISM_THRESHOLD = 0.98
"""Below this share of held-out transitions going to their pair's likeliest next code,
the latent MDP is reported as not Markov: an encoder right on 99% of steps (the accuracy
a result needs to be trusted) keeps about 0.98 of transitions, both ends right. Measured
on the generality benchmark (5 seeds a case): every seed that met its targets scored
99.8-100%; FrozenLake8x8Overlay's, at 10-20% DDE, 96.1-98.6%, which 0.95 let pass."""

MIN_PAIR_COUNT = 20
"""The transitions a (code, action) pair needs to be judged by the Markov check; fewer
transitions than this in all are also too few for the rarely seen pairs' share (TaxiOverlay
seed 1: 4 of 7 to the likeliest next code)."""

FORWARD_FLOOR = 1e-6
"""The forward model's probability of a held-out transition it never predicted."""

MIN_HISTORY_GAIN = 0.01
"""The least :func:`history_gain` (a share of held-out transitions) that says spread
transitions come from merged states. Synthetic checks (20,000 random steps, ground-truth
codes, the last fifth held out): a Markov latent MDP scores 0 in deterministic FrozenLake
and CliffWalking and -0.011 in slippery FrozenLake; codes with 1-3% random errors -0.001
to +0.005; two pairs of states merged +0.005 (4x4 FrozenLake) to +0.068 (8x8); every
other state merged +0.06. Trained codes (1 thread, default ``TrainConfig``, fresh
held-out run): CliffWalkingOverlay seed 4, 92.8% accurate, 93.3% deterministic, -0.0003:
its errors are frames coded at random, not merged states."""

MIN_TWO_STEP_EXCESS = 0.01
"""The least :func:`two_step_excess` (a share of held-out two-step transitions, and at
least two standard errors) that says spread transitions come from codes that change at
random rather than from stochastic dynamics. Synthetic checks (20,000 random steps, the
last fifth held out): ground-truth codes of slippery FrozenLake 4x4 and 8x8 and slippery
CliffWalking score -0.007 to -0.014; codes of the deterministic ones with 10% and 30% of
frames coded at random +0.096 to +0.17 (2%: +0.014 to +0.024)."""

HISTORY_PRIOR = 2.0
"""Pseudo-transitions of ``P(c' | c, a)`` behind each counted
``P(c' | c_prev, a_prev, c, a)`` of :func:`history_gain`: a context seen once or twice
predicts what its pair does."""


@dataclass
class SplitPair:
    """A ``(code, action)`` pair whose held-out transitions miss its likeliest next code
    (``top_share`` of its ``count`` held-out transitions go there; ``successors``: their
    next codes, counted)."""

    code: int
    action: int
    count: int
    top_share: float
    successors: dict[int, int]


@dataclass(frozen=True)
class RarelySeenPairs:
    """How consistent the codes of rarely seen states are: the training codes' (code,
    action) pairs seen at least twice but fewer than ``min_count`` times, which the
    determinism figure leaves out, against the pairs seen more often.

    A random walk reaches some states seldom (CliffWalking's far cells: 12-54 of 16,000
    training frames); where the encoder does not tell them apart, their frames spread
    over the codes of their neighbours, and their pairs' transitions spread too. They
    take too small a share of the transitions to move the determinism figure, yet the
    dynamics difference error weighs every visited pair alike. Measured on the generality
    benchmark's training runs (``benchmarks/results/NOTES.md``, session 36): the seeds
    that met their targets kept 100% of such pairs' transitions on their likeliest next
    code (NineMaze's grid at 3,000 samples: 874 transitions of 72 pairs) or had none
    (the arm, ResetMaze), while 8 seeds of CliffWalking's and FrozenLake8x8's overlays
    and CliffWalking's panel, at 1.2-18% DDE, kept 75-94%. Wrong frames of commonly seen
    states under unseen noise (FrozenLakeOverlay seed 0: 4 of 3,000 held out) are out
    of its reach.

    Attributes:
        determinism: the share of those pairs' transitions that go to their pair's
            likeliest next code (counted on the same transitions, so it leans high).
        transitions: how many transitions they hold.
        pairs: how many such pairs there are.
        reference: the same share over the pairs seen ``min_count`` times or more
            (1 where there are none).
        threshold: the determinism threshold of the Markov check.
        min_count: the Markov check's count of a well-seen pair; fewer transitions in
            all than that are too few to tell (:data:`MIN_PAIR_COUNT`).
    """

    determinism: float
    transitions: int
    pairs: int
    reference: float
    threshold: float = DETERMINISM_THRESHOLD
    min_count: int = MIN_PAIR_COUNT

    @property
    def standard_error(self) -> float:
        """The binomial standard error of :attr:`determinism`."""
        share = self.determinism
        return math.sqrt(share * (1.0 - share) / self.transitions)

    @property
    def spread(self) -> bool:
        """Whether the rarely seen pairs, on ``min_count`` transitions or more, fall below
        the threshold and below the others' share by ``1 - threshold`` and two standard
        errors: not the environment's own stochasticity (which spreads every pair's
        transitions), but codes that do not hold rarely seen states apart.

        Example:
            >>> RarelySeenPairs(0.94, 500, 50, reference=1.0).spread
            True
            >>> RarelySeenPairs(0.5, 10, 4, reference=1.0).spread   # too few to tell
            False
        """
        gap = self.reference - self.determinism
        return (
            self.transitions >= self.min_count
            and self.determinism < self.threshold
            and clearly_above(gap, self.standard_error, 1.0 - self.threshold)
        )

    def message(self) -> str:
        """The finding and its fix, for a report."""
        return (
            f"the codes of rarely seen states are not consistent: {100 * self.determinism:.1f}% "
            f"of the {self.transitions} training transitions of the {self.pairs} (code, action) "
            "pairs seen fewer than the Markov check's count go to their pair's likeliest next "
            f"code, against {100 * self.reference:.1f}% for the pairs seen more often; the "
            "encoder does not tell those states apart, so their codes and dynamics are not to "
            "be trusted; collect more samples, or samples that reach those states more often"
        )


def rarely_seen_pairs(
    counted: Successors, min_count: int, threshold: float = DETERMINISM_THRESHOLD
) -> RarelySeenPairs | None:
    """:class:`RarelySeenPairs` of counted transitions (None where no pair was seen at
    least twice and fewer than ``min_count`` times)."""
    rare = (counted.totals >= 2) & (counted.totals < min_count)
    if not rare.any():
        return None
    well = counted.totals >= min_count
    reference = counted.top_counts[well].sum() / counted.totals[well].sum() if well.any() else 1.0
    return RarelySeenPairs(
        determinism=float(counted.top_counts[rare].sum() / counted.totals[rare].sum()),
        transitions=int(counted.totals[rare].sum()),
        pairs=int(rare.sum()),
        reference=float(reference),
        threshold=threshold,
        min_count=min_count,
    )


@dataclass
class MarkovReport:
    """What :func:`markov_check` found.

    Attributes:
        determinism: share of held-out transitions (of well-visited pairs) that go to
            their pair's most frequent next code, counted on the training codes where
            given (else on the held-out ones); 1 for a Markov latent MDP of a
            deterministic environment whose codes mean the same in both runs.
        transitions: how many held-out transitions were counted.
        split_pairs: the counted pairs below the threshold, those that miss the most
            transitions first.
        forward_loss: held-out ``-log P(c' | c, a)`` (nats) under the given forward
            model, or None.
        markov: whether ``determinism`` reaches the threshold; None when no pair was
            seen ``min_count`` times, so the check could not tell (many codes, or a
            short run).
        threshold: that threshold.
        min_count: the visits a pair needs to be counted (in the training codes, where
            given).
        history_gain: :func:`history_gain` against the training codes, or None (not
            given them); ``history_gain_error`` its standard error.
        two_step: :func:`two_step_excess` against the training codes, or None.
        on_training: whether the pairs' likeliest next codes were counted on the
            training codes.
        rarely_seen: the training codes' rarely seen pairs (:class:`RarelySeenPairs`),
            or None (not given them, or no such pair).
    """

    determinism: float
    transitions: int
    split_pairs: list[SplitPair] = field(default_factory=list)
    forward_loss: float | None = None
    markov: bool | None = True
    threshold: float = DETERMINISM_THRESHOLD
    min_count: int = MIN_PAIR_COUNT
    history_gain: float | None = None
    history_gain_error: float | None = None
    on_training: bool = False
    two_step: TwoStepExcess | None = None
    rarely_seen: RarelySeenPairs | None = None

    @property
    def merges_states(self) -> bool:
        """Whether the spread comes from merged states (see :func:`merges_states`)."""
        return merges_states(
            self.determinism, self.history_gain, self.threshold, self.history_gain_error
        )

    @property
    def changes_at_random(self) -> bool:
        """Whether the spread comes from codes that change at random (see
        :func:`changes_at_random`)."""
        return changes_at_random(
            self.determinism,
            self.history_gain,
            self.two_step,
            self.threshold,
            self.history_gain_error,
        )

    def message(self) -> str:
        """One paragraph for a report: the finding and, if not Markov, the fix; then
        whether the codes of rarely seen states are consistent, where they are not."""
        rare = self.rarely_seen
        caveat = f" Besides, {rare.message()}." if rare is not None and rare.spread else ""
        return self._verdict() + caveat

    def _verdict(self) -> str:
        if self.markov is None:
            return (
                "The Markov check could not tell: no (code, action) pair was seen "
                f"{self.min_count} times in the run that counts its next codes. Score a "
                "longer run (`--samples`, `--eval-samples`); many codes for few steps can "
                "also mean codes that split states."
            )
        where = (
            "the next code their (code, action) pair leads to most often in the training run"
            if self.on_training
            else "their (code, action) pair's most frequent next code"
        )
        share = f"{100 * self.determinism:.1f}% of {self.transitions} held-out transitions"
        figures = f"{share} go to {where}"
        if self.forward_loss is not None:
            figures += f"; the forward model's held-out loss is {self.forward_loss:.3f} nats"
        if self.markov:
            return f"The latent MDP looks Markov: {figures}."
        worst = ", ".join(
            f"code {p.code} action {p.action}: {100 * p.top_share:.0f}% of {p.count}"
            for p in self.split_pairs[:3]
        )
        spread = (
            "deterministic"
            if self.history_gain is not None and not self.merges_states
            else "Markov"
        )
        finding = (
            f"The latent MDP is not {spread} on held-out data: {figures} (threshold "
            f"{100 * self.threshold:.0f}%); {len(self.split_pairs)} pairs are split ({worst})."
        )
        acdf = (
            "which the multi-step inverse loss alone cannot see: retrain with `--objective "
            "acdf` (multi-step inverse plus a latent forward model; see the README, 'When to "
            "choose --objective acdf')."
        )
        if self.history_gain is None:
            return (
                f"{finding} If the environment's controllable dynamics are deterministic, "
                f"the codes merge states with different futures, {acdf}"
            )
        if self.merges_states:
            return (
                f"{finding} The step before predicts more of them ({self._gain_text()}): "
                f"the codes merge states with different futures, {acdf}"
            )
        no_merge = (
            f"{finding} The step before predicts no more of them ({self._gain_text()}), so "
            "the codes do not merge states"
        )
        wrong_frames = (
            "the encoder is wrong on part of the held-out run, often on exogenous noise "
            "the training run never showed; train on more samples that show more of it "
            "(runs with other seeds)."
        )
        if self.changes_at_random:
            return (
                f"{no_merge}; two steps on, the held-out codes are where the training "
                "codes' latent MDP predicts more often than it predicts "
                f"({self._excess_text()}), as when a frame is coded wrongly and the next "
                "one right, which stochastic dynamics do not do: the codes change at "
                f"random, and {wrong_frames}"
            )
        return (
            f"{no_merge}: the spread is the environment's own (stochastic dynamics) or "
            "codes that change at random on held-out frames. In an environment with "
            f"deterministic controllable dynamics it is the latter: {wrong_frames}"
        )

    def _excess_text(self) -> str:
        step = self.two_step
        assert step is not None  # only called where the codes change at random
        return (
            f"by {100 * step.excess:.1f} ± {100 * step.standard_error:.1f}% of "
            f"{step.transitions} two-step transitions, threshold {100 * MIN_TWO_STEP_EXCESS:.0f}%"
        )

    def _gain_text(self) -> str:
        error = "" if self.history_gain_error is None else f" ± {100 * self.history_gain_error:.1f}"
        return (
            f"{100 * (self.history_gain or 0.0):+.1f}{error}% of held-out transitions, "
            f"threshold {100 * MIN_HISTORY_GAIN:.0f}% and two standard errors"
        )


class CodedSteps(NamedTuple):
    """One-step transitions between codes, each with the index of the transition at the
    step before it (-1 where that step was not counted: the start, a reset)."""

    transitions: Transitions
    previous: np.ndarray

    @classmethod
    def along(
        cls, codes: np.ndarray, actions: np.ndarray, valid: np.ndarray | None = None
    ) -> CodedSteps:
        """The ``valid`` transitions of one trajectory: ``codes[T+1]``, ``actions[T]``."""
        codes, actions = np.asarray(codes, np.int64), np.asarray(actions, np.int64)
        if codes.ndim != 1 or len(codes) != len(actions) + 1:
            raise ValueError(
                f"the codes of a trajectory need codes[T+1] and actions[T], got shapes "
                f"{codes.shape} and {actions.shape}"
            )
        mask = np.ones(len(actions), bool) if valid is None else np.asarray(valid, bool)
        steps = np.flatnonzero(mask)
        return cls.at(Transitions(codes[steps], actions[steps], codes[steps + 1]), steps)

    @classmethod
    def at(cls, transitions: Transitions, steps: np.ndarray) -> CodedSteps:
        """``transitions`` taken at the increasing time ``steps``."""
        steps = np.asarray(steps, np.int64)
        if not len(steps):
            return cls(transitions, np.zeros(0, np.int64))
        position = np.minimum(np.searchsorted(steps, steps - 1), len(steps) - 1)
        return cls(transitions, np.where(steps[position] == steps - 1, position, -1))


def _first_per_group(groups: np.ndarray, *keys: np.ndarray) -> np.ndarray:
    """Index of the first element of each group of ``groups`` when sorted by ``keys``
    (``np.lexsort`` order: the last key is the primary one) within the group."""
    order = np.lexsort((*keys, groups))
    starts = np.r_[len(order) > 0, groups[order][1:] != groups[order][:-1]]
    return order[starts[: len(order)]]


class Successors(NamedTuple):
    """Counted next codes of ``(code, action)`` pairs (keys ``pair * width + next``)."""

    triples: np.ndarray
    counts: np.ndarray
    pairs: np.ndarray  # each pair seen, sorted
    totals: np.ndarray  # its visits
    likeliest: np.ndarray  # its most frequent next code (the smallest on a tie)
    top_counts: np.ndarray  # that code's count

    @classmethod
    def count(cls, pair: np.ndarray, later: np.ndarray, width: int) -> Successors:
        triples, counts = np.unique(pair * width + later, return_counts=True)
        pairs, totals = np.unique(pair, return_counts=True)
        top = _first_per_group(triples // width, triples % width, -counts)
        return cls(triples, counts, pairs, totals, triples[top] % width, counts[top])


def history_gain(
    fitted: CodedSteps, held_out: CodedSteps, n_actions: int, prior: float = HISTORY_PRIOR
) -> float | None:
    """How much better the step before predicts the held-out next codes.

    The share of held-out transitions (those with a counted step before) whose next code
    is the likeliest under ``P(c' | c_prev, a_prev, c, a)``, counted on ``fitted`` with
    ``prior`` pseudo-transitions of ``P(c' | c, a)``, minus the share under
    ``P(c' | c, a)`` alone. In a Markov latent MDP the step before adds nothing: about 0
    for deterministic dynamics, below 0 for stochastic ones (the finer counts are
    noisier). Codes that merge states with different futures score above 0. None when
    no held-out transition has a step before.

    Example:
        >>> actions = np.zeros(400, dtype=np.int64)
        >>> ring = np.arange(401) % 4                 # 0 -> 1 -> 2 -> 3 -> 0: Markov
        >>> steps = CodedSteps.along(ring, actions)
        >>> history_gain(steps, steps, n_actions=1)
        0.0
        >>> merged = np.array([0, 1, 1, 2])[ring]     # {1, 2} goes on to 1 or to 2
        >>> steps = CodedSteps.along(merged, actions)
        >>> round(history_gain(steps, steps, n_actions=1), 2)
        0.25
    """
    differences = _history_differences(fitted, held_out, n_actions, prior)
    return None if differences is None else float(np.mean(differences))


def _history_differences(
    fitted: CodedSteps, held_out: CodedSteps, n_actions: int, prior: float
) -> np.ndarray | None:
    """Per held-out transition with a counted step before: 1 where only the step before
    predicts its next code, -1 where only the pair alone does, else 0
    (:func:`history_gain` is their mean)."""
    held_before = held_out.previous >= 0
    if not held_before.any():
        return None
    sets = [np.asarray(a, np.int64) for a in (*fitted.transitions, *held_out.transitions)]
    used, labels = np.unique(np.concatenate([sets[i] for i in (0, 2, 3, 5)]), return_inverse=True)
    now, later, held_now, held_later = np.split(
        labels, np.cumsum([len(sets[i]) for i in (0, 2, 3)])
    )
    n = len(used)
    pair, held_pair = now * n_actions + sets[1], held_now * n_actions + sets[4]
    n_pairs = n * n_actions

    # P(c' | c, a): each pair's likeliest next code and its share
    alone_counts = Successors.count(pair, later, n)
    triples, counts = alone_counts.triples, alone_counts.counts
    pair_visits = np.bincount(pair, minlength=n_pairs)
    top_pairs, top_next = alone_counts.pairs, alone_counts.likeliest
    top_share = alone_counts.top_counts / alone_counts.totals

    # P(c' | c_prev, a_prev, c, a): counts shrunk towards the pair's own shares
    before = fitted.previous >= 0
    context = pair[fitted.previous[before]] * n_pairs + pair[before]
    seen, seen_counts = np.unique(context * n + later[before], return_counts=True)
    seen_pair = (seen // n) % n_pairs
    pair_share = lookup(triples, counts, seen_pair * n + seen % n, 0) / pair_visits[seen_pair]
    score = seen_counts + prior * pair_share
    best = _first_per_group(seen // n, seen % n, -score)
    contexts = seen[best] // n
    own = np.searchsorted(top_pairs, contexts % n_pairs)  # the context's pair
    keeps = score[best] >= prior * top_share[own]  # else the pair's likeliest next code
    best_next = np.where(keeps, seen[best] % n, top_next[own])

    query_pair = held_pair[held_before]
    query_context = held_pair[held_out.previous[held_before]] * n_pairs + query_pair
    alone = lookup(top_pairs, top_next, query_pair, -1)
    with_before = lookup(contexts, best_next, query_context, -1)
    with_before = np.where(with_before >= 0, with_before, alone)
    truth = held_later[held_before]
    return (with_before == truth).astype(float) - (alone == truth)


@dataclass(frozen=True)
class TwoStepExcess:
    """What :func:`two_step_excess` found: the excess share, its standard error, and
    how many held-out two-step transitions it was measured on."""

    excess: float
    standard_error: float
    transitions: int

    @property
    def codes_change_at_random(self) -> bool:
        """Whether the excess is large and clear (see :data:`MIN_TWO_STEP_EXCESS`)."""
        return clearly_above(self.excess, self.standard_error, MIN_TWO_STEP_EXCESS)


def clearly_above(value: float, error: float | None, least: float) -> bool:
    """Whether a measured share ``value`` reaches ``least`` and two standard errors
    (``error``; None: not measured, only ``least`` counts): the bar of both the history
    gain and the two-step excess.

    Example:
        >>> clearly_above(0.012, 0.008, 0.01), clearly_above(0.012, 0.004, 0.01)
        (False, True)
    """
    return value >= max(least, 2.0 * (error or 0.0))


def two_step_excess(
    fitted: CodedSteps, held_out: CodedSteps, n_actions: int
) -> TwoStepExcess | None:
    """How much more often held-out codes two steps on are where a Markov latent MDP
    predicts than it predicts (a Chapman-Kolmogorov test).

    The training codes' counted ``P(c' | c, a)`` composed over two steps gives, from each
    held-out ``(c_t, a_t, a_{t+1})``, a likeliest ``c_{t+2}`` and its probability. If the
    codes are a Markov state, however stochastic the dynamics, the held-out ``c_{t+2}``
    is that code as often as predicted (less, where few counts make the prediction
    overconfident). A frame coded at random breaks both one-step transitions around it
    but not the two-step one across it, so such codes land on the likeliest code more
    often than the composition of their spread one-step counts predicts: the excess is
    positive. :func:`history_gain` cannot see these errors, since a context with a
    random middle code is seldom counted. None when no held-out transition has a
    counted step before it, or none starts from a pair the training codes saw.

    Example:
        >>> actions = np.zeros(2000, dtype=np.int64)
        >>> ring = np.arange(2001) % 5                # 0 -> 1 -> ... -> 4 -> 0
        >>> wrong = np.random.default_rng(0).random(2001) < 0.1
        >>> noisy = np.where(wrong, (ring + 2) % 5, ring)     # 10% coded wrongly
        >>> steps = CodedSteps.along(noisy, actions)
        >>> two_step_excess(steps, steps, n_actions=1).codes_change_at_random
        True
        >>> steps = CodedSteps.along(ring, actions)
        >>> two_step_excess(steps, steps, n_actions=1).excess
        0.0
    """
    later = np.flatnonzero(held_out.previous >= 0)
    if not len(later):
        return None
    sets = [np.asarray(a, np.int64) for a in (*fitted.transitions, *held_out.transitions)]
    used, labels = np.unique(np.concatenate([sets[i] for i in (0, 2, 3, 5)]), return_inverse=True)
    now, following, held_now, held_next = np.split(
        labels, np.cumsum([len(sets[i]) for i in (0, 2, 3)])
    )
    n, held_action = len(used), sets[4]
    counts = sparse.csr_matrix(
        (np.ones(len(now)), (now * n_actions + sets[1], following)), shape=(n * n_actions, n)
    )
    visits = np.asarray(counts.sum(1)).ravel()
    forward = (sparse.diags(1.0 / np.maximum(visits, 1.0)) @ counts).tocsr()
    first = held_out.previous[later]
    start = held_now[first] * n_actions + held_action[first]
    hits, predicted = np.zeros(len(later)), np.zeros(len(later))
    kept = np.zeros(len(later), bool)
    for action in np.unique(held_action[later]):
        rows = np.flatnonzero(held_action[later] == action)
        composed = (forward[start[rows]] @ forward[np.arange(n) * n_actions + action]).tocsr()
        mass = np.asarray(composed.sum(1)).ravel()
        kept[rows] = mass > 0
        likeliest = np.asarray(composed.argmax(1)).ravel()
        top = composed.max(1).toarray().ravel()
        predicted[rows] = top / np.maximum(mass, 1e-300)
        hits[rows] = likeliest == held_next[later[rows]]
    if not kept.any():
        return None
    difference = hits[kept] - predicted[kept]
    return TwoStepExcess(
        excess=float(difference.mean()),
        standard_error=_standard_error(difference),
        transitions=int(kept.sum()),
    )


def _standard_error(values: np.ndarray) -> float:
    """The standard error of the mean of ``values`` (0 for fewer than two)."""
    return float(values.std(ddof=1)) / math.sqrt(len(values)) if len(values) > 1 else 0.0


def markov_check(
    codes: np.ndarray,
    actions: np.ndarray,
    n_codes: int | None = None,
    n_actions: int | None = None,
    forward_probs: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    min_count: int = MIN_PAIR_COUNT,
    threshold: float = DETERMINISM_THRESHOLD,
    fitted: CodedSteps | None = None,
) -> MarkovReport:
    """Check held-out codes for a non-Markov latent MDP.

    Args:
        codes: ``int[T+1]`` codes of a held-out trajectory (not the training one).
        actions: ``int[T]`` actions between them.
        n_codes, n_actions: sizes (default: from the data).
        forward_probs: optional ``float[n_codes, n_actions, n_codes]`` forward model
            ``P(c' | c, a)``, e.g. ``LatentMDP.transition_probs()`` of the training codes.
        valid: optional ``bool[T]``: transitions to count (e.g. not across resets).
        min_count: pairs seen fewer times (in ``fitted``, where given) are left out of
            the determinism figure.
        threshold: the determinism below which the report says "not Markov".
        fitted: the training codes' transitions (:meth:`CodedSteps.along`): each pair's
            likeliest next code is counted on them (see :func:`check_steps`), and
            :func:`history_gain` says whether the spread comes from merged states.
    """
    held = CodedSteps.along(codes, actions, valid)
    source, action, target = held.transitions
    n_codes = int(np.max(codes)) + 1 if n_codes is None else n_codes
    n_actions = int(np.max(actions, initial=0)) + 1 if n_actions is None else n_actions
    forward_loss = None
    if forward_probs is not None:
        probs = np.asarray(forward_probs, dtype=np.float64)
        if probs.shape != (n_codes, n_actions, n_codes):
            raise ValueError(
                f"forward_probs must have shape {(n_codes, n_actions, n_codes)}, got {probs.shape}"
            )
        predicted = np.maximum(probs[source, action, target], FORWARD_FLOOR)
        forward_loss = float(-np.log(predicted).mean()) if len(predicted) else 0.0
    return check_steps(held, n_actions, fitted, min_count, threshold, forward_loss)


def merges_states(
    determinism: float,
    gain: float | None,
    threshold: float = DETERMINISM_THRESHOLD,
    gain_error: float | None = None,
) -> bool:
    """Whether spread transitions (``determinism`` below ``threshold``) come from merged
    states: the step before predicts them better (a :func:`history_gain` of at least
    :data:`MIN_HISTORY_GAIN` and, where its standard error ``gain_error`` is given, two
    of them; None: not measured). Stochastic dynamics and codes that change at random
    gain nothing from it. The error matters on short runs: a 10-state line pretrained on
    1,500 steps gained +1.0% from 3 of 295 held-out transitions (standard error 0.76%)
    while its codes split states and merged none (``benchmarks/results/NOTES.md``,
    session 31)."""
    return (
        determinism < threshold
        and gain is not None
        and clearly_above(gain, gain_error, MIN_HISTORY_GAIN)
    )


def changes_at_random(
    determinism: float,
    gain: float | None,
    two_step: TwoStepExcess | None,
    threshold: float = DETERMINISM_THRESHOLD,
    gain_error: float | None = None,
) -> bool:
    """Whether spread transitions (``determinism`` below ``threshold``), not from merged
    states, come from codes that change at random: two steps on, the held-out codes are
    where a Markov latent MDP predicts more often than it predicts
    (:attr:`TwoStepExcess.codes_change_at_random`). Stochastic dynamics do not do that."""
    return (
        determinism < threshold
        and not merges_states(determinism, gain, threshold, gain_error)
        and two_step is not None
        and two_step.codes_change_at_random
    )


def check_steps(
    held_out: CodedSteps,
    n_actions: int,
    fitted: CodedSteps | None = None,
    min_count: int = MIN_PAIR_COUNT,
    threshold: float = DETERMINISM_THRESHOLD,
    forward_loss: float | None = None,
) -> MarkovReport:
    """:func:`markov_check` on transitions already gathered (the trainer's held-out
    block), counted by keys: memory follows the transitions, not the codebook's size.

    Each pair's likeliest next code is counted on ``fitted`` where given (the training
    block: every held-out transition of a pair it saw ``min_count`` times is then
    counted), else on ``held_out`` itself (pairs it saw ``min_count`` times). Counted
    on the held-out block alone, a run with many codes for a short held-out run counts
    few pairs: MiniGridEmpty8x8Overlay seed 0 (116 codes, 65.9% accurate) looked Markov
    on the 20 held-out transitions of its one pair seen 20 times, while 70.5% of its
    2,208 held-out transitions of pairs the training block saw 20 times go to the
    training block's likeliest next code (``benchmarks/results/NOTES.md``, session 29).
    """
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f"threshold must be in (0, 1], got {threshold}")
    source, action, target = (np.asarray(a, np.int64) for a in held_out.transitions)
    reference = held_out if fitted is None else fitted
    ref_source, ref_action, ref_target = (np.asarray(a, np.int64) for a in reference.transitions)
    width = int(max(target.max(initial=0), ref_target.max(initial=0))) + 1
    pair = source * n_actions + action
    counted_on = Successors.count(ref_source * n_actions + ref_action, ref_target, width)
    well_seen = counted_on.totals >= min_count
    likeliest = lookup(counted_on.pairs[well_seen], counted_on.likeliest[well_seen], pair, -1)
    kept = likeliest >= 0
    hits = kept & (target == likeliest)
    counted = int(kept.sum())
    determinism = float(hits.sum() / counted) if counted else 1.0
    found = Successors.count(pair[kept], target[kept], width)
    pair_hits = lookup(*np.unique(pair[hits], return_counts=True), found.pairs, 0)
    shares = pair_hits / found.totals  # every pair found has a transition
    triple_pairs = found.triples // width
    split = []
    for index in np.flatnonzero(shares < threshold):
        own = triple_pairs == found.pairs[index]
        split.append(
            SplitPair(
                code=int(found.pairs[index] // n_actions),
                action=int(found.pairs[index] % n_actions),
                count=int(found.totals[index]),
                top_share=float(shares[index]),
                successors=dict(
                    zip(
                        (found.triples[own] % width).tolist(),
                        found.counts[own].tolist(),
                        strict=True,
                    )
                ),
            )
        )
    split.sort(key=lambda p: (p.top_share - 1.0) * p.count)  # the most transitions missed
    differences = (
        None if fitted is None else _history_differences(fitted, held_out, n_actions, HISTORY_PRIOR)
    )
    gain, gain_error = None, None
    if differences is not None:
        gain, gain_error = float(differences.mean()), _standard_error(differences)
    two_step = None if fitted is None else two_step_excess(fitted, held_out, n_actions)
    rarely_seen = None if fitted is None else rarely_seen_pairs(counted_on, min_count, threshold)
    return MarkovReport(
        determinism=determinism,
        transitions=counted,
        split_pairs=split,
        forward_loss=forward_loss,
        markov=determinism >= threshold if counted else None,
        threshold=threshold,
        min_count=min_count,
        history_gain=gain,
        history_gain_error=gain_error,
        on_training=fitted is not None,
        two_step=two_step,
        rarely_seen=rarely_seen,
    )
