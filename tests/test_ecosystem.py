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
    observations = torch.as_tensor(_observations(2))  # one draw: its actions are random
    torch.testing.assert_close(extractor(observations), loaded(observations))
    with pytest.raises(CheckpointError, match="encoder_config"):
        ACStateFeaturesExtractor(space, encoder, encoder_config="{not json")
    with pytest.raises(TypeError, match="policy_kwargs"):
        ACStateFeaturesExtractor(space)


# ---------------------------------------------------------------- packaging
def _pyproject() -> dict:
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def _floors(requirements: list[str]) -> dict[str, str]:
    """``{name: floor}`` of requirements written ``name>=floor`` (markers and extras dropped)."""
    floors = {}
    for requirement in requirements:
        spec = requirement.split(";")[0].strip()
        name, _, floor = spec.partition(">=")
        assert floor and "," not in floor, f"{requirement!r}: give a floor as name>=version"
        floors[name.split("[")[0].strip().lower()] = floor.strip()
    return floors


def _pins() -> tuple[dict[str, str], dict[str, str]]:
    """The constraints file's ``name==version`` pins, and its build-system pins."""
    pins, build = {}, {}
    for line in (ROOT / "constraints-floors.txt").read_text().splitlines():
        target, text = (build, line.split(":", 1)[1]) if "build-system:" in line else (pins, line)
        text = text.split("(")[0].strip()
        if text and not text.startswith("#"):
            name, _, version = text.partition("==")
            target[name.strip().lower()] = version.strip()
    return pins, build


def _release(version: str, parts: int) -> tuple[int, ...]:
    return tuple(int(p) for p in version.split(".")[:parts])


def test_constraints_file_pins_exactly_the_dependency_floors():
    project = _pyproject()
    floors = _floors(project["project"]["dependencies"])
    pins, build = _pins()
    assert set(pins) == set(floors), "constraints-floors.txt and pyproject.toml name other packages"
    for name, floor in floors.items():
        parts = len(floor.split("."))
        assert _release(pins[name], parts) == _release(floor, parts), (
            f"{name}: pyproject.toml's floor is {floor}, constraints-floors.txt pins {pins[name]}"
        )
    assert _floors(project["build-system"]["requires"]) == build
    # the floors meet each other's requirements (see the file's notes)
    sb3, gymnasium = _release(floors["stable-baselines3"], 2), _release(floors["gymnasium"], 1)
    assert gymnasium < (1,) or sb3 >= (2, 4), "SB3 supports Gymnasium 1.x from 2.4"
    assert _release(pins["numpy"], 1) < (2,), "SB3 2.4 (the floor) needs numpy < 2"
    assert _release(build["setuptools"], 3) >= (77, 0, 3), "PEP 639 licences need setuptools 77"


def test_installed_versions_meet_the_floors():
    from importlib.metadata import version

    for name, floor in _floors(_pyproject()["project"]["dependencies"]).items():
        parts = len(floor.split("."))
        installed = version(name).split("+")[0]
        assert _release(installed, parts) >= _release(floor, parts), f"{name} {installed} < {floor}"


