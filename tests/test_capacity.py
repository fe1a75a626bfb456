"""Capacity that follows the data: the codebook grows, indistinguishable codes merge."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from acstate_wrapper.checkpoint import load_model, save_model
from acstate_wrapper.data import Trajectory
from acstate_wrapper.jobs.discover import codebook_record
from acstate_wrapper.jobs.reports import DiscoveryReport, discovery_markdown
from acstate_wrapper.metrics import code_to_endo, endo_state_accuracy, state_parsimony
from acstate_wrapper.nn.bottleneck import BottleneckConfig, VectorQuantizer
from acstate_wrapper.training import parsimony
from acstate_wrapper.training.evaluation import Plateau
from acstate_wrapper.training.parsimony import (
    MERGE_TOLERANCE,
    MergeTest,
    _rises,
    _triples,
    all_pairs,
    choose_merges,
    merge_indistinguishable,
)
from acstate_wrapper.training.trainer import TrainConfig, TrainResult, train


def noisy_line(n_states: int, steps: int, seed: int = 0) -> Trajectory:
    """A random walk on a line of ``n_states`` (actions left/right), observed as the
    state's one-hot beside three uniform noise values that change every step."""
    rng = np.random.default_rng(seed)
    states = np.zeros(steps + 1, np.int64)
    states[0] = n_states // 2
    actions = rng.integers(2, size=steps)
    for t in range(steps):
        states[t + 1] = np.clip(states[t] + (1 if actions[t] else -1), 0, n_states - 1)
    noise = rng.random((steps + 1, 3), dtype=np.float32)
    observations = np.concatenate([np.eye(n_states, dtype=np.float32)[states], noise], axis=1)
    horizon = np.arange(steps, 0, -1)
    return Trajectory(observations, actions, 2, np.ones(steps, bool), horizon, states)


def line_config(n_codes: int, merge_codes: bool = True, steps: int = 500) -> TrainConfig:
    """The noise read at full weight (inputs weighed only at a narrow restart), so that
    k-means splits each state by it and the merge test has splits to join."""
    return TrainConfig(
        steps=steps,
        max_k=4,
        batch_size=128,
        merge_codes=merge_codes,
        weigh_inputs="restart",
        bottleneck=BottleneckConfig(n_codes=n_codes),
    )


@pytest.fixture(scope="module")
def six_states() -> Trajectory:
    return noisy_line(6, 2500)


@pytest.fixture(scope="module")
def unmerged(six_states: Trajectory) -> TrainResult:
    """64 codes for the six states, the merge test off (tests merge copies of its model)."""
    return train(six_states, line_config(64, merge_codes=False, steps=1500), progress=False)


def test_codes_of_one_state_merge(six_states: Trajectory, unmerged: TrainResult) -> None:
    """64 codes for 6 states: k-means splits each state by the noise; the merge test
    merges most of the splits (never two states), and without it they all stay."""
    merged = train(six_states, line_config(64, steps=1500), progress=False)
    split = unmerged
    merged_codes = merged.model.encode(six_states.observations)
    split_codes = split.model.encode(six_states.observations)
    assert merged.merge is not None and merged.merge.codes_after < merged.merge.codes_before
    n_merged, n_split = len(np.unique(merged_codes)), len(np.unique(split_codes))
    assert n_split > 24 and 6 <= n_merged <= n_split // 2, (n_merged, n_split)
    mapping = code_to_endo(merged_codes, six_states.endo_states)
    accuracy = endo_state_accuracy(mapping, merged_codes, six_states.endo_states)
    assert accuracy == 1.0  # no code holds two states
    assert state_parsimony(merged_codes, six_states.endo_states) > 2 * state_parsimony(
        split_codes, six_states.endo_states
    )
    assert split.merge is None
    # the lumpability step follows the merge test, and only it; the report says both
    assert merged.lumpability is not None and split.lumpability is None
    book = codebook_record(merged)
    report = DiscoveryReport("line", {}, 2500, 0, None, None, {}, 0, False, codebook=book)
    counts = (merged.merge.codes_after, merged.lumpability.codes_after)
    assert "to {}, and undoing the merges their counted transitions contradict left {}".format(
        *counts
    ) in discovery_markdown(report, n_merged)


