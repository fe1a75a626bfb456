"""The paper's tables, measured beside the paper's numbers: ``acstate bench TABLE``.

Each table is a :class:`Table` in :data:`TABLES`: a function that runs the experiment at
the paper's scale (or a ``quick`` one for tests, in seconds) and returns a
:class:`TableResult`, which writes ``bench_<name>.md`` and ``bench_<name>.json`` (plus
any figures) into a results folder. Adding a table is adding one entry.

* ``arm``: the robot-arm table (paper, Table 5) on ``ExoEnvs/DistractorArmSmall-v0``:
  image reconstruction error, ground-state accuracy and dynamics difference error of
  AC-State and each baseline, all with the same encoder and bottleneck; with the
  co-occurrence maps and latent reconstructions of every method side by side.
* ``housenav``: the house-navigation experiment (paper: Matterport) on a small
  ``ExoEnvs/HouseNav-v0`` house: viewpoint accuracy, exogenous-noise-ignoring accuracy
  (of an elevation probe on the codes), state parsimony and DDE of AC-State and the
  paper's baselines.

Example:
    >>> sorted(TABLES)
    ['arm', 'housenav']
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from acstate_wrapper.bottleneck import BottleneckConfig
from acstate_wrapper.data import Trajectory, collect_random
from acstate_wrapper.discovery import HELD_OUT_SEED_OFFSET, collect_runs, make_env, score
from acstate_wrapper.encoders import EncoderConfig
from acstate_wrapper.metrics import (
    DiscoveryMetrics,
    code_mean_observations,
    cooccurrence,
    exo_ignoring_accuracy,
    exo_probe_accuracy,
    reconstruction_error,
)
from acstate_wrapper.objectives import get_objective
from acstate_wrapper.plots import plot_cooccurrences, plot_image_grid
from acstate_wrapper.training import TrainConfig, TrainResult, train

DEFAULT_OUT = Path("benchmarks/results")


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

    def markdown(self) -> str:
        in_paper = (
            {key for numbers in self.paper.values() for key in numbers}
            if self.paper_keys is None
            else set(self.paper_keys)
        )
        header = ["method"]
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
                cells.append(format(row[key], fmt))
                if key in in_paper:
                    cells.append(format(paper[key], fmt) if key in paper else "-")
            lines.append("| " + " | ".join(cells) + " |")
        lines += ["", *self.notes, "", *[f"![{name}]({name})" for name in self.figures], ""]
        return "\n".join(lines)

    def write(self, out: Path) -> tuple[Path, Path]:
        """``bench_<name>.md`` and ``bench_<name>.json`` under ``out``."""
        out.mkdir(parents=True, exist_ok=True)
        md, js = out / f"bench_{self.name}.md", out / f"bench_{self.name}.json"
        md.write_text(self.markdown())
        js.write_text(json.dumps(asdict(self), indent=2))
        return md, js


@dataclass(frozen=True)
class Table:
    """A registered table: ``run(quick, out, progress) -> TableResult``."""

    summary: str
    run: Callable[[bool, Path, bool], TableResult]


def train_and_score(
    objective: str,
    base: TrainConfig,
    scale: Scale,
    env: gym.Env,
    train_traj: Trajectory,
    held_out: Trajectory,
    progress: bool,
) -> tuple[TrainResult, DiscoveryMetrics, np.ndarray, np.ndarray]:
    """Train ``objective`` with ``base`` at ``scale``'s budget; score it on ``held_out``.

    Returns the training result, the held-out metrics and the codes of both runs.
    """
    config = replace(base, objective=objective, steps=scale.steps, batch_size=scale.batch_size)
    result = train(train_traj, config, env.observation_space, progress=progress)
    metrics, _, train_codes, test_codes = score(result.model, train_traj, held_out, env)
    return result, metrics, train_codes, test_codes


# ---------------------------------------------------------------- robot arm (Table 5)
ARM_ENV_ID = "ExoEnvs/DistractorArmSmall-v0"
ARM_SEED = 0
ARM_METHODS = ("contrastive", "simclr", "autoencoder", "forward", "one_step_inverse", "acstate")
ARM_PAPER = {
    "Contrastive": {"reconstruction": 45.20, "accuracy": 33.05, "dde": 66.1},
    "Autoencoder": {"reconstruction": 50.56, "accuracy": 20.82, "dde": 82.2},
    "Forward Generative": {"reconstruction": 65.48, "accuracy": 21.30, "dde": 76.4},
    "1-Step Inverse": {"reconstruction": 88.70, "accuracy": 86.75, "dde": 16.6},
    "AC-State": {"reconstruction": 88.04, "accuracy": 99.83, "dde": 0.52},
}
"""The paper's robot-arm table (Table 5; reconstruction error in the paper's own units)."""


@dataclass(frozen=True)
class Scale:
    """Samples and training budget of a table: training and held-out steps, gradient
    steps at most and pairs per step."""

    samples: int
    eval_samples: int
    steps: int
    batch_size: int = 128


@dataclass(frozen=True)
class ArmScale(Scale):
    """The arm table's scale (full: the paper's 14,000 samples), with the held-out
    steps drawn through both cameras for the reconstruction figure."""

    figure_steps: int = 12


ARM_FULL = ArmScale(samples=14_000, eval_samples=3_000, steps=1200)
ARM_QUICK = ArmScale(samples=300, eval_samples=200, steps=20, batch_size=32, figure_steps=4)
ARM_TRAIN = TrainConfig(
    max_k=5,
    encoder=EncoderConfig(cnn_input=32),
    bottleneck=BottleneckConfig(n_codes=32),
)
"""Shared by every method: the arm's diameter is 4; 32x32 CNN input keeps it CPU-fast."""


