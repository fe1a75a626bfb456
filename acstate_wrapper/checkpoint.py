"""Saving and loading trained encoders without pickle, atomically and verifiably.

A checkpoint is a folder with ``weights.safetensors`` (tensors only: nothing in it can
execute code when loaded) and ``config.json`` (the :class:`ModelConfig`, free-form
``extra`` metadata, a format version and two SHA-256 digests: of the weights file and of
the model section).

What loading does and does not do:

* it never imports, executes or opens anything a file names: ``config.json`` is parsed
  as data, checked against a fixed schema (:func:`model_config_from_json`), and the
  weights are read with safetensors;
* every malformed field (wrong type, NaN or absurd bounds, a bad ``obs_shape``, an
  unknown key, sizes beyond :data:`MAX_PARAMETERS`, a file that is not UTF-8 JSON)
  raises :class:`CheckpointError` naming the field, *before* any module is allocated;
* the weights must be the very file the config was saved with (``weights_sha256``) and
  the model section must be unedited (``model_sha256``, and the copy of the section that
  the weights file's header holds), so a mixed folder (new weights, old config) or a
  hand-edited ``obs_low`` (even with ``model_sha256`` recomputed) is refused instead of
  silently changing codes. Only a complete forgery (new weights file, both digests
  recomputed) loads: that is a new checkpoint, which no loader can tell from a real one.

:func:`save_model` writes the folder to a temporary sibling and swaps it into place
(:mod:`acstate_wrapper.run_folder`): a reader sees the old or the new checkpoint.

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

import hashlib
import json
import math
import warnings
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors
from safetensors.torch import save_file

from acstate_wrapper import __version__
from acstate_wrapper.nn.bottleneck import QUANTIZERS, BottleneckConfig
from acstate_wrapper.nn.encoders import (
    ENCODER_KINDS,
    EncoderConfig,
    encoder_kind,
    image_layout,
)
from acstate_wrapper.nn.heads import HEAD_KINDS, target_pool
from acstate_wrapper.nn.model import ACStateModel, ModelConfig
from acstate_wrapper.run_folder import atomic_folder
from exo_envs.validation import check_choice, check_float, check_int

CHECKPOINT_FORMAT = 3
LEGACY_FORMATS = (2,)
"""Formats read with the schema check but without digests (they did not record them)."""
WEIGHTS_FILE = "weights.safetensors"
CONFIG_FILE = "config.json"
MAX_CONFIG_BYTES = 1 << 20
MODEL_METADATA = "acstate_model"
"""The key under which the weights file's own header repeats the model section."""
MAX_PARAMETERS = 1 << 27
"""The largest model a checkpoint may describe (134M parameters, 512 MiB in float32),
checked from the config before anything is allocated."""
OBS_DTYPES = ("uint8", "int8", "uint16", "int16", "int32", "int64", "float16", "float32", "float64")
MAX_OBS_ELEMENTS = 1 << 24
MAX_WIDTH = 8192


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, from another format, or does not fit its model."""


def _canonical(section: Any) -> bytes:
    return json.dumps(section, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def model_digest(model_section: dict[str, Any]) -> str:
    """SHA-256 of a config's ``model`` section in canonical JSON (what ``model_sha256`` holds)."""
    return hashlib.sha256(_canonical(model_section)).hexdigest()


def save_model(
    model: ACStateModel, folder: str | Path, extra: dict[str, Any] | None = None
) -> None:
    """Write ``model`` to ``folder`` atomically; ``extra`` (JSON data) is stored in the config.

    The folder is staged beside ``folder`` and swapped into place, so an existing
    checkpoint there stays whole until the new one is complete.

    Raises:
        ValueError: ``folder`` is a file or holds files other than a checkpoint's.
        TypeError: ``extra`` is not JSON-serialisable.
    """
    model_section = json.loads(json.dumps(asdict(model.config)))
    state = {name: t.detach().cpu().contiguous() for name, t in model.state_dict().items()}
    with atomic_folder(folder, owned=(WEIGHTS_FILE, CONFIG_FILE)) as staged:
        embedded = {MODEL_METADATA: _canonical(model_section).decode()}
        save_file(state, str(staged / WEIGHTS_FILE), metadata=embedded)
        meta = {
            "format": CHECKPOINT_FORMAT,
            "acstate_version": __version__,
            "model": model_section,
            "model_sha256": model_digest(model_section),
            "weights_sha256": hashlib.sha256((staged / WEIGHTS_FILE).read_bytes()).hexdigest(),
            "extra": extra or {},
        }
        (staged / CONFIG_FILE).write_text(json.dumps(meta, indent=2, allow_nan=False))


