"""The self-diagnosis scores of :mod:`acstate_wrapper.code_consistency` on hand-built codes."""

from __future__ import annotations

import numpy as np
import pytest

from acstate_wrapper.code_consistency import (
    Transitions,
    adjusted_rand_index,
    block_agreement,
    counted_inverse_loss,
    transition_overlap,
)

SIDE = 5
MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]])


def grid_walk(steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Codes (cell ids) and actions of a random walk on a walled 5x5 grid."""
    rng = np.random.default_rng(seed)
    actions = rng.integers(4, size=steps)
    cell, cells = np.array([2, 2]), [12]
    for action in actions:
        cell = np.clip(cell + MOVES[action], 0, SIDE - 1)
        cells.append(int(cell[0] * SIDE + cell[1]))
    return np.array(cells), actions


@pytest.fixture(scope="module")
def walk() -> tuple[Transitions, Transitions]:
    codes, actions = grid_walk(3000, seed=0)
    return Transitions.along(codes[:2401], actions[:2400]), Transitions.along(
        codes[2400:], actions[2400:]
    )


def test_agent_state_codes_agree_between_blocks(walk):
    fitted, held_out = walk
    assert block_agreement(fitted, held_out, 4) == pytest.approx(1.0)
    # the Bayes inverse of a walled grid: ambiguous only against the walls
    assert 0.05 < counted_inverse_loss(fitted, held_out, 4) < 0.5


def test_time_stamps_and_relabelled_codes_disagree(walk):
    fitted, held_out = walk
    stamps = np.arange(3001) // 50
    _, actions = grid_walk(3000, seed=0)
    early, late = (
        Transitions.along(stamps[:2401], actions[:2400]),
        Transitions.along(stamps[2400:], actions[2400:]),
    )
    assert block_agreement(early, late, 4) < 0.05
    relabel = np.random.default_rng(1).permutation(SIDE * SIDE)  # codes mean other cells
    shuffled = Transitions(relabel[held_out.now], held_out.actions, relabel[held_out.later])
    assert block_agreement(fitted, shuffled, 4) < 0.3
    assert counted_inverse_loss(fitted, shuffled, 4) > np.log(4)


def test_codes_that_ignore_actions_predict_chance(walk):
    fitted, held_out = walk
    rng = np.random.default_rng(2)
    noise = [
        Transitions(rng.integers(3, size=n), t.actions, rng.integers(3, size=n))
        for t, n in ((fitted, len(fitted.now)), (held_out, len(held_out.now)))
    ]
    assert counted_inverse_loss(*noise, 4) == pytest.approx(np.log(4), abs=0.05)
    assert block_agreement(*noise, 4) > 0.9  # i.i.d. noise: the same in both blocks


def test_states_split_by_noise_agree_though_their_next_codes_vary():
    """Each cell split into three codes at random (as the arm's 32 codes for 9 states):
    the raw overlap falls with the sampling noise of the next codes, the agreement not."""
    cells, actions = grid_walk(3000, seed=0)
    codes = 3 * cells + np.random.default_rng(3).integers(3, size=len(cells))
    split = (
        Transitions.along(codes[:2401], actions[:2400]),
        Transitions.along(codes[2400:], actions[2400:]),
    )
    assert transition_overlap(*split, 4) < 0.9
    assert block_agreement(*split, 4) > 0.95


def test_empty_held_out_block_and_bad_lengths(walk):
    fitted, _ = walk
    empty = Transitions(np.zeros(0, int), np.zeros(0, int), np.zeros(0, int))
    assert block_agreement(fitted, empty, 4) == 1.0
    assert counted_inverse_loss(fitted, empty, 4) == 0.0
    with pytest.raises(ValueError, match="one action and one next code"):
        block_agreement(
            fitted, Transitions(np.zeros(3, int), np.zeros(2, int), np.zeros(3, int)), 4
        )


def test_adjusted_rand_index():
    rng = np.random.default_rng(0)
    labels = rng.integers(10, size=2000)
    assert adjusted_rand_index(labels, labels) == pytest.approx(1.0)
    assert adjusted_rand_index(labels, rng.permutation(10)[labels]) == pytest.approx(1.0)
    assert abs(adjusted_rand_index(labels, rng.integers(10, size=2000))) < 0.02
    # the values scikit-learn's adjusted_rand_score gives
    assert adjusted_rand_index(np.array([0, 0, 1, 1]), np.array([0, 0, 1, 2])) == pytest.approx(
        0.5714285714285715
    )
    assert adjusted_rand_index(np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1])) == pytest.approx(
        -0.5
    )
    assert adjusted_rand_index(np.zeros(4, int), np.arange(4)) == pytest.approx(0.0)
    assert adjusted_rand_index(np.zeros(4, int), np.zeros(4, int)) == 1.0
    with pytest.raises(ValueError, match="one length"):
        adjusted_rand_index(np.zeros(3, int), np.zeros(4, int))
