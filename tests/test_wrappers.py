"""Tests of the Gymnasium / SB3 wrappers around a trained AC-State encoder."""

from __future__ import annotations

import json
import pickle
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

import exo_envs  # noqa: F401  (registers the envs)
from acstate_wrapper import (
    ACStateFeaturesExtractor,
    ACStateObservation,
    ACStateVectorObservation,
    CodeMemo,
    VecACStateObservation,
    pretrain_encoder,
)
from acstate_wrapper.checkpoint import CheckpointError, save_model
from acstate_wrapper.integrations.encoder_source import encode_batch
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.nn.model import ACStateModel, ModelConfig
from acstate_wrapper.training.trainer import TrainConfig

MAZE = "ExoEnvs/NineMaze-v0"
MAZE_KWARGS = {"obs_type": "grid", "num_exo": 1}
TINY = TrainConfig(
    steps=200,
    batch_size=64,
    max_k=4,
    eval_every=50,
    num_threads=1,
    bottleneck=BottleneckConfig(n_codes=16),
)
ENV_IDS = sorted(env_id for env_id in gym.registry if env_id.startswith("ExoEnvs/"))
# small, fast settings per registered env (the wrapper sees the same observations)
SMALL_KWARGS = {
    "NineMaze": MAZE_KWARGS,
    "NineMazeGoal": MAZE_KWARGS,
    "ResetMaze": {"obs_type": "grid", "num_exo": 1},
    "ResetMazeGoal": {"obs_type": "grid", "num_exo": 1},
    "DistractorArm": {"image_size": 64},
    "HouseNav": {"obs_layout": "tiled", "view_size": 36},
    "HouseNavGoal": {"obs_layout": "tiled", "view_size": 36},
}


def make(env_id: str = MAZE, **kwargs) -> gym.Env:
    family = env_id.split("/")[1].split("-")[0]
    return gym.make(env_id, **{**SMALL_KWARGS.get(family, {}), **kwargs})


def untrained_checkpoint(env: gym.Env, folder: Path, n_codes: int = 16) -> Path:
    """An untrained (random-weight) encoder for ``env``'s observations: fast to make."""
    space = env.observation_space
    config = ModelConfig(
        obs_shape=tuple(space.shape),
        obs_dtype=str(space.dtype),
        obs_low=float(np.min(space.low)),
        obs_high=float(np.max(space.high)),
        n_actions=int(env.action_space.n),
        max_k=4,
        bottleneck=BottleneckConfig(n_codes=n_codes),
    )
    torch.manual_seed(0)
    model = ACStateModel(config).eval()
    env.reset(seed=0)
    sample = np.stack([env.step(env.action_space.sample())[0] for _ in range(2 * n_codes)])
    with torch.no_grad():
        model.quantizer.initialise(model.features(torch.as_tensor(sample)))
    save_model(model, folder)
    return folder


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory) -> Path:
    """An encoder trained once per session on the small grid maze (seconds)."""
    folder = tmp_path_factory.mktemp("encoder")
    return pretrain_encoder(make(), 300, TINY, seed=0, save_dir=folder, progress=False)


def _unexpected(records) -> list[str]:
    # checking a wrapper is the point here; Gymnasium suggests checking env.unwrapped
    allowed = ("has a wrapper applied",)
    return [str(r.message) for r in records if not any(a in str(r.message) for a in allowed)]


# ---------------------------------------------------------------- the Gymnasium wrapper
@pytest.mark.parametrize(
    ("env_id", "one_hot"), [(env_id, False) for env_id in ENV_IDS] + [(MAZE, True)]
)
def test_check_envs_pass_on_every_wrapped_env(env_id, one_hot, tmp_path):
    folder = untrained_checkpoint(make(env_id), tmp_path)
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        gym_check_env(ACStateObservation(make(env_id), folder, one_hot=one_hot))
        sb3_check_env(ACStateObservation(make(env_id), folder, one_hot=one_hot), warn=True)
    assert _unexpected(records) == []


