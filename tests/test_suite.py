"""The registered suite of stock envs with exogenous noise (``exo_envs/suite.py``).

``tests/test_envs.py`` runs both env checkers, seeded rollouts, pickling, ``to_json``,
both render modes, ``SyncVectorEnv``, a PPO smoke run, ``endo_transition`` against
stepping and the action errors on every ``ExoEnvs/`` id, these included; this file checks
what is particular to the suite: the ground truth against the stock env's own state, that
the frames show it, the frame cache, and the noise's independence from the actions.
"""

from __future__ import annotations

import os
import runpy
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import exo_envs
from exo_envs.stock.env import StockExoEnv, make_base
from exo_envs.suite import STOCK, SUITE_SPECS

pytest.importorskip("minigrid")

SUITE_IDS = sorted(SUITE_SPECS)
STOCK_IDS = sorted(set(STOCK.values()))


def _walk(env: gym.Env, steps: int, seed: int = 0):
    """(frames, endo states, infos) of a uniformly random walk, resets included."""
    rng = np.random.default_rng(seed + 1)
    obs, info = env.reset(seed=seed)
    frames, endo, infos = [obs], [info["endo_state"]], [info]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        if terminated or truncated:
            obs, info = env.reset()
        frames.append(obs)
        endo.append(info["endo_state"])
        infos.append(info)
    return np.stack(frames), np.array(endo), infos


def test_the_suite_is_registered_with_enough_envs():
    assert set(SUITE_IDS) <= set(gym.registry) and set(SUITE_IDS) <= set(exo_envs.ENV_SPECS)
    families = {STOCK[name].split("-")[0].rstrip("8x") for name in STOCK}
    assert len(SUITE_IDS) >= 6 and {"MiniGrid", "FrozenLake", "CliffWalking", "Taxi"} <= families
    sizes = {gym.make(i).unwrapped.num_endo_states for i in SUITE_IDS if "MiniGrid" in i}
    assert max(sizes) >= 500  # MiniGrid up to hundreds of states
    for env_id in SUITE_IDS:
        assert gym.spec(env_id).kwargs["size"] == 48


@pytest.mark.parametrize("stock", STOCK_IDS)
def test_equal_ground_truth_gives_equal_frames_and_distinct_states_distinct_ones(stock):
    base = make_base(stock, None, 48, cache_bytes=0, layout_seed=0)
    frames, endo, _ = _walk(base, 150)
    first: dict[int, np.ndarray] = {}
    for frame, state in zip(frames, endo, strict=True):
        first.setdefault(int(state), frame)
        np.testing.assert_array_equal(frame, first[int(state)])
    distinct = {frame.tobytes() for frame in first.values()}
    assert len(distinct) == len(first) > 5


def test_taxi_stock_renderer_draws_the_last_move_so_the_suite_draws_one_way():
    """Measured: with the stock renderer, frames of one Taxi state differ at 48x48 (83 of
    the 151 frames of this walk differ from their state's first frame; 0 drawn one way)."""

    def mismatches(canonical: bool) -> int:
        base = make_base("Taxi-v4", None, 48, cache_bytes=0, layout_seed=0, canonical=canonical)
        frames, endo, _ = _walk(base, 150)
        first = [int(np.flatnonzero(endo == state)[0]) for state in endo]
        return sum(not np.array_equal(frames[i], frames[j]) for i, j in enumerate(first))

    assert mismatches(canonical=False) > 40 and mismatches(canonical=True) == 0


def test_taxi_destination_is_exogenous_and_drawn():
    """Taxi's ``s`` holds the destination, which no action changes: the ground truth is
    the cab's cell and the passenger's place, ``s // 4``; the frame still shows the
    destination, so the cache is keyed by the whole ``s``."""
    from exo_envs.stock.toy_text import without_destination

    env = gym.make("ExoEnvs/TaxiOverlay-v0", noise=[])
    truth = env.unwrapped
    assert truth.num_endo_states == 125
    frames = {}
    for destination in range(4):  # one cab cell and passenger place, each destination
        obs, info = env.reset(seed=0, options={"endo_state": 2})
        truth.adapter.env.unwrapped.s = 2 * 4 + destination
        obs, _, _, _, info = env.step(1)  # north from row 0: the cab stays
        assert info["endo_state"] == truth.endo_transition(2, 1) == 2
        frames[info["frame_state"]] = obs
    assert len(frames) == 4 and len({frame.tobytes() for frame in frames.values()}) == 4
    table = np.zeros((500, 6), np.int64)  # a "destination" that follows the actions
    table[:, 0] = np.arange(500) ^ 1
    with pytest.raises(ValueError, match="destination is not exogenous"):
        without_destination(table)


