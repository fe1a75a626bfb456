"""Planned exploration with the encoder being learned (the paper's Algorithm 2).

A random walk in a maze with reset actions almost never leaves the first room. AC-State
with a planning policy does: it fits the encoder on the data so far, builds the latent
MDP of its codes, and collects more data with goal-seeking trajectories towards rarely
visited codes, refitting as the data grows.

* :class:`~acstate_wrapper.planning.goal_seeker.GoalSeeker` is the policy. Each
  goal-seeking trajectory picks a goal among the codes reachable from the current one
  with probability proportional to ``1 / visits``, follows closed-loop plans towards it
  (re-planned every step) and takes **exactly one** uniformly random action, at a random
  step before the goal can be reached. Only that action is a multi-step inverse target,
  and its horizon ``k`` is bounded by the steps left in its trajectory (the actions
  after it all serve the same goal).
* :func:`explore` runs the loop: ``initial_random`` uniformly random steps, then blocks
  of ``refit_every`` goal-seeking steps, each after a refit of the encoder (warm-started
  weights, a fresh codebook so that new states get new codes). After the budget, a
  held-out block of ``eval_samples`` more steps, never trained on, gives the metrics.
  Where an episode ends (a goal, a hole, a time limit), the env is reset and the plan
  under way ends with it: no training pair and no counted move crosses the reset.
* :func:`~acstate_wrapper.jobs.planning_trials.planning_success` measures what the
  learned graph is worth: start and goal cells at random, plan in the graph, execute in the env.

Two pitfalls of the official code are avoided by construction: horizons come from each
step's own trajectory (``Trajectory.horizon``), never from an episode counter that can
silently make every ``k`` equal to 1, and every random draw comes from generators owned
here (the global NumPy and torch generators are never re-seeded while planning).
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from acstate_wrapper.data import (
    Trajectory,
    TrajectoryRecorder,
    check_box_observations,
    discrete_action_count,
    segment_horizon,
)
from acstate_wrapper.ground_truth import GroundTruth, ground_truth_of
from acstate_wrapper.jobs.planning_trials import PlanningResult, planning_success
from acstate_wrapper.jobs.reports import ExploreProgress, ExploreReport, exploration_markdown
from acstate_wrapper.metrics import (
    DiscoveryMetrics,
    evaluate_codes,
)
from acstate_wrapper.nn.code_memo import CodeMemo
from acstate_wrapper.nn.model import ACStateModel
from acstate_wrapper.planning.goal_seeker import RANDOM_STEPS, GoalSeeker
from acstate_wrapper.planning.latent_mdp import LatentMDP
from acstate_wrapper.planning.planner import Planner
from acstate_wrapper.run_folder import RUN_OUTPUTS, writes_folder
from acstate_wrapper.training.trainer import (
    DiscoveryWarning,
    MemorisationWarning,
    RecordCallback,
    TrainConfig,
    train,
)

POLICIES = ("planner", "random")


@dataclass(frozen=True)
class ExploreConfig:
    """Settings of :func:`explore` (defaults: the paper's reset-maze experiment).

    Attributes:
        samples: environment steps of exploration (the training data).
        policy: ``"planner"`` (Algorithm 2) or ``"random"`` (uniform actions throughout,
            for comparison; fitted once, at the end).
        initial_random: uniformly random steps before the first fit.
        refit_every: goal-seeking steps between refits of the encoder.
        max_refit_every: the longest interval between refits: the interval doubles
            after each refit that found no new code, and returns to ``refit_every``
            when one does.
        refit_steps: gradient steps of each warm-started refit (the first fit uses
            ``train.steps``).
        eval_samples: held-out steps collected after the budget with the final encoder.
        random_step: where each goal-seeking trajectory takes its random action
            (see :class:`~acstate_wrapper.planning.goal_seeker.GoalSeeker`).
        planner_samples: sampled graphs per Monte Carlo plan.
        min_prob: the planner ignores successors rarer than this (see
            :class:`~acstate_wrapper.planning.planner.Planner`).
        seed: seeds the env, the policy and the training.
        train: training settings for each fit (validation on five time blocks, so the
            newest, least explored data is also trained on).
    """

    samples: int = 25_000
    policy: str = "planner"
    initial_random: int = 2_000
    refit_every: int = 1_000
    max_refit_every: int = 8_000
    refit_steps: int = 500
    eval_samples: int = 3_000
    random_step: str = "first"
    planner_samples: int = 16
    min_prob: float = 0.0
    seed: int = 0
    train: TrainConfig = field(default_factory=lambda: TrainConfig(steps=2_000, val_blocks=5))

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise ValueError(f"policy must be one of {POLICIES}, got {self.policy!r}")
        if self.random_step not in RANDOM_STEPS:
            raise ValueError(f"random_step must be one of {RANDOM_STEPS}, got {self.random_step!r}")
        for name in ("samples", "initial_random", "refit_every", "refit_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.initial_random > self.samples:
            raise ValueError(
                f"initial_random ({self.initial_random}) must not exceed samples ({self.samples})"
            )
        if self.eval_samples < 0:
            raise ValueError(f"eval_samples must be >= 0, got {self.eval_samples}")
        from exo_envs.validation import check_float, check_int

        check_int(self.max_refit_every, "max_refit_every", low=self.refit_every)
        check_int(self.planner_samples, "planner_samples", low=1)
        check_int(self.seed, "seed", low=0)
        check_float(self.min_prob, "min_prob", 0.0, 1.0)
        if not isinstance(self.train, TrainConfig):
            raise TypeError(f"train must be a TrainConfig, got {type(self.train).__name__}")


def explore(
    env: gym.Env,
    config: ExploreConfig | None = None,
    progress: bool = True,
    env_id: str = "",
    env_kwargs: dict[str, Any] | None = None,
    callbacks: Sequence[RecordCallback] = (),
) -> tuple[ACStateModel, LatentMDP, Trajectory, ExploreReport]:
    """Explore ``env`` with Algorithm 2 (or a random policy); see the module docstring.

    ``callbacks`` are called after each fit with its progress row (``samples``,
    ``states_explored``, ``codes_used``; see :class:`ExploreProgress`).

    Returns:
        The final encoder, the latent MDP of its codes over the whole run, the
        trajectory (exploration budget plus held-out block) and the report.
    """
    config = config or ExploreConfig()
    n_actions = discrete_action_count(env.action_space, "exploration")
    check_box_observations(env.observation_space, "exploration")
    timings = {"collect": 0.0, "train": 0.0}
    rng = np.random.default_rng(np.random.SeedSequence(config.seed).spawn(1)[0])
    obs, info = env.reset(seed=config.seed)
    recorder = TrajectoryRecorder(obs, info, config.samples + config.eval_samples, n_actions)
    bar = tqdm(total=config.samples, desc=f"exploring ({config.policy})", disable=not progress)

    model: ACStateModel | None = None
    progress_rows: list[ExploreProgress] = []
    first = config.initial_random if config.policy == "planner" else config.samples
    _random_block(env, recorder, rng, first, timings)
    bar.update(first)
    interval = config.refit_every
    while True:
        start = time.perf_counter()
        model = _fit(recorder.trajectory(), config, env.observation_space, model)
        timings["train"] += time.perf_counter() - start
        mdp = _latent_mdp(model, recorder)
        progress_rows.append(
            ExploreProgress(recorder.t, _states_seen(recorder), len(mdp.seen_codes()))
        )
        bar.set_postfix(states=progress_rows[-1].states_explored, codes=len(mdp.seen_codes()))
        for callback in callbacks:
            callback(asdict(progress_rows[-1]))
        if recorder.t >= config.samples:
            break
        interval = _next_interval(interval, progress_rows, config)
        block = min(interval, config.samples - recorder.t)
        _seek_block(env, recorder, model, mdp, config, rng, block, timings)
        bar.update(block)
    bar.close()
    assert model is not None
    explored = recorder.trajectory()
    truth = ground_truth_of(env)
    num_states = truth.num_states or 0
    visits = (
        np.bincount(explored.endo_states, minlength=num_states)
        if (explored.endo_states is not None)
        else np.zeros(0, np.int64)
    )
    metrics = None
    if config.eval_samples:  # the held-out block follows the same policy
        if config.policy == "planner":
            _seek_block(env, recorder, model, mdp, config, rng, config.eval_samples, timings)
        else:
            _random_block(env, recorder, rng, config.eval_samples, timings)
        metrics = _held_out_metrics(model, recorder, config.samples, truth.transition_table)
    report = ExploreReport(
        env_id=env_id,
        env_kwargs=dict(env_kwargs or {}),
        config={
            **{k: v for k, v in asdict(config).items() if k != "train"},
            "train_steps": config.train.steps,
        },
        states_explored=int((visits > 0).sum()),
        num_states=num_states,
        progress=progress_rows,
        explored_curve=_explored_curve(explored.endo_states, config.samples),
        metrics=metrics,
        timings=timings,
        visits=visits.tolist(),
    )
    return model, mdp, recorder.trajectory(), report


def _next_interval(interval: int, rows: list[ExploreProgress], config: ExploreConfig) -> int:
    """Steps until the next refit: ``refit_every`` while refits find new codes; doubled
    (up to ``max_refit_every``) after each refit that found none, since refitting a
    model that has stopped changing only costs time."""
    if len(rows) > 1 and rows[-1].codes_used <= rows[-2].codes_used:
        return min(2 * interval, config.max_refit_every)
    return config.refit_every


def _random_block(
    env: gym.Env, recorder: TrajectoryRecorder, rng: np.random.Generator, n: int, timings: dict
) -> None:
    """``n`` uniformly random steps; their horizons end with the block or their episode."""
    start = time.perf_counter()
    for _ in range(n):
        _step(env, recorder, int(rng.integers(recorder.n_actions)), True)
    first = recorder.t - n
    recorder.horizon[first : recorder.t] = segment_horizon(recorder.starts[first : recorder.t + 1])
    timings["collect"] += time.perf_counter() - start


def _step(env: gym.Env, recorder: TrajectoryRecorder, action: int, is_random: bool) -> bool:
    """Take ``action``; where it ends the episode, record the next one's first
    observation instead (marked as a start: no pair, no counted move crosses it) and
    return True."""
    obs, _, terminated, truncated, info = env.step(action)
    ended = terminated or truncated
    if ended:
        obs, info = env.reset()  # the env's own generator goes on: deterministic
    recorder.add(action, is_random, obs, info, episode_start=ended)
    return ended


def _fit(
    trajectory: Trajectory,
    config: ExploreConfig,
    observation_space: gym.Space,
    model: ACStateModel | None,
) -> ACStateModel:
    train_config = replace(config.train, seed=config.seed)
    if model is not None:
        # warm start: keep the weights, start a fresh codebook so new states get codes
        model.quantizer.reset()
        train_config = replace(train_config, steps=config.refit_steps)
    with warnings.catch_warnings():
        # the newest block holds states the older data lacks: a gap between training and
        # validation loss is expected while exploring, not a sign of memorisation
        warnings.simplefilter("ignore", MemorisationWarning)
        warnings.simplefilter("ignore", DiscoveryWarning)  # early refits see little data
        result = train(trajectory, train_config, observation_space, progress=False, model=model)
    return result.model


def _latent_mdp(model: ACStateModel, recorder: TrajectoryRecorder) -> LatentMDP:
    codes = model.encode(recorder.observations[: recorder.t + 1])
    return LatentMDP.from_codes(
        codes,
        recorder.actions[: recorder.t],
        model.n_codes,
        recorder.n_actions,
        valid=~recorder.starts[1 : recorder.t + 1],
    )


def _seek_block(
    env: gym.Env,
    recorder: TrajectoryRecorder,
    model: ACStateModel,
    mdp: LatentMDP,
    config: ExploreConfig,
    rng: np.random.Generator,
    n: int,
    timings: dict[str, float],
) -> None:
    """``n`` goal-seeking steps, extending ``mdp`` online and marking the random steps."""
    start = time.perf_counter()
    planner = Planner(mdp, n_samples=config.planner_samples, min_prob=config.min_prob, rng=rng)
    seeker = GoalSeeker(mdp, planner, rng, config.random_step)
    memo = CodeMemo(model.eval())  # frozen until the next refit: codes repeat
    first = recorder.t
    code = int(memo.encode(recorder.observations[first : first + 1])[0])
    for t in range(first, first + n):
        action, is_random = seeker.act(t, code)
        ended = _step(env, recorder, action, is_random)
        next_code = int(memo.encode(recorder.observations[t + 1 : t + 2])[0])
        if ended:  # the plan ends with its episode; the next one starts afresh
            seeker.close(t)
        else:
            seeker.record(code, action, next_code)
        code = next_code
    seeker.close(first + n)
    for step, end in seeker.segments:
        recorder.horizon[step] = end - step
    timings["collect"] += time.perf_counter() - start


def _states_seen(recorder: TrajectoryRecorder) -> int:
    endo = recorder.endo[: recorder.t + 1]
    return len(np.unique(endo[endo >= 0]))


def _explored_curve(
    endo: np.ndarray | None, samples: int, points: int = 50
) -> list[tuple[int, int]]:
    """``(steps, distinct ground states visited by then)`` at ``points`` even steps."""
    if endo is None:
        return []
    _, first_visit = np.unique(endo, return_index=True)
    steps = np.linspace(samples / points, samples, points).astype(np.int64)
    reached = np.searchsorted(np.sort(first_visit), steps, side="right")
    return [(int(n), int(r)) for n, r in zip(steps, reached, strict=True)]


def _held_out_metrics(
    model: ACStateModel, recorder: TrajectoryRecorder, cut: int, table: np.ndarray | None
) -> DiscoveryMetrics | None:
    """Metrics on the block after ``cut``, codes mapped to states on the block before."""
    explored, held_out = recorder.trajectory(0, cut), recorder.trajectory(cut)
    if explored.endo_states is None or held_out.endo_states is None:
        return None
    return evaluate_codes(
        model.encode(explored.observations),
        explored.endo_states,
        model.encode(held_out.observations),
        held_out.endo_states,
        held_out.actions,
        table,
        ~recorder.starts[cut + 1 : recorder.t + 1],
    )


def visit_grid(truth: GroundTruth, visits: np.ndarray) -> np.ndarray:
    """Visit counts laid out on the env's cell grid (NaN off the states), for heat maps."""
    assert truth.cells is not None and truth.grid_shape is not None
    grid = np.full(truth.grid_shape, np.nan)
    grid[truth.cells[:, 0], truth.cells[:, 1]] = visits[: len(truth.cells)]
    return grid


def run_exploration(
    env_id: str,
    env_kwargs: dict[str, Any] | None = None,
    config: ExploreConfig | None = None,
    out: str | Path | None = None,
    planning_trials: int = 0,
    progress: bool = True,
    callbacks: Sequence[RecordCallback] = (),
) -> tuple[ExploreReport, PlanningResult | None]:
    """The job behind ``acstate explore``: explore, compare with a random walk of the same
    length, optionally measure planning success, and write the results to ``out``.

    ``out`` receives the encoder, ``explore.json``, ``report.md``, the states explored
    over time (``explored.png``) and, for mazes, visitation heat maps of the random and
    the chosen policy side by side (``visitation.png``). ``callbacks``: see :func:`explore`.
    """
    from acstate_wrapper.data import collect_random
    from acstate_wrapper.jobs.discover import make_env

    config = config or ExploreConfig()
    env_kwargs = dict(env_kwargs or {})
    env = make_env(env_id, env_kwargs)
    model, mdp, trajectory, report = explore(env, config, progress, env_id, env_kwargs, callbacks)
    planning = None
    if planning_trials:
        planning = planning_success(
            env, model, mdp, trajectory, planning_trials, seed=config.seed, progress=progress
        )
    walk = collect_random(make_env(env_id, env_kwargs), config.samples, config.seed, progress)
    if out is not None:
        _write_outputs(Path(out), env, model, report, planning, walk)
    return report, planning


@writes_folder(owned=RUN_OUTPUTS)  # staged, then swapped in whole
def _write_outputs(
    out: Path,
    env: gym.Env,
    model: ACStateModel,
    report: ExploreReport,
    planning: PlanningResult | None,
    walk: Trajectory,
) -> None:
    from acstate_wrapper.checkpoint import save_model
    from acstate_wrapper.jobs.plots import plot_exploration, plot_visitation

    save_model(
        model, out / "encoder", extra={"env_id": report.env_id, "env_kwargs": report.env_kwargs}
    )
    data = report.as_dict()
    data["planning"] = (
        None if planning is None else {**asdict(planning), "success_rate": planning.success_rate}
    )
    random_curve = _explored_curve(walk.endo_states, len(walk))
    data["random_walk_curve"] = random_curve
    (out / "explore.json").write_text(json.dumps(data, indent=2))
    policy = report.config["policy"]
    curves = {f"{policy} policy": report.explored_curve, "random walk": random_curve}
    plot_exploration(curves, report.num_states, out / "explored.png", report.env_id)
    figures = ["explored.png"]
    truth = ground_truth_of(env)
    if truth.cells is not None and walk.endo_states is not None:
        random_visits = np.bincount(walk.endo_states, minlength=report.num_states)
        maps = {
            "random walk": visit_grid(truth, random_visits),
            f"{policy} policy": visit_grid(truth, np.asarray(report.visits)),
        }
        plot_visitation(maps, out / "visitation.png", f"{report.env_id}: state visitation")
        figures.append("visitation.png")
    (out / "report.md").write_text(exploration_markdown(report, planning, random_curve, figures))
