"""Parsimony by construction: merge codes that the multi-step inverse model cannot tell apart.

A codebook larger than the state space splits some states into several codes (k-means
on features that still carry exogenous noise cuts one state's cloud in two). Two codes
of one state predict the same actions to every other code, so reporting one in place
of the other leaves the held-out inverse loss where it was; two codes of different
states do not. :func:`merge_indistinguishable` tests exactly that on held-out data and
merges greedily, so the number of codes follows what the actions can tell apart
rather than a KL weight or a codebook size chosen per environment.

The test runs on the held-out codes alone: pairs ``(c_t, c_{t+k}, k)`` with their
actions are grouped into distinct triples with action counts, and the inverse head is
evaluated on the triples a merge would change. Evidence that two codes are one state is
positive, not only the absence of a difference: two codes merge only when they are seen
in the same contexts (the same partner code at the same short horizon) and the head's
predictions agree there and overall. Two distant states of a maze share no context, and
the head, never asked to tell them apart, may predict alike for both (ResetMaze: distinct
states 20 steps apart at rises of 0.000 both ways): that absence of a difference is no
evidence. Candidates for each code are its
nearest codes *as the inverse head sees them* (its first layer is linear in the code
vectors, so the head's view of a code is that layer's response to it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from acstate_wrapper.data import Trajectory, eligible_steps
from acstate_wrapper.nn.model import ACStateModel

MERGE_TOLERANCE = 0.4
"""The largest rise of the held-out inverse loss, per pair, at which a code merges into a
code it shares contexts with (see :data:`MIN_OVERLAP`), both on the shared contexts and
over every pair it touches, as a fraction of the action information those pairs carry
(chance ``log(n_actions)`` minus their loss at short horizons). Relative, because a head
that has learned little tells even different states apart by little (short training
runs, rarely seen states). Measured on saved models (merge test off in training), the
larger of the two rises: exogenous splits of one arm state -0.5 to 0.2 (a few to 0.8),
of one small-house viewpoint up to 0.34; distinct states that share contexts at least
0.8 (arm: 0.89, NineMaze: 0.91, small house: 1.0), so 0.4 sits between the two."""
MIN_EVIDENCE = 32
"""Short-horizon pairs a code must touch for a merge test on a part. With little
evidence a code can seem to merge with anything: NineMaze, a one-step code of one state
lowered the loss when reported as its neighbour; planned exploration of a 17-cell
corridor (one random action per plan, 150-step refits) merged 3 cells at 32 pairs and
none at 128. Codes with less held-out evidence are tested on the training part, where
their state has four times the steps."""
CANDIDATES = 8
"""Codes tested as merge targets of each code: its nearest as the inverse head sees them."""
MIN_OVERLAP = 0.1
"""The least fraction of its short pairs a code must share with another (the same partner
at the same horizon, seen held out with both) to merge into it: positive evidence that
the two are seen in the same situations. Distant states of one maze share none
(NineMaze: 0.00 for every distinct pair whose overall rise is below 0.3; ResetMaze: at
most 0.02 for those below 0.01), so the head's guesses about them are never taken as
evidence that they are one state; exogenous splits of an arm state share 0.13-0.36
before any merge, 0.4-0.9 after."""
CUMULATIVE_TOLERANCE = 0.03
"""The largest rise of a part's whole inverse loss (every pair, every horizon) that the
merges of all rounds may cause together, as a fraction of the action information the
part's pairs carried before any merge; the round that passes it keeps its merges,
smallest rise first, up to the last within the bound, and merging stops. Each merge is
tested against the loss as it stands, so many small rises could otherwise add up to a
large loss. A round's first merges are its surest: FrozenLake8x8Overlay, seed 0, the
held-out part's second round (27 merges, 23 of them within one state, the wrong ones
among its last 9) ended at 1.31 times the bound; undone whole, it left the merge test
at 74 codes for 43 states, kept up to the bound at 48. Measured on saved models (merge
test off in training) with an earlier rule that also merged codes without shared
contexts: the periodic cart, where actions matter only at junctions, went from 40 codes
to 9 in three rounds (the third at +0.044) and stops at 14 (-0.009), still coarser than the 22
cells AC-State's population loss allows; the arm's merges (128 to 12 codes) and the small
house's (27 to 9) lower the held-out loss (-0.05, -0.12). On another CPU (session 7, the
same seeds, other float rounding) the small house's first round (27 to 18 codes, within
viewpoints) lowered it (-0.116 with 2 torch threads, -0.266 with 1), and the second
(18 to 9, every merge within a viewpoint: 100% accuracy, 100% exo-noise-ignoring) ended
at +0.0104 and +0.0230, which a bound of 0.01 undid. 0.03 sits between those and the
cart's wrong third round (+0.044); the window is narrow: with 0.03 on that CPU the
cart's AC-State codes merge 40 to 23 (78.6% held-out, ``acstate bench acdf``), the
population-loss tie the paper reports, while ACDF's lumpability step keeps 40."""
MAX_PAIRS = 200_000
"""Held-out pairs used at most (evenly spaced): enough for every code, bounded in memory."""


