"""Tests of what the Gymnasium ecosystem expects of the package: self-contained saved
SB3 agents, Minari datasets in and out, human play, packaging metadata."""

from __future__ import annotations

import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.env_util import make_vec_env

import exo_envs  # noqa: F401  (registers the envs)
from acstate_wrapper import ACStateFeaturesExtractor, pretrain_encoder
from acstate_wrapper.checkpoint import CheckpointError
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.training.trainer import TrainConfig

ROOT = Path(__file__).resolve().parents[1]
MAZE = "ExoEnvs/NineMaze-v0"
MAZE_KWARGS = {"obs_type": "grid", "num_exo": 1}
TINY = TrainConfig(
    steps=120, batch_size=32, max_k=4, eval_every=60, num_threads=1,
    bottleneck=BottleneckConfig(n_codes=16),
)  # fmt: skip


@pytest.fixture(scope="module")
def encoder(tmp_path_factory) -> Path:
    """A small encoder trained once for this module (seconds)."""
    folder = tmp_path_factory.mktemp("encoder")
    env = gym.make(MAZE, **MAZE_KWARGS)
    return pretrain_encoder(env, 300, TINY, seed=0, save_dir=folder, progress=False)


def _observations(n: int = 16) -> np.ndarray:
    env = gym.make(MAZE, **MAZE_KWARGS)
    env.reset(seed=3)
    return np.stack([env.step(env.action_space.sample())[0] for _ in range(n)])


def _encoder_state(model: PPO | DQN) -> dict[str, torch.Tensor]:
    net = model.policy.q_net if isinstance(model, DQN) else model.policy
    return {k: v.clone() for k, v in net.features_extractor.encoder.state_dict().items()}


# ---------------------------------------------------------------- portable SB3 agents
@pytest.mark.parametrize("algorithm", ["ppo", "dqn"])
def test_saved_agent_loads_after_the_encoder_folder_moves_or_goes(algorithm, encoder, tmp_path):
    folder = tmp_path / "encoder"
    shutil.copytree(encoder, folder)
    venv = make_vec_env(MAZE, 2, env_kwargs=MAZE_KWARGS, seed=0)
    if algorithm == "ppo":  # fine-tuned: the saved weights are no longer the folder's
        kwargs = ACStateFeaturesExtractor.policy_kwargs(folder, fine_tune=True)
        model = PPO("MlpPolicy", venv, policy_kwargs=kwargs, n_steps=32, batch_size=32, seed=0)
        cls = PPO
    else:
        kwargs = ACStateFeaturesExtractor.policy_kwargs(folder)
        model = DQN("MlpPolicy", venv, policy_kwargs=kwargs, learning_starts=16,
                    buffer_size=200, batch_size=16, seed=0)  # fmt: skip
        cls = DQN
    folder_state = _encoder_state(model)
    model.learn(64)
    trained = _encoder_state(model)
    changed = any(not torch.equal(trained[k], folder_state[k]) for k in trained)
    assert changed == (algorithm == "ppo")
    observations = _observations()
    actions, _ = model.predict(observations, deterministic=True)
    # the kwargs SB3 saves hold only plain values: no module, no tensor
    stored = model.policy_kwargs["features_extractor_kwargs"]
    assert {type(v) for v in stored.values()} <= {str, bool}
    model.save(tmp_path / "agent.zip")

    shutil.move(folder, tmp_path / "moved")
    moved = cls.load(tmp_path / "agent.zip", device="cpu")
    assert np.array_equal(moved.predict(observations, deterministic=True)[0], actions)
    for name, tensor in _encoder_state(moved).items():
        assert torch.equal(tensor, trained[name]), name

    shutil.rmtree(tmp_path / "moved")
    gone = cls.load(tmp_path / "agent.zip", env=venv, device="cpu")
    assert np.array_equal(gone.predict(observations, deterministic=True)[0], actions)
    gone.learn(32)  # and it trains on


def test_extractor_without_weights_refuses_to_encode(encoder, tmp_path):
    config = ACStateFeaturesExtractor.policy_kwargs(encoder)["features_extractor_kwargs"]
    space = gym.make(MAZE, **MAZE_KWARGS).observation_space
    extractor = ACStateFeaturesExtractor(
        space, tmp_path / "missing", encoder_config=config["encoder_config"]
    )
    with pytest.raises(RuntimeError, match=r"weights were never loaded.*no config\.json"):
        extractor(torch.as_tensor(_observations(2)))
    # loading a saved state fills them in
    loaded = ACStateFeaturesExtractor(space, encoder)
    extractor.load_state_dict(loaded.state_dict())
    torch.testing.assert_close(
        extractor(torch.as_tensor(_observations(2))), loaded(torch.as_tensor(_observations(2)))
    )
    with pytest.raises(CheckpointError, match="encoder_config"):
        ACStateFeaturesExtractor(space, encoder, encoder_config="{not json")
    with pytest.raises(TypeError, match="policy_kwargs"):
        ACStateFeaturesExtractor(space)
