"""A measured table and its Markdown/JSON files, over one seed or several; the budget of
a table; training and scoring one objective for a table."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from acstate_wrapper.data import Trajectory
from acstate_wrapper.jobs.discover import score
from acstate_wrapper.jobs.seeds import DIRECTIONS, Better, aggregate_rows, spread_cell
from acstate_wrapper.metrics import DiscoveryMetrics
from acstate_wrapper.run_folder import write_text_atomic
from acstate_wrapper.training.trainer import TrainConfig, TrainResult, train


@dataclass
class TableResult:
    """A measured table: one row per method, measured columns beside the paper's.

    Attributes:
        name: the table's key in :data:`TABLES`.
        title: a heading for the Markdown file.
        command: the command that reproduces it.
        columns: ``(key, heading, format)`` of each measured column; the paper's value of
            column ``key`` is ``paper[method][key]`` and shows beside it.
        rows: ``{"method": label, key: value, ...}`` per method.
        paper: the paper's numbers by method label (missing ones print as "-").
        notes: lines printed under the table.
        figures: file names (in the results folder) shown under the notes.
        paper_keys: the columns shown beside a paper column; None means those the paper
            has a number for in some row (a paper that reports a column only as a figure
            lists it here, and every cell of its paper column prints "-").
        row_heading: the heading of the first column (what a row is).
        better: the direction of columns whose worst seed is not their lowest value,
            beyond :data:`~acstate_wrapper.jobs.seeds.DIRECTIONS` (DDE, minutes, codes).
        seeds: how many seeds the rows summarise (see :func:`over_seeds`).
    """

    name: str
    title: str
    command: str
    columns: list[tuple[str, str, str]]
    rows: list[dict[str, Any]]
    paper: dict[str, dict[str, float]]
    notes: list[str] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    paper_keys: list[str] | None = None
    row_heading: str = "method"
    better: dict[str, Better] = field(default_factory=dict)
    seeds: int = 1

    def markdown(self) -> str:
        in_paper = (
            {key for numbers in self.paper.values() for key in numbers}
            if self.paper_keys is None
            else set(self.paper_keys)
        )
        header = [self.row_heading]
        for key, heading, _ in self.columns:
            header += (
                [f"{heading} (measured)", f"{heading} (paper)"] if key in in_paper else [heading]
            )
        lines = [
            f"# {self.title}",
            "",
            f"Produced by `{self.command}`.",
            "",
            "| " + " | ".join(header) + " |",
            "| " + " | ".join("---" for _ in header) + " |",
        ]
        for row in self.rows:
            paper = self.paper.get(row["method"], {})
            cells = [row["method"]]
            for key, _, fmt in self.columns:
                cells.append(spread_cell(row.get(key), row.get("spread", {}).get(key), fmt))
                if key in in_paper:
                    cells.append(format(paper[key], fmt) if key in paper else "-")
            lines.append("| " + " | ".join(cells) + " |")
        for note in self.notes:  # one paragraph each
            lines += ["", note]
        lines += ["", *[f"![{name}]({name})" for name in self.figures], ""]
        return "\n".join(lines)

    def write(self, out: Path) -> tuple[Path, Path]:
        """``bench_<name>.md`` and ``bench_<name>.json`` under ``out``."""
        out.mkdir(parents=True, exist_ok=True)
        md, js = out / f"bench_{self.name}.md", out / f"bench_{self.name}.json"
        write_text_atomic(md, self.markdown())  # tables of other runs may read these
        write_text_atomic(js, json.dumps(asdict(self), indent=2))
        return md, js


def over_seeds(results: Sequence[TableResult], figure_folder: str = "") -> TableResult:
    """One table from the same table measured with each seed: every measured cell the
    mean ± standard deviation (worst seed) of its rows found in every seed; notes and
    figures those of the first seed (figures under ``figure_folder``)."""
    first = results[0]
    if len(results) == 1:
        return first
    rows = aggregate_rows([result.rows for result in results], first.better)
    better = {**DIRECTIONS, **first.better}
    highest = [heading for key, heading, _ in first.columns if better.get(key) == "lower"]
    note = (
        f"Each measured cell: mean ± sample standard deviation over seeds 0-{len(results) - 1}, "
        "the worst seed in brackets (the lowest value"
        + (f"; the highest of {', '.join(highest)}" if highest else "")
        + f"). Rows found in every seed: {len(rows)} of {len(first.rows)}. The notes below "
        "describe seed 0."
    )
    return replace(
        first,
        command=f"{first.command} --seeds {len(results)}",
        rows=rows,
        notes=[note, *first.notes],
        figures=[f"{figure_folder}{name}" for name in first.figures],
        seeds=len(results),
    )


@dataclass(frozen=True)
class Table:
    """A registered table: ``run(quick, out, progress, seed) -> TableResult``."""

    summary: str
    run: Callable[[bool, Path, bool, int], TableResult]


def train_and_score(
    objective: str,
    scale: Scale,
    env: gym.Env,
    train_traj: Trajectory,
    held_out: Trajectory,
    progress: bool,
    seed: int = 0,
    base: TrainConfig | None = None,
) -> tuple[TrainResult, DiscoveryMetrics, np.ndarray, np.ndarray]:
    """Train ``objective`` with the default configuration (or ``base``, for the tables
    whose subject is a training setting, such as the horizon) at ``scale``'s budget and
    training ``seed``; score it on ``held_out``.

    Returns the training result, the held-out metrics and the codes of both runs.
    """
    base = base or TrainConfig()
    config = replace(
        base,
        objective=objective,
        steps=scale.steps or base.steps,
        batch_size=scale.batch_size or base.batch_size,
        seed=seed,
    )
    result = train(train_traj, config, env.observation_space, progress=progress)
    metrics, _, train_codes, test_codes = score(result.model, train_traj, held_out, env)
    return result, metrics, train_codes, test_codes


@dataclass(frozen=True)
class Scale:
    """Samples and training budget of a table: training and held-out steps, gradient
    steps at most and pairs per step (None: the training defaults; quick scales cut
    them)."""

    samples: int
    eval_samples: int
    steps: int | None = None
    batch_size: int | None = None

    def budget(self) -> str:
        """The training budget in words, for a table's notes."""
        steps = self.steps or TrainConfig.steps
        batch = self.batch_size or TrainConfig.batch_size
        return f"(at most {steps} gradient steps of {batch} pairs per method)"
