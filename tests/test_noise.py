"""The noise wrappers of ``exo_envs.noise``: independence from the agent, determinism, errors."""

from __future__ import annotations

import pickle

import cv2
import gymnasium as gym
import numpy as np
import pytest

from exo_envs.noise import (
    Background,
    Camera,
    Lighting,
    Overlay,
    Panel,
    Pixels,
    Shift,
    add_noise,
)
from exo_envs.noise.background import modal_colour
from exo_envs.stock import GroundTruth


class SpyFrames(gym.Env):
    """A 48x48 frame that moves a white square by the action, recording every action."""

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(self, continuous: bool = False) -> None:
        self.observation_space = gym.spaces.Box(0, 255, (48, 48, 3), np.uint8)
        self.action_space = gym.spaces.Box(-1, 1, (1,)) if continuous else gym.spaces.Discrete(4)
        self.actions: list[int] = []
        self.cell = 0

    def _frame(self) -> np.ndarray:
        frame = np.full((48, 48, 3), 30, np.uint8)
        row, col = divmod(self.cell, 6)
        frame[row * 8 : row * 8 + 8, col * 8 : col * 8 + 8] = 255
        return frame

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.cell = 0
        return self._frame(), {"endo_state": self.cell}

    def step(self, action):
        self.actions.append(int(action))
        self.cell = (self.cell + int(action) + 1) % 36
        return self._frame(), 0.0, False, False, {"endo_state": self.cell}


KINDS = {
    "overlay": lambda env: Overlay(env, num_sprites=3),
    "lighting": lambda env: Lighting(env),
    "camera": lambda env: Camera(env, jitter=2, drift=3),
    "background": lambda env: Background(env),
    "panel": lambda env: Panel(env, copies=3),
    "shifted overlay": lambda env: Shift(Overlay(env), at_step=5, mode="move"),
}


def _rollout(make, seed: int, actions: list[int]):
    env = make(SpyFrames())
    frames, exo = [], []
    obs, info = env.reset(seed=seed)
    frames.append(obs)
    exo.append(info["exo_state"])
    for action in actions:
        obs, _, _, _, info = env.step(action)
        frames.append(obs)
        exo.append(info["exo_state"])
    return env, np.stack(frames), np.stack(exo)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_noise_does_not_depend_on_the_actions(kind):
    rng = np.random.default_rng(0)
    first, second = rng.integers(4, size=30).tolist(), rng.integers(4, size=30).tolist()
    assert first != second
    _, frames_a, exo_a = _rollout(KINDS[kind], 7, first)
    _, frames_b, exo_b = _rollout(KINDS[kind], 7, second)
    np.testing.assert_array_equal(exo_a, exo_b)
    # the noise over the frame is the same: where the agent's square is the same in
    # both runs (all but a few cells), the noisy pixels are equal
    base_a = np.stack(_clean_frames(first))
    base_b = np.stack(_clean_frames(second))
    same = (base_a == base_b).all(axis=-1)
    if kind == "panel":  # the copies' tiles are equal whatever the agent did
        np.testing.assert_array_equal(frames_a[:, :, 48:], frames_b[:, :, 48:])
        np.testing.assert_array_equal(frames_a[:, 48:, :48], frames_b[:, 48:, :48])
    elif kind != "camera":  # (the camera moves pixels across cells)
        np.testing.assert_array_equal(frames_a[same], frames_b[same])


def _clean_frames(actions: list[int]) -> list[np.ndarray]:
    env = SpyFrames()
    frames = [env.reset(seed=0)[0]]
    frames += [env.step(a)[0] for a in actions]
    return frames


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_noise_is_seeded_and_pickles(kind):
    actions = [1, 2, 3, 0] * 5
    env, frames_a, _ = _rollout(KINDS[kind], 3, actions)
    _, frames_b, _ = _rollout(KINDS[kind], 3, actions)
    _, frames_c, _ = _rollout(KINDS[kind], 4, actions)
    np.testing.assert_array_equal(frames_a, frames_b)
    assert not np.array_equal(frames_a, frames_c)
    clone = pickle.loads(pickle.dumps(env))
    for action in [0, 1, 2]:
        np.testing.assert_array_equal(env.step(action)[0], clone.step(action)[0])


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_the_noise_changes_the_frame_and_keeps_running_over_episode_ends(kind):
    env = KINDS[kind](SpyFrames())
    obs, _ = env.reset(seed=0)
    clean = SpyFrames().reset()[0]
    assert obs.shape[2] == 3 and not np.array_equal(obs, clean)
    exo_before = env.step(0)[4]["exo_state"]
    env.reset()  # an episode boundary: the noise is not restarted ...
    exo_after = env.step(0)[4]["exo_state"]
    assert not np.array_equal(exo_before, exo_after)  # ... it went on


