"""The base of every noise wrapper: its own random stream, its exogenous state, the shift.

A noise wrapper draws its randomness from a generator of its own, seeded from the
``reset`` seed through a :class:`numpy.random.SeedSequence` whose spawn key no one else
uses. The agent's env is seeded with ``SeedSequence(seed)`` itself and
:func:`acstate_wrapper.data.collect_random` draws its actions from
``SeedSequence(seed).spawn(1)[0]`` (spawn key ``(0,)``); the noise keys start with
:data:`NOISE_SPAWN_KEY`, so no noise stream can replay the agent's draws or its actions.
``reset(seed=None)`` (an episode boundary) leaves the noise running: the noise of step
``t`` is a function of the seed and ``t`` only, never of when the agent's episodes end.

Example:
    >>> import numpy as np
    >>> a = noise_generator(0, "overlay").integers(1000, size=3)
    >>> b = noise_generator(0, "overlay").integers(1000, size=3)
    >>> c = noise_generator(0, "lighting").integers(1000, size=3)
    >>> bool((a == b).all()), bool((a == c).all())
    (True, False)
    >>> agent = np.random.default_rng(np.random.SeedSequence(0).spawn(1)[0])
    >>> bool((agent.integers(1000, size=3) == a).all())
    False
"""

from __future__ import annotations

import zlib
from abc import abstractmethod
from typing import Any, ClassVar, SupportsFloat

import gymnasium as gym
import numpy as np

from exo_envs.validation import check_choice, check_int

NOISE_SPAWN_KEY = 0x65786F6E
"""First element of every noise stream's spawn key (``"exon"``): far from the small
integers that ``SeedSequence.spawn`` hands out."""

SHIFT_MODES = ("move", "change", "remove")
"""What a distribution shift does to a noise layer: ``move`` mirrors it left to right,
``change`` permutes its colour channels, ``remove`` takes it away."""

_CHANGE = np.array([2, 0, 1])  # channel permutation of the "change" shift ...
_UNCHANGE = np.argsort(_CHANGE)  # ... and its inverse


def noise_generator(seed: int | None, kind: str, stream: int = 0) -> np.random.Generator:
    """The generator of noise ``kind`` (instance ``stream``) for reset seed ``seed``.

    ``seed=None`` draws fresh OS entropy, as Gymnasium does for an unseeded env.
    """
    key = (NOISE_SPAWN_KEY, zlib.crc32(kind.encode()), stream)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def frame_space_shape(space: gym.Space, who: str) -> tuple[int, int]:
    """``(height, width)`` of a ``uint8[H, W, 3]`` Box space, or raise naming the fix."""
    if not (
        isinstance(space, gym.spaces.Box)
        and space.dtype == np.uint8
        and len(space.shape) == 3
        and space.shape[2] == 3
    ):
        raise TypeError(
            f"{who} needs uint8[H, W, 3] frames, got the observation space {space}; wrap the "
            "env with exo_envs.noise.Pixels(env, size=48) first"
        )
    return int(space.shape[0]), int(space.shape[1])


class NoiseWrapper(gym.Wrapper[np.ndarray, Any, np.ndarray, Any], gym.utils.RecordConstructorArgs):
    """A layer of exogenous noise over ``uint8[H, W, 3]`` frames, moved by its own stream.

    Subclasses implement :meth:`_start` (draw the noise state at a seeded reset),
    :meth:`_advance` (one step of the noise process), :meth:`draw` (the noisy frame) and
    :meth:`exo_state`. The base seeds the stream, appends :meth:`exo_state` to
    ``info["exo_state"]`` and applies a distribution shift set by
    :class:`~exo_envs.noise.shift.Shift`.

    Args:
        env: an env with ``uint8[H, W, 3]`` observations (see :class:`Pixels`).
        stream: tells two wrappers of the same kind in one stack apart (their noise
            differs); 0 for the first.
    """

    kind: ClassVar[str]
    """Name of the noise kind, also the name of its stream."""

    def __init__(self, env: gym.Env, stream: int = 0) -> None:
        super().__init__(env)
        self.frame_shape = frame_space_shape(env.observation_space, type(self).__name__)
        self.stream = check_int(stream, "stream", low=0)
        self._rng: np.random.Generator | None = None
        self.shift_mode: str | None = None

    # ------------------------------------------------------------ the process
    @abstractmethod
    def _start(self, rng: np.random.Generator) -> None:
        """Draw the initial noise state (called at a seeded reset)."""

    @abstractmethod
    def _advance(self, rng: np.random.Generator) -> None:
        """One step of the noise process."""

    @abstractmethod
    def draw(self, frame: np.ndarray) -> np.ndarray:
        """The frame with this noise applied (must not modify ``frame`` in place)."""

    @abstractmethod
    def exo_state(self) -> np.ndarray:
        """The noise state as a 1-D float array of fixed length."""

    def draw_removed(self, frame: np.ndarray) -> np.ndarray:
        """The frame once the shift has removed this noise (the frame itself by default)."""
        return frame

    # ------------------------------------------------------------ the shift
    def set_shift(self, mode: str | None) -> None:
        """Apply a distribution shift from the next frame on (``None``: no shift)."""
        self.shift_mode = None if mode is None else check_choice(mode, "shift mode", SHIFT_MODES)

    def _render(self, frame: np.ndarray) -> np.ndarray:
        if self.shift_mode is None:
            return self.draw(frame)
        if self.shift_mode == "remove":
            return self.draw_removed(frame)
        if self.shift_mode == "move":
            mirrored = np.ascontiguousarray(frame[:, ::-1])
            return np.ascontiguousarray(self.draw(mirrored)[:, ::-1])
        return np.ascontiguousarray(self.draw(frame[..., _CHANGE])[..., _UNCHANGE])

    # ------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None or self._rng is None:
            self._rng = noise_generator(seed, self.kind, self.stream)
            self._start(self._rng)
        return self._render(obs), self._with_exo(info)

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._rng is None:
            raise gym.error.ResetNeeded(f"{type(self).__name__}: call reset() before step()")
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._advance(self._rng)
        return self._render(obs), reward, terminated, truncated, self._with_exo(info)

    def _with_exo(self, info: dict[str, Any]) -> dict[str, Any]:
        inner = np.asarray(info.get("exo_state", np.zeros(0)), dtype=np.float64).ravel()
        return {**info, "exo_state": np.concatenate([inner, self.exo_state()])}
