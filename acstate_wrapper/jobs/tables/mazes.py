"""The reset-maze tables (paper, Tables 2-4): baselines, codes ablation, progress."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from acstate_wrapper.jobs.discover import make_env
from acstate_wrapper.jobs.explore import ExploreConfig, explore
from acstate_wrapper.jobs.reports import ExploreReport
from acstate_wrapper.jobs.tables.result import Scale, TableResult
from acstate_wrapper.training.objectives import get_objective

# ---------------------------------------------------------------- reset maze (Tables 2-4)
MAZE_ENV_ID = "ExoEnvs/ResetMaze-v0"
MAZE_KWARGS = {"obs_type": "grid"}
"""Grid observations: the controlled maze beside eight exogenous ones, 2 reset actions of 6."""
MAZE_CODES = 80
"""The codebook of the baselines and samples tables: the smallest of the paper's codes
ablation at which AC-State explores every state (its samples table uses up to 79)."""
MAZE_METHODS = ("contrastive", "autoencoder", "forward", "one_step_inverse", "acstate")
MAZES_PAPER = {
    "Contrastive": {"states_explored": 20, "dde_pct": 92.2},
    "Autoencoder": {"states_explored": 20, "dde_pct": 91.7},
    "Forward Generative": {"states_explored": 25, "dde_pct": 97.1},
    "AC-State": {"states_explored": 68, "dde_pct": 0.00},
}
"""The paper's reset-maze baselines (Table 2: states explored of 68, DDE %)."""
CODES = (50, 60, 70, 80)
CODES_PAPER = {
    "50": {"explored_pct": 80.9, "dde_pct": 25.4},
    "60": {"explored_pct": 97.1, "dde_pct": 8.7},
    "70": {"explored_pct": 98.5, "dde_pct": 4.4},
    "80": {"explored_pct": 100.0, "dde_pct": 0.0},
}
"""The paper's codes ablation (Table 3: % of the 68 states explored, DDE %) by code count."""
SAMPLES_PAPER = {
    str(samples): {"states_explored": states, "codes_used": codes}
    for samples, states, codes in [
        (2000, 27, 36), (4000, 47, 57), (6000, 55, 65), (8000, 63, 70), (10000, 63, 72),
        (12000, 66, 75), (14000, 66, 77), (16000, 66, 77), (18000, 68, 79), (20000, 68, 77),
    ]
}  # fmt: skip
"""The paper's exploration progress (Table 4: states explored and codes used) by samples."""


@dataclass(frozen=True)
class ExploreScale(Scale):
    """An exploration table's :class:`Scale` (``steps``: the first fit's gradient steps),
    with the random steps before the first fit, the goal-seeking steps between refits
    and the gradient steps of each refit (defaults: those of ``acstate explore``)."""

    batch_size: int = 256
    initial_random: int = ExploreConfig.initial_random
    refit_every: int = ExploreConfig.refit_every
    refit_steps: int = ExploreConfig.refit_steps

    def config(self, n_codes: int, objective: str = "acstate", seed: int = 0) -> ExploreConfig:
        """Planned exploration at this scale with ``n_codes`` codes, trained on ``objective``,
        seeded with ``seed``."""
        base = ExploreConfig(
            seed=seed,
            samples=self.samples,
            initial_random=self.initial_random,
            refit_every=self.refit_every,
            refit_steps=self.refit_steps,
            eval_samples=self.eval_samples,
        )
        train = replace(base.train, steps=self.steps, batch_size=self.batch_size)
        return exploration_config(replace(base, train=train), n_codes, objective)


MAZE_FULL = ExploreScale(samples=25_000, eval_samples=3_000, steps=2_000)
"""The paper's 25,000 samples, with the settings of ``acstate explore``."""
MAZE_QUICK = ExploreScale(
    samples=400,
    eval_samples=200,
    steps=40,
    batch_size=32,
    initial_random=200,
    refit_every=100,
    refit_steps=20,
)


