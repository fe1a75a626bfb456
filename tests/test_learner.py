"""Trajectories, training, checkpoints: the AC-State learner end to end on real envs."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

import exo_envs  # noqa: F401
from acstate_wrapper.checkpoint import (
    CheckpointError,
    load_model,
    model_digest,
    parameter_bound,
    save_model,
)
from acstate_wrapper.data import Trajectory, collect_random, sample_pairs, segment_horizon
from acstate_wrapper.jobs.discover import discover, score
from acstate_wrapper.jobs.reports import encoder_lines, warm_up_lines
from acstate_wrapper.markov_check import RarelySeenPairs, TwoStepExcess
from acstate_wrapper.metrics import evaluate_codes
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.nn.encoders import (
    MIN_TOKEN_WEIGHT,
    CNNEncoder,
    EncoderConfig,
    default_encoder_kind,
    whole_frame_kind,
)
from acstate_wrapper.nn.model import ACStateModel, ModelConfig
from acstate_wrapper.training import pairs, trainer
from acstate_wrapper.training.evaluation import DiscoveryWarning, TrainDiagnosis
from acstate_wrapper.training.trainer import MemorisationWarning, TrainConfig, train

SMALL = TrainConfig(steps=1500, max_k=8, eval_every=100, batch_size=128)


@pytest.fixture(scope="module")
def maze_data():
    """NineMaze with one exogenous maze, grid observations: train and held-out runs."""
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
    train_traj = collect_random(env, 2500, seed=0, progress=False)
    test_traj = collect_random(env, 1500, seed=99, progress=False)
    return env, train_traj, test_traj


@pytest.fixture(scope="module")
def trained(maze_data):
    env, train_traj, _ = maze_data
    return train(train_traj, SMALL, env.observation_space, progress=False)


def test_small_maze_recovered_on_held_out_data(maze_data, trained):
    env, train_traj, test_traj = maze_data
    metrics, _, _, _ = score(trained.model, train_traj, test_traj, env)
    assert metrics.accuracy >= 0.99, metrics
    # the action moves elements of the agent's tile only, so the tile encoder stays
    assert trained.tile_check is not None and trained.tile_check.dependent[1:] == (0,)
    assert trained.tile_check.dependent[0] > 0 and trained.model.tokenised
    assert metrics.dynamics_error <= 1.0, metrics
    assert metrics.parsimony >= 0.9, metrics
    assert trained.model.encoder.selected_token() == 0  # the controlled maze's tile
    assert not trained.memorised
    assert trained.diagnosis.problems == [], trained.diagnosis  # no cry of wolf
    assert trained.diagnosis.block_agreement > 0.95


def test_save_load_round_trip_gives_identical_codes(tmp_path, maze_data, trained):
    _, _, test_traj = maze_data
    save_model(trained.model, tmp_path / "enc")
    loaded = load_model(tmp_path / "enc")
    np.testing.assert_array_equal(
        loaded.encode(test_traj.observations), trained.model.encode(test_traj.observations)
    )


def test_same_seed_gives_the_same_codes(maze_data):
    env, train_traj, test_traj = maze_data
    config = dataclasses.replace(SMALL, steps=300)
    codes = [
        train(train_traj, config, env.observation_space, progress=False).model.encode(
            test_traj.observations
        )
        for _ in range(2)
    ]
    np.testing.assert_array_equal(codes[0], codes[1])


def test_cached_encoder_inputs_train_exactly_as_uncached(maze_data, monkeypatch):
    """Preparing a trajectory's encoder inputs once changes speed, not results."""
    env, train_traj, test_traj = maze_data
    config = dataclasses.replace(SMALL, steps=300)
    cached = train(train_traj, config, env.observation_space, progress=False)
    monkeypatch.setattr(pairs, "PREPARED_CACHE_BYTES", 0)
    uncached = train(train_traj, config, env.observation_space, progress=False)
    np.testing.assert_array_equal(
        cached.model.encode(test_traj.observations), uncached.model.encode(test_traj.observations)
    )
    assert cached.history == uncached.history


