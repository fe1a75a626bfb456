"""The ``acstate`` command line.

* ``acstate discover [ENV_ID]``: collect random-policy data, train AC-State, evaluate on
  a fresh held-out trajectory and write the encoder, metrics and plots (every training
  setting from ``--config FILE.json``; ``--print-config`` prints them with their help);
* ``acstate evaluate ENCODER [ENV_ID]``: score a saved encoder on new trajectories;
* ``acstate explore [ENV_ID]``: explore with the planning policy (paper Algorithm 2) or
  a random one, refitting the encoder as data grows; states explored, heat maps, metrics;
* ``acstate bench TABLE [TABLE ...]``: reproduce the paper's tables (or ``all``) beside the
  paper's numbers, writing Markdown, JSON and figures (``--seeds N``: mean, standard
  deviation and worst over seeds); ``acstate bench generality``: the default
  configuration on every environment;
* ``acstate demo``: make each registered env, step it and save a frame;
* ``acstate play ENV_ID``: drive an env from the keyboard in a pygame window.

Every number is checked by the parser (a range error names the option), a bad
``--env-kwargs`` gets the same error in every subcommand, and output folders are checked
before any work starts.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import re
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from acstate_wrapper.host_allocator import keep_large_blocks

DEFAULT_ENV_ID = "ExoEnvs/NineMaze-v0"
DEFAULT_ENV_KWARGS = {"obs_type": "grid"}
EXPLORE_ENV_ID = "ExoEnvs/ResetMaze-v0"
EXPLORE_ENV_KWARGS = {"obs_type": "grid"}
OBJECTIVE_NAMES = (
    "acdf",
    "acstate",
    "autoencoder",
    "contrastive",
    "forward",
    "one_step_inverse",
    "simclr",
)
"""acstate_wrapper.training.objectives.OBJECTIVES (listed here so that ``--help`` does not
import torch; a test keeps the two equal)."""
ENCODER_KINDS = ("auto", "mlp", "cnn", "tiles")
POLICIES = ("planner", "random")
MAX_SAMPLES = 10_000_000

EXAMPLES = """examples:
  acstate discover                                  # NineMaze grid, 3,000 samples
  acstate discover ExoEnvs/DistractorArmSmall-v0 --samples 14000 --out runs/arm
  acstate discover --env-kwargs '{"obs_type": "pixels"}' --objective autoencoder
  acstate discover --print-config > train.json      # edit, then:
  acstate discover --config train.json --steps 500 --tensorboard runs/tb
  acstate evaluate runs/discover/NineMaze-v0/encoder --samples 5000
  acstate explore --samples 10000 --planning-trials 50
  acstate bench mazes --quick
  acstate bench arm --seeds 5                       # mean ± std (worst) over 5 seeds
  acstate bench generality --only ninemaze-grid --sweep
  acstate demo --steps 50 --out runs/demo
  acstate discover --dataset exo/ninemaze/random-v0  # a local Minari dataset
  acstate play ExoEnvs/NineMaze-v0
"""


def _plain(text: str | None) -> str:
    """Help text without reStructuredText markup (``code`` and `code` become code)."""
    return re.sub(r"``?([^`]+)``?", r"\1", text or "").strip()


def int_in(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse ``type`` accepting integers in ``[low, high]`` (``1_000`` allowed).

    Example:
        >>> int_in(1, 10)("3")
        3
        >>> int_in(1)("0")
        Traceback (most recent call last):
        ...
        argparse.ArgumentTypeError: must be an integer >= 1, got 0
    """
    span = f">= {low}" if high is None else f"in [{low}, {high}]"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer {span}, got {text!r}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"must be an integer {span}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def json_object(text: str) -> dict[str, Any]:
    """An argparse ``type`` for ``--env-kwargs``: a JSON object with string keys.

    Example:
        >>> json_object('{"obs_type": "grid"}')
        {'obs_type': 'grid'}
        >>> json_object("[1, 2]")
        Traceback (most recent call last):
        ...
        argparse.ArgumentTypeError: must be a JSON object such as '{"obs_type": "grid"}', got a list
    """
    example = '\'{"obs_type": "grid"}\''
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(
            f"must be a JSON object such as {example}, got invalid JSON ({error})"
        ) from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(
            f"must be a JSON object such as {example}, got a {_json_kind(value)}"
        )
    return value


