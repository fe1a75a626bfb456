"""What every integration shares: load a frozen encoder, check an env's observation space
against it, the code space it observes, and batched encoding through a :class:`CodeMemo`."""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from acstate_wrapper.checkpoint import CheckpointError, load_model
from acstate_wrapper.nn.code_memo import CodeMemo
from acstate_wrapper.nn.model import ACStateModel

PathLike = str | os.PathLike[str]


def expected_space(model: ACStateModel) -> str:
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
            f"{who}: {source} encodes {expected_space(model)} observations, but the env's "
            f"observation space is {space} ({type(space).__name__}, not Box). {fix}"
        )
    if tuple(space.shape) != tuple(model.config.obs_shape):
        raise ValueError(
            f"{who}: {source} encodes {expected_space(model)} observations, but the env's "
            f"observation space is {space} (shape {space.shape}). {fix}"
        )
    if np.dtype(space.dtype) != np.dtype(model.config.obs_dtype):
        raise TypeError(
            f"{who}: {source} encodes {expected_space(model)} observations, but the env's "
            f"observation space is {space} (dtype {space.dtype}). {fix}"
        )


def code_space(n_codes: int, one_hot: bool) -> spaces.Space:
    if one_hot:
        return spaces.Box(0.0, 1.0, shape=(n_codes,), dtype=np.float32)
    return spaces.Discrete(n_codes)


def load_frozen(checkpoint: PathLike) -> ACStateModel:
    """Load a frozen encoder in eval mode; refuse one saved before quantization started."""
    model = load_model(checkpoint)
    if not bool(model.quantizer.initialised):
        raise CheckpointError(
            f"{checkpoint}: the encoder was saved before quantization started (its codebook "
            "is not initialised), so it has no discrete codes; save the model that "
            "acstate_wrapper.training.train returns, or train for more steps"
        )
    return model.requires_grad_(False)


def encode_batch(memo: CodeMemo, observations: np.ndarray, one_hot: bool) -> np.ndarray:
    """Codes (or one-hot rows) of a batch; unseen observations in one forward pass.

    The wrappers' encoders stay frozen in eval mode and their observation space was
    checked at construction, so this skips :meth:`ACStateModel.encode`'s per-call mode
    switching and checks.
    """
    codes = memo.encode(np.asarray(observations))
    if one_hot:
        return np.eye(memo.model.n_codes, dtype=np.float32)[codes]
    return codes
