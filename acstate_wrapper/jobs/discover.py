"""The end-to-end discovery job behind ``acstate discover`` and ``acstate evaluate``.

Collect one long random-policy trajectory, train an encoder on it, then score the codes
on a *fresh* trajectory from a different seed (held out in time and in exogenous noise)
against the env's ground truth, and write the encoder, ``metrics.json``, a Markdown
report and plots.
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from acstate_wrapper.checkpoint import save_model
from acstate_wrapper.code_consistency import adjusted_rand_index
from acstate_wrapper.data import Trajectory, collect_random
from acstate_wrapper.ground_truth import GroundTruth, ground_truth_of
from acstate_wrapper.jobs.plots import plot_code_map, plot_cooccurrence
from acstate_wrapper.jobs.reports import DiscoveryReport, discovery_markdown, run_record
from acstate_wrapper.markov_check import CodedSteps, markov_check
from acstate_wrapper.metrics import (
    DiscoveryMetrics,
    code_to_endo,
    cooccurrence,
    evaluate_codes,
    exo_noise_figures,
)
from acstate_wrapper.nn.encoders import encoder_kind
from acstate_wrapper.nn.model import ACStateModel
from acstate_wrapper.planning.latent_mdp import LatentMDP
from acstate_wrapper.run_folder import RUN_OUTPUTS, writes_folder
from acstate_wrapper.training.evaluation import DiscoveryWarning, TrainDiagnosis
from acstate_wrapper.training.objectives import get_objective
from acstate_wrapper.training.trainer import (
    MemorisationWarning,
    RecordCallback,
    TrainConfig,
    TrainResult,
    train,
)
from exo_envs.validation import check_int

HELD_OUT_SEED_OFFSET = 10_000


def make_env(env_id: str, env_kwargs: dict[str, Any]) -> gym.Env:
    """``gym.make`` with a clear error for unknown ids."""
    import exo_envs  # noqa: F401  (registers the ExoEnvs/ ids)

    try:
        return gym.make(env_id, **env_kwargs)
    except (gym.error.Error, ModuleNotFoundError) as error:
        namespaced = f"ExoEnvs/{env_id}"
        if namespaced in gym.registry:
            raise ValueError(f"cannot make {env_id!r}; did you mean {namespaced!r}?") from None
        known = ", ".join(sorted(i for i in gym.registry if i.startswith("ExoEnvs/")))
        unknown = isinstance(error, (gym.error.NameNotFound, gym.error.NamespaceNotFound))
        imports = (
            ""
            if ":" in env_id or not unknown
            else "; an id that a package registers when imported needs the package named "
            "first, 'package:Id' (e.g. 'minigrid:MiniGrid-Empty-8x8-v0')"
        )
        raise ValueError(
            f"cannot make {env_id!r} ({error}){imports}; registered ExoEnvs ids: {known}"
        ) from None


def score(
    model: ACStateModel, train_traj: Trajectory, test_traj: Trajectory, env: gym.Env | None
) -> tuple[DiscoveryMetrics | None, DiscoveryMetrics | None, np.ndarray, np.ndarray]:
    """Held-out and training metrics (None without ``info["endo_state"]``), plus the codes
    of both trajectories."""
    train_codes, test_codes = (
        model.encode(train_traj.observations),
        model.encode(test_traj.observations),
    )
    if train_traj.endo_states is None or test_traj.endo_states is None:
        return None, None, train_codes, test_codes
    table = None if env is None else ground_truth_of(env).transition_table
    held_out = evaluate_codes(
        train_codes,
        train_traj.endo_states,
        test_codes,
        test_traj.endo_states,
        test_traj.actions,
        table,
        test_traj.horizon > 0,
    )
    on_train = evaluate_codes(
        train_codes,
        train_traj.endo_states,
        train_codes,
        train_traj.endo_states,
        train_traj.actions,
        table,
        train_traj.horizon > 0,
    )
    return held_out, on_train, train_codes, test_codes


def collect_runs(
    env_id: str,
    env_kwargs: dict[str, Any],
    samples: int,
    eval_samples: int,
    seed: int,
    progress: bool = True,
    reseed: bool = True,
) -> tuple[gym.Env, Trajectory, Trajectory]:
    """The env, a random-policy training trajectory of ``samples`` steps, and a held-out
    one of ``eval_samples`` steps from another seed (fresh exogenous noise); ``reseed``:
    see :func:`~acstate_wrapper.data.collect_random`."""
    env = make_env(env_id, env_kwargs)
    trajectory = collect_random(env, samples, seed=seed, progress=progress, reseed=reseed)
    held_out = collect_random(
        make_env(env_id, env_kwargs),
        eval_samples,
        seed=seed + HELD_OUT_SEED_OFFSET,
        progress=progress,
        reseed=reseed,
    )
    return env, trajectory, held_out


def markov_summary(
    model: ACStateModel,
    train_traj: Trajectory,
    test_traj: Trajectory,
    train_codes: np.ndarray,
    test_codes: np.ndarray,
) -> dict[str, Any]:
    """Whether the codes' latent MDP looks Markov on held-out data (no ground truth used):
    the held-out transitions against the forward model counted on the training codes,
    and whether the step before predicts them better than the training codes' counted
    MDP does, with a message that suggests ``--objective acdf`` where codes merge states
    and more varied data where they change at random."""
    forward = LatentMDP.from_codes(
        train_codes,
        train_traj.actions,
        model.n_codes,
        train_traj.n_actions,
        valid=train_traj.horizon > 0,  # no move across a reset
    ).transition_probs()
    found = markov_check(
        test_codes,
        test_traj.actions,
        model.n_codes,
        test_traj.n_actions,
        forward_probs=forward,
        valid=test_traj.horizon > 0,
        fitted=CodedSteps.along(train_codes, train_traj.actions, train_traj.horizon > 0),
    )
    return {**dataclasses.asdict(found), "message": found.message()}


def categorical_exo_figures(
    train_traj: Trajectory, test_traj: Trajectory, train_codes: np.ndarray, test_codes: np.ndarray
) -> dict[str, float]:
    """The exo-noise figures where both runs record one categorical exogenous value a
    step (structured exogenous states, such as NineMaze's positions, have none)."""
    exo = (train_traj.exo_states, test_traj.exo_states)
    if any(e is None or e.ndim != 1 or e.dtype.kind not in "iu" for e in exo):
        return {}
    return exo_noise_figures(train_codes, exo[0], test_codes, exo[1])


def codebook_record(result: TrainResult) -> dict[str, Any]:
    """The codebook's size and what the final merge test and the lumpability step did,
    for the report."""
    merge, lumpability = result.merge, result.lumpability
    return {
        "size": result.codebook_size,
        "codes_before_merge": None if merge is None else merge.codes_before,
        "codes_after_merge": None if merge is None else merge.codes_after,
        "merge_bound_reached": None if merge is None else merge.bound_reached,
        "codes_after_lumpability": None if lumpability is None else lumpability.codes_after,
        "fringe_codes_joined": None if lumpability is None else lumpability.fringe_joined,
    }


def encoder_record(result: TrainResult) -> dict[str, Any]:
    """The encoder trained and, where the data chose it, where the action acts per tile."""
    config = result.model.config
    record: dict[str, Any] = {"kind": encoder_kind(config.obs_shape, config.encoder)}
    if result.tile_check is not None:
        record["action_dependent_per_tile"] = list(result.tile_check.dependent)
    return record


def inputs_record(result: TrainResult) -> dict[str, float]:
    """How the encoder's inputs were weighed (empty where they were not), for the report."""
    dependence = result.action_dependence
    if dependence is None:
        return {}
    return {
        "action_dependent_share": dependence.dependent_share,
        "critical_f": dependence.critical,
        "largest_f": float(dependence.statistic.max()),
    }


def seed_agreement(
    result: TrainResult,
    trajectory: Trajectory,
    held_out: Trajectory,
    held_out_codes: np.ndarray,
    config: TrainConfig,
    observation_space: gym.spaces.Space | None,
    agreement_seeds: int,
) -> TrainDiagnosis:
    """``result``'s diagnosis with the least adjusted Rand index between its held-out codes
    and those of ``agreement_seeds - 1`` models trained on the same data with the next
    seeds (their own warnings are left out); warns if the seeds disagree."""
    scores = []
    for offset in range(1, agreement_seeds):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DiscoveryWarning)
            warnings.simplefilter("ignore", MemorisationWarning)
            config_twin = replace(config, seed=config.seed + offset)
            twin = train(trajectory, config_twin, observation_space, progress=False)
        scores.append(adjusted_rand_index(held_out_codes, twin.model.encode(held_out.observations)))
    diagnosis = replace(result.diagnosis, seed_agreement=min(scores))
    if "seeds" in diagnosis.problems_by_kind:
        warnings.warn(DiscoveryWarning(diagnosis.problems_by_kind["seeds"]), stacklevel=3)
    return diagnosis


