"""House navigation: layout generation, navigation graph, panoramas and the Ex-BMDP split."""

from __future__ import annotations

import warnings
from collections import deque

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import exo_envs  # noqa: F401  (registers the ids)
from exo_envs.house import env as house
from exo_envs.house.env import NUM_ELEVATIONS, NUM_VIEWS, HouseNavEnv, tile_views
from exo_envs.house.layout import MOVE_NAMES, HouseLayout, generate_house

TWO_ROOMS = [
    "#########",
    "#aaa#bbb#",
    "#aAa*bBb#",
    "#a1a#bbb#",
    "#########",
]


@pytest.fixture(scope="module")
def env() -> HouseNavEnv:
    return gym.make("ExoEnvs/HouseNav-v0").unwrapped


def bfs(table: np.ndarray, start: int) -> set[int]:
    seen, queue = {start}, deque([start])
    while queue:
        for nxt in table[queue.popleft()].tolist():
            if nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    return seen


def test_default_house_is_modest_and_registered(env):
    assert 20 <= env.num_endo_states <= 40
    assert env.observation_space.shape == (NUM_VIEWS, 32, 32, 3)
    assert env.action_names() == list(MOVE_NAMES)
    assert env.config_dict()["num_rooms"] == 5
    goal = gym.make("ExoEnvs/HouseNavGoal-v0").unwrapped
    assert goal.config.goal == env.num_endo_states - 1


def test_navigation_graph_is_connected_and_undirected(env):
    table = env.endo_transition_table()
    assert bfs(table, 0) == set(range(env.num_endo_states))
    assert env.reachable_endo_states() == list(range(env.num_endo_states))
    opposite = [1, 0, 3, 2]  # north<->south, west<->east
    for state in range(env.num_endo_states):
        for action, nxt in enumerate(table[state]):
            if nxt != state:
                assert table[nxt, opposite[action]] == state


def test_generated_house_is_fixed_by_its_seed():
    assert generate_house(4, seed=3).rows == generate_house(4, seed=3).rows
    assert generate_house(4, seed=3).rows != generate_house(4, seed=4).rows
    for num_rooms in (1, 3, 8):
        layout = generate_house(num_rooms, seed=1)
        assert set(np.unique(layout.region[layout.region > 0])) == set(range(1, num_rooms + 1))


def test_endo_transition_matches_stepping_for_every_pair(env):
    covered = np.zeros((env.num_endo_states, 4), dtype=bool)
    _, info = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for action in rng.integers(4, size=4000).tolist():
        state = info["endo_state"]
        _, _, _, _, info = env.step(action)
        assert info["endo_state"] == env.endo_transition(state, action)
        covered[state, action] = True
    assert covered.all()


def test_same_viewpoint_at_other_elevations_differs_only_in_pixels(env):
    obs_by_state: dict[tuple[int, int], np.ndarray] = {}
    _, info = env.reset(seed=2)
    for action in np.random.default_rng(2).integers(4, size=600).tolist():
        obs, _, _, _, info = env.step(action)
        key = (info["endo_state"], info["exo_state"])
        if key in obs_by_state:  # the observation is a function of the state
            np.testing.assert_array_equal(obs_by_state[key], obs)
        obs_by_state[key] = obs
    pairs = 0
    for (state, elevation), obs in obs_by_state.items():
        for other in range(elevation + 1, NUM_ELEVATIONS):
            if (state, other) in obs_by_state:
                pairs += 1
                differs = np.any(obs != obs_by_state[state, other], axis=(1, 2, 3))
                assert differs.all(), "the elevation must show in every view"
    assert pairs > 10


def test_panoramas_of_different_viewpoints_never_coincide(env):
    flat = env._panoramas.reshape(env.num_endo_states * NUM_ELEVATIONS, -1).astype(np.int16)
    viewpoint = np.repeat(np.arange(env.num_endo_states), NUM_ELEVATIONS)
    for i in range(len(flat)):
        other = viewpoint != viewpoint[i]
        gap = np.abs(flat[other] - flat[i]).mean(axis=1).min()
        assert gap > 1.0, f"viewpoint {viewpoint[i]} looks like another viewpoint"


def test_elevation_is_exogenous(env):
    def elevations(actions: list[int]) -> list[int]:
        _, info = env.reset(seed=9)
        seen = [info["exo_state"]]
        for action in actions:
            seen.append(env.step(action)[4]["exo_state"])
        return seen

    rng = np.random.default_rng(1)
    first = elevations(rng.integers(4, size=300).tolist())
    assert first == elevations(rng.integers(4, size=300).tolist())
    assert first == elevations([0] * 300)
    counts = np.bincount(first, minlength=NUM_ELEVATIONS)
    assert counts.min() > 60  # about uniform by default


@pytest.mark.parametrize(("stay", "check"), [(1.0, "constant"), (0.0, "changes")])
def test_elevation_stay_prob(stay, check):
    env = HouseNavEnv(num_rooms=1, view_size=8, elevation_stay_prob=stay)
    _, info = env.reset(seed=0)
    seen = [info["exo_state"]] + [env.step(0)[4]["exo_state"] for _ in range(200)]
    steps = np.diff(seen)
    if check == "constant":
        assert not steps.any()
    else:
        assert steps.all() and len(set(seen)) == NUM_ELEVATIONS


