"""Planned exploration with the encoder being learned (the paper's Algorithm 2).

A random walk in a maze with reset actions almost never leaves the first room. AC-State
with a planning policy does: it fits the encoder on the data so far, builds the latent
MDP of its codes, and collects more data with goal-seeking trajectories towards rarely
visited codes, refitting as the data grows.

* :class:`GoalSeeker` is the policy. Each goal-seeking trajectory picks a goal among the
  codes reachable from the current one with probability proportional to ``1 / visits``,
  follows closed-loop plans towards it (re-planned every step) and takes **exactly one**
  uniformly random action, at a random step before the goal can be reached. Only that
  action is a multi-step inverse target, and its horizon ``k`` is bounded by the steps
  left in its trajectory (the actions after it all serve the same goal).
* :func:`explore` runs the loop: ``initial_random`` uniformly random steps, then blocks
  of ``refit_every`` goal-seeking steps, each after a refit of the encoder (warm-started
  weights, a fresh codebook so that new states get new codes). After the budget, a
  held-out block of ``eval_samples`` more steps, never trained on, gives the metrics.
* :func:`planning_success` measures what the learned graph is worth: start and goal
  cells at random, plan in the graph, execute in the env.

Two pitfalls of the official code are avoided by construction: horizons come from each
step's own trajectory (``Trajectory.horizon``), never from an episode counter that can
silently make every ``k`` equal to 1, and every random draw comes from generators owned
here (the global NumPy and torch generators are never re-seeded while planning).
"""

from __future__ import annotations

import json
import math
import time
import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from acstate_wrapper.data import Trajectory
from acstate_wrapper.metrics import (
    DiscoveryMetrics,
    code_to_ground,
    cooccurrence,
    evaluate_codes,
)
from acstate_wrapper.nn.code_memo import CodeMemo
from acstate_wrapper.nn.model import ACStateModel
from acstate_wrapper.planning.latent_mdp import LatentMDP
from acstate_wrapper.planning.planner import Planner, sample_goal
from acstate_wrapper.run_folder import RUN_OUTPUTS, writes_folder
from acstate_wrapper.training.trainer import MemorisationWarning, TrainConfig, train

POLICIES = ("planner", "random")
RANDOM_STEPS = ("first", "uniform")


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
            (see :class:`GoalSeeker`).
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