def test_observations_are_codes_and_info_passes_through(checkpoint):
    wrapped = ACStateObservation(make(), checkpoint)
    raw = make()
    assert wrapped.observation_space == gym.spaces.Discrete(16)
    obs, info = wrapped.reset(seed=3)
    raw_obs, raw_info = raw.reset(seed=3)
    assert type(obs) is int and obs == int(wrapped.model.encode(raw_obs[None])[0])
    assert info.keys() == raw_info.keys() and info["endo_state"] == raw_info["endo_state"]
    for action in [0, 1, 2, 3, 1]:
        obs, reward, _terminated, _truncated, info = wrapped.step(action)
        raw_obs, raw_reward, *_, raw_info = raw.step(action)
        assert obs == int(wrapped.model.encode(raw_obs[None])[0]) and reward == raw_reward
        assert info["endo_state"] == raw_info["endo_state"]
        np.testing.assert_array_equal(info["exo_state"], raw_info["exo_state"])


def test_one_hot(checkpoint):
    wrapped = ACStateObservation(make(), checkpoint, one_hot=True)
    obs, _ = wrapped.reset(seed=0)
    assert wrapped.observation_space == gym.spaces.Box(0.0, 1.0, (16,), np.float32)
    assert obs.dtype == np.float32 and obs.sum() == 1.0 and obs in wrapped.observation_space


def test_records_only_serialisable_args_and_spec_rebuilds(checkpoint):
    wrapped = ACStateObservation(make(), checkpoint, one_hot=True)
    spec = wrapped.spec
    kwargs = {"checkpoint": str(checkpoint), "one_hot": True, "device": "cpu"}
    assert spec.additional_wrappers[-1].kwargs == kwargs
    json.loads(spec.to_json())
    rebuilt = gym.make(spec)
    assert rebuilt.observation_space == wrapped.observation_space


def test_reset_forwards_seed_and_options(checkpoint):
    env = make()
    seen = {}
    inner = env.unwrapped
    original = inner.reset

    def spy(*, seed=None, options=None):
        seen.update(seed=seed, options=options)
        return original(seed=seed, options=options)

    inner.reset = spy
    ACStateObservation(env, checkpoint).reset(seed=7, options={"x": 1})
    assert seen == {"seed": 7, "options": {"x": 1}}


def test_pickle_round_trip_and_subproc_vec_env(checkpoint):
    wrapped = ACStateObservation(make(), checkpoint)
    clone = pickle.loads(pickle.dumps(wrapped))
    assert clone.reset(seed=1)[0] == wrapped.reset(seed=1)[0]
    assert clone.step(2)[0] == wrapped.step(2)[0]
    assert len(pickle.dumps(wrapped)) < len(pickle.dumps(wrapped.unwrapped)) + 10_000

    venv = make_vec_env(
        lambda: ACStateObservation(make(), checkpoint), n_envs=2, vec_env_cls=_subproc
    )
    try:
        obs = venv.reset()
        assert obs.shape == (2,) and obs.dtype == np.int64
    finally:
        venv.close()


def _subproc(env_fns):
    from stable_baselines3.common.vec_env import SubprocVecEnv

    return SubprocVecEnv(env_fns, start_method="spawn")


def test_pretrain_on_wrap_is_deterministic(tmp_path):
    def codes(folder: str):
        wrapped = ACStateObservation(
            make(),
            pretrain_steps=300,
            train_config=TINY,
            seed=0,
            save_dir=tmp_path / folder,
            progress=False,
        )
        obs = [wrapped.reset(seed=5)[0]] + [wrapped.step(a % 4)[0] for a in range(40)]
        return wrapped, obs

    first, obs_a = codes("a")
    second, obs_b = codes("b")
    assert obs_a == obs_b
    for name, tensor in first.model.state_dict().items():
        assert torch.equal(tensor, second.model.state_dict()[name]), name
    assert first.spec.additional_wrappers[-1].kwargs["checkpoint"] == str(tmp_path / "a")
    meta = json.loads((tmp_path / "a" / "config.json").read_text())
    assert meta["extra"]["pretrain"]["n_steps"] == 300
    assert meta["extra"]["pretrain"]["train_config"]["steps"] == TINY.steps
    diagnosis = meta["extra"]["pretrain"]["diagnosis"]  # the self-diagnosis, as discover's
    assert diagnosis["block_agreement"] is not None and isinstance(diagnosis["problems"], list)


def test_pretraining_does_not_touch_the_wrapped_env(tmp_path):
    env = make()
    env.reset(seed=11)
    before = env.unwrapped._states.copy()
    ACStateObservation(
        env, pretrain_steps=300, train_config=TINY, save_dir=tmp_path, progress=False
    )
    np.testing.assert_array_equal(env.unwrapped._states, before)


