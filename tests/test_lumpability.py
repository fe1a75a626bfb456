"""The lumpability step: merges whose codes lead elsewhere under some action are undone."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import exo_envs  # noqa: F401  (registers the ids)
from acstate_wrapper.data import collect_random
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.nn.model import ACStateModel
from acstate_wrapper.training.lumpability import (
    FRINGE_SHARE,
    SIGNIFICANCE,
    _join_fringe_round,
    join_fringe_blocks,
    refine_blocks,
    split_unlumpable,
)
from acstate_wrapper.training.trainer import TrainConfig, model_config_for

RING = 6


def _ring_walk(steps: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw codes ``2 s + bit`` of a 6-ring (action 0 moves on, 1 stays; a random noise
    bit splits every state in two codes) along a random walk: now, next, actions."""
    rng = np.random.default_rng(seed)
    states, actions = [0], rng.integers(2, size=steps)
    for action in actions:
        states.append((states[-1] + 1 - int(action)) % RING)
    raw = 2 * np.array(states) + rng.integers(2, size=steps + 1)
    return raw[:-1], raw[1:], actions


def _same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    pairs = set(zip(a.tolist(), b.tolist(), strict=True))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def test_refine_blocks_splits_what_leads_elsewhere_and_keeps_one_states_codes():
    now, later, actions = _ring_walk(3000)
    blocks = 2 * (np.arange(2 * RING) // 2)  # each state's two codes merged: right
    assert np.array_equal(refine_blocks(blocks, now, later, actions, 2), blocks)
    wrong = blocks.copy()
    wrong[[6, 7]] = 0  # state 3 merged into state 0
    wrong[[8, 9]] = 2  # and state 4 into state 1
    # 0 -> 1 and 3 -> 4 lead to one block until {1, 4} splits (1 -> 2, 4 -> 5): two rounds
    refined = refine_blocks(wrong, now, later, actions, 2)
    assert _same_partition(refined, blocks) and refined[0] == 0 and refined[2] == 2


def test_refine_blocks_needs_evidence_and_a_significant_difference():
    rng = np.random.default_rng(1)
    # codes 0 and 1 lead at random to blocks 2 and 3 alike: sampling noise, no split
    now = np.repeat([0, 1], 40)
    later = rng.integers(2, 4, size=80)
    blocks = np.array([0, 0, 2, 3])
    assert refine_blocks(blocks, now, later, np.zeros(80, np.int64), 1).tolist() == [0, 0, 2, 3]
    # deterministic and different, but code 1 seen 3 times: too little to split
    now, later = np.array([0] * 20 + [1] * 3), np.array([2] * 20 + [3] * 3)
    assert refine_blocks(blocks, now, later, np.zeros(23, np.int64), 1).tolist() == [0, 0, 2, 3]
    with pytest.raises(ValueError, match="one entry per transition"):
        refine_blocks(blocks, now, later[:5], np.zeros(23, np.int64), 1)
    with pytest.raises(ValueError, match="beyond"):
        refine_blocks(blocks, now, later, np.ones(23, np.int64), 1)


def test_refine_blocks_pools_the_actions_of_a_rarely_seen_code():
    # code 0: 20 transitions under each of 4 actions, to blocks 2-5; code 1: 3 under each
    # (under MIN_COUNT for every action alone), a neighbouring cell's code that leads
    # elsewhere under three of them: only the actions pooled tell the two apart
    blocks = np.array([0, 0, 2, 3, 4, 5, 6])
    actions = np.concatenate([np.repeat(np.arange(4), 20), np.repeat(np.arange(4), 3)])
    now = np.repeat([0, 1], [80, 12])
    later = np.concatenate([np.repeat([2, 3, 4, 5], 20), np.repeat([6, 6, 6, 5], 3)])
    assert refine_blocks(blocks, now, later, actions, 4).tolist() == [0, 1, 2, 3, 4, 5, 6]
    # the same few transitions leading where code 0's do: one state's codes, kept
    alike = np.concatenate([np.repeat([2, 3, 4, 5], 20), np.repeat([2, 3, 4, 5], 3)])
    assert refine_blocks(blocks, now, alike, actions, 4).tolist() == blocks.tolist()


def _ring_with_fringe(
    steps: int, fringe_states: tuple[int, ...] = (0,)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw codes ``2 s`` of the 6-ring walk, but ``2 s + 1`` for a noise value seen on 1%
    of the steps in each of ``fringe_states`` (a fringe of code ``2 s``): now, next,
    actions."""
    rng = np.random.default_rng(0)
    states, actions = [0], rng.integers(2, size=steps)
    for action in actions:
        states.append((states[-1] + 1 - int(action)) % RING)
    states = np.array(states)
    raw = 2 * states + (np.isin(states, fringe_states) & (rng.random(steps + 1) < 0.01))
    return raw[:-1], raw[1:], actions


def test_join_fringe_blocks_joins_a_noise_split_of_a_state():
    now, later, actions = _ring_with_fringe(20_000)
    assert 20 < (now == 1).sum() < 60  # too rarely seen for the merge test's evidence
    blocks = np.arange(2 * RING)
    expected = blocks.copy()
    expected[1] = 0
    assert join_fringe_blocks(blocks, now, later, actions, 2).tolist() == expected.tolist()
    # the same fringe, but its moves go where code 0's never do: a state of its own, kept
    contradicting = later.copy()
    contradicting[now == 1] = np.where(actions[now == 1] == 0, 4, 8)
    kept = join_fringe_blocks(blocks, now, contradicting, actions, 2)
    assert kept.tolist() == blocks.tolist()
    with pytest.raises(ValueError, match="one entry per transition"):
        join_fringe_blocks(blocks, now, later[:5], actions, 2)


def test_join_fringe_blocks_joins_a_run_of_fringes_at_once():
    # a noise value that lasts 4 steps, 0.2% of the time, while the agent walks the ring:
    # codes 2 s + 1 of every state, entered from the common codes by ~1% of their moves,
    # but by most of the few moves of the fringe before (too large a share to bound)
    rng = np.random.default_rng(0)
    steps = 20_000
    states, actions = [0], rng.integers(2, size=steps)
    for action in actions:
        states.append((states[-1] + 1 - int(action)) % RING)
    noisy = np.zeros(steps + 1, dtype=bool)
    for start in np.flatnonzero(rng.random(steps + 1) < 0.002):
        noisy[start : start + 4] = True
    raw = 2 * np.array(states) + noisy
    now, later = raw[:-1], raw[1:]
    within, entering = (later % 2 == 1) & (now % 2 == 1), (later % 2 == 1) & (now % 2 == 0)
    assert within.sum() > 2 * entering.sum()  # most moves into a fringe come from one
    expected = 2 * (np.arange(2 * RING) // 2)
    one_round = _join_fringe_round(
        np.arange(2 * RING), now, later, actions, 2, FRINGE_SHARE, SIGNIFICANCE
    )
    assert one_round.tolist() == expected.tolist()
    joined = join_fringe_blocks(np.arange(2 * RING), now, later, actions, 2)
    assert joined.tolist() == expected.tolist()


def test_join_fringe_blocks_keeps_a_rarely_seen_state_and_halves_of_a_state():
    # block 3 is seen 6 times, but takes every transition of block 2 under action 1; block
    # 4, a cell beyond it, is seen 3 times and entered from block 3 alone, which also takes
    # a small share of block 0's moves: both far cells stay
    now = np.repeat([2, 2, 3, 3, 4, 0, 0], [200, 6, 6, 3, 3, 400, 1])
    later = np.repeat([0, 3, 0, 4, 3, 2, 3], [200, 6, 6, 3, 3, 400, 1])
    actions = np.repeat([0, 1, 0, 1, 0, 0, 0], [200, 6, 6, 3, 3, 400, 1])
    blocks = np.arange(5)
    assert join_fringe_blocks(blocks, now, later, actions, 2).tolist() == blocks.tolist()
    # a noise bit on half the steps: each state's two codes take half of every move
    now, later, actions = _ring_walk(20_000)
    blocks = np.arange(2 * RING)
    assert join_fringe_blocks(blocks, now, later, actions, 2).tolist() == blocks.tolist()


def test_split_unlumpable_undoes_a_wrong_merge_of_a_model():
    env = gym.make("ExoEnvs/PeriodicCycles-v0")
    traj = collect_random(env, 2000, seed=0, progress=False)
    config = TrainConfig(objective="acdf", max_k=2, bottleneck=BottleneckConfig(n_codes=10))
    torch.manual_seed(0)
    model = ACStateModel(model_config_for(traj, config, env.observation_space)).eval()
    n = env.unwrapped.num_endo_states
    observations = np.zeros((2 * n, n + 1), dtype=np.float32)  # each state with each bit
    observations[np.arange(2 * n), np.tile(np.arange(n), 2)] = 1.0
    observations[n:, -1] = 1.0
    with torch.no_grad():
        model.quantizer.initialise(model.features(torch.from_numpy(observations)))
    code = model.encode(observations).reshape(2, n)  # code[bit, state]
    assert len(np.unique(code)) == 2 * n
    for state in range(n):  # each state's two noise bits: right merges
        model.quantizer.merge(int(code[1, state]), int(code[0, state]))
    model.quantizer.merge(int(code[0, 3]), int(code[0, 1]))  # state 3 (3 -> 4, 1 -> 2): wrong
    report = split_unlumpable(model, [traj])
    after = model.encode(observations).reshape(2, n)
    assert (after[0] == after[1]).all() and len(np.unique(after)) == n
    assert (report.codes_before, report.codes_after) == (n - 1, n)
