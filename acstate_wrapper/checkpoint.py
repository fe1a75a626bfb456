"""Saving and loading trained encoders without pickle.

A checkpoint is a folder with ``weights.safetensors`` (tensors only: nothing in it can
execute code when loaded) and ``config.json`` (the :class:`ModelConfig`, the selected
tile and a format version). Loading rebuilds the model from the JSON and checks every
tensor's shape before it touches the weights.

Example:
    >>> import tempfile
    >>> from acstate_wrapper.nn.model import ACStateModel, ModelConfig
    >>> model = ACStateModel(ModelConfig(obs_shape=(4,), obs_dtype="float32", obs_low=0.0,
    ...                                  obs_high=1.0, n_actions=3, max_k=5))
    >>> folder = tempfile.mkdtemp()
    >>> save_model(model, folder)
    >>> load_model(folder).config == model.config
    True
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from acstate_wrapper import __version__
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.nn.encoders import EncoderConfig
from acstate_wrapper.nn.model import ACStateModel, ModelConfig

CHECKPOINT_FORMAT = 2
WEIGHTS_FILE = "weights.safetensors"
CONFIG_FILE = "config.json"


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, from another format, or does not fit its model."""


def save_model(
    model: ACStateModel, folder: str | Path, extra: dict[str, Any] | None = None
) -> None:
    """Write ``model`` to ``folder`` (created if needed); ``extra`` is stored in the JSON."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {name: tensor.detach().contiguous() for name, tensor in model.state_dict().items()}
    save_file(state, str(folder / WEIGHTS_FILE))
    meta = {
        "format": CHECKPOINT_FORMAT,
        "acstate_version": __version__,
        "model": asdict(model.config),
        "extra": extra or {},
    }
    (folder / CONFIG_FILE).write_text(json.dumps(meta, indent=2))


def _model_config(raw: dict[str, Any]) -> ModelConfig:
    raw = dict(raw)
    encoder = EncoderConfig(**raw.pop("encoder"))
    bottleneck_raw = dict(raw.pop("bottleneck"))
    bottleneck_raw["fsq_levels"] = tuple(bottleneck_raw["fsq_levels"])
    raw["obs_shape"] = tuple(raw["obs_shape"])
    return ModelConfig(encoder=encoder, bottleneck=BottleneckConfig(**bottleneck_raw), **raw)


def read_config(folder: str | Path) -> dict[str, Any]:
    """The checkpoint's JSON metadata, validated for format."""
    path = Path(folder) / CONFIG_FILE
    if not path.is_file():
        raise CheckpointError(
            f"no {CONFIG_FILE} in {folder}: pass the folder written by save_model "
            "(or `acstate discover --out`)"
        )
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise CheckpointError(
            f"{path} is not valid JSON ({error}); the checkpoint is corrupt"
        ) from None
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path} has checkpoint format {meta.get('format')!r}; this version of acstate "
            f"({__version__}) reads format {CHECKPOINT_FORMAT}"
        )
    return meta


def load_model(folder: str | Path) -> ACStateModel:
    """Rebuild a model saved by :func:`save_model`, in evaluation mode."""
    meta = read_config(folder)
    try:
        config = _model_config(meta["model"])
    except (KeyError, TypeError) as error:
        raise CheckpointError(
            f"{folder}: the model config does not match this version: {error}"
        ) from None
    model = ACStateModel(config)
    try:
        state = load_file(str(Path(folder) / WEIGHTS_FILE))
    except (SafetensorError, OSError, FileNotFoundError) as error:
        raise CheckpointError(
            f"{folder}/{WEIGHTS_FILE} cannot be read ({error}); the checkpoint is corrupt"
        ) from None
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    wrong = [
        f"{name}: file {tuple(state[name].shape)} vs model {tuple(expected[name].shape)}"
        for name in sorted(set(state) & set(expected))
        if state[name].shape != expected[name].shape
    ]
    if missing or unexpected or wrong:
        raise CheckpointError(
            f"{folder}: weights do not fit the config (missing {missing[:3]}, unexpected "
            f"{unexpected[:3]}, mismatched {wrong[:3]})"
        )
    model.load_state_dict({name: torch.as_tensor(value) for name, value in state.items()})
    return model.eval()