def test_codebook_grows_past_its_initial_size() -> None:
    """20 states and a codebook of 8: quantizing to 8 codes costs inverse loss, so the
    codebook doubles until it does not; the codes used pass the initial size."""
    trajectory = noisy_line(20, 2500)
    result = train(trajectory, line_config(8), progress=False)
    codes = result.model.encode(trajectory.observations)
    assert result.codebook_size >= 16
    assert result.model.config.bottleneck.n_codes == result.codebook_size
    assert len(np.unique(codes)) > 8


def test_merged_codes_survive_a_checkpoint(tmp_path, six_states: Trajectory) -> None:
    result = train(six_states, line_config(64, steps=1500), progress=False)
    save_model(result.model, tmp_path / "encoder")
    loaded = load_model(tmp_path / "encoder")
    assert loaded.n_codes == result.codebook_size
    np.testing.assert_array_equal(
        loaded.encode(six_states.observations), result.model.encode(six_states.observations)
    )


def test_alias_reports_the_merged_code_and_its_vector() -> None:
    quantizer = VectorQuantizer(4, 2, decay=0.9, dead_code_threshold=0.0)
    points = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    quantizer.initialise(points)
    quantizer.eval()
    before = quantizer(points).codes
    quantizer.merge(int(before[1]), into=int(before[0]))
    after = quantizer(points)
    assert int(after.codes[1]) == int(before[0])
    torch.testing.assert_close(after.vectors[1], quantizer.codebook[before[0]])
    assert len(quantizer.representatives()) == 3
    # parking a code that others merged into hands them on to the code it parks into
    quantizer.merge_close(tolerance=1.01)
    codes = quantizer(points).codes
    assert len(set(codes.tolist())) == len(quantizer.representatives())


def test_state_without_alias_loads_unmerged() -> None:
    quantizer = VectorQuantizer(4, 2, decay=0.9, dead_code_threshold=0.0)
    state = {k: v for k, v in quantizer.state_dict().items() if k != "alias"}
    quantizer.alias.fill_(0)
    quantizer.load_state_dict(state)
    assert quantizer.alias.tolist() == [0, 1, 2, 3]


def test_warm_up_plateau() -> None:
    plateau = Plateau(patience=2, tolerance=0.01)
    for loss in (1.0, 0.5, 0.495, 0.494):
        plateau.update(loss)
    assert plateau.plateaued
    plateau.update(0.3)
    assert not plateau.plateaued


def test_merge_rule_needs_shared_contexts() -> None:
    """A code seen in the contexts of another, where the head cannot tell them apart,
    merges into it (one way: the merge reports it as the other); without shared
    contexts no rise, however small, is evidence (two distant states of a maze)."""
    alike = MergeTest(overall=0.2, shared=0.1, overlap=0.5)
    unshared = MergeTest(overall=0.0, shared=math.inf, overlap=0.0)
    differs_there = MergeTest(overall=0.1, shared=0.6, overlap=0.5)
    differs_elsewhere = MergeTest(overall=0.6, shared=0.1, overlap=0.5)
    assert choose_merges({(1, 0): alike}, MERGE_TOLERANCE) == [(1, 0)]
    assert choose_merges({(1, 0): unshared, (0, 1): unshared}, MERGE_TOLERANCE) == []
    assert choose_merges({(1, 0): differs_there}, MERGE_TOLERANCE) == []
    assert choose_merges({(1, 0): differs_elsewhere}, MERGE_TOLERANCE) == []
    # each code in one merge a round, the smallest rise first
    two = {(2, 0): alike, (1, 0): MergeTest(0.1, 0.0, 0.5)}
    assert choose_merges(two, MERGE_TOLERANCE) == [(1, 0)]