def _json_kind(value: Any) -> str:
    kinds = {list: "list", str: "string", bool: "boolean", int: "number", float: "number"}
    return "null" if value is None else kinds.get(type(value), type(value).__name__)


def _env_kwargs(args: argparse.Namespace, defaults: dict[str, Any]) -> dict[str, Any]:
    kwargs = args.env_kwargs or {}
    if args.env_id is None:
        return {**defaults, **kwargs}
    return kwargs


def registered_env_id(env_id: Any, source: str) -> str:
    """``env_id`` read from a file, accepted only as a name in Gymnasium's registry.

    Gymnasium's ``"module:Env-v0"`` form imports ``module``; an id that came from a file
    (a checkpoint's ``extra.env_id``) must never choose code to import, so it must be a
    registered id without ``:``. Ids typed on the command line are the user's choice
    and are passed to ``gym.make`` as given.

    Raises:
        ValueError: not a registered id.
    """
    import gymnasium as gym

    import exo_envs  # noqa: F401  (registers the ExoEnvs/ ids)

    if not isinstance(env_id, str) or ":" in env_id or env_id not in gym.registry:
        raise ValueError(
            f"{source} names env id {env_id!r}, which is not a registered Gymnasium id "
            "(ids read from files are only looked up in the registry, never imported); "
            "pass the env id on the command line"
        )
    return env_id


def _check_out(out: Path) -> Path:
    from acstate_wrapper.run_folder import RUN_OUTPUTS, check_writable

    try:
        return check_writable(out, RUN_OUTPUTS)
    except PermissionError as error:
        raise ValueError(str(error)) from None


def _check_memory(env_id: str, kwargs: dict[str, Any], samples: int) -> None:
    """Refuse before collecting when ``samples`` observations cannot fit in memory."""
    from acstate_wrapper.data import check_memory
    from acstate_wrapper.jobs.discover import make_env

    env = make_env(env_id, kwargs)
    space = env.observation_space
    env.close()
    check_memory(
        samples,
        tuple(space.shape or ()),
        space.dtype if space.dtype is not None else "float64",
        f"pass fewer --samples or a smaller observation of {env_id} (e.g. obs_type grid)",
    )


def _train_config(args: argparse.Namespace):
    """The ``--config`` file's TrainConfig (else the defaults), with the flags given."""
    from acstate_wrapper.config_json import from_json_file
    from acstate_wrapper.training.trainer import TrainConfig

    config = TrainConfig() if args.config is None else from_json_file(TrainConfig, args.config)
    flags = {name: getattr(args, name) for name in ("steps", "max_k", "seed", "objective")}
    overrides = {name: value for name, value in flags.items() if value is not None}
    if args.n_codes is not None:
        overrides["bottleneck"] = dataclasses.replace(config.bottleneck, n_codes=args.n_codes)
    if args.encoder is not None:
        overrides["encoder"] = dataclasses.replace(config.encoder, kind=args.encoder)
    return dataclasses.replace(config, **overrides)


@contextlib.contextmanager
def _tensorboard(directory: str | None, prefix: str, step_key: str) -> Iterator[list[Any]]:
    """The record callbacks of ``--tensorboard DIR``: none, or one logger (closed after)."""
    if directory is None:
        yield []
        return
    from acstate_wrapper.integrations.tensorboard import TensorBoardLogger

    if Path(directory).exists() and not Path(directory).is_dir():
        raise ValueError(f"--tensorboard {directory} is a file; pass a folder for the event files")
    try:
        logger = TensorBoardLogger(directory, prefix, step_key)
    except ImportError as error:
        raise ValueError(f"--tensorboard: {error}") from None
    with logger:
        yield [logger]


def discover(args: argparse.Namespace) -> None:
    """Discover the control-endogenous latent state of an environment."""
    from acstate_wrapper.config_json import annotated_json
    from acstate_wrapper.jobs.discover import discover as run_discovery

    config = _train_config(args)
    if args.print_config:
        print(json.dumps(annotated_json(config), indent=2))
        return
    if args.dataset is not None:
        env_id = args.env_id or ""  # empty: the env the dataset recorded, if any
        name = env_id or str(args.dataset).rstrip("/")
        kwargs = _env_kwargs(args, {})
    else:
        env_id = name = args.env_id or DEFAULT_ENV_ID
        kwargs = _env_kwargs(args, DEFAULT_ENV_KWARGS)
        _check_memory(env_id, kwargs, args.samples + args.eval_samples)
    out = _check_out(Path(args.out or f"runs/discover/{name.split('/')[-1]}"))
    with _tensorboard(args.tensorboard, "train", "step") as callbacks:
        _, report = run_discovery(
            env_id,
            samples=args.samples,
            seed=config.seed,
            env_kwargs=kwargs,
            config=config,
            out=out,
            eval_samples=args.eval_samples,
            progress=not args.quiet,
            dataset=args.dataset,
            callbacks=callbacks,
            agreement_seeds=args.agreement_seeds,
            reseed=not args.no_reseed,
        )
    print(
        f"{report.objective} on {name} {json.dumps(report.env_kwargs)}, {report.samples} samples\n"
    )
    print(report.table())
    print(f"\nencoder, metrics.json, report.md and plots written to {out}/")