# ------------------------------------------------------------------ schema
def _fail(field: str, error: Exception | str) -> CheckpointError:
    return CheckpointError(f"config.json field {field}: {error}")


def _section(raw: Any, field: str, cls: type) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise _fail(field, f"must be a JSON object, got {type(raw).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise _fail(f"{field}.{unknown[0]}", f"unknown key (known: {sorted(known)})")
    return raw


def _get(raw: dict[str, Any], field: str, name: str, check, default: Any, *args: Any) -> Any:
    if name not in raw:
        return default
    try:
        return check(raw[name], name, *args)
    except (TypeError, ValueError) as error:
        raise _fail(f"{field}.{name}", error) from None


def _optional(check):
    return lambda value, name, *args: None if value is None else check(value, name, *args)


def _check_bool(value: Any, name: str) -> bool:
    if not isinstance(value, bool):
        raise TypeError(f"{name} must be true or false, got {value!r}")
    return value


def _check_shape(value: Any, name: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not 1 <= len(value) <= 4:
        raise ValueError(f"{name} must be a list of 1 to 4 positive ints, got {value!r}")
    shape = tuple(check_int(v, f"{name}[{i}]", 1, MAX_WIDTH) for i, v in enumerate(value))
    if math.prod(shape) > MAX_OBS_ELEMENTS:
        raise ValueError(f"{name} {shape} has more than {MAX_OBS_ELEMENTS} elements")
    return shape


def _check_levels(value: Any, name: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not 1 <= len(value) <= 8:
        raise ValueError(f"{name} must be a list of 1 to 8 ints, got {value!r}")
    levels = tuple(check_int(v, f"{name}[{i}]", 2, 64) for i, v in enumerate(value))
    if math.prod(levels) > 1 << 16:
        raise ValueError(f"{name} {levels} gives more than 65536 codes")
    return levels


def _check_channels(value: Any, name: str) -> tuple[int, int, int, int]:
    if not isinstance(value, list) or len(value) != 4:
        raise ValueError(f"{name} must be a list of 4 positive ints, got {value!r}")
    c1, c2, c3, c4 = (check_int(v, f"{name}[{i}]", 1, 1024) for i, v in enumerate(value))
    return c1, c2, c3, c4


def _encoder_config(raw: Any) -> EncoderConfig:
    raw = _section(raw, "model.encoder", EncoderConfig)
    d, f = EncoderConfig(), "model.encoder"
    return EncoderConfig(
        kind=_get(raw, f, "kind", check_choice, d.kind, ("auto", *ENCODER_KINDS)),
        hidden=_get(raw, f, "hidden", check_int, d.hidden, 1, MAX_WIDTH),
        out_dim=_get(raw, f, "out_dim", check_int, d.out_dim, 1, MAX_WIDTH),
        tile_width=_get(raw, f, "tile_width", _optional(check_int), d.tile_width, 1, MAX_WIDTH),
        token_pool=_get(raw, f, "token_pool", check_int, d.token_pool, 1, 1024),
        token_dim=_get(raw, f, "token_dim", check_int, d.token_dim, 1, MAX_WIDTH),
        mixer_depth=_get(raw, f, "mixer_depth", check_int, d.mixer_depth, 0, 64),
        token_mixing=_get(raw, f, "token_mixing", _check_bool, d.token_mixing),
        cnn_input=_get(raw, f, "cnn_input", check_int, d.cnn_input, 16, 4096),
        cnn_channels=_get(raw, f, "cnn_channels", _check_channels, d.cnn_channels),
    )


def _bottleneck_config(raw: Any) -> BottleneckConfig:
    raw = _section(raw, "model.bottleneck", BottleneckConfig)
    d, f = BottleneckConfig(), "model.bottleneck"
    return BottleneckConfig(
        latent_dim=_get(raw, f, "latent_dim", check_int, d.latent_dim, 1, 4096),
        quantizer=_get(raw, f, "quantizer", check_choice, d.quantizer, QUANTIZERS),
        n_codes=_get(raw, f, "n_codes", check_int, d.n_codes, 1, 1 << 16),
        fsq_levels=_get(raw, f, "fsq_levels", _check_levels, d.fsq_levels),
        ema_decay=_get(raw, f, "ema_decay", check_float, d.ema_decay, 0.0, 1.0),
        dead_code_threshold=_get(
            raw, f, "dead_code_threshold", check_float, d.dead_code_threshold, 0.0, 1e6
        ),
    )


def _required(raw: dict[str, Any], name: str) -> Any:
    if name not in raw:
        raise _fail(f"model.{name}", "missing")
    return raw[name]


def _bounds(raw: dict[str, Any], dtype: str) -> tuple[float, float]:
    low, high = (
        _get(raw, "model", name, check_float, _required(raw, name))
        for name in ("obs_low", "obs_high")
    )
    kind = np.dtype(dtype)
    info = np.iinfo(kind) if kind.kind in "iu" else np.finfo(kind)
    for name, value in (("obs_low", low), ("obs_high", high)):
        if not float(info.min) <= value <= float(info.max):
            raise _fail(f"model.{name}", f"{value} is outside the range of {dtype}")
    if not high > low:
        raise _fail("model.obs_high", f"must exceed obs_low ({low}), got {high}")
    return low, high


def parameter_bound(config: ModelConfig) -> int:
    """An upper bound on the parameters ``ACStateModel(config)`` allocates, from the config
    alone (so an absurd checkpoint is refused before anything is allocated)."""
    shape, enc, neck = config.obs_shape, config.encoder, config.bottleneck
    size = math.prod(shape)
    image = len(shape) == 3
    layout = image_layout(shape)
    kind = encoder_kind(shape, enc)
    first = size  # the widest input any first layer reads
    n_tiles = 1
    if kind == "cnn" and layout is not None:
        first = layout.pooled_size_bound(layout.cnn_pool(enc.cnn_input))
    elif kind == "tiles" and len(shape) >= 2:
        tile = enc.tile_width or shape[0]
        n_tiles = max(1, shape[1] // tile)
        pool = max(1, max(shape[0], tile) // enc.token_pool) if image else 1
        first = (shape[0] // pool + 1) * (tile // pool + 1) * (shape[2] if image else 1)
    target = size
    if image and layout is not None:
        target = layout.pooled_size_bound(target_pool(layout))
    width = max(
        enc.hidden, enc.out_dim, enc.token_dim, config.head_hidden, config.k_embedding,
        2 * neck.latent_dim + config.k_embedding, config.n_actions, 64,
        4 * max(enc.cnn_channels),
    )  # fmt: skip
    mixing = 4 * n_tiles * n_tiles * enc.mixer_depth if enc.token_mixing else 0
    return (
        (first + target + n_tiles) * width
        + width * width * (3 * enc.mixer_depth + 8)
        + mixing
        + 3 * neck.n_codes * neck.latent_dim
        + (config.max_k + 1) * config.k_embedding
    )


def model_config_from_json(raw: Any) -> ModelConfig:
    """Validate a checkpoint's ``model`` section against the schema; build its ModelConfig.

    Raises:
        CheckpointError: naming the first malformed field.

    Example:
        >>> model_config_from_json({"obs_shape": [4], "obs_dtype": "float32", "obs_low": 0,
        ...     "obs_high": float("nan"), "n_actions": 3, "max_k": 5})
        Traceback (most recent call last):
        ...
        acstate_wrapper.checkpoint.CheckpointError: config.json field model.obs_high: obs_high must be finite, got nan
    """  # noqa: E501
    raw = _section(raw, "model", ModelConfig)
    d = ModelConfig(
        obs_shape=(1,), obs_dtype="float32", obs_low=0.0, obs_high=1.0, n_actions=1, max_k=1
    )
    shape = _get(raw, "model", "obs_shape", _check_shape, _required(raw, "obs_shape"))
    dtype = _get(raw, "model", "obs_dtype", check_choice, _required(raw, "obs_dtype"), OBS_DTYPES)
    low, high = _bounds(raw, dtype)
    config = ModelConfig(
        obs_shape=shape,
        obs_dtype=dtype,
        obs_low=low,
        obs_high=high,
        n_actions=_get(raw, "model", "n_actions", check_int, _required(raw, "n_actions"), 1, 4096),
        max_k=_get(raw, "model", "max_k", check_int, _required(raw, "max_k"), 1, 100_000),
        encoder=_encoder_config(raw.get("encoder", {})),
        bottleneck=_bottleneck_config(raw.get("bottleneck", {})),
        head_hidden=_get(raw, "model", "head_hidden", check_int, d.head_hidden, 1, MAX_WIDTH),
        k_embedding=_get(raw, "model", "k_embedding", check_int, d.k_embedding, 1, MAX_WIDTH),
        head=_get(raw, "model", "head", _optional(check_choice), d.head, HEAD_KINDS),
    )
    bound = parameter_bound(config)
    if bound > MAX_PARAMETERS:
        raise CheckpointError(
            f"config.json describes a model of up to {bound:,} parameters, more than the "
            f"{MAX_PARAMETERS:,} a checkpoint may hold (head_hidden, hidden, obs_shape, ...): "
            "refused before allocating it"
        )
    return config


# ------------------------------------------------------------------ reading
def read_config(folder: str | Path) -> dict[str, Any]:
    """The checkpoint's JSON metadata, checked for size, encoding, JSON, format and layout.

    The ``model`` section is checked by :func:`load_model`; ``extra`` is returned as data
    (a JSON object) and nothing in it is acted upon here.
    """
    path = Path(folder) / CONFIG_FILE
    if not path.is_file():
        raise CheckpointError(
            f"no {CONFIG_FILE} in {folder}: pass the folder written by save_model "
            "(or `acstate discover --out`)"
        )
    if path.stat().st_size > MAX_CONFIG_BYTES:
        raise CheckpointError(f"{path} is larger than {MAX_CONFIG_BYTES} bytes; not a checkpoint")
    try:
        meta = json.loads(path.read_bytes().decode("utf-8"), parse_constant=_no_constant)
    except UnicodeDecodeError as error:
        raise CheckpointError(
            f"{path} is not UTF-8 text ({error}); the checkpoint is corrupt"
        ) from None
    except (json.JSONDecodeError, ValueError, RecursionError) as error:
        raise CheckpointError(
            f"{path} is not valid JSON ({error}); the checkpoint is corrupt"
        ) from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path} must hold a JSON object, got {type(meta).__name__}")
    version = meta.get("format")
    if isinstance(version, bool) or version not in (CHECKPOINT_FORMAT, *LEGACY_FORMATS):
        raise CheckpointError(
            f"{path} has checkpoint format {version!r}; this version of acstate "
            f"({__version__}) reads format {CHECKPOINT_FORMAT}"
        )
    if not isinstance(meta.get("extra", {}), dict):
        raise _fail("extra", f"must be a JSON object, got {type(meta['extra']).__name__}")
    if version == CHECKPOINT_FORMAT:
        for name in ("model_sha256", "weights_sha256"):
            value = meta.get(name)
            if not (isinstance(value, str) and len(value) == 64 and _is_hex(value)):
                raise _fail(name, f"must be a 64-digit hex SHA-256, got {value!r}")
    return meta


def _embedded_model(data: bytes) -> bytes | None:
    """The model section stored in a safetensors header's metadata, canonical, or None.

    The header is 8 bytes of little-endian length, then that many bytes of JSON."""
    if len(data) < 8:
        return None
    length = int.from_bytes(data[:8], "little")
    if length > min(len(data) - 8, MAX_CONFIG_BYTES):
        return None
    try:
        header = json.loads(data[8 : 8 + length].decode("utf-8"), parse_constant=_no_constant)
        section = json.loads(header["__metadata__"][MODEL_METADATA], parse_constant=_no_constant)
        return _canonical(section)
    except (ValueError, KeyError, TypeError, RecursionError):
        return None


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not allowed (JSON has no NaN or Infinity)")


def _is_hex(text: str) -> bool:
    return all(c in "0123456789abcdef" for c in text)


ADDED_BUFFERS = ("quantizer.alias",)
"""Buffers newer than the checkpoint format: a file without them loads with their
defaults (no merged codes; see ``VectorQuantizer._load_from_state_dict``)."""


def load_model(folder: str | Path) -> ACStateModel:
    """Rebuild a model saved by :func:`save_model`, in evaluation mode.

    Raises:
        CheckpointError: a missing, corrupt, edited or mixed checkpoint (see the module
            docstring), naming the field or file at fault.
    """
    meta = read_config(folder)
    config = model_config_from_json(meta.get("model"))
    weights_path = Path(folder) / WEIGHTS_FILE
    if meta["format"] == CHECKPOINT_FORMAT:
        if model_digest(meta["model"]) != meta["model_sha256"]:
            raise CheckpointError(
                f"{folder}/{CONFIG_FILE}: the model section was changed after saving (its "
                "SHA-256 differs from model_sha256); the weights would be read with another "
                "architecture or scaling. Restore the file, or retrain and save again"
            )
    else:
        warnings.warn(
            f"{folder} is a format-{meta['format']} checkpoint without digests: its weights "
            "and config cannot be checked against each other; load and save it again to add "
            "them",
            stacklevel=2,
        )
    model = ACStateModel(config)
    expected = model.state_dict()
    limit = sum(t.numel() * t.element_size() for t in expected.values()) + MAX_CONFIG_BYTES
    try:
        if weights_path.stat().st_size > limit:
            raise CheckpointError(
                f"{weights_path} is larger than the model its config describes; it is corrupt"
            )
        data = weights_path.read_bytes()
    except OSError as error:
        raise CheckpointError(
            f"{weights_path} cannot be read ({error}); the checkpoint is corrupt"
        ) from None
    if (
        meta["format"] == CHECKPOINT_FORMAT
        and hashlib.sha256(data).hexdigest() != meta["weights_sha256"]
    ):
        raise CheckpointError(
            f"{weights_path} is not the file {CONFIG_FILE} was saved with (its SHA-256 differs "
            "from weights_sha256): the folder mixes two checkpoints, or a file was edited or "
            "truncated. Save the model again"
        )
    try:
        state = load_safetensors(data)
    except (SafetensorError, ValueError, RuntimeError) as error:
        raise CheckpointError(
            f"{weights_path} cannot be read ({error}); the checkpoint is corrupt"
        ) from None
    if meta["format"] == CHECKPOINT_FORMAT and _embedded_model(data) != _canonical(meta["model"]):
        raise CheckpointError(
            f"{folder}/{CONFIG_FILE}: its model section differs from the one saved inside "
            f"{WEIGHTS_FILE} (edited and re-signed?); the weights would be read with another "
            "architecture or scaling. Restore the file, or retrain and save again"
        )
    missing = sorted(set(expected) - set(state) - set(ADDED_BUFFERS))
    unexpected = sorted(set(state) - set(expected))
    wrong = [
        f"{name}: file {tuple(state[name].shape)} {state[name].dtype} vs model "
        f"{tuple(expected[name].shape)} {expected[name].dtype}"
        for name in sorted(set(state) & set(expected))
        if state[name].shape != expected[name].shape or state[name].dtype != expected[name].dtype
    ]
    if missing or unexpected or wrong:
        raise CheckpointError(
            f"{folder}: weights do not fit the config (missing {missing[:3]}, unexpected "
            f"{unexpected[:3]}, mismatched {wrong[:3]})"
        )
    model.load_state_dict({name: torch.as_tensor(value) for name, value in state.items()})
    return model.eval()
