"""Do the codes mean the same thing across time blocks, to their own counted MDP, and
across seeds? Three scores of discrete codes, measured without ground truth.

* :func:`block_agreement`: the latent MDP counted on one time block against the
  transitions of another (:func:`transition_overlap`), relative to the same for blocks
  drawn at random from both. The endogenous dynamics are the same in every block, so
  codes of the agent's state make the same transitions in both; codes that act as time
  stamps (or that the held-out block maps onto other codes) do not.
* :func:`counted_inverse_loss`: the one-step inverse loss that the codes' own counted
  latent MDP predicts (Bayes: ``P(a | c, c')`` proportional to ``P(c' | c, a) P(a)``), the
  figure a trained inverse head on the same codes should reach.
* :func:`adjusted_rand_index`: how much two partitions of the same observations (two
  seeds' codes) agree beyond chance.

Everything here reads arrays of codes and actions; nothing reads a model.

Example:
    >>> rng = np.random.default_rng(0)
    >>> actions = rng.integers(2, size=400)
    >>> codes = np.concatenate([[0], np.cumsum(2 * actions - 1)]) % 5  # a ring walk
    >>> first, second = Transitions.along(codes[:201], actions[:200]), Transitions.along(
    ...     codes[200:], actions[200:])
    >>> block_agreement(first, second, n_actions=2)
    1.0
    >>> round(counted_inverse_loss(first, second, n_actions=2), 3)  # the prior's cost
    0.025
    >>> stamps = np.arange(401) // 40                                 # time stamps
    >>> block_agreement(Transitions.along(stamps[:201], actions[:200]),
    ...                 Transitions.along(stamps[200:], actions[200:]), n_actions=2)
    0.0
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

MIN_BLOCK_AGREEMENT = 0.9
"""The least :func:`block_agreement` between the trainer's training and held-out blocks.
Codes whose meaning does not change with time score 1 up to the random reassignments'
noise; 0.9 leaves room for it and flags time stamps by far. Measured (``discover``'s
defaults, seed 0; the raw :func:`transition_overlap` in brackets): NineMaze grid at
3,000 and 2,000 samples (100% accuracy) 1.000 (1.000, 1.000); DistractorArmSmall at
14,000 samples with the previous release's arm settings (99.97% accuracy, 32 codes
for 9 states) 0.988 (0.843: its split states' next codes vary, which the raw overlap
alone took for disagreement); NineMaze at 1,000 samples (a distractor's tile, flagged by
the chance check) 1.000 (0.831); 300 samples and 20 gradient steps 0.805 (0.717);
CliffWalkingOverlay at 2,000 samples (39.6% accuracy, time stamps: all 128 codes used)
0.235 (0.039)."""
MAX_COUNTED_GAP = 0.1
"""The largest gap, as a fraction of the action's entropy ``log n_actions``, between the
inverse head's held-out one-step loss and the loss the codes' counted latent MDP
predicts on the same pairs (:func:`counted_inverse_loss`). The head reads nothing but
the codes, so both estimate one ``P(a | c, c')``, and a settled run brings them
together. Measured (as above): NineMaze grid at 3,000 samples 0.020 (head 0.273 nats,
counted 0.300), at 2,000 0.028, at 1,000 0.009; DistractorArmSmall 0.013; 300 samples
and 20 gradient steps 0.41 (head 1.427, counted 0.860); CliffWalkingOverlay 3.2 (head
6.009, counted 1.576: the head memorised the training block)."""
MIN_SEED_AGREEMENT = 0.2
"""The least adjusted Rand index between the held-out codes of two seeds trained on the
same data (:func:`adjusted_rand_index`). Unrelated partitions (one seed on the agent,
the other on a distractor) score about 0; the index also falls when the seeds split the
same states into codes differently, which is harmless, so only a low value is flagged.
Measured (seeds 0 and 1, ``discover``'s held-out trajectory): NineMaze grid at 3,000
samples 1.000; DistractorArmSmall at 14,000 (those settings: seed 0 99.97% accurate,
32 codes for 9 states; neither seed's diagnosis finds a problem) 0.366; NineMaze at
1,000 samples 0.854 (both seeds pick the same distractor tile on the same data, so this
check does not see that case)."""
BLOCK_DRAWS = 16
"""Random reassignments of the two blocks' transitions behind :func:`block_agreement`."""
PRIOR_STRENGTH = 1.0
"""Pseudo-transitions behind each counted ``P(c' | c, a)`` of :func:`counted_inverse_loss`,
spread as the code's successors pooled over actions: a pair seen once is not taken for
certain, and an unseen pair predicts no action."""


class Transitions(NamedTuple):
    """One-step transitions ``now[i] --actions[i]--> later[i]`` between codes."""

    now: np.ndarray
    actions: np.ndarray
    later: np.ndarray

    @classmethod
    def along(cls, codes: np.ndarray, actions: np.ndarray) -> Transitions:
        """The transitions of one trajectory: ``codes[T+1]`` visited, ``actions[T]`` taken."""
        codes = np.asarray(codes)
        return cls(codes[:-1], np.asarray(actions), codes[1:])


class _CountedBlocks:
    """A fitted and a held-out set of transitions over the ``n_codes`` codes either uses
    (relabelled ``0 .. n_codes-1``), counted by keys rather than in a dense
    ``[n_codes, n_actions, n_codes]`` table: a memorising encoder may use thousands."""

    def __init__(self, fitted: Transitions, held_out: Transitions, n_actions: int) -> None:
        arrays = [np.asarray(a, np.int64).ravel() for a in (*fitted, *held_out)]
        if len({len(a) for a in arrays[:3]}) > 1 or len({len(a) for a in arrays[3:]}) > 1:
            raise ValueError(
                "each set of transitions needs one action and one next code per code, got "
                f"lengths {[len(a) for a in arrays[:3]]} and {[len(a) for a in arrays[3:]]}"
            )
        codes = [arrays[i] for i in (0, 2, 3, 5)]
        used, labels = np.unique(np.concatenate(codes), return_inverse=True)
        now, later, held_now, held_later = np.split(labels, np.cumsum([len(c) for c in codes[:3]]))
        self.n_codes, self.n_actions = max(len(used), 1), n_actions
        self.now, self.actions = now, arrays[1]
        self.triples = self.key(now, arrays[1], later)
        self.pooled = now * self.n_codes + later  # (code, next code) whatever the action
        self.pair_visits = np.bincount(
            now * n_actions + arrays[1], minlength=self.n_codes * n_actions
        )
        self.held_out, self.held_out_counts = np.unique(
            self.key(held_now, arrays[4], held_later), return_counts=True
        )

    def key(self, now: np.ndarray, actions: np.ndarray, later: np.ndarray) -> np.ndarray:
        """One integer per ``(code, action, next code)``; ``key // n_codes`` is the pair."""
        return (now * self.n_actions + actions) * self.n_codes + later


def lookup(keys: np.ndarray, values: np.ndarray, query: np.ndarray, default: int) -> np.ndarray:
    """``values`` at each ``query`` in the sorted unique ``keys``; ``default`` if absent."""
    if not len(keys):
        return np.full(np.shape(query), default, dtype=np.int64)
    index = np.minimum(np.searchsorted(keys, query), len(keys) - 1)
    return np.where(keys[index] == query, values[index], default)


def _count_of(keys: np.ndarray, query: np.ndarray) -> np.ndarray:
    """How often each ``query`` key occurs in ``keys``."""
    return lookup(*np.unique(keys, return_counts=True), query, 0)


def transition_overlap(fitted: Transitions, held_out: Transitions, n_actions: int) -> float:
    """Share of ``held_out``'s transitions that the MDP counted on ``fitted`` accounts for.

    A visit-weighted ``1 - TV`` between the two sets' next-code distributions of each
    ``(code, action)`` pair, weighted by the held-out visits, a pair ``fitted`` never saw
    counting as total disagreement; 1.0 when ``held_out`` is empty. 1 for the codes of a
    deterministic MDP; below 1 also when the next codes vary (a state split by noise)
    and are counted from few transitions.
    """
    blocks = _CountedBlocks(fitted, held_out, n_actions)
    keys, counts = blocks.held_out, blocks.held_out_counts
    if not len(keys):
        return 1.0
    pair = keys // blocks.n_codes
    held_visits = np.bincount(pair, weights=counts, minlength=len(blocks.pair_visits))[pair]
    fitted_share = _count_of(blocks.triples, keys) / np.maximum(blocks.pair_visits[pair], 1)
    overlap = held_visits * np.minimum(fitted_share, counts / held_visits)
    return float(overlap.sum() / counts.sum())


def block_agreement(
    fitted: Transitions,
    held_out: Transitions,
    n_actions: int,
    draws: int = BLOCK_DRAWS,
    seed: int = 0,
) -> float:
    """Whether the codes mean the same in two time blocks: :func:`transition_overlap` of
    ``held_out`` on ``fitted``, over its mean when the transitions of both are dealt at
    random into two sets of the same sizes (``draws`` times), capped at 1.

    Codes whose meaning does not depend on time make the two blocks exchangeable: the
    score is about 1 whatever the overlap's own level (which next codes that vary bring
    down). Codes that act as time stamps, or that the held-out block maps onto codes
    the training block used for other things, score well below 1. Chosen over the raw
    overlap (split states score low) and over comparing the blocks' counted inverse
    losses (whether codes tell actions apart is the chance check's question). 1.0 when
    ``held_out`` is empty; 0.0 when not even random sets share a transition.
    """
    if not len(held_out.now):
        return 1.0
    observed = transition_overlap(fitted, held_out, n_actions)
    pairs = zip(fitted, held_out, strict=True)
    both = [np.concatenate([np.asarray(f), np.asarray(h)]) for f, h in pairs]
    rng, cut = np.random.default_rng(seed), len(held_out.now)
    chance = np.mean(
        [
            transition_overlap(
                Transitions(*(a[order[cut:]] for a in both)),
                Transitions(*(a[order[:cut]] for a in both)),
                n_actions,
            )
            for order in (rng.permutation(len(both[0])) for _ in range(draws))
        ]
    )
    return float(min(1.0, observed / chance)) if chance > 0 else 0.0


def counted_inverse_loss(
    fitted: Transitions,
    held_out: Transitions,
    n_actions: int,
    prior_strength: float = PRIOR_STRENGTH,
) -> float:
    """Mean ``-log P(a | c, c')`` of ``held_out`` under the Bayes inverse of ``fitted``.

    ``P(a | c, c')`` is proportional to ``P(c' | c, a) P(a)``, both counted on ``fitted``
    (the training block), ``P(c' | c, a)`` smoothed with ``prior_strength``
    pseudo-transitions (see :data:`PRIOR_STRENGTH`); 0.0 when ``held_out`` is empty.
    """
    blocks = _CountedBlocks(fitted, held_out, n_actions)
    keys, counts = blocks.held_out, blocks.held_out_counts
    if not len(keys):
        return 0.0
    n = blocks.n_codes
    code, action, later = keys // (n * n_actions), keys // n % n_actions, keys % n
    pairs = code[:, None] * n_actions + np.arange(n_actions)  # [m, n_actions]
    pooled = _count_of(blocks.pooled, code * n + later)
    leaving = np.bincount(blocks.now, minlength=n)[code]
    successor = (pooled + prior_strength / n) / (leaving + prior_strength)
    seen = _count_of(blocks.triples, pairs * n + later[:, None])
    forward = (seen + prior_strength * successor[:, None]) / (
        blocks.pair_visits[pairs] + prior_strength
    )
    joint = forward * (np.bincount(blocks.actions, minlength=n_actions) + 1.0)
    posterior = joint[np.arange(len(keys)), action] / joint.sum(axis=1)
    return float(-(counts * np.log(posterior)).sum() / counts.sum())


def adjusted_rand_index(first: np.ndarray, second: np.ndarray) -> float:
    """Adjusted Rand index of two labellings of the same items (Hubert and Arabie, 1985).

    1 for the same partition under any relabelling, about 0 for independent ones
    (negative below chance). Two partitions that are both trivial (one block, or all
    singletons) give 1, as in scikit-learn.

    Example:
        >>> adjusted_rand_index(np.array([0, 0, 1, 1]), np.array([5, 5, 3, 3]))
        1.0
    """
    first, second = np.asarray(first), np.asarray(second)
    if first.shape != second.shape or first.ndim != 1:
        raise ValueError(
            f"adjusted_rand_index needs two 1-D labellings of one length, got shapes "
            f"{first.shape} and {second.shape}"
        )
    _, rows = np.unique(first, return_inverse=True)
    _, columns = np.unique(second, return_inverse=True)
    _, cells = np.unique(rows * (columns.max(initial=0) + 1) + columns, return_counts=True)

    def pairs(counts: np.ndarray) -> float:
        return float((counts * (counts - 1) // 2).sum())

    together, row_pairs = pairs(cells), pairs(np.bincount(rows))
    column_pairs, all_pairs = pairs(np.bincount(columns)), pairs(np.array([len(first)]))
    expected = row_pairs * column_pairs / all_pairs if all_pairs else 0.0
    best = 0.5 * (row_pairs + column_pairs)
    if best == expected:
        return 1.0
    return float((together - expected) / (best - expected))
