"""glibc's heap setting for CPU training: keep large freed blocks for the next step.

glibc serves every block above its mmap threshold (which adapts, up to 32 MiB) with a
fresh ``mmap`` and unmaps it when it is freed. A training step on the CPU allocates
activations and gradients of tens to hundreds of MiB and frees them at its end, so every
step maps them afresh and the kernel faults every page in again: in a MiniGrid run on 2
cores the kernel's share was a quarter of the CPU time. Below a raised threshold those
blocks come from the heap, and with the trim threshold raised alike the heap keeps them
when they are freed at its top (glibc gives back any free top above 128 KiB), so the
next step reuses them. The run's figures do not change (the arithmetic is the same); it
takes about two thirds of the time, for a few percent more peak resident memory
(``benchmarks/results/NOTES.md``, session 28).

An allocator setting belongs to the program, not to a library it imports, so the
``acstate`` command makes it (:func:`keep_large_blocks` in ``cli.main``) and
:class:`~acstate_wrapper.training.Trainer` does not. A script of your own can call
:func:`keep_large_blocks` first, or start Python with ``MALLOC_MMAP_THRESHOLD_=1073741824
MALLOC_TRIM_THRESHOLD_=1073741824``. Thresholds the environment already sets (those
variables, or ``GLIBC_TUNABLES``) are left as they are; so is every allocator but glibc's.
"""

from __future__ import annotations

import ctypes
import os
import platform

from exo_envs.validation import check_int

KEPT_BLOCK_BYTES = 1 << 30
"""Blocks up to this size (1 GiB) come from the heap and are reused once freed (glibc's
``mallopt`` takes an ``int``: at most 2 GiB - 1)."""
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
"""glibc's ``mallopt`` parameter numbers (``malloc.h``)."""


def runs_on_glibc() -> bool:
    """Whether this process allocates with glibc's malloc (Linux with glibc)."""
    return platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"


def thresholds_set_by_environment() -> bool:
    """Whether this process was started with its own glibc mmap or trim threshold."""
    tunables = os.environ.get("GLIBC_TUNABLES", "")
    named = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")
    in_tunables = ("mmap_threshold=", "trim_threshold=")
    return any(name in os.environ for name in named) or any(t in tunables for t in in_tunables)


def keep_large_blocks(block_bytes: int = KEPT_BLOCK_BYTES) -> int | None:
    """Raise glibc's mmap and trim thresholds to ``block_bytes`` for the rest of the process.

    Returns the threshold set, or None when nothing was changed: not glibc, a threshold
    from the environment, or a value glibc refuses.
    """
    check_int(block_bytes, "block_bytes", 1, 2**31 - 1)
    if not runs_on_glibc() or thresholds_set_by_environment():
        return None
    mallopt = ctypes.CDLL(None).mallopt
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    kept = mallopt(M_MMAP_THRESHOLD, block_bytes) == 1
    return block_bytes if kept and mallopt(M_TRIM_THRESHOLD, block_bytes) == 1 else None
