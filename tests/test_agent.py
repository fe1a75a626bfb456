"""The tabular planner agent on small mazes, with ground-truth and deliberately noisy encoders."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import exo_envs  # noqa: F401  (registers ExoEnvs/)
from acstate_wrapper.planning.agent import TabularPlannerAgent
from acstate_wrapper.planning.latent_mdp import LatentMDP
from exo_envs.maze.render import GRID_AGENT


class OracleEncoder:
    """Ground truth for ``obs_type="grid"`` mazes: the agent's cell in the controlled maze."""

    def __init__(self, env: gym.Env) -> None:
        layout = env.unwrapped.layouts[0]
        self.width = layout.shape[1]
        self.n_codes = layout.num_states
        self.state_of_cell = np.full(layout.shape[0] * self.width, -1, dtype=np.int64)
        rows, cols = layout.cells.T
        self.state_of_cell[rows * self.width + cols] = np.arange(self.n_codes)

    def encode(self, observations: np.ndarray) -> np.ndarray:
        controlled = np.asarray(observations)[:, :, : self.width] == GRID_AGENT
        return self.state_of_cell[controlled.reshape(len(controlled), -1).argmax(axis=1)]


class TwoCodesEncoder(OracleEncoder):
    """Splits every state into two codes at random: learned transitions become stochastic."""

    def __init__(self, env: gym.Env, seed: int = 1234) -> None:
        super().__init__(env)
        self.n_codes *= 2
        self.rng = np.random.default_rng(seed)

    def encode(self, observations: np.ndarray) -> np.ndarray:
        states = super().encode(observations)
        return 2 * states + self.rng.integers(2, size=len(states))


class FlipEncoder(OracleEncoder):
    """Emits a uniformly random code 5% of the time: spurious edges in the learned graph."""

    def __init__(self, env: gym.Env, seed: int = 4321, flip: float = 0.05) -> None:
        super().__init__(env)
        self.rng, self.flip = np.random.default_rng(seed), flip

    def encode(self, observations: np.ndarray) -> np.ndarray:
        states = super().encode(observations)
        flips = self.rng.random(len(states)) < self.flip
        return np.where(flips, self.rng.integers(self.n_codes, size=len(states)), states)


class MiscountedEncoder:
    """Claims fewer codes than it emits (an encoder/MDP size mismatch)."""

    def __init__(self, inner: OracleEncoder, n_codes: int) -> None:
        self.inner, self.n_codes = inner, n_codes

    def encode(self, observations: np.ndarray) -> np.ndarray:
        return self.inner.encode(observations)