def evaluate(args: argparse.Namespace) -> None:
    """Score a saved encoder on fresh trajectories of an environment."""
    from acstate_wrapper.checkpoint import load_model, read_config
    from acstate_wrapper.data import collect_random
    from acstate_wrapper.jobs.discover import HELD_OUT_SEED_OFFSET, make_env, score

    extra = read_config(args.encoder).get("extra", {})
    source = f"{args.encoder}/config.json"
    if args.env_id is not None:
        env_id = args.env_id
    elif "env_id" in extra:
        env_id = registered_env_id(extra["env_id"], source)
    else:
        env_id = DEFAULT_ENV_ID
    if args.env_kwargs is not None:
        kwargs = args.env_kwargs
    else:
        kwargs = extra.get("env_kwargs", {})
        if not isinstance(kwargs, dict):
            raise ValueError(f"{source}: extra.env_kwargs must be a JSON object, got {kwargs!r}")
    model = load_model(args.encoder)
    _check_memory(env_id, kwargs, 2 * args.samples)
    env = make_env(env_id, kwargs)
    if env.observation_space.shape != model.config.obs_shape:
        raise SystemExit(
            f"the encoder expects observations of shape {model.config.obs_shape}, {env_id} with "
            f"{kwargs} gives {env.observation_space.shape}; pass the env kwargs it was trained with"
        )
    reseed, progress = not args.no_reseed, not args.quiet
    mapping = collect_random(env, args.samples, args.seed, progress, reseed=reseed)
    test = collect_random(
        make_env(env_id, kwargs),
        args.samples,
        seed=args.seed + HELD_OUT_SEED_OFFSET,
        progress=progress,
        reseed=reseed,
    )
    metrics, _, _, _ = score(model, mapping, test, env)
    if metrics is None:
        raise SystemExit(f"acstate evaluate: {env_id} reports no info['endo_state'] to score")
    print(json.dumps(metrics.as_dict(), indent=2))


def explore(args: argparse.Namespace) -> None:
    """Explore an environment with the planning policy (Algorithm 2) or a random one."""
    from acstate_wrapper.jobs.explore import ExploreConfig, run_exploration

    env_id = args.env_id or EXPLORE_ENV_ID
    kwargs = _env_kwargs(args, EXPLORE_ENV_KWARGS)
    out = _check_out(Path(args.out or f"runs/explore/{env_id.split('/')[-1]}-{args.policy}"))
    config = ExploreConfig(samples=args.samples, policy=args.policy, seed=args.seed)
    if args.n_codes is not None:
        bottleneck = dataclasses.replace(config.train.bottleneck, n_codes=args.n_codes)
        config = dataclasses.replace(
            config, train=dataclasses.replace(config.train, bottleneck=bottleneck)
        )
    _check_memory(env_id, kwargs, 2 * args.samples + config.eval_samples)
    with _tensorboard(args.tensorboard, "explore", "samples") as callbacks:
        run_exploration(
            env_id, kwargs, config, out, args.planning_trials, not args.quiet, callbacks
        )
    print((out / "report.md").read_text())
    print(f"encoder, explore.json, report.md and plots written to {out}/")