def exploration_config(
    base: ExploreConfig, n_codes: int, objective: str = "acstate", policy: str | None = None
) -> ExploreConfig:
    """``base`` with a codebook of ``n_codes``, each fit training ``objective`` (and with
    ``policy`` if given)."""
    bottleneck = replace(base.train.bottleneck, n_codes=n_codes)
    train = replace(base.train, objective=objective, bottleneck=bottleneck)
    return replace(base, train=train, policy=policy or base.policy)


def exploration_row(config: ExploreConfig, report: ExploreReport, seconds: float) -> dict[str, Any]:
    """What one exploration run measured: states explored, held-out DDE and accuracy (%;
    None without ground truth), held-out codes used, minutes and the progress records."""
    metrics = report.metrics
    return {
        "policy": config.policy,
        "objective": config.train.objective,
        "n_codes": config.train.bottleneck.n_codes,
        "samples": config.samples,
        "states_explored": report.states_explored,
        "num_states": report.num_states,
        "explored_pct": 100 * report.states_explored / max(1, report.num_states),
        "dde_pct": None if metrics is None else metrics.dynamics_error,
        "accuracy_pct": None if metrics is None else 100 * metrics.accuracy,
        "codes_used": None if metrics is None else metrics.codes_used,
        "minutes": seconds / 60,
        "progress": [asdict(record) for record in report.progress],
    }


_EXPLORATIONS: dict[ExploreConfig, dict[str, Any]] = {}
"""Runs shared by the tables of one :func:`run_tables` call (``all``: the codes table at
80 codes, the samples table and the baselines' AC-State row are one run)."""


def explore_maze(config: ExploreConfig, progress: bool) -> dict[str, Any]:
    """:func:`exploration_row` of planned exploration of the reset maze with ``config``."""
    if config not in _EXPLORATIONS:
        start = time.perf_counter()
        env = make_env(MAZE_ENV_ID, MAZE_KWARGS)
        *_, report = explore(env, config, progress, MAZE_ENV_ID, MAZE_KWARGS)
        _EXPLORATIONS[config] = exploration_row(config, report, time.perf_counter() - start)
        if progress:
            row = _EXPLORATIONS[config]
            print(
                f"explore {config.train.objective} {config.train.bottleneck.n_codes} codes: "
                f"{ {k: v for k, v in row.items() if k != 'progress'} }",
                flush=True,
            )
    return _EXPLORATIONS[config]


EXPLORE_COLUMNS = [
    ("dde_pct", "held-out DDE %", ".2f"),
    ("accuracy_pct", "held-out accuracy %", ".2f"),
    ("codes_used", "codes used", "d"),
    ("minutes", "minutes", ".2f"),
]
"""The columns after states explored in the baselines and codes tables."""


def _maze_notes(scale: ExploreScale, n_codes: str, seed: int) -> str:
    return (
        f"`{MAZE_ENV_ID}` with `{json.dumps(MAZE_KWARGS)}` (68 cells, eight exogenous mazes, "
        f"2 reset actions of 6), planned exploration (Algorithm 2) with {scale.samples} "
        f"samples, seed {seed}, {n_codes}: {scale.initial_random} random "
        f"steps, then goal-seeking blocks of {scale.refit_every} steps or more between "
        f"refits ({scale.steps} gradient steps for the first fit, {scale.refit_steps} for "
        "each warm-started refit). States explored: distinct true cells visited within the "
        f"budget. Held-out DDE and accuracy: on {scale.eval_samples} further steps of the "
        "same policy, never trained on, codes mapped to cells on the exploration run."
    )


