"""The ``acstate`` command line.

* ``acstate discover [ENV_ID]``: collect random-policy data, train AC-State, evaluate on
  a fresh held-out trajectory and write the encoder, metrics and plots;
* ``acstate evaluate ENCODER [ENV_ID]``: score a saved encoder on new trajectories;
* ``acstate explore [ENV_ID]``: explore with the planning policy (paper Algorithm 2) or
  a random one, refitting the encoder as data grows; states explored, heat maps, metrics;
* ``acstate bench TABLE [TABLE ...]``: reproduce the paper's tables (or ``all``) beside the
  paper's numbers, writing Markdown, JSON and figures;
* ``acstate demo``: make each registered env, step it and save a frame.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

DEFAULT_ENV_ID = "ExoEnvs/NineMaze-v0"
DEFAULT_ENV_KWARGS = {"obs_type": "grid"}
EXPLORE_ENV_ID = "ExoEnvs/ResetMaze-v0"
EXPLORE_ENV_KWARGS = {"obs_type": "grid"}


def _env_kwargs(args: argparse.Namespace) -> dict:
    try:
        kwargs = json.loads(args.env_kwargs) if args.env_kwargs else {}
    except json.JSONDecodeError as error:
        raise SystemExit(
            f'--env-kwargs must be a JSON object, e.g. \'{{"obs_type": "grid"}}\': {error}'
        ) from None
    if args.env_id is None:
        return {**DEFAULT_ENV_KWARGS, **kwargs}
    return kwargs


def _train_config(args: argparse.Namespace):
    from acstate_wrapper.nn.bottleneck import BottleneckConfig
    from acstate_wrapper.training.trainer import TrainConfig

    config = TrainConfig(seed=args.seed)
    bottleneck = config.bottleneck
    if args.n_codes is not None:
        bottleneck = dataclasses.replace(bottleneck, n_codes=args.n_codes)
    overrides = {"bottleneck": BottleneckConfig(**dataclasses.asdict(bottleneck))}
    for name in ("steps", "max_k"):
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    if args.encoder is not None:
        overrides["encoder"] = dataclasses.replace(config.encoder, kind=args.encoder)
    return dataclasses.replace(config, **overrides)


def discover(args: argparse.Namespace) -> None:
    """Discover the control-endogenous latent state of an environment."""
    from acstate_wrapper.jobs.discover import discover as run_discovery

    env_id = args.env_id or DEFAULT_ENV_ID
    out = Path(args.out or f"runs/discover/{env_id.split('/')[-1]}")
    _, report = run_discovery(
        env_id,
        samples=args.samples,
        seed=args.seed,
        env_kwargs=_env_kwargs(args),
        config=_train_config(args),
        out=out,
        eval_samples=args.eval_samples,
        progress=not args.quiet,
        objective=args.objective,
    )
    print(
        f"{report.objective} on {env_id} {json.dumps(report.env_kwargs)}, {args.samples} samples\n"
    )
    print(report.table())
    print(f"\nencoder, metrics.json, report.md and plots written to {out}/")


def evaluate(args: argparse.Namespace) -> None:
    """Score a saved encoder on fresh trajectories of an environment."""
    from acstate_wrapper.checkpoint import load_model, read_config
    from acstate_wrapper.data import collect_random
    from acstate_wrapper.jobs.discover import HELD_OUT_SEED_OFFSET, make_env, score

    extra = read_config(args.encoder).get("extra", {})
    env_id = args.env_id or extra.get("env_id") or DEFAULT_ENV_ID
    kwargs = json.loads(args.env_kwargs) if args.env_kwargs else extra.get("env_kwargs", {})
    model = load_model(args.encoder)
    env = make_env(env_id, kwargs)
    if env.observation_space.shape != model.config.obs_shape:
        raise SystemExit(
            f"the encoder expects observations of shape {model.config.obs_shape}, {env_id} with "
            f"{kwargs} gives {env.observation_space.shape}; pass the env kwargs it was trained with"
        )
    mapping = collect_random(env, args.samples, seed=args.seed, progress=not args.quiet)
    test = collect_random(
        make_env(env_id, kwargs),
        args.samples,
        seed=args.seed + HELD_OUT_SEED_OFFSET,
        progress=not args.quiet,
    )
    metrics, _, _, _ = score(model, mapping, test, env)
    print(json.dumps(metrics.as_dict(), indent=2))


def explore(args: argparse.Namespace) -> None:
    """Explore an environment with the planning policy (Algorithm 2) or a random one."""
    from acstate_wrapper.jobs.explore import ExploreConfig, run_exploration

    env_id = args.env_id or EXPLORE_ENV_ID
    kwargs = json.loads(args.env_kwargs) if args.env_kwargs else {}
    if args.env_id is None:
        kwargs = {**EXPLORE_ENV_KWARGS, **kwargs}
    config = ExploreConfig(samples=args.samples, policy=args.policy, seed=args.seed)
    if args.n_codes is not None:
        bottleneck = dataclasses.replace(config.train.bottleneck, n_codes=args.n_codes)
        config = dataclasses.replace(
            config, train=dataclasses.replace(config.train, bottleneck=bottleneck)
        )
    out = Path(args.out or f"runs/explore/{env_id.split('/')[-1]}-{args.policy}")
    run_exploration(env_id, kwargs, config, out, args.planning_trials, progress=not args.quiet)
    print((out / "report.md").read_text())
    print(f"encoder, explore.json, report.md and plots written to {out}/")


def bench(args: argparse.Namespace) -> None:
    """Reproduce the paper's tables beside the paper's numbers."""
    from acstate_wrapper.jobs.tables import run_tables

    for result in run_tables(args.table, quick=args.quick, out=args.out, progress=not args.quiet):
        print(result.markdown())
    print(f"tables written to {args.out}/")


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


def _add_env_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env-kwargs", default=None, help="gym.make kwargs as JSON")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="acstate", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)

    d = commands.add_parser("discover", help=discover.__doc__, description=discover.__doc__)
    d.add_argument(
        "env_id",
        nargs="?",
        default=None,
        help=f"Gymnasium id (default {DEFAULT_ENV_ID} with {json.dumps(DEFAULT_ENV_KWARGS)})",
    )
    d.add_argument("--samples", type=int, default=3000, help="random-policy training steps")
    d.add_argument("--eval-samples", type=int, default=3000, help="held-out steps")
    d.add_argument("--out", default=None, help="output folder (default runs/discover/NAME)")
    d.add_argument("--steps", type=int, default=None, help="gradient steps at most")
    d.add_argument("--max-k", type=int, default=None, help="largest multi-step horizon K")
    d.add_argument("--n-codes", type=int, default=None, help="codebook size")
    d.add_argument("--encoder", default=None, help="auto, mlp, cnn or tiles")
    d.add_argument(
        "--objective",
        default=None,
        help="training objective: acstate (default) or a baseline such as autoencoder "
        "(an unknown name lists them all)",
    )
    _add_env_arguments(d)
    d.set_defaults(run=discover)

    e = commands.add_parser("evaluate", help=evaluate.__doc__, description=evaluate.__doc__)
    e.add_argument("encoder", help="folder written by `acstate discover` (its encoder/)")
    e.add_argument("env_id", nargs="?", default=None, help="default: the id it was trained on")
    e.add_argument("--samples", type=int, default=3000)
    _add_env_arguments(e)
    e.set_defaults(run=evaluate)

    x = commands.add_parser("explore", help=explore.__doc__, description=explore.__doc__)
    x.add_argument(
        "env_id",
        nargs="?",
        default=None,
        help=f"Gymnasium id (default {EXPLORE_ENV_ID} with {json.dumps(EXPLORE_ENV_KWARGS)})",
    )
    x.add_argument("--samples", type=int, default=25_000, help="exploration steps")
    x.add_argument("--policy", default="planner", help="planner (Algorithm 2) or random")
    x.add_argument("--n-codes", type=int, default=None, help="codebook size")
    x.add_argument(
        "--planning-trials", type=int, default=0, help="random start-goal trials to run after"
    )
    x.add_argument("--out", default=None, help="output folder (default runs/explore/NAME)")
    _add_env_arguments(x)
    x.set_defaults(run=explore)

    b = commands.add_parser("bench", help=bench.__doc__, description=bench.__doc__)
    b.add_argument(
        "table",
        nargs="+",
        help="table names, or all (an unknown name lists them; tables run together share runs)",
    )
    b.add_argument("--quick", action="store_true", help="tiny scale, seconds (for tests)")
    b.add_argument("--out", default="runs/bench", help="results folder")
    b.add_argument("--quiet", action="store_true", help="no progress output")
    b.set_defaults(run=bench)

    m = commands.add_parser("demo", help=demo.__doc__)
    m.add_argument("--steps", type=int, default=20)
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--out", default="runs/demo")
    m.set_defaults(run=demo)
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    try:
        args.run(args)
    except (ValueError, TypeError) as error:
        raise SystemExit(f"acstate {args.command}: {error}") from None


if __name__ == "__main__":
    main()
