"""The planning policy of Algorithm 2: goal-seeking trajectories with one random action."""

from __future__ import annotations

import math

import numpy as np

from acstate_wrapper.planning.latent_mdp import LatentMDP
from acstate_wrapper.planning.planner import Planner, sample_goal

RANDOM_STEPS = ("first", "uniform")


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
