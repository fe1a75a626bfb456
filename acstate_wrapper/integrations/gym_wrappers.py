"""Gymnasium wrappers whose observation is an env's AC-State latent code.

Example:
    >>> import gymnasium as gym, exo_envs
    >>> from acstate_wrapper.nn.bottleneck import BottleneckConfig
    >>> env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
    >>> config = TrainConfig(steps=100, batch_size=64, max_k=4, num_threads=1,
    ...                      bottleneck=BottleneckConfig(n_codes=16))  # tiny, for speed
    >>> wrapped = ACStateObservation(env, pretrain_steps=300, train_config=config,
    ...                              progress=False)
    >>> wrapped.observation_space
    Discrete(16)
    >>> obs, info = wrapped.reset(seed=0)
    >>> type(obs), "endo_state" in info
    (<class 'int'>, True)
"""

from __future__ import annotations

from contextlib import nullcontext
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv, VectorObservationWrapper

from acstate_wrapper.integrations.encoder_source import (
    PathLike,
    code_space,
    encode_batch,
    load_frozen,
)
from acstate_wrapper.integrations.pretraining import sub_env_to_pretrain_on, wrapped_encoder
from acstate_wrapper.nn.code_memo import CodeMemo
from acstate_wrapper.training.trainer import TrainConfig

__all__ = ["ACStateObservation", "ACStateVectorObservation"]


class ACStateObservation(
    gym.ObservationWrapper[Any, Any, np.ndarray], gym.utils.RecordConstructorArgs
):
    """Replace each observation by its AC-State latent code.

    Give either a saved encoder (``checkpoint``) or ``pretrain_steps`` to train one on
    wrap. The wrapper records only serialisable constructor arguments (the checkpoint
    folder, also after pretraining, ``one_hot`` and ``device``), so ``env.spec`` stays cheap and
    ``gym.make(wrapped.spec)`` rebuilds the same wrapper without training again.
    Pickling drops the model and reloads it from the checkpoint (for ``SubprocVecEnv``).

    Args:
        env: an env with a ``Box`` observation space matching the encoder.
        checkpoint: a folder written by :func:`~acstate_wrapper.checkpoint.save_model`.
        pretrain_steps: instead of ``checkpoint``, collect this many random steps from a
            copy of ``env`` and train an encoder (see :func:`pretrain_encoder`).
        train_config: training settings when pretraining.
        seed: seeds the pretraining collection (training uses ``train_config.seed``).
        save_dir: where to save the pretrained encoder; default a new temporary folder.
        one_hot: observe a one-hot ``Box(0, 1, (n_codes,), float32)`` instead of
            ``Discrete(n_codes)``.
        progress: show progress bars while pretraining.
        device: where to encode: ``"cpu"`` (the default: one observation a step is a
            lookup or a small forward pass, and each ``SubprocVecEnv`` worker would
            otherwise start CUDA), ``"auto"``, ``"cuda"``, ``"cuda:N"`` or ``"mps"``
            (see :func:`~acstate_wrapper.nn.device.resolve_device`). Codes come back as
            Python ints (numpy one-hot rows) from any device. Pretraining uses
            ``train_config.device``.

    Raises:
        ValueError: neither or both of ``checkpoint`` and ``pretrain_steps``; a shape
            mismatch between the env and the encoder; an unknown or absent ``device``.
        TypeError: a non-``Box`` observation space or another dtype; a non-``Discrete``
            action space when pretraining.
        acstate_wrapper.checkpoint.CheckpointError: a missing or corrupt checkpoint.

    Example:
        >>> import gymnasium as gym, exo_envs
        >>> env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
        >>> ACStateObservation(env, "/no/such/folder")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        acstate_wrapper.checkpoint.CheckpointError: no config.json in /no/such/folder: ...
    """

    def __init__(
        self,
        env: gym.Env,
        checkpoint: PathLike | None = None,
        *,
        pretrain_steps: int | None = None,
        train_config: TrainConfig | None = None,
        seed: int = 0,
        save_dir: PathLike | None = None,
        one_hot: bool = False,
        progress: bool = True,
        device: str = "cpu",
    ) -> None:
        checkpoint, self.model = wrapped_encoder(
            "ACStateObservation",
            lambda: nullcontext((env, False)),
            env.observation_space,
            checkpoint,
            device,
            pretrain_steps,
            train_config,
            seed,
            save_dir,
            progress,
        )
        gym.utils.RecordConstructorArgs.__init__(
            self, checkpoint=checkpoint, one_hot=one_hot, device=device
        )
        gym.ObservationWrapper.__init__(self, env)
        self.memo = CodeMemo(self.model)
        self.checkpoint = checkpoint
        self.one_hot = one_hot
        self._device = device  # the name, resolved again when unpickled
        self.observation_space = code_space(self.model.n_codes, one_hot)

    def observation(self, observation: np.ndarray) -> int | np.ndarray:
        """The code of one observation: a Python ``int``, or its one-hot vector."""
        encoded = encode_batch(
            self.memo, np.asarray(observation)[None], self.one_hot, self.env.observation_space
        )[0]
        return encoded if self.one_hot else int(encoded)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["model"], state["memo"]  # rebuilt from the checkpoint: no torch pickle
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.model = load_frozen(self.checkpoint, self._device)
        self.memo = CodeMemo(self.model)


