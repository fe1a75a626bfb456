"""Memory of wrapped envs over long runs: the code memo must stay within its byte budget.

Steps ``ACStateObservation(DistractorArm-v0)`` (256x256x3 images whose moving distractors
make nearly every observation new, so the memo never hits) with uniformly random actions,
and reads the process's resident memory (``VmRSS``) after a warm-up and at the end; then
the same for an SB3 ``SubprocVecEnv`` of 4 wrapped envs (the RSS of the 4 workers summed).
The encoder is untrained but full-sized (``wrapper_overhead.encoder_for``), so it costs
what a trained one costs.

Target (issue 17): growth under the memo's bound (256 MiB by default) plus 100 MB, per
process. On main before the fix, one wrapper grew by 806 MB in 5,000 steps.

Run:
    python benchmarks/memory.py                   # 50,000 steps each (~10 minutes on 2 cores)
    python benchmarks/memory.py --steps 2000      # a quick look
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from wrapper_overhead import encoder_for

import exo_envs  # noqa: F401  (registers the envs)
from acstate_wrapper.integrations.gym_wrappers import ACStateObservation
from acstate_wrapper.nn.code_memo import DEFAULT_MAX_BYTES

ENV_ID = "ExoEnvs/DistractorArm-v0"
MB = 1e6


def rss(pid: int | str = "self") -> float:
    """Resident memory of a process in bytes (Linux ``/proc``)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return float(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS")


def wrapped_env(encoder: str) -> gym.Env:
    return ACStateObservation(gym.make(ENV_ID), encoder)


def single(encoder: Path, steps: int, warmup: int) -> dict:
    env = wrapped_env(str(encoder))
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(warmup):
        env.step(env.action_space.sample())
    start, peak, began = rss(), 0.0, time.perf_counter()
    for step in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
        if step % 1000 == 0:
            peak = max(peak, rss())
    end = rss()
    memo = env.get_wrapper_attr("memo")
    return {
        "steps": steps,
        "rss_start_mb": start / MB,
        "rss_end_mb": end / MB,
        "growth_mb": (max(end, peak) - start) / MB,
        "memo_mb": memo.nbytes / MB,
        "memo_hit_rate": memo.hit_rate,
        "seconds": time.perf_counter() - began,
    }


def subproc(encoder: Path, steps: int, warmup: int, n_envs: int = 4) -> dict:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([lambda: wrapped_env(str(encoder)) for _ in range(n_envs)])
    pids = [process.pid for process in venv.processes]
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    n_actions = venv.action_space.n
    for _ in range(warmup):
        venv.step(rng.integers(n_actions, size=n_envs))
    start, began = [rss(pid) for pid in pids], time.perf_counter()
    peak = list(start)
    for step in range(steps // n_envs):
        venv.step(rng.integers(n_actions, size=n_envs))
        if step % 250 == 0:
            peak = [max(p, rss(pid)) for p, pid in zip(peak, pids, strict=True)]
    end = [rss(pid) for pid in pids]
    venv.close()
    growth = [(max(e, p) - s) / MB for s, e, p in zip(start, end, peak, strict=True)]
    return {
        "steps": steps,
        "n_envs": n_envs,
        "rss_start_mb": [s / MB for s in start],
        "growth_mb_per_worker": growth,
        "max_growth_mb": max(growth),
        "seconds": time.perf_counter() - began,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000, help="env steps per measurement")
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/memory.json"))
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as scratch:
        encoder = Path(encoder_for(gym.make(ENV_ID), str(Path(scratch) / "encoder")))
        result = {
            "env_id": ENV_ID,
            "memo_bound_mb": DEFAULT_MAX_BYTES / MB,
            "target_growth_mb": DEFAULT_MAX_BYTES / MB + 100,
            "single": single(encoder, args.steps, args.warmup),
            "subproc_vec_env": subproc(encoder, args.steps, args.warmup),
        }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
