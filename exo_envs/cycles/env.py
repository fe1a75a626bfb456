"""Tabular cycles seen with a noise bit: the Ex-BMDPs where AC-State needs a long horizon.

The hidden state moves on the cycles of one of the :mod:`~exo_envs.cycles.constructions`;
the observation is its one-hot code plus an exogenous bit that flips with probability
``flip_prob`` every step, independently of everything else.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import numpy as np
from gymnasium import spaces

from exo_envs.core import ExoBMDPEnv
from exo_envs.cycles.constructions import CONSTRUCTIONS
from exo_envs.validation import check_choice, check_float, check_int

CELL_PIXELS = 16
"""Side of one state's square in rendered frames."""


class TabularCyclesEnv(ExoBMDPEnv[np.ndarray]):
    """A hidden state on cycles, observed as a one-hot vector beside a flipping noise bit.

    ## Description
    The three tabular constructions of Levine, Stone and Zhang ("Multistep Inverse Is Not
    All You Need", 2024): ``construction="periodic"`` (5 states, two 3-cycles through 0),
    ``"single_prime"`` (5 states, cycles of 5 and 3) and ``"double_prime"`` (10 states,
    two linked 5-cycles); see :mod:`exo_envs.cycles.constructions`. The
    control-endogenous state is the hidden state; the exogenous state is one bit that
    flips with probability ``flip_prob`` each step.

    ## Action Space
    ``Discrete(2)``; in most states the action does not matter.

    ## Observation Space
    ``Box(0, 1, (num_states + 1,), float32)``: the one-hot hidden state, then the bit.

    ## Rewards
    Always 0 (reward-free).

    ## Termination
    Never (one endless trajectory); truncation only from ``max_episode_steps``.

    ## Ground truth in ``info`` (for evaluation only)
    ``endo_state`` (int) and ``exo_state`` (int, the noise bit).

    ## Registered Configurations
    ``ExoEnvs/PeriodicCycles-v0``, ``ExoEnvs/SinglePrimeCycles-v0``,
    ``ExoEnvs/DoublePrimeCycles-v0``.

    Example:
        >>> env = TabularCyclesEnv("periodic")
        >>> obs, info = env.reset(seed=0, options={"endo_state": 0})
        >>> obs.tolist()[:5], env.endo_transition(0, 1)
        ([1.0, 0.0, 0.0, 0.0, 0.0], 3)
    """

    def __init__(
        self,
        construction: str = "periodic",
        flip_prob: float = 0.25,
        start: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(render_mode)
        self.construction = check_choice(construction, "construction", CONSTRUCTIONS)
        self.flip_prob = check_float(flip_prob, "flip_prob", low=0.0, high=1.0)
        self.table = CONSTRUCTIONS[construction]()
        n_states = len(self.table)
        self.start = None if start is None else check_int(start, "start", 0, n_states - 1)
        self.action_space = spaces.Discrete(self.table.shape[1])
        self.observation_space = spaces.Box(0.0, 1.0, (n_states + 1,), np.float32)
        self._state, self._bit = 0, 0

    # ------------------------------------------------------------ ground truth
    @property
    def num_endo_states(self) -> int:
        return len(self.table)

    @property
    def endo_start_state(self) -> int:
        return 0 if self.start is None else self.start

    def endo_transition(self, state: int, action: int) -> int:
        return int(self.table[state, action])

    # ------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start in a uniformly random state (or ``start``); ``options={"endo_state": s}``
        starts in ``s``."""
        super().reset(seed=seed)
        rng = self.np_random
        self._state = int(rng.integers(self.num_endo_states))
        self._bit = int(rng.integers(2))
        if options and "endo_state" in options:
            self._state = check_int(
                options["endo_state"], "options['endo_state']", 0, self.num_endo_states - 1
            )
        elif self.start is not None:
            self._state = self.start
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        action = self._check_action(action)
        self._state = self.endo_transition(self._state, action)
        self._bit ^= int(self.np_random.random() < self.flip_prob)
        return self._observation(), 0.0, False, False, self._info()

    def _observation(self) -> np.ndarray:
        obs = np.zeros(self.num_endo_states + 1, dtype=np.float32)
        obs[self._state] = 1.0
        obs[-1] = self._bit
        return obs

    def _info(self) -> dict[str, Any]:
        return {"endo_state": self._state, "exo_state": self._bit}

    def _render_frame(self) -> np.ndarray:
        """A row of grey squares, the current state white, then the bit (red when set)."""
        row = np.full((self.num_endo_states + 1, 3), 60, dtype=np.uint8)
        row[self._state] = 255
        row[-1] = (220, 40, 40) if self._bit else (40, 40, 40)
        frame = np.repeat(np.repeat(row[None], CELL_PIXELS, axis=0), CELL_PIXELS, axis=1)
        return np.ascontiguousarray(frame)
