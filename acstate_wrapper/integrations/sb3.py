"""Stable-Baselines3 integration: a vec-env wrapper that observes codes, and a features
extractor that puts a pretrained encoder inside a policy. The only module of the package
that imports Stable-Baselines3.
"""

from __future__ import annotations

import json
import os
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn
from torch import nn

from acstate_wrapper.checkpoint import (
    CHECKPOINT_FORMAT,
    CheckpointError,
    model_config_from_json,
    read_config,
)
from acstate_wrapper.integrations.encoder_source import (
    PathLike,
    check_observation_space,
    code_space,
    encode_batch,
    load_frozen,
)
from acstate_wrapper.integrations.pretraining import sub_env_to_pretrain_on, wrapped_encoder
from acstate_wrapper.nn.code_memo import CodeMemo
from acstate_wrapper.nn.device import resolve_device
from acstate_wrapper.nn.model import ACStateModel, ModelConfig
from acstate_wrapper.training.trainer import TrainConfig

__all__ = ["ACStateFeaturesExtractor", "VecACStateObservation", "encoder_config_json"]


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
        device: where to encode (default ``"cpu"``; ``"auto"``, ``"cuda"``, ``"cuda:N"``,
            ``"mps"``); the codes come back as numpy arrays whatever the agent's device.
        pretrain_steps, train_config, seed, save_dir, progress: instead of
            ``checkpoint``, pretrain on a copy of one sub-env, as
            :class:`~acstate_wrapper.integrations.gym_wrappers.ACStateObservation` does
            on its env (see
            :func:`~acstate_wrapper.integrations.pretraining.sub_env_to_pretrain_on`).

    Example:
        >>> from stable_baselines3.common.env_util import make_vec_env
        >>> import exo_envs
        >>> venv = make_vec_env("ExoEnvs/NineMaze-v0", n_envs=2, env_kwargs={"obs_type": "grid"})
        >>> VecACStateObservation(venv, "/no/such/folder")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        acstate_wrapper.checkpoint.CheckpointError: no config.json in /no/such/folder: ...
    """

    def __init__(
        self,
        venv: VecEnv,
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
        self.checkpoint, self.model = wrapped_encoder(
            "VecACStateObservation",
            lambda: sub_env_to_pretrain_on(venv),
            venv.observation_space,
            checkpoint,
            device,
            pretrain_steps,
            train_config,
            seed,
            save_dir,
            progress,
        )
        self.memo = CodeMemo(self.model)
        self.one_hot = one_hot
        super().__init__(venv, observation_space=code_space(self.model.n_codes, one_hot))

    def reset(self) -> VecEnvObs:
        return encode_batch(self.memo, self.venv.reset(), self.one_hot)

    def step_wait(self) -> VecEnvStepReturn:
        observations, rewards, dones, infos = self.venv.step_wait()
        finished = [i for i, info in enumerate(infos) if "terminal_observation" in info]
        batch = np.asarray(observations)
        if finished:
            terminal = np.stack([infos[i]["terminal_observation"] for i in finished])
            batch = np.concatenate([batch, terminal])
        encoded = encode_batch(self.memo, batch, self.one_hot)
        for row, i in enumerate(finished, start=self.num_envs):
            infos[i]["terminal_observation"] = encoded[row] if self.one_hot else int(encoded[row])
        return encoded[: self.num_envs], rewards, dones, infos


FEATURES = ("quantized", "continuous")


def encoder_config_json(checkpoint: PathLike) -> str:
    """The JSON text that rebuilds the architecture of the encoder saved in ``checkpoint``.

    Only plain text: it travels in the ``features_extractor_kwargs`` that SB3 stores in a
    saved agent, so loading the agent needs no encoder folder and runs no pickled code
    of ours; the weights travel in the policy's ``state_dict``.
    """
    meta = read_config(checkpoint)
    return json.dumps({"format": meta["format"], "model": meta["model"]}, sort_keys=True)


def _config_from_json(text: str) -> ModelConfig:
    try:
        meta = json.loads(text)
        if meta.get("format") != CHECKPOINT_FORMAT:
            raise CheckpointError(
                f"encoder_config has checkpoint format {meta.get('format')!r}; this version "
                f"of acstate reads format {CHECKPOINT_FORMAT}"
            )
        return model_config_from_json(meta["model"])
    except (json.JSONDecodeError, AttributeError, KeyError, TypeError) as error:
        raise CheckpointError(
            f"encoder_config is not the JSON that encoder_config_json writes ({error!r}); "
            "build the kwargs with ACStateFeaturesExtractor.policy_kwargs(checkpoint)"
        ) from None


class ACStateFeaturesExtractor(BaseFeaturesExtractor):
    """A pretrained AC-State encoder inside an SB3 policy.

    The features are the encoder's latent vectors (``features_dim = latent_dim``): the
    quantized code vectors (``features="quantized"``, the latent state itself) or the
    Gaussian means before quantization (``"continuous"``, smoother to fine-tune).

    The encoder always keeps its pretrained weights and stays in evaluation mode (its
    training mode would add bottleneck noise and move the codebook): SB3's
    ``ortho_init`` re-initialisation does not reach it (:meth:`apply` skips it) and
    ``policy.set_training_mode(True)`` leaves it in eval mode. It is frozen unless
    ``fine_tune=True``, which lets the RL loss update its weights (the codebook stays).

    Devices: the encoder, its weights and its buffers (scaling, codebook) are a submodule
    of the policy, so they follow SB3's ``policy.to(device)``: choose the device with the
    algorithm's ``device=`` argument. ``device`` here only says where the encoder is
    built, for use outside a policy; observations on another device are moved to it.

    Saved agents are self-contained: the encoder's weights are part of the policy's
    ``state_dict`` (SB3's ``policy.pth``) and :meth:`policy_kwargs` puts its architecture
    in the kwargs as JSON text (``encoder_config``), so ``PPO.load``/``DQN.load`` rebuild
    the encoder from the saved agent alone, with any fine-tuned weights, after the
    encoder folder has been moved or deleted. The folder is read only when a new policy
    is built (and when it still holds the same architecture, though the saved weights
    then replace what it holds).

    Images: SB3 transposes ``(H, W, C)`` images to channel-first (``VecTransposeImage``)
    and, unless ``normalize_images=False``, divides them by 255; the extractor accepts
    the transposed layout, and :meth:`policy_kwargs` sets ``normalize_images=False``
    because the encoder scales observations itself.

    Args:
        observation_space: the policy's observation space (the encoder's, possibly
            transposed to channel-first).
        checkpoint: a folder written by :func:`~acstate_wrapper.checkpoint.save_model`,
            where a new policy's encoder weights come from.
        fine_tune: train the encoder's weights with the policy.
        features: ``"quantized"`` or ``"continuous"``.
        encoder_config: the encoder's architecture as :func:`encoder_config_json` text;
            with it, the encoder is built without the folder and its weights come from
            the saved policy state when SB3 loads an agent.
        device: where to build the encoder (default ``"cpu"``; ``"auto"``, ``"cuda"``,
            ...); inside a policy it then follows the policy's device.

    Example:
        >>> import json, tempfile
        >>> from acstate_wrapper.checkpoint import save_model
        >>> from acstate_wrapper.nn.model import ModelConfig
        >>> folder = tempfile.mkdtemp()
        >>> save_model(ACStateModel(ModelConfig(obs_shape=(4,), obs_dtype="float32",
        ...     obs_low=0.0, obs_high=1.0, n_actions=3, max_k=5)), folder)
        >>> kwargs = ACStateFeaturesExtractor.policy_kwargs(folder)["features_extractor_kwargs"]
        >>> sorted(kwargs), json.loads(kwargs["encoder_config"])["model"]["n_actions"]
        (['checkpoint', 'encoder_config', 'features', 'fine_tune'], 3)
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        checkpoint: PathLike | None = None,
        fine_tune: bool = False,
        features: str = "quantized",
        encoder_config: str | None = None,
        device: str = "cpu",
    ) -> None:
        target = resolve_device(device)
        if features not in FEATURES:
            raise ValueError(f"features must be one of {FEATURES}, got {features!r}")
        if checkpoint is None and encoder_config is None:
            raise TypeError(
                "ACStateFeaturesExtractor needs checkpoint= (an encoder folder) or "
                "encoder_config=; build the kwargs with "
                "ACStateFeaturesExtractor.policy_kwargs(checkpoint)"
            )
        model, self._missing_weights = _build_encoder(checkpoint, encoder_config)
        super().__init__(observation_space, features_dim=model.config.bottleneck.latent_dim)
        self.channels_first = _is_transposed(observation_space, model)
        if not self.channels_first:
            check_observation_space(
                observation_space, model, checkpoint, "ACStateFeaturesExtractor"
            )
        self.encoder = model.requires_grad_(fine_tune).to(target)
        self.fine_tune = fine_tune
        self.output = features
        self.register_load_state_dict_post_hook(_weights_loaded)

    @staticmethod
    def policy_kwargs(
        checkpoint: PathLike, fine_tune: bool = False, features: str = "quantized"
    ) -> dict[str, Any]:
        """``policy_kwargs`` for an SB3 algorithm that uses this extractor.

        Besides the folder they carry the encoder's architecture as JSON text, so the
        agent that SB3 saves loads without the folder.
        """
        return {
            "features_extractor_class": ACStateFeaturesExtractor,
            "features_extractor_kwargs": {
                "checkpoint": os.fspath(checkpoint),
                "fine_tune": fine_tune,
                "features": features,
                "encoder_config": encoder_config_json(checkpoint),
            },
            "normalize_images": False,
        }

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        if self._missing_weights is not None:
            raise RuntimeError(
                "ACStateFeaturesExtractor: the encoder's weights were never loaded "
                f"({self._missing_weights}). A new policy takes them from its checkpoint "
                "folder; an agent loaded with PPO.load/DQN.load takes them from its saved "
                "policy state."
            )
        observations = observations.to(self.encoder.device)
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


