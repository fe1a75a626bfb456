"""TensorBoard logging of training curves and exploration progress (``pip install
'acstate[tensorboard]'``). The only module of the package that imports TensorBoard.

A :class:`TensorBoardLogger` is a record callback: pass it to
:func:`~acstate_wrapper.training.train` (``callbacks=[logger]``: each validation's losses,
codes used, perplexity and tile-gate weight) or to
:func:`~acstate_wrapper.jobs.explore.explore` (each round's states explored and codes
used), or let ``acstate discover --tensorboard DIR`` / ``acstate explore --tensorboard
DIR`` do it; then ``tensorboard --logdir DIR``.

Example:
    >>> class Writer:  # any object with add_scalar, flush and close (SummaryWriter's)
    ...     def add_scalar(self, tag, value, step): print(tag, value, step)
    ...     def flush(self): pass
    ...     def close(self): pass
    >>> with TensorBoardLogger("unused", "train", writer=Writer()) as logger:
    ...     logger({"step": 100, "val_loss": 0.5, "codes_used": 9})
    train/val_loss 0.5 100
    train/codes_used 9.0 100
"""

from __future__ import annotations

import importlib.util
import math
import numbers
import os
from collections.abc import Mapping
from typing import Any, Protocol

EXTRA = "pip install 'acstate[tensorboard]'"


class ScalarWriter(Protocol):
    """What the logger writes to: :class:`torch.utils.tensorboard.SummaryWriter`'s methods."""

    def add_scalar(self, tag: str, scalar_value: float, global_step: int) -> None: ...

    def flush(self) -> None: ...

    def close(self) -> None: ...


def summary_writer(log_dir: str | os.PathLike[str]) -> ScalarWriter:
    """A TensorBoard ``SummaryWriter`` on ``log_dir``.

    Raises:
        ImportError: TensorBoard is not installed (naming the extra that installs it).
    """
    if importlib.util.find_spec("tensorboard") is None:
        raise ImportError(
            f"TensorBoard logging needs the tensorboard package, which is not installed: {EXTRA}"
        )
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=os.fspath(log_dir))


class TensorBoardLogger:
    """Write each record it is called with as TensorBoard scalars ``PREFIX/KEY``.

    Args:
        log_dir: the folder for the event files.
        prefix: the tag group (``"train"``: ``train/val_loss``, ...).
        step_key: the record key that gives the x axis (gradient steps for training,
            environment steps for exploration); it is not logged itself.
        writer: where to write; default a ``SummaryWriter`` on ``log_dir``.

    Raises:
        ImportError: no ``writer`` given and TensorBoard is not installed.
    """

    def __init__(
        self,
        log_dir: str | os.PathLike[str],
        prefix: str = "train",
        step_key: str = "step",
        writer: ScalarWriter | None = None,
    ) -> None:
        self.writer = summary_writer(log_dir) if writer is None else writer
        self.prefix = prefix
        self.step_key = step_key

    def __call__(self, record: Mapping[str, Any]) -> None:
        """Log every finite number of ``record`` at ``record[step_key]``."""
        step = int(record[self.step_key])
        for key, value in record.items():
            if key == self.step_key or isinstance(value, bool):
                continue
            if isinstance(value, numbers.Real) and math.isfinite(value):  # numpy numbers too
                self.writer.add_scalar(f"{self.prefix}/{key}", float(value), step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()

    def __enter__(self) -> TensorBoardLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