class GoalSeeker:
    """The planning policy of Algorithm 2 over a latent MDP that grows as it acts.

    ``random_step`` says where the random action goes: ``"first"`` (the paper: the
    first step of each trajectory) or ``"uniform"`` (a uniformly random step up to the
    goal). With resets a third of all actions, ``"first"`` explores faster: on
    ResetMaze-v0 with ground-truth codes it saw 48 and 59 of the 68 states in 3,000
    steps (seeds 0, 1) against 42 and 44, and all 68 by 10,000 against 64 and 66.

    Call :meth:`act` with the step index and the current code for an action, then
    :meth:`record` with the code reached. Each goal-seeking trajectory has exactly one
    uniformly random action; :attr:`segments` lists ``(random_step, end)`` of the
    finished ones, ``end`` being the index of the trajectory's last observation (the
    random step's horizon is ``end - random_step``).

    Example:
        >>> mdp = LatentMDP(3, 2)
        >>> seeker = GoalSeeker(mdp, Planner(mdp, rng=np.random.default_rng(0)),
        ...                     np.random.default_rng(0))
        >>> code = 0
        >>> for t in range(50):  # a 3-cycle: action 1 moves on, action 0 stays
        ...     action, _ = seeker.act(t, code)
        ...     nxt = (code + action) % 3
        ...     seeker.record(code, action, nxt)
        ...     code = nxt
        >>> seeker.close(50)
        >>> all(end > step for step, end in seeker.segments)  # every random step has k >= 1
        True
    """

    def __init__(
        self,
        mdp: LatentMDP,
        planner: Planner,
        rng: np.random.Generator,
        random_step: str = "first",
    ) -> None:
        if random_step not in RANDOM_STEPS:
            raise ValueError(f"random_step must be one of {RANDOM_STEPS}, got {random_step!r}")
        self.mdp, self.planner, self.rng = mdp, planner, rng
        self.random_step = random_step
        self.segments: list[tuple[int, int]] = []
        self.goal: int | None = None
        self._random_at: int | None = None  # step of this trajectory's random action
        self._random_taken: int | None = None
        self._deadline = 0
        self._open = False

    def act(self, t: int, code: int) -> tuple[int, bool]:
        """``(action, is_random)`` for step ``t`` from ``code``."""
        if not self._open or self._trajectory_over(t, code):
            self._finish(t)
            self._begin(t, code)
        pending = self._random_taken is None
        if pending and (t >= self._random_at or code == self.goal):
            return self._random_action(t)
        if self._random_taken == t - 1 and self.goal is not None:
            # the random action may have thrown the agent off its path: a fresh budget
            self._deadline = t + self._budget(code)
        costs = self.planner.action_costs(code, self.goal)
        if np.isfinite(costs).any():
            return int(np.argmin(costs)), False
        if pending:  # no path from here: take the random action now
            return self._random_action(t)
        # lost after the random action (no path from this code): start a new trajectory
        self._finish(t)
        self._begin(t, code)
        return self.act(t, code)

    def _random_action(self, t: int) -> tuple[int, bool]:
        self._random_taken = t
        return int(self.rng.integers(self.mdp.n_actions)), True

    def record(self, code: int, action: int, next_code: int) -> None:
        """Add the transition just taken to the latent MDP."""
        self.mdp.update(np.array([code]), np.array([action]), np.array([next_code]))

    def close(self, t: int) -> None:
        """End the current trajectory at observation ``t`` (end of collection)."""
        self._finish(t)

    def _trajectory_over(self, t: int, code: int) -> bool:
        if self._random_taken is None:
            return False  # every trajectory takes its random action first
        return code == self.goal or t >= self._deadline

    def _begin(self, t: int, code: int) -> None:
        self._open, self._random_taken = True, None
        self.goal = sample_goal(self.mdp, code, self.rng) if self.mdp.n_transitions else None
        if self.goal is None:  # nothing reachable yet: a one-step random trajectory
            self._random_at, self._deadline = t, t + 1
            return
        steps = self._budget(code) - 1
        self._random_at = t
        if self.random_step == "uniform":  # anywhere on the way, up to the goal itself
            self._random_at += int(self.rng.integers(steps + 1))
        self._deadline = t + steps + 2  # the path, the random action and one step of slack

    def _budget(self, code: int) -> int:
        """Steps the plan from ``code`` to the goal may take: its length plus one."""
        distance = self.planner.distance(code, self.goal)
        return (max(1, math.ceil(distance)) if math.isfinite(distance) else 1) + 1

    def _finish(self, t: int) -> None:
        if self._open and self._random_taken is not None and t > self._random_taken:
            self.segments.append((self._random_taken, t))
        self._open = False


@dataclass
class ExploreProgress:
    """One row of the samples table: after ``samples`` steps, what was explored and coded."""

    samples: int
    states_explored: int
    codes_used: int


@dataclass
class ExploreReport:
    """What an exploration run measured (held-out metrics on the block after the budget)."""

    env_id: str
    env_kwargs: dict[str, Any]
    config: dict[str, Any]
    states_explored: int
    num_states: int
    progress: list[ExploreProgress]
    explored_curve: list[tuple[int, int]]
    metrics: DiscoveryMetrics | None
    timings: dict[str, float]
    visits: list[int] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["metrics"] = None if self.metrics is None else self.metrics.as_dict()
        return data


