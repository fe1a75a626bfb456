"""Maze layouts, dynamics and the multi-maze world's Ex-BMDP structure."""

from __future__ import annotations

from collections import deque

import gymnasium as gym
import numpy as np
import pytest

from exo_envs.grid import MOVE_DELTAS
from exo_envs.maze.env import MultiMazeEnv
from exo_envs.maze.layout import MazeLayout, four_rooms, nine_mazes


def bfs(env) -> set[int]:
    """Independent breadth-first search over the env's ``endo_transition``."""
    unwrapped = env.unwrapped
    start = unwrapped.endo_start_state
    seen, queue = {start}, deque([start])
    while queue:
        state = queue.popleft()
        for action in range(unwrapped.action_space.n):
            nxt = unwrapped.endo_transition(state, action)
            if nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    return seen


def test_reset_maze_has_exactly_68_reachable_states():
    env = gym.make("ExoEnvs/ResetMaze-v0")
    assert env.unwrapped.num_endo_states == 68
    assert len(bfs(env)) == 68
    assert env.unwrapped.reachable_endo_states() == sorted(bfs(env))


def test_four_rooms_matches_the_paper():
    layout = four_rooms()
    assert layout.shape == (11, 11)
    for door in ((5, 2), (2, 5), (5, 8), (8, 5)):
        assert layout.free[door]
    assert not layout.free[5, 1] and not layout.free[1, 5] and not layout.free[0, 3]
    assert layout.free.sum() == 68


def test_nine_mazes_are_fixed_distinct_and_connected():
    layouts = nine_mazes()
    assert len(layouts) == 9
    drawings = {layout.drawing() for layout in layouts}
    assert len(drawings) == 9
    for layout in layouts:
        assert layout.num_states == 36
        env = MultiMazeEnv(layout=layout.drawing().splitlines(), num_exo=0)
        assert len(bfs(env)) == 36
    # fixed: the same object twice gives the same layout
    assert [layout.drawing() for layout in nine_mazes()] == [lay.drawing() for lay in layouts]


def test_drawing_round_trip():
    for layout in [*nine_mazes(), four_rooms()]:
        again = MazeLayout.from_drawing(layout.drawing().splitlines())
        np.testing.assert_array_equal(again.transition_table(), layout.transition_table())


def test_thin_walls_block_moves():
    layout = MazeLayout.from_drawing(["+--+--+", "|  |  |", "+  +  +", "|     |", "+--+--+"])
    table = layout.transition_table()
    top_left, top_right = layout.state_of(0, 0), layout.state_of(0, 1)
    assert table[top_left, 3] == top_left  # wall between (0,0) and (0,1)
    assert table[layout.state_of(1, 0), 3] == layout.state_of(1, 1)
    assert table[top_right, 1] == layout.state_of(1, 1)


def test_moves_into_walls_are_noops_and_moves_follow_deltas():
    layout = four_rooms()
    table = layout.transition_table()
    for state, (row, col) in enumerate(layout.cells):
        for move, (dr, dc) in enumerate(MOVE_DELTAS):
            target = (row + dr, col + dc)
            if layout.free[target]:
                assert tuple(layout.cells[table[state, move]]) == target
            else:
                assert table[state, move] == state


def test_reset_actions_return_to_1_1():
    env = gym.make("ExoEnvs/ResetMaze-v0", obs_type="grid")
    env.reset(seed=0)
    for action in (3, 3, 1, 1):
        env.step(action)
    for reset_action in (4, 5):
        env.step(3)
        _, _, _, _, info = env.step(reset_action)
        assert info["agent_pos"] == (1, 1)
    assert env.action_space.n == 6
    assert env.unwrapped.action_names()[4:] == ["reset_0", "reset_1"]


def test_reset_option_places_the_agent_and_rejects_bad_states():
    env = gym.make("ExoEnvs/ResetMaze-v0", obs_type="grid")
    unwrapped = env.unwrapped
    for state in (0, 37, unwrapped.num_endo_states - 1):
        obs, info = env.reset(seed=1, options={"endo_state": state})
        assert info["endo_state"] == state
        row, col = unwrapped.cell_of(state)
        assert obs[row, col] == 2
    _, info = env.reset(seed=1)
    assert info["endo_state"] == unwrapped.endo_start_state  # the option does not stick
    with pytest.raises(ValueError, match=r"options\['endo_state'\] must be in \[0, 67\]"):
        env.reset(options={"endo_state": 68})
    with pytest.raises(TypeError, match="must be an integer"):
        env.reset(options={"endo_state": (1, 1)})


