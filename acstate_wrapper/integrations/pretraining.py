"""Pretraining on wrap: random steps in a copy of the env, then an encoder trained and saved.

The wrappers (:mod:`~acstate_wrapper.integrations.gym_wrappers`,
:mod:`~acstate_wrapper.integrations.sb3`) take either a saved encoder or
``pretrain_steps``; :func:`wrapped_encoder` is that choice, once for all of them. A
vector env pretrains on a copy of one of its sub-envs (:func:`sub_env_to_pretrain_on`).
"""

from __future__ import annotations

import copy
import dataclasses
import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Any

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
from acstate_wrapper.integrations.encoder_source import (
    PathLike,
    check_observation_space,
    load_frozen,
)
from acstate_wrapper.nn.device import resolve_device
from acstate_wrapper.nn.model import ACStateModel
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


RECORDING_WRAPPERS = frozenset({"stable_baselines3.common.monitor:Monitor"})
"""Wrappers that only record (episode returns and lengths): left out of a rebuilt env
without a warning."""


def _recreatable(spec: gym.envs.registration.EnvSpec) -> gym.envs.registration.EnvSpec:
    """``spec`` without the wrappers ``gym.make`` cannot rebuild (those that do not record
    their arguments, such as the ``Monitor`` SB3's ``make_vec_env`` adds); a warning names
    each one left out that is not in :data:`RECORDING_WRAPPERS` (it may change what the
    encoder should learn)."""
    kept = tuple(w for w in spec.additional_wrappers if w.kwargs is not None)
    dropped = [
        w.name
        for w in spec.additional_wrappers
        if w.kwargs is None and w.entry_point not in RECORDING_WRAPPERS
    ]
    if dropped:
        warnings.warn(
            f"pretraining on {spec.id} without the wrappers {dropped}, which its spec cannot "
            "rebuild (they do not record their arguments); if they change the observations' "
            "dynamics, pretrain on one env and pass the checkpoint instead",
            stacklevel=4,
        )
    return dataclasses.replace(spec, additional_wrappers=kept)


@contextmanager
def sub_env_to_pretrain_on(vector_env: Any) -> Iterator[tuple[gym.Env, bool]]:
    """An env like the sub-envs of a Gymnasium ``VectorEnv`` or an SB3 ``VecEnv``, for
    :func:`pretrain_encoder`, and whether it is private to the pretraining: the first
    sub-env itself where this process holds it (``SyncVectorEnv``, ``DummyVecEnv``; not
    private: it is copied, never stepped), else a private one made from the sub-envs'
    spec (``AsyncVectorEnv``, ``SubprocVecEnv``) without the wrappers a spec cannot
    rebuild, stepped itself and closed on exit; both below any vector wrappers.
    Its observation and action spaces must be the vector env's per-env spaces (a vector
    wrapper that changes them, such as a frame stack, cannot pretrain so).

    Raises:
        ValueError: the sub-envs have no spec to make one from, or the env has other
            spaces; the message names the way round (pretrain on one env).
    """
    base = vector_env.unwrapped  # below Gymnasium's and SB3's vector wrappers
    held = getattr(base, "envs", None)
    if held:
        env, made = held[0], False
    else:
        spec = base.get_attr("spec")[0]
        if spec is None:
            raise ValueError(
                "the vector env's sub-envs have no spec to make one from; pretrain on one env "
                "instead: ACStateObservation(env, pretrain_steps=N, save_dir=FOLDER), then pass "
                "checkpoint=FOLDER to the vector wrapper"
            )
        env, made = gym.make(_recreatable(spec)), True
    try:
        found = (env.observation_space, env.action_space)
        wanted = (
            getattr(vector_env, "single_observation_space", vector_env.observation_space),
            getattr(vector_env, "single_action_space", vector_env.action_space),
        )
        if found != wanted:
            raise ValueError(
                f"a sub-env to pretrain on has the spaces {found}, the vector env's per-env "
                f"spaces are {wanted}: a vector wrapper changed them (a frame stack, a "
                "transpose); apply it after this wrapper, to the codes, or train an encoder "
                "on observations like the vector env's (pretrain_encoder on one env "
                "wrapped so) and pass its folder as checkpoint=FOLDER"
            )
        yield env, made
    finally:
        if made:
            env.close()


def wrapped_encoder(
    what: str,
    env_to_pretrain_on: Callable[[], AbstractContextManager[tuple[gym.Env, bool]]],
    observation_space: gym.Space,
    checkpoint: PathLike | None,
    device: str,
    pretrain_steps: int | None,
    train_config: TrainConfig | None,
    seed: int,
    save_dir: PathLike | None,
    progress: bool,
) -> tuple[str, ACStateModel]:
    """The encoder folder and frozen model a wrapper (named ``what``) observes through:
    ``checkpoint``, or one that :func:`pretrain_encoder` trains on the env
    ``env_to_pretrain_on()`` holds, with whether it is private
    (``contextlib.nullcontext((env, False))`` for one env, :func:`sub_env_to_pretrain_on`
    for a vector env); its input must fit
    ``observation_space`` (one env's). A folder pretrained into the temporary directory
    is removed again if the model does not load or fit.

    Raises:
        ValueError: neither or both of ``checkpoint`` and ``pretrain_steps``; an unknown
            or absent ``device`` (before pretraining); a shape mismatch.
        TypeError: see :func:`pretrain_encoder` and
            :func:`~acstate_wrapper.integrations.encoder_source.check_observation_space`.
        acstate_wrapper.checkpoint.CheckpointError: a missing or corrupt checkpoint.
    """
    resolve_device(device)
    if (checkpoint is None) == (pretrain_steps is None):
        raise ValueError(
            f"{what} needs exactly one of checkpoint= (a saved encoder folder) "
            f"or pretrain_steps= (train one on wrap), got checkpoint={checkpoint!r}, "
            f"pretrain_steps={pretrain_steps!r}"
        )
    if pretrain_steps is not None:
        with env_to_pretrain_on() as (env, private):
            checkpoint = pretrain_encoder(
                env,
                pretrain_steps,
                train_config,
                seed=seed,
                save_dir=save_dir,
                progress=progress,
                private=private,
            )
    folder = os.fspath(checkpoint)
    try:
        model = load_frozen(folder, device)
        check_observation_space(observation_space, model, folder, what)
    except BaseException:
        if pretrain_steps is not None and save_dir is None:
            discard_temporary(folder)  # no acstate-* folder left behind
        raise
    return folder, model


def pretrain_encoder(
    env: gym.Env,
    n_steps: int,
    config: TrainConfig | None = None,
    seed: int = 0,
    save_dir: PathLike | None = None,
    progress: bool = True,
    reseed: bool = True,
    *,
    private: bool = False,
) -> Path:
    """Collect ``n_steps`` uniformly random steps in a copy of ``env``, train, save.

    ``env`` itself is not stepped or reset (unless ``private``). The result is
    deterministic under ``seed`` (collection) and ``config.seed`` (training).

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
        private: ``env`` was made for this pretraining alone (a vector env's sub-env
            rebuilt from its spec): collect in it rather than in a copy, which would make
            the env a second time; the caller closes it.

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
    twin = env if private else _env_copy(env)
    try:
        trajectory = collect_random(twin, n_steps, seed=seed, progress=progress, reseed=reseed)
    finally:
        if not private:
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
