"""A tabular agent that plans on the latent MDP of a trained encoder.

Given an encoder (observation -> discrete code), :class:`TabularPlannerAgent` fills a
:class:`~acstate_wrapper.planning.latent_mdp.LatentMDP` from the transitions it collects,
then acts either towards a goal (closed-loop shortest paths,
:class:`~acstate_wrapper.planning.planner.Planner`) or to maximise reward (value iteration
on the learned model). Its ``learn`` /
``predict`` / ``save`` / ``load`` methods follow Stable-Baselines3, without depending on it.

An *encoder* is any object with ``n_codes: int`` and
``encode(observations[B, ...]) -> int64[B]``.

Example:
    >>> import gymnasium as gym
    >>> import numpy as np
    >>> import exo_envs
    >>> class CellEncoder:  # ground truth: the agent's cell in the controlled maze
    ...     n_codes = 36
    ...     def encode(self, observations):
    ...         flat = (observations[:, :, :6] == 2).reshape(len(observations), -1)
    ...         return flat.argmax(axis=1)
    >>> env = gym.make("ExoEnvs/NineMazeGoal-v0", obs_type="grid", num_exo=1)
    >>> agent = TabularPlannerAgent(CellEncoder(), n_actions=4, seed=0)
    >>> agent = agent.learn(env, total_timesteps=3000, exploration="goals")
    >>> obs, _ = env.reset(seed=1)
    >>> for _ in range(100):  # the goal task rewards reaching the corner: value iteration
    ...     action, _ = agent.predict(obs)
    ...     obs, reward, terminated, truncated, _ = env.step(action)
    ...     if terminated or truncated:
    ...         break
    >>> terminated
    True
"""

from __future__ import annotations

import os
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from acstate_wrapper.planning.goal_seeker import GoalSeeker
from acstate_wrapper.planning.latent_mdp import LatentMDP
from acstate_wrapper.planning.planner import Planner
from exo_envs.validation import check_int

EXPLORATION = ("random", "goals")
FORMAT_VERSION = 1


class Encoder(Protocol):
    """What the agent needs from an encoder: a code count and batched encoding."""

    n_codes: int

    def encode(self, observations: np.ndarray) -> np.ndarray:
        """``int64[B]`` codes, one per row of ``observations[B, ...]``."""
        ...


