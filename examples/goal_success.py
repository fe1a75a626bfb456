"""Shared by the examples: the share of goal episodes an agent finishes."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym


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
