"""Baseline objectives, the paper's tables (`acstate bench`) and the one-step counterexample."""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

import exo_envs  # noqa: F401
from acstate_wrapper.checkpoint import load_model, save_model
from acstate_wrapper.cli import main
from acstate_wrapper.data import Trajectory, collect_random
from acstate_wrapper.jobs.tables import TABLES, run_tables
from acstate_wrapper.metrics import (
    code_mean_observations,
    reconstruction_error,
    tabular_inverse_loss,
)
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.nn.model import ACStateModel
from acstate_wrapper.training.objectives import OBJECTIVES, PairBatch, augment, get_objective
from acstate_wrapper.training.trainer import TrainConfig, for_objective, model_config_for, train
from exo_envs.arm.env import MIDDLE_ROW, NUM_CELLS, transition_table

FEW_STEPS = TrainConfig(steps=200, max_k=4, batch_size=64, eval_every=50)


@pytest.fixture(scope="module")
def maze():
    """NineMaze, one exogenous maze, grid observations: the tile-token encoder's case."""
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
    return env, collect_random(env, 1200, seed=0, progress=False)


def _fixed_batch(trajectory: Trajectory, one_step: bool) -> PairBatch:
    rng = np.random.default_rng(5)
    t = rng.integers(len(trajectory) - 4, size=256)
    k = np.ones(256, np.int64) if one_step else rng.integers(1, 5, size=256)
    obs = trajectory.observations
    return PairBatch(
        torch.from_numpy(obs[t]),
        torch.from_numpy(obs[t + k]),
        torch.from_numpy(trajectory.actions[t]),
        torch.from_numpy(k),
    )


@torch.no_grad()
def _loss(model, name: str, batch: PairBatch) -> float:
    torch.manual_seed(0)  # the same augmentations for simclr before and after
    spec = get_objective(name)
    return float(spec(model.eval(), batch)[spec.main_loss])


def _untrained(trajectory, config, space=None) -> ACStateModel:
    """The model ``train`` starts from (TrainConfig refuses steps=0)."""
    config = for_objective(config)
    torch.manual_seed(config.seed)
    return ACStateModel(model_config_for(trajectory, config, space))


@pytest.mark.parametrize("name", sorted(OBJECTIVES))
def test_each_objective_trains_and_its_loss_falls(maze, name):
    env, trajectory = maze
    config = dataclasses.replace(FEW_STEPS, objective=name)
    batch = _fixed_batch(trajectory, one_step=get_objective(name).max_k == 1)
    untrained = _untrained(trajectory, config, env.observation_space)
    trained = train(trajectory, config, env.observation_space, progress=False)
    assert trained.model.config.head == get_objective(name).head
    before, after = _loss(untrained, name, batch), _loss(trained.model, name, batch)
    assert np.isfinite(after) and after < before, (before, after)


def test_a_baseline_checkpoint_round_trips_with_its_head(tmp_path, maze):
    _, trajectory = maze
    config = dataclasses.replace(FEW_STEPS, objective="forward", steps=60)
    result = train(trajectory, config, progress=False)
    save_model(result.model, tmp_path / "enc")
    loaded = load_model(tmp_path / "enc")
    assert loaded.config.head == "forward"
    for name, tensor in result.model.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[name], tensor)


def test_one_step_objectives_refuse_longer_horizons(maze):
    _, trajectory = maze
    model = _untrained(trajectory, FEW_STEPS)
    with pytest.raises(ValueError, match="max_k=1"):
        get_objective("one_step_inverse")(model, _fixed_batch(trajectory, one_step=False))
    with pytest.raises(ValueError, match="head='decoder'"):
        get_objective("autoencoder")(model, _fixed_batch(trajectory, one_step=False))


def test_unknown_objective_and_table_names_list_the_valid_ones(capsys):
    with pytest.raises(ValueError, match="one_step_inverse"):
        get_objective("pixel_forward")
    with pytest.raises(SystemExit):
        main(["discover", "--objective", "nope", "--samples", "50", "--quiet"])
    assert "'acstate', 'autoencoder'" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="'arm', 'codes', 'housenav', 'mazes', 'samples', 'all'"):
        main(["bench", "nope", "--quick", "--quiet"])


