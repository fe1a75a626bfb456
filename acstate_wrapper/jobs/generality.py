"""The generality benchmark behind ``acstate bench generality``: one default configuration.

Every case runs :func:`~acstate_wrapper.jobs.discover.discover` with the default
``TrainConfig`` (nothing tuned per environment) for seeds ``0 .. N-1``, each scored on a
fresh held-out trajectory from another seed, and every seed must meet the case's
targets. The cases: NineMaze (grid and pixels), ResetMaze without reset actions, the
small robot arm, the default house and every id of the exogenous-noise suite
(:data:`exo_envs.suite.SUITE_SPECS`). ``sweep`` finds the smallest sample count of
:data:`LADDER` at which every seed meets the targets.

Results go to ``bench_generality.json`` and ``bench_generality.md`` in the output
folder, one row per case: running some cases again replaces only their rows.

Example:
    >>> CASES["ninemaze-grid"].samples, CASES["housenav"].targets.exo_ignoring
    (3000, 90.0)
    >>> sweep_ladder(14_000)
    [1000, 2000, 3000, 5000, 10000, 14000]
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import torch

from acstate_wrapper.jobs.discover import discover
from acstate_wrapper.jobs.seeds import aggregate_rows
from acstate_wrapper.jobs.tables.result import TableResult
from acstate_wrapper.nn.encoders import CNNEncoder, EncoderConfig
from acstate_wrapper.training.trainer import TrainConfig, training_threads
from exo_envs.suite import SUITE_SPECS
from exo_envs.validation import check_int

DEFAULT_OUT = Path("runs/bench/generality")
LADDER = (1_000, 2_000, 3_000, 5_000, 10_000, 14_000, 20_000, 25_000, 30_000, 40_000, 50_000)
"""The sample counts a sweep tries, up to each case's own (or ``samples``, which may be
above it: the count at which a case that misses at its own first meets its targets)."""


@dataclass(frozen=True)
class Targets:
    """What every seed must reach on held-out data (None: not scored), and the wall-clock
    minutes of one run (collect, train, evaluate) reported beside it, not enforced.

    Attributes:
        accuracy: endo-state (for the house: viewpoint) accuracy %, at least.
        dde: dynamics difference error %, at most.
        parsimony: states visited per code used, at least.
        exo_ignoring: exogenous-noise-ignoring accuracy %, at least.
        minutes: the time target (reported only).
    """

    accuracy: float = 99.0
    dde: float | None = 1.0
    parsimony: float = 0.9
    exo_ignoring: float | None = None
    minutes: float | None = None

    def missed(self, row: dict[str, Any]) -> list[str]:
        """The targets a seed's row misses, as text (empty: all met).

        Example:
            >>> Targets().missed({"accuracy": 98.0, "dde": 0.5, "parsimony": 1.0})
            ['accuracy 98.00% < 99%']
        """
        found = []
        if row["accuracy"] < self.accuracy:
            found.append(f"accuracy {row['accuracy']:.2f}% < {self.accuracy:g}%")
        if self.dde is not None and row["dde"] > self.dde:
            found.append(f"DDE {row['dde']:.2f}% > {self.dde:g}%")
        if row["parsimony"] < self.parsimony:
            found.append(f"parsimony {row['parsimony']:.3f} < {self.parsimony:g}")
        if self.exo_ignoring is not None and row["exo_ignoring"] < self.exo_ignoring:
            found.append(f"exo-noise-ignoring {row['exo_ignoring']:.1f}% < {self.exo_ignoring:g}%")
        return found

    def text(self) -> str:
        """The targets in one cell, e.g. ``acc >= 99, DDE <= 1, pars >= 0.9``."""
        parts = [f"acc >= {self.accuracy:g}"]
        if self.dde is not None:
            parts.append(f"DDE <= {self.dde:g}")
        if self.exo_ignoring is not None:
            parts.append(f"exo-ign >= {self.exo_ignoring:g}")
        parts.append(f"pars >= {self.parsimony:g}")
        if self.minutes is not None:
            parts.append(f"(time <= {self.minutes:g} min)")
        return ", ".join(parts)


@dataclass(frozen=True)
class Case:
    """One environment of the benchmark: ``gym.make(env_id, **env_kwargs)`` trained on
    ``samples`` random-policy steps."""

    name: str
    env_id: str
    samples: int
    targets: Targets
    env_kwargs: dict[str, Any] = field(default_factory=dict)


def _suite_case(env_id: str) -> Case:
    """A suite id: 20,000 samples; time target 2 minutes at 48x48 (panels are 96x96 and
    have none), 5 for the largest MiniGrid."""
    panel = any(noise["kind"] == "panel" for noise in SUITE_SPECS[env_id]["kwargs"]["noise"])
    largest = env_id == "ExoEnvs/MiniGridEmpty16x16Overlay-v0"
    minutes = 5.0 if largest else None if panel else 2.0
    name = env_id.split("/")[1].removesuffix("-v0")
    return Case(name, env_id, 20_000, Targets(minutes=minutes))


CASES: dict[str, Case] = {
    case.name: case
    for case in [
        Case("ninemaze-grid", "ExoEnvs/NineMaze-v0", 3_000, Targets(), {"obs_type": "grid"}),
        Case(
            "ninemaze-pixels",
            "ExoEnvs/NineMaze-v0",
            3_000,
            Targets(minutes=1.0),
            {"obs_type": "pixels"},
        ),
        Case(
            "resetmaze-noreset-grid",
            "ExoEnvs/ResetMaze-v0",
            25_000,
            Targets(),
            {"obs_type": "grid", "num_reset_actions": 0},
        ),
        Case(
            "distractorarm-small",
            "ExoEnvs/DistractorArmSmall-v0",
            14_000,
            Targets(accuracy=99.8, dde=0.5),
        ),
        Case(
            "housenav",
            "ExoEnvs/HouseNav-v0",
            20_000,
            Targets(accuracy=95.0, dde=None, exo_ignoring=90.0),
        ),
        *[_suite_case(env_id) for env_id in SUITE_SPECS],
        # CliffWalking's frame in its own 4x12 shape: three square tiles wide, crossed by
        # the agent, so the encoder's pick has to come from the data, not the shape
        Case(
            "CliffWalkingOverlay16x48",
            "ExoEnvs/CliffWalkingOverlay-v0",
            20_000,
            Targets(minutes=2.0),
            {"size": [16, 48]},
        ),
    ]
}
"""Every case by name, in the order of the table."""


@dataclass(frozen=True)
class GeneralityConfig:
    """What to run.

    Attributes:
        seeds: seeds ``0 .. seeds-1`` per case.
        only: case names to run (empty: every case).
        samples: training samples of every case run (None: each case's own).
        sweep: try the sample counts of :data:`LADDER` up to the case's (or ``samples``),
            smallest first, and report the first at which every seed meets the targets.
        sweep_from: the least count a sweep tries (None: the ladder's first), for a case
            already known to miss below it; a sweep that meets there reports
            ``"<= N"``, since nothing below was tried.
        eval_samples: steps of each held-out trajectory.
        out: the results folder.
    """

    seeds: int = 5
    only: tuple[str, ...] = ()
    samples: int | None = None
    sweep: bool = False
    sweep_from: int | None = None
    eval_samples: int = 3000
    out: Path = DEFAULT_OUT

    def __post_init__(self) -> None:
        check_int(self.seeds, "seeds", low=1)
        check_int(self.eval_samples, "eval_samples", low=1)
        if self.samples is not None:
            check_int(self.samples, "samples", low=2)
        if self.sweep_from is not None:
            check_int(self.sweep_from, "sweep_from", low=2)
            if not self.sweep:
                raise ValueError("sweep_from applies to a sweep only: pass sweep=True (--sweep)")
        unknown = sorted(set(self.only) - set(CASES))
        if unknown:
            raise ValueError(f"unknown generality cases {unknown}; choose from {list(CASES)}")

    def command(self, case: str) -> str:
        """The command that reproduces ``case``'s row."""
        parts = ["acstate bench generality", f"--only {case}", f"--seeds {self.seeds}"]
        if self.samples is not None:
            parts.append(f"--samples {self.samples}")
        if self.sweep:
            parts.append("--sweep")
        if self.sweep_from is not None:
            parts.append(f"--sweep-from {self.sweep_from}")
        return " ".join(parts)


def sweep_ladder(top: int, start: int | None = None) -> list[int]:
    """The sample counts of a sweep up to ``top``: :data:`LADDER`'s below it (if
    ``start`` is given, ``start`` and those above it), then ``top``.

    Example:
        >>> sweep_ladder(50_000, start=25_000)
        [25000, 30000, 40000, 50000]
    """
    low = LADDER[0] if start is None else start
    return [n for n in sorted({low, *LADDER}) if low <= n < top] + [top]


REFERENCE_FRAMES = 512
"""Frames in the reference step: a default warm-up batch (256 pairs, both ends)."""


def reference_step_ms(threads: int, repeats: int = 5) -> float:
    """Milliseconds one reference step takes on this machine now, with ``threads`` torch
    threads: the default CNN encoder's forward and backward pass over
    :data:`REFERENCE_FRAMES` random 48x48 frames (a warm-up step of a suite case), median
    of ``repeats`` after one untimed pass.

    A run's minutes say little without it: on this 2-core machine it measured 110-197 ms
    on two threads over one evening with nothing else of ours running (the host's own
    load), and 770 ms beside one other training run.
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with torch.random.fork_rng():
            torch.manual_seed(0)
            encoder = CNNEncoder((48, 48, 3), 0, 255, EncoderConfig())
            frames = torch.randint(0, 256, (REFERENCE_FRAMES, 48, 48, 3), dtype=torch.uint8)
        times = []
        for _ in range(repeats + 1):
            start = time.perf_counter()
            encoder(frames).square().mean().backward()
            times.append(1000 * (time.perf_counter() - start))
        return statistics.median(times[1:])
    finally:
        torch.set_num_threads(previous)


def run_seed(
    case: Case,
    samples: int,
    seed: int,
    eval_samples: int = 3000,
    train_config: TrainConfig | None = None,
) -> dict[str, Any]:
    """One discovery run of ``case`` with ``seed``: its held-out figures (%, minutes),
    the targets it missed and the self-diagnosis it reported.

    ``train_config`` None (the benchmark) is the default ``TrainConfig(seed=seed)``;
    tests pass a tiny one.
    """
    config = None if train_config is None else replace(train_config, seed=seed)
    threads = training_threads(config or TrainConfig(seed=seed))
    reference_ms = reference_step_ms(threads)
    _, report = discover(
        case.env_id,
        samples=samples,
        seed=seed,
        env_kwargs=case.env_kwargs,
        config=config,
        eval_samples=eval_samples,
        progress=False,
    )
    metrics = report.metrics
    if metrics is None:
        raise ValueError(f"{case.env_id} reports no info['endo_state'] to score")
    row: dict[str, Any] = {
        "method": case.name,
        "seed": seed,
        "accuracy": 100 * metrics.accuracy,
        "dde": metrics.dynamics_error,
        "parsimony": metrics.parsimony,
        "exo_ignoring": None,
        "codes_used": metrics.codes_used,
        "states": metrics.states_explored,
        "train_minutes": report.timings["train"] / 60,
        "minutes": sum(report.timings.values()) / 60,
        "merge_bound_reached": report.codebook.get("merge_bound_reached"),
        "fringe_joined": report.codebook.get("fringe_codes_joined"),
        "restarted_at": report.warm_up_restarted_at,
        "threads": threads,
        "reference_ms": reference_ms,
    }
    if case.targets.exo_ignoring is not None:
        if not report.exo:
            raise ValueError(f"{case.env_id} reports no categorical info['exo_state'] to score")
        row.update(report.exo)
    missed = case.targets.missed(row)
    markov = report.diagnosis.get("markov", {})
    return {
        **row,
        "met": not missed,
        "missed": missed,
        "within_time": None
        if case.targets.minutes is None
        else row["minutes"] <= case.targets.minutes,
        "problems": list(report.diagnosis.get("problems", [])),
        "markov": markov.get("markov"),
        "markov_message": markov.get("message", ""),
    }


def run_seeds(
    case: Case,
    samples: int,
    seeds: int,
    eval_samples: int = 3000,
    train_config: TrainConfig | None = None,
    stop_on_miss: bool = False,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """:func:`run_seed` for seeds ``0 .. seeds-1`` (up to the first that misses a
    target, with ``stop_on_miss``)."""
    rows = []
    for seed in range(seeds):
        rows.append(run_seed(case, samples, seed, eval_samples, train_config))
        if progress:
            shown = {k: v for k, v in rows[-1].items() if k not in ("markov_message", "problems")}
            print(f"generality {case.name} @{samples}: {shown}", flush=True)
        if stop_on_miss and not rows[-1]["met"]:
            break
    return rows


def case_row(
    case: Case, samples: int, per_seed: Sequence[dict[str, Any]], command: str
) -> dict[str, Any]:
    """The table row of ``case`` from its seeds' rows: mean, standard deviation and worst
    of each figure (:func:`~acstate_wrapper.jobs.seeds.aggregate_rows`), whether every
    seed met the targets, and the case's settings."""
    (row,) = aggregate_rows([[seed_row] for seed_row in per_seed])
    n_met = sum(seed_row["met"] for seed_row in per_seed)
    return {
        **row,
        "env_id": case.env_id,
        "env_kwargs": case.env_kwargs,
        "samples": samples,
        "targets": asdict(case.targets),
        "target": case.targets.text(),
        "seeds_met": f"{n_met}/{len(per_seed)}",
        "first_met": "-",
        "command": command,
    }


def sweep_case(
    case: Case,
    top: int,
    config: GeneralityConfig,
    train_config: TrainConfig | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """The row of ``case`` at the smallest sample count of :func:`sweep_ladder` at which
    every seed meets the targets (below ``top``, a count stops at its first seed that
    misses), or at ``top`` with every seed if none does; with the counts tried.
    ``config.sweep_from`` starts the ladder there: a sweep met at its first count
    reports ``"<= N"``."""
    tried = []
    ladder = sweep_ladder(top, config.sweep_from)
    for samples in ladder:
        per_seed = run_seeds(
            case,
            samples,
            config.seeds,
            config.eval_samples,
            train_config,
            stop_on_miss=samples < top,
            progress=progress,
        )
        met = len(per_seed) == config.seeds and all(r["met"] for r in per_seed)
        tried.append({"samples": samples, "seeds_run": len(per_seed), "met": met})
        if met or samples == top:
            row = case_row(case, samples, per_seed, config.command(case.name))
            first = f"<= {samples}" if samples == ladder[0] > LADDER[0] else str(samples)
            return {**row, "first_met": first if met else "not met", "sweep": tried}
    raise AssertionError("unreachable: the ladder ends at top")


def generality_table(rows: Sequence[dict[str, Any]]) -> TableResult:
    """The table of the case rows (any subset of :data:`CASES`, in its order)."""
    notes = [
        "Every case: `discover` with the default `TrainConfig` (nothing set per "
        "environment) for each seed, scored on a fresh held-out trajectory from another "
        "seed. Each figure: mean ± sample standard deviation over the seeds, the worst "
        "seed in brackets (lowest accuracy and parsimony, highest DDE and minutes). "
        "Every seed must meet the targets; time targets are reported, not enforced. "
        "Minutes depend on the machine's load and threads: `reference step ms` is the "
        "default CNN's forward and backward pass over one 48x48 warm-up batch, timed "
        "before each seed on its threads, so minutes compare where it does. "
        "Rows may come from separate runs: each row's `command` in "
        "`bench_generality.json` reproduces it.",
    ]
    for row in rows:
        notes += _diagnosis_notes(row)
    return TableResult(
        name="generality",
        title="Generality: one default configuration on every environment",
        command="acstate bench generality",
        columns=[
            ("samples", "samples", "d"),
            ("accuracy", "held-out accuracy %", ".2f"),
            ("dde", "DDE %", ".2f"),
            ("parsimony", "parsimony", ".3f"),
            ("exo_ignoring", "exo-noise-ignoring %", ".1f"),
            ("codes_used", "codes used", "d"),
            ("states", "states", "d"),
            ("train_minutes", "training minutes", ".2f"),
            ("minutes", "minutes in all", ".2f"),
            ("reference_ms", "reference step ms", ".0f"),
            ("threads", "torch threads", "d"),
            ("seeds_met", "seeds meeting targets", "s"),
            ("met", "every seed met", "s"),
            ("target", "target", "s"),
            ("first_met", "first met at (sweep)", "s"),
        ],
        rows=list(rows),
        paper={},
        paper_keys=[],
        notes=notes,
        row_heading="case",
    )


def _diagnosis_notes(row: dict[str, Any]) -> list[str]:
    """Per seed of a case row: the targets missed, the self-diagnosis problems and the
    Markov check's message when it is not Markov or could not tell (nothing when all is
    well)."""
    lines = []
    for seed_row in row["per_seed"]:
        said = [*seed_row["missed"], *seed_row["problems"]]
        if seed_row["markov"] is not True and seed_row["markov_message"]:
            said.append(seed_row["markov_message"])
        if said:
            lines.append(f"seed {seed_row['seed']}: " + "; ".join(said))
    if not lines:
        return []
    return [f"**{row['method']}** ({row['samples']} samples): " + " | ".join(lines)]


def read_rows(path: Path) -> dict[str, dict[str, Any]]:
    """The case rows of an earlier ``bench_generality.json`` (none if there is none)."""
    if not path.exists():
        return {}
    return {row["method"]: row for row in json.loads(path.read_text())["rows"]}


def run_generality(
    config: GeneralityConfig | None = None,
    train_config: TrainConfig | None = None,
    progress: bool = True,
) -> TableResult:
    """Run the cases of ``config``, replace their rows in ``config.out`` and write the
    table (JSON and Markdown); return it.

    ``train_config`` None (the benchmark's point) trains with the default
    ``TrainConfig``; tests pass a tiny one.
    """
    config = config or GeneralityConfig()
    out = Path(config.out)
    rows: dict[str, dict[str, Any]] = {}
    for name in config.only or list(CASES):
        case = CASES[name]
        samples = config.samples or case.samples
        start = time.perf_counter()
        if config.sweep:
            rows[name] = sweep_case(case, samples, config, train_config, progress)
        else:
            per_seed = run_seeds(
                case, samples, config.seeds, config.eval_samples, train_config, progress=progress
            )
            rows[name] = case_row(case, samples, per_seed, config.command(name))
        rows[name]["wall_minutes"] = (time.perf_counter() - start) / 60
        # after every case, over the rows on disk now (an interrupted run keeps its
        # finished rows; runs of other cases side by side keep theirs)
        merged = {**read_rows(out / "bench_generality.json"), **rows}
        generality_table([merged[n] for n in CASES if n in merged]).write(out)
    merged = {**read_rows(out / "bench_generality.json"), **rows}
    return generality_table([merged[n] for n in CASES if n in merged])
