"""Pretraining on wrap: random steps in a copy of the env, then an encoder trained and saved."""

from __future__ import annotations

import copy
import dataclasses
import shutil
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from acstate_wrapper.checkpoint import save_model
from acstate_wrapper.data import (
    Trajectory,
    check_box_observations,
    collect_random,
    discrete_action_count,
)
from acstate_wrapper.integrations.encoder_source import PathLike
from acstate_wrapper.training.trainer import TrainConfig, train
from exo_envs.validation import check_int


def _env_copy(env: gym.Env) -> gym.Env:
    """A fresh env like ``env`` (from its spec when that rebuilds it, else a deep copy)."""
    if env.spec is not None:
        try:
            twin = gym.make(env.spec)
        except (gym.error.Error, TypeError, ValueError, AttributeError, ModuleNotFoundError):
            twin = None  # a wrapper that does not record its arguments, for example
        if twin is not None and twin.observation_space == env.observation_space:
            return twin
    return copy.deepcopy(env)


def pretrain_encoder(
    env: gym.Env,
    n_steps: int,
    config: TrainConfig | None = None,
    seed: int = 0,
    save_dir: PathLike | None = None,
    progress: bool = True,
    reseed: bool = True,
) -> Path:
    """Collect ``n_steps`` uniformly random steps in a copy of ``env``, train, save.

    ``env`` itself is not stepped or reset. The result is deterministic under ``seed``
    (collection) and ``config.seed`` (training).

    Args:
        env: any Gymnasium env with a ``Discrete`` action space and ``Box`` observations.
        n_steps: random-policy steps to collect (more than ``config.max_k``).
        config: training settings; defaults to ``TrainConfig()``.
        seed: seeds the copy's reset and the random actions.
        save_dir: folder for the checkpoint; None makes a new temporary folder (kept, so
            that pickled or subprocess copies of a wrapper can reload it).
        progress: show progress bars for collection and training.
        reseed: start parts of the run from seeds of their own (see
            :func:`~acstate_wrapper.data.collect_random`); False for an env whose
            controllable layout follows the reset seed.

    Returns:
        The checkpoint folder (see :func:`acstate_wrapper.checkpoint.save_model`); its
        ``config.json`` records the pretraining settings under ``extra["pretrain"]``, with
        the self-diagnosis (:class:`~acstate_wrapper.training.evaluation.TrainDiagnosis`
        as a dict) under ``"diagnosis"``; each problem it finds is also warned as a
        :class:`~acstate_wrapper.training.evaluation.DiscoveryWarning` while training.

    Raises:
        TypeError: the action space is not ``Discrete`` (see
            :func:`~acstate_wrapper.data.discrete_action_count`) or the observations are
            not ``Box``.
    """
    discrete_action_count(env.action_space, "pretraining an AC-State encoder")
    check_box_observations(env.observation_space, "pretraining an AC-State encoder")
    n_steps = check_int(n_steps, "pretrain_steps", low=2)
    config = config or TrainConfig()
    twin = _env_copy(env)
    try:
        trajectory = collect_random(twin, n_steps, seed=seed, progress=progress, reseed=reseed)
    finally:
        twin.close()
    trajectory = _in_space_dtype(trajectory, env.observation_space)
    result = train(trajectory, config, env.observation_space, progress=progress)
    temporary = save_dir is None
    folder = Path(tempfile.mkdtemp(prefix="acstate-")) if temporary else Path(save_dir)
    try:
        save_model(
            result.model,
            folder,
            extra={
                "pretrain": {
                    "env_id": env.spec.id if env.spec is not None else None,
                    "n_steps": n_steps,
                    "seed": seed,
                    "reseed": reseed,
                    "train_config": dataclasses.asdict(config),
                    "best_step": result.best_step,
                    "memorised": result.memorised,
                    "diagnosis": None if result.diagnosis is None else result.diagnosis.as_dict(),
                }
            },
        )
    except BaseException:
        if temporary:
            shutil.rmtree(folder, ignore_errors=True)
        raise
    return folder


def _in_space_dtype(trajectory: Trajectory, space: spaces.Box) -> Trajectory:
    """The trajectory with observations in the space's dtype (an env may return float64
    arrays from a float32 space; the encoder must be trained on what the space declares,
    or the wrapper would refuse its own checkpoint)."""
    dtype = np.dtype(space.dtype)
    observations = trajectory.observations
    if observations.dtype == dtype:
        return trajectory
    if observations.dtype.kind == "f" and dtype.kind in "iu":
        raise TypeError(
            f"the env returned {observations.dtype} observations from a {dtype} observation "
            "space; fix the env (or wrap it with gymnasium.wrappers.DtypeObservation)"
        )
    return dataclasses.replace(trajectory, observations=observations.astype(dtype))


def discard_temporary(folder: PathLike) -> None:
    """Remove a checkpoint folder :func:`pretrain_encoder` made in the temp dir (after a
    wrapper that pretrained failed to use it)."""
    folder = Path(folder)
    if folder.parent == Path(tempfile.gettempdir()) and folder.name.startswith("acstate-"):
        shutil.rmtree(folder, ignore_errors=True)