def test_tiled_layout_is_the_stack_side_by_side():
    stacked = HouseNavEnv(num_rooms=2)
    tiled = HouseNavEnv(num_rooms=2, obs_layout="tiled", render_mode="rgb_array")
    assert tiled.observation_space.shape == (32, NUM_VIEWS * 32, 3)
    a, _ = stacked.reset(seed=4)
    b, _ = tiled.reset(seed=4)
    np.testing.assert_array_equal(b, np.concatenate(list(a), axis=1))
    np.testing.assert_array_equal(tile_views(a), b)
    frame = tiled.render()
    assert frame.shape == (64, 6 * 32, 3)
    np.testing.assert_array_equal(frame[32:, :32], a[6])


def test_rendering_without_the_cache_matches_the_cache(monkeypatch):
    cached = HouseNavEnv(layout=TWO_ROOMS, view_size=12)
    monkeypatch.setattr(house, "CACHE_LIMIT_BYTES", 0)
    live = HouseNavEnv(layout=TWO_ROOMS, view_size=12)
    assert live._panoramas is None
    for viewpoint in range(cached.num_endo_states):
        for elevation in range(NUM_ELEVATIONS):
            np.testing.assert_array_equal(
                live.panorama(viewpoint, elevation), cached.panorama(viewpoint, elevation)
            )


def test_panorama_checks_its_arguments(env):
    assert env.panorama(0, 2).shape == (NUM_VIEWS, 32, 32, 3)
    with pytest.raises(ValueError, match=r"elevation in \[0, 3\)"):
        env.panorama(0, 3)
    with pytest.raises(ValueError, match=r"viewpoint in \[0, 34\)"):
        env.panorama(-1, 0)


def test_observations_are_copies(env):
    obs, _ = env.reset(seed=0)
    obs[:] = 0
    again, _ = env.reset(seed=0)
    assert again.any()


def test_custom_layout_and_goal_task():
    env = HouseNavEnv(layout=TWO_ROOMS, goal=2)
    assert env.num_endo_states == 3
    assert env.endo_transition_table().tolist() == [[0, 0, 0, 1], [1, 1, 0, 2], [2, 2, 1, 2]]
    for seed in range(5):
        _, info = env.reset(seed=seed)
        assert info["endo_state"] != 2
    env = HouseNavEnv(layout=TWO_ROOMS, start=0, goal=2)
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(3)
    assert (reward, terminated, info["is_success"], info["endo_state"]) == (0.0, False, False, 1)
    _, reward, terminated, _, info = env.step(3)
    assert (reward, terminated, info["is_success"], info["endo_state"]) == (1.0, True, True, 2)
    assert isinstance(reward, float) and isinstance(terminated, bool)


def test_default_stack_layout_passes_the_checkers():
    env = gym.make("ExoEnvs/HouseNav-v0", num_rooms=2, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=False)
    # the human mode cannot be rendered headless (tests/test_envs.py tests it)
    assert all("human rendering" in str(r.message) for r in records)
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        sb3_check_env(HouseNavEnv(num_rooms=2), warn=True)
    # SB3's only remark: a 4-D observation needs a custom policy (or obs_layout="tiled")
    assert all("unconventional shape" in str(r.message) for r in records)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"num_rooms": 0}, ValueError, r"num_rooms must be in \[1, 26\]"),
        ({"num_rooms": 27}, ValueError, "num_rooms must be in"),
        ({"num_rooms": 2.5}, TypeError, "num_rooms must be an integer"),
        ({"house_seed": "x"}, TypeError, "house_seed must be an integer"),
        ({"view_size": 4}, ValueError, r"view_size must be in \[8, 1024\]"),
        ({"view_size": 32.0}, TypeError, "view_size must be an int"),
        ({"obs_layout": "grid"}, ValueError, r"obs_layout must be one of \('stack', 'tiled'\)"),
        ({"elevation_stay_prob": 1.5}, ValueError, "elevation_stay_prob must be a probability"),
        ({"goal": 99}, ValueError, r"goal must be a viewpoint id in \[0, 34\)"),
        ({"start": -1}, ValueError, "start must be a viewpoint id"),
        ({"start": 3, "goal": 3}, ValueError, "start and goal must differ"),
        ({"layout": TWO_ROOMS, "num_rooms": 3}, ValueError, "either a custom layout"),
        ({"layout": ["#####", "#a#A#", "#####"][:0]}, ValueError, "at least one row"),
        ({"layout": ["####", "#aa#", "####"]}, ValueError, "no viewpoints"),
        ({"layout": ["#####", "#A#B#", "#####"]}, ValueError, "navigation graph is disconnected"),
        ({"layout": ["####", "#A?#", "####"]}, ValueError, "unknown characters"),
        ({"layout": ["####", "#A#", "####"]}, ValueError, "same length"),
        ({"layout": "#A#"}, TypeError, "list of strings"),
    ],
)
def test_bad_kwargs_raise_clear_errors(kwargs, error, match):
    with pytest.raises(error, match=match):
        HouseNavEnv(**kwargs)


def test_layout_from_rows_reads_rooms_corridors_and_furniture():
    layout = HouseLayout.from_rows(TWO_ROOMS)
    assert layout.viewpoints.tolist() == [[2, 2], [2, 4], [2, 6]]
    assert layout.region[tuple(layout.viewpoints.T)].tolist() == [1, 0, 2]  # a, corridor, b
    assert layout.furniture[3, 2] == 1 and layout.solid[3, 2]
