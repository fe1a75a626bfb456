"""``acstate bench acdf``: where the multi-step inverse objective is not enough, and ACDF.

Two parts, after Levine, Stone and Zhang ("Multistep Inverse Is Not All You Need", 2024):

* **Tabular constructions** (``ExoEnvs/PeriodicCycles-v0``, ``SinglePrimeCycles-v0``,
  ``DoublePrimeCycles-v0``): at each horizon ``K``, the encoder AC-State and ACDF pick,
  *exactly* (every partition's population loss, :mod:`acstate_wrapper.exact_losses`),
  beside the same choice *from sampled data* (plug-in losses of counted trajectories,
  the success rate over several trials, as in the paper's numerical experiments), and
  beside what the neural objectives (``acstate``, ``acdf``) learn from one sampled
  trajectory at a few horizons (the partition their codes put on the observation
  states).
* **Periodic cart** (``ExoEnvs/PeriodicCart-v0``): AC-State against ACDF with the same
  encoder and bottleneck: held-out accuracy, DDE, parsimony, and open-loop planning
  success over random start and goal states in the learned latent MDP
  (:func:`acstate_wrapper.planning.open_loop.open_loop_success`).

Example:
    >>> [c.name for c in CONSTRUCTION_RUNS]
    ['periodic', 'single_prime', 'double_prime']
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from acstate_wrapper.exact_losses import (
    MAX_EXHAUSTIVE_STATES,
    TabularChain,
    endo_chain,
    flip_noise,
    greedy_tie,
    partition_losses,
    population_joints,
    product_chain,
    sampled_success,
    solve,
    verdict,
)
from acstate_wrapper.jobs.discover import HELD_OUT_SEED_OFFSET, collect_runs, make_env
from acstate_wrapper.jobs.tables.result import Scale, TableResult, train_and_score
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.planning.latent_mdp import LatentMDP
from acstate_wrapper.planning.open_loop import open_loop_success
from acstate_wrapper.training.lumpability import LumpabilityReport
from acstate_wrapper.training.objectives import get_objective
from acstate_wrapper.training.parsimony import MergeReport
from acstate_wrapper.training.trainer import TrainConfig

OBJECTIVES = ("acstate", "acdf")


@dataclass(frozen=True)
class ConstructionRun:
    """One tabular construction in the table.

    Attributes:
        name: the construction (see :mod:`exo_envs.cycles.constructions`).
        env_id: its registered env.
        max_k: the largest horizon solved exactly.
        sampled_steps: transitions per sampled trajectory.
        neural_ks: horizons at which the neural objectives are trained.
        reported: the paper's claims (as quoted in issue 16): ``{objective: (K, verdict)}``
            pairs, the verdict at K.
    """

    name: str
    env_id: str
    max_k: int
    sampled_steps: int
    neural_ks: tuple[int, ...]
    reported: dict[str, dict[int, str]]


CONSTRUCTION_RUNS = (
    ConstructionRun(
        "periodic",
        "ExoEnvs/PeriodicCycles-v0",
        max_k=4,
        sampled_steps=400,
        neural_ks=(1, 2, 3),
        reported={
            "acstate": {1: "wrong", 2: "wrong", 3: "wrong", 4: "wrong"},
            "acdf": {2: "correct", 3: "correct", 4: "correct"},
        },
    ),
    ConstructionRun(
        "single_prime",
        "ExoEnvs/SinglePrimeCycles-v0",
        max_k=8,
        sampled_steps=3200,
        neural_ks=(1, 4, 7),
        reported={
            "acstate": {**{k: "wrong" for k in range(1, 7)}, 7: "correct"},
            "acdf": {k: "correct" for k in range(1, 9)},
        },
    ),
    ConstructionRun(
        "double_prime",
        "ExoEnvs/DoublePrimeCycles-v0",
        max_k=20,
        sampled_steps=3200,
        neural_ks=(10, 15, 20),
        reported={
            "acstate": {**{k: "wrong" for k in range(1, 16)}, 20: "correct"},
            "acdf": {10: "wrong", 15: "correct", 20: "correct"},
        },
    ),
)
"""The paper's three constructions; horizons and data sizes are the paper's."""


@dataclass(frozen=True)
class AcdfScale:
    """The table's budget.

    Attributes:
        sampled_trials: sampled tabular experiments per construction (0: skip).
        neural: the neural runs' samples and training budget (None: skip them).
        cart: the periodic cart's samples and training budget.
        planning_trials: open-loop start-goal trials on the cart.
        max_k_cap: solve the tabular constructions up to ``min(max_k, cap)`` horizons.
    """

    sampled_trials: int
    neural: Scale | None
    cart: Scale
    planning_trials: int = 1000
    max_k_cap: int = 30


ACDF_FULL = AcdfScale(
    sampled_trials=10,
    neural=Scale(samples=3200, eval_samples=1000, steps=1500, batch_size=128),
    cart=Scale(samples=5000, eval_samples=3000, steps=3000, batch_size=128),
)
ACDF_QUICK = AcdfScale(
    sampled_trials=1,
    neural=Scale(samples=200, eval_samples=100, steps=20, batch_size=32),
    cart=Scale(samples=300, eval_samples=200, steps=20, batch_size=32),
    planning_trials=50,
    max_k_cap=3,
)

TABULAR_TRAIN = TrainConfig(
    warmup_k=4,
    finetune_lr=1.0,
    kl_weight=3e-3,
    bottleneck=BottleneckConfig(n_codes=16),
)
"""The neural runs on the tabular constructions: the encoder keeps training once
quantising (``finetune_lr=1``) so that the bottleneck can merge what neither loss needs
(the noise bit), as the exact analysis assumes. Measured on PeriodicCycles (K=3, 3,200
samples, AC-State): at the default KL weight and a frozen encoder it keeps 10 codes
(every state split by the noise bit); at KL 0.01 it merges true states (6 codes, 82%)."""

CART_ENV_ID = "ExoEnvs/PeriodicCart-v0"
CART_KWARGS: dict[str, Any] = {"obs_type": "grid"}
CART_SEED = 0
CART_TRAIN = TrainConfig(max_k=10, bottleneck=BottleneckConfig(n_codes=64))
"""The trainer's defaults (the encoder frozen once quantising), K=10, 64 codes, the same
for both objectives. Both keep the 40 positions apart until training ends (5,000
samples, seed 0), and the final merge test, which merges only codes seen in the same
contexts, keeps them (it merged them to 8 codes, 25% accuracy, while it took the absence
of a difference for sameness); ACDF's lumpability step
(:mod:`acstate_wrapper.training.lumpability`) would undo merges its forward statistics
contradict. So the neural AC-State does not fail here although its population loss ties
the truth with 22 cells (the greedy exact row): the encoder's inductive bias gives the
40 positions, and nothing merges them. With the encoder training on (``finetune_lr=1``,
as in the authors' code) both objectives merged true positions before the merge test
(KL 0: 8 and 9 codes, 28% and 35% accuracy)."""


def own_criterion(base: TrainConfig, objective: str) -> TrainConfig:
    """``base`` with each objective's own merge criterion, the subject of this table:
    AC-State's multi-step inverse merge test alone, as published; ACDF's followed by its
    lumpability step (the trainer's default runs that step after either objective)."""
    return replace(base, lumpability=objective == "acdf")


def chain_of(env: gym.Env, flip_prob: float) -> TabularChain:
    """The chain to solve exhaustively: observation states (state and noise bit) when
    there are at most :data:`MAX_EXHAUSTIVE_STATES`, else the endogenous states alone
    (encoders that ignore the noise, whose losses the noise does not change)."""
    table = env.unwrapped.endo_transition_table()
    if 2 * len(table) <= MAX_EXHAUSTIVE_STATES:
        return product_chain(table, flip_noise(flip_prob))
    return endo_chain(table)


def learned_verdict(model, env: gym.Env) -> tuple[str, int]:
    """The verdict and cell count of the partition a tabular model's codes put on the
    observation states (each state with each noise bit)."""
    n = env.unwrapped.num_endo_states
    observations = np.zeros((2 * n, n + 1), dtype=np.float32)
    observations[np.arange(2 * n), np.tile(np.arange(n), 2)] = 1.0
    observations[n:, -1] = 1.0
    codes = model.encode(observations)
    return verdict(codes, np.tile(np.arange(n), 2)), len(np.unique(codes))


def tabular_rows(
    scale: AcdfScale, progress: bool, seed: int = 0
) -> tuple[list[dict[str, Any]], list[str]]:
    """A row per construction and horizon; notes with the timings."""
    rows, notes = [], []
    for run in CONSTRUCTION_RUNS:
        env = make_env(run.env_id, {})
        flip = env.unwrapped.flip_prob
        chain = chain_of(env, flip)
        max_k = min(run.max_k, scale.max_k_cap)
        start = time.perf_counter()
        solution = solve(chain, max_k)
        exact_s = time.perf_counter() - start
        sampled = {}
        if scale.sampled_trials:
            start = time.perf_counter()
            sampled = sampled_success(
                chain, max_k, run.sampled_steps, scale.sampled_trials, seed=seed
            )
            sampled_s = time.perf_counter() - start
        neural = _neural_verdicts(run, scale, max_k, progress, seed)
        for k in range(1, max_k + 1):
            row: dict[str, Any] = {"method": f"{run.name} K={k}"}
            for objective in OBJECTIVES:
                choice = solution.rows(objective)[k - 1]
                row[f"{objective}_exact"] = f"{choice.verdict} ({choice.n_cells})"
                rate = sampled.get(objective, [None] * max_k)[k - 1]
                row[f"{objective}_sampled"] = "-" if rate is None else f"{100 * rate:.0f}%"
                row[f"{objective}_neural"] = neural.get((objective, k), "-")
            rows.append(row)
        notes.append(
            f"`{run.name}`: {solution.n_partitions} partitions of {chain.n_states} "
            f"{'observation' if chain.n_states > env.unwrapped.num_endo_states else 'hidden'}"
            f" states solved exactly up to K={max_k} in {exact_s:.1f} s"
            + (
                f"; sampled: {scale.sampled_trials} trials of {run.sampled_steps} transitions "
                f"(training and held-out) in {sampled_s:.0f} s"
                if scale.sampled_trials
                else ""
            )
            + "."
        )
        if progress:
            print(notes[-1], flush=True)
    return rows, notes


def _neural_verdicts(
    run: ConstructionRun, scale: AcdfScale, max_k: int, progress: bool, seed: int
) -> dict[tuple[str, int], str]:
    if scale.neural is None:
        return {}
    env, train_traj, held_out = collect_runs(
        run.env_id, {}, scale.neural.samples, scale.neural.eval_samples, seed, progress=False
    )
    verdicts = {}
    for k in [k for k in run.neural_ks if k <= max_k] or [1]:
        base = replace(TABULAR_TRAIN, max_k=k, warmup_k=min(k, TABULAR_TRAIN.warmup_k))
        for objective in OBJECTIVES:
            result, *_ = train_and_score(
                objective,
                scale.neural,
                env,
                train_traj,
                held_out,
                False,
                seed,
                own_criterion(base, objective),
            )
            name, n_cells = learned_verdict(result.model, env)
            verdicts[(objective, k)] = f"{name} ({n_cells})"
            if progress:
                print(f"{run.name} K={k} {objective}: {name} ({n_cells} codes)", flush=True)
    return verdicts


def cart_exact_row(env: gym.Env, max_k: int) -> dict[str, Any]:
    """The cart's 40 positions are too many to enumerate: :func:`greedy_tie` looks for a
    coarser partition tied with the truth for each objective at horizon ``max_k``."""
    chain = endo_chain(env.unwrapped.endo_transition_table())
    row: dict[str, Any] = {"method": f"PeriodicCart K={max_k} (greedy exact)"}
    for objective in OBJECTIVES:
        labels = greedy_tie(chain, max_k, objective)
        n_cells = int(labels.max()) + 1
        if n_cells == chain.n_states:
            row[f"{objective}_exact"] = f"no merge ties ({n_cells})"
            continue
        _, forward = partition_losses(population_joints(chain, 1), labels[None])
        row[f"{objective}_exact"] = f"tie: {n_cells} cells, forward {forward[0]:.2f} nats"
    return row


def cart_rows(scale: AcdfScale, progress: bool, seed: int = CART_SEED) -> list[dict[str, Any]]:
    """AC-State and ACDF on the periodic cart, with open-loop planning success."""
    env, train_traj, held_out = collect_runs(
        CART_ENV_ID, CART_KWARGS, scale.cart.samples, scale.cart.eval_samples, seed, progress
    )
    table = env.unwrapped.endo_transition_table()
    starts, goals, start_obs, goal_obs = planning_trials(scale.planning_trials, seed)
    rows = []
    for objective in OBJECTIVES:
        start = time.perf_counter()
        result, metrics, train_codes, _ = train_and_score(
            objective,
            scale.cart,
            env,
            train_traj,
            held_out,
            progress,
            seed,
            own_criterion(CART_TRAIN, objective),
        )
        model = result.model
        mdp = LatentMDP.from_codes(train_codes, train_traj.actions, model.n_codes, 2)
        success = open_loop_success(
            mdp, table, starts, goals, model.encode(start_obs), model.encode(goal_obs)
        )
        rows.append(
            {
                "method": f"PeriodicCart {get_objective(objective).label}",
                "merge": _codes_change(result.merge),
                "lumpability": _codes_change(result.lumpability),
                "accuracy": 100 * metrics.accuracy,
                "dde": metrics.dynamics_error,
                "parsimony": metrics.parsimony,
                "codes_used": metrics.codes_used,
                "planning": 100 * success,
                "minutes": (time.perf_counter() - start) / 60,
            }
        )
        if progress:
            print(f"cart {objective}: {rows[-1]}", flush=True)
    return rows


def _codes_change(report: MergeReport | LumpabilityReport | None) -> str:
    """``"before -> after"`` codes of a merge or lumpability step, "-" where it did not run."""
    return "-" if report is None else f"{report.codes_before} -> {report.codes_after}"


def planning_trials(
    n_trials: int, seed: int = CART_SEED
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Random start and goal positions and an observation of each (fresh distractors),
    from the held-out seed's generator."""
    rng = np.random.default_rng(seed + HELD_OUT_SEED_OFFSET)
    env = make_env(CART_ENV_ID, CART_KWARGS)
    n = env.unwrapped.num_endo_states
    starts, goals = rng.integers(n, size=n_trials), rng.integers(n, size=n_trials)
    seeds = rng.integers(2**31, size=(2, n_trials))
    observations = [
        np.stack(
            [
                env.reset(seed=int(seed), options={"endo_state": int(s)})[0]
                for s, seed in zip(states, row, strict=True)
            ]
        )
        for states, row in zip((starts, goals), seeds, strict=True)
    ]
    return starts, goals, observations[0], observations[1]


def _reported(runs: tuple[ConstructionRun, ...]) -> dict[str, dict[str, str]]:
    paper: dict[str, dict[str, str]] = {}
    for run in runs:
        for objective, claims in run.reported.items():
            for k, claim in claims.items():
                paper.setdefault(f"{run.name} K={k}", {})[f"{objective}_exact"] = claim
    return paper


def acdf_table(quick: bool, out: Path, progress: bool = True, seed: int = 0) -> TableResult:
    """The tabular constructions (exact, sampled, neural) and the periodic cart."""
    scale = ACDF_QUICK if quick else ACDF_FULL
    start = time.perf_counter()
    rows, notes = tabular_rows(scale, progress, seed)
    for row in rows:  # the cart's columns do not apply to the tabular rows
        row.update(dict.fromkeys(CART_COLUMNS, "-"))
    tabular_minutes = (time.perf_counter() - start) / 60
    cart = cart_rows(scale, progress, seed)
    if not quick:
        cart.insert(0, cart_exact_row(make_env(CART_ENV_ID, CART_KWARGS), CART_TRAIN.max_k))
    for row in cart:
        for objective in OBJECTIVES:
            for kind in ("exact", "sampled", "neural"):
                row.setdefault(f"{objective}_{kind}", "-")
        for key in CART_COLUMNS:
            row.setdefault(key, "-")
    return TableResult(
        name="acdf",
        title="Multistep inverse is not all you need: AC-State against ACDF",
        command="acstate bench acdf" + (" --quick" if quick else ""),
        columns=[
            ("acstate_exact", "AC-State exact", "s"),
            ("acdf_exact", "ACDF exact", "s"),
            ("acstate_sampled", "AC-State sampled", "s"),
            ("acdf_sampled", "ACDF sampled", "s"),
            ("acstate_neural", "AC-State neural", "s"),
            ("acdf_neural", "ACDF neural", "s"),
            *[(key, heading, CART_COLUMNS[key]) for key, heading in CART_HEADINGS.items()],
        ],
        rows=rows + cart,
        paper=_reported(CONSTRUCTION_RUNS),
        row_heading="case",
        notes=[
            "Tabular rows: the verdict of the encoder each objective picks at horizon K "
            "against the true partition (correct; too fine: splits a true state; wrong: "
            "merges true states), with its number of cells. Exact: the coarsest partitions "
            "whose population loss (stationary distribution of the uniformly random policy) "
            "is within 1e-9 of the minimum, over every partition. Sampled: how often the "
            "plug-in choice (training counts, held-out cross-entropy, 0.1% tolerance) is "
            "correct. Neural: the partition the trained encoder's codes put on the "
            f"observation states ({scale.neural.samples if scale.neural else 0} samples; "
            "settings `TABULAR_TRAIN`). The paper column: the claims quoted in issue 16.",
            *notes,
            f"Tabular part: {tabular_minutes:.1f} minutes. Cart: `{CART_ENV_ID}` with "
            f"`{CART_KWARGS}`, {scale.cart.samples} random-policy samples, seed {seed}, "
            f"K={CART_TRAIN.max_k}, {CART_TRAIN.bottleneck.n_codes} codes; accuracy, DDE and "
            f"parsimony on {scale.cart.eval_samples} held-out steps; planning: successes of "
            f"{scale.planning_trials} open-loop plans between random start and goal "
            "positions in the latent MDP counted on the training codes (the paper's "
            "evaluation). Merge test: the codes before and after the final, inverse-only "
            "merge test (both objectives); lumpability: before and after ACDF undoes the "
            "merges whose codes lead to different codes under some action "
            "(`acstate_wrapper.training.lumpability`). The paper's cart figures are not "
            "available offline.",
        ],
    )


CART_COLUMNS = {
    "merge": "s",
    "lumpability": "s",
    "accuracy": ".2f",
    "dde": ".2f",
    "parsimony": ".3f",
    "codes_used": "d",
    "planning": ".1f",
    "minutes": ".1f",
}
CART_HEADINGS = {
    "merge": "merge test: codes",
    "lumpability": "lumpability: codes",
    "accuracy": "held-out accuracy %",
    "dde": "DDE %",
    "parsimony": "parsimony",
    "codes_used": "codes used",
    "planning": "open-loop planning success %",
    "minutes": "minutes",
}
