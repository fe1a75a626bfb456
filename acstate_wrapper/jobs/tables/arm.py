"""The robot-arm table (paper, Table 5) on ``ExoEnvs/DistractorArmSmall-v0``."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acstate_wrapper.data import collect_random
from acstate_wrapper.jobs.discover import HELD_OUT_SEED_OFFSET, collect_runs, make_env
from acstate_wrapper.jobs.plots import plot_cooccurrences, plot_image_grid
from acstate_wrapper.jobs.tables.result import Scale, TableResult, train_and_score
from acstate_wrapper.metrics import (
    code_mean_observations,
    cooccurrence,
    reconstruction_error,
)
from acstate_wrapper.training.objectives import get_objective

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
class ArmScale(Scale):
    """The arm table's scale (full: the paper's 14,000 samples), with the held-out
    steps drawn through both cameras for the reconstruction figure."""

    figure_steps: int = 12


ARM_FULL = ArmScale(samples=14_000, eval_samples=3_000)
"""The paper's 14,000 samples, trained with the default configuration."""
ARM_QUICK = ArmScale(samples=300, eval_samples=200, steps=20, batch_size=32, figure_steps=4)


def arm_table(quick: bool, out: Path, progress: bool = True, seed: int = ARM_SEED) -> TableResult:
    """Robot-arm table: AC-State and every baseline on the same data, encoder, bottleneck."""
    scale = ARM_QUICK if quick else ARM_FULL
    env, train_traj, held_out = collect_runs(
        ARM_ENV_ID, {}, scale.samples, scale.eval_samples, seed, progress
    )
    assert train_traj.endo_states is not None and held_out.endo_states is not None
    # the held-out run again through both cameras: its front half is the same frames
    both = collect_random(
        make_env(ARM_ENV_ID, {"camera": "both"}),
        scale.figure_steps,
        seed=seed + HELD_OUT_SEED_OFFSET,
        progress=False,
    )
    side = both.observations.shape[1]
    fronts, tops = both.observations[-2:, :, :side], both.observations[-2:, :, side:]
    rows, panels, pictures = [], {}, {}
    for name in ARM_METHODS:
        spec = get_objective(name)
        start = time.perf_counter()
        result, metrics, train_codes, test_codes = train_and_score(
            name, scale, env, train_traj, held_out, progress, seed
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
            ("accuracy", "endo-state accuracy %", ".2f"),
            ("dde", "DDE %", ".2f"),
            ("codes_used", "codes used", "d"),
        ],
        rows=rows,
        paper=ARM_PAPER,
        notes=[
            f"`{ARM_ENV_ID}` (64x64 front camera, every distractor on), {scale.samples} "
            f"random-policy samples, seed {seed}, the default training configuration "
            f"{scale.budget()}; metrics on a fresh held-out trajectory of "
            f"{scale.eval_samples} steps.",
            "Every method shares the CNN encoder, Gaussian bottleneck and VQ codebook; only "
            "the objective differs. Reconstruction error: RMSE (pixel units, 0-255) of the "
            "best decoder from the frozen code (each code's mean training image); higher "
            "means more exogenous detail discarded. The paper's column uses its own units: "
            "compare the order, not the values. Accuracy maps each code to its most "
            "frequent state on the training run (the paper trains a probe network).",
        ],
        figures=figures,
    )