# ---------------------------------------------------------------- bad input
def test_mismatched_observation_space_names_both_spaces(checkpoint):
    with pytest.raises(ValueError, match=r"Box\(shape=\(6, 12\).*\(6, 54\)"):
        ACStateObservation(gym.make(MAZE, obs_type="grid"), checkpoint)
    with pytest.raises(ValueError, match=r"shape=\(6, 12\).*\(80, 160, 3\)"):
        VecACStateObservation(make_vec_env(MAZE, 2, env_kwargs={"num_exo": 1}), checkpoint)
    with pytest.raises(TypeError, match="dtype"):
        env = gym.wrappers.TransformObservation(
            make(),
            lambda o: o.astype(np.float32),
            gym.spaces.Box(0, 2, (6, 12), np.float32),
        )
        ACStateObservation(env, checkpoint)
    with pytest.raises(TypeError, match=r"Discrete.*not Box"):
        ACStateObservation(gym.make("FrozenLake-v1"), checkpoint)


def test_pretraining_on_observations_that_are_not_a_box_names_a_fix_that_works():
    discrete = gym.make("FrozenLake-v1")
    with pytest.raises(TypeError, match=r"got Discrete\(16\); one-hot them first"):
        ACStateObservation(discrete, pretrain_steps=300, progress=False)
    assert isinstance(gym.wrappers.FlattenObservation(discrete).observation_space, gym.spaces.Box)
    # a Dict whose text entry FlattenObservation cannot flatten: keep its image instead
    space = gym.spaces.Dict({"image": gym.spaces.Box(0, 255, (7, 7, 3), np.uint8),
                             "mission": gym.spaces.Text(8)})  # fmt: skip
    env = gym.wrappers.TransformObservation(discrete, lambda o: space.sample(), space)
    with pytest.raises(TypeError, match=r"keep one Box entry \('image'\).*TransformObservation"):
        ACStateObservation(env, pretrain_steps=300, progress=False)
    kept = gym.wrappers.TransformObservation(env, lambda obs: obs["image"], space["image"])
    assert kept.observation_space == space["image"]


def test_non_discrete_actions_rejected_when_pretraining():
    with pytest.raises(TypeError, match=r"Discrete action space.*Box\(-2.0, 2.0"):
        ACStateObservation(gym.make("Pendulum-v1"), pretrain_steps=300, progress=False)


def test_missing_or_corrupt_checkpoint(tmp_path, checkpoint):
    with pytest.raises(CheckpointError, match=r"no config\.json"):
        ACStateObservation(make(), tmp_path / "missing")
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "config.json").write_text((checkpoint / "config.json").read_text())
    (corrupt / "weights.safetensors").write_bytes(b"not a tensor file")
    with pytest.raises(CheckpointError, match="corrupt"):
        ACStateObservation(make(), corrupt)
    with pytest.raises(ValueError, match="exactly one of"):
        ACStateObservation(make())
    with pytest.raises(ValueError, match="exactly one of"):
        ACStateObservation(make(), checkpoint, pretrain_steps=10)


# ---------------------------------------------------------------- vectorised wrappers
def test_vec_wrapper_encodes_batch_and_terminal_observations(checkpoint):
    def venv():
        env_fn = lambda: make("ExoEnvs/NineMazeGoal-v0", max_episode_steps=3)  # noqa: E731
        vec = DummyVecEnv([env_fn] * 3)
        vec.seed(0)
        return vec

    raw, wrapped = venv(), VecACStateObservation(venv(), checkpoint)
    encode = wrapped.model.encode
    raw_obs, obs = raw.reset(), wrapped.reset()
    assert obs.shape == (3,) and obs.dtype == np.int64
    np.testing.assert_array_equal(obs, encode(raw_obs))
    terminal_seen = 0
    for _ in range(4):
        actions = np.array([0, 1, 2])
        raw_obs, _, raw_dones, raw_infos = raw.step(actions)
        obs, _, dones, infos = wrapped.step(actions)
        np.testing.assert_array_equal(obs, encode(raw_obs))
        np.testing.assert_array_equal(dones, raw_dones)
        for info, raw_info in zip(infos, raw_infos, strict=True):
            assert info["endo_state"] == raw_info["endo_state"]
            if "terminal_observation" in raw_info:
                terminal_seen += 1
                code = info["terminal_observation"]
                assert type(code) is int
                assert code == int(encode(raw_info["terminal_observation"][None])[0])
    assert terminal_seen == 3