def test_panel_never_steps_the_agent_env_with_a_copy_action():
    from acstate_wrapper.data import collect_random

    spy = SpyFrames()
    env = Panel(spy, copies=2)
    trajectory = collect_random(env, 200, seed=0, progress=False)
    assert spy.actions == trajectory.actions.tolist()
    copy_actions = env.copies[0].unwrapped.actions
    assert len(copy_actions) == 200
    # the copies' actions are not the agent's (the collect_random stream bug): agreement
    # at chance level, 1/4
    agreement = np.mean(np.array(copy_actions) == trajectory.actions)
    assert agreement < 0.4


def _sprite_colours(frame: np.ndarray) -> frozenset:
    """The colours of a :class:`SpyFrames` frame other than its floor and agent: the
    overlay's sprites."""
    plain = {(30, 30, 30), (255, 255, 255)}
    return frozenset(map(tuple, np.unique(frame.reshape(-1, 3), axis=0))) - plain


def test_collection_reseeds_each_part_of_a_run_so_noise_drawn_per_reset_varies():
    from acstate_wrapper.data import RESEEDED_RUNS, collect_random

    def episode_colours(reseed: bool) -> tuple[list[frozenset], np.ndarray]:
        env = Overlay(gym.wrappers.TimeLimit(SpyFrames(), max_episode_steps=10), num_sprites=2)
        steps = 20 * RESEEDED_RUNS  # parts of 20 steps: every second episode reseeded
        trajectory = collect_random(env, steps, seed=3, progress=False, reseed=reseed)
        return [
            _sprite_colours(frame)
            for frame in trajectory.observations[:-1:10]  # every episode's first frame
        ], trajectory.actions

    reseeded, actions = episode_colours(reseed=True)
    one_seed, same_actions = episode_colours(reseed=False)
    assert len(set(one_seed)) == 1  # the colours are drawn once per seeded reset ...
    assert reseeded[0::2] == reseeded[1::2]  # ... kept by an unseeded reset ...
    assert len(set(reseeded)) == RESEEDED_RUNS  # ... and drawn afresh for every part
    assert reseeded[0] == one_seed[0]  # the first part is the seed's own
    np.testing.assert_array_equal(actions, same_actions)  # the actions do not change
    assert episode_colours(reseed=True)[0] == reseeded  # and the seeds are the run's


def test_collection_cuts_an_episode_that_runs_past_its_part_so_the_noise_still_varies():
    from acstate_wrapper.data import PART_GRACE, RESEEDED_RUNS, collect_random

    env = Overlay(SpyFrames(), num_sprites=2)  # its episodes never end
    part = 40
    trajectory = collect_random(env, part * RESEEDED_RUNS, seed=3, progress=False)
    cuts = np.flatnonzero(trajectory.horizon == 0)  # each part's last step
    length = part + int(PART_GRACE * part)
    np.testing.assert_array_equal(cuts, np.arange(length, len(trajectory), length) - 1)
    assert trajectory.endo_states[cuts + 1].tolist() == [0] * len(cuts)  # a reset each
    colours = {_sprite_colours(frame) for frame in trajectory.observations[np.r_[0, cuts + 1]]}
    assert len(colours) == len(cuts) + 1  # every part draws its own colours
    one_seed = collect_random(env, part * RESEEDED_RUNS, seed=3, progress=False, reseed=False)
    assert (one_seed.horizon > 0).all()  # without reseeding the episode runs on


