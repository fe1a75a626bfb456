"""Planned exploration (Algorithm 2): the goal-seeking policy, its training targets, and
the end-to-end run on a small reset maze that a random walk cannot cover."""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest

import exo_envs  # noqa: F401
from acstate_wrapper.data import collect_random, sample_pairs
from acstate_wrapper.jobs.explore import ExploreConfig, _next_interval, explore, run_exploration
from acstate_wrapper.jobs.planning_trials import planning_success
from acstate_wrapper.jobs.reports import ExploreProgress
from acstate_wrapper.planning.goal_seeker import GoalSeeker
from acstate_wrapper.planning.latent_mdp import LatentMDP
from acstate_wrapper.planning.planner import Planner
from acstate_wrapper.training.trainer import TrainConfig

# a corridor that winds through the whole grid: 17 cells, 16 steps end to end, so with
# reset actions a third of all random actions, a random walk rarely reaches the far end
SNAKE = ["#######", "#.....#", "#####.#", "#.....#", "#.#####", "#.....#", "#######"]
SNAKE_KWARGS = {"obs_type": "grid", "layout": SNAKE, "num_exo": 1}
# 300-step refits: with 150 two cells kept one code for 2,000 samples on some CPUs and
# thread counts, and the run covered 9 of the 17 cells
SMALL = ExploreConfig(
    samples=6000,
    initial_random=500,
    refit_every=250,
    refit_steps=300,
    eval_samples=500,
    train=TrainConfig(steps=400, max_k=8, batch_size=128, eval_every=50, val_blocks=5),
)


def chain_walk(random_step: str, steps: int = 400) -> tuple[list[bool], list[tuple[int, int]]]:
    """GoalSeeker on a 6-state chain (action 0 left, 1 right, 2 stay) learned online."""
    mdp = LatentMDP(6, 3)
    rng = np.random.default_rng(0)
    seeker = GoalSeeker(mdp, Planner(mdp, rng=rng), rng, random_step)
    state, flags = 0, []
    for t in range(steps):
        action, is_random = seeker.act(t, state)
        nxt = min(5, max(0, state + (-1, 1, 0)[action]))
        seeker.record(state, action, nxt)
        state = nxt
        flags.append(is_random)
    seeker.close(steps)
    return flags, seeker.segments


@pytest.mark.parametrize("random_step", ["first", "uniform"])
def test_each_goal_seeking_trajectory_has_exactly_one_random_action(random_step):
    flags, segments = chain_walk(random_step)
    random_steps = np.flatnonzero(flags)
    assert [step for step, _ in segments] == random_steps.tolist()
    ends = np.array([end for _, end in segments])
    assert (ends > random_steps).all()  # every random action has a horizon k >= 1
    assert (ends[:-1] <= random_steps[1:]).all()  # trajectories do not overlap
    assert 0.05 < np.mean(flags) < 0.6  # mostly planned steps once the chain is known


def test_uniform_random_steps_fall_inside_trajectories():
    _, first = chain_walk("first")
    _, uniform = chain_walk("uniform")
    # "first": each trajectory starts with its random action, right after the last ended
    assert all(step == end for (step, _), (_, end) in zip(first[1:], first[:-1], strict=False))
    assert any(step > end for (step, _), (_, end) in zip(uniform[1:], uniform[:-1], strict=False))


def test_refits_grow_apart_while_they_find_no_new_code():
    config = ExploreConfig(refit_every=1000, max_refit_every=3000)
    rows = [ExploreProgress(2000, 20, 18), ExploreProgress(3000, 25, 24)]
    assert _next_interval(1000, rows, config) == 1000  # codes grew: keep the pace
    rows.append(ExploreProgress(4000, 25, 24))
    assert _next_interval(1000, rows, config) == 2000
    assert _next_interval(2000, rows, config) == 3000  # capped
    rows.append(ExploreProgress(7000, 30, 29))
    assert _next_interval(3000, rows, config) == 1000


def test_config_and_env_errors():
    with pytest.raises(ValueError, match="policy must be one of"):
        ExploreConfig(policy="greedy")
    with pytest.raises(ValueError, match="random_step must be one of"):
        ExploreConfig(random_step="last")
    with pytest.raises(ValueError, match="initial_random"):
        ExploreConfig(samples=100, initial_random=200)
    with pytest.raises(ValueError, match="random_step must be one of"):
        GoalSeeker(LatentMDP(2, 2), Planner(LatentMDP(2, 2)), np.random.default_rng(), "late")


