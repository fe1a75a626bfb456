"""The distractor arm: grid dynamics and walls, the one-step-inverse counterexample,
exogenous distractors, the distribution shift, rendering and bad input."""

from __future__ import annotations

import itertools

import cv2
import gymnasium as gym
import numpy as np
import pytest

import exo_envs  # noqa: F401  (registers the ids)
from exo_envs.arm.distractors import DISTRACTORS, TV
from exo_envs.arm.env import (
    FORWARD,
    LEFT,
    MIDDLE_ROW,
    NUM_CELLS,
    REVERSE,
    RIGHT,
    STAY,
    WALLS,
    DistractorArmEnv,
    changing_pixel_fraction,
    transition_table,
)
from exo_envs.arm.render import EFFECTOR_HEIGHT, ArmKinematics, cell_centre

SMALL = {"image_size": 64}
OBJECTS = [name for name, cls in DISTRACTORS.items() if not cls.camera_effect]


# ---------------------------------------------------------------- dynamics and walls
def test_walls_behave_as_documented():
    table = transition_table()
    # the middle row: sideways moves hit a wall (or the grid's edge) and stay put
    for cell in MIDDLE_ROW:
        assert table[cell, LEFT] == table[cell, RIGHT] == table[cell, STAY] == cell
    assert table[3, FORWARD] == 6 and table[3, REVERSE] == 0
    assert table[4, FORWARD] == 7 and table[4, REVERSE] == 1
    # the back and front rows are open
    assert [table[c, RIGHT] for c in (0, 1, 6, 7)] == [1, 2, 7, 8]
    assert [table[c, LEFT] for c in (1, 2, 7, 8)] == [0, 1, 6, 7]
    # off the grid leaves the arm in place
    assert table[0, REVERSE] == 0 and table[0, LEFT] == 0 and table[8, FORWARD] == 8
    assert table[2, RIGHT] == 2 and table[6, LEFT] == 6
    assert set(WALLS) == {(3, 4), (4, 5)}
    # without walls the middle row is open too
    assert transition_table(walls=())[3, RIGHT] == 4


def test_ground_truth_on_the_unwrapped_env():
    env = gym.make("ExoEnvs/DistractorArmSmall-v0").unwrapped
    assert env.num_endo_states == 9
    np.testing.assert_array_equal(env.endo_transition_table(), transition_table())
    assert env.reachable_endo_states() == list(range(9))
    assert env.action_names() == ["forward", "reverse", "left", "right", "stay"]


def _inverse_accuracy(table: np.ndarray, merge: dict[int, int], k: int) -> float:
    """Bayes accuracy of predicting the first of ``k`` uniform random actions from
    ``(f(s_t), f(s_t+k))``, every start cell equally likely, with ``f`` = ``merge``."""
    counts: dict[tuple[int, int], np.ndarray] = {}
    n_actions = table.shape[1]
    for start in range(NUM_CELLS):
        for actions in itertools.product(range(n_actions), repeat=k):
            cell = start
            for action in actions:
                cell = table[cell, action]
            key = (merge.get(start, start), merge.get(int(cell), int(cell)))
            counts.setdefault(key, np.zeros(n_actions))[actions[0]] += 1
    total = sum(c.sum() for c in counts.values())
    return sum(c.max() for c in counts.values()) / total


MERGED_MIDDLE = {cell: MIDDLE_ROW[0] for cell in MIDDLE_ROW}


def test_one_step_inverse_merges_the_middle_row_without_loss():
    table = transition_table()
    exact = _inverse_accuracy(table, {}, k=1)
    assert _inverse_accuracy(table, MERGED_MIDDLE, k=1) == pytest.approx(exact)


def test_multi_step_inverse_cannot_merge_the_middle_row():
    table = transition_table()
    assert _inverse_accuracy(table, MERGED_MIDDLE, k=2) < _inverse_accuracy(table, {}, k=2) - 0.01


def test_without_the_walls_the_merge_would_cost_one_step_accuracy():
    open_table = transition_table(walls=())
    merged = _inverse_accuracy(open_table, MERGED_MIDDLE, k=1)
    assert merged < _inverse_accuracy(open_table, {}, k=1) - 0.01


def test_inverse_kinematics_reaches_every_cell_centre_at_constant_height():
    arm = ArmKinematics()
    for cell in range(NUM_CELLS):
        target = cell_centre(*divmod(cell, 3))
        joints = arm.joint_positions(arm.joint_angles(target))
        np.testing.assert_allclose(joints[-1], target, atol=1e-9)
        assert joints[-1][2] == pytest.approx(EFFECTOR_HEIGHT)
    with pytest.raises(ValueError, match="out of the arm's reach"):
        arm.joint_angles(np.array([0.0, 0.0, EFFECTOR_HEIGHT]))


