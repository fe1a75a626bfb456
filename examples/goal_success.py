"""Shared by the examples: the share of goal episodes an agent finishes, and the files
(JSON and a success-against-steps plot) that record it."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def success_rate(predict: Callable[[Any], Any], env: gym.Env, episodes: int, seed: int) -> float:
    """Fraction of ``episodes`` (seeded ``seed``, ``seed + 1``, ...) that end terminated,
    acting with ``predict(obs) -> action`` (an SB3-style ``predict`` returns a pair)."""
    wins = 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        terminated = truncated = False
        while not (terminated or truncated):
            action, _ = predict(obs)
            obs, _, terminated, truncated, _ = env.step(int(action))
        wins += int(terminated)
    return wins / episodes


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
    figure, axis = plt.subplots(figsize=(6, 4))
    for steps, success, style in curves:
        axis.plot(steps, success, **style)
    axis.set(xlabel=xlabel, ylabel="goal success", title=title, ylim=(-0.05, 1.05))
    if any(style.get("label") for *_, style in curves):
        axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