class _Recorder:
    """Preallocated arrays of one trajectory that grows step by step."""

    def __init__(
        self, obs: np.ndarray, info: dict[str, Any], capacity: int, n_actions: int
    ) -> None:
        obs = np.asarray(obs)
        self.observations = np.empty((capacity + 1, *obs.shape), dtype=obs.dtype)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.random_mask = np.zeros(capacity, dtype=bool)
        self.horizon = np.zeros(capacity, dtype=np.int64)
        self.endo = np.full(capacity + 1, -1, dtype=np.int64)
        self.observations[0] = obs
        self.endo[0] = info.get("endo_state", -1)
        self.n_actions = n_actions
        self.t = 0

    def add(self, action: int, is_random: bool, obs: np.ndarray, info: dict[str, Any]) -> None:
        t = self.t
        self.actions[t], self.random_mask[t] = action, is_random
        self.observations[t + 1] = obs
        self.endo[t + 1] = info.get("endo_state", -1)
        self.t = t + 1

    def trajectory(self, start: int = 0, stop: int | None = None) -> Trajectory:
        stop = self.t if stop is None else stop
        endo = self.endo[start : stop + 1]
        return Trajectory(
            observations=self.observations[start : stop + 1],
            actions=self.actions[start:stop],
            n_actions=self.n_actions,
            random_mask=self.random_mask[start:stop],
            horizon=np.minimum(self.horizon[start:stop], stop - np.arange(start, stop)),
            endo_states=None if (endo < 0).any() else endo,
        )


def explore(
    env: gym.Env,
    config: ExploreConfig | None = None,
    progress: bool = True,
    env_id: str = "",
    env_kwargs: dict[str, Any] | None = None,
) -> tuple[ACStateModel, LatentMDP, Trajectory, ExploreReport]:
    """Explore ``env`` with Algorithm 2 (or a random policy); see the module docstring.

    Returns:
        The final encoder, the latent MDP of its codes over the whole run, the
        trajectory (exploration budget plus held-out block) and the report.
    """
    config = config or ExploreConfig()
    if not isinstance(env.action_space, gym.spaces.Discrete):
        raise TypeError(f"exploration needs a Discrete action space, got {env.action_space}")
    n_actions = int(env.action_space.n)
    timings = {"collect": 0.0, "train": 0.0}
    rng = np.random.default_rng(np.random.SeedSequence(config.seed).spawn(1)[0])
    obs, info = env.reset(seed=config.seed)
    recorder = _Recorder(obs, info, config.samples + config.eval_samples, n_actions)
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
        if recorder.t >= config.samples:
            break
        interval = _next_interval(interval, progress_rows, config)
        block = min(interval, config.samples - recorder.t)
        _seek_block(env, recorder, model, mdp, config, rng, block, timings)
        bar.update(block)
    bar.close()
    assert model is not None
    explored = recorder.trajectory()
    visits = (
        np.bincount(explored.endo_states, minlength=_num_states(env))
        if (explored.endo_states is not None)
        else np.zeros(0, np.int64)
    )
    metrics = None
    if config.eval_samples:  # the held-out block follows the same policy
        if config.policy == "planner":
            _seek_block(env, recorder, model, mdp, config, rng, config.eval_samples, timings)
        else:
            _random_block(env, recorder, rng, config.eval_samples, timings)
        metrics = _held_out_metrics(model, recorder, config.samples, env)
    report = ExploreReport(
        env_id=env_id,
        env_kwargs=dict(env_kwargs or {}),
        config={
            **{k: v for k, v in asdict(config).items() if k != "train"},
            "train_steps": config.train.steps,
        },
        states_explored=int((visits > 0).sum()),
        num_states=_num_states(env),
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
    env: gym.Env, recorder: _Recorder, rng: np.random.Generator, n: int, timings: dict
) -> None:
    """``n`` uniformly random steps; their horizons end with the block."""
    start = time.perf_counter()
    for _ in range(n):
        _step(env, recorder, int(rng.integers(recorder.n_actions)), True)
    recorder.horizon[recorder.t - n : recorder.t] = n - np.arange(n)
    timings["collect"] += time.perf_counter() - start


def _step(env: gym.Env, recorder: _Recorder, action: int, is_random: bool) -> None:
    obs, _, terminated, truncated, info = env.step(action)
    if terminated or truncated:
        raise RuntimeError(
            "exploration needs one long trajectory, but the env ended an episode; use an "
            "env without termination (e.g. ResetMaze-v0 rather than ResetMazeGoal-v0)"
        )
    recorder.add(action, is_random, obs, info)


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
        result = train(trajectory, train_config, observation_space, progress=False, model=model)
    return result.model


def _latent_mdp(model: ACStateModel, recorder: _Recorder) -> LatentMDP:
    codes = model.encode(recorder.observations[: recorder.t + 1])
    return LatentMDP.from_codes(
        codes, recorder.actions[: recorder.t], model.n_codes, recorder.n_actions
    )


