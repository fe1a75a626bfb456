"""Codes of a frozen encoder, remembered so that a repeated observation costs a lookup.

Example:
    >>> import numpy as np
    >>> from acstate_wrapper.nn.model import ACStateModel, ModelConfig
    >>> model = ACStateModel(ModelConfig(obs_shape=(4,), obs_dtype="float32", obs_low=0.0,
    ...                                  obs_high=1.0, n_actions=3, max_k=5)).eval()
    >>> memo = CodeMemo(model, max_bytes=1 << 20)
    >>> _ = memo.encode(np.zeros((3, 4), np.float32))
    >>> memo.hits, memo.misses, round(memo.hit_rate, 3)
    (2, 1, 0.667)
"""

from __future__ import annotations

import hashlib
import sys
import threading

import numpy as np
import torch

from acstate_wrapper.nn.model import ACStateModel

DEFAULT_MAX_BYTES = 256 * 2**20
"""The default memory budget of one :class:`CodeMemo` (256 MiB)."""

DIGEST_ABOVE = 64
"""Keys longer than this many bytes are replaced by a 16-byte BLAKE2b digest."""

_ENTRY_OVERHEAD = sys.getsizeof(b"") + sys.getsizeof(1 << 20) + 48
"""Bytes per entry besides the key's content: the bytes object's header, the code's int
object (ints above 256 are not shared) and the dict's slot and index with its spare
capacity; measured with tracemalloc, a million 16-byte keys took 123 bytes each (this
estimate: 125)."""


class CodeMemo:
    """Codes of a frozen encoder, remembered by the part of the observation they depend on.

    A tile-token encoder's code depends only on its selected tile, which takes a few
    dozen distinct values in a maze however the other tiles move, so after warm-up
    almost every observation is a dictionary lookup instead of a forward pass (on small
    observations a forward pass costs several times the env step). Other encoders are
    keyed by the whole observation.

    Memory is bounded in bytes: keys longer than :data:`DIGEST_ABOVE` bytes (a whole
    image, say) are stored as their 16-byte BLAKE2b digest (a collision between two
    distinct observations has probability about ``2**-128`` per pair), and when the
    entries would exceed ``max_bytes`` the memo starts afresh. ``hits``, ``misses``,
    ``hit_rate`` and ``nbytes`` report how well it works; where keys rarely repeat (the
    robot arm's moving distractors) the hit rate stays near 0 and the memo costs only
    the hashing.

    Thread-safe: :meth:`encode` holds a lock, so threads sharing a memo (and its model)
    are served one batch at a time.

    Args:
        model: the frozen encoder (in eval mode).
        max_bytes: the memory budget of the entries, default :data:`DEFAULT_MAX_BYTES`.
    """

    def __init__(self, model: ACStateModel, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        if isinstance(max_bytes, bool) or not isinstance(max_bytes, int) or max_bytes < 0:
            raise ValueError(f"max_bytes must be an int >= 0, got {max_bytes!r}")
        self.model, self.max_bytes = model, max_bytes
        self.codes: dict[bytes, int] = {}
        self.tile = model.code_columns()
        self.nbytes = 0
        self.hits = 0
        self.misses = 0
        self._lock = threading.Lock()

    @property
    def hit_rate(self) -> float:
        """The fraction of observations served from the memo so far (0 before any)."""
        total = self.hits + self.misses
        return self.hits / total if total else 0.0

    def _keys(self, observations: np.ndarray) -> list[bytes]:
        keyed = observations if self.tile is None else observations[:, :, self.tile]
        flat = np.ascontiguousarray(keyed).tobytes()  # one copy, then cheap byte slices
        size = len(flat) // len(keyed)
        if size > DIGEST_ABOVE:
            view = memoryview(flat)
            return [
                hashlib.blake2b(view[i * size : (i + 1) * size], digest_size=16).digest()
                for i in range(len(keyed))
            ]
        return [flat[i * size : (i + 1) * size] for i in range(len(keyed))]

    def encode(self, observations: np.ndarray) -> np.ndarray:
        """``int64[B]`` codes of a batch; only observations not seen before are encoded."""
        if not len(observations):
            return np.zeros(0, np.int64)
        keys = self._keys(observations)
        entry = len(keys[0]) + _ENTRY_OVERHEAD
        with self._lock:
            codes = self.codes
            fresh: dict[bytes, int] = {}  # key -> row of its first occurrence in the batch
            for i, key in enumerate(keys):
                if key not in codes and key not in fresh:
                    fresh[key] = i
            found: dict[bytes, int] = {}
            if fresh:
                rows = list(fresh.values())
                with torch.inference_mode():
                    batch = torch.from_numpy(np.ascontiguousarray(observations[rows]))
                    batch = batch.to(self.model.device)
                    new = self.model.forward_encode(batch).quantized.codes.tolist()
                found = dict(zip(fresh, new, strict=True))
            self.misses += len(fresh)
            self.hits += len(keys) - len(fresh)
            result = np.fromiter(
                (found[key] if key in found else codes[key] for key in keys), np.int64, len(keys)
            )
            added = entry * len(found)
            if self.nbytes + added > self.max_bytes:
                codes.clear()
                self.nbytes = 0
            if added <= self.max_bytes:
                codes.update(found)
                self.nbytes += added
        return result
