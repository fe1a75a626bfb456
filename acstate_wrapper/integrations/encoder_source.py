"""What every integration shares: load a frozen encoder onto a device, check an env's
observation space against it, the code space it observes, and batched encoding through a
:class:`CodeMemo` (numpy codes from any device)."""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from acstate_wrapper.checkpoint import CheckpointError, load_model
from acstate_wrapper.nn.code_memo import CodeMemo
from acstate_wrapper.nn.device import resolve_device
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


def load_frozen(checkpoint: PathLike, device: str = "cpu") -> ACStateModel:
    """Load a frozen encoder in eval mode on ``device`` (see
    :func:`~acstate_wrapper.nn.device.resolve_device`); refuse one saved before
    quantization started."""
    target = resolve_device(device)
    model = load_model(checkpoint)
    if not bool(model.quantizer.initialised):
        raise CheckpointError(
            f"{checkpoint}: the encoder was saved before quantization started (its codebook "
            "is not initialised), so it has no discrete codes; save the model that "
            "acstate_wrapper.training.train returns, or train for more steps"
        )
    return model.requires_grad_(False).to(target)


def checked_batch(
    observations: np.ndarray, model: ACStateModel, space: spaces.Box | None = None
) -> np.ndarray:
    """``observations`` as the encoder's dtype, after checking they are ones it can encode.

    A float observation from a float space of another precision (a float64 array from a
    float32 ``Box``, say) is cast; an observation of the wrong shape, with NaN or inf, or
    (given ``space``) outside the space's bounds raises instead of returning a code.

    Raises:
        ValueError: the wrong shape, NaN or inf, or values outside ``space``.
        TypeError: a dtype that cannot be cast safely (floats for an integer encoder).

    Example:
        >>> from acstate_wrapper.nn.model import ModelConfig
        >>> model = ACStateModel(ModelConfig(obs_shape=(2,), obs_dtype="float32",
        ...                                  obs_low=0.0, obs_high=1.0, n_actions=2, max_k=2))
        >>> checked_batch(np.array([[0.5, np.nan]]), model)
        Traceback (most recent call last):
        ...
        ValueError: observation 0 has NaN or inf values; the encoder needs finite observations
    """
    batch = np.asarray(observations)
    expected = tuple(model.config.obs_shape)
    if batch.shape[1:] != expected:
        raise ValueError(
            f"an observation of shape {batch.shape[1:]} was given; the encoder encodes shape "
            f"{expected} (check the env's wrappers, or pass one observation, not a batch)"
        )
    dtype = np.dtype(model.config.obs_dtype)
    if batch.dtype.kind == "f":
        finite = np.isfinite(batch.reshape(len(batch), -1)).all(axis=1)
        if not finite.all():
            raise ValueError(
                f"observation {int(np.argmin(finite))} has NaN or inf values; the encoder needs "
                "finite observations"
            )
    if batch.dtype != dtype and not (batch.dtype.kind in "biu" or dtype.kind == "f"):
        raise TypeError(
            f"observations of dtype {batch.dtype} cannot be encoded by an encoder trained on "
            f"{dtype} without losing values; convert them (or wrap an env that yields {dtype})"
        )
    if space is not None and len(batch):
        low, high = space.low, space.high
        if low.min() == low.max() and high.min() == high.max():  # scalar bounds: one pass
            outside = batch.min() < low.flat[0] or batch.max() > high.flat[0]
        else:
            outside = bool(np.any(batch < low) or np.any(batch > high))
        if outside:
            raise ValueError(
                f"observations outside the observation space {space} (values from "
                f"{batch.min()} to {batch.max()}); the encoder only knows observations the "
                "env can produce"
            )
    return batch.astype(dtype, copy=False)


def encode_batch(
    memo: CodeMemo, observations: np.ndarray, one_hot: bool, space: spaces.Box | None = None
) -> np.ndarray:
    """Codes (or one-hot rows) of a batch; unseen observations in one forward pass.

    The observations are checked first (:func:`checked_batch`); the encoder stays
    frozen in eval mode, so this skips :meth:`ACStateModel.encode`'s mode switching.
    """
    codes = memo.encode(checked_batch(observations, memo.model, space))
    if one_hot:
        return np.eye(memo.model.n_codes, dtype=np.float32)[codes]
    return codes
