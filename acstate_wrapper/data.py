"""Trajectories: one long stream of observations and actions, and its training pairs.

AC-State learns from a single trajectory without resets ("you only live once"). A
:class:`Trajectory` keeps the observations compactly (their own dtype, usually
``uint8``), the actions, which actions were drawn uniformly at random (only those are
targets of the multi-step inverse loss) and, when the environment reports it, the
ground truth from ``info`` (used by metrics, never by the learner).

Example:
    >>> import gymnasium as gym, exo_envs
    >>> env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid")
    >>> traj = collect_random(env, 50, seed=0, progress=False)
    >>> len(traj), traj.observations.shape, traj.endo_states.shape
    (50, (51, 6, 54), (51,))
    >>> t, k = sample_pairs(traj, 8, max_k=5, rng=np.random.default_rng(0))
    >>> bool(((t + k) <= len(traj)).all() and (k >= 1).all() and (k <= 5).all())
    True
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from exo_envs.validation import check_int

FORMAT_VERSION = 1


@dataclass
class Trajectory:
    """One trajectory of ``T`` transitions: ``observations[t] --actions[t]--> observations[t+1]``.

    Attributes:
        observations: ``[T+1, *obs_shape]`` in the observation space's dtype.
        actions: ``int64[T]``.
        n_actions: size of the discrete action space.
        random_mask: ``bool[T]``, True where ``actions[t]`` was drawn uniformly at random;
            only those steps are multi-step inverse targets.
        horizon: ``int64[T]``, the largest ``k`` allowed from step ``t``: steps to the end of
            its segment (an env reset or a plan's end closes a segment). Pairs never cross.
        endo_states: ``int64[T+1]`` ground-truth endogenous states, or None.
        exo_states: ``[T+1, ...]`` ground-truth exogenous states, or None.
    """

    observations: np.ndarray
    actions: np.ndarray
    n_actions: int
    random_mask: np.ndarray
    horizon: np.ndarray
    endo_states: np.ndarray | None = None
    exo_states: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.actions = np.asarray(self.actions, dtype=np.int64)
        self.random_mask = np.asarray(self.random_mask, dtype=bool)
        self.horizon = np.asarray(self.horizon, dtype=np.int64)
        steps = len(self.actions)
        if len(self.observations) != steps + 1:
            raise ValueError(
                f"a trajectory of {steps} actions needs {steps + 1} observations "
                f"(one before each action and one after the last), got {len(self.observations)}"
            )
        for name in ("random_mask", "horizon"):
            if getattr(self, name).shape != (steps,):
                raise ValueError(
                    f"{name} must have shape ({steps},), got {getattr(self, name).shape}"
                )
        if steps and (self.actions.min() < 0 or self.actions.max() >= self.n_actions):
            raise ValueError(
                f"actions must lie in [0, {self.n_actions}), got range "
                f"[{self.actions.min()}, {self.actions.max()}]"
            )
        for name in ("endo_states", "exo_states"):
            value = getattr(self, name)
            if value is not None and len(value) != steps + 1:
                raise ValueError(f"{name} must have {steps + 1} rows, got {len(value)}")
        if self.endo_states is not None:
            self.endo_states = np.asarray(self.endo_states, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return tuple(self.observations.shape[1:])

    # ------------------------------------------------------------ building
    @classmethod
    def from_arrays(
        cls,
        observations: np.ndarray,
        actions: np.ndarray,
        n_actions: int | None = None,
        random_mask: np.ndarray | None = None,
        episode_starts: np.ndarray | None = None,
        endo_states: np.ndarray | None = None,
        exo_states: np.ndarray | None = None,
    ) -> Trajectory:
        """Build a trajectory from your own arrays.

        Args:
            observations: ``[T+1, ...]``.
            actions: ``[T]`` integer actions.
            n_actions: action-space size; defaults to ``actions.max() + 1``.
            random_mask: which actions were uniformly random; defaults to all.
            episode_starts: ``bool[T+1]``, True where an observation starts a new episode
                (after a reset); pairs never cross such a boundary. Defaults to none.
            endo_states, exo_states: optional ground truth for evaluation.
        """
        actions = np.asarray(actions)
        if actions.ndim != 1 or actions.dtype.kind not in "iu":
            raise TypeError(
                "actions must be a 1-D integer array: AC-State needs a discrete action space"
            )
        steps = len(actions)
        mask = np.ones(steps, dtype=bool) if random_mask is None else random_mask
        starts = np.zeros(steps + 1, dtype=bool) if episode_starts is None else episode_starts
        return cls(
            observations=np.asarray(observations),
            actions=actions,
            n_actions=int(actions.max()) + 1 if n_actions is None else int(n_actions),
            random_mask=mask,
            horizon=segment_horizon(np.asarray(starts, dtype=bool)),
            endo_states=endo_states,
            exo_states=exo_states,
        )

    def slice(self, start: int, stop: int) -> Trajectory:
        """Transitions ``start .. stop-1`` (observations ``start .. stop``), horizons clipped."""
        stop = min(stop, len(self))
        index = np.arange(start, stop)
        return Trajectory(
            observations=self.observations[start : stop + 1],
            actions=self.actions[start:stop],
            n_actions=self.n_actions,
            random_mask=self.random_mask[start:stop],
            horizon=np.minimum(self.horizon[start:stop], stop - index),
            endo_states=None if self.endo_states is None else self.endo_states[start : stop + 1],
            exo_states=None if self.exo_states is None else self.exo_states[start : stop + 1],
        )

    def split(self, val_fraction: float, blocks: int = 1) -> tuple[Trajectory, Trajectory]:
        """Split into training and validation parts made of separate time blocks.

        Random rows would leak: neighbouring steps share exogenous state, so a model
        that memorises the trajectory would look good on them. Separate time blocks do
        not. With ``blocks=1`` the validation part is the last ``val_fraction`` of the
        trajectory. With ``blocks=n`` the trajectory is cut into ``n`` equal chunks and
        the validation part is the last ``val_fraction`` of each chunk, so that newly
        explored regions at the end of a growing trajectory are also trained on.

        One chunk gives contiguous slices; several give two trajectories over the same
        observations (no copy) whose ``random_mask`` keeps each part's own steps and
        whose horizons stop at the block ends, so no pair crosses between the parts.
        """
        if not 0.0 < val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction}")
        blocks = check_int(blocks, "blocks", low=1)
        if blocks == 1:
            cut = round(len(self) * (1.0 - val_fraction))
            return self.slice(0, cut), self.slice(cut, len(self))
        edges = np.linspace(0, len(self), blocks + 1).round().astype(np.int64)
        cuts = (edges[:-1] + (1.0 - val_fraction) * np.diff(edges)).round().astype(np.int64)
        boundaries = np.unique(np.concatenate([cuts, edges[1:]]))
        steps = np.arange(len(self))
        block_end = boundaries[np.searchsorted(boundaries, steps, side="right")]
        horizon = np.minimum(self.horizon, block_end - steps)
        in_val = np.searchsorted(edges, steps, side="right") - 1
        in_val = steps >= cuts[in_val]
        return self._masked(horizon, ~in_val), self._masked(horizon, in_val)

    def _masked(self, horizon: np.ndarray, keep: np.ndarray) -> Trajectory:
        return Trajectory(
            observations=self.observations,
            actions=self.actions,
            n_actions=self.n_actions,
            random_mask=self.random_mask & keep,
            horizon=horizon,
            endo_states=self.endo_states,
            exo_states=self.exo_states,
        )

    # ------------------------------------------------------------ files
    def save(self, path: str | Path) -> None:
        """Write a compressed ``.npz`` (no pickled objects)."""
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "n_actions"}
        arrays = {name: value for name, value in arrays.items() if value is not None}
        meta = json.dumps({"format_version": FORMAT_VERSION, "n_actions": self.n_actions})
        np.savez_compressed(path, meta=np.array(meta), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a file written by :meth:`save`; never executes pickled code."""
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                arrays = {name: data[name] for name in data.files if name != "meta"}
        except (OSError, ValueError, KeyError, json.JSONDecodeError) as error:
            raise ValueError(
                f"{path} is not a trajectory file written by Trajectory.save: {error}"
            ) from error
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(
                f"{path} has trajectory format {meta.get('format_version')}, this version "
                f"reads format {FORMAT_VERSION}"
            )
        return cls(n_actions=meta["n_actions"], **arrays)

    # ------------------------------------------------------------ Minari
    @classmethod
    def from_minari(cls, dataset: Any, **kwargs: Any) -> Trajectory:
        """Every episode of a Minari dataset (a ``MinariDataset``, a local id or a
        folder) as one trajectory; see
        :func:`acstate_wrapper.minari_io.trajectory_from_minari`. Needs
        ``pip install "acstate[minari]"``."""
        from acstate_wrapper.minari_io import trajectory_from_minari

        return trajectory_from_minari(dataset, **kwargs)

    def to_minari(self, dataset_id: str, env: Any = None, **kwargs: Any) -> Any:
        """Write this trajectory as a new local Minari dataset, images losslessly; see
        :func:`acstate_wrapper.minari_io.trajectory_to_minari`. Needs
        ``pip install "acstate[minari]"``."""
        from acstate_wrapper.minari_io import trajectory_to_minari

        return trajectory_to_minari(self, dataset_id, env, **kwargs)


def segment_horizon(episode_starts: np.ndarray) -> np.ndarray:
    """``int64[T]``: steps from each ``t`` to the end of its segment.

    ``episode_starts[t]`` (length ``T+1``) marks observations that begin a new segment.
    """
    steps = len(episode_starts) - 1
    # segment ends: the observation before each start, and the last observation
    ends = np.flatnonzero(episode_starts[1:])  # transition t ends a segment if obs t+1 starts one
    boundary = np.full(steps, steps, dtype=np.int64)
    if ends.size:
        # observation index at which the segment of t ends: t+1 ... but obs t+1 belongs to the
        # next segment, so pairs from t may reach at most obs `end` (exclusive of the new one)
        next_end = np.searchsorted(ends, np.arange(steps), side="left")
        valid = next_end < len(ends)
        boundary[valid] = ends[next_end[valid]]
    return boundary - np.arange(steps)


def sample_pairs(
    trajectory: Trajectory, batch_size: int, max_k: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``(t, k)`` with ``t`` uniform over random-action steps and ``k ~ U(1, K_t)``.

    ``K_t = min(max_k, trajectory.horizon[t])``, so ``t + k`` never passes the end of the
    trajectory or of ``t``'s segment. Steps whose horizon is 0 (a reset right after
    them) cannot be used and are skipped.
    """
    eligible = eligible_steps(trajectory)
    t = eligible[rng.integers(len(eligible), size=batch_size)]
    k_max = np.minimum(max_k, trajectory.horizon[t])
    k = 1 + np.floor(rng.random(batch_size) * k_max).astype(np.int64)
    return t, k


def eligible_steps(trajectory: Trajectory) -> np.ndarray:
    """Indices of random-action steps with at least one observation after them."""
    eligible = np.flatnonzero(trajectory.random_mask & (trajectory.horizon >= 1))
    if eligible.size == 0:
        raise ValueError(
            "the trajectory has no uniformly random action with a next observation; AC-State "
            "trains only on random actions (random_mask) - collect with a random policy"
        )
    return eligible


RECORDING_FIX = (
    "make the frames smaller (exo_envs.noise.Pixels(env, size=48), or "
    "gymnasium.wrappers.ResizeObservation and GrayscaleObservation) or collect fewer steps"
)


def available_memory_bytes() -> int | None:
    """Bytes of memory available to a new allocation (Linux ``MemAvailable``, else the
    free physical pages), or None where the OS does not say."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(steps: int, shape: tuple[int, ...], dtype: Any, fix: str) -> None:
    """Refuse, before anything is allocated or any step taken, ``steps`` observations of
    ``shape`` and ``dtype`` that do not fit in the free memory (``fix``: what to change).
    ``np.empty`` would promise them, and the run would be killed for memory part way
    through collecting (a 400x600 RGB render, 20,000 steps: 13.4 GiB).

    Example:
        >>> check_memory(20_001, (48, 48, 3), np.uint8, "collect fewer steps")
        >>> check_memory(10**7, (4096, 4096, 3), np.uint8, "collect fewer steps")
        Traceback (most recent call last):
        ...
        MemoryError: 10,000,000 observations of shape (4096, 4096, 3) uint8 need ...
    """
    need = steps * np.dtype(dtype).itemsize * math.prod(shape)
    available = available_memory_bytes()
    if available is not None and need > available:
        raise MemoryError(
            f"{steps:,} observations of shape {tuple(shape)} {np.dtype(dtype)} need "
            f"{need / 2**30:.1f} GiB, more than the {available / 2**30:.1f} GiB of free "
            f"memory; {fix}"
        )


class TrajectoryRecorder:
    """One trajectory recorded step by step into preallocated arrays.

    Every rollout of the package goes through it: :func:`collect_random` and planned
    exploration (:func:`acstate_wrapper.jobs.explore.explore`). ``info["endo_state"]``
    and ``info["exo_state"]`` are kept when every step's ``info`` has them. Horizons:
    each step's may be set directly (:attr:`horizon`); steps of episodes marked by
    ``episode_start`` get theirs from :meth:`close_episodes`.

    Example:
        >>> recorder = TrajectoryRecorder(np.zeros(2), {"endo_state": 0}, capacity=3, n_actions=2)
        >>> for t in range(3):
        ...     recorder.add(1, True, np.full(2, t + 1.0), {"endo_state": t + 1})
        >>> recorder.close_episodes()
        >>> trajectory = recorder.trajectory()
        >>> trajectory.endo_states.tolist(), trajectory.horizon.tolist()
        ([0, 1, 2, 3], [3, 2, 1])
    """

    def __init__(self, obs: Any, info: dict[str, Any], capacity: int, n_actions: int) -> None:
        obs = np.asarray(obs)
        check_memory(capacity + 1, obs.shape, obs.dtype, RECORDING_FIX)
        self.observations = np.empty((capacity + 1, *obs.shape), dtype=obs.dtype)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.random_mask = np.zeros(capacity, dtype=bool)
        self.horizon = np.zeros(capacity, dtype=np.int64)
        self.starts = np.zeros(capacity + 1, dtype=bool)
        self.endo = np.full(capacity + 1, -1, dtype=np.int64)
        self.exo: list[Any] = [info.get("exo_state")]
        self.observations[0] = obs
        self.endo[0] = _endo_of(info)
        self.n_actions = n_actions
        self.t = 0

    def add(
        self,
        action: int,
        is_random: bool,
        obs: Any,
        info: dict[str, Any],
        episode_start: bool = False,
    ) -> None:
        """Record ``action`` and the observation it led to (or, with ``episode_start``,
        the first observation of the next episode)."""
        t = self.t
        self.actions[t], self.random_mask[t] = action, is_random
        self.observations[t + 1] = obs
        self.starts[t + 1] = episode_start
        self.endo[t + 1] = _endo_of(info)
        self.exo.append(info.get("exo_state"))
        self.t = t + 1

    def close_episodes(self) -> None:
        """Set every step's horizon to the steps left in its episode."""
        self.horizon[: self.t] = segment_horizon(self.starts[: self.t + 1])

    def trajectory(self, start: int = 0, stop: int | None = None) -> Trajectory:
        """Steps ``start`` to ``stop`` (default: all so far) as a :class:`Trajectory`."""
        stop = self.t if stop is None else stop
        endo = self.endo[start : stop + 1]
        return Trajectory(
            observations=self.observations[start : stop + 1],
            actions=self.actions[start:stop],
            n_actions=self.n_actions,
            random_mask=self.random_mask[start:stop],
            horizon=np.minimum(self.horizon[start:stop], stop - np.arange(start, stop)),
            endo_states=None if (endo < 0).any() else endo,
            exo_states=_stack_or_none(self.exo[start : stop + 1], None),
        )


def _endo_of(info: dict[str, Any]) -> int:
    """``info["endo_state"]`` as an int, or -1 when the env reports none."""
    value = info.get("endo_state")
    return -1 if value is None else int(value)


def discrete_action_count(space: gym.Space, what: str = "AC-State") -> int:
    """The number of actions of ``space``, which must be ``Discrete`` starting at 0.

    AC-State's inverse model classifies the action taken, so every rollout, pretraining
    and dataset goes through this check first; ``what`` names the caller in the error.

    Raises:
        TypeError: not a ``Discrete`` space (a ``Box`` gets the discretising wrapper).
        ValueError: a ``Discrete`` space not starting at 0, or of fewer than 2 actions.

    Example:
        >>> discrete_action_count(gym.spaces.Discrete(4))
        4
        >>> discrete_action_count(gym.spaces.Box(-2.0, 2.0, (1,)))  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        TypeError: AC-State needs a Discrete action space ...got Box(-2.0, 2.0, (1,), float32);...
    """
    fix = "wrap the env so that its action space is Discrete (a gymnasium.ActionWrapper)"
    if isinstance(space, gym.spaces.Box) and hasattr(gym.wrappers, "DiscretizeAction"):
        fix = (
            "wrap the env first, e.g. gymnasium.wrappers.DiscretizeAction(env, bins=5) "
            "(bins per action dimension)"
        )
    if not isinstance(space, gym.spaces.Discrete):
        raise TypeError(
            f"{what} needs a Discrete action space (the inverse model predicts which action "
            f"was taken), got {space}; {fix}"
        )
    if int(space.start) != 0:
        raise ValueError(
            f"{what} needs a Discrete action space starting at 0, got {space}; wrap the env "
            "so that its actions are 0 .. n-1 (a gymnasium.ActionWrapper)"
        )
    check_action_count(int(space.n), what)
    return int(space.n)


def check_action_count(n_actions: int, what: str = "AC-State") -> None:
    """Refuse fewer than two actions: the inverse model tells states apart by which
    action leads between them, and with one there is nothing to tell."""
    if n_actions < 2:
        raise ValueError(
            f"{what} needs at least 2 actions (the inverse model learns the state from "
            f"which action was taken), got {n_actions}; an env with one action has no "
            "controllable state to discover"
        )


def _box_observation_fix(space: gym.Space) -> str:
    """How to turn observations of ``space`` (not a ``Box``) into ones AC-State encodes.

    Example:
        >>> _box_observation_fix(gym.spaces.Discrete(16))
        'one-hot them first: gymnasium.wrappers.FlattenObservation(env)'
    """
    if isinstance(space, gym.spaces.Dict):
        boxes = [key for key, entry in space.spaces.items() if isinstance(entry, gym.spaces.Box)]
        if boxes:
            return (
                f"keep one Box entry ({', '.join(map(repr, boxes))}) first, e.g. "
                f"gymnasium.wrappers.TransformObservation(env, lambda obs: obs[{boxes[0]!r}], "
                f"env.observation_space[{boxes[0]!r}]) (for MiniGrid: "
                "minigrid.wrappers.ImgObsWrapper, after RGBImgObsWrapper for pixels)"
            )
    if isinstance(space, gym.spaces.Discrete):
        return "one-hot them first: gymnasium.wrappers.FlattenObservation(env)"
    return "flatten them first: gymnasium.wrappers.FlattenObservation(env)"


def check_box_observations(space: gym.Space, what: str = "AC-State") -> None:
    """Refuse an observation space that is not a ``Box``, naming the wrapper that makes one.

    The encoders read arrays of numbers; a ``Dict`` (MiniGrid's native observation, with
    a text mission), a ``Discrete`` state index or a ``Tuple`` would be recorded as Python
    objects or scalars and fail deep inside training. Every rollout checks this before its
    first step, as it checks the action space.

    Raises:
        TypeError: ``space`` is not a ``Box``.

    Example:
        >>> check_box_observations(gym.spaces.Box(0, 255, (8, 8, 3), np.uint8))
        >>> check_box_observations(gym.spaces.Discrete(16))  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        TypeError: AC-State encodes Box observations, got Discrete(16); one-hot them first: ...
    """
    if not isinstance(space, gym.spaces.Box):
        fix = _box_observation_fix(space)
        raise TypeError(f"{what} encodes Box observations, got {space}; {fix}")


RESEEDED_RUNS = 16
"""Parts of a :func:`collect_random` run that start from seeds of their own. Not every
episode: a reseed restarts every noise process with the agent, and one that starts from
a fixed state (a panel's copies of the env start where the agent does) then follows the
time since the reset, and so the agent's state in short episodes. Measured (20,000
steps, seed 0, one torch thread): FrozenLakeOverlay 98.50% held-out accuracy and DDE
9.29% with one seed per run, 99.73% and 5.03% reseeding every episode, 99.97% and 0.31%
in 16 parts; FrozenLakePanel 11 codes for 11 states with one seed, 13 reseeding every
episode, 11 in 16 parts."""
PART_GRACE = 0.25
"""How long, as a fraction of a part, a part's last episode may run past the part's end
before collection cuts it there (a truncation, as a time limit would) to start the next
part. An env whose episodes rarely end would otherwise show one draw of its seeded noise
for the whole run: CliffWalking's random walk ends 1-6 episodes in 20,000 steps, and
CliffWalkingOverlay, seed 4, scored 92.5% held out (99.8% on its training block) on 2-6
overlay colourings, 99.0% with a cut at every part's end. At 20,000 steps a quarter of a
part (312 steps) is longer than the time limits of the suite's MiniGrid 8x8, FrozenLake
and Taxi ids (at most 256 steps), whose 20,000-step runs are then cut nowhere (their
3,000-step held-out runs, in parts of 187 steps, gain one or two cuts)."""


def collect_random(
    env: gym.Env,
    n_steps: int,
    seed: int | None = None,
    progress: bool = True,
    policy: Callable[[np.ndarray, np.random.Generator], int] | None = None,
    reseed: bool = True,
) -> Trajectory:
    """Run one long trajectory of ``n_steps`` uniformly random actions.

    Episodes that end (termination or truncation) are reset and marked, so training pairs
    never cross the reset. ``info["endo_state"]`` and ``info["exo_state"]`` are kept when
    the env provides them. A custom ``policy(obs, rng) -> action`` may replace the uniform
    one; its actions are then not marked random.

    With ``reseed`` (the default) the run is cut into :data:`RESEEDED_RUNS` parts, each
    started from its own seed drawn from ``seed``'s stream, as the sub-envs of a vector
    env are seeded: the first episode end after every ``n_steps // RESEEDED_RUNS`` steps
    resets with a fresh seed, the others with none (the noise keeps running); an episode
    still running :data:`PART_GRACE` of a part after the part's end is cut there
    (marked like a truncation). An exogenous process whose parameters are drawn once per
    seeded reset (an overlay's colours, a background video) then takes several values
    across the data instead of one for the whole run, which an encoder would take as
    fixed and fail on a fresh run.
    Pass ``reseed=False`` for an env whose controllable layout follows the reset seed.
    """
    n_actions = discrete_action_count(env.action_space)
    check_box_observations(env.observation_space)
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    # The policy's stream must be independent of the env's: reset(seed=s) seeds the env
    # with SeedSequence(s), so default_rng(s) here would replay the env's own draws as
    # actions (exogenous agents would copy the controlled action). A spawned child
    # sequence is independent of its parent.
    # The episode seeds come from a second child (spawn key (1,)), so the actions are
    # the same with and without reseeding.
    action_stream, episode_stream = np.random.SeedSequence(seed).spawn(2)
    rng = np.random.default_rng(action_stream)
    episode_seeds = np.random.default_rng(episode_stream)
    part = max(1, n_steps // RESEEDED_RUNS)
    cut_after = part + int(PART_GRACE * part)
    obs, info = env.reset(seed=seed)
    recorder = TrajectoryRecorder(obs, info, n_steps, n_actions)
    part_start = 0
    for t in tqdm(range(1, n_steps + 1), desc="collecting", disable=not progress, leave=False):
        action = int(rng.integers(n_actions)) if policy is None else int(policy(obs, rng))
        obs, _, terminated, truncated, info = env.step(action)
        part_over = reseed and t - part_start >= part
        ended = terminated or truncated or (part_over and t - part_start >= cut_after)
        if ended:
            next_seed = None
            if part_over:
                next_seed, part_start = int(episode_seeds.integers(2**31)), t
            obs, info = env.reset(seed=next_seed)
        recorder.add(action, policy is None, obs, info, episode_start=ended)
    recorder.close_episodes()
    return recorder.trajectory()


def _stack_or_none(values: list[Any], dtype: Any) -> np.ndarray | None:
    if any(value is None for value in values):
        return None
    return np.asarray(np.stack([np.asarray(v) for v in values]), dtype=dtype)
