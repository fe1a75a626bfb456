"""Kill test: ``SIGKILL`` at random moments of ``acstate discover --out`` reruns.

One run writes the folder; then each round reruns ``discover`` into the same ``--out``
with another seed (so another model) and kills it with ``SIGKILL`` after a uniformly
random delay in ``[0, 1.05 * T]``, ``T`` the measured length of a whole run (so some
rounds finish and most are killed somewhere in collection, training, evaluation or the
writing). After each round the folder must load as the previous run's model or the new
one, never a mix: ``load_model`` succeeds (a mixed folder fails its SHA-256 checks), the
encoder's ``extra.seed`` equals ``metrics.json``'s seed, and that seed is the old or the
new one. The training settings are tiny, so each run takes seconds.

Run:
    python benchmarks/kill_test.py                 # 100 rounds (~10 minutes on 2 cores)
    python benchmarks/kill_test.py --rounds 5      # a quick look
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from acstate_wrapper.checkpoint import load_model

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--samples", "300", "--eval-samples", "100", "--steps", "60", "--max-k", "3",
        "--n-codes", "16", "--env-kwargs", '{"obs_type": "grid", "num_exo": 1}',
        "--quiet"]  # fmt: skip


def command(out: Path, seed: int) -> list[str]:
    return [sys.executable, "-m", "acstate_wrapper.cli", "discover", "--out", str(out),
            "--seed", str(seed), *TINY]  # fmt: skip


def environment() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}


def state_of(out: Path) -> tuple[str, int | None]:
    """("ok", seed) when the folder is whole, else (what is wrong, None)."""
    if not out.is_dir():
        return "missing", None
    try:
        load_model(out / "encoder")
        extra = json.loads((out / "encoder" / "config.json").read_text())["extra"]
        metrics = json.loads((out / "metrics.json").read_text())
    except Exception as error:
        return f"unreadable: {type(error).__name__}: {error}", None
    if extra.get("seed") != metrics.get("seed"):
        return (
            f"mixed: encoder seed {extra.get('seed')} vs metrics seed {metrics.get('seed')}",
            None,
        )
    return "ok", int(metrics["seed"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0, help="seeds the kill moments")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/kill_test.json"))
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(scratch) / "run"
        start = time.perf_counter()
        subprocess.run(command(out, 0), env=environment(), check=True, capture_output=True)
        length = time.perf_counter() - start
        current = 0
        outcomes: Counter[str] = Counter()
        failures: list[str] = []
        for round_ in range(1, args.rounds + 1):
            delay = float(rng.uniform(0, 1.05 * length))
            process = subprocess.Popen(
                command(out, round_), env=environment(), stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
            )  # fmt: skip
            try:
                process.wait(timeout=delay)
            except subprocess.TimeoutExpired:
                os.kill(process.pid, signal.SIGKILL)
            process.wait()
            finished = process.returncode == 0
            state, seed = state_of(out)
            if state != "ok" or seed not in (current, round_):
                failures.append(f"round {round_} (delay {delay:.2f} s): {state}, seed {seed}")
                outcomes["FAILURE"] += 1
                continue
            outcomes[
                "finished" if finished else "killed, new" if seed == round_ else "killed, old"
            ] += 1
            current = seed
        leftovers = sorted(p.name for p in out.parent.iterdir() if p.name != "run")
    result = {
        "rounds": args.rounds,
        "run_seconds": length,
        "outcomes": dict(outcomes),
        "failures": failures,
        "staging_folders_left": leftovers,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    raise SystemExit(1 if failures else 0)


if __name__ == "__main__":
    main()
