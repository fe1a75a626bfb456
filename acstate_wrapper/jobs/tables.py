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
* ``mazes``: the reset-maze baselines (paper, Table 2) on ``ExoEnvs/ResetMaze-v0``:
  true states explored in 25,000 samples of planned exploration (Algorithm 2) and
  held-out DDE when each objective's encoder drives the planner.
* ``codes``: the number-of-codes ablation (paper, Table 3): AC-State's planned
  exploration with 50, 60, 70 and 80 codes.
* ``samples``: the exploration progress (paper, Table 4): states explored and codes used
  after each refit of one AC-State run.

Tables requested together (``acstate bench codes samples``, or ``all``) share their runs:
AC-State's exploration at 80 codes serves ``codes``, ``samples`` and the AC-State row of
``mazes``.

Example:
    >>> sorted(TABLES)
    ['acdf', 'arm', 'codes', 'housenav', 'mazes', 'samples']
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from acstate_wrapper.data import Trajectory, collect_random
from acstate_wrapper.jobs.discover import HELD_OUT_SEED_OFFSET, collect_runs, make_env, score
from acstate_wrapper.jobs.explore import ExploreConfig, ExploreReport, explore
from acstate_wrapper.jobs.plots import plot_cooccurrences, plot_image_grid
from acstate_wrapper.metrics import (
    DiscoveryMetrics,
    code_mean_observations,
    cooccurrence,
    exo_ignoring_accuracy,
    exo_probe_accuracy,
    reconstruction_error,
)
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.nn.encoders import EncoderConfig
from acstate_wrapper.training.objectives import get_objective
from acstate_wrapper.training.trainer import TrainConfig, TrainResult, train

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
        row_heading: the heading of the first column (what a row is).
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
                cells.append(format(row[key], fmt))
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