def arm_table(quick: bool, out: Path, progress: bool = True) -> TableResult:
    """Robot-arm table: AC-State and every baseline on the same data, encoder, bottleneck."""
    scale = ARM_QUICK if quick else ARM_FULL
    env, train_traj, held_out = collect_runs(
        ARM_ENV_ID, {}, scale.samples, scale.eval_samples, ARM_SEED, progress
    )
    assert train_traj.endo_states is not None and held_out.endo_states is not None
    # the held-out run again through both cameras: its front half is the same frames
    both = collect_random(
        make_env(ARM_ENV_ID, {"camera": "both"}),
        scale.figure_steps,
        seed=ARM_SEED + HELD_OUT_SEED_OFFSET,
        progress=False,
    )
    side = both.observations.shape[1]
    fronts, tops = both.observations[-2:, :, :side], both.observations[-2:, :, side:]
    rows, panels, pictures = [], {}, {}
    for name in ARM_METHODS:
        spec = get_objective(name)
        start = time.perf_counter()
        result, metrics, train_codes, test_codes = train_and_score(
            name, ARM_TRAIN, scale, env, train_traj, held_out, progress
        )
        means = code_mean_observations(train_codes, train_traj.observations, result.model.n_codes)
        recon = means[result.model.encode(fronts)].round().astype(np.uint8)
        pictures[spec.label] = [fronts[0], tops[0], recon[0], fronts[1], tops[1], recon[1]]
        panels[spec.label] = cooccurrence(
            held_out.endo_states, test_codes, env.unwrapped.num_endo_states, result.model.n_codes
        )
        rows.append(
            {
                "method": spec.label,
                "objective": name,
                "reconstruction": reconstruction_error(means, test_codes, held_out.observations),
                "accuracy": 100 * metrics.accuracy,
                "dde": metrics.dynamics_error,
                "codes_used": metrics.codes_used,
                "parsimony": metrics.parsimony,
                "minutes": (time.perf_counter() - start) / 60,
            }
        )
        if progress:
            print(f"arm {name}: {rows[-1]}", flush=True)
    figures = ["bench_arm_cooccurrence.png", "bench_arm_reconstructions.png"]
    plot_cooccurrences(panels, out / figures[0], "robot arm: held-out co-occurrence")
    plot_image_grid(
        pictures,
        ["input", "top view", "reconstruction"] * 2,
        out / figures[1],
        "robot arm: two consecutive held-out frames and their reconstruction from the code",
    )
    return TableResult(
        name="arm",
        title="Robot arm among distractors (paper Table 5)",
        command="acstate bench arm" + (" --quick" if quick else ""),
        columns=[
            ("reconstruction", "image reconstruction error", ".2f"),
            ("accuracy", "ground-state accuracy %", ".2f"),
            ("dde", "DDE %", ".2f"),
            ("codes_used", "codes used", "d"),
        ],
        rows=rows,
        paper=ARM_PAPER,
        notes=[
            f"`{ARM_ENV_ID}` (64x64 front camera, every distractor on), {scale.samples} "
            f"random-policy samples, seed {ARM_SEED}, at most {scale.steps} gradient steps per "
            f"method; metrics on a fresh held-out trajectory of {scale.eval_samples} steps.",
            "Every method shares the CNN encoder, Gaussian bottleneck and 32-code VQ; only "
            "the objective differs. Reconstruction error: RMSE (pixel units, 0-255) of the "
            "best decoder from the frozen code (each code's mean training image); higher "
            "means more exogenous detail discarded. The paper's column uses its own units: "
            "compare the order, not the values. Accuracy maps each code to its most "
            "frequent state on the training run (the paper trains a probe network).",
        ],
        figures=figures,
    )


