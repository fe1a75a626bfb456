"""Tests every registered ``ExoEnvs/`` environment the way MiniGrid tests its suite."""

from __future__ import annotations

import json
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import exo_envs

ENV_IDS = sorted(env_id for env_id in gym.registry if env_id.startswith("ExoEnvs/"))

# Warnings allowed from the checkers, with the reason each is harmless here.
ALLOWED_WARNINGS = (
    # SB3 suggests channel-first images for its CnnPolicy; VecTransposeImage handles ours.
    "channel-first",
    # Gymnasium's checker cannot render the human mode headless; we test it separately.
    "human rendering",
)


def _unexpected(records: list[warnings.WarningMessage]) -> list[str]:
    messages = [str(record.message) for record in records]
    return [m for m in messages if not any(allowed in m for allowed in ALLOWED_WARNINGS)]


def make_small(env_id: str, **kwargs):
    """The registered env with small, fast settings where the env family has them."""
    return gym.make(
        env_id, **{**SMALL_KWARGS.get(env_id.split("/")[1].split("-")[0], {}), **kwargs}
    )


SMALL_KWARGS: dict[str, dict] = {
    # SB3's checker wants 3-D images at least 36 pixels high; the default stack is 4-D
    # (tests/test_house.py checks it separately)
    "HouseNav": {"obs_layout": "tiled", "view_size": 36},
    "HouseNavGoal": {"obs_layout": "tiled", "view_size": 36},
    # 256x256 is slow for the PPO smoke run; tests/test_arm.py checks the default size
    "DistractorArm": {"image_size": 64},
}


def test_registry_lists_the_maze_envs():
    assert {"ExoEnvs/NineMaze-v0", "ExoEnvs/ResetMaze-v0"} <= set(ENV_IDS)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env(env_id):
    env = make_small(env_id, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=False)
    assert _unexpected(records) == []


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_check_env(env_id):
    env = make_small(env_id)
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        sb3_check_env(env.unwrapped, warn=True)
    assert _unexpected(records) == []


def _rollout(env_id: str, seed: int, steps: int = 30):
    env = make_small(env_id)
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    frames, endo, exo = [obs], [info["endo_state"]], [np.asarray(info["exo_state"])]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
        frames.append(obs)
        endo.append(info["endo_state"])
        exo.append(np.asarray(info["exo_state"]))
        if terminated or truncated:
            obs, info = env.reset()
    return np.stack(frames), endo, np.stack(exo)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_seeded_rollouts_are_identical(env_id):
    first, second, other = _rollout(env_id, 3), _rollout(env_id, 3), _rollout(env_id, 4)
    np.testing.assert_array_equal(first[0], second[0])
    assert first[1] == second[1]
    np.testing.assert_array_equal(first[2], second[2])
    assert not np.array_equal(first[0], other[0])


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pickle_round_trip(env_id):
    env = make_small(env_id)
    env.reset(seed=5)
    env.step(0)
    clone = pickle.loads(pickle.dumps(env))
    for action in [1, 2, 3, 0]:
        action %= int(env.action_space.n)  # the cycles and the cart have 2 actions
        a = env.step(action)
        b = clone.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[4]["endo_state"] == b[4]["endo_state"]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_spec_round_trips_through_json(env_id):
    spec = gym.spec(env_id)
    text = spec.to_json()
    assert json.loads(text)["id"] == env_id
    assert gym.envs.registration.EnvSpec.from_json(text).kwargs == json.loads(
        json.dumps(spec.kwargs)
    )


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_rgb_array_render_matches_declared_frame(env_id):
    env = make_small(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_human_render_headless(env_id, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = make_small(env_id, render_mode="human")
    env.reset(seed=0)
    assert env.render() is None
    env.step(0)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sync_vector_env(env_id):
    envs = gym.vector.SyncVectorEnv([lambda: make_small(env_id) for _ in range(3)])
    obs, infos = envs.reset(seed=[0, 1, 2])
    assert obs.shape == (3, *envs.single_observation_space.shape)
    obs, _, _, _, infos = envs.step(np.array([0, 1, 2]) % envs.single_action_space.n)
    assert infos["endo_state"].shape == (3,)
    envs.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_ppo_smoke(env_id):
    from stable_baselines3 import PPO

    env = make_small(env_id, **({"obs_type": "grid"} if "Maze" in env_id else {}))
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(64)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_endo_transition_matches_stepping(env_id):
    env = make_small(env_id)
    _, info = env.reset(seed=1)
    state = info["endo_state"]
    env.action_space.seed(1)
    for _ in range(50):
        action = int(env.action_space.sample())
        _, _, terminated, truncated, info = env.step(action)
        assert info["endo_state"] == env.unwrapped.endo_transition(state, action)
        state = info["endo_state"]
        if terminated or truncated:
            _, info = env.reset()
            state = info["endo_state"]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_invalid_actions_raise_clear_errors(env_id):
    env = make_small(env_id)
    env.reset(seed=0)
    n = env.action_space.n
    with pytest.raises(ValueError, match=r"action must be in \[0, "):
        env.step(n)
    with pytest.raises(ValueError, match="action must be in"):
        env.step(-1)
    with pytest.raises(TypeError, match="action must be an integer"):
        env.step(1.5)
    with pytest.raises(TypeError, match="action must be an integer"):
        env.step("up")


def test_unqualified_id_needs_no_prior_import():
    import subprocess
    import sys

    code = (
        "import gymnasium as gym; env = gym.make('exo_envs:ExoEnvs/NineMaze-v0'); "
        "print(env.reset(seed=0)[0].shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(80, 720, 3)"
    assert exo_envs.__version__
