"""Is the discovered latent MDP Markov? A check on held-out codes, with the fix to try.

AC-State's multi-step inverse loss can tie between the true encoder and one that merges
states whose futures differ (Levine, Stone and Zhang, 2024; see
:mod:`acstate_wrapper.exact_losses`). The merged codes then make a latent MDP that is
not Markov: in an environment whose controllable dynamics are deterministic, the
counted transitions of a ``(code, action)`` pair spread over several next codes, and
plans in that MDP go astray. :func:`markov_check` measures how deterministic the
held-out transitions are (and, given one, how well a forward model predicts them) and
says when to retrain with ``--objective acdf``.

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

from dataclasses import dataclass, field

import numpy as np

DETERMINISM_THRESHOLD = 0.95
"""Below this share of held-out transitions following their pair's likeliest successor,
the latent MDP is reported as not Markov (an encoder right on 97.5% of steps keeps about
0.95 of transitions, both ends right)."""

FORWARD_FLOOR = 1e-6
"""The forward model's probability of a held-out transition it never predicted."""


@dataclass
class SplitPair:
    """A ``(code, action)`` pair whose held-out successors spread over several codes."""

    code: int
    action: int
    count: int
    top_share: float
    successors: dict[int, int]


@dataclass
class MarkovReport:
    """What :func:`markov_check` found.

    Attributes:
        determinism: share of held-out transitions (of well-visited pairs) that go to
            their pair's most frequent next code; 1 for a Markov latent MDP of a
            deterministic environment.
        transitions: how many held-out transitions were counted.
        split_pairs: the well-visited pairs below the threshold, worst first.
        forward_loss: held-out ``-log P(c' | c, a)`` (nats) under the given forward
            model, or None.
        markov: whether ``determinism`` reaches the threshold; None when no pair was
            seen ``min_count`` times, so the check could not tell (many codes, or a
            short held-out run).
        threshold: that threshold.
        min_count: the visits a pair needs to be counted.
    """

    determinism: float
    transitions: int
    split_pairs: list[SplitPair] = field(default_factory=list)
    forward_loss: float | None = None
    markov: bool | None = True
    threshold: float = DETERMINISM_THRESHOLD
    min_count: int = 20

    def message(self) -> str:
        """One paragraph for a report: the finding and, if not Markov, the fix."""
        if self.markov is None:
            return (
                "The Markov check could not tell: no (code, action) pair was seen "
                f"{self.min_count} times in the held-out run. Score a longer held-out run "
                "(`--eval-samples`); many codes for few held-out steps can also mean codes "
                "that split states."
            )
        figures = (
            f"{100 * self.determinism:.1f}% of {self.transitions} held-out transitions go to "
            f"their (code, action) pair's most frequent next code"
        )
        if self.forward_loss is not None:
            figures += f"; the forward model's held-out loss is {self.forward_loss:.3f} nats"
        if self.markov:
            return f"The latent MDP looks Markov: {figures}."
        worst = ", ".join(
            f"code {p.code} action {p.action}: {100 * p.top_share:.0f}% of {p.count}"
            for p in self.split_pairs[:3]
        )
        return (
            f"The latent MDP is not Markov on held-out data: {figures} (threshold "
            f"{100 * self.threshold:.0f}%); {len(self.split_pairs)} pairs are split ({worst}). "
            "If the environment's controllable dynamics are deterministic, the codes merge "
            "states with different futures, which the multi-step inverse loss alone "
            "cannot see: retrain with `--objective acdf` (multi-step inverse plus a latent "
            "forward model; see the README, 'When to choose --objective acdf')."
        )


def markov_check(
    codes: np.ndarray,
    actions: np.ndarray,
    n_codes: int | None = None,
    n_actions: int | None = None,
    forward_probs: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    min_count: int = 20,
    threshold: float = DETERMINISM_THRESHOLD,
) -> MarkovReport:
    """Check held-out codes for a non-Markov latent MDP.

    Args:
        codes: ``int[T+1]`` codes of a held-out trajectory (not the training one).
        actions: ``int[T]`` actions between them.
        n_codes, n_actions: sizes (default: from the data).
        forward_probs: optional ``float[n_codes, n_actions, n_codes]`` forward model
            ``P(c' | c, a)``, e.g. ``LatentMDP.transition_probs()`` of the training codes.
        valid: optional ``bool[T]``: transitions to count (e.g. not across resets).
        min_count: pairs seen fewer times are left out of the determinism figure.
        threshold: the determinism below which the report says "not Markov".
    """
    codes, actions = np.asarray(codes, np.int64), np.asarray(actions, np.int64)
    if codes.ndim != 1 or len(codes) != len(actions) + 1:
        raise ValueError(
            f"markov_check needs codes[T+1] and actions[T], got shapes {codes.shape} and "
            f"{actions.shape}"
        )
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f"threshold must be in (0, 1], got {threshold}")
    mask = np.ones(len(actions), bool) if valid is None else np.asarray(valid, bool)
    n_codes = int(codes.max()) + 1 if n_codes is None else n_codes
    n_actions = int(actions.max()) + 1 if n_actions is None else n_actions
    source, action, target = codes[:-1][mask], actions[mask], codes[1:][mask]
    counts = np.zeros((n_codes, n_actions, n_codes), dtype=np.int64)
    np.add.at(counts, (source, action, target), 1)
    totals, tops = counts.sum(axis=2), counts.max(axis=2)
    kept = totals >= min_count
    counted = int(totals[kept].sum())
    determinism = float(tops[kept].sum() / counted) if counted else 1.0  # markov: None
    shares = np.divide(tops, totals, out=np.ones(totals.shape), where=totals > 0)
    split = [
        SplitPair(
            code=int(c),
            action=int(a),
            count=int(totals[c, a]),
            top_share=float(shares[c, a]),
            successors={int(d): int(counts[c, a, d]) for d in np.flatnonzero(counts[c, a])},
        )
        for c, a in zip(*np.nonzero(kept & (shares < threshold)), strict=True)
    ]
    split.sort(key=lambda pair: (pair.top_share, -pair.count))
    forward_loss = None
    if forward_probs is not None:
        probs = np.asarray(forward_probs, dtype=np.float64)
        if probs.shape != (n_codes, n_actions, n_codes):
            raise ValueError(
                f"forward_probs must have shape {(n_codes, n_actions, n_codes)}, got {probs.shape}"
            )
        predicted = np.maximum(probs[source, action, target], FORWARD_FLOOR)
        forward_loss = float(-np.log(predicted).mean()) if len(predicted) else 0.0
    return MarkovReport(
        determinism=determinism,
        transitions=counted,
        split_pairs=split,
        forward_loss=forward_loss,
        markov=determinism >= threshold if counted else None,
        threshold=threshold,
        min_count=min_count,
    )
