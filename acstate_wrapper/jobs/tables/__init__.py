"""The paper's tables, measured beside the paper's numbers: ``acstate bench TABLE``.

Each table is a :class:`Table` in :data:`TABLES`: a function that runs the experiment at
the paper's scale (or a ``quick`` one for tests, in seconds) and returns a
:class:`TableResult`, which writes ``bench_<name>.md`` and ``bench_<name>.json`` (plus
any figures) into a results folder (``--out``, default ``runs/bench/``). Adding a table
is adding one entry.

* ``arm``: the robot-arm table (paper, Table 5) on ``ExoEnvs/DistractorArmSmall-v0``:
  image reconstruction error, endo-state accuracy and dynamics difference error of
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
* ``acdf``: AC-State against ACDF (Levine et al., 2024) on the tabular counterexamples
  (exact population losses over every partition, and sampled data) and ``PeriodicCart-v0``.
* ``samples``: the exploration progress (paper, Table 4): states explored and codes used
  after each refit of one AC-State run.

Tables requested together (``acstate bench codes samples``, or ``all``) share their runs:
AC-State's exploration at 80 codes serves ``codes``, ``samples`` and the AC-State row of
``mazes``. ``--seeds N`` runs each table with seeds ``0 .. N-1`` (each seed's table in
``seed_<s>/``) and reports every measured cell as mean ± standard deviation and the
worst seed (:func:`~acstate_wrapper.jobs.tables.result.over_seeds`).

``acstate bench generality`` is not a paper table: it is the discovery benchmark of
:mod:`acstate_wrapper.jobs.generality`.

Example:
    >>> sorted(TABLES)
    ['acdf', 'arm', 'codes', 'housenav', 'mazes', 'samples']
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from acstate_wrapper.jobs.tables.acdf import acdf_table
from acstate_wrapper.jobs.tables.arm import arm_table
from acstate_wrapper.jobs.tables.house import house_table
from acstate_wrapper.jobs.tables.mazes import _EXPLORATIONS, codes_table, mazes_table, samples_table
from acstate_wrapper.jobs.tables.result import Table, TableResult, over_seeds
from exo_envs.validation import check_int

DEFAULT_OUT = Path("runs/bench")


TABLES: dict[str, Table] = {
    "acdf": Table("AC-State vs ACDF: tabular counterexamples (exact) and the cart", acdf_table),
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
        raise ValueError(
            f"unknown table {name!r}; choose one of {[*sorted(TABLES), 'all']} "
            "(or generality, the discovery benchmark)"
        )
    return TABLES[name]


def run_tables(
    name: str | Sequence[str],
    quick: bool = False,
    out: str | Path = DEFAULT_OUT,
    progress: bool = True,
    seeds: int = 1,
) -> list[TableResult]:
    """Run table ``name`` (several names, or ``"all"``) with seeds ``0 .. seeds-1``, write
    their files under ``out``, return the results (over seeds: :func:`over_seeds`).
    Tables run together share their exploration runs."""
    requested = [name] if isinstance(name, str) else list(name)
    names = sorted(TABLES) if "all" in requested else requested
    for table_name in names:
        get_table(table_name)
    seeds = check_int(seeds, "seeds", low=1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    try:
        for table_name in dict.fromkeys(names):
            per_seed = []
            for seed in range(seeds):
                folder = out if seeds == 1 else out / f"seed_{seed}"
                per_seed.append(TABLES[table_name].run(quick, folder, progress, seed))
                if seeds > 1:
                    per_seed[-1].write(folder)
            result = over_seeds(per_seed, "" if seeds == 1 else "seed_0/")
            result.write(out)
            results.append(result)
    finally:
        _EXPLORATIONS.clear()
    return results
