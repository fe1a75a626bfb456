"""The house-navigation table (the paper's Matterport experiment) on a small house."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from acstate_wrapper.jobs.discover import collect_runs
from acstate_wrapper.jobs.tables.result import Scale, TableResult, train_and_score
from acstate_wrapper.metrics import exo_noise_figures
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
"""2,000 samples, the training defaults: every method trains with the one default
configuration (the house's 20,000-sample default layout is a case of
``acstate bench generality``)."""
HOUSE_QUICK = Scale(samples=300, eval_samples=200, steps=20, batch_size=32)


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
            name,
            scale,
            env,
            train_traj,
            held_out,
            progress,
            seed,
        )
        rows.append(
            {
                "method": get_objective(name).label,
                "objective": name,
                "accuracy": 100 * metrics.accuracy,
                **exo_noise_figures(
                    train_codes, train_traj.exo_states, test_codes, held_out.exo_states
                ),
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
            f"redrawn every step), {scale.samples} random-policy samples, seed {seed} "
            f"{scale.budget()}; metrics on a fresh held-out trajectory of "
            f"{scale.eval_samples} steps.",
            "Every method trains with the default configuration (the same encoder, "
            "bottleneck and codebook rule); only the objective differs. Viewpoint accuracy maps "
            "each code to its most frequent viewpoint on the training run; the elevation "
            "probe maps each code to its most frequent elevation there, and "
            "exo-noise-ignoring accuracy is the paper's 1 - (E - 33.33) / (100 - 33.33) of "
            "its held-out accuracy E (100: the codes tell the elevation no better than "
            "chance; slightly above 100 when the probe is below chance).",
            "The paper reports its Matterport results (20,000 samples of a real house, ViT "
            "encoders) only as a bar chart: AC-State highest on viewpoint accuracy, "
            "exo-noise-ignoring accuracy and state parsimony, the baselines capturing the "
            'viewpoint and the elevation both. No numbers are given, hence "-".',
        ],
    )