class TabularPlannerAgent:
    """Reach goal observations, or maximise reward, by planning on learned latent codes.

    Args:
        encoder: maps a batch of observations to codes in ``range(encoder.n_codes)``.
        n_actions: the environment's number of discrete actions.
        mdp: a latent MDP already learned with this encoder (default: an empty one).
        method: the planner's method, ``"monte_carlo"`` or ``"neg_log_prob"``.
        n_samples: sampled graphs per plan for ``"monte_carlo"``.
        min_prob: the planner ignores successors rarer than this (see
            :class:`~acstate_wrapper.planning.planner.Planner`); ``0.1`` helps noisy encoders.
        gamma: discount for value iteration in reward mode.
        observation_shape: the shape of one observation, to tell single observations from
            batches in :meth:`predict`; :meth:`learn` records it from the env.
        batch_size: observations per ``encoder.encode`` call while learning.
        seed: seeds the agent's generator (actions, plans, env resets in ``learn``).

    Acting (:meth:`predict`): with a goal set (:meth:`set_goal`), the first action of a
    shortest path from the observed code to the goal code, re-planned every step; with
    no goal, the greedy action of value iteration on the mean rewards seen in
    :meth:`learn`. Fallback: where the model offers nothing (the code is the goal, was
    never left, or no observed path reaches the goal) the action is uniformly random,
    and :attr:`fallback_count` counts these.
    """

    def __init__(
        self,
        encoder: Encoder,
        n_actions: int,
        mdp: LatentMDP | None = None,
        method: str = "monte_carlo",
        n_samples: int = 16,
        min_prob: float = 0.0,
        gamma: float = 0.99,
        observation_shape: tuple[int, ...] | None = None,
        batch_size: int = 1024,
        seed: int | None = None,
    ) -> None:
        n_codes = getattr(encoder, "n_codes", None)
        if not callable(getattr(encoder, "encode", None)) or not isinstance(n_codes, int):
            raise TypeError(
                "encoder must have an int attribute n_codes and a method "
                f"encode(observations) -> codes, got {type(encoder).__name__}"
            )
        if mdp is None:
            mdp = LatentMDP(n_codes, n_actions)
        elif (mdp.n_codes, mdp.n_actions) != (n_codes, n_actions):
            raise ValueError(
                f"the latent MDP has {mdp.n_codes} codes and {mdp.n_actions} actions but the "
                f"encoder has {n_codes} codes and n_actions={n_actions}: pass the MDP learned "
                "with this encoder, or none"
            )
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.encoder = encoder
        self.n_actions = mdp.n_actions
        self.mdp = mdp
        self.rng = np.random.default_rng(seed)
        self.planner = Planner(
            mdp, method=method, n_samples=n_samples, min_prob=min_prob, rng=self.rng
        )
        self.gamma = float(gamma)
        self.observation_shape = None if observation_shape is None else tuple(observation_shape)
        self.batch_size = int(batch_size)
        self.goal: int | None = None
        self.reward_sums = np.zeros((mdp.n_codes, mdp.n_actions))
        self.terminal_counts = np.zeros((mdp.n_codes, mdp.n_actions), dtype=np.int64)
        self.fallback_count = 0
        self._q_cache: tuple[int, np.ndarray] | None = None

    # ------------------------------------------------------------ learning
    def learn(
        self, env: gym.Env, total_timesteps: int, exploration: str = "random"
    ) -> TabularPlannerAgent:
        """Collect ``total_timesteps`` transitions from ``env`` into the latent MDP.

        Calls add to what earlier calls learned. The encoder stays fixed.

        Args:
            env: a Gymnasium env with a ``Discrete(n_actions)`` action space. Episodes
                restart on termination or truncation; the step across a reset is not a
                transition.
            total_timesteps: how many env steps to take.
            exploration: ``"random"``: uniformly random actions, encoded in batches
                afterwards. ``"goals"``: the paper's planning policy with this fixed
                encoder: pick a reachable goal code with probability proportional to
                ``1 / visits`` and plan towards it, with one uniformly random action per
                goal (:class:`~acstate_wrapper.planning.goal_seeker.GoalSeeker`). It encodes
                every step.

        Returns:
            The agent itself.
        """
        space = env.action_space
        if not isinstance(space, gym.spaces.Discrete) or int(space.n) != self.n_actions:
            raise ValueError(
                f"the agent has {self.n_actions} actions, so the env needs a "
                f"Discrete({self.n_actions}) action space, got {space}"
            )
        if int(space.start) != 0:
            raise ValueError(f"the env's Discrete action space must start at 0, got {space}")
        total_timesteps = check_int(total_timesteps, "total_timesteps", low=1)
        if exploration not in EXPLORATION:
            raise ValueError(f"exploration must be one of {EXPLORATION}, got {exploration!r}")
        obs, _ = env.reset(seed=int(self.rng.integers(2**31)))
        self.observation_shape = np.shape(obs)
        if exploration == "random":
            self._learn_random(env, obs, total_timesteps)
        else:
            self._learn_goals(env, obs, total_timesteps)
        return self

    def _learn_random(self, env: gym.Env, obs: Any, total_timesteps: int) -> None:
        frames = [np.array(obs)]
        sources = np.empty(total_timesteps, dtype=np.int64)  # index into frames of x_t
        actions = self.rng.integers(self.n_actions, size=total_timesteps)
        rewards = np.empty(total_timesteps)
        terminals = np.empty(total_timesteps, dtype=bool)
        for t in range(total_timesteps):
            sources[t] = len(frames) - 1
            obs, reward, terminated, truncated, _ = env.step(actions[t])
            frames.append(np.array(obs))
            rewards[t], terminals[t] = float(reward), terminated
            if terminated or truncated:
                obs, _ = env.reset()
                frames.append(np.array(obs))
        codes = np.concatenate(
            [
                self._encode(np.stack(frames[i : i + self.batch_size]))
                for i in range(0, len(frames), self.batch_size)
            ]
        )
        self._record(codes[sources], actions, codes[sources + 1], rewards, terminals)

    def _learn_goals(self, env: gym.Env, obs: Any, total_timesteps: int) -> None:
        seeker = GoalSeeker(self.mdp, self.planner, self.rng)
        code = self._encode_one(obs)
        for t in range(total_timesteps):
            action, _ = seeker.act(t, code)
            obs, reward, terminated, truncated, _ = env.step(action)
            next_code = self._encode_one(obs)
            self._record(
                np.array([code]),
                np.array([action]),
                np.array([next_code]),
                np.array([float(reward)]),
                np.array([terminated]),
            )
            code = next_code
            if terminated or truncated:
                seeker.close(t + 1)
                obs, _ = env.reset()
                code = self._encode_one(obs)

    def _record(
        self,
        codes: np.ndarray,
        actions: np.ndarray,
        next_codes: np.ndarray,
        rewards: np.ndarray,
        terminals: np.ndarray,
    ) -> None:
        self.mdp.update(codes, actions, next_codes)
        np.add.at(self.reward_sums, (codes, actions), rewards)
        np.add.at(self.terminal_counts, (codes, actions), terminals.astype(np.int64))

    # ------------------------------------------------------------ acting
    def set_goal(self, goal: int | np.ndarray | None) -> None:
        """Act towards ``goal``: an observation (encoded here) or a code; ``None`` clears it.

        Raises:
            ValueError: the goal's code is out of range or was never seen in the latent
                MDP (learn more, or choose another goal).
        """
        if goal is None:
            self.goal = None
            return
        if isinstance(goal, (int, np.integer)) and not isinstance(goal, bool):
            code = self.mdp.check_code(goal, "goal")
        else:
            code = self._encode_one(goal)
        if code not in self.mdp.seen_codes():
            raise ValueError(
                f"goal code {code} was never seen while learning, so the agent cannot plan "
                "a path to it: learn() longer (exploration='goals' reaches farther), or "
                f"choose a goal among the {len(self.mdp.seen_codes())} seen codes"
            )
        self.goal = code

    def predict(
        self, observation: np.ndarray, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """The action for ``observation`` (or a batch of them), as in Stable-Baselines3.

        Args:
            observation: one observation, or a batch ``[B, *observation_shape]``.
            deterministic: ``True`` takes the lowest action id among equally good
                actions; ``False`` picks among them at random.

        Returns:
            ``(actions, None)``: an ``int64`` array of shape ``()`` for one observation or
            ``(B,)`` for a batch; ``None`` stands for SB3's recurrent state.

        Raises:
            RuntimeError: no goal is set and :meth:`learn` saw no reward.
        """
        if self.goal is None and not self.reward_sums.any():
            raise RuntimeError(
                "nothing to act for: set a goal with set_goal(observation or code), or "
                "learn() on an env with rewards for value iteration"
            )
        observation = np.asarray(observation)
        single = self.observation_shape is None or observation.shape == self.observation_shape
        if not single and observation.shape[1:] != self.observation_shape:
            raise ValueError(
                f"predict expects one observation of shape {self.observation_shape} or a "
                f"batch of them, got shape {observation.shape}"
            )
        batch = observation[None] if single else observation
        codes = self._encode(batch)
        if self.goal is None:  # reward mode: maximise Q over the actions tried
            tried = self.mdp.action_counts() > 0
            costs_of_codes = np.where(tried, -self._q_values(), np.inf)[codes]
        actions = np.empty(len(codes), dtype=np.int64)
        for i, code in enumerate(codes.tolist()):
            if self.goal is None:
                actions[i] = self._best(costs_of_codes[i], deterministic)
            elif code == self.goal:
                actions[i] = self._fallback()
            else:
                actions[i] = self._best(self.planner.action_costs(code, self.goal), deterministic)
        return (actions[0] if single else actions), None

    def _best(self, costs: np.ndarray, deterministic: bool) -> int:
        if not np.isfinite(costs).any():
            return self._fallback()
        if deterministic:
            return int(np.argmin(costs))
        ties = np.flatnonzero(costs <= costs.min() + 1e-9)
        return int(self.rng.choice(ties))

    def _fallback(self) -> int:
        self.fallback_count += 1
        return int(self.rng.integers(self.n_actions))

    def _q_values(self) -> np.ndarray:
        """Value iteration on the mean rewards, cached until the model changes."""
        n_transitions = self.mdp.n_transitions
        if self._q_cache is None or self._q_cache[0] != n_transitions:
            taken = np.maximum(self.mdp.action_counts(), 1)
            _, q_values = self.mdp.value_iteration(
                self.reward_sums / taken, self.gamma, self.terminal_counts / taken
            )
            self._q_cache = (n_transitions, q_values)
        return self._q_cache[1]

    def _encode(self, observations: np.ndarray) -> np.ndarray:
        codes = np.asarray(self.encoder.encode(observations))
        if codes.shape != (len(observations),) or codes.dtype.kind not in "iu":
            raise ValueError(
                f"encoder.encode must return one integer code per observation, shape "
                f"({len(observations)},), got {codes.dtype} {codes.shape}"
            )
        if codes.size and (codes.min() < 0 or codes.max() >= self.mdp.n_codes):
            raise ValueError(
                f"encoder returned codes in [{codes.min()}, {codes.max()}] but the latent MDP "
                f"has {self.mdp.n_codes} codes: the encoder's n_codes does not match"
            )
        return codes.astype(np.int64)

    def _encode_one(self, observation: Any) -> int:
        return int(self._encode(np.asarray(observation)[None])[0])

    # ------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the latent MDP, reward tables, goal and settings to an ``.npz`` file.

        The encoder is not saved (save it with its own checkpoint); nor is the state of
        the generator.
        """
        shape = () if self.observation_shape is None else self.observation_shape
        np.savez(
            path,
            format_version=FORMAT_VERSION,
            counts=self.mdp.counts,
            reward_sums=self.reward_sums,
            terminal_counts=self.terminal_counts,
            goal=-1 if self.goal is None else self.goal,
            method=self.planner.method,
            n_samples=self.planner.n_samples,
            min_prob=self.planner.min_prob,
            gamma=self.gamma,
            batch_size=self.batch_size,
            observation_shape=np.array(shape, dtype=np.int64),
            has_observation_shape=self.observation_shape is not None,
        )

    @classmethod
    def load(
        cls, path: str | os.PathLike[str], encoder: Encoder, seed: int | None = None
    ) -> TabularPlannerAgent:
        """An agent from a file written by :meth:`save`, acting through ``encoder``.

        Raises:
            ValueError: the file is not an agent file, or ``encoder.n_codes`` differs
                from the saved model's code count.
        """
        path = os.fspath(path)
        if not os.path.exists(path) and os.path.exists(path + ".npz"):
            path += ".npz"
        with np.load(path, allow_pickle=False) as data:
            if "format_version" not in data or int(data["format_version"]) != FORMAT_VERSION:
                raise ValueError(
                    f"{path} is not a TabularPlannerAgent file of format {FORMAT_VERSION}"
                )
            arrays = {key: data[key] for key in data.files}
        mdp = LatentMDP.from_counts(arrays["counts"])
        if getattr(encoder, "n_codes", None) != mdp.n_codes:
            raise ValueError(
                f"{path} holds a latent MDP over {mdp.n_codes} codes but the encoder has "
                f"n_codes={getattr(encoder, 'n_codes', None)}: load it with the encoder it "
                "was learned with"
            )
        agent = cls(
            encoder,
            mdp.n_actions,
            mdp=mdp,
            method=str(arrays["method"]),
            n_samples=int(arrays["n_samples"]),
            min_prob=float(arrays["min_prob"]),
            gamma=float(arrays["gamma"]),
            observation_shape=(
                tuple(arrays["observation_shape"].tolist())
                if bool(arrays["has_observation_shape"])
                else None
            ),
            batch_size=int(arrays["batch_size"]),
            seed=seed,
        )
        agent.reward_sums[:] = arrays["reward_sums"]
        agent.terminal_counts[:] = arrays["terminal_counts"]
        goal = int(arrays["goal"])
        agent.goal = None if goal < 0 else goal
        return agent