# ---------------------------------------------------------------- house navigation
HOUSE_ENV_ID = "ExoEnvs/HouseNav-v0"
HOUSE_KWARGS = {"num_rooms": 2, "house_seed": 0, "view_size": 8}
"""A small house: two rooms and a corridor, 9 viewpoints, 12 views of 8x8 pixels."""
HOUSE_SEED = 0
HOUSE_METHODS = ("autoencoder", "forward", "simclr", "acstate")
"""The paper's Matterport baselines (auto-encoder, generative, SimCLR) and AC-State."""
HOUSE_PAPER_KEYS = ["accuracy", "exo_ignoring", "parsimony"]
"""The paper shows these three for Matterport only as a bar chart (no numbers in the text)."""
HOUSE_FULL = Scale(samples=2_000, eval_samples=3_000, steps=1500, batch_size=64)
"""Not the paper's 20,000 samples: with ten times the data the same settings merge
neighbouring viewpoints (AC-State 53% viewpoint accuracy on 5 codes at 20,000)."""
HOUSE_QUICK = Scale(samples=300, eval_samples=200, steps=20, batch_size=32)
HOUSE_TRAIN = TrainConfig(
    max_k=6,
    kl_weight=1e-2,
    finetune_lr=1.0,
    encoder=EncoderConfig(hidden=128),
    bottleneck=BottleneckConfig(n_codes=32),
)
"""AC-State's settings. The elevation changes more pixels than a move does, so the
warm-up's k-means splits each viewpoint by elevation; the encoder keeps learning once
quantising (``finetune_lr=1``) so the KL can pull those codes together until they merge."""
HOUSE_BASELINE_TRAIN = replace(HOUSE_TRAIN, kl_weight=TrainConfig.kl_weight)
"""The baselines': the same but for the default KL weight (at AC-State's, the autoencoder
and the forward model collapse to a single code)."""