@pytest.mark.parametrize("stock", ["FrozenLake-v1", "CliffWalking-v1", "Taxi-v4"])
def test_toy_text_frames_are_the_stock_renderer_s_frames(stock):
    from exo_envs.noise.pixels import to_rgb

    cached = make_base(stock, None, 48, cache_bytes=2**20, layout_seed=0, canonical=False)
    kwargs = {"is_slippery": False} if "Taxi" not in stock else {}
    reference = gym.make(stock, render_mode="rgb_array", **kwargs)
    rng = np.random.default_rng(0)
    obs, info = cached.reset(seed=0)
    reference.reset(seed=0)
    for _ in range(80):
        assert info["frame_state"] == reference.unwrapped.s
        np.testing.assert_array_equal(obs, to_rgb(reference.render(), (48, 48)))
        action = int(rng.integers(cached.action_space.n))
        if "Taxi" in stock and cached.cache_hits:  # it draws the last move: refused
            with pytest.raises(ValueError, match=r"two different frames.*frame_state"):
                for _ in range(200):
                    cached.step(int(rng.integers(cached.action_space.n)))
            return
        obs, _, terminated, truncated, info = cached.step(action)
        reference.step(action)
        if terminated or truncated:
            obs, info = cached.reset(seed=1)
            reference.reset(seed=1)
    assert cached.cache_hits > 0


@pytest.mark.parametrize("stock", [s for s in STOCK_IDS if s.startswith("MiniGrid")])
def test_minigrid_ground_truth_is_the_env_s_own_state(stock):
    base = make_base(stock, None, 48, cache_bytes=2**20, layout_seed=0)
    adapter = base.env
    uncached = make_base(stock, None, 48, cache_bytes=0, layout_seed=0)
    rng = np.random.default_rng(0)
    obs, info = base.reset(seed=0)
    uncached.reset(seed=0)
    for _ in range(150):
        u = adapter.env.unwrapped
        described = adapter.describe(info["endo_state"])
        assert described == adapter.live_description()
        assert described["agent_pos"] == tuple(int(v) for v in u.agent_pos)
        assert described["agent_dir"] == u.agent_dir
        carried = None if u.carrying is None else tuple(int(v) for v in u.carrying.encode())
        assert described["carrying"] == carried
        action = int(rng.integers(base.action_space.n))
        obs, _, terminated, truncated, info = base.step(action)
        plain = uncached.step(action)[0]
        np.testing.assert_array_equal(obs, plain)  # the cache gives the rendered frames
        if terminated or truncated:
            obs, info = base.reset()
            uncached.reset()
    table = adapter.endo_transition_table()
    assert table.shape == (adapter.num_endo_states, 7) and table.min() >= 0


def test_doorkey_states_hold_the_key_and_the_door():
    base = make_base("MiniGrid-DoorKey-5x5-v0", None, 48, cache_bytes=0, layout_seed=0)
    adapter = base.env
    descriptions = [adapter.describe(s) for s in range(adapter.num_endo_states)]
    assert {d["doors"][0][2] for d in descriptions} == {0, 1, 2}  # open, closed, locked
    assert any(d["carrying"] is not None for d in descriptions)
    key_places = {tuple(d["objects"][0][:2]) for d in descriptions if d["objects"]}
    assert len(key_places) > 1  # the key can be dropped elsewhere


@pytest.mark.parametrize("env_id", ["ExoEnvs/TaxiPanel-v0", "ExoEnvs/MiniGridEmpty8x8Mixed-v0"])
def test_suite_noise_does_not_depend_on_the_actions(env_id):
    def exo(seed_actions: int) -> np.ndarray:
        env = gym.make(env_id)
        env.reset(seed=3)
        rng = np.random.default_rng(seed_actions)
        states = []
        for _ in range(40):
            _, _, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
            states.append(info["exo_state"])
            if terminated or truncated:
                env.reset()
        return np.stack(states)

    np.testing.assert_array_equal(exo(0), exo(1))


@pytest.mark.parametrize(
    "env_id", ["ExoEnvs/FrozenLakeOverlay-v0", "ExoEnvs/MiniGridDoorKey5x5Panel-v0"]
)
def test_reset_to_a_ground_truth_state(env_id):
    env = gym.make(env_id)
    frames, endo, _ = _walk(gym.make(env_id, noise=[]), 200)
    for state in np.unique(endo)[:5]:
        _, info = env.reset(seed=0, options={"endo_state": int(state)})
        assert info["endo_state"] == state
        clean, _ = gym.make(env_id, noise=[]).reset(seed=0, options={"endo_state": int(state)})
        np.testing.assert_array_equal(clean, frames[int(np.flatnonzero(endo == state)[0])])
    with pytest.raises(ValueError, match="endo_state"):
        env.reset(options={"endo_state": env.unwrapped.num_endo_states})