def test_exogenous_agents_ignore_the_controlled_action():
    """Same seed, different actions: the exogenous agents' paths are identical."""
    paths = []
    for action in (0, 3):
        env = gym.make("ExoEnvs/ResetMaze-v0", obs_type="grid")
        _, info = env.reset(seed=11)
        path = [info["exo_state"]]
        for _ in range(40):
            path.append(env.step(action)[4]["exo_state"])
        paths.append(np.stack(path))
    np.testing.assert_array_equal(paths[0], paths[1])
    assert len(np.unique(paths[0][:, 0])) > 3  # they do move


def test_exogenous_agents_move_before_the_observation_is_rendered():
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid")
    env.reset(seed=2)
    for _ in range(10):
        obs, _, _, _, info = env.step(0)
        rendered = MultiMazeEnv(obs_type="grid")
        rendered._states[:] = [info["endo_state"], *info["exo_state"]]
        np.testing.assert_array_equal(obs, rendered._observation())


def test_grid_and_pixel_observations_agree_on_positions():
    grid_env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid")
    pixel_env = gym.make("ExoEnvs/NineMaze-v0", obs_type="pixels", tile_size=48)
    grid, info = grid_env.reset(seed=9)
    pixels, pinfo = pixel_env.reset(seed=9)
    assert info["endo_state"] == pinfo["endo_state"]
    row, col = info["agent_pos"]
    assert grid[row, col] == 2 and (grid[:, :6] == 2).sum() == 1
    assert (grid == 2).sum() == 9
    assert pixels.shape == (48, 48 * 9, 3)


def test_goal_task_terminates_with_success():
    env = gym.make("ExoEnvs/NineMazeGoal-v0", obs_type="grid")
    env.reset(seed=0)
    unwrapped = env.unwrapped
    goal = unwrapped.layouts[0].state_of(5, 5)
    # walk the shortest path found by BFS over endo_transition
    parents = {unwrapped.endo_start_state: None}
    queue = deque([unwrapped.endo_start_state])
    while queue:
        state = queue.popleft()
        for action in range(4):
            nxt = unwrapped.endo_transition(state, action)
            if nxt not in parents:
                parents[nxt] = (state, action)
                queue.append(nxt)
    plan, state = [], goal
    while parents[state] is not None:
        state, action = parents[state]
        plan.append(action)
    for i, action in enumerate(reversed(plan)):
        _, reward, terminated, truncated, info = env.step(action)
        last = i == len(plan) - 1
        assert terminated is last and reward == (1.0 if last else 0.0)
        assert info["is_success"] is last and truncated is False


def test_goal_task_truncates_at_max_episode_steps():
    env = gym.make("ExoEnvs/NineMazeGoal-v0", obs_type="grid", max_episode_steps=5)
    env.reset(seed=0)
    results = [env.step(0) for _ in range(5)]
    assert results[-1][3] is True


def test_random_start_avoids_the_goal():
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", goal=(0, 0))
    for seed in range(30):
        assert env.reset(seed=seed)[1]["agent_pos"] != (0, 0)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"obs_type": "rgb"}, ValueError, "obs_type must be one of"),
        ({"num_exo": -1}, ValueError, r"num_exo must be in \[0, 1024\]"),
        ({"num_exo": 1.5}, TypeError, "num_exo must be an integer"),
        ({"goal": (0, 5)}, ValueError, r"goal=\(0, 5\).*not a free cell"),
        ({"start": (20, 20)}, ValueError, "start=.*not a free cell"),
        ({"layout": "spiral"}, ValueError, "unknown layout 'spiral'"),
        ({"layout": ["###", "###"]}, ValueError, "has no free cell"),
        ({"layout": ["#.#", "##"]}, ValueError, "equal length"),
        ({"tile_size": 4}, ValueError, "tile_size must be at least"),
        ({"goal": (1,)}, TypeError, "goal must be a"),
    ],
)
def test_bad_constructor_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        MultiMazeEnv(**{"layout": "four_rooms", **kwargs})


def test_no_exogenous_mazes():
    env = gym.make("ExoEnvs/ResetMaze-v0", num_exo=0, obs_type="grid")
    obs, info = env.reset(seed=0)
    assert obs.shape == (11, 11) and info["exo_state"].shape == (0,)
    env.step(1)
