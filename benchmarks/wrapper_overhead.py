"""Wrapper overhead: SB3 ``DummyVecEnv`` steps/s with and without ``VecACStateObservation``.

For each env, the same 8-env ``DummyVecEnv`` is stepped with uniformly random actions
raw and wrapped (alternating timed rounds, best round kept, in the same run), and the
overhead is reported as the extra time per step in percent of the raw step time.
Rounds are 2,000 vec steps: in rounds of a few hundred, the encoder's first forward
passes (before its code memo is warm) and timer noise dominate.
The encoder is untrained but full-sized (the default architecture for the
observation shape), so it costs what a trained one costs; the target on CPU is
<= 25% for the grid-observation mazes.

Run:
    python benchmarks/wrapper_overhead.py            # ~3 minutes
    python benchmarks/wrapper_overhead.py --quick    # seconds
"""

from __future__ import annotations

import argparse
import tempfile
import time
from functools import partial

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

import exo_envs  # noqa: F401  (registers the envs)
from acstate_wrapper import VecACStateObservation
from acstate_wrapper.checkpoint import save_model
from acstate_wrapper.nn.model import ACStateModel, ModelConfig

CASES = [
    ("ExoEnvs/NineMaze-v0", {"obs_type": "grid"}),
    ("ExoEnvs/ResetMaze-v0", {"obs_type": "grid"}),
    ("ExoEnvs/NineMaze-v0", {"obs_type": "pixels"}),
    ("ExoEnvs/ResetMaze-v0", {"obs_type": "pixels"}),
]
N_ENVS = 8


def encoder_for(env: gym.Env, folder: str) -> str:
    """Save a default-architecture encoder for ``env`` (codebook initialised) in ``folder``."""
    space = env.observation_space
    model = ACStateModel(
        ModelConfig(
            obs_shape=tuple(space.shape),
            obs_dtype=str(space.dtype),
            obs_low=float(space.low.min()),
            obs_high=float(space.high.max()),
            n_actions=int(env.action_space.n),
            max_k=16,
        )
    ).eval()
    env.reset(seed=0)
    sample = np.stack([env.step(env.action_space.sample())[0] for _ in range(256)])
    with torch.no_grad():
        model.quantizer.initialise(model.features(torch.as_tensor(sample)))
    save_model(model, folder)
    return folder


def steps_per_second(venv, steps: int, rng: np.random.Generator) -> float:
    actions = rng.integers(venv.action_space.n, size=(steps, venv.num_envs))
    start = time.perf_counter()
    for row in actions:
        venv.step(row)
    return steps * venv.num_envs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=2000, help="vec steps per timed round")
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds per setting")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--quick", action="store_true", help="tiny run, for tests")
    args = parser.parse_args()
    if args.quick:
        args.steps, args.rounds = 10, 1
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    print(
        f"{N_ENVS} envs, {args.steps} vec steps x {args.rounds} rounds, "
        f"torch threads {args.threads}"
    )
    print(f"{'env':38s} {'raw steps/s':>12s} {'wrapped':>10s} {'overhead':>9s}")
    for env_id, kwargs in CASES:
        folder = encoder_for(gym.make(env_id, **kwargs), tempfile.mkdtemp(prefix="acstate-bench-"))
        make = partial(gym.make, env_id, **kwargs)
        raw = DummyVecEnv([make] * N_ENVS)
        wrapped = VecACStateObservation(DummyVecEnv([make] * N_ENVS), folder)
        raw.seed(0), wrapped.seed(0)
        raw.reset(), wrapped.reset()
        best_raw = best_wrapped = 0.0
        for _ in range(args.rounds):
            best_raw = max(best_raw, steps_per_second(raw, args.steps, rng))
            best_wrapped = max(best_wrapped, steps_per_second(wrapped, args.steps, rng))
        overhead = 100.0 * (best_raw / best_wrapped - 1.0)
        name = f"{env_id} {kwargs['obs_type']}"
        print(f"{name:38s} {best_raw:12.0f} {best_wrapped:10.0f} {overhead:8.1f}%")


if __name__ == "__main__":
    main()