def test_jobs_find_the_ground_truth_on_the_unwrapped_env():
    from acstate_wrapper.data import collect_random
    from acstate_wrapper.metrics import evaluate_codes

    env = gym.make("ExoEnvs/CliffWalkingPanel-v0")
    trajectory = collect_random(env, 300, seed=0, progress=False)
    table = env.unwrapped.endo_transition_table()
    assert table.shape == (48, 4) and trajectory.endo_states is not None
    codes = trajectory.endo_states  # a perfect encoder scores 100%
    metrics = evaluate_codes(
        codes,
        trajectory.endo_states,
        codes,
        trajectory.endo_states,
        trajectory.actions,
        table,
        trajectory.horizon > 0,
    )
    assert metrics.accuracy == 1.0 and metrics.dynamics_error == 0.0


def test_minigrid_ids_name_the_extra_when_minigrid_is_missing(monkeypatch):
    monkeypatch.setitem(sys.modules, "minigrid", None)
    with pytest.raises(ImportError, match=r"minigrid extra: pip install \"acstate\[minigrid\]\""):
        gym.make("ExoEnvs/MiniGridEmpty8x8Overlay-v0")


def test_stock_env_bad_inputs_name_the_fix():
    with pytest.raises(ValueError, match="is_slippery=False"):
        StockExoEnv("FrozenLake-v1", stock_kwargs={"is_slippery": True})
    with pytest.raises(ValueError, match="fickle_passenger=False"):
        StockExoEnv("Taxi-v4", stock_kwargs={"fickle_passenger": True})
    # its obstacles move at random: refused as the reset enumerates the states, not at
    # some later step with "a state its enumeration does not hold"
    with pytest.raises(ValueError, match=r"Dynamic-Obstacles-5x5-v0 is stochastic .* action 0"):
        StockExoEnv("MiniGrid-Dynamic-Obstacles-5x5-v0").reset(seed=0)
    with pytest.raises(TypeError, match="GroundTruth"):
        StockExoEnv("CartPole-v1")
    with pytest.raises(ValueError, match="size must be >= 1"):
        StockExoEnv("CliffWalking-v1", size=0)
    with pytest.raises(ValueError, match=r"canonical must be one of \(True, False\), got None"):
        StockExoEnv("Taxi-v4", canonical=None)  # found by benchmarks/fuzz_checkpoints.py
    with pytest.raises(ValueError, match="pass cache_bytes=0"):
        StockExoEnv("Taxi-v4", canonical=False)
    assert StockExoEnv("Taxi-v4", canonical=False, cache_bytes=0).reset(seed=0)
    with pytest.raises(ValueError, match="MiB frames"):  # not a 54 PiB allocation
        StockExoEnv("FrozenLake-v1", size=142608121)


def test_discover_runs_and_scores_on_a_suite_env(tmp_path):
    from acstate_wrapper.jobs.discover import discover
    from acstate_wrapper.training.trainer import TrainConfig

    config = TrainConfig(steps=30, batch_size=32, eval_every=10, num_threads=1)
    _, report = discover(  # small frames: a 96x96 panel trains for a minute on this machine
        "ExoEnvs/FrozenLakeOverlay-v0",
        samples=300,
        eval_samples=200,
        env_kwargs={"size": 24},
        config=config,
        out=tmp_path,
        progress=False,
    )
    assert 0.0 <= report.metrics.accuracy <= 1.0 and report.metrics.states_explored > 1
    assert (tmp_path / "metrics.json").exists() and (tmp_path / "cooccurrence.png").exists()


def test_opaque_sprites_hide_the_agent_in_some_frames():
    """What ``benchmarks/overlay_occlusion.py`` measures: with opaque sprites some frames
    show none of the agent (outside the Ex-BMDP model; the suite's are translucent)."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "overlay_occlusion.py"
    visible_fractions = runpy.run_path(str(path))["visible_fractions"]
    visible = visible_fractions("ExoEnvs/CliffWalkingOverlay-v0", 1000)
    assert len(visible) == 1000 and visible.min() >= 0.0 and visible.max() <= 1.0
    assert 0.0 < np.mean(visible == 0) < 0.2
    assert np.mean(visible == 1) > 0.5  # mostly the agent is in plain view


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_a_run_on_a_toy_text_env_stops_on_sigterm():
    """Gymnasium's toy-text renderers start SDL, whose own handler would swallow SIGTERM
    (`kill`, a scheduler's time limit): the process must still end on it."""
    script = (
        "import time, gymnasium as gym, exo_envs\n"
        "env = gym.make('ExoEnvs/FrozenLakeOverlay-v0')\n"
        "env.reset(seed=0); env.step(0)\n"  # the frames are drawn: SDL has started
        "print('rendered', flush=True)\n"
        "time.sleep(60)\n"
    )
    environment = {k: v for k, v in os.environ.items() if k != "SDL_NO_SIGNAL_HANDLERS"}
    environment["SDL_VIDEODRIVER"] = "dummy"
    child = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=environment
    )
    try:
        assert child.stdout.readline().strip() == "rendered"
        child.send_signal(signal.SIGTERM)
        assert child.wait(timeout=20) == -signal.SIGTERM
    finally:
        child.kill()
        child.wait()