def test_cached_cnn_inputs_train_exactly_as_uncached(monkeypatch):
    """The same for the CNN, whose prepared images are channels first: a view of
    channels-last frames unless copied, and convolutions over the two memory layouts
    round differently (1e-8 in the output, 1e-5 in the gradients, then other codes)."""
    env = gym.make("ExoEnvs/FrozenLakeOverlay-v0", size=32)
    trajectory = collect_random(env, 700, seed=0, progress=False)
    train_traj, test_traj = trajectory.slice(0, 600), trajectory.slice(600, 700)
    config = TrainConfig(steps=40, max_k=4, eval_every=20, batch_size=32)
    cached = train(train_traj, config, env.observation_space, progress=False)
    assert isinstance(cached.model.encoder, CNNEncoder)
    monkeypatch.setattr(pairs, "PREPARED_CACHE_BYTES", 0)
    uncached = train(train_traj, config, env.observation_space, progress=False)
    assert cached.history == uncached.history
    np.testing.assert_array_equal(
        cached.model.encode(test_traj.observations), uncached.model.encode(test_traj.observations)
    )


def test_a_frozen_encoders_output_is_kept_where_its_inputs_did_not_fit(maze_data, monkeypatch):
    """Once quantizing, the frozen encoder's output is computed once and kept even where
    the prepared inputs were over their budget (then it is prepared a chunk at a time):
    the same codes and history as running the encoder, at a learning rate of 0, at every
    step."""
    env, train_traj, test_traj = maze_data
    config = dataclasses.replace(SMALL, steps=300)
    monkeypatch.setattr(pairs, "prepared_inputs", lambda model, observations: None)  # over budget
    runs = {}
    for name in ("kept", "every step"):
        built = trainer.Trainer(train_traj, config, env.observation_space)
        runs[name] = (built, built.run(progress=False))
        monkeypatch.setattr(pairs.PairSource, "freeze", lambda self, model, chunk=1024: None)
    (kept, first), (_, second) = runs["kept"], runs["every step"]
    assert kept.train_pairs.features and kept.val_pairs.features
    np.testing.assert_array_equal(
        first.model.encode(test_traj.observations), second.model.encode(test_traj.observations)
    )
    assert first.history == second.history


def test_the_multi_tensor_adam_trains_exactly_as_the_per_tensor_loop(maze_data, monkeypatch):
    """The trainer's ``foreach`` Adam changes speed, not results: every parameter to the
    bit, the history and the codes."""
    env, train_traj, test_traj = maze_data
    config = dataclasses.replace(SMALL, steps=300)
    multi = train(train_traj, config, env.observation_space, progress=False)
    real_adam = torch.optim.Adam
    monkeypatch.setattr(
        torch.optim,
        "Adam",
        lambda params, **kwargs: real_adam(params, **{**kwargs, "foreach": False}),
    )
    loop = train(train_traj, config, env.observation_space, progress=False)
    monkeypatch.undo()
    assert trainer._optimiser(multi.model, 1e-3).defaults["foreach"] is True
    expected = loop.model.state_dict()
    for name, value in multi.model.state_dict().items():
        assert torch.equal(value, expected[name]), name
    assert multi.history == loop.history
    np.testing.assert_array_equal(
        multi.model.encode(test_traj.observations), loop.model.encode(test_traj.observations)
    )


def test_negligible_gate_weights_are_exact_zeros(trained):
    """A settled gate gives the other tiles exactly 0 (tiny weights make denormal,
    20x slower gradients on CPU), and the weights still sum to 1."""
    encoder = trained.model.encoder
    weights = encoder.token_weights()
    assert weights[encoder.selected_token()] > 0.99
    others = weights[torch.arange(len(weights)) != encoder.selected_token()]
    assert bool(((others == 0) | (others >= MIN_TOKEN_WEIGHT)).all())
    assert float(weights.sum()) == pytest.approx(1.0, abs=1e-5)


def test_memorisation_guard_fires_on_a_flat_encoder():
    """A flat MLP on eight exogenous mazes and little data memorises: the guard says so."""
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid")
    traj = collect_random(env, 600, seed=0, progress=False)
    config = TrainConfig(
        steps=600,
        max_k=4,
        eval_every=50,
        quantize_after=0.95,
        patience=100,
        encoder=EncoderConfig(kind="mlp", hidden=512),
    )
    with pytest.warns(MemorisationWarning, match="memorising the trajectory"):
        result = train(traj, config, env.observation_space, progress=False)
    assert result.memorised


def test_sample_pairs_never_cross_the_end_or_a_reset():
    starts = np.zeros(21, dtype=bool)
    starts[10] = True  # observation 10 begins a new episode
    horizon = segment_horizon(starts)
    assert horizon[9] == 0 and horizon[8] == 1 and horizon[10] == 10 and horizon[19] == 1
    traj = Trajectory.from_arrays(
        np.zeros((21, 2)), np.zeros(20, dtype=np.int64), 2, episode_starts=starts
    )
    t, k = sample_pairs(traj, 5000, max_k=50, rng=np.random.default_rng(0))
    assert (k >= 1).all() and ((t + k) <= 20).all()
    assert not np.any((t < 10) & (t + k >= 10))
    assert set(np.unique(k[t == 0])) == set(range(1, 10))  # k ~ U(1, K_t)