def house_table(quick: bool, out: Path, progress: bool = True) -> TableResult:
    """House navigation (the paper's Matterport experiment): viewpoint accuracy,
    exogenous-noise-ignoring accuracy, state parsimony and DDE of each method."""
    scale = HOUSE_QUICK if quick else HOUSE_FULL
    env, train_traj, held_out = collect_runs(
        HOUSE_ENV_ID, HOUSE_KWARGS, scale.samples, scale.eval_samples, HOUSE_SEED, progress
    )
    assert train_traj.exo_states is not None and held_out.exo_states is not None
    n_elevations = len(np.unique(train_traj.exo_states))
    rows = []
    for name in HOUSE_METHODS:
        start = time.perf_counter()
        _, metrics, train_codes, test_codes = train_and_score(
            name,
            HOUSE_TRAIN if name == "acstate" else HOUSE_BASELINE_TRAIN,
            scale,
            env,
            train_traj,
            held_out,
            progress,
        )
        probe = exo_probe_accuracy(
            train_codes, train_traj.exo_states, test_codes, held_out.exo_states
        )
        rows.append(
            {
                "method": get_objective(name).label,
                "objective": name,
                "accuracy": 100 * metrics.accuracy,
                "exo_ignoring": 100 * exo_ignoring_accuracy(probe, n_elevations),
                "parsimony": metrics.parsimony,
                "dde": metrics.dynamics_error,
                "exo_probe": 100 * probe,
                "codes_used": metrics.codes_used,
                "minutes": (time.perf_counter() - start) / 60,
            }
        )
        if progress:
            print(f"housenav {name}: {rows[-1]}", flush=True)
    return TableResult(
        name="housenav",
        title="House navigation with exogenous camera elevation (paper: Matterport)",
        command="acstate bench housenav" + (" --quick" if quick else ""),
        columns=[
            ("accuracy", "viewpoint accuracy %", ".2f"),
            ("exo_ignoring", "exo-noise-ignoring accuracy %", ".2f"),
            ("parsimony", "state parsimony", ".3f"),
            ("dde", "DDE %", ".2f"),
            ("exo_probe", "elevation probe accuracy %", ".2f"),
            ("codes_used", "codes used", "d"),
        ],
        rows=rows,
        paper={},
        paper_keys=HOUSE_PAPER_KEYS,
        notes=[
            f"`{HOUSE_ENV_ID}` with `{json.dumps(HOUSE_KWARGS)}` "
            f"({env.unwrapped.num_endo_states} viewpoints, {n_elevations} camera elevations "
            f"redrawn every step), {scale.samples} random-policy samples, seed {HOUSE_SEED}, "
            f"at most {scale.steps} gradient steps per method; metrics on a fresh held-out "
            f"trajectory of {scale.eval_samples} steps.",
            "Every method shares the MLP encoder, Gaussian bottleneck and 32-code VQ; only "
            f"the objective and the KL weight differ (AC-State {HOUSE_TRAIN.kl_weight:g}, "
            f"the baselines {HOUSE_BASELINE_TRAIN.kl_weight:g}: at AC-State's the "
            "autoencoder and forward model collapse to one code). Viewpoint accuracy maps "
            "each code to its most frequent viewpoint on the training run; the elevation "
            "probe maps each code to its most frequent elevation there, and "
            "exo-noise-ignoring accuracy is the paper's 1 - (E - 33.33) / (100 - 33.33) of "
            "its held-out accuracy E (100: the codes tell the elevation no better than "
            "chance; slightly above 100 when the probe is below chance).",
            "The paper reports its Matterport results (20,000 samples of a real house, ViT "
            "encoders) only as a bar chart: AC-State highest on viewpoint accuracy, "
            "exo-noise-ignoring accuracy and state parsimony, the baselines capturing the "
            'viewpoint and the elevation both. No numbers are given, hence "-". At the '
            "paper's 20,000 samples these settings merge neighbouring viewpoints here "
            "(AC-State 53% viewpoint accuracy on 5 codes), so the table uses 2,000.",
        ],
    )


TABLES: dict[str, Table] = {
    "arm": Table("robot arm: reconstruction error, accuracy, DDE per method", arm_table),
    "housenav": Table(
        "house navigation: viewpoint and exo-noise-ignoring accuracy, parsimony, DDE",
        house_table,
    ),
}
"""Registered tables by name; ``acstate bench all`` runs every one."""


def get_table(name: str) -> Table:
    """The registered table ``name``; unknown names list the valid ones."""
    if name not in TABLES:
        raise ValueError(f"unknown table {name!r}; choose one of {[*sorted(TABLES), 'all']}")
    return TABLES[name]


def run_tables(
    name: str, quick: bool = False, out: str | Path = DEFAULT_OUT, progress: bool = True
) -> list[TableResult]:
    """Run table ``name`` (or ``"all"``), write its files under ``out``, return results."""
    if name != "all":
        get_table(name)
    names = sorted(TABLES) if name == "all" else [name]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for table_name in names:
        result = TABLES[table_name].run(quick, out, progress)
        result.write(out)
        results.append(result)
    return results
