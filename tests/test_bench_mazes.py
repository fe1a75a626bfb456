"""The reset-maze tables of `acstate bench` (paper Tables 2-4) at quick scale."""

from __future__ import annotations

import json

import numpy as np

from acstate_wrapper.cli import main
from acstate_wrapper.jobs.tables import TABLES, run_tables
from acstate_wrapper.jobs.tables import mazes as bench
from acstate_wrapper.jobs.tables.mazes import MAZE_METHODS, progress_rows
from acstate_wrapper.training.objectives import get_objective

MAZE_TABLES = ("codes", "mazes", "samples")


def test_maze_tables_quick_fill_every_column_and_share_one_run(tmp_path, monkeypatch):
    configs = []
    explore = bench.explore

    def counted(env, config, *args, **kwargs):
        configs.append(config)
        return explore(env, config, *args, **kwargs)

    monkeypatch.setattr(bench, "explore", counted)
    results = {r.name: r for r in run_tables(MAZE_TABLES, quick=True, out=tmp_path, progress=False)}

    assert sorted(results) == list(MAZE_TABLES) and set(TABLES) > set(MAZE_TABLES)
    # codes at 80, samples and the baselines' AC-State row are one run
    assert len(configs) == len(set(configs)) == len(bench.CODES) + len(MAZE_METHODS) - 1
    assert {c.train.objective for c in configs} == set(MAZE_METHODS)
    assert [r["method"] for r in results["mazes"].rows] == [
        get_objective(name).label for name in MAZE_METHODS
    ]
    assert [r["method"] for r in results["codes"].rows] == ["50", "60", "70", "80"]
    assert results["samples"].rows[-1]["samples"] == bench.MAZE_QUICK.samples
    for result in results.values():
        assert result.rows
        for row in result.rows:
            for key, _, _ in result.columns:
                assert row[key] is not None and np.isfinite(row[key]), (result.name, row, key)
        table = (tmp_path / f"bench_{result.name}.md").read_text()
        assert "nan" not in table and "None" not in table
        assert json.loads((tmp_path / f"bench_{result.name}.json").read_text())["rows"]
    assert "| AC-State | " in (tmp_path / "bench_mazes.md").read_text()
    assert "| 92.20 |" in (tmp_path / "bench_mazes.md").read_text()  # the paper's contrastive DDE
    assert "| 80 | " in (tmp_path / "bench_codes.md").read_text()
    assert not bench._EXPLORATIONS  # the shared runs do not outlive the call


def test_cli_bench_samples_quick_writes_its_table(tmp_path):
    main(["bench", "samples", "--quick", "--quiet", "--out", str(tmp_path)])
    table = (tmp_path / "bench_samples.md").read_text()
    assert table.startswith("# Reset maze") and "| samples | true states explored" in table


def test_samples_rows_add_the_papers_counts_to_the_refits():
    records = [
        {"samples": n, "states_explored": s, "codes_used": c}
        for n, s, c in [(2000, 16, 16), (3000, 24, 22), (5000, 40, 32), (9000, 62, 50)]
    ]
    rows = progress_rows(records, [int(n) for n in bench.SAMPLES_PAPER])
    assert [r["samples"] for r in rows] == [2000, 3000, 4000, 5000, 6000, 8000, 9000]
    by_samples = {r["samples"]: r for r in rows}
    assert by_samples[4000]["fitted_at"] == 3000 and by_samples[4000]["states_explored"] == 24
    assert by_samples[8000]["codes_used"] == 32 and by_samples[9000]["fitted_at"] == 9000
