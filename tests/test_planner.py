"""The planner on hand-built latent MDPs, deterministic and stochastic, and goal sampling."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from acstate_wrapper.planning.latent_mdp import LatentMDP
from acstate_wrapper.planning.planner import (
    METHODS,
    UNREACHABLE_STEPS_PER_CODE,
    Planner,
    UnreachableGoalError,
    sample_goal,
)


def mdp_from_edges(n_codes: int, n_actions: int, edges) -> LatentMDP:
    """``edges``: ``(code, action, next_code, count)`` tuples."""
    mdp = LatentMDP(n_codes, n_actions)
    for code, action, nxt, count in edges:
        mdp.update(np.full(count, code), np.full(count, action), np.full(count, nxt))
    return mdp


def bfs_steps_to(table: np.ndarray, goal: int) -> np.ndarray:
    """Steps from every state to ``goal`` under a deterministic table (inf: unreachable)."""
    n_states = len(table)
    steps = np.full(n_states, np.inf)
    steps[goal] = 0
    queue = deque([goal])
    while queue:
        state = queue.popleft()
        for before in np.unique(np.nonzero(table == state)[0]):
            if np.isinf(steps[before]):
                steps[before] = steps[state] + 1
                queue.append(before)
    return steps


def planner(mdp: LatentMDP, method: str = "monte_carlo", seed: int = 0) -> Planner:
    return Planner(mdp, method=method, rng=np.random.default_rng(seed))


@pytest.mark.parametrize("method", METHODS)
def test_shortcut_beats_the_corridor(method):
    # corridor 0-1-2-3-4 (action 0 left, 1 right), plus action 2 jumping 0 -> 3
    edges = [(c, 1, c + 1, 3) for c in range(4)] + [(c, 0, c - 1, 3) for c in range(1, 5)]
    edges += [(0, 2, 3, 1)]
    mdp = mdp_from_edges(5, 3, edges)
    plan = planner(mdp, method)
    assert plan.plan(0, goal=4) == 2
    assert plan.distance(0, goal=4) == 2.0
    assert plan.plan(4, goal=0) == 0
    assert plan.plan(2, goal=4) == 1  # from 1 both ways take 3 steps
    costs = plan.action_costs(0, goal=4)
    assert costs.tolist() == [np.inf, 4.0, 2.0]  # action 0 was never taken from code 0


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_first_actions_are_optimal_on_random_deterministic_graphs(method, seed):
    rng = np.random.default_rng(seed)
    n_codes, n_actions = 25, 3
    table = rng.integers(n_codes, size=(n_codes, n_actions))
    states, actions = np.indices(table.shape).reshape(2, -1)
    mdp = LatentMDP(n_codes, n_actions)
    mdp.update(states, actions, table.ravel())
    plan = planner(mdp, method, seed)
    for goal in range(0, n_codes, 4):
        steps = bfs_steps_to(table, goal)
        for code in range(n_codes):
            if code == goal:
                assert plan.distance(code, goal) == 0.0
            elif np.isinf(steps[code]):
                with pytest.raises(UnreachableGoalError):
                    plan.plan(code, goal)
            else:
                action = plan.plan(code, goal)
                assert steps[table[code, action]] == steps[code] - 1
                assert plan.distance(code, goal) == steps[code]


@pytest.mark.parametrize("method", METHODS)
def test_retrying_an_unreliable_step_beats_a_reliable_detour(method):
    # from 0: action 0 reaches the goal 3 60% of the time (else stays at 0);
    # action 1 takes the reliable two-step detour 0 -> 1 -> 3. Expected steps 1.67 < 2.
    mdp = mdp_from_edges(4, 2, [(0, 0, 3, 6), (0, 0, 0, 4), (0, 1, 1, 5), (1, 1, 3, 5)])
    plan = Planner(mdp, method=method, n_samples=64, rng=np.random.default_rng(0))
    assert plan.plan(0, goal=3) == 0
    costs = plan.action_costs(0, goal=3)
    assert costs[1] == pytest.approx(2.0)
    assert costs[0] < 2.0


def test_monte_carlo_avoids_a_gamble_that_can_strand_the_agent():
    # action 0 from code 0: the goal 4 half the time, else the dead end 5 (never left);
    # action 1: a safe path 0 -> 1 -> 2 -> 4. The most likely path gambles; Monte Carlo
    # charges the stranded samples UNREACHABLE_STEPS_PER_CODE * n_codes steps.
    edges = [(0, 0, 4, 5), (0, 0, 5, 5), (0, 1, 1, 5), (1, 1, 2, 5), (2, 1, 4, 5)]
    mdp = mdp_from_edges(6, 2, edges)
    monte_carlo = Planner(mdp, n_samples=200, rng=np.random.default_rng(0))
    assert monte_carlo.plan(0, goal=4) == 1
    gamble = monte_carlo.action_costs(0, goal=4)[0]
    assert gamble == pytest.approx(0.5 * 1 + 0.5 * UNREACHABLE_STEPS_PER_CODE * 6, rel=0.15)
    assert planner(mdp, "neg_log_prob").plan(0, goal=4) == 0  # 1 + log 2 < 3


def test_rare_transitions_still_give_a_plan():
    # the only path to 2 uses a transition seen once in 1000 tries: no sample may take
    # it, so the Monte Carlo planner falls back to the most likely path
    mdp = mdp_from_edges(3, 1, [(0, 0, 0, 999), (0, 0, 1, 1), (1, 0, 2, 1)])
    plan = Planner(mdp, n_samples=4, rng=np.random.default_rng(0))
    assert plan.plan(0, goal=2) == 0
    assert np.isfinite(plan.distance(0, goal=2))


@pytest.mark.parametrize("method", METHODS)
def test_min_prob_ignores_rare_spurious_teleports(method):
    # corridor 0-1-...-6 (action 1 right, 0 left); action 0 from code 0 moves to 1 nine
    # times (as action 1 does), and one flipped code recorded a teleport to 6
    edges = [(c, 1, c + 1, 9) for c in range(6)] + [(c, 0, c - 1, 9) for c in range(1, 7)]
    mdp = mdp_from_edges(7, 2, [*edges, (0, 0, 1, 9), (0, 0, 6, 1)])
    assert Planner(mdp, method=method, rng=np.random.default_rng(0)).distance(0, 6) < 6
    filtered = Planner(mdp, method=method, min_prob=0.2, rng=np.random.default_rng(0))
    assert filtered.action_costs(0, 6).tolist() == [6.0, 6.0]


def test_monte_carlo_is_deterministic_given_the_generator():
    rng = np.random.default_rng(7)
    mdp = LatentMDP(12, 3)
    mdp.update(rng.integers(12, size=300), rng.integers(3, size=300), rng.integers(12, size=300))
    first = [Planner(mdp, rng=np.random.default_rng(1)).action_costs(c, 5) for c in range(12)]
    second = [Planner(mdp, rng=np.random.default_rng(1)).action_costs(c, 5) for c in range(12)]
    np.testing.assert_array_equal(first, second)


def test_planner_sees_updates_to_its_model():
    mdp = mdp_from_edges(3, 2, [(0, 0, 1, 1)])
    plan = planner(mdp)
    with pytest.raises(UnreachableGoalError, match="no observed path"):
        plan.plan(1, goal=0)
    mdp.update(np.array([1]), np.array([1]), np.array([0]))
    assert plan.plan(1, goal=0) == 1


def test_bad_input_gives_clear_errors():
    mdp = mdp_from_edges(4, 2, [(0, 0, 1, 2), (1, 1, 0, 2)])
    plan = planner(mdp)
    with pytest.raises(ValueError, match="never seen"):
        plan.plan(0, goal=3)
    with pytest.raises(ValueError, match="already at the goal"):
        plan.plan(1, goal=1)
    with pytest.raises(ValueError, match=r"use 0\.\.3"):
        plan.plan(0, goal=9)
    with pytest.raises(ValueError, match="empty"):
        planner(LatentMDP(4, 2)).plan(0, goal=1)
    with pytest.raises(ValueError, match="method"):
        Planner(mdp, method="bfs")
    with pytest.raises(ValueError, match="n_samples"):
        Planner(mdp, n_samples=0)
    with pytest.raises(ValueError, match="min_prob"):
        Planner(mdp, min_prob=1.0)
    with pytest.raises(TypeError, match="default_rng"):
        Planner(mdp, rng=np.random.RandomState(0))
    with pytest.raises(TypeError, match="LatentMDP"):
        Planner(mdp.counts)
    assert issubclass(UnreachableGoalError, ValueError)


def test_sample_goal_weights_reachable_codes_by_inverse_visits():
    # 0 <-> 1 often, 0 -> 2 once, 2 -> 3 twice; code 4 is seen but not reachable from 0
    mdp = mdp_from_edges(
        6, 2, [(0, 0, 1, 4), (1, 0, 0, 4), (0, 1, 2, 1), (2, 1, 3, 2), (4, 0, 5, 3)]
    )
    rng = np.random.default_rng(0)
    goals = np.array([sample_goal(mdp, 0, rng) for _ in range(4000)])
    assert set(goals.tolist()) == {1, 2, 3}  # never the current code, never unreachable
    weights = 1 / np.array([4, 1, 2])
    expected = weights / weights.sum()
    frequencies = np.bincount(goals, minlength=4)[1:4] / len(goals)
    np.testing.assert_allclose(frequencies, expected, atol=0.03)


def test_sample_goal_is_reproducible_and_leaves_the_global_rng_alone():
    mdp = mdp_from_edges(5, 1, [(0, 0, c, 1 + c) for c in range(1, 5)])
    state = np.random.get_state()[1].copy()
    draws = [[sample_goal(mdp, 0, np.random.default_rng(3)) for _ in range(5)] for _ in range(2)]
    assert draws[0] == draws[1]
    np.testing.assert_array_equal(np.random.get_state()[1], state)


def test_sample_goal_without_reachable_codes_returns_none():
    assert sample_goal(LatentMDP(3, 2), 0, np.random.default_rng(0)) is None
    mdp = mdp_from_edges(3, 2, [(0, 0, 1, 1)])
    assert sample_goal(mdp, 1, np.random.default_rng(0)) is None
    assert sample_goal(mdp, 0, np.random.default_rng(0)) == 1
    with pytest.raises(TypeError, match="Generator"):
        sample_goal(mdp, 0, 0)
