"""PPO on NineMaze's goal task: AC-State latent codes vs raw pixels vs the true state.

Three PPO agents learn the same task (``ExoEnvs/NineMazeGoal-v0``: reach the corner
(5, 5) within 100 steps, while eight exogenous agents move in the mazes beside it) with
the same seeds and step budget. Each episode starts in a random cell (``start=None``),
so a policy has to read where the agent is; ``--fixed-start`` keeps the registered
start (0, 0), where one memorised action sequence solves the task whatever is seen.

* ``acstate``: observations are the discrete codes of an encoder pretrained on wrap
  (``ACStateObservation(env, pretrain_steps=N)``, grid observations, random policy);
  the pretraining steps are counted in this variant's sample budget.
* ``pixels``: ``CnnPolicy`` on the raw RGB tiles.
* ``oracle``: the true endogenous state (the agent's cell) as a ``Discrete`` observation.

Every ``eval_every`` steps SB3's ``EvalCallback`` runs ``eval_episodes`` deterministic
episodes of each agent (``info["is_success"]``: goal reached; also at the first and last
step); the success rate against environment steps is printed, saved as JSON and
plotted. ``--tensorboard DIR`` logs SB3's training curves.

Run:
    python examples/ppo_ninemaze.py            # full scale (minutes), writes examples/results/
    python examples/ppo_ninemaze.py --quick    # seconds, for tests
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
from goal_success import (  # beside this script
    check_sb3_flags,
    plot_success,
    success_rate,
    write_results,
)
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env

import exo_envs  # noqa: F401  (registers the envs)
from acstate_wrapper import ACStateObservation
from acstate_wrapper.data import collect_random
from acstate_wrapper.metrics import code_to_endo, endo_state_accuracy
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.training.trainer import TrainConfig

ENV_ID = "ExoEnvs/NineMazeGoal-v0"


@dataclass
class Args:
    """Command-line settings (each field is a flag)."""

    budget: int = 30_000
    """environment steps per agent (for acstate: pretraining + RL)"""
    pretrain_steps: int = 3_000
    """random-policy steps collected to pretrain the encoder"""
    train_steps: int = 3000
    """gradient steps of the encoder's training"""
    seeds: list[int] = field(default_factory=lambda: [0, 1])
    """seeds (the same for every variant)"""
    eval_every: int = 2500
    """environment steps between evaluations"""
    eval_episodes: int = 20
    """deterministic episodes per evaluation"""
    tile_size: int = 40
    """pixel side of each maze tile for the pixels variant (the registered default is 80)"""
    variants: list[str] = field(default_factory=lambda: ["acstate", "pixels", "oracle"])
    """which agents to run"""
    out: Path = Path("examples/results")
    """where the JSON and the plot go"""
    fixed_start: bool = False
    """start every episode at (0, 0) as registered (default: a random cell)"""
    tensorboard: str = ""
    """SB3 TensorBoard log folder (default: none)"""
    quick: bool = False
    """tiny budgets, for tests"""


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    defaults = Args()
    for name, value in vars(defaults).items():
        flag = f"--{name.replace('_', '-')}"
        if isinstance(value, bool):
            parser.add_argument(flag, action="store_true")
        elif isinstance(value, list):
            parser.add_argument(flag, nargs="+", type=type(value[0]), default=value)
        else:
            parser.add_argument(flag, type=type(value), default=value)
    args = Args(**vars(parser.parse_args()))
    check_sb3_flags(parser, args.tensorboard)
    if args.quick:
        args.budget, args.pretrain_steps, args.train_steps = 700, 300, 60
        args.seeds, args.eval_every, args.eval_episodes = [0], 350, 1
    return args


def make_task(args: Args, **kwargs) -> gym.Env:
    """The goal task, with random start cells unless ``args.fixed_start``."""
    return gym.make(ENV_ID, **kwargs, **({} if args.fixed_start else {"start": None}))


