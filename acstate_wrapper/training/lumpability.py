"""Lumpability: undo the merges that the counted transitions contradict.

The final merge test (:mod:`acstate_wrapper.training.parsimony`) merges codes the
multi-step inverse model cannot tell apart. That is AC-State's criterion, and
Levine, Stone and Zhang (2024) show Ex-BMDPs where it is too weak: on the periodic cart
AC-State's population loss ties the true 40 positions with a 22-cell partition whose
latent dynamics are not Markov. ACDF's latent forward model asks more of a partition:
codes in one block must lead, under each action, to the same blocks. Here that is
checked on counted transitions after the merge test, and a block whose members
disagree is split (partition refinement towards the coarsest lumpable partition, as in
bisimulation). The trainer runs it after the merge test of every objective
(``TrainConfig.lumpability``): the inverse head also tells rarely seen neighbours
apart by little. CliffWalkingPanel, seed 0, 20,000 samples: the merge test took the far
cells of the grid (40-55 training steps each) into their neighbours, 30 codes for 36
states, 99.20% held out and 17.0% DDE; undoing what their successors contradict gave 34
codes, 99.77% and 7.3%, as good as no merge test at all (118 codes, 99.87%, 7.4%).
A code seen too rarely to compare under any one action is compared over its actions
pooled (:data:`POOLED_MIN_COUNT`): the far cells of a random walk have 2-3 transitions
per action, and a neighbour's code leads elsewhere under most of them.

The same counts then join *fringe* codes (:func:`join_fringe_blocks`): a code that holds
a few noise values of a common state, too rarely seen for the merge test to test, takes a
negligible share of every transition into that state, where a state's own code takes
all of some predecessor's transitions under some action however rarely it is seen. A
noise value that lasts while the agent moves leaves a run of such codes, each entered
from the common codes by a negligible share but from the one before by most of its few
moves: a run joins as a set entered only by negligible shares. FrozenLake under a
``lighting`` drift (``benchmarks/results/NOTES.md``, session 25): a run of three codes of
2-3 frames joined, 14 codes to 12 for 11 states.

The refinement works on the quantizer's merges: each observation's nearest code vector
(its *raw* code) keeps its vector when merged (``alias``), so a split gives the raw codes
of a sub-block their own id again. It cannot split a raw code (one vector for two
states); that is the codebook's capacity, not a merge. Where the merge test leaves a
state split by temporally correlated exogenous noise, the codes of its predecessor lead
to different halves and may split again: a cost in parsimony, not in accuracy.

Example:
    >>> raw_now = np.tile([0, 1, 2, 3], 10)  # a 4-ring, ten laps, one action
    >>> raw_next = (raw_now + 1) % 4
    >>> actions = np.zeros(40, dtype=np.int64)
    >>> blocks = np.array([0, 0, 2, 3])  # raw codes 0 and 1 merged: they lead elsewhere
    >>> refine_blocks(blocks, raw_now, raw_next, actions, 1).tolist()
    [0, 1, 2, 3]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from scipy.stats import beta, chi2

from acstate_wrapper.data import Trajectory
from acstate_wrapper.nn.model import ACStateModel
from acstate_wrapper.training.parsimony import MIN_EVIDENCE

MIN_COUNT = 5
"""Transitions a raw code needs under an action before its next-block distribution under
that action is compared (or over the actions of the pooled test, see
:data:`POOLED_MIN_COUNT`). Small, because a random policy visits some states rarely (on
the periodic cart two positions see 12 to 16 transitions per action in 4,000 steps) and
the significance test below guards against sampling noise."""
MAX_DISTANCE = 0.5
"""Total variation distance between two raw codes' next-block distributions (under some
action) above which they may split: more than half of one's transitions lead elsewhere.
Codes of one state differ only by observations coded to a wrong neighbour; codes of
deterministic states that lead to different blocks differ by about 1."""
SIGNIFICANCE = 1e-3
"""A split also needs the G-test of the two count vectors to reject equal distributions
at this level (13 against 114 transitions to different blocks: p below 1e-30)."""
POOLED_MIN_COUNT = 2
"""Transitions each of two codes needs under an action for that action to join the pooled
test, which sums the G statistics of every such action: a code seen 10 times, 2 or 3
times under each action, has under :data:`MIN_COUNT` everywhere, yet the code of a
neighbouring cell leads elsewhere under three of four actions, which the pooled test
rejects (p 1.6e-4 when the other code is as rare, 1.5e-11 when it has 20 transitions per
action). Measured on saved models (merge test and this step replayed,
``benchmarks/results/NOTES.md``, session 22): FrozenLakeOverlay seed 0, a code of 13
training frames left in the wrong cell's block, held-out DDE 1.62% to 0.06%."""


