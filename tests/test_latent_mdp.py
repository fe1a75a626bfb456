"""The count-based latent MDP: counts, estimates, reachability, exports, value iteration."""

from __future__ import annotations

from collections import deque

import gymnasium as gym
import numpy as np
import pytest

import exo_envs  # noqa: F401  (registers ExoEnvs/)
from acstate_wrapper.planning.latent_mdp import LatentMDP


def random_trajectory(seed: int, n_codes: int = 7, n_actions: int = 3, steps: int = 200):
    rng = np.random.default_rng(seed)
    return rng.integers(n_codes, size=steps + 1), rng.integers(n_actions, size=steps)


def loop_counts(codes, actions, n_codes, n_actions):
    counts = np.zeros((n_codes, n_actions, n_codes), dtype=np.int64)
    for t, action in enumerate(actions):
        counts[codes[t], action, codes[t + 1]] += 1
    return counts


def bfs(counts: np.ndarray, start: int) -> set[int]:
    seen, queue = {start}, deque([start])
    while queue:
        code = queue.popleft()
        for nxt in np.flatnonzero(counts[code].sum(axis=0)):
            if int(nxt) not in seen:
                seen.add(int(nxt))
                queue.append(int(nxt))
    return seen


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_counts_match_a_plain_loop(seed):
    codes, actions = random_trajectory(seed)
    mdp = LatentMDP.from_codes(codes, actions, n_codes=7, n_actions=3)
    np.testing.assert_array_equal(mdp.counts, loop_counts(codes, actions, 7, 3))
    assert mdp.n_transitions == len(actions)
    np.testing.assert_array_equal(mdp.visit_counts(), np.bincount(codes[1:], minlength=7))
    np.testing.assert_array_equal(mdp.action_counts(), mdp.counts.sum(axis=2))


def test_moves_marked_invalid_are_not_counted():
    codes, actions = random_trajectory(4)
    valid = np.random.default_rng(4).random(len(actions)) > 0.2  # False: a reset after t
    mdp = LatentMDP.from_codes(codes, actions, 7, 3, valid=valid)
    kept = np.flatnonzero(valid)
    expected = np.zeros((7, 3, 7), np.int64)
    np.add.at(expected, (codes[kept], actions[kept], codes[kept + 1]), 1)
    np.testing.assert_array_equal(mdp.counts, expected)
    with pytest.raises(ValueError, match="valid must mark each of the 200 moves"):
        LatentMDP.from_codes(codes, actions, 7, 3, valid=valid[:-1])


def test_incremental_updates_equal_one_batch():
    codes, actions = random_trajectory(3)
    whole = LatentMDP.from_codes(codes, actions, 7, 3)
    parts = LatentMDP(7, 3)
    for lo, hi in [(0, 1), (1, 50), (50, 50), (50, 200)]:
        parts.update(codes[lo:hi], actions[lo:hi], codes[lo + 1 : hi + 1])
    np.testing.assert_array_equal(parts.counts, whole.counts)


def test_transition_probs_are_normalised_where_seen_and_zero_elsewhere():
    codes, actions = random_trajectory(4, n_codes=10, steps=40)
    mdp = LatentMDP.from_codes(codes, actions, 10, 3)
    probs = mdp.transition_probs()
    seen = mdp.action_counts() > 0
    np.testing.assert_allclose(probs.sum(axis=2)[seen], 1.0)
    assert not probs[~seen].any()
    assert (~seen).any()  # the test covers unseen pairs


def test_counts_are_read_only():
    mdp = LatentMDP.from_codes(np.array([0, 1]), np.array([0]), 2, 1)
    with pytest.raises(ValueError, match="read-only"):
        mdp.counts[0, 0, 1] = 5


@pytest.mark.parametrize("seed", [0, 5])
def test_reachable_from_matches_breadth_first_search(seed):
    rng = np.random.default_rng(seed)
    n_codes = 30
    sources = rng.integers(n_codes, size=40)  # sparse: several components
    mdp = LatentMDP(n_codes, 2)
    mdp.update(sources, rng.integers(2, size=40), rng.integers(n_codes, size=40))
    for code in range(n_codes):
        assert mdp.reachable_from(code).tolist() == sorted(bfs(mdp.counts, code))


def test_ground_truth_reset_maze_model():
    env = gym.make("ExoEnvs/ResetMaze-v0", obs_type="grid", num_exo=0)
    table = env.unwrapped.endo_transition_table()  # [68, 6]
    states, actions = np.indices(table.shape).reshape(2, -1)
    mdp = LatentMDP(68, 6)
    mdp.update(states, actions, table.ravel())
    np.testing.assert_array_equal(mdp.transition_probs().argmax(axis=2), table)
    assert mdp.transition_probs().max(axis=2).min() == 1.0
    assert mdp.reachable_from(40).tolist() == env.unwrapped.reachable_endo_states()