def bench(args: argparse.Namespace) -> None:
    """Reproduce the paper's tables beside its numbers, or run the generality benchmark."""
    from acstate_wrapper.jobs.tables import run_tables

    tables = [name for name in args.table if name != "generality"]
    generality = len(tables) < len(args.table)
    if not generality and (
        args.only or args.samples is not None or args.sweep or args.sweep_from is not None
    ):
        raise ValueError(
            "--only, --samples, --sweep and --sweep-from apply to `acstate bench generality` only"
        )
    if generality and args.quick:
        raise ValueError(
            "--quick applies to the paper's tables; for a short generality run pass "
            "--samples, --seeds and --only"
        )
    if tables:
        for result in run_tables(
            tables, quick=args.quick, out=args.out, progress=not args.quiet, seeds=args.seeds or 1
        ):
            print(result.markdown())
    if generality:
        from acstate_wrapper.jobs.generality import GeneralityConfig, run_generality

        config = GeneralityConfig(
            seeds=args.seeds or GeneralityConfig.seeds,
            only=tuple(args.only or ()),
            samples=args.samples,
            sweep=args.sweep,
            sweep_from=args.sweep_from,
            out=Path(args.out) / "generality",
        )
        print(run_generality(config, progress=not args.quiet).markdown())
    print(f"tables written to {args.out}/")


def demo(args: argparse.Namespace) -> None:
    """Make each registered env, step it at random and save a frame as PNG."""
    import gymnasium as gym
    import matplotlib.pyplot as plt

    import exo_envs
    from acstate_wrapper.run_folder import check_writable

    out = check_writable(Path(args.out))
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


def play(args: argparse.Namespace) -> None:
    """Drive an environment from the keyboard (the key bindings are printed)."""
    from exo_envs.play import play as run_play

    run_play(args.env_id, seed=args.seed, zoom=args.zoom, fps=args.fps, env_kwargs=args.env_kwargs)


def _add_env_arguments(
    parser: argparse.ArgumentParser, seed: int | None = 0, seed_help: str = "random seed"
) -> None:
    parser.add_argument(
        "--env-kwargs",
        type=json_object,
        default=None,
        metavar="JSON",
        help='gym.make kwargs as a JSON object, e.g. \'{"obs_type": "grid"}\'',
    )
    parser.add_argument("--seed", type=int_in(0, 2**32 - 1), default=seed, help=seed_help)
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _add_reseed_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--no-reseed",
        action="store_true",
        help="collect each run under its one seed (default: 16 parts of each run start from "
        "seeds of their own, cutting an episode that runs on past its part, so exogenous "
        "noise drawn per seeded reset varies); for an env "
        "whose controllable layout follows the reset seed",
    )


