"""Codes of a frozen encoder, remembered so that a repeated observation costs a lookup."""

from __future__ import annotations

import numpy as np
import torch

from acstate_wrapper.nn.model import ACStateModel


class CodeMemo:
    """Codes of a frozen encoder, remembered by the part of the observation they depend on.

    A tile-token encoder's code depends only on its selected tile, which takes a few
    dozen distinct values in a maze however the other tiles move, so after warm-up
    almost every observation is a dictionary lookup instead of a forward pass (on small
    observations a forward pass costs several times the env step). Other encoders are
    keyed by the whole observation. At most ``max_entries`` are kept (then it starts
    afresh), so memory stays bounded when keys rarely repeat.
    """

    def __init__(self, model: ACStateModel, max_entries: int = 65_536) -> None:
        self.model, self.max_entries = model, max_entries
        self.codes: dict[bytes, int] = {}
        self.tile = model.code_columns()

    def encode(self, observations: np.ndarray) -> np.ndarray:
        """``int64[B]`` codes of a batch; only observations not seen before are encoded."""
        if not len(observations):
            return np.zeros(0, np.int64)
        keyed = observations if self.tile is None else observations[:, :, self.tile]
        flat = np.ascontiguousarray(keyed).tobytes()  # one copy, then cheap byte slices
        size = len(flat) // len(keyed)
        keys = [flat[i * size : (i + 1) * size] for i in range(len(keyed))]
        missing = [i for i, key in enumerate(keys) if key not in self.codes]
        if len(self.codes) + len(missing) > self.max_entries:
            self.codes.clear()
            missing = list(range(len(keys)))
        if missing:
            with torch.inference_mode():
                batch = torch.from_numpy(np.ascontiguousarray(observations[missing]))
                found = self.model.forward_encode(batch).quantized.codes.tolist()
            self.codes.update((keys[i], code) for i, code in zip(missing, found, strict=True))
        return np.fromiter((self.codes[key] for key in keys), np.int64, len(keys))
