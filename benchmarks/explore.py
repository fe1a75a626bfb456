"""Planned exploration on the reset maze (paper Algorithm 2), with wall-clock.

Usage:
    python benchmarks/explore.py [--samples 25000] [--codes 50 60 70 80] [--trials 1000]

Runs ``acstate explore`` on ResetMaze-v0 (grid observations, 8 exogenous mazes, 2 reset
actions of 6) with the planning policy and with a random policy at the same budget,
then 1,000 planning trials with random start and goal cells, and optionally the
number-of-codes ablation. Writes ``benchmarks/results/explore.{json,md}`` and the
figures of the planner run under ``benchmarks/results/explore/``. The paper's Tables 2-4
beside such runs (baselines, codes ablation, progress): ``acstate bench mazes``,
``acstate bench codes``, ``acstate bench samples``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from acstate_wrapper.jobs.explore import ExploreConfig, run_exploration
from acstate_wrapper.jobs.tables.mazes import (
    MAZE_ENV_ID,
    MAZE_KWARGS,
    exploration_config,
    exploration_row,
)

RESULTS = Path(__file__).parent / "results"


def run(config: ExploreConfig, trials: int, out: Path | None) -> dict:
    start = time.perf_counter()
    report, planning = run_exploration(
        MAZE_ENV_ID, MAZE_KWARGS, config, out, trials, progress=False
    )
    row = exploration_row(config, report, time.perf_counter() - start)
    row["planning_success_pct"] = None if planning is None else 100 * planning.success_rate
    row["planning_trials"] = trials
    print(json.dumps({k: v for k, v in row.items() if k != "progress"}), flush=True)
    return row


def markdown(rows: dict[str, dict]) -> str:
    lines = [
        "Produced by `python benchmarks/explore.py` on a 2-core CPU (one torch thread). "
        f"`{MAZE_ENV_ID}` with `{json.dumps(MAZE_KWARGS)}` (8 exogenous mazes, 2 reset "
        "actions of 6); "
        "DDE and accuracy on a held-out block of 3,000 steps collected after the budget.",
        "",
        "| policy | codes | samples | states explored | held-out DDE | held-out accuracy "
        "| planning success | minutes |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows.values():
        planning = row["planning_success_pct"]
        planned = "-" if planning is None else f"{planning:.1f}% of {row['planning_trials']}"
        lines.append(
            f"| {row['policy']} | {row['n_codes']} | {row['samples']} | "
            f"{row['states_explored']}/{row['num_states']} | {row['dde_pct']:.2f}% | "
            f"{row['accuracy_pct']:.2f}% | {planned} | {row['minutes']:.2f} |"
        )
    lines += [
        "",
        "The paper's Tables 2-4 beside such runs (every baseline's exploration, the codes "
        "ablation, the progress of one run): `acstate bench mazes`, `acstate bench codes`, "
        "`acstate bench samples` ([bench_mazes.md](bench_mazes.md), "
        "[bench_codes.md](bench_codes.md), [bench_samples.md](bench_samples.md)).",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=25_000)
    parser.add_argument("--trials", type=int, default=1000, help="planning trials (planner)")
    parser.add_argument("--codes", type=int, nargs="*", default=[], help="ablation code counts")
    parser.add_argument("--skip-main", action="store_true", help="only run the ablation")
    args = parser.parse_args()
    path = RESULTS / "explore.json"
    rows = json.loads(path.read_text()) if path.exists() else {}
    base = ExploreConfig(samples=args.samples)
    runs = [] if args.skip_main else [("planner", 128), ("random", 128)]
    runs += [("planner", n) for n in args.codes]
    for policy, n_codes in runs:
        config = exploration_config(base, n_codes, policy=policy)
        main_run = (policy, n_codes) == ("planner", 128)
        out = RESULTS / "explore" if main_run else None
        rows[f"{policy}-{n_codes}"] = run(config, args.trials if main_run else 0, out)
        RESULTS.mkdir(exist_ok=True)
        path.write_text(json.dumps(rows, indent=2))
        (RESULTS / "explore.md").write_text(markdown(rows))


if __name__ == "__main__":
    main()