def _build_encoder(
    checkpoint: PathLike | None, encoder_config: str | None
) -> tuple[ACStateModel, str | None]:
    """The encoder, and why its weights are still missing (None once they are loaded).

    Without ``encoder_config`` the folder is the only source (and must load). With it,
    the folder's weights are used when it holds that architecture; otherwise the model
    is built from the config and waits for a saved ``state_dict``.
    """
    if encoder_config is None:
        return load_frozen(checkpoint), None
    config = _config_from_json(encoder_config)
    if checkpoint is None:
        return ACStateModel(config).eval(), "no checkpoint folder was given"
    try:
        model = load_frozen(checkpoint)
    except CheckpointError as error:
        return ACStateModel(config).eval(), str(error)
    if model.config != config:
        reason = f"{checkpoint} now holds an encoder of another architecture than encoder_config"
        return ACStateModel(config).eval(), reason
    return model, None


def _weights_loaded(module: nn.Module, incompatible: Any) -> None:
    """After ``load_state_dict``: the extractor's encoder holds the saved weights."""
    if not incompatible.missing_keys and bool(module.encoder.quantizer.initialised):
        module._missing_weights = None


def _is_transposed(space: gym.Space, model: ACStateModel) -> bool:
    """Whether ``space`` is the encoder's ``(H, W, C)`` image transposed to ``(C, H, W)``."""
    shape = tuple(model.config.obs_shape)
    return (
        isinstance(space, spaces.Box)
        and len(shape) == 3
        and tuple(space.shape) == (shape[2], shape[0], shape[1])
        and np.dtype(space.dtype) == np.dtype(model.config.obs_dtype)
    )