def mazes_table(quick: bool, out: Path, progress: bool = True, seed: int = 0) -> TableResult:
    """Reset-maze baselines: states explored and held-out DDE when each objective's encoder
    drives the exploration."""
    scale = MAZE_QUICK if quick else MAZE_FULL
    rows = []
    for name in MAZE_METHODS:
        row = explore_maze(scale.config(MAZE_CODES, name, seed), progress)
        rows.append({"method": get_objective(name).label, **row})
    return TableResult(
        name="mazes",
        title="Reset maze: exploration with each method's codes (paper Table 2)",
        command="acstate bench mazes" + (" --quick" if quick else ""),
        columns=[
            ("states_explored", f"true states explored (of {rows[0]['num_states']})", "d"),
            *EXPLORE_COLUMNS,
        ],
        rows=rows,
        paper=MAZES_PAPER,
        notes=[
            _maze_notes(scale, f"{MAZE_CODES} codes", seed),
            "Every method shares the tile-token encoder, Gaussian bottleneck and VQ, the "
            "data pipeline (pairs from the goal-seeking trajectories' random actions) and "
            "the planner; only the objective differs. The paper has no 1-step inverse row.",
        ],
    )


def codes_table(quick: bool, out: Path, progress: bool = True, seed: int = 0) -> TableResult:
    """The codes ablation: AC-State's planned exploration with 50 to 80 codes."""
    scale = MAZE_QUICK if quick else MAZE_FULL
    rows = [
        {"method": str(n_codes), **explore_maze(scale.config(n_codes, seed=seed), progress)}
        for n_codes in CODES
    ]
    return TableResult(
        name="codes",
        title="Reset maze: number of codes available to AC-State (paper Table 3)",
        command="acstate bench codes" + (" --quick" if quick else ""),
        columns=[
            ("explored_pct", "% states explored", ".1f"),
            *EXPLORE_COLUMNS,
        ],
        rows=rows,
        paper=CODES_PAPER,
        row_heading="codes",
        notes=[
            _maze_notes(scale, "AC-State with each code count", seed),
        ],
    )


def progress_rows(records: list[dict[str, int]], counts: list[int]) -> list[dict[str, Any]]:
    """A row per progress record and per sample count in ``counts`` within the run (the
    last record at or before it, the encoder in use then), in order of samples.

    Example:
        >>> records = [{"samples": 2000, "states_explored": 20, "codes_used": 18},
        ...            {"samples": 5000, "states_explored": 40, "codes_used": 35}]
        >>> [(r["method"], r["states_explored"], r["fitted_at"])
        ...  for r in progress_rows(records, [1000, 4000, 6000])]
        [('2000', 20, 2000), ('4000', 20, 2000), ('5000', 40, 5000)]
    """
    first, last = records[0]["samples"], records[-1]["samples"]
    wanted = {r["samples"] for r in records} | {n for n in counts if first <= n <= last}
    rows = []
    for n in sorted(wanted):
        record = [r for r in records if r["samples"] <= n][-1]
        rows.append({"method": str(n), **record, "samples": n, "fitted_at": record["samples"]})
    return rows


def samples_table(quick: bool, out: Path, progress: bool = True, seed: int = 0) -> TableResult:
    """Exploration progress: states explored and codes used as the samples grow."""
    scale = MAZE_QUICK if quick else MAZE_FULL
    run = explore_maze(scale.config(MAZE_CODES, seed=seed), progress)
    rows = progress_rows(run["progress"], [int(n) for n in SAMPLES_PAPER])
    return TableResult(
        name="samples",
        title="Reset maze: AC-State's exploration progress (paper Table 4)",
        command="acstate bench samples" + (" --quick" if quick else ""),
        columns=[
            ("states_explored", "true states explored", "d"),
            ("codes_used", "codes used", "d"),
            ("fitted_at", "encoder fitted at (samples)", "d"),
        ],
        rows=rows,
        paper=SAMPLES_PAPER,
        row_heading="samples",
        better={"fitted_at": "neither"},
        notes=[
            _maze_notes(scale, f"AC-State with {MAZE_CODES} codes", seed),
            "Each row is the progress record of the last refit at or before its sample "
            f"count (refits come every {scale.refit_every} samples while they find new "
            "codes, then less often): true states visited by then and codes the fitted "
            "encoder gives the "
            f"data so far. Held-out after the budget: {run['states_explored']}/"
            f"{run['num_states']} states explored, DDE {run['dde_pct']:.2f}%, accuracy "
            f"{run['accuracy_pct']:.2f}%; {run['minutes']:.1f} minutes.",
        ],
    )