FRINGE_SHARE = 0.1
"""A block is a fringe (see :func:`join_fringe_blocks`) when, under every (other block,
action) that leads to it, the upper confidence bound on its share of that pair's
transitions is below this. In an Ex-BMDP the exogenous noise moves independently of the
agent, so a code holding a fraction ``q`` of a state's frames takes about ``q`` of every
transition into the state; a state's own code takes all of a predecessor's transitions
under the action that leads there (deterministic dynamics), or that action's probability
of leading there. So a state reached from every predecessor with probability under this
would be taken for a fringe, and so would a rarely seen region that only such moves
enter, unless its own moves contradict the state it would join. Measured on saved
models (``benchmarks/results/NOTES.md``, session 24): FrozenLakeOverlay seed 0's fringe
codes, of 1 and 4 frames of two states, took at most 0.1% and 0.5% of a predecessor's
moves and joined, and a third, of 6 frames, one of whose moves in had come from one of
them (1 of 1); CliffWalkingPanel seed 2's rarest codes (7-16 frames, the far cells) take
14-100% of some neighbour's moves and stay."""
LEAD_SHARE = 0.5
"""A (block, action)'s most common next block counts as where it leads when it takes at
least this share of its transitions: a fringe joins the block its predecessors lead to."""


@dataclass(frozen=True)
class LumpabilityReport:
    """What :func:`split_unlumpable` did: codes used before and after, and how many
    fringe blocks it joined (:func:`join_fringe_blocks`)."""

    codes_before: int
    codes_after: int
    fringe_joined: int = 0


def refine_blocks(
    blocks: np.ndarray,
    raw_now: np.ndarray,
    raw_next: np.ndarray,
    actions: np.ndarray,
    n_actions: int,
    min_count: int = MIN_COUNT,
    max_distance: float = MAX_DISTANCE,
    significance: float = SIGNIFICANCE,
) -> np.ndarray:
    """Split ``blocks`` (the block id of each raw code, a raw code of its own block
    naming it) until, in every block, raw codes with enough evidence lead under each
    action to the same blocks, given counted transitions ``raw_now -> raw_next``: two
    codes differ under an action when both have ``min_count`` transitions under it, their
    next-block distributions are more than ``max_distance`` apart (total variation) and
    a G-test rejects equal distributions at level ``significance``; or, pooled over the
    actions both have seen :data:`POOLED_MIN_COUNT` times (``min_count`` transitions
    each over those), when the mean distance (weighted by the smaller count) is above
    ``max_distance`` and the summed G statistics reject at ``significance`` (rarely seen
    codes, too few under any one action).

    Within a block, raw codes are grouped greedily, most transitions first: a code joins
    the first group whose founding code it does not differ from under any action (codes
    with too few transitions join the first group). The
    group holding the block's own code keeps the block's id, the others take their
    founding code's. Rounds repeat until no block splits (a split can make another
    block's members disagree).
    """
    blocks, raw_now, raw_next, actions = _checked(blocks, raw_now, raw_next, actions, n_actions)
    if not len(raw_now):
        return blocks
    seen, now = np.unique(raw_now, return_inverse=True)  # only codes with transitions
    while True:
        next_blocks, later = np.unique(blocks[raw_next], return_inverse=True)
        counts = np.zeros((len(seen), n_actions, len(next_blocks)))
        np.add.at(counts, (now.ravel(), actions, later.ravel()), 1.0)
        totals = counts.sum(axis=2)
        refined = blocks.copy()
        for block in np.unique(blocks[seen]).tolist():
            members = np.flatnonzero(blocks[seen] == block)
            if len(members) < 2:
                continue
            members = members[np.argsort(-totals[members].sum(axis=1), kind="stable")]
            founders: list[int] = []
            group_of: dict[int, int] = {}
            for member in members.tolist():
                group = next(
                    (
                        f
                        for f in founders
                        if not _differ(counts, f, member, min_count, max_distance, significance)
                    ),
                    None,
                )
                if group is None:
                    founders.append(member)
                    group = member
                group_of[member] = group
            own = np.flatnonzero(seen[members] == block)
            kept = group_of[int(members[own[0]])] if len(own) else founders[0]
            for member, group in group_of.items():
                refined[seen[member]] = block if group == kept else seen[group]
        if np.array_equal(refined, blocks):
            return blocks
        blocks = refined


