"""Planned exploration on the reset maze (paper Algorithm 2, Tables 2-4), with wall-clock.

Usage:
    python benchmarks/explore.py [--samples 25000] [--codes 50 60 70 80] [--trials 1000]

Runs ``acstate explore`` on ResetMaze-v0 (grid observations, 8 exogenous mazes, 2 reset
actions of 6) with the planning policy and with a random policy at the same budget,
then 1,000 planning trials with random start and goal cells, and optionally the
number-of-codes ablation. Writes ``benchmarks/results/explore.{json,md}`` and the
figures of the planner run under ``benchmarks/results/explore/``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from acstate_wrapper.exploration import ExploreConfig, run_exploration

RESULTS = Path(__file__).parent / "results"
ENV_ID = "ExoEnvs/ResetMaze-v0"
ENV_KWARGS = {"obs_type": "grid"}
PAPER_CODES = {50: (80.9, 25.4), 60: (97.1, 8.7), 70: (98.5, 4.4), 80: (100.0, 0.0)}
PAPER_PROGRESS = {2000: (27, 36), 4000: (47, 57), 6000: (55, 65), 8000: (63, 70),
                  10000: (63, 72), 12000: (66, 75), 14000: (66, 77), 16000: (66, 77),
                  18000: (68, 79), 20000: (68, 77)}  # fmt: skip


def run(config: ExploreConfig, trials: int, out: Path | None) -> dict:
    start = time.perf_counter()
    report, planning = run_exploration(ENV_ID, ENV_KWARGS, config, out, trials, progress=False)
    row = {
        "policy": config.policy,
        "n_codes": config.train.bottleneck.n_codes,
        "samples": config.samples,
        "states_explored": report.states_explored,
        "num_states": report.num_states,
        "dde_pct": None if report.metrics is None else round(report.metrics.dynamics_error, 2),
        "accuracy_pct": None if report.metrics is None else round(100 * report.metrics.accuracy, 2),
        "minutes": round((time.perf_counter() - start) / 60, 2),
        "progress": [dataclasses.asdict(p) for p in report.progress],
        "planning_success_pct": None if planning is None else round(100 * planning.success_rate, 1),
        "planning_trials": trials,
    }
    print(json.dumps({k: v for k, v in row.items() if k != "progress"}), flush=True)
    return row


def markdown(rows: dict[str, dict]) -> str:
    lines = [
        "Produced by `python benchmarks/explore.py` on a 2-core CPU (one torch thread). "
        f"`{ENV_ID}` with `{json.dumps(ENV_KWARGS)}` (8 exogenous mazes, 2 reset actions of 6); "
        "DDE and accuracy on a held-out block of 3,000 steps collected after the budget.",
        "",
        "| policy | codes | samples | states explored | held-out DDE | held-out accuracy "
        "| planning success | minutes |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows.values():
        planning = row["planning_success_pct"]
        planned = "-" if planning is None else f"{planning}% of {row['planning_trials']}"
        lines.append(
            f"| {row['policy']} | {row['n_codes']} | {row['samples']} | "
            f"{row['states_explored']}/{row['num_states']} | {row['dde_pct']}% | "
            f"{row['accuracy_pct']}% | "
            f"{planned} | "
            f"{row['minutes']} |"
        )
    main = rows.get("planner-128")
    if main:
        lines += ["", "Samples table (paper Table 4 beside):", "",
                  "| samples | states explored | codes used | paper: states | paper: codes |",
                  "| --- | --- | --- | --- | --- |"]  # fmt: skip
        for p in main["progress"]:
            paper = PAPER_PROGRESS.get(p["samples"], ("", ""))
            lines.append(
                f"| {p['samples']} | {p['states_explored']} | {p['codes_used']} | "
                f"{paper[0]} | {paper[1]} |"
            )
    ablation = [
        r for r in rows.values() if r["n_codes"] in PAPER_CODES and r["policy"] == "planner"
    ]
    if ablation:
        lines += ["", "Number of codes (paper Table 3 beside):", "",
                  "| codes | % states explored | DDE | paper: % explored | paper: DDE |",
                  "| --- | --- | --- | --- | --- |"]  # fmt: skip
        for r in ablation:
            paper = PAPER_CODES[r["n_codes"]]
            explored = 100 * r["states_explored"] / r["num_states"]
            lines.append(
                f"| {r['n_codes']} | {explored:.1f} | {r['dde_pct']}% | {paper[0]} | {paper[1]}% |"
            )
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
        bottleneck = dataclasses.replace(base.train.bottleneck, n_codes=n_codes)
        config = dataclasses.replace(
            base, policy=policy, train=dataclasses.replace(base.train, bottleneck=bottleneck)
        )
        main_run = (policy, n_codes) == ("planner", 128)
        out = RESULTS / "explore" if main_run else None
        rows[f"{policy}-{n_codes}"] = run(config, args.trials if main_run else 0, out)
        RESULTS.mkdir(exist_ok=True)
        path.write_text(json.dumps(rows, indent=2))
        (RESULTS / "explore.md").write_text(markdown(rows))


if __name__ == "__main__":
    main()