def test_shift_moves_changes_and_removes_the_noise():
    def after_shift(mode: str | None) -> np.ndarray:
        base = Overlay(SpyFrames(), num_sprites=4)
        env = base if mode is None else Shift(base, at_step=3, mode=mode)
        env.reset(seed=1)
        return np.stack([env.step(0)[0] for _ in range(4)])

    plain = after_shift(None)
    removed = after_shift("remove")
    np.testing.assert_array_equal(removed[:2], plain[:2])  # before the shift
    # removed: the frame is the env's own (the square moves one cell per step)
    env = SpyFrames()
    env.reset()
    own = np.stack([env.step(0)[0] for _ in range(4)])
    np.testing.assert_array_equal(removed[2:], own[2:])
    moved, changed = after_shift("move"), after_shift("change")
    for shifted in (moved, changed):
        np.testing.assert_array_equal(shifted[:2], plain[:2])
        assert not np.array_equal(shifted[2:], plain[2:])
    # moving mirrors the noise: the noisy pixels of the mirrored clean frame line up
    noise_plain = (plain[2] != own[2]).any(axis=-1)
    noise_moved = (moved[2] != own[2]).any(axis=-1)
    agent = (own[2] == 255).all(axis=-1)
    np.testing.assert_array_equal(
        noise_plain[:, ::-1] & ~agent & ~agent[:, ::-1], noise_moved & ~agent & ~agent[:, ::-1]
    )


def test_add_noise_composes_and_sums_the_exo_state():
    specs = [{"kind": "background"}, {"kind": "overlay", "num_sprites": 2}, {"kind": "lighting"}]
    env = add_noise(SpyFrames(), specs)
    _, info = env.reset(seed=0)
    assert info["exo_state"].shape == (1 + 4 + 4,)
    with pytest.raises(ValueError, match="'kind' one of"):
        add_noise(SpyFrames(), [{"kind": "snow"}])


# ------------------------------------------------------------ pixels and the cache
def test_pixels_cache_gives_the_rendered_frames_and_stays_bounded():
    def make(cache_bytes: int) -> Pixels:
        env = gym.make("CliffWalking-v1", render_mode="rgb_array")
        return Pixels(
            GroundTruth(env, state_fn=lambda e: e.unwrapped.s, num_states=48),
            size=32,
            cache_bytes=cache_bytes,
        )

    plain, cached = make(0), make(10 * 32 * 32 * 3)
    actions = np.random.default_rng(0).integers(4, size=150).tolist()
    frames = []
    for env in (plain, cached):
        obs, _ = env.reset(seed=0)
        run = [obs]
        for action in actions:
            obs, _, terminated, truncated, _ = env.step(action)
            run.append(obs)
            if terminated or truncated:
                run.append(env.reset()[0])
        frames.append(np.stack(run))
    np.testing.assert_array_equal(frames[0], frames[1])
    assert cached.max_cached == 10 and len(cached._cache) == 10
    assert cached.cache_hits > 0 and cached.cache_misses > 10


def test_pixels_cache_refuses_a_frame_that_shows_more_than_its_key():
    """CartPole's frame is keyed here by the cart's side alone: a later visit of a side
    draws another pole angle, and the cache says so instead of replaying the first."""
    side = GroundTruth(
        gym.make("CartPole-v1", render_mode="rgb_array"),
        state_fn=lambda e: int(e.unwrapped.state[0] > 0),
        num_states=2,
    )
    env = Pixels(side, size=32, cache_bytes=2**20)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"two different frames for info\['endo_state'\] = "):
        for _ in range(5):
            env.step(0)


def test_pixels_takes_images_from_observations_dicts_and_renders():
    minigrid = pytest.importorskip("minigrid")
    from minigrid.wrappers import RGBImgObsWrapper

    del minigrid
    dict_env = Pixels(RGBImgObsWrapper(gym.make("MiniGrid-Empty-5x5-v0")), size=(20, 30))
    assert dict_env.source == "dict" and dict_env.reset(seed=0)[0].shape == (20, 30, 3)
    image_env = Pixels(SpyFrames(), size=24)
    assert image_env.source == "observation" and image_env.reset()[0].shape == (24, 24, 3)
    render_env = Pixels(gym.make("CartPole-v1", render_mode="rgb_array"), size=24)
    assert render_env.source == "render"


