"""The encoder's input weights: how much each element's change depends on the action."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from acstate_wrapper.checkpoint import load_model, save_model
from acstate_wrapper.data import Trajectory
from acstate_wrapper.jobs.discover import inputs_record
from acstate_wrapper.jobs.reports import inputs_lines
from acstate_wrapper.metrics import code_to_endo, endo_state_accuracy
from acstate_wrapper.training.action_dependence import (
    MIN_INPUT_WEIGHT,
    ActionDependence,
    action_dependence,
)
from acstate_wrapper.training.trainer import TrainConfig, Trainer, train

STEPS = 3000


def agent_and_noise(seed: int = 0) -> Trajectory:
    """Four elements: an agent on a ring of 8 cells that actions 0/1 move left/right
    (action 2 stays), a large exogenous random walk, i.i.d. noise and a constant."""
    rng = np.random.default_rng(seed)
    actions = rng.integers(3, size=STEPS)
    agent = np.concatenate([[0], np.cumsum(np.choose(actions, [-1, 1, 0]))]) % 8
    x = np.zeros((STEPS + 1, 4), np.float32)
    x[:, 0] = agent
    x[:, 1] = 5 * np.cumsum(rng.standard_normal(STEPS + 1)) / np.sqrt(STEPS)
    x[:, 2] = 8 * rng.random(STEPS + 1)
    x[:, 3] = 3.0
    return Trajectory(x, actions, 3, np.ones(STEPS, bool), np.arange(STEPS, 0, -1))


def rows_of(trajectory: Trajectory):
    return lambda t: torch.from_numpy(trajectory.observations[t])


def test_the_agent_outweighs_exogenous_noise_and_constants() -> None:
    part = agent_and_noise()
    dependence = action_dependence(part, rows_of(part), max_k=4)
    weights = dependence.weights()
    assert weights[0] == 1.0
    assert torch.all(weights[1:3] < 0.1)  # read at sqrt(F / F_max), F near 1
    assert weights[3] == pytest.approx(MIN_INPUT_WEIGHT)  # a constant: F = 0, the floor
    assert dependence.statistic[0] > 10 * dependence.critical
    assert dependence.dependent_share == 0.25


def test_momentum_counts_at_the_horizon_where_the_action_shows() -> None:
    """A position that the action moves only one step later (through a velocity) is
    independent of it at ``k = 1`` and dependent at ``k = 2``."""
    rng = np.random.default_rng(1)
    actions = rng.integers(2, size=STEPS)
    velocity = 2.0 * actions - 1.0
    position = np.concatenate([[0.0, 0.0], np.cumsum(velocity[:-1])])
    x = np.stack([position, rng.random(STEPS + 1)], 1).astype(np.float32)
    part = Trajectory(x, actions, 2, np.ones(STEPS, bool), np.arange(STEPS, 0, -1))
    one_step = action_dependence(part, rows_of(part), max_k=1)
    two_steps = action_dependence(part, rows_of(part), max_k=2)
    assert one_step.statistic[0] < one_step.critical
    assert two_steps.statistic[0] > two_steps.critical
    weights = two_steps.weights()
    assert weights[0] == 1.0 and weights[1] < 0.1


def test_without_any_action_dependence_every_weight_is_one() -> None:
    part = agent_and_noise()
    noise_only = dataclasses.replace(part, observations=part.observations[:, 1:3].copy())
    dependence = action_dependence(noise_only, rows_of(noise_only), max_k=4)
    assert dependence.dependent_share == 0.0
    assert torch.all(dependence.weights() == 1.0)
    nothing = ActionDependence(torch.zeros(3, dtype=torch.float64), float("inf"))
    assert torch.all(nothing.weights() == 1.0)


@pytest.mark.filterwarnings("ignore::acstate_wrapper.training.evaluation.DiscoveryWarning")
@pytest.mark.parametrize("cache", [True, False])
def test_training_weighs_the_inputs_and_checkpoints_keep_the_weights(
    tmp_path, monkeypatch, cache: bool
) -> None:
    """The trainer scales the standardised inputs by the weights (with the prepared-input
    cache and without it alike), ``weigh_inputs="never"`` leaves them, the report says
    what was weighed, and a checkpoint reloads the weighted encoder with the same codes."""
    if not cache:
        monkeypatch.setattr("acstate_wrapper.training.pairs.PREPARED_CACHE_BYTES", 0)
    part = agent_and_noise()
    config = TrainConfig(
        steps=60, batch_size=32, max_k=4, eval_every=20, num_threads=1, weigh_inputs="always"
    )
    weighed = Trainer(part, config)
    plain = Trainer(part, dataclasses.replace(config, weigh_inputs="never"))
    assert weighed.action_dependence is not None and plain.action_dependence is None
    ratio = weighed.model.encoder.inv_std / plain.model.encoder.inv_std
    assert torch.allclose(ratio, weighed.action_dependence.weights())
    assert ratio[0] == pytest.approx(1.0) and ratio[1] < 0.2
    result = train(part, config, progress=False)
    record = inputs_record(result)
    assert record["action_dependent_share"] == 0.25
    assert inputs_lines(record)[0].startswith("25.0% of the encoder's input elements")
    assert inputs_record(train(part, plain.config, progress=False)) == {}
    save_model(result.model, tmp_path / "model")
    reloaded = load_model(tmp_path / "model")
    assert torch.equal(reloaded.encoder.inv_std, result.model.encoder.inv_std)
    assert np.array_equal(
        reloaded.encode(part.observations), result.model.encode(part.observations)
    )


def scalar_line_beside_random_walks(steps: int, seed: int = 0) -> Trajectory:
    """A 10-cell line (actions left, right, stay) read as one number beside four
    exogenous AR(1) walks of about unit scale: a vector Ex-BMDP."""
    rng = np.random.default_rng(seed)
    actions = rng.integers(3, size=steps)
    states = np.zeros(steps + 1, np.int64)
    states[0] = 5
    exo = np.zeros((steps + 1, 4))
    exo[0] = rng.standard_normal(4)
    for t in range(steps):
        states[t + 1] = np.clip(states[t] + actions[t] - 1, 0, 9)
        exo[t + 1] = 0.95 * exo[t] + 0.3 * rng.standard_normal(4)
    x = np.concatenate([states[:, None] / 10.0, exo], axis=1).astype(np.float32)
    return Trajectory(x, actions, 3, np.ones(steps, bool), np.arange(steps, 0, -1), states)


def test_the_default_weighs_a_vectors_inputs_before_the_first_step() -> None:
    """``weigh_inputs="auto"``: a vector's elements are features of their own, so it is
    weighed from the start (an image waits for a narrow restart); on a line read as
    one number beside exogenous walks that decides whether the codes follow the line."""
    config = TrainConfig(steps=60, batch_size=32, max_k=4, eval_every=20, num_threads=1)
    assert Trainer(agent_and_noise(), config).action_dependence is not None
    image = np.random.default_rng(0).random((401, 16, 16, 3), dtype=np.float32)
    steps = np.arange(400, 0, -1)
    frames = Trajectory(image, steps % 2, 2, steps > 0, steps)
    assert Trainer(frames, config).action_dependence is None
    line = scalar_line_beside_random_walks(4000)
    train_part, held_out = line.split(0.25, 1)
    found = {}
    for weigh in ("auto", "restart"):
        config = TrainConfig(steps=1500, num_threads=1, weigh_inputs=weigh)
        codes = train(train_part, config, progress=False).model.encode(held_out.observations)
        mapping = code_to_endo(codes, held_out.endo_states)
        found[weigh] = endo_state_accuracy(mapping, codes, held_out.endo_states), len(set(codes))
    # measured: 100% on 19 codes for 10 cells; unweighted 99.1% on 18 (seeds 1 and 2:
    # 100% on 14 and 16 codes, unweighted 99.7% and 98.7% on 20 and 58)
    assert found["auto"][0] >= 0.99, found
    assert found["restart"][0] < found["auto"][0], found


def test_weigh_inputs_names_its_choices() -> None:
    with pytest.raises(ValueError, match="weigh_inputs"):
        TrainConfig(weigh_inputs="sometimes")
