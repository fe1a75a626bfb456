"""The periodic cart among distractor carts: an Ex-BMDP where AC-State's codes are not Markov.

One controlled cart and ``num_exo`` distractor carts each run round their own copy of
the ring track (:mod:`exo_envs.cart.ring`). The action moves the controlled cart only;
every distractor takes its own uniformly random action from ``env.np_random`` on every
step, before the step's observation is drawn.

Checked against the authors' code (``midi-lab/acdf``, ``periodic_cart_builder.py`` and
``periodic_cart_env.py``): the same ring (half period 5, 40 positions, clockwise from
the top left), the same junction table and jump-then-move-on rule, 8 distractors with
their own random actions, and the same observation: each cart's ring picture, the
controlled one first, side by side (they concatenate the nine 11 x 11 pictures along
the width: 11 x 99), one value per cell. Differences: the values (theirs track 2,
junctions 3, cart 9; here 60, 150, 255 on ``uint8``), and their runs put all carts at
random positions again every 200 steps, where this env runs on until truncated.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, SupportsFloat

import numpy as np
from gymnasium import spaces

from exo_envs.cart.ring import DEFAULT_JUMPS, Ring
from exo_envs.core import ExoBMDPEnv
from exo_envs.validation import MAX_NUM_EXO, check_choice, check_frame_bytes, check_int

OBS_TYPES = ("pixels", "grid")
RENDER_SCALE = 8
"""Pixels per ring cell in rendered frames."""
CONTROLLED_TINT = np.array([1.0, 0.35, 0.35])
"""Rendered frames tint the controlled ring red (the observation does not)."""


class PeriodicCartEnv(ExoBMDPEnv[np.ndarray]):
    """A cart on a ring with junction jumps, beside carts that move at random.

    ## Description
    The periodic-cart environment of Levine, Stone and Zhang ("Multistep Inverse Is Not
    All You Need", 2024). The control-endogenous state is the controlled cart's position
    on a ring of ``8 * half_period`` cells (40 by default); the exogenous state is the
    positions of ``num_exo`` distractor carts on rings of their own, each driven by its
    own random actions. The action matters only at the 8 junctions, where action 1 jumps
    to another junction (``jumps``) and then moves on; elsewhere the cart moves one cell
    clockwise whatever the action. All carts look alike.

    ## Action Space
    ``Discrete(2)``: 0 move on, 1 take the junction's jump (move on elsewhere).

    ## Observation Space
    Each cart's ring picture (track 60, junctions 150, the cart 255), the controlled one
    leftmost. ``obs_type="grid"`` (the paper's observation, used by ``acstate bench
    acdf``): ``Box(0, 255, (2h + 1, (2h + 1) * (1 + num_exo)), uint8)``, one value per
    ring cell (11 x 99 by default; fast on a CPU). ``obs_type="pixels"`` (default, an
    image as the other built-in envs give and SB3's checker expects): the same picture
    as a grey RGB image, each cell ``cell_pixels`` pixels a side (``uint8[44, 396, 3]``
    by default).

    ## Rewards
    Always 0 (reward-free).

    ## Termination
    Never (one endless trajectory); truncation only from ``max_episode_steps``.

    ## Ground truth in ``info`` (for evaluation only)
    ``endo_state`` (int position) and ``exo_state`` (``int64[num_exo]`` positions).

    ## Registered Configurations
    ``ExoEnvs/PeriodicCart-v0``.

    Example:
        >>> env = PeriodicCartEnv(obs_type="grid")
        >>> obs, info = env.reset(seed=0, options={"endo_state": 0})
        >>> obs.shape, obs.dtype, env.num_endo_states, env.endo_transition(0, 1)
        ((11, 99), dtype('uint8'), 40, 31)
    """

    def __init__(
        self,
        half_period: int = 5,
        num_exo: int = 8,
        jumps: Sequence[int] = DEFAULT_JUMPS,
        start: int | None = None,
        obs_type: str = "pixels",
        cell_pixels: int = 4,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(render_mode)
        self.ring = Ring(half_period, jumps)
        self.num_exo = check_int(num_exo, "num_exo", 0, MAX_NUM_EXO)
        n = self.ring.num_positions
        self.start = None if start is None else check_int(start, "start", 0, n - 1)
        self.obs_type = check_choice(obs_type, "obs_type", OBS_TYPES)
        self.cell_pixels = check_int(cell_pixels, "cell_pixels", low=1)
        self.action_space = spaces.Discrete(2)
        shape = (self.ring.side + 1, (self.ring.side + 1) * (1 + self.num_exo))
        if self.obs_type == "pixels":
            shape = (shape[0] * self.cell_pixels, shape[1] * self.cell_pixels, 3)
            check_frame_bytes(
                shape,
                f"cell_pixels={self.cell_pixels} with num_exo={self.num_exo}",
                "use a smaller cell_pixels, fewer exogenous carts, or obs_type='grid'",
            )
        self.observation_space = spaces.Box(0, 255, shape, np.uint8)
        self._positions = np.zeros(1 + self.num_exo, dtype=np.int64)

    # ------------------------------------------------------------ ground truth
    @property
    def num_endo_states(self) -> int:
        return self.ring.num_positions

    @property
    def endo_start_state(self) -> int:
        return 0 if self.start is None else self.start

    def endo_transition(self, state: int, action: int) -> int:
        return self.ring.step(state, action)

    def action_names(self) -> list[str]:
        return ["move_on", "jump"]

    # ------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Every cart starts at a uniformly random position (the controlled one at
        ``start`` if set); ``options={"endo_state": s}`` puts the controlled cart at ``s``."""
        super().reset(seed=seed)
        self._positions[:] = self.np_random.integers(self.num_endo_states, size=1 + self.num_exo)
        if options and "endo_state" in options:
            self._positions[0] = check_int(
                options["endo_state"], "options['endo_state']", 0, self.num_endo_states - 1
            )
        elif self.start is not None:
            self._positions[0] = self.start
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        action = self._check_action(action)
        actions = np.empty(1 + self.num_exo, dtype=np.int64)
        actions[0] = action
        actions[1:] = self.np_random.integers(2, size=self.num_exo)
        self._positions[:] = self.ring.table[self._positions, actions]
        return self._observation(), 0.0, False, False, self._info()

    def _observation(self) -> np.ndarray:
        grid = self.ring.pictures(self._positions)
        if self.obs_type == "grid":
            return grid
        return _upscale(np.repeat(grid[..., None], 3, axis=2), self.cell_pixels)

    def _info(self) -> dict[str, Any]:
        return {"endo_state": int(self._positions[0]), "exo_state": self._positions[1:].copy()}

    def _render_frame(self) -> np.ndarray:
        grid = self.ring.pictures(self._positions)
        frame = np.repeat(grid[..., None], 3, axis=2).astype(np.float64)
        frame[:, : self.ring.side + 1] *= CONTROLLED_TINT
        return _upscale(frame.astype(np.uint8), RENDER_SCALE)


def _upscale(image: np.ndarray, scale: int) -> np.ndarray:
    """Nearest-neighbour enlargement of the first two axes by ``scale``."""
    return np.ascontiguousarray(np.repeat(np.repeat(image, scale, axis=0), scale, axis=1))
