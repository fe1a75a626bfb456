"""AC-State on a small house: the viewpoint kept, the camera elevation dropped."""

from __future__ import annotations

import json

import numpy as np

from acstate_wrapper.cli import main
from acstate_wrapper.jobs.discover import collect_runs
from acstate_wrapper.jobs.tables import TABLES
from acstate_wrapper.jobs.tables.house import (
    HOUSE_ENV_ID,
    HOUSE_FULL,
    HOUSE_KWARGS,
    HOUSE_SEED,
)
from acstate_wrapper.jobs.tables.result import train_and_score
from acstate_wrapper.metrics import exo_ignoring_accuracy, exo_probe_accuracy
from exo_envs.house.env import NUM_ELEVATIONS


def test_acstate_finds_the_viewpoint_and_ignores_the_elevation():
    """The housenav table's AC-State row with the default configuration: 9 viewpoints,
    3 elevations, 2,000 random steps, scored on a fresh held-out run; the merge test
    leaves about one code per viewpoint."""
    scale = HOUSE_FULL
    env, train_traj, held_out = collect_runs(
        HOUSE_ENV_ID, HOUSE_KWARGS, scale.samples, scale.eval_samples, HOUSE_SEED, False
    )
    _, metrics, train_codes, test_codes = train_and_score(
        "acstate", scale, env, train_traj, held_out, progress=False
    )
    probe = exo_probe_accuracy(train_codes, train_traj.exo_states, test_codes, held_out.exo_states)
    assert metrics.accuracy >= 0.95, metrics
    assert exo_ignoring_accuracy(probe, NUM_ELEVATIONS) >= 0.90, (probe, metrics)
    assert metrics.parsimony >= 0.75, metrics


def test_bench_housenav_quick_fills_every_column(tmp_path):
    main(["bench", "housenav", "--quick", "--quiet", "--out", str(tmp_path)])
    result = json.loads((tmp_path / "bench_housenav.json").read_text())
    assert [row["objective"] for row in result["rows"]] == [
        "autoencoder",
        "forward",
        "simclr",
        "acstate",
    ]
    for row in result["rows"]:
        for key, _, _ in result["columns"]:
            assert np.isfinite(row[key]), (row, key)
    table = (tmp_path / "bench_housenav.md").read_text()
    assert "| AC-State |" in table and "nan" not in table
    assert "viewpoint accuracy % (paper)" in table
    assert "housenav" in TABLES
