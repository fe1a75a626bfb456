"""The tabular planner agent on ResetMaze's latent codes: success rate vs env steps.

On ``ExoEnvs/ResetMazeGoal-v0`` (grid observations; reach cell (9, 9) of the four-room
maze from (1, 1) within 200 steps; two of the six actions reset the agent to (1, 1);
eight exogenous mazes move beside it) the
:class:`~acstate_wrapper.planning.agent.TabularPlannerAgent` fills a latent MDP from
goal-seeking exploration and plans shortest paths on the learned counts to the code of
a goal observation (one rendered with the agent at (9, 9)).

Its encoder comes from one of two runs of the same sample budget on
``ExoEnvs/ResetMaze-v0`` (:func:`~acstate_wrapper.jobs.explore.explore`):

* ``planner``: AC-State's planned exploration (the paper's Algorithm 2), which reaches
  the far rooms and so learns codes for them;
* ``random``: a uniformly random policy, which the reset actions keep near the start:
  the goal's room is rarely or never seen, so its code is missing or merged.

After every chunk of agent steps the agent is evaluated on deterministic episodes; the
exploration steps count in the sample budget.

Run:
    python examples/planner_resetmaze.py           # full scale (minutes), writes examples/results/
    python examples/planner_resetmaze.py --quick   # seconds, for tests
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
from goal_success import plot_success, write_results  # beside this script

import exo_envs  # noqa: F401  (registers the envs)
from acstate_wrapper.checkpoint import save_model
from acstate_wrapper.jobs.explore import ExploreConfig, explore
from acstate_wrapper.planning.agent import TabularPlannerAgent
from acstate_wrapper.training.trainer import TrainConfig

KWARGS = {"obs_type": "grid"}


def success_rate(agent: TabularPlannerAgent, env: gym.Env, episodes: int, seed: int) -> float:
    """Share of ``episodes`` deterministic episodes (seeded ``seed``, ``seed + 1``, ...)
    that reach the goal. (SB3's ``evaluate_policy`` needs SB3's ``predict`` signature,
    with recurrent state and episode starts, which the tabular agent does not take.)"""
    wins = 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        terminated = truncated = False
        info: dict = {}
        while not (terminated or truncated):
            action, _ = agent.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(int(action))
        wins += int(info.get("is_success", False))
    return wins / episodes


def run(policy: str, args: argparse.Namespace) -> dict:
    """Explore with ``policy`` for the encoder, then train and evaluate the agent."""
    start = time.perf_counter()
    quick = {}
    if args.quick:
        train = TrainConfig(steps=60, batch_size=32, eval_every=30, val_blocks=5)
        quick = dict(initial_random=200, refit_every=200, refit_steps=20, train=train)
    config = ExploreConfig(
        samples=args.samples, policy=policy, eval_samples=0, seed=args.seed, **quick
    )
    model, _, _, report = explore(
        gym.make("ExoEnvs/ResetMaze-v0", **KWARGS), config, progress=False
    )
    save_model(model, args.out / f"encoder_resetmaze_{policy}")
    print(
        f"{policy:8s}: explored {report.states_explored}/{report.num_states} states with "
        f"{args.samples} samples ({time.perf_counter() - start:.0f} s)"
    )
    goal_env = gym.make("ExoEnvs/ResetMazeGoal-v0", **KWARGS)
    agent = TabularPlannerAgent(
        model, n_actions=int(goal_env.action_space.n), min_prob=0.1, seed=args.seed
    )
    goal_obs, _ = gym.make("ExoEnvs/ResetMaze-v0", **KWARGS, start=[9, 9]).reset(seed=0)
    steps, success = [], []
    for chunk in range(1, args.chunks + 1):
        agent.learn(goal_env, total_timesteps=args.chunk, exploration="goals")
        steps.append(args.samples + chunk * args.chunk)
        try:
            agent.set_goal(goal_obs)
        except ValueError:  # the goal's code was not reached yet: nothing to plan towards
            success.append(0.0)
        else:
            success.append(success_rate(agent, goal_env, args.episodes, 1000 + args.seed))
        print(f"{policy:8s}: steps {steps[-1]:7d}  success {success[-1]:.2f}")
    return {
        "policy": policy,
        "states_explored": report.states_explored,
        "num_states": report.num_states,
        "steps": steps,
        "success": success,
        "total_s": round(time.perf_counter() - start, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=15_000, help="exploration steps")
    parser.add_argument("--policies", nargs="+", default=["planner", "random"])
    parser.add_argument("--chunk", type=int, default=1000, help="agent steps between evaluations")
    parser.add_argument("--chunks", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=20, help="episodes per evaluation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("examples/results"))
    parser.add_argument("--quick", action="store_true", help="tiny budgets, for tests")
    args = parser.parse_args()
    if args.quick:
        args.samples, args.chunk, args.chunks, args.episodes = 500, 100, 2, 1
    args.out.mkdir(parents=True, exist_ok=True)
    runs = [run(policy, args) for policy in args.policies]

    name = "planner_resetmaze_quick" if args.quick else "planner_resetmaze"
    write_results(args.out / f"{name}.json", args, runs=runs)
    curves = [
        (
            result["steps"],
            result["success"],
            {
                "marker": "o",
                "label": f"{result['policy']} exploration "
                f"({result['states_explored']}/{result['num_states']} states)",
            },
        )
        for result in runs
    ]
    plot_success(
        curves,
        args.out / f"{name}.png",
        title="Tabular planner on ResetMazeGoal-v0 latent codes",
        xlabel="environment steps (incl. exploration)",
    )
    print(f"wrote {args.out / name}.json and .png")


if __name__ == "__main__":
    main()
