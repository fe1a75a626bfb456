"""The end-to-end discovery job behind ``acstate discover`` and ``acstate evaluate``.

Collect one long random-policy trajectory, train an encoder on it, then score the codes
on a *fresh* trajectory from a different seed (held out in time and in exogenous noise)
against the env's ground truth, and write the encoder, ``metrics.json``, a Markdown
report and plots.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from acstate_wrapper.checkpoint import save_model
from acstate_wrapper.data import Trajectory, collect_random
from acstate_wrapper.jobs.plots import plot_code_map, plot_cooccurrence
from acstate_wrapper.metrics import (
    DiscoveryMetrics,
    code_to_ground,
    cooccurrence,
    evaluate_codes,
)
from acstate_wrapper.nn.model import ACStateModel
from acstate_wrapper.run_folder import RUN_OUTPUTS, writes_folder
from acstate_wrapper.training.objectives import get_objective
from acstate_wrapper.training.trainer import TrainConfig, train

HELD_OUT_SEED_OFFSET = 10_000


@dataclass
class DiscoveryReport:
    """What a discovery run measured, with the time each phase took (seconds)."""

    env_id: str
    env_kwargs: dict[str, Any]
    samples: int
    seed: int
    metrics: DiscoveryMetrics
    train_metrics: DiscoveryMetrics
    timings: dict[str, float]
    best_step: int
    memorised: bool
    objective: str = "acstate"
    history: list[dict[str, float]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["metrics"], data["train_metrics"] = (
            self.metrics.as_dict(),
            self.train_metrics.as_dict(),
        )
        return data

    def table(self) -> str:
        """A short Markdown table of the held-out figures."""
        m = self.metrics
        rows = [
            ("ground-state accuracy (held-out)", f"{100 * m.accuracy:.2f}%"),
            ("reverse purity (held-out)", f"{100 * m.reverse_purity:.2f}%"),
            ("state parsimony", f"{m.parsimony:.3f}"),
            ("dynamics difference error", f"{m.dynamics_error:.2f}%"),
            ("states explored / codes used", f"{m.states_explored} / {m.codes_used}"),
            ("wall-clock (collect + train + evaluate)", f"{sum(self.timings.values()):.1f} s"),
        ]
        lines = ["| metric | value |", "| --- | --- |"]
        lines += [f"| {name} | {value} |" for name, value in rows]
        return "\n".join(lines)


def make_env(env_id: str, env_kwargs: dict[str, Any]) -> gym.Env:
    """``gym.make`` with a clear error for unknown ids."""
    import exo_envs  # noqa: F401  (registers the ExoEnvs/ ids)

    try:
        return gym.make(env_id, **env_kwargs)
    except gym.error.Error as error:
        known = ", ".join(sorted(i for i in gym.registry if i.startswith("ExoEnvs/")))
        raise ValueError(
            f"cannot make {env_id!r} ({error}); registered ExoEnvs ids: {known}"
        ) from None


def score(
    model: ACStateModel, train_traj: Trajectory, test_traj: Trajectory, env: gym.Env
) -> tuple[DiscoveryMetrics, DiscoveryMetrics, np.ndarray, np.ndarray]:
    """Held-out and training metrics, plus the codes of both trajectories."""
    if train_traj.endo_states is None or test_traj.endo_states is None:
        raise ValueError(
            "metrics need ground truth: the env must report info['endo_state'] (every "
            "exo_envs environment does)"
        )
    train_codes, test_codes = (
        model.encode(train_traj.observations),
        model.encode(test_traj.observations),
    )
    true_next = getattr(env.unwrapped, "endo_transition_table", None)
    table = true_next() if callable(true_next) else None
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
) -> tuple[gym.Env, Trajectory, Trajectory]:
    """The env, a random-policy training trajectory of ``samples`` steps, and a held-out
    one of ``eval_samples`` steps from another seed (fresh exogenous noise)."""
    env = make_env(env_id, env_kwargs)
    trajectory = collect_random(env, samples, seed=seed, progress=progress)
    held_out = collect_random(
        make_env(env_id, env_kwargs),
        eval_samples,
        seed=seed + HELD_OUT_SEED_OFFSET,
        progress=progress,
    )
    return env, trajectory, held_out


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
) -> tuple[ACStateModel, DiscoveryReport]:
    """Collect, train and evaluate on a fresh held-out trajectory; write results to ``out``.

    ``objective`` (a name from :data:`~acstate_wrapper.training.objectives.OBJECTIVES`) overrides
    ``config.objective``; the baselines train the same encoder and bottleneck.
    """
    env_kwargs = dict(env_kwargs or {})
    config = config or TrainConfig(seed=seed)
    config = replace(config, objective=objective or config.objective)
    get_objective(config.objective)  # an unknown name fails before collecting
    timings: dict[str, float] = {}
    start = time.perf_counter()
    env, trajectory, held_out = collect_runs(
        env_id, env_kwargs, samples, eval_samples, seed, progress
    )
    timings["collect"] = time.perf_counter() - start
    start = time.perf_counter()
    result = train(trajectory, config, env.observation_space, progress=progress)
    timings["train"] = time.perf_counter() - start
    start = time.perf_counter()
    metrics, train_metrics, train_codes, test_codes = score(result.model, trajectory, held_out, env)
    timings["evaluate"] = time.perf_counter() - start
    report = DiscoveryReport(
        env_id=env_id,
        env_kwargs=env_kwargs,
        samples=samples,
        seed=seed,
        objective=config.objective,
        metrics=metrics,
        train_metrics=train_metrics,
        timings=timings,
        best_step=result.best_step,
        memorised=result.memorised,
        history=result.history,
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
    env: gym.Env,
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
        },
    )
    (out / "metrics.json").write_text(json.dumps(report.as_dict(), indent=2))
    assert test_traj.endo_states is not None and train_traj.endo_states is not None
    n_ground = getattr(env.unwrapped, "num_endo_states", int(test_traj.endo_states.max()) + 1)
    counts = cooccurrence(test_traj.endo_states, test_codes, n_ground, model.n_codes)
    plot_cooccurrence(counts, out / "cooccurrence.png", f"{report.env_id}: held-out co-occurrence")
    figures = ["cooccurrence.png"]
    cell_of = getattr(env.unwrapped, "cell_of", None)
    layouts = getattr(env.unwrapped, "layouts", None)
    if callable(cell_of) and layouts:
        cells = np.array([cell_of(s) for s in range(n_ground)])
        modal = counts.argmax(axis=1)
        modal[counts.sum(axis=1) == 0] = -1
        plot_code_map(
            cells,
            modal,
            layouts[0].shape,
            out / "code_map.png",
            f"{report.env_id}: code of each cell",
        )
        figures.append("code_map.png")
    mapping = code_to_ground(train_codes, train_traj.endo_states)
    lines = [
        f"# Latent-state discovery on `{report.env_id}`, objective `{report.objective}`",
        "",
        f"kwargs `{json.dumps(report.env_kwargs)}`, {report.samples} random-policy samples, seed "
        f"{report.seed}; metrics on a fresh held-out trajectory of {report.metrics.steps} steps.",
        "",
        report.table(),
        "",
        f"Training-block accuracy {100 * report.train_metrics.accuracy:.2f}% (for comparison); "
        f"best checkpoint at step {report.best_step}; memorisation warning: {report.memorised}; "
        f"{int((mapping >= 0).sum())} codes mapped to states.",
        "",
        *[f"![{name}]({name})" for name in figures],
        "",
    ]
    (out / "report.md").write_text("\n".join(lines))