def test_shared_contexts_are_counted_on_the_triples() -> None:
    """Codes 0 and 1 (one state split in two) follow and precede the same codes; code 3
    (another state) shares none of their contexts at horizon 1."""
    rng = np.random.default_rng(0)
    steps = 4000
    states = np.zeros(steps + 1, np.int64)
    actions = rng.integers(2, size=steps)
    for t in range(steps):  # a ring of 6 states
        states[t + 1] = (states[t] + (1 if actions[t] else -1)) % 6
    codes = np.where((states == 0) & (rng.random(steps + 1) < 0.5), 6, states)
    observations = np.zeros((steps + 1, 1), np.float32)
    part = Trajectory(observations, actions, 2, np.ones(steps, bool), np.arange(steps, 0, -1))
    t, k = all_pairs(part, 1)
    triples = _triples(codes, part, t, k, short_k=1, n=7)

    class Counted:  # the triples' own action frequencies, a head that cannot guess
        def nll(self, now, later, k, counts):
            found = np.searchsorted(triples.keys, triples.key(now, later, k))
            found = np.minimum(found, len(triples.keys) - 1)
            seen = triples.keys[found] == triples.key(now, later, k)
            table = triples.counts[found] + 1.0
            p = np.where(seen[:, None], table / table.sum(1, keepdims=True), 0.5)
            return -(counts * np.log(p)).sum(axis=1)

    scorer = Counted()
    base = scorer.nll(triples.now, triples.later, triples.k, triples.counts)
    rises = _rises(scorer, triples, base, 6, np.array([0, 3]))
    same, other = rises
    assert same.overlap > 0.9 and other.overlap == 0.0
    assert abs(same.shared) < 0.05 and other.shared == math.inf
    assert other.overall > 0.9  # a head that cannot guess: all the information is lost


def test_merges_that_cost_too_much_together_are_undone(
    six_states: Trajectory, unmerged: TrainResult, monkeypatch
) -> None:
    """The bound on all rounds together: where even a round's surest merge passes it,
    nothing of the round is kept (the codes and the quantizer's aliases as before it),
    merging stops and the report says the bound stopped it."""
    training, held_out = six_states.split(0.2, 1)
    model = copy.deepcopy(unmerged.model)
    merged = merge_indistinguishable(model, held_out, 4, 2, training=training)
    assert merged.rounds > 0 and merged.codes_after < merged.codes_before  # merges pass
    assert not merged.bound_reached
    model = copy.deepcopy(unmerged.model)
    codes = model.encode(six_states.observations)
    monkeypatch.setattr(parsimony, "CUMULATIVE_TOLERANCE", -1.0)  # any round costs too much
    undone = merge_indistinguishable(model, held_out, 4, 2, training=training)
    assert undone.rounds == 0 and undone.codes_after == undone.codes_before
    assert undone.bound_reached
    np.testing.assert_array_equal(model.encode(six_states.observations), codes)
    alias = model.quantizer.alias
    assert torch.equal(alias, torch.arange(len(alias)))


def test_a_round_past_the_bound_keeps_its_surest_merges(
    six_states: Trajectory, unmerged: TrainResult, monkeypatch
) -> None:
    """A round's merges come smallest rise first; where the later ones pass the bound
    (every code of the line's end reported as a code of its other end), the round keeps
    the first (two codes of one state) and drops the rest."""
    training, held_out = six_states.split(0.2, 1)
    model = copy.deepcopy(unmerged.model)
    codes = model.encode(held_out.observations)
    of_state = [np.unique(codes[held_out.endo_states == s]) for s in (0, 5)]
    sure = (int(of_state[0][0]), int(of_state[0][1]))
    wrong = [(int(code), sure[1]) for code in of_state[1]]
    rounds = iter([[sure, *wrong]])
    monkeypatch.setattr(parsimony, "_merge_round", lambda *args: next(rounds, []))
    report = merge_indistinguishable(model, held_out, 4, 2, training=training)
    assert report.bound_reached and report.rounds == 1
    after = model.encode(held_out.observations)
    assert not (after == sure[0]).any()  # the sure merge is kept
    assert np.isin(of_state[1], after).any()  # the line's other end keeps codes of its own
