"""The house-navigation table (the paper's Matterport experiment) on a small house."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from acstate_wrapper.data import Trajectory
from acstate_wrapper.jobs.discover import collect_runs
from acstate_wrapper.jobs.tables.result import Scale, TableResult, train_and_score
from acstate_wrapper.metrics import (
    exo_ignoring_accuracy,
    exo_probe_accuracy,
)
from acstate_wrapper.training.objectives import get_objective

# ---------------------------------------------------------------- house navigation
HOUSE_ENV_ID = "ExoEnvs/HouseNav-v0"
HOUSE_KWARGS = {"num_rooms": 2, "house_seed": 0, "view_size": 8}
"""A small house: two rooms and a corridor, 9 viewpoints, 12 views of 8x8 pixels."""
HOUSE_SEED = 0
HOUSE_METHODS = ("autoencoder", "forward", "simclr", "acstate")
"""The paper's Matterport baselines (auto-encoder, generative, SimCLR) and AC-State."""
HOUSE_PAPER_KEYS = ["accuracy", "exo_ignoring", "parsimony"]
"""The paper shows these three for Matterport only as a bar chart (no numbers in the text)."""
HOUSE_FULL = Scale(samples=2_000, eval_samples=3_000)
"""The small house with the default training configuration: the elevation splits that
k-means makes are merged by the held-out merge test, with no KL weight to tune."""
HOUSE_QUICK = Scale(samples=300, eval_samples=200, steps=20, batch_size=32)


def exo_noise_figures(
    train_traj: Trajectory, held_out: Trajectory, train_codes: np.ndarray, test_codes: np.ndarray
) -> dict[str, float]:
    """How little the codes tell the exogenous state (the camera elevation), in %.

    ``exo_probe``: held-out accuracy of the best probe from a code to the elevation
    (each code's most frequent elevation on the training run); ``exo_ignoring``: the
    paper's exogenous-noise-ignoring accuracy of that probe, against the chance level
    of the elevations seen in training.
    """
    if train_traj.exo_states is None or held_out.exo_states is None:
        raise ValueError("exo-noise figures need info['exo_state'] on both trajectories")
    probe = exo_probe_accuracy(train_codes, train_traj.exo_states, test_codes, held_out.exo_states)
    n_values = len(np.unique(train_traj.exo_states))
    return {
        "exo_ignoring": 100 * exo_ignoring_accuracy(probe, n_values),
        "exo_probe": 100 * probe,
    }


def house_table(
    quick: bool, out: Path, progress: bool = True, seed: int = HOUSE_SEED
) -> TableResult:
    """House navigation (the paper's Matterport experiment): viewpoint accuracy,
    exogenous-noise-ignoring accuracy, state parsimony and DDE of each method."""
    scale = HOUSE_QUICK if quick else HOUSE_FULL
    env, train_traj, held_out = collect_runs(
        HOUSE_ENV_ID, HOUSE_KWARGS, scale.samples, scale.eval_samples, seed, progress
    )
    assert train_traj.exo_states is not None
    n_elevations = len(np.unique(train_traj.exo_states))
    rows = []
    for name in HOUSE_METHODS:
        start = time.perf_counter()
        _, metrics, train_codes, test_codes = train_and_score(
            name, scale, env, train_traj, held_out, progress, seed
        )
        rows.append(
            {
                "method": get_objective(name).label,
                "objective": name,
                "accuracy": 100 * metrics.accuracy,
                **exo_noise_figures(train_traj, held_out, train_codes, test_codes),
                "parsimony": metrics.parsimony,
                "dde": metrics.dynamics_error,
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
            f"redrawn every step), {scale.samples} random-policy samples, seed {seed}, "
            f"the default training configuration {scale.budget()}; metrics on a fresh "
            f"held-out trajectory of {scale.eval_samples} steps.",
            "Every method shares the MLP encoder, Gaussian bottleneck and VQ codebook; only "
            "the objective differs (AC-State's codes are merged where its inverse model "
            "cannot tell them apart on held-out data). Viewpoint accuracy maps "
            "each code to its most frequent viewpoint on the training run; the elevation "
            "probe maps each code to its most frequent elevation there, and "
            "exo-noise-ignoring accuracy is the paper's 1 - (E - 33.33) / (100 - 33.33) of "
            "its held-out accuracy E (100: the codes tell the elevation no better than "
            "chance; slightly above 100 when the probe is below chance).",
            "The paper reports its Matterport results (20,000 samples of a real house, ViT "
            "encoders) only as a bar chart: AC-State highest on viewpoint accuracy, "
            "exo-noise-ignoring accuracy and state parsimony, the baselines capturing the "
            'viewpoint and the elevation both. No numbers are given, hence "-". The '
            "paper's 20,000 samples, on the default 34-viewpoint house, are a case of "
            "`acstate bench generality`.",
        ],
    )