class EpisodeEnds(gym.Wrapper):
    """Records the steps whose action ended an episode, and any step taken after an
    episode ended and before the next reset."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.steps, self.ends, self.past_an_end, self.ended = 0, [], 0, False

    def reset(self, **kwargs):
        self.ended = False
        return self.env.reset(**kwargs)

    def step(self, action):
        self.past_an_end += self.ended
        result = self.env.step(action)
        self.ended = result[2] or result[3]
        if self.ended:
            self.ends.append(self.steps)
        self.steps += 1
        return result


def test_exploration_resets_an_env_whose_episodes_end_and_nothing_crosses_a_reset():
    env = EpisodeEnds(gym.make("ExoEnvs/NineMazeGoal-v0", obs_type="grid", max_episode_steps=7))
    config = ExploreConfig(
        samples=600,
        initial_random=200,
        refit_every=200,
        refit_steps=30,
        eval_samples=100,
        train=TrainConfig(steps=60, max_k=8, batch_size=64, eval_every=30),
    )
    model, mdp, trajectory, report = explore(env, config, progress=False)
    assert len(trajectory) == 700 and report.metrics is not None
    resets = np.array(env.ends)  # action t ended an episode: observation t+1 is the next's
    assert len(resets) >= 700 // 7
    random_steps = np.flatnonzero(trajectory.random_mask)
    assert (random_steps > 200).any()  # the planned blocks took random actions too
    for t in random_steps:  # no training pair of the walk or of a plan crosses a reset
        assert not ((resets >= t) & (resets < t + trajectory.horizon[t])).any()
    kept = np.ones(700, bool)
    kept[resets] = False
    codes = model.encode(trajectory.observations)
    counted = LatentMDP.from_codes(codes, trajectory.actions, model.n_codes, 4, kept)
    assert np.array_equal(mdp.counts, counted.counts)  # the moves into a reset left out
    assert mdp.n_transitions == 700 - len(resets)
    assert env.past_an_end == 0
    ends = len(env.ends)
    planning = planning_success(env, model, mdp, trajectory, 30, 20, progress=False)
    assert len(env.ends) > ends  # trials of 20 steps meet the 7-step limit ...
    assert env.past_an_end == 0  # ... and end there
    assert planning.trials == 30 and 0 <= planning.successes <= 30


@pytest.fixture(scope="module")
def snake_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("explore")
    rounds: list[dict[str, int]] = []
    report, planning = run_exploration(
        "ExoEnvs/ResetMaze-v0", SNAKE_KWARGS, SMALL, out, 40, False, [rounds.append]
    )
    return out, report, planning, rounds


def test_planned_exploration_covers_the_maze_where_a_random_walk_does_not(snake_run):
    _, report, planning, _ = snake_run
    walk = collect_random(
        gym.make("ExoEnvs/ResetMaze-v0", **SNAKE_KWARGS), SMALL.samples, seed=0, progress=False
    )
    assert len(np.unique(walk.endo_states)) <= 12
    # measured here: 17 cells with one torch thread, 15 with two (the walk: 8)
    assert report.num_states == 17 and report.states_explored >= 15
    assert report.metrics.accuracy >= 0.95 and report.metrics.dynamics_error <= 5.0
    assert planning.success_rate >= 0.8
    samples = [row.samples for row in report.progress]
    assert samples[0] == 500 and samples[-1] == 6000 and np.all(np.diff(samples) >= 250)


def test_outputs_are_written(snake_run):
    out, report, _, _ = snake_run
    for name in ("explore.json", "report.md", "explored.png", "visitation.png"):
        assert (out / name).stat().st_size > 0
    data = json.loads((out / "explore.json").read_text())
    assert data["states_explored"] == report.states_explored and data["planning"]["trials"] == 40
    assert (
        "| samples | ground-truth states explored | learned codes used |"
        in (out / "report.md").read_text()
    )


def test_callbacks_receive_each_round_of_progress(snake_run):
    _, report, _, rounds = snake_run
    assert rounds == [dataclasses.asdict(row) for row in report.progress]
    assert set(rounds[-1]) == {"samples", "states_explored", "codes_used"}


def test_random_steps_bound_k_to_their_plan():
    env = gym.make("ExoEnvs/ResetMaze-v0", **SNAKE_KWARGS)
    config = ExploreConfig(
        samples=900,
        initial_random=300,
        refit_every=600,
        refit_steps=50,
        eval_samples=0,
        train=TrainConfig(steps=100, max_k=8, batch_size=64, eval_every=50),
    )
    _, _, trajectory, _ = explore(env, config, progress=False)
    planned = trajectory.slice(300, 900)
    random_steps = np.flatnonzero(planned.random_mask)
    assert 0 < len(random_steps) < 0.5 * len(planned)
    ends = random_steps + planned.horizon[random_steps]
    assert (ends[:-1] <= random_steps[1:]).all()  # k never reaches past its own plan
    t, k = sample_pairs(planned, 4000, max_k=50, rng=np.random.default_rng(0))
    plan_end = dict(zip(random_steps.tolist(), ends.tolist(), strict=True))
    assert all(step + j <= plan_end[step] for step, j in zip(t.tolist(), k.tolist(), strict=True))


def test_cli_explore_names_bad_arguments(capsys):
    from acstate_wrapper.cli import main

    with pytest.raises(SystemExit):
        main(["explore", "--policy", "greedy", "--quiet"])
    assert "invalid choice: 'greedy' (choose from" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="initial_random"):
        main(["explore", "--samples", "100", "--quiet"])
