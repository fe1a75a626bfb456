"""Shortest paths to a goal code over a learned latent MDP (:mod:`.latent_mdp`).

Transitions estimated from an imperfect encoder are stochastic even when the true
endogenous dynamics are deterministic, so the planner must cope with ``T(c' | c, a)``
spread over several codes. Two methods, both built on
:func:`scipy.sparse.csgraph.dijkstra` run from the goal on the reversed graph:

* ``"monte_carlo"`` (default; the paper's "Monte Carlo Dijkstra"): sample
  ``n_samples`` deterministic graphs, each ``(c, a)`` pair sending to one code drawn
  from its counts; in each sample the cost of action ``a`` from ``c`` is
  ``1 + d(c')``, steps to the goal through the sampled successor; the planner takes the
  action with the lowest mean cost. A sample in which the goal cannot be reached counts
  :data:`UNREACHABLE_STEPS_PER_CODE` ``* n_codes`` steps, more than any path, so risky
  actions pay for the samples where they lead nowhere. Where no sample reaches the goal
  though an observed path does (through rare transitions), it falls back to
  ``"neg_log_prob"``.
* ``"neg_log_prob"``: one graph whose edge ``c -> c'`` costs
  ``min_a 1 - log T(c' | c, a)``: a path's cost is its length plus the negative log of
  the chance that every step goes as planned, so the planner takes the most reliable of
  short paths. Deterministic, but blind to recovery after a failed step.

Both can first drop rare successors (``min_prob``): a code flipped now and then by
an imperfect encoder records spurious "teleport" edges that shortest paths are drawn to.

Plans are closed-loop: call :meth:`Planner.plan` again from the code observed after
each step. :func:`sample_goal` is the exploration rule that picks rarely visited goals.

Example:
    >>> import numpy as np
    >>> from acstate_wrapper.planning.latent_mdp import LatentMDP
    >>> # a corridor 0 - 1 - 2 - 3: action 0 moves left, action 1 moves right
    >>> codes = np.array([0, 1, 2, 3, 2, 1, 0])
    >>> actions = np.array([1, 1, 1, 0, 0, 0])
    >>> mdp = LatentMDP.from_codes(codes, actions, n_codes=4, n_actions=2)
    >>> planner = Planner(mdp, rng=np.random.default_rng(0))
    >>> planner.plan(0, goal=3), planner.plan(3, goal=1), planner.distance(0, goal=3)
    (1, 0, 3.0)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from acstate_wrapper.metrics import normalise_counts
from acstate_wrapper.planning.latent_mdp import LatentMDP
from exo_envs.validation import check_int

METHODS = ("monte_carlo", "neg_log_prob")

UNREACHABLE_STEPS_PER_CODE = 2
"""A Monte Carlo sample with no path to the goal costs this many steps per code."""


class UnreachableGoalError(ValueError):
    """No observed path leads from the current code to the goal."""


def _check_rng(rng: Any) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"rng must be a numpy Generator, got {type(rng).__name__}; "
            "pass np.random.default_rng(seed)"
        )
    return rng


class Planner:
    """First actions of shortest paths to a goal code over a learned latent MDP.

    The planner reads ``mdp`` at every call, so transitions added to it later are used
    at once.

    Args:
        mdp: the learned model to plan on.
        method: ``"monte_carlo"`` or ``"neg_log_prob"`` (see the module docstring).
        n_samples: sampled graphs per plan for ``"monte_carlo"``.
        min_prob: plan as if successors with ``T(c' | c, a) < min_prob`` were never
            seen (the likeliest successor of each pair always stays). Encoder errors
            that flip a code now and then add rare spurious edges, "teleports" that a
            shortest path is drawn to; ``0.1`` filters most of them. ``0`` keeps all.
        rng: the generator for the samples; plans are deterministic given its state.
            ``None`` makes a fresh unseeded one.
    """

    def __init__(
        self,
        mdp: LatentMDP,
        method: str = "monte_carlo",
        n_samples: int = 16,
        min_prob: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> None:
        if not isinstance(mdp, LatentMDP):
            raise TypeError(f"mdp must be a LatentMDP, got {type(mdp).__name__}")
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        n_samples = check_int(n_samples, "n_samples", low=1)
        if not 0.0 <= min_prob < 1.0:
            raise ValueError(f"min_prob must be in [0, 1), got {min_prob}")
        self.mdp = mdp
        self.method = method
        self.n_samples = int(n_samples)
        self.min_prob = float(min_prob)
        self.rng = np.random.default_rng() if rng is None else _check_rng(rng)

    def action_costs(self, code: int, goal: int) -> np.ndarray:
        """``float64[n_actions]``: estimated steps to ``goal`` after each action from ``code``.

        ``inf`` for actions never taken from ``code`` and for actions after which no
        observed path reaches the goal. For ``"neg_log_prob"`` the costs are path costs
        (steps plus ``-log`` success probability), equal to steps on deterministic models.

        Raises:
            ValueError: ``code`` or ``goal`` is out of range, or ``goal`` was never seen.
        """
        code, goal = self._check(code, goal)
        if self.method == "monte_carlo":
            return self._monte_carlo_costs(code, goal)
        return self._neg_log_prob_costs(code, goal)

    def plan(self, code: int, goal: int) -> int:
        """The action to take from ``code`` towards ``goal`` (lowest cost; ties: lowest id).

        Raises:
            UnreachableGoalError: no observed path leads from ``code`` to ``goal``
                (take an exploratory action, or pick another goal).
            ValueError: ``code == goal``, an out-of-range code, or a goal never seen.
        """
        if code == goal:
            raise ValueError(f"already at the goal code {goal}: nothing to plan")
        costs = self.action_costs(code, goal)
        if not np.isfinite(costs).any():
            raise UnreachableGoalError(
                f"no observed path leads from code {code} to goal code {goal}; collect "
                "more transitions or pick a goal in mdp.reachable_from(code)"
            )
        return int(np.argmin(costs))

    def distance(self, code: int, goal: int) -> float:
        """Estimated steps from ``code`` to ``goal``: 0 at the goal, ``inf`` if unreachable."""
        if code == goal:
            self._check(code, goal)
            return 0.0
        return float(self.action_costs(code, goal).min())

    # ------------------------------------------------------------ methods
    def _check(self, code: int, goal: int) -> tuple[int, int]:
        mdp = self.mdp
        code, goal = mdp.check_code(code, "code"), mdp.check_code(goal, "goal")
        if mdp.n_transitions == 0:
            raise ValueError("the latent MDP is empty: add transitions with mdp.update() first")
        if goal not in mdp.seen_codes():
            raise ValueError(
                f"goal code {goal} was never seen in the latent MDP, so no path can lead "
                "there; choose one of mdp.seen_codes()"
            )
        return code, goal

    def _planning_counts(self) -> np.ndarray:
        """The counts without rare successors: ``T(c' | c, a) < min_prob``, unless the likeliest."""
        counts = self.mdp.counts
        if self.min_prob == 0.0:
            return counts
        totals = counts.sum(axis=2, keepdims=True)
        keep = (counts >= self.min_prob * totals) | (counts == counts.max(axis=2, keepdims=True))
        return np.where(keep, counts, 0)

    def _monte_carlo_costs(self, code: int, goal: int) -> np.ndarray:
        n_codes, n_actions, k = self.mdp.n_codes, self.mdp.n_actions, self.n_samples
        counts = self._planning_counts().reshape(n_codes * n_actions, n_codes)
        totals = counts.sum(axis=1)
        pairs = np.flatnonzero(totals)  # observed (code, action) pairs, as code * A + a
        # Draw a successor for every pair in every sample at once: an integer uniform in
        # the pair's stretch of the cumulative counts, located by one searchsorted.
        cumulative = np.cumsum(counts[pairs].ravel())
        starts = cumulative[n_codes - 1 :: n_codes] - totals[pairs]
        draws = starts + self.rng.integers(totals[pairs], size=(k, len(pairs)))
        successors = np.searchsorted(cumulative, draws, side="right") % n_codes  # [k, P]
        # All samples as one block-diagonal graph, reversed (successor -> code) so that a
        # single Dijkstra run per sample from the goal gives every code's steps to it.
        offsets = (np.arange(k) * n_codes)[:, None]
        sources = np.broadcast_to(pairs // n_actions, (k, len(pairs))) + offsets
        graph = sparse.csr_array(
            (np.ones(sources.size), ((successors + offsets).ravel(), sources.ravel())),
            shape=(k * n_codes, k * n_codes),
        )
        steps = csgraph.dijkstra(graph, indices=goal + offsets[:, 0], unweighted=True)
        steps = steps.reshape(k, k, n_codes)[np.arange(k), np.arange(k)]  # [k, n_codes]
        steps = np.minimum(steps, UNREACHABLE_STEPS_PER_CODE * n_codes - 1)

        costs = np.full(n_actions, np.inf)
        mine = np.flatnonzero(pairs // n_actions == code)
        if mine.size:
            sample_costs = 1 + steps[np.arange(k)[:, None], successors[:, mine]]
            mean = sample_costs.mean(axis=0)
            reaches = (sample_costs < UNREACHABLE_STEPS_PER_CODE * n_codes).any(axis=0)
            costs[pairs[mine] % n_actions] = np.where(reaches, mean, np.inf)
        if np.isinf(costs).all():  # no sample took the rare transitions a path may need
            return self._neg_log_prob_costs(code, goal)
        return costs

    def _neg_log_prob_costs(self, code: int, goal: int) -> np.ndarray:
        n_codes = self.mdp.n_codes
        counts = self._planning_counts()
        probs = normalise_counts(counts)
        with np.errstate(divide="ignore"):
            step_costs = 1.0 - np.log(probs)  # inf where a transition was never seen
        edge_costs = step_costs.min(axis=1)  # [c, c'], best action per edge
        source, target = np.nonzero(np.isfinite(edge_costs))
        reversed_graph = sparse.csr_array(
            (edge_costs[source, target], (target, source)), shape=(n_codes, n_codes)
        )
        to_goal = csgraph.dijkstra(reversed_graph, indices=goal)
        return (step_costs[code] + to_goal[None, :]).min(axis=1)


def sample_goal(mdp: LatentMDP, current_code: int, rng: np.random.Generator) -> int | None:
    """A goal for exploration: a code reachable from ``current_code``, rarely visited.

    Each reachable code other than ``current_code`` is drawn with probability
    proportional to ``1 / visits`` (:meth:`LatentMDP.visit_counts`), so the frontier of
    the explored region is the likeliest goal (the paper's ``findgoal``). Uses only
    ``rng``; the global NumPy state is never touched.

    Returns:
        The goal code, or ``None`` when no other code is reachable yet (an empty model,
        or a code never left): take a uniformly random action then.

    Example:
        >>> import numpy as np
        >>> mdp = LatentMDP.from_codes(np.array([0, 1, 0, 1, 0, 2]),
        ...                            np.array([1, 0, 1, 0, 1]), n_codes=3, n_actions=2)
        >>> rng = np.random.default_rng(0)
        >>> goals = [sample_goal(mdp, 0, rng) for _ in range(1000)]
        >>> goals.count(2) > goals.count(1)  # code 2 was visited once, code 1 twice
        True
        >>> print(sample_goal(mdp, 2, rng))  # nothing observed leaves code 2
        None
    """
    if not isinstance(mdp, LatentMDP):
        raise TypeError(f"mdp must be a LatentMDP, got {type(mdp).__name__}")
    rng = _check_rng(rng)
    candidates = mdp.reachable_from(current_code)
    candidates = candidates[candidates != current_code]
    if candidates.size == 0:
        return None
    # a reachable code other than the start was entered by a transition: visits >= 1
    weights = 1.0 / mdp.visit_counts()[candidates]
    return int(rng.choice(candidates, p=weights / weights.sum()))