def test_code_memo_matches_the_encoder_and_stays_bounded(checkpoint):
    from acstate_wrapper.checkpoint import load_model

    model = load_model(checkpoint)
    trajectory_env = make()
    observations = [trajectory_env.reset(seed=0)[0]]
    for action in np.random.default_rng(0).integers(4, size=300):
        observations.append(trajectory_env.step(int(action))[0])
    observations = np.stack(observations)
    memo = CodeMemo(model, max_bytes=2000)
    assert memo.tile is not None  # keyed by the selected tile only
    for start in range(0, len(observations), 50):
        batch = observations[start : start + 50]
        np.testing.assert_array_equal(memo.encode(batch), model.encode(batch))
        assert memo.nbytes <= 2000 and len(memo.codes) < 50


def test_gymnasium_vector_wrapper(checkpoint):
    envs = gym.make_vec(MAZE, num_envs=3, **MAZE_KWARGS)
    wrapped = ACStateVectorObservation(envs, checkpoint, one_hot=False)
    obs, info = wrapped.reset(seed=0)
    raw, _ = gym.make_vec(MAZE, num_envs=3, **MAZE_KWARGS).reset(seed=0)
    np.testing.assert_array_equal(obs, wrapped.model.encode(raw))
    assert obs in wrapped.observation_space and "endo_state" in info
    obs, *_ = wrapped.step(np.array([0, 1, 2]))
    assert obs.shape == (3,)
    one_hot = ACStateVectorObservation(gym.make_vec(MAZE, 2, **MAZE_KWARGS), checkpoint, True)
    assert one_hot.reset(seed=0)[0].shape == (2, 16)


def test_vector_wrappers_pretrain_as_the_single_wrapper_does_on_one_sub_env(tmp_path, monkeypatch):
    """Every vector wrapper pretrains on a copy of one sub-env, so the same seed and
    settings give the encoder ``ACStateObservation`` trains on one env, whether the
    sub-envs live in this process or in workers (then rebuilt from their spec, without
    the ``Monitor`` SB3 adds, and without a warning for it), under vector wrappers too."""
    settings = {"pretrain_steps": 300, "train_config": TINY, "seed": 3, "progress": False}
    single = ACStateObservation(make(), save_dir=tmp_path / "single", **settings)

    def assert_same_encoder(wrapper) -> None:
        for name, tensor in single.model.state_dict().items():
            assert torch.equal(tensor, wrapper.model.state_dict()[name]), name

    sync = ACStateVectorObservation(
        gym.make_vec(MAZE, 2, **MAZE_KWARGS), save_dir=tmp_path / "sync", **settings
    )
    assert_same_encoder(sync)
    assert sync.reset(seed=0)[0].shape == (2,)
    assert sync._saved_kwargs == {  # what it records: the folder, not the pretraining
        "checkpoint": str(tmp_path / "sync"),
        "one_hot": False,
        "device": "cpu",
    }
    workers = gym.wrappers.vector.RecordEpisodeStatistics(  # read below vector wrappers
        gym.make_vec(MAZE, 2, vectorization_mode="async", **MAZE_KWARGS)
    )
    made = []  # envs made in this process: the workers' twin, once (not made, then copied)
    try:
        with monkeypatch.context() as patch:
            patch.setattr(
                gym, "make", lambda *a, make=gym.make, **k: made.append(a) or make(*a, **k)
            )
            assert_same_encoder(
                ACStateVectorObservation(workers, save_dir=tmp_path / "async", **settings)
            )
    finally:
        workers.close()
    assert len(made) == 1
    dummy = VecACStateObservation(
        make_vec_env(MAZE, 2, env_kwargs=MAZE_KWARGS), save_dir=tmp_path / "dummy", **settings
    )
    assert_same_encoder(dummy)
    assert dummy.reset().shape == (2,)
    # a spawned worker imports exo_envs itself, through gym.make's "module:id" form
    subproc = make_vec_env(f"exo_envs:{MAZE}", 2, env_kwargs=MAZE_KWARGS, vec_env_cls=_subproc)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            wrapped = VecACStateObservation(subproc, save_dir=tmp_path / "subproc", **settings)
        assert not [w for w in caught if "without the wrappers" in str(w.message)]
        assert_same_encoder(wrapped)
    finally:
        subproc.close()


