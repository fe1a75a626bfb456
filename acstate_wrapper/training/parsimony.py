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
evaluated on the triples a merge would change. Candidates for each code are its
nearest codes *as the inverse head sees them* (its first layer is linear in the code
vectors, so the head's view of a code is that layer's response to it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from acstate_wrapper.data import Trajectory, eligible_steps
from acstate_wrapper.nn.model import ACStateModel

MERGE_TOLERANCE = 0.05
"""The largest rise of the held-out inverse loss, per pair whose code changes, at which
two codes count as one, as a fraction of the action information those pairs carry
(chance ``log(n_actions)`` minus their loss at short horizons), in both directions.
Relative, because a head that has learned little tells even different states apart by
little (short training runs, rarely seen states). Measured on held-out merges of saved
models (merge test off in training): NineMaze grid seeds 0, 1 and 3 keep their 36
states apart at 0.05 (seed 1 merges one pair at 0.12); the arm's 128 codes merge to 21
for 9 states (17 at 0.12), the small house's 27 to 24 for 9 viewpoints, so the merge
test is safe but leaves most exogenous splits (parsimony below 0.9 there)."""
MIN_EVIDENCE = 32
"""Short-horizon pairs a code must touch for a merge test on a part. With little
evidence a code can seem to merge with anything: NineMaze, a one-step code of one state
lowered the loss when reported as its neighbour; planned exploration of a 17-cell
corridor (one random action per plan, 150-step refits) merged 3 cells at 32 pairs and
none at 128. Codes with less held-out evidence are tested on the training part, where
their state has four times the steps."""
CANDIDATES = 8
"""Codes tested as merge targets of each code: its nearest as the inverse head sees them."""
MAX_PAIRS = 200_000
"""Held-out pairs used at most (evenly spaced): enough for every code, bounded in memory."""


@dataclass(frozen=True)
class MergeReport:
    """What :func:`merge_indistinguishable` did: codes before and after, merges per round."""

    codes_before: int
    codes_after: int
    rounds: int


@dataclass
class _Triples:
    """Distinct ``(c_t, c_{t+k}, k)`` of the held-out pairs with their action counts."""

    now: np.ndarray
    later: np.ndarray
    k: np.ndarray
    counts: np.ndarray  # [T, n_actions]
    short: np.ndarray  # bool[T]: k <= short_k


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
    key = (now * (n + 1) + later) * (int(k.max()) + 1) + k
    unique, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    counts = np.zeros((len(unique), part.n_actions), dtype=np.float64)
    np.add.at(counts, (inverse.ravel(), part.actions[t]), 1.0)
    kept_k = k[first]
    return _Triples(now[first], later[first], kept_k, counts, kept_k <= short_k)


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


def _rises(
    scorer: _InverseScorer, triples: _Triples, base: np.ndarray, code: int, into: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """Loss rise per touched pair (short horizons, all horizons) of reporting ``code`` as
    each code of ``into``, and the action information of the touched short pairs: chance
    minus their loss, per pair."""
    touched = np.flatnonzero((triples.now == code) | (triples.later == code))
    n_into = len(into)
    now = np.repeat(triples.now[None, touched], n_into, 0)
    later = np.repeat(triples.later[None, touched], n_into, 0)
    now = np.where(now == code, into[:, None], now)
    later = np.where(later == code, into[:, None], later)
    counts = triples.counts[touched]
    k = np.tile(triples.k[touched], n_into)
    merged = scorer.nll(now.ravel(), later.ravel(), k, np.tile(counts, (n_into, 1)))
    rise = merged.reshape(n_into, -1) - base[touched][None]
    pairs = counts.sum(axis=1)
    short = triples.short[touched]
    n_short = max(1.0, pairs[short].sum())
    rise_short = rise[:, short].sum(axis=1) / n_short
    rise_all = rise.sum(axis=1) / max(1.0, pairs.sum())
    chance = math.log(triples.counts.shape[1])
    information = chance - base[touched][short].sum() / n_short
    return rise_short, rise_all, information


def _merge_round(
    scorer: _InverseScorer, triples: _Triples, tolerance: float, movable: set[int] | None
) -> list[tuple[int, int]]:
    """The merges of one round: each code at most once, smallest rise first. A merge must
    pass both ways (reporting ``a`` as ``b`` and ``b`` as ``a``): one way alone is fooled
    by a head whose predictions for one code do not carry over to held-out data, which
    then seem improved by another state's code (NineMaze grid, seeds 1-3: distinct
    states at -0.08 to 0.03 one way). With ``movable``, only those codes merge, into
    codes that stay, tested one way."""
    evidence = _evidence(triples)
    present = np.array(sorted(code for code, n in evidence.items() if n >= MIN_EVIDENCE))
    if len(present) < 2:
        return []
    base = scorer.nll(triples.now, triples.later, triples.k, triples.counts)
    neighbours = scorer.neighbours(present, min(CANDIDATES, len(present) - 1))
    relative: dict[tuple[int, int], float] = {}
    for code in present.tolist():
        if movable is not None and code not in movable:
            continue
        into = neighbours[code]
        rise_short, rise_all, information = _rises(scorer, triples, base, code, into)
        rise = np.maximum(rise_short, rise_all) / max(information, 1e-9)
        relative.update({(code, int(b)): float(r) for b, r in zip(into, rise, strict=True)})
    proposals = []
    for (code, into), rise in relative.items():
        if movable is None:  # both ways, each code tested as the other's neighbour
            back = relative.get((into, code), math.inf)
            rise = max(rise, back)
        if rise <= tolerance:
            proposals.append((rise, code, into))
    merges, involved = [], set()
    for _, code, into in sorted(proposals):
        if code not in involved and into not in involved:
            merges.append((code, into))
            involved.update((code, into))
    return merges


def merge_indistinguishable(
    model: ACStateModel,
    held_out: Trajectory,
    max_k: int,
    short_k: int,
    tolerance: float = MERGE_TOLERANCE,
    training: Trajectory | None = None,
) -> MergeReport:
    """Merge, round after round, codes whose merge raises the inverse loss of
    ``held_out``, per pair they touch, by at most ``tolerance`` times the action
    information of those pairs (chance minus their loss; see :data:`MERGE_TOLERANCE`),
    both at horizons up
    to ``short_k`` and up to ``max_k``; return what changed (codes on both parts).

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
    rounds = 0
    movable: set[int] | None = None  # on the held-out part, every code may merge
    for index, part in enumerate(parts):
        t, k = all_pairs(part, max_k)
        while True:
            triples = _triples(codes[index], part, t, k, short_k, model.n_codes)
            merges = _merge_round(scorer, triples, tolerance, movable)
            if not merges:
                break
            rounds += 1
            for code, into in merges:
                quantizer.merge(code, into)
                for part_codes in codes:
                    part_codes[part_codes == code] = into
        # the training part tests only the codes with too little held-out evidence
        evidence = _evidence(triples)
        movable = {
            code
            for code in np.unique(np.concatenate(codes)).tolist()
            if evidence.get(code, 0.0) < MIN_EVIDENCE
        }
    model.train(was_training)
    return MergeReport(before, len(np.unique(np.concatenate(codes))), rounds)
