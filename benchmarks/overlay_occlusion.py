"""How often overlay sprites hide the agent: the accuracy ceiling of any frame encoder.

Usage:
    python benchmarks/overlay_occlusion.py [--steps N] [IDS ...]

An Ex-BMDP needs each frame to tell its endogenous state. Opaque sprites break that
whenever they cover the agent: such a frame is the same whatever the agent's state
under the sprite. For every suite id with an overlay (or the ids given), this walks
``--steps`` uniformly random steps with the sprites opaque and counts the
frames in which the agent's pixels (where the state's noise-free frame differs from the
median noise-free frame) are fully hidden or less than a quarter visible, with the id's
overlays alone. Translucent sprites (the suite's default) hide nothing: every
agent pixel still carries the frame under it (this count, which asks for unchanged
pixels, does not apply to them).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import exo_envs  # noqa: F401  (registers the ids)
from exo_envs.suite import SUITE_SPECS

SAME_COLOUR = 30
"""Largest summed RGB difference at which two pixels count as one colour."""


def clean_frames(env_id: str) -> dict[int, np.ndarray]:
    """The noise-free frame of every endogenous state that a reset can reach."""
    clean = gym.make(env_id, noise=[])
    frames = {}
    for state in range(clean.unwrapped.num_endo_states):
        obs, info = clean.reset(seed=0, options={"endo_state": state})
        frames[int(info["endo_state"])] = obs.astype(np.int64)
    clean.close()
    return frames


def opaque_overlays(noise: list[dict]) -> list[dict]:
    """The overlays of ``noise``, opaque, without the other kinds (lighting or a camera
    change every pixel; what is measured here is what the sprites hide)."""
    return [{**spec, "opacity": 1.0} for spec in noise if spec["kind"] == "overlay"]


def visible_fractions(env_id: str, steps: int, seed: int = 0) -> np.ndarray:
    """Per step of a random walk: the fraction of the agent's pixels left as they are."""
    frames = clean_frames(env_id)
    background = np.median(np.stack(list(frames.values())), axis=0)
    agent = {s: np.abs(f - background).sum(-1) > SAME_COLOUR for s, f in frames.items()}
    noise = opaque_overlays(SUITE_SPECS[env_id]["kwargs"]["noise"])
    env = gym.make(env_id, noise=noise)
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    fractions = []
    for _ in range(steps):
        state = int(info["endo_state"])
        mask = agent.get(state)
        if mask is not None and mask.any():
            kept = np.abs(obs.astype(np.int64) - frames[state]).sum(-1) <= SAME_COLOUR
            fractions.append((kept & mask).sum() / mask.sum())
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, info = env.reset()
    env.close()
    return np.array(fractions)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ids", nargs="*", help="suite ids (default: those with an overlay)")
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args()
    ids = args.ids or [
        env_id
        for env_id, spec in SUITE_SPECS.items()
        if any(n["kind"] == "overlay" for n in spec["kwargs"]["noise"])
    ]
    print(f"opaque sprites, {args.steps} random steps per id")
    for env_id in ids:
        visible = visible_fractions(env_id, args.steps)
        print(
            f"{env_id}: agent fully hidden in {100 * np.mean(visible == 0):.1f}% of frames, "
            f"under a quarter visible in {100 * np.mean(visible < 0.25):.1f}%"
        )


if __name__ == "__main__":
    main()