def _seek_block(
    env: gym.Env,
    recorder: _Recorder,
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
        _step(env, recorder, action, is_random)
        next_code = int(memo.encode(recorder.observations[t + 1 : t + 2])[0])
        seeker.record(code, action, next_code)
        code = next_code
    seeker.close(first + n)
    for step, end in seeker.segments:
        recorder.horizon[step] = end - step
    timings["collect"] += time.perf_counter() - start


def _states_seen(recorder: _Recorder) -> int:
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


def _num_states(env: gym.Env) -> int:
    return int(getattr(env.unwrapped, "num_endo_states", 0))


def _held_out_metrics(
    model: ACStateModel, recorder: _Recorder, cut: int, env: gym.Env
) -> DiscoveryMetrics | None:
    """Metrics on the block after ``cut``, codes mapped to states on the block before."""
    explored, held_out = recorder.trajectory(0, cut), recorder.trajectory(cut)
    if explored.endo_states is None or held_out.endo_states is None:
        return None
    table = getattr(env.unwrapped, "endo_transition_table", None)
    return evaluate_codes(
        model.encode(explored.observations),
        explored.endo_states,
        model.encode(held_out.observations),
        held_out.endo_states,
        held_out.actions,
        table() if callable(table) else None,
    )


@dataclass
class PlanningResult:
    """Goal-reaching trials in the env, planned on the learned latent MDP."""

    trials: int
    successes: int
    mean_steps_over_shortest: float

    @property
    def success_rate(self) -> float:
        return self.successes / max(1, self.trials)


def planning_success(
    env: gym.Env,
    model: ACStateModel,
    mdp: LatentMDP,
    trajectory: Trajectory,
    trials: int = 1000,
    max_steps: int = 100,
    seed: int = 0,
    progress: bool = True,
) -> PlanningResult:
    """Start and goal states at random (distractors re-randomised by each reset); plan in
    ``mdp`` towards the goal's code, re-planning from the observed code every step.

    The goal's code is the one most often seen in the goal state along ``trajectory``
    (ground truth picks the goal, as a user would pick a goal observation); success is
    reaching the goal state within ``max_steps``. Needs an env whose ``reset`` accepts
    ``options={"endo_state": s}`` and that reports ``info["endo_state"]``.
    """
    if trajectory.endo_states is None:
        raise ValueError("planning_success needs a trajectory with ground-truth endo_states")
    unwrapped = env.unwrapped
    n_states = _num_states(env)
    codes = model.encode(trajectory.observations)
    mapping = code_to_ground(codes, trajectory.endo_states)
    counts = cooccurrence(trajectory.endo_states, codes, n_states, model.n_codes)
    goal_code = np.where(counts.sum(axis=1) > 0, counts.argmax(axis=1), -1)
    memo = CodeMemo(model.eval())
    shortest = _shortest_steps(unwrapped, n_states)
    rng = np.random.default_rng(seed)
    planner = Planner(mdp, rng=rng)
    successes, ratios = 0, []
    for trial in tqdm(range(trials), desc="planning trials", disable=not progress):
        start, goal = rng.choice(n_states, size=2, replace=False)
        obs, info = env.reset(seed=seed + trial, options={"endo_state": int(start)})
        target = int(goal_code[goal])
        for step in range(1, max_steps + 1):
            code = int(memo.encode(np.asarray(obs)[None])[0])
            known = target >= 0 and code != target and mapping[target] >= 0
            costs = planner.action_costs(code, target) if known else np.full(1, np.inf)
            finite = np.isfinite(costs).any()
            action = int(np.argmin(costs)) if finite else int(rng.integers(mdp.n_actions))
            obs, _, _, _, info = env.step(action)
            if info["endo_state"] == goal:
                successes += 1
                ratios.append(step / shortest[start, goal])
                break
    return PlanningResult(trials, successes, float(np.mean(ratios)) if ratios else math.inf)


def _shortest_steps(unwrapped: Any, n_states: int) -> np.ndarray:
    """True shortest step counts between all endogenous states (scipy BFS)."""
    from scipy.sparse import csr_array
    from scipy.sparse.csgraph import shortest_path

    table = unwrapped.endo_transition_table()
    source = np.repeat(np.arange(n_states), table.shape[1])
    graph = csr_array((np.ones(source.size), (source, table.ravel())), shape=(n_states,) * 2)
    return shortest_path(graph, unweighted=True)


def visit_grid(env: gym.Env, visits: np.ndarray) -> np.ndarray:
    """Visit counts laid out on the controlled maze (NaN for walls), for heat maps."""
    unwrapped = env.unwrapped
    grid = np.full(unwrapped.layouts[0].shape, np.nan)
    for state, count in enumerate(visits):
        grid[unwrapped.cell_of(state)] = count
    return grid


def run_exploration(
    env_id: str,
    env_kwargs: dict[str, Any] | None = None,
    config: ExploreConfig | None = None,
    out: str | Path | None = None,
    planning_trials: int = 0,
    progress: bool = True,
) -> tuple[ExploreReport, PlanningResult | None]:
    """The job behind ``acstate explore``: explore, compare with a random walk of the same
    length, optionally measure planning success, and write the results to ``out``.

    ``out`` receives the encoder, ``explore.json``, ``report.md``, the states explored
    over time (``explored.png``) and, for mazes, visitation heat maps of the random and
    the chosen policy side by side (``visitation.png``).
    """
    from acstate_wrapper.data import collect_random
    from acstate_wrapper.jobs.discover import make_env

    config = config or ExploreConfig()
    env_kwargs = dict(env_kwargs or {})
    env = make_env(env_id, env_kwargs)
    model, mdp, trajectory, report = explore(env, config, progress, env_id, env_kwargs)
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
    if hasattr(env.unwrapped, "cell_of") and walk.endo_states is not None:
        random_visits = np.bincount(walk.endo_states, minlength=report.num_states)
        maps = {
            "random walk": visit_grid(env, random_visits),
            f"{policy} policy": visit_grid(env, np.asarray(report.visits)),
        }
        plot_visitation(maps, out / "visitation.png", f"{report.env_id}: state visitation")
        figures.append("visitation.png")
    (out / "report.md").write_text(explore_markdown(report, planning, random_curve, figures))


def explore_markdown(
    report: ExploreReport,
    planning: PlanningResult | None,
    random_curve: list[tuple[int, int]],
    figures: tuple[str, ...] | list[str] = (),
) -> str:
    """The run's figures as Markdown: the samples table (the paper's Table 4) and metrics."""
    m = report.metrics
    lines = [
        f"# AC-State exploration on `{report.env_id}` ({report.config['policy']} policy)",
        "",
        f"kwargs `{json.dumps(report.env_kwargs)}`, {report.config['samples']} samples, seed "
        f"{report.config['seed']}; {sum(report.timings.values()) / 60:.1f} min "
        f"(collect {report.timings['collect']:.0f} s, train {report.timings['train']:.0f} s).",
        "",
        f"**States explored: {report.states_explored}/{report.num_states}**; a random walk "
        f"of the same length: {random_curve[-1][1] if random_curve else 'n/a'}/"
        f"{report.num_states}.",
        "",
        "| samples | ground-truth states explored | learned codes used |",
        "| --- | --- | --- |",
        *[f"| {r.samples} | {r.states_explored} | {r.codes_used} |" for r in report.progress],
        "",
    ]
    if m is not None:
        lines += [
            f"Held-out block ({m.steps} steps after the budget, never trained on): accuracy "
            f"{100 * m.accuracy:.2f}%, dynamics difference error {m.dynamics_error:.2f}%, "
            f"parsimony {m.parsimony:.3f}, {m.codes_used} codes for {m.states_explored} states.",
            "",
        ]
    if planning is not None:
        lines += [
            f"Planning: {planning.successes}/{planning.trials} random start-goal trials reached "
            f"the goal ({100 * planning.success_rate:.1f}%), "
            f"{planning.mean_steps_over_shortest:.2f}x the shortest path on average.",
            "",
        ]
    lines += [f"![{name}]({name})" for name in figures]
    return "\n".join(lines) + "\n"