def test_split_into_blocks_keeps_every_pair_inside_its_part():
    traj = Trajectory.from_arrays(np.zeros((101, 2)), np.zeros(100, dtype=np.int64), 2)
    train_part, val_part = traj.split(0.2, blocks=4)  # chunks of 25: steps 20-24 validate
    val_steps = [t for b in range(4) for t in range(25 * b + 20, 25 * b + 25)]
    assert np.flatnonzero(val_part.random_mask).tolist() == val_steps
    train_steps = sorted(set(range(100)) - set(val_steps))
    assert np.flatnonzero(train_part.random_mask).tolist() == train_steps
    for part, last_step_of_block in ((train_part, 20), (val_part, 25)):
        t, k = sample_pairs(part, 5000, max_k=50, rng=np.random.default_rng(0))
        assert (k >= 1).all()
        assert ((t + k) <= 25 * (t // 25) + last_step_of_block).all()
    assert np.shares_memory(train_part.observations, traj.observations)  # no copy


def test_collect_marks_resets_and_keeps_ground_truth():
    env = gym.make("ExoEnvs/NineMazeGoal-v0", obs_type="grid", max_episode_steps=7)
    traj = collect_random(env, 30, seed=1, progress=False)
    assert traj.endo_states.shape == (31,) and traj.exo_states.shape == (31, 8)
    assert (traj.horizon[6::7] == 0).all()  # the step that ends each episode
    assert traj.random_mask.all() and traj.observations.dtype == np.uint8


def test_trajectory_save_load_and_corrupt_file(tmp_path, maze_data):
    _, train_traj, _ = maze_data
    path = tmp_path / "traj.npz"
    train_traj.save(path)
    again = Trajectory.load(path)
    np.testing.assert_array_equal(again.observations, train_traj.observations)
    np.testing.assert_array_equal(again.horizon, train_traj.horizon)
    assert again.n_actions == train_traj.n_actions
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="not a trajectory file"):
        Trajectory.load(bad)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"observations": np.zeros((5, 2)), "actions": np.zeros(5, np.int64)},
            "needs 6 observations",
        ),
        ({"observations": np.zeros((6, 2)), "actions": np.zeros(5)}, "discrete action space"),
        (
            {
                "observations": np.zeros((6, 2)),
                "actions": np.array([0, 1, 2, 3, 9]),
                "n_actions": 4,
            },
            r"actions must lie in \[0, 4\)",
        ),
    ],
)
def test_bad_trajectories_are_rejected(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        Trajectory.from_arrays(**kwargs)


def test_training_input_errors():
    obs = np.zeros((11, 3), dtype=np.float32)
    short = Trajectory.from_arrays(obs, np.zeros(10, np.int64), 2)
    with pytest.raises(ValueError, match="fewer than max_k"):
        train(short, TrainConfig(max_k=16), progress=False)
    no_random = Trajectory.from_arrays(
        np.zeros((101, 3), np.float32), np.zeros(100, np.int64), 2, random_mask=np.zeros(100, bool)
    )
    with pytest.raises(ValueError, match="no uniformly random action"):
        train(no_random, TrainConfig(max_k=4), progress=False)
    nan_obs = np.zeros((101, 3), np.float32)
    nan_obs[5, 1] = np.nan
    with pytest.raises(ValueError, match="NaN or inf"):
        train(Trajectory.from_arrays(nan_obs, np.zeros(100, np.int64), 2), progress=False)


def test_checkpoint_errors(tmp_path, trained):
    with pytest.raises(CheckpointError, match=r"no config\.json"):
        load_model(tmp_path / "missing")
    save_model(trained.model, tmp_path / "enc")
    config_path = tmp_path / "enc" / "config.json"
    meta = json.loads(config_path.read_text())
    config_path.write_text(json.dumps({**meta, "format": 99}))
    with pytest.raises(CheckpointError, match="format 99"):
        load_model(tmp_path / "enc")
    meta["model"]["bottleneck"]["latent_dim"] = 3  # weights no longer fit
    config_path.write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="changed after saving"):
        load_model(tmp_path / "enc")
    config_path.write_text(json.dumps({**meta, "model_sha256": model_digest(meta["model"])}))
    with pytest.raises(CheckpointError, match="differs from the one saved inside"):
        load_model(tmp_path / "enc")
    legacy = {k: v for k, v in meta.items() if not k.endswith("sha256")}
    config_path.write_text(json.dumps({**legacy, "format": 2}))  # no digests to check
    with (
        pytest.warns(UserWarning, match="without digests"),
        pytest.raises(CheckpointError, match="do not fit"),
    ):
        load_model(tmp_path / "enc")
    config_path.write_text(json.dumps(meta)[:-5])
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_model(tmp_path / "enc")
    (tmp_path / "enc" / "weights.safetensors").write_bytes(b"garbage")
    meta["model"]["bottleneck"]["latent_dim"] = trained.model.config.bottleneck.latent_dim
    config_path.write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=r"not the file config\.json was saved with"):
        load_model(tmp_path / "enc")
    weights_sha = hashlib.sha256(b"garbage").hexdigest()
    config_path.write_text(json.dumps({**meta, "weights_sha256": weights_sha}))
    with pytest.raises(CheckpointError, match="corrupt"):
        load_model(tmp_path / "enc")