# ---------------------------------------------------------------- exogenous noise
def test_stay_keeps_the_endogenous_state_while_pixels_keep_changing():
    env = gym.make("ExoEnvs/DistractorArmSmall-v0")
    obs, info = env.reset(seed=0)
    cell = info["endo_state"]
    for _ in range(40):
        new_obs, _, _, _, info = env.step(STAY)
        assert info["endo_state"] == cell
        assert not np.array_equal(new_obs, obs)
        obs = new_obs


def test_same_actions_different_distractor_seeds():
    actions = np.random.default_rng(7).integers(5, size=40).tolist()

    def rollout(seed: int) -> tuple[list[int], list[np.ndarray]]:
        env = gym.make("ExoEnvs/DistractorArmSmall-v0", start=4)
        obs, info = env.reset(seed=seed)
        cells, frames = [info["endo_state"]], [obs]
        for action in actions:
            obs, _, _, _, info = env.step(action)
            cells.append(info["endo_state"])
            frames.append(obs)
        return cells, frames

    (cells_a, frames_a), (cells_b, frames_b) = rollout(0), rollout(1)
    assert cells_a == cells_b
    assert all(not np.array_equal(a, b) for a, b in zip(frames_a, frames_b, strict=True))


def test_without_distractors_the_frame_depends_on_the_cell_only():
    env = DistractorArmEnv(distractors=[], start=0, **SMALL)
    first, info = env.reset(seed=0)
    assert info["exo_state"].shape == (0,)
    for _ in range(5):
        obs, *_ = env.step(STAY)
        np.testing.assert_array_equal(obs, first)
    obs, *_ = env.step(RIGHT)
    assert not np.array_equal(obs, first)


@pytest.mark.parametrize("name", list(DISTRACTORS))
def test_each_distractor_alone_changes_the_front_view(name):
    assert changing_pixel_fraction(steps=30, distractors=[name], **SMALL) > 0.005


def test_distractors_cover_a_large_part_of_the_frame():
    assert changing_pixel_fraction(steps=100, **SMALL) > 0.9
    assert changing_pixel_fraction(steps=100, distractors=OBJECTS, **SMALL) > 0.35


def test_exo_state_is_the_distractor_phases():
    env = DistractorArmEnv(**SMALL)
    _, info = env.reset(seed=0)
    expected = sum(len(d.phase()) for d in env.unwrapped.distractors)
    assert info["exo_state"].dtype == np.float64 and info["exo_state"].shape == (expected,)
    _, _, _, _, later = env.step(STAY)
    assert not np.array_equal(later["exo_state"], info["exo_state"])


def test_distractor_parameters_are_applied():
    env = DistractorArmEnv(
        distractors={"birds": {"count": 2}, "streamers": {"num_bulbs": 5}}, **SMALL
    )
    _, info = env.reset(seed=0)
    assert [d.name for d in env.distractors] == ["streamers", "birds"]
    assert info["exo_state"].shape == (5 + 2,)


def test_distractor_shift_moves_and_removes_distractors():
    shifted = DistractorArmEnv(distractor_shift_step=3, start=4, **SMALL)
    plain = DistractorArmEnv(start=4, **SMALL)
    for env in (shifted, plain):
        env.reset(seed=2)
    for step in range(1, 7):
        a, *_, info_a = shifted.step(STAY)
        b, *_, info_b = plain.step(STAY)
        assert info_a["distractors_shifted"] == (step >= 3)
        assert info_a["endo_state"] == info_b["endo_state"]
        np.testing.assert_array_equal(info_a["exo_state"], info_b["exo_state"])
        assert np.array_equal(a, b) == (step < 3)
    shifted.reset(seed=2)
    assert not shifted.step(STAY)[4]["distractors_shifted"]


# ---------------------------------------------------------------- rendering
@pytest.mark.parametrize(
    ("env_id", "kwargs", "shape"),
    [
        ("ExoEnvs/DistractorArm-v0", {}, (256, 256, 3)),
        ("ExoEnvs/DistractorArmSmall-v0", {}, (64, 64, 3)),
        ("ExoEnvs/DistractorArmSmall-v0", {"camera": "top"}, (64, 64, 3)),
        ("ExoEnvs/DistractorArmSmall-v0", {"camera": "both"}, (64, 128, 3)),
        ("ExoEnvs/DistractorArmSmall-v0", {"image_size": 96}, (96, 96, 3)),
    ],
)
def test_observation_shapes(env_id, kwargs, shape):
    env = gym.make(env_id, **kwargs)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.shape == shape and obs.shape == shape
    assert obs.dtype == np.uint8