@dataclass(frozen=True)
class MergeReport:
    """What :func:`merge_indistinguishable` did: codes before and after, rounds kept, and
    whether :data:`CUMULATIVE_TOLERANCE` stopped merging (merges that passed their own
    test were left unmade)."""

    codes_before: int
    codes_after: int
    rounds: int
    bound_reached: bool = False


@dataclass
class _Triples:
    """Distinct ``(c_t, c_{t+k}, k)`` of the held-out pairs with their action counts."""

    now: np.ndarray
    later: np.ndarray
    k: np.ndarray
    counts: np.ndarray  # [T, n_actions]
    short: np.ndarray  # bool[T]: k <= short_k
    n_codes: int
    k_span: int  # horizons are below this
    keys: np.ndarray  # sorted int64[T]: :meth:`key` of each triple

    def key(self, now: np.ndarray, later: np.ndarray, k: np.ndarray) -> np.ndarray:
        """One integer per ``(now, later, k)``, the same for the same triple."""
        return (now.astype(np.int64) * (self.n_codes + 1) + later) * self.k_span + k


def all_pairs(part: Trajectory, max_k: int) -> tuple[np.ndarray, np.ndarray]:
    """Every ``(t, k)`` of ``part`` with ``k <= min(max_k, horizon[t])``, at most
    :data:`MAX_PAIRS` of them (evenly spaced)."""
    steps = eligible_steps(part)
    limits = np.minimum(max_k, part.horizon[steps])
    t = np.repeat(steps, limits)
    k = np.concatenate([np.arange(1, limit + 1) for limit in limits])
    if len(t) > MAX_PAIRS:
        keep = np.linspace(0, len(t) - 1, MAX_PAIRS).astype(np.int64)
        t, k = t[keep], k[keep]
    return t, k


def _triples(
    codes: np.ndarray, part: Trajectory, t: np.ndarray, k: np.ndarray, short_k: int, n: int
) -> _Triples:
    now, later = codes[t], codes[t + k]
    k_span = int(k.max()) + 1
    key = (now.astype(np.int64) * (n + 1) + later) * k_span + k
    unique, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    counts = np.zeros((len(unique), part.n_actions), dtype=np.float64)
    np.add.at(counts, (inverse.ravel(), part.actions[t]), 1.0)
    kept_k = k[first]
    return _Triples(now[first], later[first], kept_k, counts, kept_k <= short_k, n, k_span, unique)


class _InverseScorer:
    """The inverse head's loss on triples of codes, from a fixed codebook."""

    def __init__(self, model: ACStateModel) -> None:
        self.model = model
        self.vectors = model.quantizer.codebook

    @torch.no_grad()
    def nll(
        self, now: np.ndarray, later: np.ndarray, k: np.ndarray, counts: np.ndarray
    ) -> np.ndarray:
        """``-sum_a counts[a] log P(a | now, later, k)`` for each triple."""
        device = self.vectors.device
        logits = self.model.inverse_logits(
            self.vectors[torch.from_numpy(now).to(device)],
            self.vectors[torch.from_numpy(later).to(device)],
            torch.from_numpy(k).to(device),
        )
        log_p = F.log_softmax(logits.double(), dim=-1).cpu().numpy()
        return -(counts * log_p).sum(axis=1)

    @torch.no_grad()
    def neighbours(self, codes: np.ndarray, n: int) -> dict[int, np.ndarray]:
        """Each code's ``n`` nearest codes in the head's first-layer response."""
        first = self.model.inverse_head[0]
        latent = self.vectors.shape[1]
        index = torch.from_numpy(codes).to(self.vectors.device)
        vectors = self.vectors[index]
        as_now, as_later = first.weight[:, :latent], first.weight[:, latent : 2 * latent]
        view = torch.cat([vectors @ as_now.T, vectors @ as_later.T], dim=1)
        distances = torch.cdist(view, view)
        distances.fill_diagonal_(float("inf"))
        order = distances.argsort(dim=1)[:, :n].cpu().numpy()
        return {int(code): codes[row] for code, row in zip(codes, order, strict=True)}


def _evidence(triples: _Triples) -> dict[int, float]:
    """Short-horizon pairs touching each code (a pair from a code to itself once)."""
    short = triples.short
    pairs = triples.counts[short].sum(axis=1)
    now, later = triples.now[short], triples.later[short]
    touched = np.concatenate([now, later[later != now]])
    weights = np.concatenate([pairs, pairs[later != now]])
    codes, inverse = np.unique(touched, return_inverse=True)
    totals = np.bincount(inverse.ravel(), weights=weights)
    return dict(zip(codes.tolist(), totals.tolist(), strict=True))