class RecordVisits(gym.Wrapper):
    """Records the true endogenous states visited (for choosing test goals, not learning)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.visited: set[int] = set()

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.visited.add(info["endo_state"])
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.visited.add(info["endo_state"])
        return obs, reward, terminated, truncated, info


def goal_success_rate(env_id, agent, goal_code_of, visited, trials=20, budget=100, seed=0):
    """Fraction of (start, goal) pairs, both drawn among ``visited``, reached in ``budget``."""
    rng = np.random.default_rng(seed)
    cell_of = gym.make(env_id, obs_type="grid", num_exo=1).unwrapped.cell_of
    successes = 0
    for trial in range(trials):
        start, target = (int(s) for s in rng.choice(sorted(visited), size=2, replace=False))
        env = gym.make(env_id, obs_type="grid", num_exo=1, start=cell_of(start))
        obs, info = env.reset(seed=100 + trial)
        agent.set_goal(goal_code_of(target, rng))
        for _ in range(budget):
            action, _ = agent.predict(obs)
            obs, _, _, _, info = env.step(action)
            if info["endo_state"] == target:
                successes += 1
                break
    return successes / trials


def test_reaches_goals_on_the_reset_maze():
    env = RecordVisits(gym.make("ExoEnvs/ResetMaze-v0", obs_type="grid", num_exo=1))
    agent = TabularPlannerAgent(OracleEncoder(env), n_actions=6, seed=0)
    agent.learn(env, total_timesteps=3000, exploration="goals")
    assert len(env.visited) >= 45  # a random walk this long sees about 18 of the 68
    rate = goal_success_rate("ExoEnvs/ResetMaze-v0", agent, lambda s, rng: s, env.visited)
    assert rate >= 0.95
    assert agent.fallback_count == 0


def test_random_exploration_stays_near_the_reset_cell():
    env = RecordVisits(gym.make("ExoEnvs/ResetMaze-v0", obs_type="grid", num_exo=1))
    TabularPlannerAgent(OracleEncoder(env), n_actions=6, seed=0).learn(env, 3000)
    assert len(env.visited) <= 30


@pytest.mark.parametrize("method", ["monte_carlo", "neg_log_prob"])
def test_maximises_reward_by_value_iteration_from_any_start(method):
    env = gym.make("ExoEnvs/NineMazeGoal-v0", obs_type="grid", num_exo=1, start=None)
    agent = TabularPlannerAgent(OracleEncoder(env), n_actions=4, method=method, seed=0)
    agent.learn(env, total_timesteps=3000)
    successes = 0
    for episode in range(20):  # the goal task draws a random non-goal start cell
        obs, _ = env.reset(seed=episode)
        for _ in range(100):
            obs, reward, terminated, truncated, _ = env.step(agent.predict(obs)[0])
            if terminated or truncated:
                break
        successes += terminated and reward == 1.0
    assert successes >= 19


@pytest.mark.parametrize(
    ("encoder_cls", "goal_code_of", "min_prob", "steps"),
    [
        (TwoCodesEncoder, lambda state, rng: 2 * state + int(rng.integers(2)), 0.0, 3000),
        # spurious edges need filtering (min_prob) and more data to outweigh them
        (FlipEncoder, lambda state, rng: state, 0.1, 6000),
    ],
)
def test_reaches_goals_through_a_noisy_encoder(encoder_cls, goal_code_of, min_prob, steps):
    env = RecordVisits(gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1))
    agent = TabularPlannerAgent(encoder_cls(env), n_actions=4, min_prob=min_prob, seed=0)
    agent.learn(env, total_timesteps=steps)
    probs = agent.mdp.transition_probs()
    seen = agent.mdp.action_counts() > 0
    assert probs.max(axis=2)[seen].mean() < 0.97  # the learned model is stochastic
    rate = goal_success_rate("ExoEnvs/NineMaze-v0", agent, goal_code_of, env.visited)
    assert rate >= 0.9


def test_goal_given_as_an_observation_and_batched_predict():
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
    encoder = OracleEncoder(env)
    agent = TabularPlannerAgent(encoder, n_actions=4, seed=0).learn(env, 2000)
    goal_obs = env.unwrapped.renderer.grid(np.array([35, 0]))
    agent.set_goal(goal_obs)
    assert agent.goal == 35
    obs, _ = env.reset(seed=0)
    action, state = agent.predict(obs)
    assert action.shape == () and action.dtype == np.int64 and state is None
    actions, _ = agent.predict(np.stack([obs, goal_obs, obs]))
    assert actions.shape == (3,) and actions[0] == action
    assert agent.fallback_count == 1  # at the goal already: a random action
    with pytest.raises(ValueError, match=r"shape \(6, 12\) or a batch"):
        agent.predict(obs[:, :6])


def test_save_and_load_round_trip(tmp_path):
    env = gym.make("ExoEnvs/NineMazeGoal-v0", obs_type="grid", num_exo=1, start=None)
    encoder = OracleEncoder(env)
    agent = TabularPlannerAgent(encoder, 4, method="neg_log_prob", min_prob=0.2, gamma=0.9, seed=0)
    agent.learn(env, 1500)
    agent.set_goal(7)
    agent.save(tmp_path / "agent")  # numpy adds .npz
    loaded = TabularPlannerAgent.load(tmp_path / "agent", encoder, seed=1)
    np.testing.assert_array_equal(loaded.mdp.counts, agent.mdp.counts)
    np.testing.assert_array_equal(loaded.reward_sums, agent.reward_sums)
    assert (loaded.goal, loaded.planner.method, loaded.gamma) == (7, "neg_log_prob", 0.9)
    assert loaded.planner.min_prob == 0.2
    assert loaded.observation_shape == agent.observation_shape
    batch = np.stack([env.reset(seed=s)[0] for s in range(5)])
    np.testing.assert_array_equal(loaded.predict(batch)[0], agent.predict(batch)[0])
    with pytest.raises(ValueError, match="encoder it was learned with"):
        TabularPlannerAgent.load(tmp_path / "agent.npz", TwoCodesEncoder(env))
    np.savez(tmp_path / "other.npz", counts=np.zeros((2, 2, 2), dtype=int))
    with pytest.raises(ValueError, match="not a TabularPlannerAgent file"):
        TabularPlannerAgent.load(tmp_path / "other.npz", encoder)


def test_unreachable_goal_falls_back_to_random_actions_without_hanging():
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
    encoder = OracleEncoder(env)
    mdp = LatentMDP(36, 4)
    mdp.update(np.array([0, 5]), np.array([3, 0]), np.array([1, 6]))  # 5 -> 6 only
    agent = TabularPlannerAgent(encoder, 4, mdp=mdp, seed=0)
    agent.set_goal(6)
    obs, _ = env.reset(seed=0)
    actions = [int(agent.predict(obs)[0]) for _ in range(20)]
    assert agent.fallback_count == 20 and len(set(actions)) > 1


def test_bad_input_gives_clear_errors():
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
    encoder = OracleEncoder(env)
    with pytest.raises(TypeError, match="n_codes"):
        TabularPlannerAgent(object(), 4)
    with pytest.raises(ValueError, match="pass the MDP learned with this encoder"):
        TabularPlannerAgent(encoder, 4, mdp=LatentMDP(80, 4))
    agent = TabularPlannerAgent(encoder, 4, seed=0)
    with pytest.raises(RuntimeError, match="set_goal"):
        agent.predict(env.reset(seed=0)[0])
    with pytest.raises(ValueError, match="never seen"):
        agent.set_goal(3)
    with pytest.raises(ValueError, match=r"Discrete\(4\)"):
        agent.learn(gym.make("ExoEnvs/ResetMaze-v0", obs_type="grid", num_exo=1), 10)
    with pytest.raises(ValueError, match="exploration"):
        agent.learn(env, 10, exploration="curious")
    small = TabularPlannerAgent(MiscountedEncoder(encoder, n_codes=10), 4, seed=0)
    with pytest.raises(ValueError, match="n_codes does not match"):
        small.learn(env, 500)  # a walk this long leaves the first ten cells