class ACStateVectorObservation(VectorObservationWrapper, gym.utils.RecordConstructorArgs):
    """Gymnasium vector wrapper (for ``gym.make_vec``): encode a batch in one pass.

    Gymnasium's vector observation wrappers support the ``NEXT_STEP`` (default) and
    ``DISABLED`` autoreset modes, in which no final observation is reported in ``info``.
    As :class:`ACStateObservation`, it takes a saved encoder or ``pretrain_steps``; it
    pretrains on a copy of one sub-env (see
    :func:`~acstate_wrapper.integrations.pretraining.sub_env_to_pretrain_on`), so the
    same ``seed`` and ``train_config`` give the encoder that ``ACStateObservation``
    trains on that env.

    Args:
        env: a vector env whose single observation space matches the encoder.
        checkpoint: a folder written by :func:`~acstate_wrapper.checkpoint.save_model`.
        one_hot: one-hot ``Box`` observations instead of ``Discrete``.
        device: where to encode (default ``"cpu"``; ``"auto"``, ``"cuda"``, ...); the
            codes come back as numpy arrays.
        pretrain_steps, train_config, seed, save_dir, progress: pretraining on wrap
            instead of ``checkpoint``, as for :class:`ACStateObservation`.

    Example:
        >>> import gymnasium as gym, exo_envs
        >>> from acstate_wrapper.nn.bottleneck import BottleneckConfig
        >>> envs = gym.make_vec("ExoEnvs/NineMaze-v0", num_envs=2, obs_type="grid", num_exo=1)
        >>> ACStateVectorObservation(envs, "/no/such/folder")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        acstate_wrapper.checkpoint.CheckpointError: no config.json in /no/such/folder: ...
        >>> config = TrainConfig(steps=100, batch_size=64, max_k=4, num_threads=1,
        ...                      bottleneck=BottleneckConfig(n_codes=16))  # tiny, for speed
        >>> wrapped = ACStateVectorObservation(envs, pretrain_steps=300, train_config=config,
        ...                                    progress=False)
        >>> wrapped.single_observation_space, wrapped.reset(seed=0)[0].shape
        (Discrete(16), (2,))
    """

    def __init__(
        self,
        env: VectorEnv,
        checkpoint: PathLike | None = None,
        one_hot: bool = False,
        device: str = "cpu",
        *,
        pretrain_steps: int | None = None,
        train_config: TrainConfig | None = None,
        seed: int = 0,
        save_dir: PathLike | None = None,
        progress: bool = True,
    ) -> None:
        checkpoint, self.model = wrapped_encoder(
            "ACStateVectorObservation",
            lambda: sub_env_to_pretrain_on(env),
            env.single_observation_space,
            checkpoint,
            device,
            pretrain_steps,
            train_config,
            seed,
            save_dir,
            progress,
        )
        gym.utils.RecordConstructorArgs.__init__(
            self, checkpoint=checkpoint, one_hot=one_hot, device=device
        )
        VectorObservationWrapper.__init__(self, env)
        self.memo = CodeMemo(self.model)
        self.checkpoint = checkpoint
        self.one_hot = one_hot
        self.single_observation_space = code_space(self.model.n_codes, one_hot)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, env.num_envs
        )

    def observations(self, observations: np.ndarray) -> np.ndarray:
        """``int64[num_envs]`` codes, or ``float32[num_envs, n_codes]`` one-hot."""
        return encode_batch(
            self.memo, observations, self.one_hot, self.env.single_observation_space
        )
