"""A distribution shift at a chosen step: the noise below is moved, changed or removed.

From step ``at_step`` after each reset on (as the arm's ``distractor_shift_step``), or
after the seeded reset when ``per_episode=False``, every noise wrapper under this one
(or those of the ``kinds`` named) draws its shifted variant: ``move`` mirrors the noise
left to right, ``change`` permutes its colour channels, ``remove`` takes it away (a panel
keeps its size with black tiles). The agent's own frame is never altered by the shift.
``info["noise_shifted"]`` says whether the step is after the shift.

Example:
    >>> import gymnasium as gym
    >>> from exo_envs.noise.overlay import Overlay
    >>> from exo_envs.noise.pixels import Pixels
    >>> base = Overlay(Pixels(gym.make("CartPole-v1", render_mode="rgb_array")))
    >>> env = Shift(base, at_step=2, mode="remove")
    >>> _, info = env.reset(seed=0)
    >>> [env.step(0)[4]["noise_shifted"] for _ in range(3)]
    [False, True, True]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym

from exo_envs.noise.stream import SHIFT_MODES, NoiseWrapper
from exo_envs.validation import check_choice, check_int


@dataclass(frozen=True)
class ShiftConfig:
    """Settings of :class:`Shift`.

    Attributes:
        at_step: the first shifted step, counted from the reset (>= 0).
        mode: ``move``, ``change`` or ``remove``.
        kinds: the noise kinds it acts on (``None``: all of them).
        per_episode: count from every reset (True) or from the seeded reset only.
    """

    at_step: int = 1000
    mode: str = "remove"
    kinds: tuple[str, ...] | None = None
    per_episode: bool = True

    def __post_init__(self) -> None:
        check_int(self.at_step, "at_step", low=0)
        check_choice(self.mode, "mode", SHIFT_MODES)


def noise_layers(env: gym.Env) -> list[NoiseWrapper]:
    """The noise wrappers of a wrapper stack, outermost first."""
    layers = []
    while isinstance(env, gym.Wrapper):
        if isinstance(env, NoiseWrapper):
            layers.append(env)
        env = env.env
    return layers


class Shift(gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """Shift the noise of the wrappers below from a chosen step on.

    Args:
        env: a stack with at least one noise wrapper.
        at_step, mode, kinds, per_episode: see :class:`ShiftConfig`.

    Raises:
        ValueError: no noise wrapper (of the ``kinds``) below.
    """

    def __init__(
        self,
        env: gym.Env,
        at_step: int = 1000,
        mode: str = "remove",
        kinds: list[str] | tuple[str, ...] | None = None,
        per_episode: bool = True,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, at_step=at_step, mode=mode, kinds=kinds, per_episode=per_episode
        )
        super().__init__(env)
        self.config = ShiftConfig(
            at_step, mode, None if kinds is None else tuple(kinds), bool(per_episode)
        )
        self.targets = [
            layer
            for layer in noise_layers(env)
            if self.config.kinds is None or layer.kind in self.config.kinds
        ]
        if not self.targets:
            found = [layer.kind for layer in noise_layers(env)]
            raise ValueError(
                f"Shift found no noise wrapper of kinds {self.config.kinds} below it (found "
                f"{found}): put it on top of the noise wrappers it should shift"
            )
        self._steps = 0

    def _set(self) -> bool:
        shifted = self._steps >= self.config.at_step
        for layer in self.targets:
            layer.set_shift(self.config.mode if shifted else None)
        return shifted

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if self.config.per_episode or seed is not None:
            self._steps = 0
        shifted = self._set()
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, {**info, "noise_shifted": shifted}

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        self._steps += 1
        shifted = self._set()
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "noise_shifted": shifted}