def _checked(
    blocks: np.ndarray,
    raw_now: np.ndarray,
    raw_next: np.ndarray,
    actions: np.ndarray,
    n_actions: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``blocks`` (a copy) and the transitions as int64 arrays, or a ValueError naming
    what does not fit: lengths that differ, or a raw code or action out of range."""
    blocks = np.asarray(blocks, dtype=np.int64).copy()
    raw_now, raw_next = np.asarray(raw_now, np.int64), np.asarray(raw_next, np.int64)
    actions = np.asarray(actions, np.int64)
    if not len(raw_now) == len(raw_next) == len(actions):
        raise ValueError(
            f"raw_now, raw_next and actions must have one entry per transition, got "
            f"{len(raw_now)}, {len(raw_next)} and {len(actions)}"
        )
    if len(raw_now) and (
        max(raw_now.max(), raw_next.max()) >= len(blocks) or actions.max() >= n_actions
    ):
        raise ValueError("a transition names a raw code or action beyond blocks or n_actions")
    return blocks, raw_now, raw_next, actions


def _differ(
    counts: np.ndarray,
    a: int,
    b: int,
    min_count: int,
    max_distance: float,
    significance: float,
) -> bool:
    """Whether codes ``a`` and ``b`` (rows of ``counts[code, action, next block]``) lead
    to different blocks: under one action with ``min_count`` transitions each, or pooled
    over the actions each has seen :data:`POOLED_MIN_COUNT` times, with ``min_count``
    transitions each over those (see :func:`refine_blocks`). The G-tests run only where
    the distance is large enough."""
    pooled: list[np.ndarray] = []
    distance, weight, pooled_totals = 0.0, 0.0, np.zeros(2)
    for action in range(counts.shape[1]):
        pair = counts[[a, b], action]
        totals = pair.sum(axis=1)
        if totals.min() < POOLED_MIN_COUNT:
            continue
        p = pair / totals[:, None]
        action_distance = 0.5 * np.abs(p[0] - p[1]).sum()
        if (
            totals.min() >= min_count
            and action_distance > max_distance
            and _rejected([pair], significance)
        ):
            return True
        pooled.append(pair)
        pooled_totals = pooled_totals + totals
        distance += totals.min() * action_distance
        weight += totals.min()
    return (
        bool(pooled)
        and pooled_totals.min() >= min_count
        and distance / weight > max_distance
        and _rejected(pooled, significance)
    )


def _rejected(pairs: list[np.ndarray], significance: float) -> bool:
    """Whether the G-test, its statistics and degrees of freedom summed over ``pairs``
    (each two count vectors, one row per code), rejects that each pair's two rows share
    one distribution at level ``significance``."""
    g, df = 0.0, 0
    for pair in pairs:
        pair = pair[:, pair.sum(axis=0) > 0]
        totals = pair.sum(axis=1)
        expected = np.outer(totals, pair.sum(axis=0)) / totals.sum()
        observed = pair > 0
        g += 2.0 * (pair[observed] * np.log(pair[observed] / expected[observed])).sum()
        df += pair.shape[1] - 1
    return df > 0 and chi2.sf(g, df) < significance


def join_fringe_blocks(
    blocks: np.ndarray,
    raw_now: np.ndarray,
    raw_next: np.ndarray,
    actions: np.ndarray,
    n_actions: int,
    share: float = FRINGE_SHARE,
    significance: float = SIGNIFICANCE,
) -> np.ndarray:
    """Join each fringe block of ``blocks`` (the block id of each raw code) into the
    block it splits off from, given counted transitions ``raw_now -> raw_next``.

    A block is a fringe when every (other block, action) with a transition into it sends
    it so small a share of its transitions that the Clopper-Pearson upper bound at
    ``significance`` stays below ``share`` (see :data:`FRINGE_SHARE`). Fringes come in
    runs: a noise value that lasts while the agent moves gives each state it visits a
    fringe code, and each takes a large share of the few moves of the one before. So a
    set of blocks is a fringe when every move into it from outside takes a small share;
    the blocks it may hold are the plain fringes and those too rarely seen for the merge
    test (fewer than :data:`~acstate_wrapper.training.parsimony.MIN_EVIDENCE`
    transitions in), and a block that a block outside the set enters by a large share
    leaves it (a far cell of a random walk, entered from a common neighbour, and then
    the cells beyond it).

    A fringe joins block ``S`` when, for at least half of its incoming transitions,
    their (block, action) leads to ``S`` (:data:`LEAD_SHARE`), a fringe's move read as
    the move of the block it joins; unless more than half of its own moves under an
    action go where ``S``'s moves under it never do (a fringe may hold a few frames of
    another state; a state of its own moves elsewhere under most actions). Rounds repeat
    until none joins (joined blocks pool their transitions).

    Example:
        >>> now = np.repeat([2, 3], 200)  # blocks 2 and 3 both lead to block 0 ...
        >>> later = np.where(np.arange(400) % 100 == 0, 1, 0)  # ... or, 1% of the time, to 1
        >>> join_fringe_blocks(np.arange(4), now, later, np.zeros(400, np.int64), 1).tolist()
        [0, 0, 2, 3]
    """
    blocks, raw_now, raw_next, actions = _checked(blocks, raw_now, raw_next, actions, n_actions)
    while len(raw_now):
        joined = _join_fringe_round(
            blocks, raw_now, raw_next, actions, n_actions, share, significance
        )
        if np.array_equal(joined, blocks):
            break
        blocks = joined
    return blocks


class _Moves(NamedTuple):
    """Counted transitions between blocks (renumbered ``0 .. m-1``), one entry per
    distinct (block, action, next block): ``count`` of them; ``small``: the upper bound
    on their share of the (block, action)'s transitions is below the fringe share;
    ``lead``: where that (block, action) leads (:func:`_leads`, -1: nowhere);
    ``between``: the entry moves from one block into another."""

    source: np.ndarray
    action: np.ndarray
    to: np.ndarray
    count: np.ndarray
    small: np.ndarray
    lead: np.ndarray
    between: np.ndarray


def _join_fringe_round(
    blocks: np.ndarray,
    raw_now: np.ndarray,
    raw_next: np.ndarray,
    actions: np.ndarray,
    n_actions: int,
    share: float,
    significance: float,
) -> np.ndarray:
    """One round of :func:`join_fringe_blocks`: every fringe of ``blocks`` now joins."""
    blocks = blocks.copy()
    ids, moves = _counted_moves(
        blocks[raw_now], blocks[raw_next], actions, n_actions, share, significance
    )
    m = len(ids)
    arrivals = np.bincount(moves.to[moves.between], moves.count[moves.between], minlength=m)
    large = np.bincount(moves.to[moves.between & ~moves.small], minlength=m)
    allowed = (arrivals > 0) & ((large == 0) | (arrivals < MIN_EVIDENCE))
    while True:
        fringe = _entered_by_small_shares(moves, allowed)
        target = _fringe_targets(moves, fringe, n_actions)
        unresolved = target < 0
        target[unresolved] = np.flatnonzero(unresolved)
        rejected = unresolved | _contradicted(moves, target, fringe & ~unresolved)
        if not rejected.any():
            break
        allowed &= ~rejected
    for block in np.flatnonzero(fringe).tolist():
        blocks[blocks == ids[block]] = ids[target[block]]
    return blocks


def _counted_moves(
    b_now: np.ndarray,
    b_next: np.ndarray,
    actions: np.ndarray,
    n_actions: int,
    share: float,
    significance: float,
) -> tuple[np.ndarray, _Moves]:
    """The block ids seen in the transitions ``b_now -> b_next`` (block ids), and the
    transitions counted between them."""
    ids, index = np.unique(np.concatenate([b_now, b_next]), return_inverse=True)
    m = len(ids)
    source = index[: len(b_now)] * n_actions + actions  # (block, action) of each transition
    keys, counts = np.unique(source * m + index[len(b_now) :], return_counts=True)
    pair, to = keys // m, keys % m
    _, pair_of = np.unique(pair, return_inverse=True)
    totals = np.bincount(pair_of, weights=counts)[pair_of]
    upper = np.ones(len(keys))
    below = counts < totals
    upper[below] = beta.ppf(1.0 - significance, counts[below] + 1, totals[below] - counts[below])
    lead = _leads(pair_of, to, counts, totals)
    source_block = pair // n_actions
    small = upper < share
    return ids, _Moves(source_block, pair % n_actions, to, counts, small, lead, source_block != to)


def _entered_by_small_shares(moves: _Moves, allowed: np.ndarray) -> np.ndarray:
    """The largest set of ``allowed`` blocks that every move from outside into it enters
    by a small share: a block entered by a large share from outside leaves, which can
    open the set to the blocks it enters."""
    inside = allowed.copy()
    while True:
        entering = moves.between & ~moves.small & ~inside[moves.source]
        leaving = inside & (np.bincount(moves.to[entering], minlength=len(inside)) > 0)
        if not leaving.any():
            return inside
        inside &= ~leaving


def _fringe_targets(moves: _Moves, fringe: np.ndarray, n_actions: int) -> np.ndarray:
    """The block each ``fringe`` block joins (-1: none found), the others themselves:
    where its incoming (block, action)s lead, a fringe's read as its target's, for at
    least half of its incoming transitions. Targets spread along runs of fringes."""
    m = len(fringe)
    target = np.where(fringe, -1, np.arange(m))
    lead_of = np.full(m * n_actions, -1, dtype=np.int64)  # where each (block, action) leads
    lead_of[moves.source * n_actions + moves.action] = moves.lead
    entering = {
        block: moves.between & (moves.to == block) for block in np.flatnonzero(fringe).tolist()
    }
    found = True
    while found:
        found = False
        for block in np.flatnonzero(target < 0).tolist():
            into = entering[block] & (target[moves.source] >= 0)
            leads = lead_of[target[moves.source[into]] * n_actions + moves.action[into]]
            voting = (leads >= 0) & (leads != block)
            votes = np.bincount(leads[voting], moves.count[into][voting], minlength=m)
            best = int(votes.argmax())
            if votes[best] > 0 and 2 * votes[best] >= moves.count[entering[block]].sum():
                target[block] = best
                found = True
    final = target.copy()
    for block in np.flatnonzero(fringe & (target >= 0)).tolist():
        joins, hops = int(target[block]), 0
        while fringe[joins] and target[joins] >= 0 and hops < m:  # a fringe: follow it
            joins, hops = int(target[joins]), hops + 1
        final[block] = -1 if fringe[joins] else joins
    return final


def _contradicted(moves: _Moves, target: np.ndarray, fringe: np.ndarray) -> np.ndarray:
    """The ``fringe`` blocks more than half of whose own moves, read as their target's
    (``target[block]``) and with every next block read as its target, go where the
    target's moves under that action never do."""
    contradicted = np.zeros(len(fringe), dtype=bool)
    to = target[moves.to]
    for block in np.flatnonzero(fringe).tolist():
        own, theirs = moves.source == block, moves.source == target[block]
        known = set(zip(moves.action[theirs].tolist(), to[theirs].tolist(), strict=True))
        counted = set(moves.action[theirs].tolist())
        bad = sum(
            count
            for action, later, count in zip(
                moves.action[own].tolist(),
                to[own].tolist(),
                moves.count[own].tolist(),
                strict=True,
            )
            if action in counted and (action, later) not in known
        )
        contradicted[block] = 2 * bad > moves.count[own].sum()
    return contradicted