class TrueState(gym.ObservationWrapper):
    """The oracle: observe ``info["endo_state"]`` (the agent's cell) instead of pixels."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = gym.spaces.Discrete(env.unwrapped.num_endo_states)
        self._state = 0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._state = int(info["endo_state"])
        return self.observation(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._state = int(info["endo_state"])
        return self.observation(obs), reward, terminated, truncated, info

    def observation(self, observation):
        return self._state


def held_out_quality(
    wrapped: ACStateObservation, args: Args, seed: int, n_steps: int = 4000
) -> dict:
    """Ground-state accuracy of the codes on fresh random-policy data (never trained on):
    codes are mapped to states on the first half, scored on the second."""
    trajectory = collect_random(make_task(args, obs_type="grid"), n_steps, seed + 999, False)
    codes, ground = wrapped.model.encode(trajectory.observations), trajectory.endo_states
    half = len(codes) // 2
    mapping = code_to_endo(codes[:half], ground[:half], wrapped.model.n_codes)
    return {
        "accuracy": round(endo_state_accuracy(mapping, codes[half:], ground[half:]), 3),
        "codes_used": len(np.unique(codes)),
        "states_visited": len(np.unique(ground)),
    }


def run(variant: str, seed: int, args: Args) -> dict:
    """Train one agent; return its curve and timings."""
    start = time.perf_counter()
    offset, policy, quality = 0, "MlpPolicy", None
    if variant == "acstate":
        config = TrainConfig(
            steps=args.train_steps,
            seed=seed,
            num_threads=1,
            batch_size=32 if args.quick else 256,
            bottleneck=BottleneckConfig(n_codes=64),
        )
        wrapped = ACStateObservation(
            make_task(args, obs_type="grid"),
            pretrain_steps=args.pretrain_steps,
            train_config=config,
            seed=seed,
            save_dir=args.out / f"encoder_ninemaze_seed{seed}",
        )
        checkpoint = wrapped.checkpoint
        quality = held_out_quality(wrapped, args, seed)
        print(f"acstate  seed {seed}: held-out encoder quality {quality}")

        def make_env():
            return ACStateObservation(make_task(args, obs_type="grid"), checkpoint)

        offset = args.pretrain_steps
    elif variant == "pixels":
        policy = "CnnPolicy"

        def make_env():
            return make_task(args, tile_size=args.tile_size)
    else:

        def make_env():
            return TrueState(make_task(args, obs_type="grid"))

    pretrain_s = time.perf_counter() - start
    venv = make_vec_env(make_env, n_envs=4, seed=seed)
    model = PPO(
        policy,
        venv,
        n_steps=128,
        batch_size=128,
        ent_coef=0.01,
        seed=seed,
        verbose=0,
        tensorboard_log=args.tensorboard or None,
    )
    eval_env = make_vec_env(make_env, n_envs=1, seed=10_000 * (seed + 1))
    evaluation = EvalCallback(
        eval_env,
        eval_freq=max(args.eval_every // venv.num_envs, 1),
        n_eval_episodes=args.eval_episodes,
        log_path=str(args.out / "evaluations" / f"ppo_{variant}_seed{seed}"),
        verbose=0,
    )
    points = [(offset, success_rate(model, eval_env, args.eval_episodes))]
    model.learn(
        max(args.budget - offset, 1),
        callback=evaluation,
        progress_bar=True,
        tb_log_name=f"ppo_{variant}_seed{seed}",
    )
    points += [
        (offset + int(t), float(np.mean(s)))
        for t, s in zip(
            evaluation.evaluations_timesteps, evaluation.evaluations_successes, strict=True
        )
    ]
    if points[-1][0] != offset + model.num_timesteps:
        points.append(
            (offset + model.num_timesteps, success_rate(model, eval_env, args.eval_episodes))
        )
    steps, success = zip(*points, strict=True)
    reached = [s for s, rate in points if rate >= 0.95]
    result = {
        "variant": variant,
        "seed": seed,
        "steps": list(steps),
        "success": list(success),
        "steps_to_95": reached[0] if reached else None,
        "pretrain_s": round(pretrain_s, 1),
        "encoder_quality": quality,
        "total_s": round(time.perf_counter() - start, 1),
    }
    print(
        f"{variant:8s} seed {seed}: "
        + " ".join(f"{s}:{r:.2f}" for s, r in points)
        + f" | steps to 95%: {result['steps_to_95']} | {result['total_s']} s"
    )
    return result


def plot(results: list[dict], path: Path) -> None:
    colours = {"acstate": "tab:blue", "pixels": "tab:red", "oracle": "tab:green"}
    curves = [
        (
            result["steps"],
            result["success"],
            {
                "color": colours[result["variant"]],
                "alpha": 0.8,
                "label": result["variant"] if result["seed"] == results[0]["seed"] else None,
            },
        )
        for result in results
    ]
    plot_success(
        curves,
        path,
        title="PPO on NineMazeGoal-v0",
        xlabel="environment steps (acstate: incl. pretraining)",
    )


def main() -> None:
    args = parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    results = [run(variant, seed, args) for variant in args.variants for seed in args.seeds]
    name = "ppo_ninemaze_quick" if args.quick else "ppo_ninemaze"
    write_results(args.out / f"{name}.json", args, runs=results)
    plot(results, args.out / f"{name}.png")
    print(f"wrote {args.out / name}.json and .png")


if __name__ == "__main__":
    main()