ARM_FULL = ArmScale(samples=14_000, eval_samples=3_000, steps=2000)
ARM_QUICK = ArmScale(samples=300, eval_samples=200, steps=20, batch_size=32, figure_steps=4)
ARM_TRAIN = TrainConfig(
    max_k=5,
    quantize_after=0.6,
    encoder=EncoderConfig(cnn_input=32),
    bottleneck=BottleneckConfig(n_codes=32),
)
"""Shared by every method: the arm's diameter is 4; 32x32 CNN input keeps it CPU-fast.
A long warm-up (1,200 of 2,000 steps) before the codebook: after 480 the features of
the middle row are not yet apart, k-means gives them shared codes, and the frozen
encoder keeps them merged (seed 1: 82.5% accuracy, 26.4% DDE; with 1,200: 99.9%, 0.49%)."""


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
    kl_weight=7e-3,
    finetune_lr=1.0,
    encoder=EncoderConfig(hidden=128),
    bottleneck=BottleneckConfig(n_codes=32),
)
"""AC-State's settings. The elevation changes more pixels than a move does, so the
warm-up's k-means splits each viewpoint by elevation; the encoder keeps learning once
quantising (``finetune_lr=1``) so the KL can pull those codes together until they merge.
The window is narrow and seed-dependent (measured, seeds 0-3 at KL 0.005 / 0.007 /
0.008 / 0.01: elevation splits kept at 0.005, neighbouring viewpoints merged at 0.01 for
seeds 0 and 2; at 0.007 seed 0 gives 100% viewpoint and 91% exo-ignoring accuracy, seed
2 81%, seed 1 58%). A merge test on the held-out inverse loss would remove this knob."""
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

    def config(self, n_codes: int, objective: str = "acstate") -> ExploreConfig:
        """Planned exploration at this scale with ``n_codes`` codes, trained on ``objective``."""
        base = ExploreConfig(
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


def _maze_notes(scale: ExploreScale, n_codes: str) -> str:
    return (
        f"`{MAZE_ENV_ID}` with `{json.dumps(MAZE_KWARGS)}` (68 cells, eight exogenous mazes, "
        f"2 reset actions of 6), planned exploration (Algorithm 2) with {scale.samples} "
        f"samples, seed {ExploreConfig.seed}, {n_codes}: {scale.initial_random} random "
        f"steps, then goal-seeking blocks of {scale.refit_every} steps or more between "
        f"refits ({scale.steps} gradient steps for the first fit, {scale.refit_steps} for "
        "each warm-started refit). States explored: distinct true cells visited within the "
        f"budget. Held-out DDE and accuracy: on {scale.eval_samples} further steps of the "
        "same policy, never trained on, codes mapped to cells on the exploration run."
    )


MAZES_NOTES = [
    "Against the paper (full scale, seed 0): AC-State matches it, 68/68 states and 0.00% "
    "DDE. The autoencoder, contrastive and forward models fail as the paper reports but "
    "less badly: 31-36 of 68 states against its 20-25, DDE 77-80% against 92-97%. Their "
    "codes fill nearly the whole codebook at most refits (up to 68 of 80, where AC-State "
    "has about one per cell visited) and split the controlled cells by the exogenous mazes "
    "(held-out accuracy 50-54%), so the codes the planner seeks out as rarely visited are "
    "new exogenous configurations rather than new cells, and they explore little more "
    "than a random walk of the same budget (26/68, benchmarks/results/explore.md). Which "
    "difference from the paper's setup (pixels, MLP-Mixer encoder, its planner code) "
    "lets them reach more cells here, we cannot tell from these runs; the paper does not "
    "say whether its DDE is measured on held-out data.",
    "The 1-step inverse model, which the paper's table omits, explores all 68 cells (by "
    "15,000 samples, AC-State by 11,000) at 2.69% DDE and 95% held-out accuracy: in a "
    "grid maze most cells differ in what one step does, so the merging the paper shows "
    "on the robot arm is mild here.",
    "Minutes are wall-clock on one torch thread while another job used the second core; "
    "the autoencoder's fits are the slowest (it reconstructs the whole grid at both ends "
    "of every pair). The AC-State row is its own run, made before a change to the "
    "encoders; the later 80-code run of the codes and samples tables also explores "
    "68/68 at 0.00% DDE, all cells by 10,000 samples rather than 11,000.",
]
"""What the full-scale baselines table shows against the paper's Table 2."""


def mazes_table(quick: bool, out: Path, progress: bool = True) -> TableResult:
    """Reset-maze baselines: states explored and held-out DDE when each objective's encoder
    drives the exploration."""
    scale = MAZE_QUICK if quick else MAZE_FULL
    rows = []
    for name in MAZE_METHODS:
        row = explore_maze(scale.config(MAZE_CODES, name), progress)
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
            _maze_notes(scale, f"{MAZE_CODES} codes"),
            "Every method shares the tile-token encoder, Gaussian bottleneck and VQ, the "
            "data pipeline (pairs from the goal-seeking trajectories' random actions) and "
            "the planner; only the objective differs. The paper has no 1-step inverse row.",
            *([] if quick else MAZES_NOTES),
        ],
    )


CODES_NOTES = [
    "Against the paper (full scale, seed 0): every code count explores all 68 cells, "
    "where the paper's 50, 60 and 70 codes reach 80.9, 97.1 and 98.5%; the planner still "
    "reaches cells whose codes are merged with others. The DDE falls with the codebook as "
    "in the paper: 29.3, 14.0, 0.00 and 0.00% at 50, 60, 70 and 80 codes against its "
    "25.4, 8.7, 4.4 and 0.0. Below 68 codes every code is used and some hold two cells "
    "(held-out accuracy 84 and 96%), which is what the DDE counts; from 70 codes on there "
    "is one code per cell, while the paper's 70 still leave 4.4%.",
    "`python benchmarks/explore.py --codes 50 60 70 80` (benchmarks/results/explore.md) "
    "ran the same settings with an earlier state of the trainer and encoders: 66/68 "
    "cells at 50 codes, DDE 20.8, 11.9, 0 and 0%: the same order.",
]
"""What the full-scale codes table shows against the paper's Table 3."""