class MergeTest(NamedTuple):
    """One way of one candidate merge, reporting a code as another.

    ``overall``: the loss rise per touched pair over every pair (short and all horizons,
    the larger); ``shared``: the rise per pair over the short pairs whose substituted
    triple was seen too (the contexts both codes share; inf if none); ``overlap``: the
    fraction of the short pairs so shared. Rises are relative to the action information
    of the touched short pairs (chance minus their loss, per pair)."""

    overall: float
    shared: float
    overlap: float


def _rises(
    scorer: _InverseScorer, triples: _Triples, base: np.ndarray, code: int, into: np.ndarray
) -> list[MergeTest]:
    """The :class:`MergeTest` of reporting ``code`` as each code of ``into``."""
    touched = np.flatnonzero((triples.now == code) | (triples.later == code))
    n_into = len(into)
    now = np.repeat(triples.now[None, touched], n_into, 0)
    later = np.repeat(triples.later[None, touched], n_into, 0)
    # a pair from ``code`` to a candidate (or to itself) is no context the two share
    partner = np.where(triples.now[touched] == code, triples.later[touched], triples.now[touched])
    outside = (partner[None] != into[:, None]) & (partner[None] != code)
    now = np.where(now == code, into[:, None], now)
    later = np.where(later == code, into[:, None], later)
    counts = triples.counts[touched]
    k = np.tile(triples.k[touched], n_into)
    merged = scorer.nll(now.ravel(), later.ravel(), k, np.tile(counts, (n_into, 1)))
    rise = merged.reshape(n_into, -1) - base[touched][None]
    pairs = counts.sum(axis=1)
    short = triples.short[touched]
    n_short = max(1.0, pairs[short].sum())
    chance = math.log(triples.counts.shape[1])
    information = max(chance - base[touched][short].sum() / n_short, 1e-9)
    rise_short = rise[:, short].sum(axis=1) / n_short
    rise_all = rise.sum(axis=1) / max(1.0, pairs.sum())
    seen = np.isin(triples.key(now, later, k.reshape(n_into, -1)), triples.keys)
    shared = seen & outside & short[None]
    n_shared = (shared * pairs[None]).sum(axis=1)
    rise_shared = np.where(shared, rise, 0.0).sum(axis=1) / np.maximum(n_shared, 1.0)
    overall = np.maximum(rise_short, rise_all) / information
    shared_rise = np.where(n_shared > 0, rise_shared / information, np.inf)
    overlap = n_shared / np.maximum((outside * short[None] * pairs[None]).sum(axis=1), 1.0)
    return [MergeTest(*map(float, row)) for row in zip(overall, shared_rise, overlap, strict=True)]


def _merge_round(
    scorer: _InverseScorer,
    triples: _Triples,
    base: np.ndarray,
    tolerance: float,
    movable: set[int] | None,
) -> list[tuple[int, int]]:
    """The merges of one round: each code at most once, smallest rise first.

    ``a`` merges into ``b`` (reports as ``b``) when they share at least
    :data:`MIN_OVERLAP` of ``a``'s short contexts and reporting ``a`` as ``b`` raises
    the loss by at most ``tolerance`` both on those contexts and over every pair ``a``
    touches (one way: after the merge the head sees ``b``'s vector for both). With
    ``movable``, only those codes are tested."""
    evidence = _evidence(triples)
    present = np.array(sorted(code for code, n in evidence.items() if n >= MIN_EVIDENCE))
    if len(present) < 2:
        return []
    neighbours = scorer.neighbours(present, min(CANDIDATES, len(present) - 1))
    tests: dict[tuple[int, int], MergeTest] = {}
    for code in present.tolist():
        if movable is not None and code not in movable:
            continue
        into = neighbours[code]
        rises = _rises(scorer, triples, base, code, into)
        tests.update({(code, b): test for b, test in zip(into.tolist(), rises, strict=True)})
    return choose_merges(tests, tolerance)


def choose_merges(
    tests: dict[tuple[int, int], MergeTest], tolerance: float
) -> list[tuple[int, int]]:
    """The merges ``(code, into)`` that the tests allow (see :func:`_merge_round`), each
    code in at most one, smallest rise first; ``tests[(a, b)]`` is reporting ``a`` as ``b``.

    Example:
        >>> alike, unshared = MergeTest(0.2, 0.1, 0.5), MergeTest(0.0, 0.0, 0.0)
        >>> choose_merges({(1, 0): alike, (3, 2): unshared}, MERGE_TOLERANCE)
        [(1, 0)]
    """
    proposals = [
        (max(test.overall, test.shared), code, into)
        for (code, into), test in tests.items()
        if test.overlap >= MIN_OVERLAP and max(test.overall, test.shared) <= tolerance
    ]
    merges, involved = [], set()
    for _, code, into in sorted(proposals):
        if code not in involved and into not in involved:
            merges.append((code, into))
            involved.update((code, into))
    return merges


