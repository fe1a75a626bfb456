"""Gymnasium and Stable-Baselines3 integration: an env's latent state as its observation.

Three ways to hand a trained AC-State encoder to an agent:

* :class:`ACStateObservation`, a Gymnasium ``ObservationWrapper``: each observation
  becomes its discrete latent code, ``Discrete(n_codes)`` (a Python ``int``) or a one-hot
  ``Box``. It loads a saved encoder, or trains one on wrap (``pretrain_steps=N``: N
  uniformly random steps in a copy of the env, then :func:`~acstate_wrapper.training.train`).
* :class:`VecACStateObservation` (SB3 ``VecEnvWrapper``) and
  :class:`ACStateVectorObservation` (Gymnasium ``VectorObservationWrapper``, for
  ``gym.make_vec``) encode a whole batch in one forward pass; the SB3 one also encodes
  ``info["terminal_observation"]``.
* :class:`ACStateFeaturesExtractor`, an SB3 features extractor that puts a frozen (or
  fine-tuned) pretrained encoder inside a policy.

The wrappers only read observations: rewards, termination and ``info`` (the
ground-truth ``endo_state``/``exo_state`` included) pass through untouched. Any env with
a ``Box`` observation space works; pretraining also needs a ``Discrete`` action space.
This is the only module of the package that imports Stable-Baselines3.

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

import copy
import dataclasses
import os
import tempfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import VectorEnv, VectorObservationWrapper
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from acstate_wrapper.checkpoint import CheckpointError, load_model, save_model
from acstate_wrapper.data import collect_random
from acstate_wrapper.nn.model import ACStateModel, CodeMemo
from acstate_wrapper.training.trainer import TrainConfig, train

__all__ = [
    "ACStateFeaturesExtractor",
    "ACStateObservation",
    "ACStateVectorObservation",
    "CodeMemo",
    "VecACStateObservation",
    "check_observation_space",
    "pretrain_encoder",
]

PathLike = str | os.PathLike[str]


# ---------------------------------------------------------------- shared helpers
def _expected_space(model: ACStateModel) -> str:
    return f"Box(shape={model.config.obs_shape}, dtype={model.config.obs_dtype})"


def check_observation_space(
    space: gym.Space, model: ACStateModel, checkpoint: PathLike | None = None, who: str = "wrapper"
) -> None:
    """Raise unless ``space`` yields the observations ``model`` was trained on.

    Args:
        space: the (single-env) observation space to be encoded.
        model: the encoder.
        checkpoint: where the encoder came from, named in the error.
        who: the caller, named in the error.

    Raises:
        TypeError: ``space`` is not a ``Box`` or has another dtype.
        ValueError: ``space`` has another shape.
    """
    source = f"the encoder in {checkpoint}" if checkpoint is not None else "the encoder"
    fix = (
        "Wrap an env that produces the observations the encoder was trained on (same "
        "obs_type, image size, number of distractors, wrappers), or train a new encoder "
        "on this env with ACStateObservation(env, pretrain_steps=N)."
    )
    if not isinstance(space, spaces.Box):
        raise TypeError(
            f"{who}: {source} encodes {_expected_space(model)} observations, but the env's "
            f"observation space is {space} ({type(space).__name__}, not Box). {fix}"
        )
    if tuple(space.shape) != tuple(model.config.obs_shape):
        raise ValueError(
            f"{who}: {source} encodes {_expected_space(model)} observations, but the env's "
            f"observation space is {space} (shape {space.shape}). {fix}"
        )
    if np.dtype(space.dtype) != np.dtype(model.config.obs_dtype):
        raise TypeError(
            f"{who}: {source} encodes {_expected_space(model)} observations, but the env's "
            f"observation space is {space} (dtype {space.dtype}). {fix}"
        )


def _code_space(n_codes: int, one_hot: bool) -> spaces.Space:
    if one_hot:
        return spaces.Box(0.0, 1.0, shape=(n_codes,), dtype=np.float32)
    return spaces.Discrete(n_codes)


def _load(checkpoint: PathLike) -> ACStateModel:
    """Load a frozen encoder in eval mode; refuse one saved before quantisation started."""
    model = load_model(checkpoint)
    if not bool(model.quantizer.initialised):
        raise CheckpointError(
            f"{checkpoint}: the encoder was saved before quantisation started (its codebook "
            "is not initialised), so it has no discrete codes; save the model that "
            "acstate_wrapper.training.train returns, or train for more steps"
        )
    return model.requires_grad_(False)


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

    Returns:
        The checkpoint folder (see :func:`acstate_wrapper.checkpoint.save_model`); its
        ``config.json`` records the pretraining settings under ``extra["pretrain"]``.

    Raises:
        TypeError: the action space is not ``Discrete`` or the observations are not ``Box``.
    """
    if not isinstance(env.action_space, spaces.Discrete):
        raise TypeError(
            f"pretraining an AC-State encoder needs a Discrete action space (the inverse "
            f"model predicts the action), got {env.action_space}; pass a checkpoint trained "
            "elsewhere, or discretise the actions first (e.g. a gymnasium ActionWrapper)"
        )
    if not isinstance(env.observation_space, spaces.Box):
        raise TypeError(
            f"AC-State encodes Box observations, got {env.observation_space}; flatten or "
            "select the image first (e.g. gymnasium.wrappers.FlattenObservation)"
        )
    config = config or TrainConfig()
    twin = _env_copy(env)
    try:
        trajectory = collect_random(twin, n_steps, seed=seed, progress=progress)
    finally:
        twin.close()
    result = train(trajectory, config, env.observation_space, progress=progress)
    folder = Path(save_dir) if save_dir is not None else Path(tempfile.mkdtemp(prefix="acstate-"))
    save_model(
        result.model,
        folder,
        extra={
            "pretrain": {
                "env_id": env.spec.id if env.spec is not None else None,
                "n_steps": n_steps,
                "seed": seed,
                "train_config": dataclasses.asdict(config),
                "best_step": result.best_step,
                "memorised": result.memorised,
            }
        },
    )
    return folder


