"""Distractor panel: copies of the same env, driven by their own random actions, beside it.

The nine-maze construction on any env: the agent's frame and ``copies`` more frames of
independent copies of its env, tiled in a row, a column or a near-square grid (empty
slots black). Every copy takes uniformly random actions from the panel's own stream and
resets itself when its episode ends; the agent's actions only ever go to the agent's env.
The copies restart (with seeds from the stream) only at a seeded reset, so when the
agent's episodes end does not touch them. ``info["exo_state"]`` gets the copies'
``info["endo_state"]`` (-1 where a copy reports none).

Example:
    >>> import gymnasium as gym
    >>> from exo_envs.noise.pixels import Pixels
    >>> env = Panel(Pixels(gym.make("CartPole-v1", render_mode="rgb_array"), size=32), copies=3)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["exo_state"].shape
    ((64, 64, 3), (3,))
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from exo_envs.noise.stream import NoiseWrapper, frame_space_shape
from exo_envs.validation import check_choice, check_int

LAYOUTS = ("grid", "row", "column")
MAX_SEED = 2**31 - 1


@dataclass(frozen=True)
class PanelConfig:
    """Settings of :class:`Panel`.

    Attributes:
        copies: how many distractor copies of the env (>= 1).
        layout: ``grid`` (near-square), ``row`` or ``column``.
        agent_slot: which tile shows the agent, in ``[0, copies]``.
    """

    copies: int = 3
    layout: str = "grid"
    agent_slot: int = 0

    def __post_init__(self) -> None:
        check_int(self.copies, "copies", low=1)
        check_choice(self.layout, "layout", LAYOUTS)
        check_int(self.agent_slot, "agent_slot", low=0, high=self.copies)

    def grid(self) -> tuple[int, int]:
        """Tiles down and across."""
        tiles = self.copies + 1
        if self.layout == "row":
            return 1, tiles
        if self.layout == "column":
            return tiles, 1
        across = math.ceil(math.sqrt(tiles))
        return math.ceil(tiles / across), across


class Panel(NoiseWrapper):
    """Tile the agent's frame with the frames of randomly driven copies of its env.

    Args:
        env: an env with ``uint8[H, W, 3]`` observations and a ``Discrete`` action space.
        copies, layout, agent_slot: see :class:`PanelConfig`.
        make_copy: builds one copy (same observation space); ``None``: ``copy.deepcopy``
            of ``env`` as it is now (before any render, for envs that hold pygame surfaces).
        stream: see :class:`~exo_envs.noise.stream.NoiseWrapper`.

    Raises:
        TypeError: the action space is not ``Discrete``, a copy cannot be made, or a copy's
            frames differ in shape.
    """

    kind: ClassVar[str] = "panel"

    def __init__(
        self,
        env: gym.Env,
        copies: int = 3,
        layout: str = "grid",
        agent_slot: int = 0,
        make_copy: Callable[[], gym.Env] | None = None,
        stream: int = 0,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, copies=copies, layout=layout, agent_slot=agent_slot, stream=stream
        )
        super().__init__(env, stream)
        self.config = PanelConfig(copies, layout, agent_slot)
        if not isinstance(env.action_space, gym.spaces.Discrete):
            raise TypeError(
                f"Panel drives its copies with uniformly random actions and needs a Discrete "
                f"action space, got {env.action_space}: discretise the actions first (e.g. "
                "gymnasium.wrappers.TransformAction onto a Discrete space)"
            )
        self.copies = [self._make_copy(env, make_copy) for _ in range(self.config.copies)]
        self._n_actions = [int(c.action_space.n) for c in self.copies]
        self._frames = [np.zeros((*self.frame_shape, 3), np.uint8) for _ in self.copies]
        self._endo = np.full(self.config.copies, -1.0)
        rows, cols = self.config.grid()
        height, width = self.frame_shape
        self.observation_space = gym.spaces.Box(0, 255, (rows * height, cols * width, 3), np.uint8)
        self._canvas = np.zeros(self.observation_space.shape, np.uint8)
        self._slots = [((i // cols) * height, (i % cols) * width) for i in range(rows * cols)]

    def _make_copy(self, env: gym.Env, make_copy: Callable[[], gym.Env] | None) -> gym.Env:
        try:
            clone = copy.deepcopy(env) if make_copy is None else make_copy()
        except (TypeError, AttributeError) as error:
            raise TypeError(
                f"Panel cannot copy {env} ({error}): pass make_copy=, a function that builds "
                "a fresh copy of the env"
            ) from None
        if not isinstance(clone.action_space, gym.spaces.Discrete):
            raise TypeError(f"Panel copies need a Discrete action space, got {clone.action_space}")
        if frame_space_shape(clone.observation_space, "a Panel copy") != self.frame_shape:
            raise TypeError(
                f"Panel copies must give {self.frame_shape} frames like the env, got "
                f"{clone.observation_space}"
            )
        return clone

    def _start(self, rng: np.random.Generator) -> None:
        seeds = rng.integers(MAX_SEED, size=len(self.copies))
        for i, (clone, seed) in enumerate(zip(self.copies, seeds, strict=True)):
            frame, info = clone.reset(seed=int(seed))
            self._keep(i, frame, info)

    def _advance(self, rng: np.random.Generator) -> None:
        actions = [int(rng.integers(n)) for n in self._n_actions]
        for i, (clone, action) in enumerate(zip(self.copies, actions, strict=True)):
            frame, _, terminated, truncated, info = clone.step(action)
            if terminated or truncated:
                frame, info = clone.reset()
            self._keep(i, frame, info)

    def _keep(self, i: int, frame: np.ndarray, info: dict[str, Any]) -> None:
        self._frames[i] = frame
        self._endo[i] = float(info.get("endo_state", -1))

    def _tile(self, frame: np.ndarray, others: list[np.ndarray | None]) -> np.ndarray:
        out = self._canvas.copy()
        height, width = self.frame_shape
        tiles = [*others[: self.config.agent_slot], frame, *others[self.config.agent_slot :]]
        for (row, col), tile in zip(self._slots, tiles, strict=False):
            if tile is not None:
                out[row : row + height, col : col + width] = tile
        return out

    def draw(self, frame: np.ndarray) -> np.ndarray:
        return self._tile(frame, list(self._frames))

    def draw_removed(self, frame: np.ndarray) -> np.ndarray:
        return self._tile(frame, [None] * len(self.copies))

    def exo_state(self) -> np.ndarray:
        return self._endo.copy()

    def close(self) -> None:
        for clone in self.copies:
            clone.close()
        super().close()