def _report_as(merges: list[tuple[int, int]], n_codes: int) -> np.ndarray:
    """The code each of ``n_codes`` reports as after one round's ``merges`` (each code in
    at most one of them, see :func:`choose_merges`)."""
    report_as = np.arange(n_codes)
    for code, into in merges:
        report_as[code] = into
    return report_as


def _merge_part(
    scorer: _InverseScorer,
    codes: list[np.ndarray],
    index: int,
    part: Trajectory,
    horizons: tuple[int, int],
    tolerance: float,
    movable: set[int] | None,
) -> tuple[int, _Triples, bool]:
    """Merge rounds on ``part`` (whose codes are ``codes[index]``; every part's codes are
    updated in place) until none passes or together they pass
    :data:`CUMULATIVE_TOLERANCE` (that round keeps its merges up to the last within the
    bound, smallest rise first); return the rounds kept, the part's final triples and
    whether the bound stopped merging."""
    quantizer = scorer.model.quantizer
    max_k, short_k = horizons
    t, k = all_pairs(part, max_k)
    triples = _triples(codes[index], part, t, k, short_k, scorer.model.n_codes)
    base = scorer.nll(triples.now, triples.later, triples.k, triples.counts)
    start = base.sum()
    information = triples.counts.sum() * math.log(part.n_actions) - start
    allowed = CUMULATIVE_TOLERANCE * max(0.0, information)
    rounds = 0
    while merges := _merge_round(scorer, triples, base, tolerance, movable):
        # the round's merges, smallest rise first, up to the last that keeps the rounds
        # so far within the bound: a round's first merges are the surest
        for kept in range(len(merges), 0, -1):
            report_as = _report_as(merges[:kept], scorer.model.n_codes)
            candidate = _triples(report_as[codes[index]], part, t, k, short_k, scorer.model.n_codes)
            loss = scorer.nll(candidate.now, candidate.later, candidate.k, candidate.counts)
            if loss.sum() - start <= allowed:
                break
        else:
            return rounds, triples, True  # even the surest merge passes the bound
        for code, into in merges[:kept]:
            quantizer.merge(code, into)
        codes[:] = [report_as[part_codes] for part_codes in codes]
        triples, base = candidate, loss
        rounds += 1
        if kept < len(merges):
            return rounds, triples, True
    return rounds, triples, False


def merge_indistinguishable(
    model: ACStateModel,
    held_out: Trajectory,
    max_k: int,
    short_k: int,
    tolerance: float = MERGE_TOLERANCE,
    training: Trajectory | None = None,
) -> MergeReport:
    """Merge, round after round, codes seen in the same contexts whose merge raises the
    inverse loss of ``held_out``, per pair, by at most ``tolerance`` times the action
    information of those pairs (chance minus their loss; see :data:`MERGE_TOLERANCE`
    and :func:`_merge_round`), at horizons up to ``short_k`` and up to ``max_k``, while
    all merges together raise the part's whole loss by at most
    :data:`CUMULATIVE_TOLERANCE` of its information; return what changed (codes on
    both parts).

    Codes that ``held_out`` shows too little (fewer than :data:`MIN_EVIDENCE` pairs:
    rare states, or codes of the training block alone) are tested on ``training``
    instead, if given (a head that fits its training data tells codes apart there at
    least as well as on held-out data, so that test merges no more). A codebook that
    cannot merge (finite scalar quantization) is left as it is.
    """
    quantizer = model.quantizer
    was_training = model.training
    model.eval()
    parts = [held_out] if training is None else [held_out, training]
    codes = [model.encode(part.observations) for part in parts]
    before = len(np.unique(np.concatenate(codes)))
    if not hasattr(quantizer, "merge") or not bool(quantizer.initialised):
        return MergeReport(before, before, 0)
    scorer = _InverseScorer(model)
    rounds, bound_reached = 0, False
    movable: set[int] | None = None  # on the held-out part, every code may merge
    for index, part in enumerate(parts):
        part_rounds, triples, part_bound = _merge_part(
            scorer, codes, index, part, (max_k, short_k), tolerance, movable
        )
        rounds, bound_reached = rounds + part_rounds, bound_reached or part_bound
        # the training part tests only the codes with too little held-out evidence
        evidence = _evidence(triples)
        movable = {
            code
            for code in np.unique(np.concatenate(codes)).tolist()
            if evidence.get(code, 0.0) < MIN_EVIDENCE
        }
    model.train(was_training)
    return MergeReport(before, len(np.unique(np.concatenate(codes))), rounds, bound_reached)