def test_encode_rejects_wrong_shapes(trained):
    with pytest.raises(ValueError, match="observations must have shape"):
        trained.model.encode(np.zeros((2, 5, 5), dtype=np.uint8))


def test_default_encoder_kinds():
    assert default_encoder_kind((6, 54)) == "tiles"
    assert default_encoder_kind((80, 720, 3)) == "tiles"
    assert default_encoder_kind((64, 64, 3)) == "cnn"
    assert default_encoder_kind((17,)) == "mlp"
    assert default_encoder_kind((8, 8)) == "mlp"  # a small grid: read whole
    assert default_encoder_kind((48, 48)) == "cnn"  # a grey frame
    assert default_encoder_kind((4, 84, 84)) == "cnn"  # a stack of grey frames, not 21 tiles
    assert default_encoder_kind((3, 80, 720)) == "cnn"
    assert default_encoder_kind((8, 20, 3)) == "mlp"  # too small for the convolutions
    assert whole_frame_kind((8, 96, 3)) == "mlp" and whole_frame_kind((16, 48, 3)) == "cnn"
    assert BottleneckConfig(quantizer="fsq", fsq_levels=(4, 3)).num_codes == 12


def corridor_trajectory(cells: int, steps: int = 3000, seed: int = 0) -> Trajectory:
    """An agent stepping left (action 0) or right (1) along ``cells`` of the top row of an
    ``8 x 16`` grid, two square tiles wide."""
    actions = np.random.default_rng(seed).integers(2, size=steps)
    position = np.zeros(steps + 1, np.int64)
    for t, action in enumerate(actions):
        position[t + 1] = np.clip(position[t] + 2 * action - 1, 0, cells - 1)
    grid = np.zeros((steps + 1, 8, 16), np.float32)
    grid[np.arange(steps + 1), 0, position] = 1.0
    horizon = np.arange(steps, 0, -1)
    return Trajectory(grid, actions, 2, np.ones(steps, bool), horizon, endo_states=position)


def test_a_row_of_tiles_whose_agent_crosses_them_is_read_whole(tmp_path):
    """The shape (8, 16) could be two tiles; where the agent walks across both, the action
    moves elements in each, so the trainer reads the grid whole (the MLP), saves that
    choice in the checkpoint, and its codes keep every cell apart on held-out steps;
    where the agent keeps to one tile, the tile encoder stays."""
    config = dataclasses.replace(SMALL, num_threads=1)
    crossing = corridor_trajectory(16)
    result = train(crossing, config, progress=False)
    check = result.tile_check
    assert check is not None and not check.keeps_tiles and min(check.dependent) > 0
    assert not result.model.tokenised and result.model.config.encoder.kind == "mlp"
    save_model(result.model, tmp_path / "crossing")
    assert load_model(tmp_path / "crossing").config.encoder.kind == "mlp"
    held_out = corridor_trajectory(16, 1500, seed=1)
    train_codes = result.model.encode(crossing.observations)
    test_codes = result.model.encode(held_out.observations)
    metrics = evaluate_codes(
        train_codes, crossing.endo_states, test_codes, held_out.endo_states, held_out.actions
    )
    assert metrics.accuracy >= 0.99, metrics
    one_tile = trainer.Trainer(corridor_trajectory(8), config)
    assert one_tile.tile_check is not None and one_tile.tile_check.keeps_tiles
    assert one_tile.tile_check.dependent[1] == 0 and one_tile.model.tokenised
    record = {"kind": "mlp", "action_dependent_per_tile": list(check.dependent)}
    assert "reads the frame whole (`mlp`)" in encoder_lines(record)[0]
    assert encoder_lines({"kind": "cnn"}) == []


