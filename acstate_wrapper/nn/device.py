"""Which torch device to train and encode on: ``"auto"`` picks CUDA, then Apple's MPS,
then the CPU (the tested default on a CPU-only machine).

Example:
    >>> resolve_device("cpu")
    device(type='cpu')
    >>> resolve_device("tpu")
    Traceback (most recent call last):
    ...
    ValueError: device must be 'auto', 'cpu', 'cuda', 'cuda:N' or 'mps', got 'tpu'
"""

from __future__ import annotations

import re

import torch

DEVICE_PATTERN = re.compile(r"auto|cpu|mps|cuda(:\d+)?")


def check_device_name(name: object) -> str:
    """``name`` if it names a device this module understands, else a ValueError."""
    if not isinstance(name, str) or not DEVICE_PATTERN.fullmatch(name):
        raise ValueError(f"device must be 'auto', 'cpu', 'cuda', 'cuda:N' or 'mps', got {name!r}")
    return name


def resolve_device(name: str = "auto") -> torch.device:
    """The torch device for ``name``; ``"auto"``: CUDA if available, then MPS, then CPU.

    Raises:
        ValueError: an unknown name, or a CUDA/MPS device this machine does not have.
    """
    check_device_name(name)
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        mps = getattr(torch.backends, "mps", None)
        return torch.device("mps" if mps is not None and mps.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} requested, but torch sees no CUDA device here")
    if name == "mps" and not torch.backends.mps.is_available():
        raise ValueError("device 'mps' requested, but MPS is not available here")
    return torch.device(name)