# ------------------------------------------------------------ background video
def test_background_loops_a_video_file_behind_the_key_colour(tmp_path):
    path = str(tmp_path / "clip.avi")
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 10, (48, 48))
    for i in range(5):
        writer.write(np.full((48, 48, 3), 40 * (i + 1), np.uint8))
    writer.release()
    env = Background(SpyFrames(), video=path, loop_frames=8)
    assert env._file_video is not None and len(env._file_video) == 5
    obs, info = env.reset(seed=0)
    assert env.key_colour == (30, 30, 30)  # SpyFrames' background, found at reset
    seen = {int(info["exo_state"][0])}
    for _ in range(6):
        obs, _, _, _, info = env.step(0)
        seen.add(int(info["exo_state"][0]))
    assert seen == set(range(5))  # the loop went round
    assert (obs == 255).all(axis=-1).sum() == 64  # the agent's square is not keyed out
    colour, share = modal_colour(obs)
    assert share > 0.9 and colour != (30, 30, 30)


# ------------------------------------------------------------ bad input
def test_bad_inputs_raise_errors_that_name_the_fix(tmp_path):
    with pytest.raises(TypeError, match="render_mode='rgb_array'"):
        Pixels(gym.make("CartPole-v1"))
    with pytest.raises(TypeError, match="Pixels"):
        Overlay(gym.make("CartPole-v1"))
    with pytest.raises(TypeError, match="Discrete action space"):
        Panel(SpyFrames(continuous=True))
    with pytest.raises(ValueError, match="size must be >= 1"):
        Pixels(SpyFrames(), size=0)
    with pytest.raises(ValueError, match=r"size\[1\] must be >= 1"):
        Pixels(SpyFrames(), size=(48, -1))
    with pytest.raises(ValueError, match="num_sprites must be >= 1"):
        Overlay(SpyFrames(), num_sprites=0)
    with pytest.raises(ValueError, match="jitter \\+ drift"):
        Camera(SpyFrames(), jitter=20, drift=10)
    with pytest.raises(FileNotFoundError, match="video=None"):
        Background(SpyFrames(), video=str(tmp_path / "missing.mp4"))
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"not a video at all" * 100)
    with pytest.raises(ValueError, match="video=None"):
        Background(SpyFrames(), video=str(broken))
    with pytest.raises(ValueError, match="put it on top of the noise"):
        Shift(Pixels(SpyFrames()), at_step=3)
    with pytest.raises(ValueError, match="shift mode must be one of"):
        Overlay(SpyFrames()).set_shift("blur")
    text = GroundTruth(gym.make("CliffWalking-v1"), state_fn=lambda e: (0, e.unwrapped.s))
    with pytest.raises(TypeError, match="must return an int state id"):
        text.reset(seed=0)
    ranged = GroundTruth(gym.make("CliffWalking-v1"), state_fn=lambda e: 99, num_states=48)
    with pytest.raises(ValueError, match=r"outside \[0, 48\)"):
        ranged.reset(seed=0)
    plain = GroundTruth(gym.make("CliffWalking-v1"), state_fn=lambda e: int(e.unwrapped.s))
    with pytest.raises(ValueError, match="set_state="):
        plain.reset(seed=0, options={"endo_state": 3})
    with pytest.raises(KeyError, match="GroundTruth"):
        Pixels(gym.make("CartPole-v1", render_mode="rgb_array"), cache_bytes=10**6).reset()


def test_a_user_stack_reaches_its_ground_truth_through_the_wrappers():
    stock = gym.make("CliffWalking-v1", render_mode="rgb_array")
    moves = stock.unwrapped.P  # deterministic: one outcome per (state, action)
    truth = GroundTruth(
        stock,
        state_fn=lambda e: e.unwrapped.s,
        num_states=48,
        transition=lambda s, a: int(moves[s][a][0][1]),
    )
    env = Lighting(Overlay(Pixels(truth, size=24, cache_bytes=2**20)))
    _, info = env.reset(seed=0)
    assert info["endo_state"] == 36 and env.get_wrapper_attr("num_endo_states") == 48
    table = env.get_wrapper_attr("endo_transition_table")()
    assert table.shape == (48, 4) and table[36, 0] == 24  # up from the start