def test_the_cnn_reads_channels_first_and_grey_images_as_it_reads_rgb_frames():
    """A (C, H, W) stack and a grey (H, W) frame reach the convolutions as the same
    [B, C, H, W] input as their (H, W, C) form, so the same weights give the same
    features (read as (H, W, C), a (4, 84, 84) stack would be 21 tiles of 4x4 pixels);
    the checkpoint's allocation bound covers each layout."""
    config = EncoderConfig()
    frames = torch.randint(0, 256, (5, 48, 48, 4), dtype=torch.uint8)
    last = CNNEncoder((48, 48, 4), 0.0, 255.0, config)
    first = CNNEncoder((4, 48, 48), 0.0, 255.0, config)
    first.load_state_dict(last.state_dict())
    # the same up to float rounding: a permuted (channels-last) batch takes other kernels
    torch.testing.assert_close(last(frames), first(frames.permute(0, 3, 1, 2).contiguous()))
    grey = CNNEncoder((48, 48), 0.0, 255.0, config)
    one = CNNEncoder((48, 48, 1), 0.0, 255.0, config)
    grey.load_state_dict(one.state_dict())
    torch.testing.assert_close(one(frames[..., :1]), grey(frames[..., 0]))
    # a flat panorama keeps its height (pooled by its longer side, 32x384 would be 2x32)
    for shape in ((4, 84, 84), (48, 48), (96, 96, 3), (32, 384, 3)):
        model_config = ModelConfig(
            obs_shape=shape,
            obs_dtype="uint8",
            obs_low=0.0,
            obs_high=255.0,
            n_actions=3,
            max_k=4,
            encoder=EncoderConfig(kind="cnn"),
        )
        model = ACStateModel(model_config).eval()
        assert isinstance(model.encoder, CNNEncoder)
        assert sum(p.numel() for p in model.parameters()) <= parameter_bound(model_config)
        assert model.encode(np.zeros((2, *shape), np.uint8)).shape == (2,)


def test_discovery_without_ground_truth_trains_saves_and_reports(tmp_path):
    """An env without info['endo_state'] (a stock CartPole-like case): nothing to score,
    but the encoder, metrics.json and report are still written."""

    class NoTruth(gym.Wrapper):
        def reset(self, **kwargs):
            obs, _ = self.env.reset(**kwargs)
            return obs, {}

        def step(self, action):
            obs, reward, terminated, truncated, _ = self.env.step(action)
            return obs, reward, terminated, truncated, {}

    gym.register("Test/NoTruthMaze-v0", lambda **kw: NoTruth(gym.make("ExoEnvs/NineMaze-v0", **kw)))
    try:
        model, report = discover(
            "Test/NoTruthMaze-v0",
            samples=300,
            env_kwargs={"obs_type": "grid", "num_exo": 1},
            config=TrainConfig(steps=60, batch_size=32, max_k=4, eval_every=20, num_threads=1),
            out=tmp_path,
            eval_samples=100,
            progress=False,
        )
    finally:
        gym.registry.pop("Test/NoTruthMaze-v0")
    assert report.metrics is None and report.train_metrics is None
    assert "No ground truth" in (tmp_path / "report.md").read_text()
    assert json.loads((tmp_path / "metrics.json").read_text())["metrics"] is None
    assert load_model(tmp_path / "encoder").n_codes == model.n_codes


def test_self_diagnosis_flags_codes_that_do_not_explain_the_actions():
    """Actions shuffled against the observations: no code can predict them, and the
    diagnosis says so without ground truth (as for a distractor's tile)."""
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
    real = collect_random(env, 600, seed=0, progress=False)
    shuffled = dataclasses.replace(real, actions=np.random.default_rng(0).permutation(real.actions))
    config = TrainConfig(steps=120, batch_size=64, max_k=4, eval_every=40, num_threads=1)
    with pytest.warns(DiscoveryWarning, match="hardly better than chance"):
        result = train(shuffled, config, env.observation_space, progress=False)
    assert any("chance" in problem for problem in result.diagnosis.problems)