def test_simclr_augmentation_shifts_and_jitters_within_bounds():
    obs = torch.randint(0, 256, (8, 16, 16, 3), dtype=torch.uint8)
    view = augment(obs, 0.0, 255.0)
    assert view.shape == obs.shape and view.dtype == torch.float32
    assert float(view.min()) >= 0.0 and float(view.max()) <= 255.0
    assert not torch.equal(view, obs.float())
    with pytest.raises(ValueError, match="contrastive"):
        augment(torch.zeros(4, 6), 0.0, 1.0)


def test_code_mean_reconstruction_is_exact_for_a_perfect_code():
    images = np.repeat(np.arange(3, dtype=np.uint8)[:, None, None] * 100, 4, axis=1)
    codes = np.array([2, 0, 1])
    means = code_mean_observations(codes, images, n_codes=4)
    assert reconstruction_error(means, codes, images) == 0.0
    merged = np.zeros(3, np.int64)  # one code for everything: the error is the spread
    assert reconstruction_error(
        code_mean_observations(merged, images, 1), merged, images
    ) == pytest.approx(np.std(images.astype(float)))


def test_bench_arm_quick_fills_every_column(tmp_path):
    (result,) = run_tables("arm", quick=True, out=tmp_path, progress=False)
    methods = [row["method"] for row in result.rows]
    assert methods == [
        get_objective(name).label
        for name in (
            "contrastive",
            "simclr",
            "autoencoder",
            "forward",
            "one_step_inverse",
            "acstate",
        )
    ]
    for row in result.rows:
        for key, _, _ in result.columns:
            assert np.isfinite(row[key]), (row, key)
    table = (tmp_path / "bench_arm.md").read_text()
    assert "| AC-State |" in table and "99.83" in table and "nan" not in table
    assert json.loads((tmp_path / "bench_arm.json").read_text())["name"] == "arm"
    for figure in result.figures:
        assert (tmp_path / figure).stat().st_size > 10_000
    assert set(TABLES) >= {"arm"}


def _arm_walk(steps: int = 3000) -> Trajectory:
    """The arm's cells under random actions, seen as one-hot vectors (no distractors)."""
    table = transition_table()
    rng = np.random.default_rng(0)
    actions = rng.integers(table.shape[1], size=steps)
    cells = np.zeros(steps + 1, np.int64)
    cells[0] = 4
    for t in range(steps):
        cells[t + 1] = table[cells[t], actions[t]]
    observations = np.eye(NUM_CELLS, dtype=np.float32)[cells]
    return Trajectory.from_arrays(observations, actions, table.shape[1], endo_states=cells)


def test_one_step_inverse_merges_the_arm_middle_row_and_ac_state_does_not():
    """The paper's counterexample, learned. Given fewer codes than cells, the one-step
    inverse model merges exactly the middle row (3, 4, 5), which costs it nothing at
    k=1 (its Bayes-optimal loss equals the true state's) but loses multi-step
    information; AC-State with enough codes keeps all nine cells apart."""
    trajectory = _arm_walk()
    cells = np.eye(NUM_CELLS, dtype=np.float32)
    table = transition_table()
    one_step = train(
        trajectory,
        TrainConfig(
            objective="one_step_inverse",
            steps=600,
            batch_size=128,
            # the counterexample's setting: a fixed codebook smaller than the state
            # count, the codebook at 40% of the steps (not grown, no plateau rule)
            grow_codebook=False,
            quantize_after=0.4,
            warmup_limit=0.4,
            bottleneck=BottleneckConfig(n_codes=NUM_CELLS - 2),
        ),
        progress=False,
    ).model.encode(cells)
    assert len(set(one_step[list(MIDDLE_ROW)])) == 1
    assert len(set(one_step)) == NUM_CELLS - 2
    truth = np.arange(NUM_CELLS)
    assert tabular_inverse_loss(table, one_step, 1) == pytest.approx(
        tabular_inverse_loss(table, truth, 1), abs=1e-9
    )
    assert tabular_inverse_loss(table, one_step, 2) > tabular_inverse_loss(table, truth, 2) + 0.01
    acstate = train(
        trajectory,
        TrainConfig(steps=600, max_k=4, batch_size=128, bottleneck=BottleneckConfig(n_codes=16)),
        progress=False,
    ).model.encode(cells)
    assert len(set(acstate)) == NUM_CELLS