def dataset_runs(
    dataset: str | Path,
    env_id: str | None,
    env_kwargs: dict[str, Any],
    held_out_fraction: float = 0.2,
) -> tuple[gym.Env | None, Trajectory, Trajectory]:
    """The env (``env_id``'s, else the one the dataset recorded, else None), and a
    Minari dataset split in time: the earlier part for training, the last
    ``held_out_fraction`` held out (no pair crosses the cut)."""
    from acstate_wrapper.minari_io import load_minari, trajectory_from_minari

    data = load_minari(dataset)
    trajectory, held_out = trajectory_from_minari(data).split(held_out_fraction)
    if env_id:
        return make_env(env_id, env_kwargs), trajectory, held_out
    try:
        return data.recover_environment(), trajectory, held_out
    except (ValueError, gym.error.Error, AttributeError, TypeError):
        return None, trajectory, held_out  # no env recorded: train and save, no dynamics


def discover(
    env_id: str,
    samples: int = 3000,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    config: TrainConfig | None = None,
    out: str | Path | None = None,
    eval_samples: int = 3000,
    progress: bool = True,
    objective: str | None = None,
    dataset: str | Path | None = None,
    callbacks: Sequence[RecordCallback] = (),
    agreement_seeds: int = 1,
    reseed: bool = True,
) -> tuple[ACStateModel, DiscoveryReport]:
    """Collect, train and evaluate on a fresh held-out trajectory; write results to ``out``.

    ``dataset`` (a local Minari dataset id or folder) replaces collection: the encoder
    trains on its earlier part and is scored on its last fifth (where its ``infos`` hold
    ``endo_state``); ``env_id`` may then be empty (the dataset's recorded env is used
    for the true dynamics, if any).

    ``objective`` (a name from :data:`~acstate_wrapper.training.objectives.OBJECTIVES`) overrides
    ``config.objective``; the baselines train the same encoder and bottleneck.
    ``callbacks`` receive each validation record of the training (see
    :func:`~acstate_wrapper.training.trainer.train`).

    ``agreement_seeds=2`` (or more) trains one more model per extra seed on the same data
    and reports, in the diagnosis, the least adjusted Rand index between their held-out
    codes and the first model's (``seed_agreement``); it costs those trainings.

    ``reseed=False`` collects each run under its one seed (see
    :func:`~acstate_wrapper.data.collect_random`): for an env whose controllable layout
    follows the reset seed.
    """
    agreement_seeds = check_int(agreement_seeds, "agreement_seeds", 1)
    env_kwargs = dict(env_kwargs or {})
    config = config or TrainConfig(seed=seed)
    config = replace(config, objective=objective or config.objective)
    get_objective(config.objective)  # an unknown name fails before collecting
    timings: dict[str, float] = {}
    start = time.perf_counter()
    if dataset is None:
        env, trajectory, held_out = collect_runs(
            env_id, env_kwargs, samples, eval_samples, seed, progress, reseed
        )
    else:
        env, trajectory, held_out = dataset_runs(dataset, env_id, env_kwargs)
        samples = len(trajectory)
    timings["collect"] = time.perf_counter() - start
    start = time.perf_counter()
    space = None if env is None else env.observation_space
    result = train(trajectory, config, space, progress=progress, callbacks=callbacks)
    timings["train"] = time.perf_counter() - start
    start = time.perf_counter()
    metrics, train_metrics, train_codes, test_codes = score(result.model, trajectory, held_out, env)
    timings["evaluate"] = time.perf_counter() - start
    diagnosis = result.diagnosis
    if agreement_seeds > 1:
        start = time.perf_counter()
        diagnosis = seed_agreement(
            result, trajectory, held_out, test_codes, config, space, agreement_seeds
        )
        timings["seeds"] = time.perf_counter() - start
    report = DiscoveryReport(
        env_id=env_id,
        env_kwargs=env_kwargs,
        samples=samples,
        seed=seed,
        reseed=reseed and dataset is None,
        objective=config.objective,
        metrics=metrics,
        train_metrics=train_metrics,
        timings=timings,
        best_step=result.best_step,
        memorised=result.memorised,
        history=result.history,
        run=run_record(config),
        exo=categorical_exo_figures(trajectory, held_out, train_codes, test_codes),
        codebook=codebook_record(result),
        warm_up_restarted_at=result.restarted_at,
        encoder=encoder_record(result),
        inputs=inputs_record(result),
        diagnosis={
            **({} if diagnosis is None else diagnosis.as_dict()),
            "markov": markov_summary(result.model, trajectory, held_out, train_codes, test_codes),
        },
    )
    if out is not None:
        write_outputs(
            Path(out), result.model, report, env, trajectory, held_out, train_codes, test_codes
        )
    return result.model, report