def test_vector_pretraining_that_cannot_make_a_sub_env_fails_before_training(tmp_path):
    from stable_baselines3.common.vec_env import VecFrameStack

    from exo_envs.maze.env import NineMazeEnv

    settings = {"pretrain_steps": 300, "train_config": TINY, "progress": False}
    unregistered = gym.vector.AsyncVectorEnv([lambda: NineMazeEnv(obs_type="grid")] * 2)
    try:
        with pytest.raises(ValueError, match=r"no spec.*ACStateObservation\(env, pretrain_steps"):
            ACStateVectorObservation(unregistered, save_dir=tmp_path / "a", **settings)
    finally:
        unregistered.close()
    stacked = VecFrameStack(make_vec_env(MAZE, 2, env_kwargs=MAZE_KWARGS), n_stack=2)
    with pytest.raises(ValueError, match=r"per-env spaces.*checkpoint=FOLDER"):
        VecACStateObservation(stacked, save_dir=tmp_path / "b", **settings)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    with pytest.raises(ValueError, match="exactly one of checkpoint="):
        ACStateVectorObservation(gym.make_vec(MAZE, 2, **MAZE_KWARGS))


# ---------------------------------------------------------------- SB3 agents
def test_ppo_and_dqn_learn_on_wrapped_envs(checkpoint):
    PPO(
        "MlpPolicy",
        make_vec_env(lambda: ACStateObservation(make(), checkpoint), 2),
        n_steps=32,
        batch_size=32,
        n_epochs=1,
        seed=0,
    ).learn(64)
    venv = VecACStateObservation(make_vec_env(MAZE, 2, env_kwargs=MAZE_KWARGS), checkpoint, True)
    DQN("MlpPolicy", venv, learning_starts=16, buffer_size=200, batch_size=16, seed=0).learn(64)


def _ppo_on_extractor(checkpoint: Path, device: str = "auto", **extractor) -> PPO:
    """A tiny PPO on the maze whose policy holds the checkpoint's encoder."""
    return PPO(
        "MlpPolicy",
        make_vec_env(MAZE, 2, env_kwargs=MAZE_KWARGS),
        policy_kwargs=ACStateFeaturesExtractor.policy_kwargs(checkpoint, **extractor),
        n_steps=32,
        batch_size=32,
        n_epochs=2,
        device=device,
        seed=0,
    )


def _encoder_state(policy) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in policy.features_extractor.encoder.state_dict().items()}


def test_extractor_stays_frozen_through_ortho_init_and_learn(checkpoint):
    saved = ACStateFeaturesExtractor(make().observation_space, checkpoint).encoder.state_dict()
    model = _ppo_on_extractor(checkpoint)
    assert model.policy.ortho_init
    after_init = _encoder_state(model.policy)
    for name, tensor in saved.items():
        assert torch.equal(tensor, after_init[name]), f"ortho_init changed {name}"
    model.policy.set_training_mode(True)
    assert model.policy.training and not model.policy.features_extractor.encoder.training
    model.learn(64)
    for name, tensor in after_init.items():
        assert torch.equal(tensor, _encoder_state(model.policy)[name]), f"learn() changed {name}"
    assert not model.policy.features_extractor.encoder.training


def test_extractor_fine_tune_updates_the_encoder(checkpoint):
    model = _ppo_on_extractor(checkpoint, fine_tune=True, features="continuous")
    before = _encoder_state(model.policy)
    model.learn(64)
    after = _encoder_state(model.policy)
    assert any(not torch.equal(before[k], after[k]) for k in before)


def test_extractor_accepts_channel_first_images(tmp_path):
    env = make("ExoEnvs/DistractorArmSmall-v0")
    folder = untrained_checkpoint(env, tmp_path)
    transposed = gym.spaces.Box(0, 255, (3, 64, 64), np.uint8)
    extractor = ACStateFeaturesExtractor(transposed, folder)
    obs, _ = env.reset(seed=0)
    hwc = torch.as_tensor(obs[None]).float()
    expected = extractor.encoder.forward_encode(hwc).quantized.vectors
    torch.testing.assert_close(extractor(hwc.permute(0, 3, 1, 2)), expected)
    with pytest.raises(ValueError, match="names"):
        ACStateFeaturesExtractor(transposed, folder, features="names")


