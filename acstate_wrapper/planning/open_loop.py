"""Open-loop planning success: does the learned latent MDP get you from a start to a goal?

The evaluation of Levine, Stone and Zhang (2024): in the latent MDP learned from codes,
keep each ``(code, action)`` pair's most frequent successor (a deterministic graph),
plan the shortest action sequence from the start's code to the goal's code, then run
that sequence *open-loop* in the true dynamics. A trial succeeds when it ends in the
goal state; a goal code with no path counts as a failure. A latent MDP that merges
states with different futures (not Markov) plans sequences that go astray.

Example:
    >>> import numpy as np
    >>> from acstate_wrapper.planning.latent_mdp import LatentMDP
    >>> ring = np.array([[1, 2], [2, 0], [0, 1]])  # 3 states, two directions
    >>> codes = np.array([0, 1, 2, 0, 2, 1, 0])
    >>> actions = np.array([0, 0, 0, 1, 1, 1])
    >>> mdp = LatentMDP.from_codes(codes, actions, n_codes=3, n_actions=2)
    >>> plan_actions(mdp, start=0, goal=2)
    [1]
    >>> open_loop_success(mdp, ring, np.array([0, 1]), np.array([2, 0]), [0, 1], [2, 0])
    1.0
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from acstate_wrapper.planning.latent_mdp import LatentMDP


def likeliest_graph(mdp: LatentMDP) -> tuple[sparse.csr_array, np.ndarray]:
    """The deterministic graph of each seen pair's most frequent successor.

    Returns the unit-cost adjacency ``csr_array[n_codes, n_codes]`` and
    ``int64[n_codes, n_codes]``: the action of each edge (-1 where none; the lowest
    action when several lead to the same code).
    """
    counts = mdp.counts
    seen = counts.sum(axis=2) > 0
    successor = counts.argmax(axis=2)
    edge_action = np.full((mdp.n_codes, mdp.n_codes), -1, dtype=np.int64)
    for action in range(mdp.n_actions - 1, -1, -1):  # lowest action written last
        sources = np.flatnonzero(seen[:, action])
        edge_action[sources, successor[sources, action]] = action
    rows, cols = np.nonzero(edge_action >= 0)
    graph = sparse.csr_array((np.ones(len(rows)), (rows, cols)), shape=(mdp.n_codes, mdp.n_codes))
    return graph, edge_action


def plan_actions(
    mdp: LatentMDP,
    start: int,
    goal: int,
    graph: tuple[sparse.csr_array, np.ndarray] | None = None,
) -> list[int] | None:
    """The shortest action sequence from code ``start`` to code ``goal`` in
    :func:`likeliest_graph` (``[]`` if they are equal; None if no path)."""
    start, goal = mdp.check_code(start, "start"), mdp.check_code(goal, "goal")
    adjacency, edge_action = likeliest_graph(mdp) if graph is None else graph
    if start == goal:
        return []
    _, predecessors = csgraph.shortest_path(
        adjacency, directed=True, unweighted=True, indices=start, return_predecessors=True
    )
    if predecessors[goal] < 0:
        return None
    actions, node = [], goal
    while node != start:
        previous = int(predecessors[node])
        actions.append(int(edge_action[previous, node]))
        node = previous
    return actions[::-1]


def open_loop_success(
    mdp: LatentMDP,
    true_table: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    start_codes: Sequence[int],
    goal_codes: Sequence[int],
) -> float:
    """Fraction of trials whose plan, run open-loop in ``true_table[s, a]``, ends at the goal.

    Args:
        mdp: the learned latent MDP.
        true_table: ``int[n_states, n_actions]`` true deterministic dynamics.
        starts, goals: ``int[T]`` true start and goal state of each trial.
        start_codes, goal_codes: the codes the encoder gives the start's and the goal's
            observations (with their own exogenous noise).
    """
    starts, goals = np.asarray(starts, np.int64), np.asarray(goals, np.int64)
    if not len(starts) == len(goals) == len(start_codes) == len(goal_codes) > 0:
        raise ValueError(
            "starts, goals, start_codes and goal_codes must have one entry per trial, got "
            f"{len(starts)}, {len(goals)}, {len(start_codes)} and {len(goal_codes)}"
        )
    graph = likeliest_graph(mdp)
    wins = 0
    for start, goal, start_code, goal_code in zip(
        starts, goals, start_codes, goal_codes, strict=True
    ):
        plan = plan_actions(mdp, int(start_code), int(goal_code), graph)
        if plan is None:
            continue
        state = int(start)
        for action in plan:
            state = int(true_table[state, action])
        wins += int(state == goal)
    return wins / len(starts)
