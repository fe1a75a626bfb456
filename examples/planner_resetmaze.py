"""The tabular planner agent on ResetMaze's latent codes: success rate vs env steps.

An AC-State encoder is pretrained on wrap (``ACStateObservation(env, pretrain_steps=N)``
on ``ExoEnvs/ResetMaze-v0``, grid observations, random policy); the
:class:`~acstate_wrapper.agent.TabularPlannerAgent` then fills a latent MDP from
goal-seeking exploration on ``ExoEnvs/ResetMazeGoal-v0`` (reach cell (9, 9) of the
four-room maze within 200 steps; two extra actions reset the agent) and plans shortest
paths on the learned counts to the code of a goal observation (one rendered with the
agent at (9, 9)). After every chunk of steps it is evaluated on
deterministic episodes; the pretraining steps count in the sample budget.

Run:
    python examples/planner_resetmaze.py           # full scale (minutes), writes examples/results/
    python examples/planner_resetmaze.py --quick   # seconds, for tests
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import matplotlib

import exo_envs  # noqa: F401  (registers the envs)
from acstate_wrapper.agent import TabularPlannerAgent
from acstate_wrapper.bottleneck import BottleneckConfig
from acstate_wrapper.training import TrainConfig
from acstate_wrapper.wrappers import ACStateObservation

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from goal_success import success_rate  # examples/goal_success.py, beside this script


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pretrain-steps", type=int, default=30_000)
    parser.add_argument("--train-steps", type=int, default=3000, help="encoder gradient steps")
    parser.add_argument("--chunk", type=int, default=2000, help="agent steps between evaluations")
    parser.add_argument("--chunks", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=10, help="episodes per evaluation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("examples/results"))
    parser.add_argument("--quick", action="store_true", help="tiny budgets, for tests")
    args = parser.parse_args()
    if args.quick:
        args.pretrain_steps, args.train_steps, args.chunk, args.chunks = 400, 100, 200, 2
        args.episodes = 1
    args.out.mkdir(parents=True, exist_ok=True)

    config = TrainConfig(steps=args.train_steps, batch_size=32 if args.quick else 256,
                         max_k=20, seed=args.seed, num_threads=1,
                         bottleneck=BottleneckConfig(n_codes=80))
    wrapped = ACStateObservation(
        gym.make("ExoEnvs/ResetMaze-v0", obs_type="grid"), pretrain_steps=args.pretrain_steps,
        train_config=config, seed=args.seed, save_dir=args.out / "encoder_resetmaze",
    )
    goal_env = gym.make("ExoEnvs/ResetMazeGoal-v0", obs_type="grid")
    agent = TabularPlannerAgent(wrapped.model, n_actions=int(goal_env.action_space.n),
                                min_prob=0.1, seed=args.seed)
    goal_obs, _ = gym.make("ExoEnvs/ResetMaze-v0", obs_type="grid", start=[9, 9]).reset(seed=0)
    steps, success = [], []
    for chunk in range(1, args.chunks + 1):
        agent.learn(goal_env, total_timesteps=args.chunk, exploration="goals")
        steps.append(args.pretrain_steps + chunk * args.chunk)
        try:
            agent.set_goal(goal_obs)
        except ValueError:  # the goal's code was not reached yet: nothing to plan towards
            success.append(0.0)
        else:
            success.append(success_rate(
            lambda obs: agent.predict(obs, deterministic=True), goal_env, args.episodes,
            seed=1000 + args.seed,
        ))
        print(f"steps {steps[-1]:7d}  success {success[-1]:.2f}")

    name = "planner_resetmaze_quick" if args.quick else "planner_resetmaze"
    (args.out / f"{name}.json").write_text(json.dumps(
        {"args": {k: str(v) for k, v in vars(args).items()}, "steps": steps, "success": success},
        indent=1,
    ))
    figure, axis = plt.subplots(figsize=(6, 4))
    axis.plot(steps, success, marker="o")
    axis.set(xlabel="environment steps (incl. pretraining)", ylabel="goal success",
             title="Tabular planner on ResetMazeGoal-v0 latent codes", ylim=(-0.05, 1.05))
    figure.tight_layout()
    figure.savefig(args.out / f"{name}.png", dpi=120)
    print(f"wrote {args.out / name}.json and .png")


if __name__ == "__main__":
    main()
