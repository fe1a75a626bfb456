"""Shared by the examples: goal success with SB3's ``evaluate_policy``, the SB3 flags
(``--tensorboard``), and the files (JSON and a success-against-steps plot) that record a
run."""

from __future__ import annotations

import argparse
import importlib.util
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from stable_baselines3.common.evaluation import evaluate_policy


def success_rate(model: Any, env: Any, episodes: int) -> float:
    """Share of ``episodes`` deterministic episodes that end with ``info["is_success"]``
    (every goal env sets it), run by SB3's ``evaluate_policy`` as ``EvalCallback`` does."""
    successes: list[bool] = []

    def record(local: dict[str, Any], _: dict[str, Any]) -> None:
        if local["done"]:
            successes.append(bool(local["info"].get("is_success", False)))

    evaluate_policy(model, env, n_eval_episodes=episodes, deterministic=True, callback=record)
    return float(np.mean(successes))


def add_sb3_flags(parser: argparse.ArgumentParser) -> None:
    """``--tensorboard DIR``: SB3's ``tensorboard_log`` (training curves per run)."""
    parser.add_argument(
        "--tensorboard", type=Path, default=None, help="SB3 TensorBoard log folder (optional)"
    )


def check_sb3_flags(parser: argparse.ArgumentParser, tensorboard: Path | str | None) -> None:
    """Fail before any training when a package the run needs is missing (SB3 would only
    fail once training starts, after the encoder's pretraining)."""
    if tensorboard and importlib.util.find_spec("tensorboard") is None:
        parser.error("--tensorboard needs the tensorboard package: pip install tensorboard")
    if importlib.util.find_spec("rich") is None:
        parser.error("SB3's progress bar needs rich: pip install 'acstate[examples]'")


def write_results(path: Path, args: Any, **results: Any) -> None:
    """``{"args": ..., **results}`` as JSON at ``path`` (each argument as a string)."""
    arguments = {key: str(value) for key, value in vars(args).items()}
    path.write_text(json.dumps({"args": arguments, **results}, indent=1))


def plot_success(
    curves: Sequence[tuple[Sequence[int], Sequence[float], dict[str, Any]]],
    path: Path,
    title: str,
    xlabel: str,
) -> None:
    """Goal success against environment steps: one ``(steps, success, plot_kwargs)``
    line per curve (a legend when some curve has a ``label``)."""
    figure = Figure(figsize=(6, 4))
    FigureCanvasAgg(figure)
    axis = figure.subplots()
    for steps, success, style in curves:
        axis.plot(steps, success, **style)
    axis.set(xlabel=xlabel, ylabel="goal success", title=title, ylim=(-0.05, 1.05))
    if any(style.get("label") for *_, style in curves):
        axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
