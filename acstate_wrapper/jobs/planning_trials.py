"""Planning trials: what a learned latent MDP is worth for reaching goals in the env.

Start and goal states at random, plan in the learned graph towards the goal's code,
execute in the env; compare the steps taken with the true shortest path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from acstate_wrapper.data import Trajectory
from acstate_wrapper.ground_truth import ground_truth_of
from acstate_wrapper.metrics import code_to_endo, cooccurrence
from acstate_wrapper.nn.code_memo import CodeMemo
from acstate_wrapper.nn.model import ACStateModel
from acstate_wrapper.planning.latent_mdp import LatentMDP
from acstate_wrapper.planning.planner import Planner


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
    reaching the goal state within ``max_steps``, before the episode ends (an episode
    that ends first, at a time limit or a terminal state, is a failure). Needs an env
    whose ``reset`` accepts ``options={"endo_state": s}`` and that reports
    ``info["endo_state"]``.
    """
    if trajectory.endo_states is None:
        raise ValueError("planning_success needs a trajectory with ground-truth endo_states")
    truth = ground_truth_of(env)
    n_states, table = truth.require_dynamics("planning_success")
    if not truth.resettable:
        raise ValueError(
            "planning_success needs an env whose reset(options={'endo_state': s}) starts in "
            "s (supports_endo_reset = True); otherwise the trials would start elsewhere "
            "than they report"
        )
    codes = model.encode(trajectory.observations)
    mapping = code_to_endo(codes, trajectory.endo_states)
    counts = cooccurrence(trajectory.endo_states, codes, n_states, model.n_codes)
    goal_code = np.where(counts.sum(axis=1) > 0, counts.argmax(axis=1), -1)
    memo = CodeMemo(model.eval())
    shortest = _shortest_steps(table)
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
            obs, _, terminated, truncated, info = env.step(action)
            if info["endo_state"] == goal:
                successes += 1
                ratios.append(step / shortest[start, goal])
                break
            if terminated or truncated:
                break
    return PlanningResult(trials, successes, float(np.mean(ratios)) if ratios else math.inf)


def _shortest_steps(table: np.ndarray) -> np.ndarray:
    """True shortest step counts between all endogenous states (scipy BFS)."""
    from scipy.sparse import csr_array
    from scipy.sparse.csgraph import shortest_path

    n_states = len(table)
    source = np.repeat(np.arange(n_states), table.shape[1])
    graph = csr_array((np.ones(source.size), (source, table.ravel())), shape=(n_states,) * 2)
    return shortest_path(graph, unweighted=True)