def _leads(
    pair_of: np.ndarray, to: np.ndarray, counts: np.ndarray, totals: np.ndarray
) -> np.ndarray:
    """For each counted (pair, next block), where its pair leads: the pair's most common
    next block where that takes :data:`LEAD_SHARE` of its transitions, else -1."""
    order = np.lexsort((-counts, pair_of))
    first = order[np.r_[True, pair_of[order][1:] != pair_of[order][:-1]]]
    lead = np.full(pair_of.max() + 1, -1)
    leading = counts[first] >= LEAD_SHARE * totals[first]
    lead[pair_of[first][leading]] = to[first][leading]
    return lead[pair_of]


@torch.no_grad()
def raw_codes(model: ACStateModel, observations: np.ndarray) -> np.ndarray:
    """Each observation's nearest code vector, before merges (``alias``)."""
    quantizer = model.quantizer
    alias = quantizer.alias.clone()
    quantizer.alias.copy_(torch.arange(quantizer.n_codes, device=alias.device))
    try:
        return model.encode(observations)
    finally:
        quantizer.alias.copy_(alias)


def split_unlumpable(
    model: ACStateModel,
    parts: list[Trajectory],
    min_count: int = MIN_COUNT,
    max_distance: float = MAX_DISTANCE,
    significance: float = SIGNIFICANCE,
) -> LumpabilityReport:
    """Undo the merges of ``model``'s codebook whose members lead elsewhere under some
    action on the transitions of ``parts`` (see :func:`refine_blocks`), then join its
    fringe blocks (:func:`join_fringe_blocks`); return the codes used on ``parts``
    before and after. A codebook without merges (finite scalar quantization, or one not
    started) is left as it is."""
    quantizer = model.quantizer
    if not hasattr(quantizer, "alias") or not bool(quantizer.initialised):
        used = len(np.unique(np.concatenate([model.encode(part.observations) for part in parts])))
        return LumpabilityReport(used, used)
    # one encoder pass per part: a code is its raw code's block (``alias``)
    raw = [raw_codes(model, part.observations) for part in parts]
    alias = quantizer.alias.cpu().numpy()
    before = len(np.unique(np.concatenate([alias[part_raw] for part_raw in raw])))
    now, later, actions = [], [], []
    for part, part_raw in zip(parts, raw, strict=True):
        steps = np.flatnonzero(part.horizon >= 1)
        now.append(part_raw[steps])
        later.append(part_raw[steps + 1])
        actions.append(part.actions[steps])
    transitions = (np.concatenate(now), np.concatenate(later), np.concatenate(actions))
    n_actions = model.config.n_actions
    refined = refine_blocks(alias, *transitions, n_actions, min_count, max_distance, significance)
    joined = join_fringe_blocks(refined, *transitions, n_actions, significance=significance)
    quantizer.alias.copy_(torch.from_numpy(joined).to(quantizer.alias.device))
    seen = np.concatenate(raw)
    after = len(np.unique(joined[seen]))
    return LumpabilityReport(before, after, len(np.unique(refined[seen])) - after)