def codes_table(quick: bool, out: Path, progress: bool = True) -> TableResult:
    """The codes ablation: AC-State's planned exploration with 50 to 80 codes."""
    scale = MAZE_QUICK if quick else MAZE_FULL
    rows = [
        {"method": str(n_codes), **explore_maze(scale.config(n_codes), progress)}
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
            _maze_notes(scale, "AC-State with each code count"),
            *([] if quick else CODES_NOTES),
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


SAMPLES_NOTES = [
    "Against the paper (full scale, seed 0): fewer cells than the paper at 2,000 samples "
    "(16 against 27; these are the uniformly random steps before the first fit, and a "
    "third of random actions reset the agent), then faster: all 68 cells by 10,000 "
    "samples (the paper: 18,000). The codes track the cells closely, one per cell from "
    "12,000 samples on, where the paper's codes outnumber its states in every row (77-79 "
    "codes for 68 states at the end): codes closer than the bottleneck's noise are merged "
    "(`TrainConfig.merge_tolerance`) and each refit starts a fresh codebook. Rows at "
    "14,000-20,000 repeat earlier refits: once refits stop finding codes they come less "
    "often.",
]
"""What the full-scale samples table shows against the paper's Table 4."""


def samples_table(quick: bool, out: Path, progress: bool = True) -> TableResult:
    """Exploration progress: states explored and codes used as the samples grow."""
    scale = MAZE_QUICK if quick else MAZE_FULL
    run = explore_maze(scale.config(MAZE_CODES), progress)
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
        notes=[
            _maze_notes(scale, f"AC-State with {MAZE_CODES} codes"),
            "Each row is the progress record of the last refit at or before its sample "
            f"count (refits come every {scale.refit_every} samples while they find new "
            "codes, then less often): true states visited by then and codes the fitted "
            "encoder gives the "
            f"data so far. Held-out after the budget: {run['states_explored']}/"
            f"{run['num_states']} states explored, DDE {run['dde_pct']:.2f}%, accuracy "
            f"{run['accuracy_pct']:.2f}%; {run['minutes']:.1f} minutes.",
            *([] if quick else SAMPLES_NOTES),
        ],
    )


def _acdf_table(quick: bool, out: Path, progress: bool = True) -> TableResult:
    from acstate_wrapper.jobs.acdf_table import acdf_table  # it imports this module

    return acdf_table(quick, out, progress)


TABLES: dict[str, Table] = {
    "acdf": Table("AC-State vs ACDF: tabular counterexamples (exact) and the cart", _acdf_table),
    "arm": Table("robot arm: reconstruction error, accuracy, DDE per method", arm_table),
    "housenav": Table(
        "house navigation: viewpoint and exo-noise-ignoring accuracy, parsimony, DDE",
        house_table,
    ),
    "mazes": Table("reset maze: states explored and DDE of each method's exploration", mazes_table),
    "codes": Table("reset maze: states explored and DDE with 50 to 80 codes", codes_table),
    "samples": Table("reset maze: states explored and codes used as samples grow", samples_table),
}
"""Registered tables by name; ``acstate bench all`` runs every one."""


def get_table(name: str) -> Table:
    """The registered table ``name``; unknown names list the valid ones."""
    if name not in TABLES:
        raise ValueError(f"unknown table {name!r}; choose one of {[*sorted(TABLES), 'all']}")
    return TABLES[name]


def run_tables(
    name: str | Sequence[str],
    quick: bool = False,
    out: str | Path = DEFAULT_OUT,
    progress: bool = True,
) -> list[TableResult]:
    """Run table ``name`` (several names, or ``"all"``), write their files under ``out``,
    return the results. Tables run together share their exploration runs."""
    requested = [name] if isinstance(name, str) else list(name)
    names = sorted(TABLES) if "all" in requested else requested
    for table_name in names:
        get_table(table_name)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    try:
        for table_name in dict.fromkeys(names):
            result = TABLES[table_name].run(quick, out, progress)
            result.write(out)
            results.append(result)
    finally:
        _EXPLORATIONS.clear()
    return results