@writes_folder(owned=RUN_OUTPUTS)
def write_outputs(
    out: Path,
    model: ACStateModel,
    report: DiscoveryReport,
    env: gym.Env | None,
    train_traj: Trajectory,
    test_traj: Trajectory,
    train_codes: np.ndarray,
    test_codes: np.ndarray,
) -> None:
    """Encoder folder, metrics.json, report.md and PNG plots under ``out``, written
    atomically (staged beside ``out``, then swapped in whole: see ``writes_folder``)."""
    save_model(
        model,
        out / "encoder",
        extra={
            "env_id": report.env_id,
            "env_kwargs": report.env_kwargs,
            "objective": report.objective,
            "samples": report.samples,
            "seed": report.seed,
            "run": report.run,
        },
    )
    (out / "metrics.json").write_text(json.dumps(report.as_dict(), indent=2))
    if test_traj.endo_states is None or train_traj.endo_states is None:
        (out / "report.md").write_text(discovery_markdown(report, 0))
        return
    truth = ground_truth_of(env) if env is not None else GroundTruth()
    n_endo = truth.num_states or int(test_traj.endo_states.max()) + 1
    counts = cooccurrence(test_traj.endo_states, test_codes, n_endo, model.n_codes)
    plot_cooccurrence(counts, out / "cooccurrence.png", f"{report.env_id}: held-out co-occurrence")
    figures = ["cooccurrence.png"]
    if truth.cells is not None and truth.grid_shape is not None:
        modal = counts.argmax(axis=1)
        modal[counts.sum(axis=1) == 0] = -1
        plot_code_map(
            truth.cells,
            modal,
            truth.grid_shape,
            out / "code_map.png",
            f"{report.env_id}: code of each cell",
        )
        figures.append("code_map.png")
    mapping = code_to_endo(train_codes, train_traj.endo_states)
    mapped = int((mapping >= 0).sum())
    (out / "report.md").write_text(discovery_markdown(report, mapped, figures))