@pytest.mark.parametrize("camera", ["front", "top"])
def test_every_cell_looks_different_at_64_pixels(camera):
    env = DistractorArmEnv(distractors=[], camera=camera, **SMALL)
    frames = [env.renderer.render(cell).astype(int) for cell in range(NUM_CELLS)]
    for a, b in itertools.combinations(frames, 2):
        # closest pair: cells 1 and 4 seen from above (about 25 pixels; 95 from the front)
        assert (np.abs(a - b).max(axis=2) > 30).sum() >= 20


def test_render_returns_the_observation():
    env = gym.make("ExoEnvs/DistractorArmSmall-v0", render_mode="rgb_array")
    env.reset(seed=0)
    obs, *_ = env.step(FORWARD)
    np.testing.assert_array_equal(env.render(), obs)


# ---------------------------------------------------------------- goal task
def test_goal_task_rewards_and_terminates_on_the_goal():
    env = gym.make("ExoEnvs/DistractorArmGoal-v0")
    for seed in range(5):
        _, info = env.reset(seed=seed)
        assert info["endo_state"] != 0
    env = gym.make("ExoEnvs/DistractorArmGoal-v0", start=4)
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(REVERSE)  # 4 -> 1
    assert (reward, terminated, info["is_success"]) == (0.0, False, False)
    _, reward, terminated, _, info = env.step(LEFT)  # 1 -> 0, the goal
    assert (reward, terminated, info["is_success"]) == (1.0, True, True)
    assert type(reward) is float and type(terminated) is bool
    assert env.spec.max_episode_steps == 50


# ---------------------------------------------------------------- videos
def _write_video(path, colours, size=(64, 48)) -> bool:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, size)
    if not writer.isOpened():
        return False
    for colour in colours:
        writer.write(np.full((size[1], size[0], 3), colour, dtype=np.uint8))
    writer.release()
    return True


def test_user_video_plays_and_loops(tmp_path):
    path = tmp_path / "clip.avi"
    colours = [(0, 0, 255), (0, 255, 0), (255, 0, 0)] * 2  # BGR: red, green, blue
    if not _write_video(path, colours):
        pytest.skip("this OpenCV build cannot write MJPG")
    env = DistractorArmEnv(distractors={"tv": {"video": str(path), "speed": 1}}, **SMALL)
    tv = env.distractors[0]
    assert len(tv.frames) == 6
    np.testing.assert_allclose(tv.frames[0].reshape(-1, 3).mean(axis=0), (255, 0, 0), atol=12)
    env.reset(seed=0)
    for _ in range(20):  # longer than the video: it loops
        env.step(STAY)
    assert 0 <= tv.phase()[0] < 6


def test_undecodable_video_falls_back_to_the_procedural_one(tmp_path):
    path = tmp_path / "broken.mp4"
    path.write_bytes(b"this is not a video" * 100)
    with pytest.warns(RuntimeWarning, match="procedural video"):
        env = DistractorArmEnv(distractors={"tv": {"video": str(path)}}, **SMALL)
    env.reset(seed=0)
    env.step(STAY)
    assert len(env.distractors[0].frames) == len(TV().frames)


def test_missing_video_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"'video'.*no video file"):
        DistractorArmEnv(distractors={"tv": {"video": str(tmp_path / "none.mp4")}}, **SMALL)


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"image_size": 0}, ValueError, r"image_size must be in \[32, 1024\]"),
        ({"image_size": -64}, ValueError, r"image_size must be in \[32, 1024\]"),
        ({"image_size": 16}, ValueError, r"image_size must be in \[32, 1024\]"),
        ({"image_size": 64.0}, TypeError, "image_size must be an int"),
        ({"camera": "side"}, ValueError, r"camera must be one of \('front', 'top', 'both'\)"),
        ({"distractors": ["tv", "disco"]}, ValueError, r"unknown distractor\(s\) \['disco'\]"),
        ({"distractors": "tv"}, TypeError, "distractors must be a list"),
        ({"distractors": {"tv": {"sped": 2}}}, ValueError, r"parameter\(s\) \['sped'\].*'tv'"),
        ({"distractors": {"lamp": {"glow": 2.0}}}, ValueError, r"'glow' must be in \[0.0, 1.0\]"),
        ({"distractors": {"birds": {"count": 2.5}}}, TypeError, "'count' must be an int"),
        ({"distractors": {"birds": 3}}, TypeError, r"distractors\['birds'\] must be a dict"),
        ({"distractor_shift_step": -1}, ValueError, "distractor_shift_step must be"),
        ({"start": 9}, ValueError, r"start must be a cell id in \[0, 9\)"),
        ({"goal": True}, ValueError, "goal must be a cell id"),
        ({"start": 3, "goal": 3}, ValueError, "start and goal must differ"),
    ],
)
def test_bad_arguments_raise_clear_errors(kwargs, error, match):
    with pytest.raises(error, match=match):
        DistractorArmEnv(**{**SMALL, **kwargs})
