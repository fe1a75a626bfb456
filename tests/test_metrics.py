"""Metrics on hand-built cases, and the paper's one-step counterexample as tables."""

from __future__ import annotations

import numpy as np
import pytest

from acstate_wrapper.metrics import (
    code_to_endo,
    cooccurrence,
    dynamics_difference_error,
    endo_state_accuracy,
    evaluate_codes,
    exo_ignoring_accuracy,
    exo_probe_accuracy,
    reverse_purity,
    state_parsimony,
    tabular_inverse_loss,
)


def random_walk(table: np.ndarray, steps: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    states, actions = [0], rng.integers(table.shape[1], size=steps)
    for action in actions:
        states.append(table[states[-1], action])
    return np.array(states), actions


CHAIN = np.array([[1, 0], [2, 0], [2, 1]])  # action 0 right, 1 left, on 3 cells


def test_perfect_relabelled_encoder_scores_perfectly():
    ground, actions = random_walk(CHAIN, 500)
    codes = np.array([7, 3, 11])[ground]
    metrics = evaluate_codes(codes, ground, codes, ground, actions, CHAIN)
    assert metrics.accuracy == 1.0 and metrics.reverse_purity == 1.0
    assert metrics.parsimony == 1.0 and metrics.dynamics_error == 0.0
    assert metrics.states_explored == 3 and metrics.codes_used == 3


def test_known_merge_gives_the_exact_dde():
    """Two states merged into one code: P(g|c) = (5/9, 4/9), so the mean TV is exactly 1/2."""
    toggle_or_stay = np.array([[1, 0], [0, 1]])  # action 0 toggles, action 1 stays
    ground = np.array([0, 0, 1, 1, 0, 0, 1, 1, 0])
    actions = np.array([1, 0, 1, 0, 1, 0, 1, 0])
    codes = np.zeros_like(ground)
    assert dynamics_difference_error(codes, ground, actions, toggle_or_stay) == pytest.approx(50.0)
    # counted instead of exact ground dynamics: the same here (deterministic and visited)
    assert dynamics_difference_error(codes, ground, actions) == pytest.approx(50.0)


def test_dde_matches_a_direct_loop():
    ground, actions = random_walk(CHAIN, 400, seed=3)
    rng = np.random.default_rng(1)
    codes = np.where(rng.random(len(ground)) < 0.1, 5, ground)  # 10% noise code
    n_g, n_c, n_a = 3, 6, 2
    joint = cooccurrence(ground, codes, n_g, n_c).astype(float)
    p_g_given_c = joint / np.maximum(joint.sum(0, keepdims=True), 1)
    first = cooccurrence(ground[:-1], codes[:-1], n_g, n_c).astype(float)
    p_c_given_g = first / first.sum(1, keepdims=True)
    trans = np.zeros((n_c, n_a, n_c))
    for c, a, c2 in zip(codes[:-1], actions, codes[1:], strict=True):
        trans[c, a, c2] += 1
    trans /= np.maximum(trans.sum(-1, keepdims=True), 1)
    errors = []
    for g in range(n_g):
        for a in range(n_a):
            if not np.any((ground[:-1] == g) & (actions == a)):
                continue
            predicted = np.zeros(n_g)
            for c in range(n_c):
                for c2 in range(n_c):
                    predicted += p_c_given_g[g, c] * trans[c, a, c2] * p_g_given_c[:, c2]
            truth = np.eye(n_g)[CHAIN[g, a]]
            errors.append(0.5 * np.abs(predicted - truth).sum())
    expected = 100 * np.mean(errors)
    assert dynamics_difference_error(codes, ground, actions, CHAIN) == pytest.approx(expected)


def test_accuracy_purity_parsimony_on_a_split_and_a_merge():
    ground = np.array([0, 0, 1, 1, 2, 2])
    split = np.array([0, 1, 2, 2, 3, 3])  # state 0 split across two codes
    mapping = code_to_endo(split, ground)
    assert endo_state_accuracy(mapping, split, ground) == 1.0
    assert reverse_purity(split, ground) == pytest.approx(5 / 6)
    assert state_parsimony(split, ground) == pytest.approx(3 / 4)
    merged = np.array([0, 0, 0, 0, 1, 1])
    mapping = code_to_endo(merged, ground)
    assert endo_state_accuracy(mapping, merged, ground) == pytest.approx(4 / 6)
    assert state_parsimony(merged, ground) == pytest.approx(3 / 2)
    # a code never seen in training counts as wrong on held-out data
    assert endo_state_accuracy(mapping, np.array([9]), np.array([0])) == 0.0


def test_one_step_inverse_cannot_tell_the_paper_merge_but_multi_step_can():
    """The paper's cycle s1..s6 with {s1,s4}, {s2,s5}, {s3,s6} merged.

    One-step inverse: zero loss for both encoders, so it cannot tell them apart. With a
    'stay' action beside the two moves, the multi-step loss of the merged encoder is
    strictly higher for every k >= 2. (With only the two moves, the parity of k gives
    back the merged bit, and the merge costs nothing at any k: computed here too.)
    """
    cycle = np.array([[(s - 1) % 6, (s + 1) % 6, s] for s in range(6)])
    true, merged = np.arange(6), np.arange(6) % 3
    assert tabular_inverse_loss(cycle, true, 1) == pytest.approx(0.0, abs=1e-12)
    assert tabular_inverse_loss(cycle, merged, 1) == pytest.approx(0.0, abs=1e-12)
    for k in (2, 3, 4):
        assert tabular_inverse_loss(cycle, merged, k) > tabular_inverse_loss(cycle, true, k) + 0.05
    two_moves = cycle[:, :2]
    for k in (1, 2, 3):
        assert tabular_inverse_loss(two_moves, merged, k) == pytest.approx(
            tabular_inverse_loss(two_moves, true, k)
        )


def test_exo_probe_predicts_the_majority_exo_value_per_training_code():
    train_codes = np.array([0, 0, 0, 1, 1, 2])
    train_exo = np.array([1, 1, 2, 0, 0, 2])  # code 0 -> 1, code 1 -> 0, code 2 -> 2
    test_codes = np.array([0, 1, 2, 2, 5])  # code 5 never seen in training: wrong
    test_exo = np.array([1, 0, 2, 1, 0])
    assert exo_probe_accuracy(train_codes, train_exo, test_codes, test_exo) == pytest.approx(3 / 5)


def test_exo_ignoring_accuracy_is_one_at_chance_and_zero_when_decoded():
    codes = np.arange(6) % 3  # codes that are the exogenous state: fully decoded
    exo = np.arange(6) % 3
    decoded = exo_probe_accuracy(codes, exo, codes, exo)
    assert exo_ignoring_accuracy(decoded, 3) == pytest.approx(0.0)
    # one code for everything: the probe guesses one value, right a third of the time
    blind = exo_probe_accuracy(np.zeros(6, np.int64), exo, np.zeros(6, np.int64), exo)
    assert blind == pytest.approx(1 / 3)
    assert exo_ignoring_accuracy(blind, 3) == pytest.approx(1.0)
    # the paper's percent form: 1 - (E - 33.33) / (100 - 33.33)
    assert exo_ignoring_accuracy(0.6, 3) == pytest.approx(1 - (60 - 100 / 3) / (100 - 100 / 3))
    with pytest.raises(ValueError, match="at least 2"):
        exo_ignoring_accuracy(0.5, 1)
