"""The generality benchmark (issue 15): AC-State's default configuration on every env.

Usage:
    python benchmarks/generality.py [--seeds 5] [--only CASE ...] [--samples N]
        [--sweep [--sweep-from N]]

The run of ``acstate bench generality`` (:mod:`acstate_wrapper.jobs.generality`): each
case trained with the default ``TrainConfig`` for seeds 0 .. N-1, scored on a fresh
held-out trajectory, every seed held to the case's targets. Results go to
``benchmarks/results/generality/bench_generality.{json,md}`` (``--out DIR``: to
``DIR/generality/``); running some cases again replaces only their rows. ``--sweep``
reports the smallest sample count at which every seed meets its targets, up to the case's
own or up to ``--samples N`` above it (for a case that misses at its own count);
``--sweep-from N`` starts it at N, for a case already known to miss below.
"""

from __future__ import annotations

import sys
from pathlib import Path

from acstate_wrapper.cli import main

RESULTS = Path(__file__).parent / "results"

if __name__ == "__main__":
    arguments = sys.argv[1:]
    if not any(a == "--out" or a.startswith("--out=") for a in arguments):
        arguments += ["--out", str(RESULTS)]
    main(["bench", "generality", *arguments])
