"""Issue 15, discovery out of the box: figures over seeds, the generality benchmark,
``acstate bench --seeds`` and the early error for continuous actions."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import exo_envs
from acstate_wrapper.cli import main
from acstate_wrapper.data import Trajectory, collect_random, discrete_action_count
from acstate_wrapper.jobs import generality
from acstate_wrapper.jobs.discover import collect_runs, discover, score
from acstate_wrapper.jobs.explore import explore
from acstate_wrapper.jobs.generality import CASES, GeneralityConfig, run_generality
from acstate_wrapper.jobs.seeds import aggregate_rows, spread_cell, summarise
from acstate_wrapper.jobs.tables import house
from acstate_wrapper.training.trainer import TrainConfig, train

TINY = TrainConfig(steps=4, batch_size=16, eval_every=2)
"""A few gradient steps: the tests check the plumbing, not what is learned."""


# ------------------------------------------------------------ figures over seeds
def test_summarise_gives_mean_sample_std_and_the_worst_seed_each_way():
    found = summarise([99.0, 100.0, 98.0])
    assert (found.mean, found.std, found.worst, found.n) == (99.0, 1.0, 98.0, 3)
    assert summarise([0.5, 0.0, 1.0], better="lower").worst == 1.0  # an error: the highest
    assert summarise([3, 5], better="neither").worst is None
    assert summarise([7.0]).std == 0.0
    with pytest.raises(ValueError, match="better must be"):
        summarise([1.0], better="up")
    with pytest.raises(ValueError, match="at least one"):
        summarise([])


def test_aggregate_rows_keeps_rows_of_every_seed_and_knows_error_columns():
    seed_rows = [
        [
            {"method": "a", "seed": 0, "accuracy": 100.0, "dde": 0.0, "ok": True, "v": "x"},
            {"method": "only-here", "accuracy": 1.0},
        ],
        [{"method": "a", "seed": 1, "accuracy": 90.0, "dde": 4.0, "ok": False, "v": "y"}],
    ]
    (row,) = aggregate_rows(seed_rows)
    assert row["accuracy"] == 95.0 and row["spread"]["accuracy"]["worst"] == 90.0
    assert row["dde"] == 2.0 and row["spread"]["dde"]["worst"] == 4.0  # DDE: worst is highest
    assert row["ok"] is False and row["v"] == "x x1, y x1" and "seed" not in row
    assert row["n_seeds"] == 2 and [r["seed"] for r in row["per_seed"]] == [0, 1]
    assert spread_cell(row["dde"], row["spread"]["dde"], ".2f") == "2.00 ± 2.83 (worst 4.00)"
    assert spread_cell(row["ok"], None, "s") == "no" and spread_cell(None, None, ".1f") == "-"


# ------------------------------------------------------------ the generality benchmark
def test_generality_covers_every_case_of_the_issue():
    suite = [c for c in CASES.values() if c.env_id in exo_envs.suite.SUITE_SPECS]
    assert len([c for c in suite if not c.env_kwargs]) == 14
    assert CASES["CliffWalkingOverlay16x48"].env_kwargs == {"size": [16, 48]}
    assert CASES["distractorarm-small"].targets.accuracy == 99.8
    assert CASES["resetmaze-noreset-grid"].env_kwargs["num_reset_actions"] == 0
    assert CASES["housenav"].env_kwargs == {} and CASES["housenav"].samples == 20_000
    with pytest.raises(ValueError, match="unknown generality cases"):
        GeneralityConfig(only=("nope",))


@pytest.mark.filterwarnings("ignore::UserWarning")  # four steps: the self-diagnosis complains
def test_generality_tiny_runs_write_rows_over_seeds(tmp_path):
    out = tmp_path / "generality"
    for only, seeds in ((("ninemaze-grid",), 2), (("housenav",), 1)):
        config = GeneralityConfig(seeds=seeds, only=only, samples=200, eval_samples=100, out=out)
        result = run_generality(config, TINY, progress=False)
    assert [row["method"] for row in result.rows] == ["ninemaze-grid", "housenav"]
    saved = {
        row["method"]: row
        for row in json.loads((out / "bench_generality.json").read_text())["rows"]
    }
    maze, house_row = saved["ninemaze-grid"], saved["housenav"]  # the first run's row is kept
    assert maze["n_seeds"] == 2 and maze["samples"] == 200
    assert maze["seeds_met"] == f"{sum(row['met'] for row in maze['per_seed'])}/2"
    for key in ("accuracy", "dde", "parsimony", "codes_used", "states", "train_minutes"):
        assert np.isfinite(maze[key]) and set(maze["spread"][key]) >= {"std"}, key
    assert maze["met"] is False and maze["exo_ignoring"] is None
    for seed_row in maze["per_seed"]:
        assert set(seed_row) >= {"seed", "missed", "problems", "markov", "markov_message"}
        assert seed_row["restarted_at"] is None or seed_row["restarted_at"] > 0
        assert seed_row["threads"] == torch.get_num_threads() and seed_row["reference_ms"] > 0
    assert np.isfinite(house_row["exo_ignoring"]) and house_row["targets"]["exo_ignoring"] == 90
    assert (
        house_row["command"] == "acstate bench generality --only housenav --seeds 1 --samples 200"
    )
    table = (out / "bench_generality.md").read_text()
    assert "reference step ms" in table and "torch threads" in table
    assert "| ninemaze-grid | 200 | " in table and " ± " in table and "(worst " in table
    assert "**ninemaze-grid** (200 samples): seed 0: accuracy" in table


def test_the_reference_step_leaves_the_random_state_and_the_threads_alone():
    threads = torch.get_num_threads()
    torch.manual_seed(5)
    expected = torch.rand(3)
    torch.manual_seed(5)
    assert generality.reference_step_ms(1, repeats=1) > 0
    assert torch.equal(torch.rand(3), expected) and torch.get_num_threads() == threads


def _fake_run_seed(threshold: int):
    """``run_seed`` that meets the targets from ``threshold`` samples on."""

    def run_seed(case, samples, seed, eval_samples=3000, train_config=None):
        met = samples >= threshold
        return {
            "method": case.name,
            "seed": seed,
            "accuracy": 100.0 if met else 50.0,
            "dde": 0.0,
            "parsimony": 1.0,
            "met": met,
            "missed": [] if met else ["accuracy 50.00% < 99%"],
            "problems": [],
            "markov": True,
            "markov_message": "Markov",
        }

    return run_seed


def _record_run_seeds(monkeypatch, threshold: int) -> list[tuple[int, int]]:
    """Replace ``run_seed`` with :func:`_fake_run_seed`; return the (samples, seed) of
    each call, as it is made."""
    calls: list[tuple[int, int]] = []
    fake = _fake_run_seed(threshold)
    monkeypatch.setattr(
        generality, "run_seed", lambda case, n, s, *a: calls.append((n, s)) or fake(case, n, s)
    )
    return calls


def test_sweep_reports_the_first_count_every_seed_meets(tmp_path, monkeypatch):
    calls = _record_run_seeds(monkeypatch, 3_000)
    config = GeneralityConfig(seeds=3, only=("ninemaze-grid",), sweep=True, out=tmp_path)
    (row,) = run_generality(config, progress=False).rows
    assert row["first_met"] == "3000" and row["samples"] == 3000 and row["met"] is True
    assert [t["seeds_run"] for t in row["sweep"]] == [1, 1, 3]  # a miss stops the count
    assert calls == [(1000, 0), (2000, 0), (3000, 0), (3000, 1), (3000, 2)]

    monkeypatch.setattr(generality, "run_seed", _fake_run_seed(10**9))
    config = GeneralityConfig(seeds=2, only=("ninemaze-pixels",), sweep=True, out=tmp_path)
    rows = {row["method"]: row for row in run_generality(config, progress=False).rows}
    assert rows["ninemaze-pixels"]["first_met"] == "not met"
    assert rows["ninemaze-pixels"]["n_seeds"] == 2  # the case's own count: every seed
    assert rows["ninemaze-grid"]["first_met"] == "3000"  # the earlier row is kept


def test_a_sweep_past_the_cases_own_count_finds_where_it_first_meets(tmp_path, monkeypatch):
    calls = _record_run_seeds(monkeypatch, 30_000)
    config = GeneralityConfig(
        seeds=2, only=("ninemaze-grid",), samples=50_000, sweep=True, out=tmp_path
    )
    (row,) = run_generality(config, progress=False).rows
    assert row["first_met"] == "30000" and row["samples"] == 30_000
    below = [1000, 2000, 3000, 5000, 10_000, 14_000, 20_000, 25_000]  # one seed each
    assert calls == [(n, 0) for n in below] + [(30_000, 0), (30_000, 1)]  # 40,000 not tried
    assert "--samples 50000 --sweep" in row["command"]


def test_a_sweep_from_a_count_starts_there_and_says_what_it_did_not_try(tmp_path, monkeypatch):
    calls = _record_run_seeds(monkeypatch, 30_000)
    config = GeneralityConfig(
        seeds=2,
        only=("ninemaze-grid",),
        samples=50_000,
        sweep=True,
        sweep_from=22_000,
        out=tmp_path,
    )
    (row,) = run_generality(config, progress=False).rows
    assert calls == [(22_000, 0), (25_000, 0), (30_000, 0), (30_000, 1)]
    assert row["first_met"] == "30000" and "--sweep --sweep-from 22000" in row["command"]

    calls.clear()
    (row,) = run_generality(replace(config, sweep_from=30_000), progress=False).rows
    assert calls == [(30_000, 0), (30_000, 1)]
    assert row["first_met"] == "<= 30000"  # nothing below was tried
    with pytest.raises(ValueError, match="sweep_from applies to a sweep only"):
        GeneralityConfig(sweep_from=30_000)


def test_cli_bench_generality_options_are_checked():
    with pytest.raises(SystemExit, match="apply to `acstate bench generality` only"):
        main(["bench", "housenav", "--sweep"])
    with pytest.raises(SystemExit, match="apply to `acstate bench generality` only"):
        main(["bench", "housenav", "--sweep-from", "20000"])
    with pytest.raises(SystemExit, match="--quick applies to the paper's tables"):
        main(["bench", "generality", "--quick"])
    with pytest.raises(SystemExit, match="unknown generality cases"):
        main(["bench", "generality", "--only", "nope", "--out", "/nonexistent"])


# ------------------------------------------------------------ acstate bench --seeds
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_bench_seeds_reports_mean_std_and_worst(tmp_path, monkeypatch):
    monkeypatch.setattr(house, "HOUSE_METHODS", ("acstate",))
    main(["bench", "housenav", "--quick", "--quiet", "--seeds", "2", "--out", str(tmp_path)])
    table = (tmp_path / "bench_housenav.md").read_text()
    assert "`acstate bench housenav --quick --seeds 2`" in table
    assert " ± " in table and "(worst " in table and "over seeds 0-1" in table
    (row,) = json.loads((tmp_path / "bench_housenav.json").read_text())["rows"]
    assert row["n_seeds"] == 2 and set(row["spread"]["dde"]) == {"std", "worst"}
    assert row["spread"]["dde"]["worst"] == max(r["dde"] for r in row["per_seed"])
    assert row["spread"]["accuracy"]["worst"] == min(r["accuracy"] for r in row["per_seed"])
    for seed in (0, 1):
        assert Path(tmp_path / f"seed_{seed}" / "bench_housenav.json").exists()


# ------------------------------------------------------------ continuous actions
def assert_refused_before_any_work(env, env_id, fix, explore_fix, tmp_path):
    """Collecting, discovery, exploration and the CLI each refuse ``env`` (made from
    ``env_id``) with a ``TypeError`` that names ``fix``."""
    with pytest.raises(TypeError, match=fix):
        collect_random(env, 10, seed=0, progress=False)
    with pytest.raises(TypeError, match=fix):
        discover(env_id, samples=50, eval_samples=10, progress=False)
    with pytest.raises(TypeError, match=explore_fix):
        explore(env, progress=False)
    with pytest.raises(SystemExit, match=f"acstate discover: .*{fix}"):
        main(["discover", env_id, "--samples", "50", "--quiet", "--out", str(tmp_path)])


def test_a_continuous_action_space_fails_early_naming_the_wrapper(tmp_path):
    pendulum = gym.make("Pendulum-v1")
    fix = r"Discrete action space.*got Box\(-2.0, 2.0.*DiscretizeAction\(env, bins=5\)"
    assert_refused_before_any_work(
        pendulum, "Pendulum-v1", fix, "exploration needs a Discrete", tmp_path
    )
    wrapped = gym.wrappers.DiscretizeAction(pendulum, bins=5)  # the fix works
    assert collect_random(wrapped, 10, seed=0, progress=False).n_actions == 5
    with pytest.raises(ValueError, match="starting at 0"):
        discrete_action_count(gym.spaces.Discrete(3, start=1))
    with pytest.raises(TypeError, match="action space is Discrete"):
        discrete_action_count(gym.spaces.MultiDiscrete([2, 2]))
    with pytest.raises(ValueError, match=r"at least 2 actions .* got 1"):
        discrete_action_count(gym.spaces.Discrete(1))
    steps = np.arange(30, 0, -1)
    one_action = Trajectory(np.zeros((31, 2), np.float32), 0 * steps, 1, steps > 0, steps)
    with pytest.raises(ValueError, match="training needs at least 2 actions"):
        train(one_action, TrainConfig(steps=5), progress=False)


def test_observations_that_are_not_a_box_are_refused_before_collecting_or_training(tmp_path):
    """A Dict, Discrete or Tuple observation would be recorded as Python objects or
    scalars and fail deep inside training; every rollout and training names a fix."""
    frozen = gym.make("FrozenLake-v1")  # Discrete(16) observations
    fix = r"encodes Box observations, got Discrete\(16\); one-hot them first"
    assert_refused_before_any_work(
        frozen, "FrozenLake-v1", fix, "exploration encodes Box observations", tmp_path
    )
    with pytest.raises(SystemExit, match=r"acstate discover: .*FlattenObservation"):
        main(["discover", "Blackjack-v1", "--samples", "50", "--quiet", "--out", str(tmp_path)])
    flat = gym.wrappers.FlattenObservation(frozen)  # the fix works
    assert collect_random(flat, 10, seed=0, progress=False).obs_shape == (16,)
    steps = np.arange(30, 0, -1)
    objects = np.array([{"image": 0}] * 31, dtype=object)
    with pytest.raises(TypeError, match="numeric observations, got dtype object"):
        train(Trajectory(objects, 0 * steps, 2, steps > 0, steps), progress=False)
    scalars = np.arange(31)
    with pytest.raises(ValueError, match=r"one scalar per step .*FlattenObservation"):
        train(Trajectory(scalars, 0 * steps, 2, steps > 0, steps), progress=False)
    with pytest.raises(TypeError, match=r"training encodes Box observations, got Discrete"):
        train(Trajectory(scalars[:, None], 0 * steps, 2, steps > 0, steps),
              observation_space=frozen.observation_space, progress=False)  # fmt: skip


# ------------------------------------------------------------ the default on an overlay
def test_the_default_configuration_mostly_recovers_a_small_overlay_case():
    """FrozenLake at 24x24 px under the suite's three translucent moving blocks, which
    cross the agent's own cells, 10,000 samples, the default ``TrainConfig``, episodes
    reseeded (so the blocks' colours vary). Measured: 98.65% held-out accuracy on these
    2,000 steps and 13 codes for 11 states on one torch thread (56 s), 99.05% and 19 codes
    on two (seed 1, 3,000 held-out steps, one thread: 99.37%, 23 codes). That is short of
    full recovery (the extra codes are states split by the blocks), so this guards the
    part that works: the agent found under the blocks, and the codebook merged to near
    one code per state."""
    env, trajectory, held_out = collect_runs(
        "ExoEnvs/FrozenLakeOverlay-v0", {"size": 24}, 10_000, 2_000, seed=0, progress=False
    )
    result = train(trajectory, TrainConfig(), env.observation_space, progress=False)
    metrics, _, _, _ = score(result.model, trajectory, held_out, env)
    assert metrics.accuracy >= 0.95
    assert metrics.codes_used <= 2 * metrics.states_explored