def test_package_metadata_licence_and_type_hints():
    project = _pyproject()["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    assert "MIT License" in (ROOT / "LICENSE").read_text()
    assert not any("License ::" in c for c in project.get("classifiers", []))  # PEP 639
    for package in ("exo_envs", "acstate_wrapper"):
        assert (ROOT / package / "py.typed").is_file()
    assert _pyproject()["tool"]["setuptools"]["package-data"]["*"] == ["py.typed"]
    assert "minari" in " ".join(_pyproject()["project"]["optional-dependencies"]["test"])


def test_importing_and_plotting_keep_the_matplotlib_backend():
    import subprocess
    import sys

    code = (
        "import matplotlib; matplotlib.use('svg'); import sys, tempfile, numpy as np\n"
        "import acstate_wrapper.jobs.discover, acstate_wrapper.jobs.plots as plots\n"
        "plots.plot_cooccurrence(np.eye(3), tempfile.mkdtemp() + '/c.png')\n"
        "print(matplotlib.get_backend(), 'matplotlib.pyplot' in sys.modules)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["svg", "False"]


# ---------------------------------------------------------------- human play
ENV_IDS = sorted(env_id for env_id in gym.registry if env_id.startswith("ExoEnvs/"))
SMALL = {"NineMaze": MAZE_KWARGS, "DistractorArm": {"image_size": 64}}


def _small(env_id: str) -> dict:
    family = env_id.split("/")[1].split("-")[0].removesuffix("Goal")
    return SMALL.get(family, {"view_size": 24} if "House" in env_id else {})


@pytest.fixture
def headless(monkeypatch):
    """pygame without a screen; any window opened is closed afterwards."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    yield pygame
    pygame.quit()


def _window(pygame) -> np.ndarray:
    return pygame.surfarray.array3d(pygame.display.get_surface()).transpose(1, 0, 2)


@pytest.mark.parametrize("env_id", ["ExoEnvs/NineMaze-v0", "ExoEnvs/DistractorArm-v0"])
def test_human_mode_draws_each_reset_and_step(env_id, headless):
    env = gym.make(env_id, render_mode="human", **_small(env_id))
    env.unwrapped.metadata = {**env.unwrapped.metadata, "render_fps": 1000}
    twin = gym.make(env_id, render_mode="rgb_array", **_small(env_id))
    env.reset(seed=1)
    twin.reset(seed=1)
    for action in [None, 3, 1, 2]:
        if action is not None:
            env.step(action)
            twin.step(action)
        frame = twin.render()
        scale = env.unwrapped._viewer.scale
        expected = np.repeat(np.repeat(frame, scale, axis=0), scale, axis=1)
        assert np.array_equal(_window(headless), expected), f"window after action {action}"
    assert env.render() is None
    env.close()
    assert env.unwrapped._viewer is None


def test_human_mode_draws_once_per_step_through_super(headless, monkeypatch):
    from exo_envs.maze.env import NineMazeEnv
    from exo_envs.viewer import HumanViewer

    class Counting(NineMazeEnv):
        def step(self, action):
            return super().step(action)

    shown = []
    monkeypatch.setattr(HumanViewer, "show", lambda self, frame, fps: shown.append(frame))
    env = Counting(render_mode="human", **MAZE_KWARGS)
    env.reset(seed=0)
    env.step(0)
    env.step(1)
    assert len(shown) == 3
    quiet = Counting(render_mode="rgb_array", **MAZE_KWARGS)
    quiet.reset(seed=0)
    quiet.step(0)
    assert len(shown) == 3 and quiet._viewer is None


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_env_binds_a_key_to_every_action(env_id, headless):
    env = gym.make(env_id, **_small(env_id))
    keys = env.get_wrapper_attr("get_keys_to_action")()
    assert set(keys.values()) == set(range(int(env.action_space.n)))
    assert all(isinstance(k, tuple) and all(isinstance(c, int) for c in k) for k in keys)


def test_keys_1_to_9_are_the_first_nine_reset_actions(headless):
    env = gym.make("ExoEnvs/ResetMaze-v0", obs_type="grid", num_reset_actions=12)
    keys = env.get_wrapper_attr("get_keys_to_action")()
    assert set(keys.values()) == set(range(4 + 9))
    assert keys[(headless.K_1,)] == 4 and keys[(headless.K_9,)] == 12


def test_play_drives_the_env_with_gymnasium_play(headless, monkeypatch, capsys):
    from exo_envs.play import main, play

    pygame = headless
    script = [
        [pygame.event.Event(pygame.KEYDOWN, key=pygame.K_RIGHT)],
        [],
        [pygame.event.Event(pygame.KEYUP, key=pygame.K_RIGHT)],
        [pygame.event.Event(pygame.KEYDOWN, key=pygame.K_DOWN)],
        [pygame.event.Event(pygame.QUIT)],
    ]
    monkeypatch.setattr(pygame.event, "get", lambda: script.pop(0) if script else [])
    steps = []
    play(
        "ExoEnvs/NineMaze-v0",
        seed=0,
        fps=1000,
        env_kwargs={"tile_size": 8, "start": [0, 0]},
        callback=lambda obs, nxt, action, reward, term, trunc, info: steps.append(
            (action, info["endo_state"])
        ),
    )
    assert [a for a, _ in steps] == [3, 3, 1]  # right (held two frames), then down
    assert len({s for _, s in steps}) >= 2  # the agent moved
    out = capsys.readouterr().out
    assert "right = right, d" in out and "up = up, w" in out
    with pytest.raises(SystemExit, match="not valid JSON"):
        main(["ExoEnvs/NineMaze-v0", "--env-kwargs", "{oops"])
    with pytest.raises(ValueError, match=r"zoom must be >= 0\.1"):
        play("ExoEnvs/NineMaze-v0", zoom=0.0)


def test_human_env_pickles_and_keeps_drawing(headless, monkeypatch):
    import pickle

    from exo_envs.viewer import HumanViewer

    shown = []
    monkeypatch.setattr(HumanViewer, "show", lambda self, frame, fps: shown.append(frame))
    env = gym.make(MAZE, render_mode="human", **MAZE_KWARGS).unwrapped
    env.reset(seed=0)
    copy = pickle.loads(pickle.dumps(env))
    copy.step(0)
    assert len(shown) == 2 and copy._viewer is not None


# ---------------------------------------------------------------- Minari datasets
@pytest.fixture
def minari(monkeypatch, tmp_path):
    """Minari with its dataset root in a temporary folder."""
    module = pytest.importorskip("minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return module


def _pixel_trajectory(steps: int, seed: int = 0):
    from acstate_wrapper.data import collect_random

    env = gym.make(MAZE, tile_size=32, num_exo=2, max_episode_steps=25)
    # one seed per run: episodes of exactly 25 steps, no part of the run cut short
    return env, collect_random(env, steps, seed=seed, progress=False, reseed=False)


def test_minari_round_trip_is_lossless_for_images(minari, tmp_path):
    from acstate_wrapper.data import Trajectory, eligible_steps

    env, trajectory = _pixel_trajectory(125)  # 5 episodes of 25 steps, then a reset
    dataset = trajectory.to_minari("exo/ninemaze/random-v0", env=env)
    assert dataset.storage.jpeg_encoding is False
    assert dataset.total_episodes == 5 and dataset.total_steps == 125 - 5  # ends not kept
    from minari.dataset.minari_storage import is_image_space

    assert is_image_space(dataset.observation_space)  # Minari would JPEG-encode by default
    assert dataset.recover_environment().spec.id == MAZE
    for source in ("exo/ninemaze/random-v0", tmp_path / "minari/exo/ninemaze/random-v0", dataset):
        back = Trajectory.from_minari(source)
        n = len(back.observations)
        assert n == len(trajectory.observations) - 1  # a lone last reset observation has no action
        assert back.observations.dtype == np.uint8
        assert np.array_equal(back.observations, trajectory.observations[:n])
        assert np.array_equal(back.endo_states, trajectory.endo_states[:n])
        assert np.array_equal(back.exo_states, trajectory.exo_states[:n])
        assert np.array_equal(back.horizon, trajectory.horizon[: n - 1])
        kept = eligible_steps(back)
        assert np.array_equal(kept, eligible_steps(trajectory.slice(0, n - 1)))
        assert np.array_equal(back.actions[kept], trajectory.actions[kept])


def test_minari_jpeg_datasets_warn_and_non_discrete_ones_are_refused(minari):
    from minari.data_collector import EpisodeBuffer

    from acstate_wrapper.data import Trajectory

    env, trajectory = _pixel_trajectory(24)
    episode = {
        "observations": trajectory.observations[:25],
        "actions": trajectory.actions[:24],
        "rewards": np.zeros(24),
        "terminations": np.zeros(24, bool),
        "truncations": np.eye(1, 24, 23, dtype=bool)[0],
    }
    with pytest.warns(UserWarning):  # Minari's own metadata recommendations
        minari.create_dataset_from_buffers("exo/jpeg-v0", [EpisodeBuffer(**episode)], env=env)
    with pytest.warns(UserWarning, match="JPEG-encoded"):
        lossy = Trajectory.from_minari("exo/jpeg-v0")
    changed = np.mean(lossy.observations != trajectory.observations[:25])
    assert changed > 0.5  # why trajectory_to_minari turns JPEG off
    assert lossy.endo_states is None and lossy.random_mask.all()

    boxed = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    continuous = {**episode, "actions": np.zeros((24, 2), np.float32)}
    with pytest.warns(UserWarning):
        minari.create_dataset_from_buffers(
            "exo/box-v0", [EpisodeBuffer(**continuous)], env=env, action_space=boxed
        )
    with pytest.raises(TypeError, match="Discrete action space"):
        Trajectory.from_minari("exo/box-v0")
    with pytest.raises(FileNotFoundError, match="minari download"):
        Trajectory.from_minari("exo/none-v0")


def test_discovery_from_a_minari_dataset_matches_the_trajectory(minari):
    from acstate_wrapper.data import Trajectory, collect_random
    from acstate_wrapper.jobs.discover import score
    from acstate_wrapper.training.trainer import train

    env = gym.make(MAZE, **MAZE_KWARGS, max_episode_steps=60)
    trajectory = collect_random(env, 400, seed=0, progress=False)
    held_out = collect_random(gym.make(MAZE, **MAZE_KWARGS), 400, seed=7, progress=False)
    from_dataset = Trajectory.from_minari(trajectory.to_minari("exo/ninemaze/grid-v0", env=env))
    results = []
    for data in (trajectory, from_dataset):
        model = train(data, TINY, env.observation_space, progress=False).model
        held, _, _, codes = score(model, data, held_out, env)
        results.append((held.as_dict(), codes))
    assert results[0][0] == results[1][0]
    assert np.array_equal(results[0][1], results[1][1])


# ---------------------------------------------------------------- examples
def test_examples_tensorboard_flag(tmp_path):
    import importlib.util
    import subprocess
    import sys

    logs = tmp_path / "tb"
    done = subprocess.run(
        [sys.executable, "examples/dqn_arm.py", "--quick", "--out", str(tmp_path),
         "--tensorboard", str(logs)],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    if importlib.util.find_spec("tensorboard") is None:  # a clear error before any training
        assert done.returncode == 2 and "pip install tensorboard" in done.stderr
        assert not (tmp_path / "encoder_arm").exists()
    else:
        assert done.returncode == 0, done.stderr[-2000:]
        assert list(logs.rglob("events.out.tfevents.*"))