def test_diagnosis_problems_from_hand_values():
    good = TrainDiagnosis(0.4, float(np.log(4)), 0.99, memorised=False)
    assert good.problems == []
    unsettled = TrainDiagnosis(0.4, float(np.log(4)), 0.6, memorised=True)
    assert [p.split(" ")[1] for p in unsettled.problems] == ["tile", "held-out"]
    assert TrainDiagnosis(None, 1.0, None, memorised=False).problems == []
    scored = TrainDiagnosis(0.4, float(np.log(4)), None, False, 1.0, 0.30, 0.28, 0.9)
    assert scored.problems == [] and scored.counted_gap == pytest.approx(-0.02)
    doubtful = dataclasses.replace(scored, block_agreement=0.8, head_loss=1.2, seed_agreement=0.1)
    assert list(doubtful.problems_by_kind) == ["blocks", "counted", "seeds"]
    assert doubtful.as_dict()["counted_gap"] == pytest.approx(0.9)
    # transitions spread over next codes: merged states if the step before helps them ...
    spread = dataclasses.replace(scored, determinism=0.7, history_gain=-0.01)
    merged = dataclasses.replace(spread, history_gain=0.08)
    assert list(merged.problems_by_kind) == ["markov"]
    assert "not Markov" in merged.problems[0] and "8.0% more" in merged.problems[0]
    # a gain within two standard errors of nothing is not evidence of merged states
    noisy_gain = dataclasses.replace(spread, history_gain=0.012, history_gain_error=0.008)
    assert list(noisy_gain.problems_by_kind) == ["random"]
    assert list(dataclasses.replace(noisy_gain, history_gain_error=0.004).problems_by_kind) == [
        "markov"
    ]
    # ... else codes that change at random, where AC-State's deterministic dynamics hold
    assert list(spread.problems_by_kind) == ["random"]
    assert "may be the env's own" in spread.problems[0]  # stochastic dynamics: not told apart
    unclear = dataclasses.replace(spread, two_step=TwoStepExcess(0.015, 0.01, 1000))
    assert unclear.problems == spread.problems  # within two standard errors
    random_codes = dataclasses.replace(unclear, two_step=TwoStepExcess(0.015, 0.005, 1000))
    assert "the codes change at random" in random_codes.problems[0]
    assert "1.5% more" in random_codes.problems[0] and "env's own" not in random_codes.problems[0]
    # the threshold follows the 99% accuracy a result needs: 97% of transitions is spread
    assert list(dataclasses.replace(spread, determinism=0.97).problems_by_kind) == ["random"]
    assert dataclasses.replace(spread, determinism=0.985).problems == []
    # rarely seen pairs that spread where the others do not: their codes are not trusted
    rare = dataclasses.replace(scored, rarely_seen=RarelySeenPairs(0.93, 450, 50, 1.0))
    assert list(rare.problems_by_kind) == ["rare"]
    assert "93.0% of the 450 training transitions" in rare.problems[0]
    assert rare.as_dict()["rarely_seen"]["transitions"] == 450
    consistent = RarelySeenPairs(1.0, 874, 72, 1.0)  # NineMaze's grid at 3,000 samples
    assert dataclasses.replace(scored, rarely_seen=consistent).problems == []
    few = RarelySeenPairs(4 / 7, 7, 3, 1.0)  # fewer transitions than a well-seen pair's 20
    assert dataclasses.replace(scored, rarely_seen=few).problems == []


def last_action_trajectory(steps: int = 3000, n_actions: int = 4, seed: int = 0) -> Trajectory:
    """Each observation is the one-hot of the action before it: a one-step pair tells
    its action exactly, and a longer one nothing."""
    actions = np.random.default_rng(seed).integers(n_actions, size=steps)
    observations = np.zeros((steps + 1, n_actions), np.float32)
    observations[np.arange(1, steps + 1), actions] = 1.0
    horizon = np.arange(steps, 0, -1)
    return Trajectory(observations, actions, n_actions, np.ones(steps, bool), horizon)


def test_a_warm_up_at_chance_restarts_narrow():
    """Warm-up horizons up to 40 on :func:`last_action_trajectory`: the warm-up's loss
    stays within 5% of chance, the narrow restart (one-step pairs, no noise) leaves
    chance before the codebook starts, and the step budget counts again from the
    restart."""
    trajectory = last_action_trajectory()
    config = TrainConfig(steps=200, batch_size=64, max_k=40, warmup_k=40, eval_every=10)
    # one thread, and the inputs weighed at the restart only (the default weighs a
    # vector's inputs from the start)
    config = dataclasses.replace(config, num_threads=1, weigh_inputs="restart")
    with pytest.warns(DiscoveryWarning, match="hardly better than chance"):
        result = train(trajectory, config, progress=False)
    assert config.quantize_after * config.steps < (result.restarted_at or 0)
    codebook_from = result.history[0]["step"]  # before the narrow phase's limit
    assert codebook_from < result.restarted_at + config.warmup_limit * config.steps
    assert result.history[-1]["step"] == result.restarted_at + config.steps
    assert result.model.gaussian.noise_enabled
    assert result.action_dependence is not None  # the restart weighs the inputs
    assert f"at step {result.restarted_at}" in warm_up_lines(result.restarted_at)[0]
    unrestarted = dataclasses.replace(config, narrow_restart=False)
    with pytest.warns(DiscoveryWarning, match="hardly better than chance"):
        plain = train(trajectory, unrestarted, progress=False)
    assert plain.restarted_at is None and plain.history[-1]["step"] == config.steps
    assert plain.action_dependence is None
    assert warm_up_lines(None) == []