# ---------------------------------------------------------------- Gymnasium wrapper
class ACStateObservation(
    gym.ObservationWrapper[Any, Any, np.ndarray], gym.utils.RecordConstructorArgs
):
    """Replace each observation by its AC-State latent code.

    Give either a saved encoder (``checkpoint``) or ``pretrain_steps`` to train one on
    wrap. The wrapper records only serialisable constructor arguments (the checkpoint
    folder, also after pretraining, and ``one_hot``), so ``env.spec`` stays cheap and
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

    Raises:
        ValueError: neither or both of ``checkpoint`` and ``pretrain_steps``; a shape
            mismatch between the env and the encoder.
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
    ) -> None:
        if (checkpoint is None) == (pretrain_steps is None):
            raise ValueError(
                "ACStateObservation needs exactly one of checkpoint= (a saved encoder folder) "
                f"or pretrain_steps= (train one on wrap), got checkpoint={checkpoint!r}, "
                f"pretrain_steps={pretrain_steps!r}"
            )
        if pretrain_steps is not None:
            checkpoint = pretrain_encoder(
                env, pretrain_steps, train_config, seed=seed, save_dir=save_dir, progress=progress
            )
        checkpoint = os.fspath(checkpoint)
        gym.utils.RecordConstructorArgs.__init__(self, checkpoint=checkpoint, one_hot=one_hot)
        gym.ObservationWrapper.__init__(self, env)
        self.model = _load(checkpoint)
        self.memo = CodeMemo(self.model)
        check_observation_space(env.observation_space, self.model, checkpoint, "ACStateObservation")
        self.checkpoint = checkpoint
        self.one_hot = one_hot
        self.observation_space = _code_space(self.model.n_codes, one_hot)

    def observation(self, observation: np.ndarray) -> int | np.ndarray:
        """The code of one observation: a Python ``int``, or its one-hot vector."""
        encoded = _encode_batch(self.memo, np.asarray(observation)[None], self.one_hot)[0]
        return encoded if self.one_hot else int(encoded)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["model"], state["memo"]  # rebuilt from the checkpoint: no torch pickle
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.model = _load(self.checkpoint)
        self.memo = CodeMemo(self.model)


# ---------------------------------------------------------------- vectorised wrappers
def _encode_batch(memo: CodeMemo, observations: np.ndarray, one_hot: bool) -> np.ndarray:
    """Codes (or one-hot rows) of a batch; unseen observations in one forward pass.

    The wrappers' encoders stay frozen in eval mode and their observation space was
    checked at construction, so this skips :meth:`ACStateModel.encode`'s per-call mode
    switching and checks.
    """
    codes = memo.encode(np.asarray(observations))
    if one_hot:
        return np.eye(memo.model.n_codes, dtype=np.float32)[codes]
    return codes


class VecACStateObservation(VecEnvWrapper):
    """SB3 ``VecEnvWrapper``: encode every env's observation in one forward pass.

    Terminal observations (``info["terminal_observation"]``, the last observation of an
    episode that the vec env auto-reset) are encoded in the same pass, so off-policy
    algorithms bootstrap from codes, not raw frames. Observations become ``int64[n_envs]``
    codes (``Discrete(n_codes)``) or ``float32[n_envs, n_codes]`` with ``one_hot``.

    Args:
        venv: a vec env whose (per-env) observation space matches the encoder.
        checkpoint: a folder written by :func:`~acstate_wrapper.checkpoint.save_model`
            (for example by :func:`pretrain_encoder`).
        one_hot: one-hot ``Box`` observations instead of ``Discrete``.

    Example:
        >>> from stable_baselines3.common.env_util import make_vec_env
        >>> import exo_envs
        >>> venv = make_vec_env("ExoEnvs/NineMaze-v0", n_envs=2, env_kwargs={"obs_type": "grid"})
        >>> VecACStateObservation(venv, "/no/such/folder")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        acstate_wrapper.checkpoint.CheckpointError: no config.json in /no/such/folder: ...
    """

    def __init__(self, venv: VecEnv, checkpoint: PathLike, one_hot: bool = False) -> None:
        self.checkpoint = os.fspath(checkpoint)
        self.model = _load(self.checkpoint)
        self.memo = CodeMemo(self.model)
        check_observation_space(
            venv.observation_space, self.model, self.checkpoint, "VecACStateObservation"
        )
        self.one_hot = one_hot
        super().__init__(venv, observation_space=_code_space(self.model.n_codes, one_hot))

    def reset(self) -> VecEnvObs:
        return _encode_batch(self.memo, self.venv.reset(), self.one_hot)

    def step_wait(self) -> VecEnvStepReturn:
        observations, rewards, dones, infos = self.venv.step_wait()
        finished = [i for i, info in enumerate(infos) if "terminal_observation" in info]
        batch = np.asarray(observations)
        if finished:
            terminal = np.stack([infos[i]["terminal_observation"] for i in finished])
            batch = np.concatenate([batch, terminal])
        encoded = _encode_batch(self.memo, batch, self.one_hot)
        for row, i in enumerate(finished, start=self.num_envs):
            infos[i]["terminal_observation"] = encoded[row] if self.one_hot else int(encoded[row])
        return encoded[: self.num_envs], rewards, dones, infos


class ACStateVectorObservation(VectorObservationWrapper, gym.utils.RecordConstructorArgs):
    """Gymnasium vector wrapper (for ``gym.make_vec``): encode a batch in one pass.

    Gymnasium's vector observation wrappers support the ``NEXT_STEP`` (default) and
    ``DISABLED`` autoreset modes, in which no final observation is reported in ``info``.

    Args:
        env: a vector env whose single observation space matches the encoder.
        checkpoint: a folder written by :func:`~acstate_wrapper.checkpoint.save_model`.
        one_hot: one-hot ``Box`` observations instead of ``Discrete``.

    Example:
        >>> import gymnasium as gym, exo_envs
        >>> envs = gym.make_vec("ExoEnvs/NineMaze-v0", num_envs=2, obs_type="grid")
        >>> ACStateVectorObservation(envs, "/no/such/folder")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        acstate_wrapper.checkpoint.CheckpointError: no config.json in /no/such/folder: ...
    """

    def __init__(self, env: VectorEnv, checkpoint: PathLike, one_hot: bool = False) -> None:
        checkpoint = os.fspath(checkpoint)
        gym.utils.RecordConstructorArgs.__init__(self, checkpoint=checkpoint, one_hot=one_hot)
        VectorObservationWrapper.__init__(self, env)
        self.model = _load(checkpoint)
        self.memo = CodeMemo(self.model)
        check_observation_space(
            env.single_observation_space, self.model, checkpoint, "ACStateVectorObservation"
        )
        self.checkpoint = checkpoint
        self.one_hot = one_hot
        self.single_observation_space = _code_space(self.model.n_codes, one_hot)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, env.num_envs
        )

    def observations(self, observations: np.ndarray) -> np.ndarray:
        """``int64[num_envs]`` codes, or ``float32[num_envs, n_codes]`` one-hot."""
        return _encode_batch(self.memo, observations, self.one_hot)


# ---------------------------------------------------------------- SB3 features extractor
FEATURES = ("quantized", "continuous")


class ACStateFeaturesExtractor(BaseFeaturesExtractor):
    """A pretrained AC-State encoder inside an SB3 policy.

    The features are the encoder's latent vectors (``features_dim = latent_dim``): the
    quantised code vectors (``features="quantized"``, the latent state itself) or the
    Gaussian means before quantisation (``"continuous"``, smoother to fine-tune).

    The encoder always keeps its pretrained weights and stays in evaluation mode (its
    training mode would add bottleneck noise and move the codebook): SB3's
    ``ortho_init`` re-initialisation does not reach it (:meth:`apply` skips it) and
    ``policy.set_training_mode(True)`` leaves it in eval mode. It is frozen unless
    ``fine_tune=True``, which lets the RL loss update its weights (the codebook stays).

    Images: SB3 transposes ``(H, W, C)`` images to channel-first (``VecTransposeImage``)
    and, unless ``normalize_images=False``, divides them by 255; the extractor accepts
    the transposed layout, and :meth:`policy_kwargs` sets ``normalize_images=False``
    because the encoder scales observations itself.

    Args:
        observation_space: the policy's observation space (the encoder's, possibly
            transposed to channel-first).
        checkpoint: a folder written by :func:`~acstate_wrapper.checkpoint.save_model`.
        fine_tune: train the encoder's weights with the policy.
        features: ``"quantized"`` or ``"continuous"``.

    Example:
        >>> kwargs = ACStateFeaturesExtractor.policy_kwargs("runs/encoder")
        >>> kwargs["features_extractor_kwargs"], kwargs["normalize_images"]
        ({'checkpoint': 'runs/encoder', 'fine_tune': False, 'features': 'quantized'}, False)
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        checkpoint: PathLike,
        fine_tune: bool = False,
        features: str = "quantized",
    ) -> None:
        if features not in FEATURES:
            raise ValueError(f"features must be one of {FEATURES}, got {features!r}")
        model = _load(checkpoint)
        super().__init__(observation_space, features_dim=model.config.bottleneck.latent_dim)
        self.channels_first = _is_transposed(observation_space, model)
        if not self.channels_first:
            check_observation_space(
                observation_space, model, checkpoint, "ACStateFeaturesExtractor"
            )
        self.encoder = model.requires_grad_(fine_tune)
        self.fine_tune = fine_tune
        self.output = features

    @staticmethod
    def policy_kwargs(
        checkpoint: PathLike, fine_tune: bool = False, features: str = "quantized"
    ) -> dict[str, Any]:
        """``policy_kwargs`` for an SB3 algorithm that uses this extractor."""
        return {
            "features_extractor_class": ACStateFeaturesExtractor,
            "features_extractor_kwargs": {
                "checkpoint": os.fspath(checkpoint),
                "fine_tune": fine_tune,
                "features": features,
            },
            "normalize_images": False,
        }

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        if self.channels_first:
            observations = observations.permute(0, 2, 3, 1)
        with torch.set_grad_enabled(self.fine_tune and torch.is_grad_enabled()):
            if self.output == "continuous":
                return self.encoder.features(observations)
            return self.encoder.forward_encode(observations).quantized.vectors

    def train(self, mode: bool = True) -> ACStateFeaturesExtractor:
        super().train(mode)
        self.encoder.eval()
        return self

    def apply(self, fn: Any) -> ACStateFeaturesExtractor:
        """Apply ``fn`` to this module but not to the pretrained encoder.

        SB3 re-initialises every ``Linear``/``Conv2d`` of the features extractor through
        ``apply`` when ``ortho_init=True``; that would erase the pretrained weights.
        """
        fn(self)
        return self


def _is_transposed(space: gym.Space, model: ACStateModel) -> bool:
    """Whether ``space`` is the encoder's ``(H, W, C)`` image transposed to ``(C, H, W)``."""
    shape = tuple(model.config.obs_shape)
    return (
        isinstance(space, spaces.Box)
        and len(shape) == 3
        and tuple(space.shape) == (shape[2], shape[0], shape[1])
        and np.dtype(space.dtype) == np.dtype(model.config.obs_dtype)
    )
