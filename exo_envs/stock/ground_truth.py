"""Ground truth for any env: ``info["endo_state"]`` from a state function, and its dynamics.

:class:`GroundTruth` is the wrapper a user puts on their own env; the stock adapters
(:mod:`~exo_envs.stock.toy_text`, :mod:`~exo_envs.stock.minigrid_adapter`) are
subclasses that know the state, its count and its transition table. The surface matches
the built-in envs of :mod:`exo_envs.core`: ``num_endo_states``, ``endo_transition(s, a)``,
``endo_transition_table()``, ``info["endo_state"]`` and
``reset(options={"endo_state": s})`` (a ``ValueError`` where it cannot be honoured).
On a wrapper stack, reach it with ``env.get_wrapper_attr("endo_transition_table")``; the
registered suite (:class:`~exo_envs.stock.env.StockExoEnv`) has it on ``env.unwrapped``.

Example:
    >>> import gymnasium as gym
    >>> env = GroundTruth(gym.make("CliffWalking-v1"), state_fn=lambda e: e.unwrapped.s)
    >>> _, info = env.reset(seed=0)
    >>> info["endo_state"]
    36
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from exo_envs.validation import check_int


class GroundTruth(gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """Report ``info["endo_state"] = state_fn(env)`` after every reset and step.

    Args:
        env: any env.
        state_fn: maps the env to its control-endogenous state, an ``int`` id
            (``0 .. num_states - 1`` when ``num_states`` is given).
        num_states: how many states there are, where known.
        transition: ``transition(s, a) -> s'``, the deterministic endogenous dynamics.
        set_state: ``set_state(env, s) -> observation``: puts the env in state ``s``, so that
            ``reset(options={"endo_state": s})`` can be honoured.

    Raises:
        TypeError: ``state_fn`` returns something other than an int.
        ValueError: a state outside ``[0, num_states)``, or an ``endo_state`` reset option
            without ``set_state``.
    """

    def __init__(
        self,
        env: gym.Env,
        state_fn: Callable[[gym.Env], int] | None = None,
        num_states: int | None = None,
        transition: Callable[[int, int], int] | None = None,
        set_state: Callable[[gym.Env, int], Any] | None = None,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, num_states=num_states)
        super().__init__(env)
        if state_fn is None and type(self).read_state is GroundTruth.read_state:
            raise TypeError("GroundTruth needs state_fn=, a function env -> int state id")
        self._state_fn = state_fn
        self._num_states = None if num_states is None else check_int(num_states, "num_states", 1)
        self._transition = transition
        self._set_state = set_state
        self._table: np.ndarray | None = None

    # ------------------------------------------------------------ the state
    def read_state(self) -> Any:
        """The raw value of the state function (subclasses compute it directly)."""
        assert self._state_fn is not None
        return self._state_fn(self.env)

    def endo_state(self) -> int:
        """The current control-endogenous state id, checked."""
        state = self.read_state()
        if isinstance(state, np.ndarray) and state.shape == () and state.dtype.kind in "iu":
            state = state.item()
        if isinstance(state, (bool, np.bool_)) or not isinstance(state, (int, np.integer)):
            raise TypeError(
                f"the state function must return an int state id, got {state!r} of type "
                f"{type(state).__name__}: map your state to an int (e.g. np.ravel_multi_index "
                "for a grid cell, or a dict of the states seen)"
            )
        n = self.num_endo_states if self.has_num_states else None
        if n is not None and not 0 <= state < n:
            raise ValueError(f"the state function returned {state}, outside [0, {n})")
        return int(state)

    @property
    def has_num_states(self) -> bool:
        """Whether :attr:`num_endo_states` is known."""
        return self._num_states is not None

    @property
    def num_endo_states(self) -> int:
        """How many control-endogenous states there are."""
        if self._num_states is None:
            raise AttributeError("num_endo_states is unknown: pass num_states= to GroundTruth")
        return self._num_states

    def endo_transition(self, state: int, action: int) -> int:
        """The state that ``action`` leads to from ``state``."""
        if self._transition is None:
            raise AttributeError("endo_transition is unknown: pass transition= to GroundTruth")
        return int(self._transition(state, action))

    def endo_transition_table(self) -> np.ndarray:
        """``int64[num_endo_states, num_actions]``: :meth:`endo_transition` of every pair."""
        if self._table is None:
            n_actions = int(self.action_space.n)
            self._table = np.array(
                [
                    [self.endo_transition(s, a) for a in range(n_actions)]
                    for s in range(self.num_endo_states)
                ],
                dtype=np.int64,
            ).reshape(self.num_endo_states, n_actions)
        return self._table

    def set_endo_state(self, state: int) -> Any:
        """Put the env in ``state``; returns the env's observation there."""
        if self._set_state is None:
            raise ValueError(
                "reset(options={'endo_state': ...}) cannot be honoured: this GroundTruth has no "
                "set_state= (a function (env, s) -> observation that puts the env in state s)"
            )
        return self._set_state(self.env, state)

    # ------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        options = dict(options or {})
        target = options.pop("endo_state", None)
        obs, info = self._reset_env(seed, options or None)
        if target is not None:
            n = self.num_endo_states if self.has_num_states else None
            target = check_int(target, "options['endo_state']", 0, None if n is None else n - 1)
            obs = self.set_endo_state(target)
        return obs, self.ground_truth_info(info)

    def _reset_env(self, seed: int | None, options: dict[str, Any] | None) -> tuple[Any, dict]:
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self.ground_truth_info(info)

    def frame_state(self) -> int | None:
        """The state the frame is drawn from, where it holds more than the endogenous
        state (an exogenous part the frame shows: Taxi's destination); None where the
        frame is a function of the endogenous state. Reported as ``info["frame_state"]``,
        which the :class:`~exo_envs.noise.pixels.Pixels` frame cache keys by."""
        return None

    @property
    def frames_follow_state(self) -> bool:
        """Whether every frame is drawn from the state alone (:meth:`frame_state`, else
        the endogenous state), so that the frame cache may key frames by it."""
        return True

    def ground_truth_info(self, info: dict[str, Any]) -> dict[str, Any]:
        """``info`` with ``endo_state`` (and ``frame_state``, where there is one)."""
        frame = self.frame_state()
        extra = {} if frame is None else {"frame_state": frame}
        return {**info, "endo_state": self.endo_state(), **extra}