def _add_tensorboard_argument(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument(
        "--tensorboard",
        default=None,
        metavar="DIR",
        help=f"log {what} to TensorBoard event files in DIR (pip install 'acstate[tensorboard]')",
    )


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults shown after each option; descriptions and the examples kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False:
            return action.help  # "(default: None)" says nothing
        return super()._get_help_string(action)


def _command(commands, name: str, run: Callable[[argparse.Namespace], None]):
    parser = commands.add_parser(
        name,
        help=_plain(run.__doc__),
        description=_plain(run.__doc__),
        formatter_class=_HelpFormatter,
    )
    parser.set_defaults(run=run)
    return parser


def build_parser() -> argparse.ArgumentParser:
    from acstate_wrapper import __version__

    parser = argparse.ArgumentParser(
        prog="acstate",
        description=_plain(__doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n")[1]),
        epilog=EXAMPLES,
        formatter_class=_HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"acstate {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    samples = int_in(1, MAX_SAMPLES)

    d = _command(commands, "discover", discover)
    d.add_argument(
        "env_id",
        nargs="?",
        default=None,
        help=f"Gymnasium id (default {DEFAULT_ENV_ID} with {json.dumps(DEFAULT_ENV_KWARGS)})",
    )
    d.add_argument("--samples", type=samples, default=3000, help="random-policy training steps")
    d.add_argument(
        "--dataset",
        default=None,
        metavar="ID|PATH",
        help="train on a local Minari dataset instead of collecting (scored on its last fifth)",
    )
    d.add_argument("--eval-samples", type=samples, default=3000, help="held-out steps")
    d.add_argument("--out", default=None, help="output folder (default runs/discover/NAME)")
    d.add_argument(
        "--steps", type=int_in(1, 10**7), default=None, help="gradient steps at most (default 3000)"
    )
    d.add_argument(
        "--max-k",
        type=int_in(1, 10_000),
        default=None,
        help="largest multi-step horizon K (default 16)",
    )
    d.add_argument(
        "--n-codes", type=int_in(1, 65_536), default=None, help="codebook size (default 128)"
    )
    d.add_argument("--encoder", choices=ENCODER_KINDS, default=None, help="encoder (default auto)")
    d.add_argument(
        "--agreement-seeds",
        type=int_in(1, 10),
        default=1,
        help="train this many seeds on the same data and report how much their held-out "
        "codes agree (adjusted Rand index); each costs a training (default 1: off)",
    )
    d.add_argument(
        "--objective",
        choices=OBJECTIVE_NAMES,
        default=None,
        help="training objective (default acstate; the others are baselines)",
    )
    d.add_argument(
        "--config",
        default=None,
        metavar="FILE.json",
        help="every TrainConfig setting from a JSON object (see --print-config); the "
        "flags above and --seed override it",
    )
    d.add_argument(
        "--print-config",
        action="store_true",
        help="print the training settings (the defaults, or --config with the flags) as "
        "JSON with each one's help, and exit",
    )
    _add_tensorboard_argument(d, "the training curves (losses, codes used, perplexity)")
    _add_env_arguments(d, None, "random seed (default 0, or the --config file's seed)")
    _add_reseed_argument(d)

    e = _command(commands, "evaluate", evaluate)
    e.add_argument("encoder", help="the encoder/ folder written by acstate discover")
    e.add_argument(
        "env_id", nargs="?", default=None, help="default: the registered id it was trained on"
    )
    e.add_argument("--samples", type=samples, default=3000, help="steps of each trajectory")
    _add_env_arguments(e)
    _add_reseed_argument(e)

    x = _command(commands, "explore", explore)
    x.add_argument(
        "env_id",
        nargs="?",
        default=None,
        help=f"Gymnasium id (default {EXPLORE_ENV_ID} with {json.dumps(EXPLORE_ENV_KWARGS)})",
    )
    x.add_argument("--samples", type=samples, default=25_000, help="exploration steps")
    x.add_argument(
        "--policy", choices=POLICIES, default="planner", help="planner (Algorithm 2) or random"
    )
    x.add_argument(
        "--n-codes", type=int_in(1, 65_536), default=None, help="codebook size (default 128)"
    )
    x.add_argument(
        "--planning-trials",
        type=int_in(0, 100_000),
        default=0,
        help="random start-goal trials to run after",
    )
    x.add_argument("--out", default=None, help="output folder (default runs/explore/NAME)")
    _add_tensorboard_argument(x, "the states explored and codes used after each refit")
    _add_env_arguments(x)

    b = _command(commands, "bench", bench)
    b.add_argument(
        "table",
        nargs="+",
        help="table names, all (the paper's tables; an unknown name lists them; tables run "
        "together share runs), or generality (the discovery benchmark, into OUT/generality/)",
    )
    b.add_argument("--quick", action="store_true", help="tiny scale, seconds (for tests)")
    b.add_argument(
        "--seeds",
        type=int_in(1, 1000),
        default=None,
        help="run seeds 0 .. N-1; cells become mean ± std (worst) (default 1; generality 5)",
    )
    b.add_argument(
        "--only", nargs="+", default=None, metavar="CASE", help="generality: these cases only"
    )
    b.add_argument(
        "--samples", type=samples, default=None, help="generality: samples of every case"
    )
    b.add_argument(
        "--sweep",
        action="store_true",
        help="generality: the smallest of 1,000 .. the case's samples (or --samples, which may "
        "be above it) at which every seed meets the targets",
    )
    b.add_argument(
        "--sweep-from",
        type=samples,
        default=None,
        metavar="N",
        help="generality: start the sweep at N (for a case known to miss below it)",
    )
    b.add_argument("--out", default="runs/bench", help="results folder")
    b.add_argument("--quiet", action="store_true", help="no progress output")

    m = _command(commands, "demo", demo)
    m.add_argument(
        "--steps", type=int_in(0, 100_000), default=20, help="random steps before the frame"
    )
    m.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0, help="random seed")
    m.add_argument("--out", default="runs/demo", help="folder for the PNG frames")

    p = _command(commands, "play", play)
    p.add_argument("env_id", help="a registered id, e.g. ExoEnvs/NineMaze-v0")
    p.add_argument("--zoom", type=float, default=None, help="window scale (default: fit)")
    p.add_argument("--fps", type=int_in(1, 240), default=None, help="frames per second")
    _add_env_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    keep_large_blocks()
    try:
        args.run(args)
    except (ValueError, TypeError, MemoryError) as error:
        raise SystemExit(f"acstate {args.command}: {error}") from None


if __name__ == "__main__":
    main()