def test_sparse_graph_and_networkx_exports():
    codes, actions = np.array([0, 1, 0, 1, 2]), np.array([1, 0, 1, 1])
    mdp = LatentMDP.from_codes(codes, actions, n_codes=4, n_actions=2)
    graph = mdp.to_sparse_graph()
    assert graph.shape == (4, 4)
    assert {
        (int(i), int(j)): int(v) for i, j, v in zip(*graph.nonzero(), graph.data, strict=True)
    } == {
        (0, 1): 2,
        (1, 0): 1,
        (1, 2): 1,
    }
    nx_graph = mdp.to_networkx()
    assert sorted(nx_graph.nodes) == [0, 1, 2]
    assert nx_graph.nodes[1]["visits"] == 2
    edges = {(s, t, a): d for s, t, a, d in nx_graph.edges(keys=True, data=True)}
    assert edges[(0, 1, 1)] == {"count": 2, "prob": 1.0}
    assert edges[(1, 2, 1)] == {"count": 1, "prob": 1.0}


def test_arrays_round_trip_through_npz(tmp_path):
    codes, actions = random_trajectory(6)
    mdp = LatentMDP.from_codes(codes, actions, 7, 3)
    np.savez(tmp_path / "mdp.npz", **mdp.to_arrays())
    with np.load(tmp_path / "mdp.npz", allow_pickle=False) as data:
        loaded = LatentMDP.from_counts(data["counts"])
        np.testing.assert_array_equal(data["visit_counts"], mdp.visit_counts())
        np.testing.assert_allclose(data["transition_probs"], mdp.transition_probs())
    np.testing.assert_array_equal(loaded.counts, mdp.counts)


def test_value_iteration_on_a_corridor():
    # 0 -> 1 -> 2 -> 3 (goal, episode ends on arrival); action 1 stays put
    codes = np.array([0, 1, 2, 3])
    mdp = LatentMDP.from_codes(codes, np.zeros(3, dtype=int), 4, 2)
    mdp.update(np.arange(3), np.ones(3, dtype=int), np.arange(3))
    rewards = np.zeros((4, 2))
    rewards[2, 0] = 1.0
    terminal = np.zeros((4, 2))
    terminal[2, 0] = 1.0
    values, q_values = mdp.value_iteration(rewards, gamma=0.9, terminal_probs=terminal)
    np.testing.assert_allclose(values, [0.81, 0.9, 1.0, 0.0])
    assert (q_values[:3].argmax(axis=1) == 0).all()
    # a stochastic step: action 0 from code 0 reaches code 1 half the time
    mdp.update(np.array([0]), np.array([0]), np.array([0]))
    values, _ = mdp.value_iteration(rewards, gamma=0.9, terminal_probs=terminal)
    assert values[0] == pytest.approx(0.9 * (0.5 * 0.9 + 0.5 * values[0]), rel=1e-6)


@pytest.mark.parametrize(
    ("args", "error", "match"),
    [
        ((np.array([0]), np.array([0]), np.array([3])), ValueError, "n_codes"),
        ((np.array([0]), np.array([2]), np.array([1])), ValueError, r"\[0, 2\)"),
        ((np.array([0, 1]), np.array([0]), np.array([1])), ValueError, "one length"),
        ((np.array([0.0]), np.array([0]), np.array([1])), TypeError, "integers"),
        ((np.array([[0]]), np.array([[0]]), np.array([[1]])), ValueError, "1-D"),
    ],
)
def test_bad_updates_raise_and_name_the_problem(args, error, match):
    mdp = LatentMDP(3, 2)
    with pytest.raises(error, match=match):
        mdp.update(*args)
    assert mdp.n_transitions == 0


def test_bad_constructor_and_query_arguments():
    with pytest.raises(ValueError, match="n_codes must be >= 1"):
        LatentMDP(0, 2)
    with pytest.raises(TypeError, match="n_actions must be an integer"):
        LatentMDP(3, True)
    with pytest.raises(ValueError, match="one more code than actions"):
        LatentMDP.from_codes(np.array([0, 1]), np.array([0, 1]), 2, 2)
    with pytest.raises(ValueError, match="shape"):
        LatentMDP.from_counts(np.zeros((2, 2, 3), dtype=int))
    mdp = LatentMDP(3, 2)
    with pytest.raises(ValueError, match=r"use 0\.\.2"):
        mdp.reachable_from(3)
    with pytest.raises(TypeError, match="code must be an integer"):
        mdp.reachable_from(1.0)
    with pytest.raises(ValueError, match="gamma"):
        mdp.value_iteration(np.zeros((3, 2)), gamma=1.0)
    with pytest.raises(ValueError, match="rewards must have shape"):
        mdp.value_iteration(np.zeros(3))


def test_empty_model_is_well_defined():
    mdp = LatentMDP(4, 2)
    assert mdp.n_transitions == 0 and mdp.seen_codes().size == 0
    assert mdp.reachable_from(2).tolist() == [2]
    assert not mdp.transition_probs().any()
    values, q_values = mdp.value_iteration(np.zeros((4, 2)))
    assert not values.any() and not q_values.any()
    assert "transitions=0" in repr(mdp)