def record_codebook_starts(monkeypatch) -> list[dict]:
    """Patch :class:`~acstate_wrapper.training.trainer.Trainer` to record, at each
    codebook start, the warm-up's last and averaged encoder weights, how many steps the
    average holds and the step the codebook starts at."""
    starts: list[dict] = []
    start_codebook = trainer.Trainer._start_codebook
    quantizing_from = trainer.Trainer._quantizing_from

    def recording_start(self) -> None:
        average = self.average
        starts.append(
            {
                "last": [p.detach().clone() for p in self.model.encoder.parameters()],
                "averaged": None
                if average is None
                else [p.clone() for p in average.named("encoder.")],
                "n_averaged": None if average is None else average.count,
            }
        )
        start_codebook(self)

    def recording_quantizing_from(self, step: int) -> None:
        if step:
            starts[-1]["step"] = step
        quantizing_from(self, step)

    monkeypatch.setattr(trainer.Trainer, "_start_codebook", recording_start)
    monkeypatch.setattr(trainer.Trainer, "_quantizing_from", recording_quantizing_from)
    return starts


def test_the_codebook_starts_from_the_warm_ups_averaged_weights(maze_data, monkeypatch):
    """The frozen encoder keeps the warm-up's weights averaged over its steps (not its
    last step's); ``warmup_average=0`` keeps the last step's; a narrow restart begins the
    average again."""
    env, train_traj, _ = maze_data
    config = dataclasses.replace(SMALL, steps=300, num_threads=1)
    starts = record_codebook_starts(monkeypatch)
    averaged = train(train_traj, config, env.observation_space, progress=False).model
    (start,) = starts
    assert start["n_averaged"] == start["step"] - 1  # every warm-up step, steps 1 to S - 1
    kept_weights = averaged.encoder.parameters()
    for kept, mean, last in zip(kept_weights, start["averaged"], start["last"], strict=True):
        torch.testing.assert_close(kept.detach(), mean, rtol=0, atol=0)
        assert not torch.equal(mean, last)
    plain_config = dataclasses.replace(config, warmup_average=0.0)
    plain = train(train_traj, plain_config, env.observation_space, progress=False).model
    assert starts[1]["averaged"] is None
    for kept, last in zip(plain.encoder.parameters(), starts[1]["last"], strict=True):
        torch.testing.assert_close(kept.detach(), last, rtol=0, atol=0)
    narrow = dataclasses.replace(
        TrainConfig(steps=200, batch_size=64, max_k=40, warmup_k=40, eval_every=10),
        num_threads=1,
        weigh_inputs="restart",
    )
    with pytest.warns(DiscoveryWarning, match="hardly better than chance"):
        restarted = train(last_action_trajectory(), narrow, progress=False)
    assert starts[2]["n_averaged"] == starts[2]["step"] - restarted.restarted_at
    with pytest.raises(ValueError, match="warmup_average"):
        TrainConfig(warmup_average=1.5)


def test_self_diagnosis_flags_a_deliberately_unsettled_run():
    """Twenty gradient steps on 300 samples: the inverse head has not caught up with the
    codes (it predicts far worse than the codes' own counted latent MDP)."""
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
    trajectory = collect_random(env, 300, seed=0, progress=False)
    config = TrainConfig(steps=20, batch_size=32, max_k=4, eval_every=5, num_threads=1)
    with pytest.warns(DiscoveryWarning, match="counted latent MDP"):
        result = train(trajectory, config, env.observation_space, progress=False)
    assert "counted" in result.diagnosis.problems_by_kind
    assert result.diagnosis.head_loss > result.diagnosis.counted_loss + 0.3