# ---------------------------------------------------------------- devices
def _rollout_observations(n: int = 40) -> np.ndarray:
    env = make()
    observations = [env.reset(seed=0)[0]]
    observations += [env.step(i % 4)[0] for i in range(n)]
    return np.stack(observations)


def _on(module: torch.nn.Module) -> set[str]:
    """The device types of a module's parameters and buffers."""
    return {t.device.type for t in [*module.parameters(), *module.buffers()]}


@pytest.mark.parametrize("device", ["cpu", "auto"])  # "auto" is the CPU without CUDA
def test_wrappers_and_extractor_encode_on_the_device_given(checkpoint, device):
    observations = _rollout_observations()
    expected = ACStateObservation(make(), checkpoint).model.encode(observations)
    wrapped = ACStateObservation(make(), checkpoint, device=device)
    assert wrapped.spec.additional_wrappers[-1].kwargs["device"] == device
    assert _on(wrapped.model) == {"cpu"} and wrapped.observation(observations[3]) == expected[3]
    assert pickle.loads(pickle.dumps(wrapped)).model.device.type == "cpu"
    venv = make_vec_env(MAZE, 2, env_kwargs=MAZE_KWARGS)
    vec = VecACStateObservation(venv, checkpoint, device=device)
    assert _on(vec.model) == {"cpu"}
    np.testing.assert_array_equal(encode_batch(vec.memo, observations, False), expected)
    envs = gym.make_vec(MAZE, num_envs=2, **MAZE_KWARGS)
    vector = ACStateVectorObservation(envs, checkpoint, device=device)
    np.testing.assert_array_equal(vector.observations(observations), expected)
    extractor = ACStateFeaturesExtractor(make().observation_space, checkpoint, device=device)
    assert _on(extractor) == {"cpu"}
    features = extractor(torch.as_tensor(observations))
    vectors = extractor.encoder.quantizer.codebook[torch.as_tensor(expected)]
    torch.testing.assert_close(features, vectors)


def test_an_unknown_or_absent_device_fails_before_any_work(checkpoint):
    with pytest.raises(ValueError, match="device must be 'auto', 'cpu'"):
        ACStateObservation(make(), pretrain_steps=10**6, device="tpu")  # no pretraining
    with pytest.raises(ValueError, match="device must be"):
        ACStateFeaturesExtractor(make().observation_space, checkpoint, device="gpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="torch sees no CUDA device"):
            ACStateVectorObservation(gym.make_vec(MAZE, 2, **MAZE_KWARGS), checkpoint, True, "cuda")


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_encoding_on_cuda_gives_the_codes_of_the_cpu(checkpoint):
    observations = _rollout_observations(200)
    expected = ACStateObservation(make(), checkpoint).model.encode(observations)
    wrapped = ACStateObservation(make(), checkpoint, device="cuda")
    assert _on(wrapped.model) == {"cuda"}
    codes = [wrapped.observation(obs) for obs in observations]
    assert all(type(code) is int for code in codes) and codes == expected.tolist()
    venv = make_vec_env(MAZE, 2, env_kwargs=MAZE_KWARGS)
    vec = VecACStateObservation(venv, checkpoint, device="cuda")
    np.testing.assert_array_equal(encode_batch(vec.memo, observations, False), expected)
    model = _ppo_on_extractor(checkpoint, "cuda")
    extractor = model.policy.features_extractor
    assert _on(extractor) == {"cuda"}  # weights, codebook and scaling buffers follow SB3
    features = extractor(torch.as_tensor(observations, device="cuda"))
    vectors = extractor.encoder.quantizer.codebook[torch.as_tensor(expected, device="cuda")]
    torch.testing.assert_close(features, vectors)
    assert np.array_equal(extractor.encoder.encode(observations), expected)
    model.learn(64)


# ---------------------------------------------------------------- examples (smoke runs)
@pytest.mark.parametrize(
    "script",
    [
        "examples/ppo_ninemaze.py",
        "examples/dqn_arm.py",
        "examples/planner_resetmaze.py",
        "examples/minigrid_distractor.py",
        "benchmarks/wrapper_overhead.py",
    ],
)
def test_example_runs_quick(script, tmp_path):
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    extra = [] if script.startswith("benchmarks") else ["--out", str(tmp_path)]
    done = subprocess.run(
        [sys.executable, script, "--quick", *extra],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
