"""Held-out AC-State figures on the built-in environments, with wall-clock.

Usage:
    python benchmarks/discover.py [--only NAME ...] [--samples-sweep]

Each configuration runs the same job as ``acstate discover``: one random-policy
trajectory for training, a fresh trajectory from another seed for scoring. Results go to
``benchmarks/results/discover.json`` and ``discover.md`` (one row per configuration;
re-running a subset updates only its rows).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from acstate_wrapper.jobs.discover import discover
from acstate_wrapper.jobs.tables.arm import ARM_FULL, ARM_TRAIN

RESULTS = Path(__file__).parent / "results"

# The arm: the settings of `acstate bench arm` (diameter 4: max_k 5; 9 states: 32 codes;
# 32x32 CNN input; 2,000 steps of 128 pairs, the codebook after a 1,200-step warm-up).
TRAIN_CONFIGS = {
    "arm-64": replace(ARM_TRAIN, steps=ARM_FULL.steps, batch_size=ARM_FULL.batch_size),
}

# name: (env id, kwargs, samples, targets: accuracy %, DDE %, parsimony, minutes)
CONFIGS: dict[str, tuple[str, dict, int, tuple[float, float, float, float]]] = {
    "ninemaze-grid": ("ExoEnvs/NineMaze-v0", {"obs_type": "grid"}, 3000, (99.0, 1.0, 0.9, 3)),
    "ninemaze-pixels": ("ExoEnvs/NineMaze-v0", {"obs_type": "pixels"}, 3000, (99.0, 1.0, 0.9, 10)),
    "resetmaze-noreset-grid": (
        "ExoEnvs/ResetMaze-v0",
        {"obs_type": "grid", "num_reset_actions": 0},
        25000,
        (99.0, 1.0, 0.9, 0),
    ),
    "arm-64": ("ExoEnvs/DistractorArmSmall-v0", {}, 14000, (99.8, 0.5, 0.0, 0)),
}


def run(name: str, samples: int | None = None) -> dict:
    env_id, kwargs, default_samples, targets = CONFIGS[name]
    samples = samples or default_samples
    _, report = discover(
        env_id, samples=samples, env_kwargs=kwargs, config=TRAIN_CONFIGS.get(name), progress=False
    )
    m = report.metrics
    minutes = sum(report.timings.values()) / 60
    accuracy_target, dde_target, parsimony_target, minutes_target = targets
    met = (
        100 * m.accuracy >= accuracy_target
        and m.dynamics_error <= dde_target
        and m.parsimony >= parsimony_target
        and (minutes_target == 0 or minutes <= minutes_target)
    )
    row = {
        "name": name,
        "env_id": env_id,
        "env_kwargs": kwargs,
        "samples": samples,
        "accuracy_pct": round(100 * m.accuracy, 2),
        "reverse_purity_pct": round(100 * m.reverse_purity, 2),
        "parsimony": round(m.parsimony, 3),
        "dde_pct": round(m.dynamics_error, 2),
        "codes_used": m.codes_used,
        "states": m.states_explored,
        "minutes": round(minutes, 2),
        "train_accuracy_pct": round(100 * report.train_metrics.accuracy, 2),
        "memorised": report.memorised,
        "targets": {
            "accuracy_pct": accuracy_target,
            "dde_pct": dde_target,
            "parsimony": parsimony_target,
            "minutes": minutes_target or None,
        },
        "target_met": met,
    }
    print(json.dumps(row))
    return row


def write(rows: dict[str, dict]) -> None:
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "discover.json").write_text(json.dumps(rows, indent=2))
    lines = [
        "| configuration | samples | held-out accuracy | DDE | parsimony | codes / states "
        "| minutes | target met |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key, r in rows.items():
        lines.append(
            f"| {key} | {r['samples']} | {r['accuracy_pct']:.2f}% | {r['dde_pct']:.2f}% | "
            f"{r['parsimony']:.3f} | {r['codes_used']} / {r['states']} | {r['minutes']:.1f} | "
            f"{'yes' if r['target_met'] else 'no'} |"
        )
    (RESULTS / "discover.md").write_text(
        "Produced by `python benchmarks/discover.py` on a 2-core CPU; metrics on a fresh "
        "held-out trajectory of 3,000 steps.\n\n" + "\n".join(lines) + "\n"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", choices=sorted(CONFIGS), default=None)
    parser.add_argument(
        "--samples-sweep",
        nargs="*",
        type=int,
        default=None,
        help="also run these smaller sample counts to find where targets are first met",
    )
    args = parser.parse_args()
    path = RESULTS / "discover.json"
    rows = json.loads(path.read_text()) if path.exists() else {}
    for name in args.only or list(CONFIGS):
        rows[name] = run(name)
        for samples in args.samples_sweep or []:
            rows[f"{name}@{samples}"] = run(name, samples)
        write(rows)


if __name__ == "__main__":
    main()