def test_discovery_records_the_training_settings_and_versions(tmp_path):
    config = TrainConfig(steps=60, batch_size=32, max_k=4, eval_every=20, num_threads=1)
    with pytest.warns(DiscoveryWarning):  # 60 steps on 300 samples do not settle
        discover(
            "ExoEnvs/NineMaze-v0",
            samples=300,
            env_kwargs={"obs_type": "grid", "num_exo": 1},
            config=config,
            out=tmp_path,
            eval_samples=100,
            progress=False,
            agreement_seeds=2,
        )
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    diagnosis = metrics["diagnosis"]
    for name in ("block_agreement", "counted_loss", "head_loss", "seed_agreement"):
        assert -1.0 <= diagnosis[name] <= 2.0, (name, diagnosis)
    assert "seeds" in metrics["timings"]
    report = (tmp_path / "report.md").read_text()
    assert "counted latent MDP" in report and "adjusted Rand index" in report
    saved = json.loads((tmp_path / "encoder" / "config.json").read_text())["extra"]
    for run in (metrics["run"], saved["run"]):
        assert run["train_config"]["steps"] == 60 and run["train_config"]["max_k"] == 4
        assert run["torch_threads"] == 1
        assert run["versions"]["torch"].split("+")[0] == torch.__version__.split("+")[0]
        assert run["versions"]["gymnasium"] == gym.__version__


def test_device_option_is_checked_and_cpu_training_matches_auto_here():
    with pytest.raises(ValueError, match="device must be"):
        TrainConfig(device="tpu")
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
    trajectory = collect_random(env, 400, seed=0, progress=False)
    config = TrainConfig(steps=80, batch_size=32, max_k=4, eval_every=40, num_threads=1)
    codes = []
    for device in ("cpu", "auto"):
        model = train(trajectory, dataclasses.replace(config, device=device), progress=False).model
        codes.append(model.encode(trajectory.observations))
    assert np.array_equal(codes[0], codes[1])  # "auto" is the CPU on a machine without CUDA


class FakeWriter:
    """A SummaryWriter stand-in that keeps what it is given."""

    def __init__(self) -> None:
        self.scalars: list[tuple[str, float, int]] = []
        self.closed = False

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        self.scalars.append((tag, value, step))

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


def test_callbacks_receive_every_validation_record():
    from acstate_wrapper.integrations.tensorboard import TensorBoardLogger

    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
    trajectory = collect_random(env, 400, seed=0, progress=False)
    config = TrainConfig(steps=80, batch_size=32, max_k=4, eval_every=20, num_threads=1)
    records: list[dict[str, float]] = []
    writer = FakeWriter()
    with TensorBoardLogger("unused", "train", writer=writer) as logger, warnings.catch_warnings():
        warnings.simplefilter("ignore", DiscoveryWarning)  # 80 steps: codes not yet good
        result = train(trajectory, config, progress=False, callbacks=[records.append, logger])
    assert writer.closed and result.history
    assert [{k: r[k] for k in h} for r, h in zip(records, result.history, strict=True)] == (
        result.history
    )
    assert all(0.0 < r["gate_weight"] <= 1.0 for r in records)  # a tile-token encoder
    logged = {(tag, step) for tag, _, step in writer.scalars}
    assert {("train/val_loss", h["step"]) for h in result.history} <= logged
    assert not any(tag == "train/step" for tag, _ in logged)


def test_tensorboard_logger_without_tensorboard_names_the_extra(monkeypatch):
    import importlib.util

    from acstate_wrapper.integrations import tensorboard

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "tensorboard" else real(name)
    )
    with pytest.raises(ImportError, match=r"pip install 'acstate\[tensorboard\]'"):
        tensorboard.TensorBoardLogger("unused")


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_training_on_cuda_gives_the_codes_of_the_cpu():
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
    trajectory = collect_random(env, 600, seed=0, progress=False)
    config = TrainConfig(steps=200, batch_size=64, max_k=4, eval_every=50, num_threads=1)
    on = {
        device: train(trajectory, dataclasses.replace(config, device=device), progress=False)
        for device in ("cpu", "cuda")
    }
    assert on["cuda"].model.device.type == "cuda"
    held_out = collect_random(env, 300, seed=1, progress=False)
    accuracy = {}
    for device, result in on.items():
        codes = result.model.encode(held_out.observations)  # numpy from either device
        endo = held_out.endo_states
        accuracy[device] = evaluate_codes(codes, endo, codes, endo, held_out.actions).accuracy
    # floating-point sums differ between devices; the quality of the partition must not
    assert accuracy["cuda"] >= accuracy["cpu"] - 0.01
