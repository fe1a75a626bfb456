"""Minari datasets in and out: a :class:`~acstate_wrapper.data.Trajectory` from the
Gymnasium ecosystem's offline-data format, and back.

A Minari dataset is a list of episodes (``n + 1`` observations, ``n`` actions, the
``infos`` of the reset and of every step); a trajectory is one stream whose episode
boundaries are marked so that no training pair crosses them. Reading concatenates the
episodes (every observation kept, the terminal one included) with a placeholder action
between two episodes that is never trained on; ground truth comes from the ``infos``
(``endo_state``/``exo_state`` by default), so a dataset of an ``exo_envs`` env can be
scored like a freshly collected trajectory.

Writing stores images losslessly. Minari 0.5.4's default JPEG-encodes image observations
(``uint8`` boxes of at least 32x32 over ``[0, 255]``; it changed 83% of NineMaze's pixel
values, by up to 88 levels); :func:`trajectory_to_minari` passes
``jpeg_encoding=False``, so every pixel reads back as it was written. Reading a dataset
that was JPEG-encoded warns.

Needs the optional extra: ``pip install "acstate[minari]"`` (Minari >= 0.5.4, which needs
Python >= 3.11).

Example:
    >>> trajectory_from_minari(42)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    TypeError: trajectory_from_minari needs a MinariDataset, a dataset id or a dataset folder, ...
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from acstate_wrapper.data import Trajectory, discrete_action_count

if TYPE_CHECKING:
    from minari import MinariDataset

MIN_MINARI = (0, 5, 4)
"""The first Minari with ``jpeg_encoding=False`` (lossless images)."""
RANDOM_ACTION_KEY = "acstate_random_action"
"""The ``infos`` key that records ``Trajectory.random_mask``: True at observation ``i``
when the action taken from it was drawn uniformly at random."""
PLACEHOLDER_ACTION = 0
"""The action between two episodes of a stream: its pair crosses a reset, so it is
masked out (``random_mask`` False, horizon 0) and never trained on."""


def _minari() -> Any:
    """The ``minari`` module, or an ImportError that says how to get it."""
    try:
        import minari
    except ImportError as error:
        raise ImportError(
            "Minari datasets need the optional extra: pip install 'acstate[minari]' "
            "(Minari >= 0.5.4, Python >= 3.11)"
        ) from error
    release = tuple(int(part) for part in minari.__version__.split(".")[:3] if part.isdigit())
    if release < MIN_MINARI:
        raise ImportError(
            f"acstate needs minari >= {'.'.join(map(str, MIN_MINARI))} (it stores images "
            f"losslessly), found {minari.__version__}: pip install -U 'acstate[minari]'"
        )
    return minari


def load_minari(dataset_or_id: MinariDataset | str | os.PathLike[str]) -> MinariDataset:
    """A :class:`minari.MinariDataset` from itself, a local dataset id, or its folder.

    A folder is the dataset's own (holding ``data/``) or its ``data/`` folder; an id is
    looked up in the local Minari root (``MINARI_DATASETS_PATH``), never downloaded.
    """
    minari = _minari()
    if isinstance(dataset_or_id, minari.MinariDataset):
        return dataset_or_id
    if not isinstance(dataset_or_id, (str, os.PathLike)):
        raise TypeError(
            "trajectory_from_minari needs a MinariDataset, a dataset id or a dataset folder, "
            f"got {dataset_or_id!r} of type {type(dataset_or_id).__name__}"
        )
    path = Path(dataset_or_id)
    if path.is_dir():
        data = path / "data" if (path / "data").is_dir() else path
        return minari.MinariDataset(str(data))
    try:
        return minari.load_dataset(os.fspath(dataset_or_id))
    except FileNotFoundError:
        local = sorted(minari.list_local_datasets())
        raise FileNotFoundError(
            f"no Minari dataset {os.fspath(dataset_or_id)!r}: not a folder, nor an id in the "
            f"local Minari root (local ids: {local}); download it with "
            "`minari download ID`, or pass the dataset's folder"
        ) from None


def trajectory_from_minari(
    dataset_or_id: MinariDataset | str | os.PathLike[str],
    endo_key: str = "endo_state",
    exo_key: str = "exo_state",
) -> Trajectory:
    """Read every episode of a Minari dataset into one :class:`Trajectory`.

    Args:
        dataset_or_id: a ``MinariDataset``, a local dataset id, or a dataset folder.
        endo_key: the ``infos`` key of the ground-truth endogenous state (evaluation
            only); ``endo_states`` is None when an episode lacks it.
        exo_key: the same for the exogenous state.

    Returns:
        The episodes one after another, each first observation marked as an episode
        start. ``random_mask`` comes from the ``acstate_random_action`` infos that
        :func:`trajectory_to_minari` writes; without them every recorded action counts
        as uniformly random (as in :meth:`Trajectory.from_arrays`): AC-State's inverse
        model is only unbiased on such data, so read datasets of random policies.

    Raises:
        TypeError: the action space is not ``Discrete`` or the observations are not
            arrays (a ``Dict``/``Tuple`` space).
        ValueError: the dataset has no episodes.
    """
    dataset = load_minari(dataset_or_id)
    discrete_action_count(dataset.action_space, f"AC-State (dataset {dataset.id!r})")
    if not isinstance(dataset.observation_space, spaces.Box):
        raise TypeError(
            f"AC-State reads array observations (a Box space), but dataset {dataset.id!r} "
            f"has {dataset.observation_space}; flatten or select one entry first"
        )
    _warn_if_lossy(dataset)
    episodes = list(dataset.iterate_episodes())
    if not episodes:
        raise ValueError(f"dataset {dataset.id!r} has no episodes")
    observations, actions, randoms, starts = [], [], [], []
    for episode in episodes:
        n = len(episode.actions)
        observations.append(np.asarray(episode.observations))
        infos = episode.infos or {}
        random = infos.get(RANDOM_ACTION_KEY)
        random = np.ones(n, bool) if random is None else np.asarray(random, bool)[:n]
        actions.append(np.append(np.asarray(episode.actions, np.int64), PLACEHOLDER_ACTION))
        randoms.append(np.append(random, False))
        starts.append(np.eye(1, n + 1, dtype=bool)[0])
    n_obs = sum(len(o) for o in observations)
    return Trajectory.from_arrays(
        observations=np.concatenate(observations),
        actions=np.concatenate(actions)[: n_obs - 1],
        n_actions=int(dataset.action_space.n),
        random_mask=np.concatenate(randoms)[: n_obs - 1],
        episode_starts=np.concatenate(starts),
        endo_states=_ground_truth(episodes, endo_key),
        exo_states=_ground_truth(episodes, exo_key),
    )


def _ground_truth(episodes: list[Any], key: str) -> np.ndarray | None:
    """``infos[key]`` of every observation of every episode, or None if one lacks it."""
    values = [(episode.infos or {}).get(key) for episode in episodes]
    if any(value is None or isinstance(value, dict) for value in values):
        return None
    return np.concatenate([np.asarray(value) for value in values])


def _warn_if_lossy(dataset: MinariDataset) -> None:
    from minari.dataset.minari_storage import is_image_space

    if dataset.storage.jpeg_encoding and is_image_space(dataset.observation_space):
        warnings.warn(
            f"dataset {dataset.id!r} stores its image observations JPEG-encoded (lossy): "
            "pixels differ from what the env rendered. Write datasets with "
            "trajectory_to_minari (lossless) for exact observations.",
            UserWarning,
            stacklevel=3,
        )


def trajectory_to_minari(
    trajectory: Trajectory,
    dataset_id: str,
    env: str | gym.Env | gym.envs.registration.EnvSpec | None = None,
    *,
    observation_space: spaces.Box | None = None,
    description: str | None = None,
    algorithm_name: str | None = None,
    data_format: str = "hdf5",
    **metadata: Any,
) -> MinariDataset:
    """Write ``trajectory`` as a local Minari dataset, one episode per segment.

    Each segment (from an episode start to the next) becomes an episode: its
    observations, the actions between them, and in ``infos`` the ground truth
    (``endo_state``, ``exo_state``) and ``acstate_random_action``. A trajectory records
    neither rewards nor how an episode ended, so rewards are 0 and each episode ends
    ``truncated``; the action that ended a collected episode led to an observation the
    trajectory does not keep, so it is left out, and a segment of one observation (a
    reset right at the end, say) has no action to make a Minari episode of, so it is
    skipped. Images are stored losslessly.

    Args:
        trajectory: the data.
        dataset_id: ``(namespace/)(env_name/)dataset_name(-v(version))``; must be new.
        env: the env (or id, or spec) the data came from: recorded so that
            ``dataset.recover_environment()`` works, and its spaces are the dataset's.
        observation_space: the observation space when ``env`` is None; by default a box
            over the dtype's whole range (floats: unbounded).
        description: the dataset's description (a summary of the trajectory by default).
        algorithm_name: how the actions were chosen (by default from ``random_mask``).
        data_format: Minari's storage, ``"hdf5"`` (default) or ``"arrow"`` (needs
            ``pyarrow``).
        **metadata: more of :func:`minari.create_dataset_from_buffers`'s arguments
            (``author``, ``author_email``, ``code_permalink``, ``eval_env``, ...).

    Returns:
        The new dataset (stored under the local Minari root, ``MINARI_DATASETS_PATH``).
    """
    minari = _minari()
    from minari.data_collector import EpisodeBuffer

    action_space = spaces.Discrete(trajectory.n_actions)
    if env is None:
        observation_space = observation_space or _full_box(trajectory.observations)
    segments = [(start, stop) for start, stop in _segments(trajectory) if stop - start > 1]
    if not segments:
        raise ValueError("the trajectory has no episode with an action: nothing to write")
    episodes = [_episode(trajectory, i, start, stop) for i, (start, stop) in enumerate(segments)]
    random_share = float(trajectory.random_mask.mean()) if len(trajectory) else 0.0
    summary = (
        f"{len(trajectory)} transitions of one AC-State trajectory, {len(episodes)} "
        f"episodes; {100 * random_share:.0f}% of actions uniformly random"
    )
    with warnings.catch_warnings():
        # Minari recommends (with a UserWarning each) metadata that only a person can give
        warnings.filterwarnings("ignore", message=r".*is set to None", category=UserWarning)
        warnings.filterwarnings("ignore", message=r"env_spec is None", category=UserWarning)
        return minari.create_dataset_from_buffers(
            dataset_id,
            [EpisodeBuffer(**episode) for episode in episodes],
            env=env,
            observation_space=observation_space,
            action_space=action_space,
            description=description or summary,
            algorithm_name=algorithm_name
            or ("uniformly random actions" if random_share == 1.0 else "acstate trajectory"),
            data_format=data_format,
            jpeg_encoding=False,
            **metadata,
        )


def _segments(trajectory: Trajectory) -> list[tuple[int, int]]:
    """``(first, last + 1)`` observation indices of each segment of the stream.

    A segment ends where a transition's horizon is 0 (its next observation starts a new
    segment) and at the end of the trajectory.
    """
    closing = np.flatnonzero(trajectory.horizon == 0)
    stops = [int(t) + 1 for t in closing] + [len(trajectory) + 1]
    starts = [0, *stops[:-1]]
    return list(zip(starts, stops, strict=True))


def _episode(trajectory: Trajectory, index: int, start: int, stop: int) -> dict[str, Any]:
    """One Minari episode: observations ``start .. stop-1`` and the actions between them."""
    steps = stop - start - 1
    random = np.zeros(steps + 1, dtype=bool)
    random[:steps] = trajectory.random_mask[start : stop - 1]
    infos: dict[str, Any] = {RANDOM_ACTION_KEY: random}
    if trajectory.endo_states is not None:
        infos["endo_state"] = trajectory.endo_states[start:stop]
    if trajectory.exo_states is not None:
        infos["exo_state"] = trajectory.exo_states[start:stop]
    truncations = np.zeros(steps, dtype=bool)
    truncations[-1:] = True
    return {
        "id": index,
        "observations": trajectory.observations[start:stop],
        "actions": trajectory.actions[start : stop - 1],
        "rewards": np.zeros(steps, dtype=np.float64),
        "terminations": np.zeros(steps, dtype=bool),
        "truncations": truncations,
        "infos": infos,
    }


def _full_box(observations: np.ndarray) -> spaces.Box:
    """A box over the whole range of the observations' dtype."""
    dtype = observations.dtype
    if dtype.kind in "iu":
        low, high = np.iinfo(dtype).min, np.iinfo(dtype).max
    elif dtype.kind == "b":
        low, high = 0, 1
    else:
        low, high = -np.inf, np.inf
    return spaces.Box(low, high, observations.shape[1:], dtype)
