"""The ``acstate`` command line."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path


def demo(args: argparse.Namespace) -> None:
    """Make each registered env, step it at random and save a frame as PNG."""
    import gymnasium as gym
    import matplotlib.pyplot as plt

    import exo_envs

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for env_id in exo_envs.ENV_SPECS:
        env = gym.make(env_id, render_mode="rgb_array")
        env.reset(seed=args.seed)
        env.action_space.seed(args.seed)
        for _ in range(args.steps):
            env.step(env.action_space.sample())
        path = out / f"{env_id.split('/')[1]}.png"
        plt.imsave(path, env.render())
        print(f"{env_id}: {args.steps} steps, frame saved to {path}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="acstate", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    demo_parser = commands.add_parser("demo", help=demo.__doc__)
    demo_parser.add_argument("--steps", type=int, default=20)
    demo_parser.add_argument("--seed", type=int, default=0)
    demo_parser.add_argument("--out", default="runs/demo")
    demo_parser.set_defaults(run=demo)
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    args.run(args)


if __name__ == "__main__":
    main()
