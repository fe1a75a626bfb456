"""Stable-Baselines3 integration: a vec-env wrapper that observes codes, and a features
extractor that puts a pretrained encoder inside a policy. The only module of the package
that imports Stable-Baselines3.
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from acstate_wrapper.integrations.encoder_source import (
    PathLike,
    check_observation_space,
    code_space,
    encode_batch,
    load_frozen,
)
from acstate_wrapper.nn.code_memo import CodeMemo
from acstate_wrapper.nn.model import ACStateModel

__all__ = ["ACStateFeaturesExtractor", "VecACStateObservation"]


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
        self.model = load_frozen(self.checkpoint)
        self.memo = CodeMemo(self.model)
        check_observation_space(
            venv.observation_space, self.model, self.checkpoint, "VecACStateObservation"
        )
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
        model = load_frozen(checkpoint)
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
