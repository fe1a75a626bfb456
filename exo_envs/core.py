"""The Ex-BMDP environment base: ground truth for evaluation, action checks, rendering.

Every environment in :mod:`exo_envs` is an Exogenous Block MDP: the observation mixes a
small control-endogenous state ``s`` (moved deterministically by the action) with
exogenous noise ``e`` that no action affects. Subclasses expose the true endogenous
dynamics so that learned representations can be scored against exact ground truth:

* ``num_endo_states`` and ``endo_transition(s, a) -> s'`` on the unwrapped env;
* ``info["endo_state"]`` and ``info["exo_state"]`` after every ``reset`` and ``step``.

The learner never reads them; metrics do.

Rendering follows Gymnasium: ``render_mode="rgb_array"`` returns frames from
``render()``; ``render_mode="human"`` draws every frame in a pygame window from inside
``reset()`` and ``step()`` (the base class arranges it, so no env repeats it), and each
env's ``get_keys_to_action()`` lets :func:`gymnasium.utils.play.play` (or
``python -m exo_envs.play ENV_ID``) drive it from the keyboard.
"""

from __future__ import annotations

import functools
from abc import abstractmethod
from collections.abc import Callable
from typing import Any, ClassVar, Generic, TypeVar

import gymnasium as gym
import numpy as np

from exo_envs.grid import reachable_states
from exo_envs.validation import check_int
from exo_envs.viewer import HumanViewer, key_bindings

ObsType = TypeVar("ObsType")

RENDER_MODES = ("rgb_array", "human")
HUMAN_DRAWN = ("reset", "step")
"""The methods after which ``render_mode="human"`` draws the frame, as Gymnasium does."""


def _shown_to_humans(env: ExoBMDPEnv, method: Callable[..., Any]) -> Callable[..., Any]:
    """``method`` (the class's ``reset`` or ``step``) bound to ``env``, drawing the frame
    after it returns."""

    @functools.wraps(method)
    def shown(*args: Any, **kwargs: Any) -> Any:
        result = method(env, *args, **kwargs)
        env._show_frame()
        return result

    return shown


class ExoBMDPEnv(gym.Env[ObsType, np.int64], Generic[ObsType]):
    """Base class of the Ex-BMDP environments: subclasses define the dynamics and frames."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": 10}
    supports_endo_reset: ClassVar[bool] = True
    """Whether ``reset(options={"endo_state": s})`` starts in ``s`` (else ValueError)."""
    action_space: gym.spaces.Discrete

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self._viewer: HumanViewer | None = None
        self._show_in_reset_and_step()

    def _show_in_reset_and_step(self) -> None:
        """In ``human`` mode, make this env's ``reset`` and ``step`` draw each frame.

        Instance attributes shadow the class's methods, so envs in other modes run the
        class's code unchanged (no per-step cost), a subclass's ``step`` that calls
        ``super().step()`` still draws once, and no subclass repeats the call.
        """
        if self.render_mode == "human":
            for name in HUMAN_DRAWN:
                setattr(self, name, _shown_to_humans(self, getattr(type(self), name)))

    # ------------------------------------------------------------ ground truth
    @property
    @abstractmethod
    def num_endo_states(self) -> int:
        """How many control-endogenous states there are (ids ``0 .. num_endo_states-1``)."""

    @abstractmethod
    def endo_transition(self, state: int, action: int) -> int:
        """The endogenous state that ``action`` leads to from ``state`` (deterministic)."""

    @property
    @abstractmethod
    def endo_start_state(self) -> int:
        """An endogenous state the controlled agent can start in (the root of reachability)."""

    def endo_transition_table(self) -> np.ndarray:
        """``int64[num_endo_states, num_actions]``: ``endo_transition`` for every pair."""
        n_actions = int(self.action_space.n)
        return np.array(
            [
                [self.endo_transition(s, a) for a in range(n_actions)]
                for s in range(self.num_endo_states)
            ],
            dtype=np.int64,
        )

    def reachable_endo_states(self) -> list[int]:
        """Sorted ids of the endogenous states reachable from :attr:`endo_start_state`."""
        table = self.endo_transition_table()
        return reachable_states(table, self.endo_start_state).tolist()

    # ------------------------------------------------------------ episodes
    def _draw_endo_start(
        self,
        options: dict[str, Any] | None,
        start: int | None,
        goal: int | None,
        drawn: int | None = None,
    ) -> int:
        """The controlled state an episode starts in, the same rule in every env:
        ``options["endo_state"]`` (checked; an evaluation aid for planning trials), else
        the fixed ``start``, else uniform over the states other than ``goal``, else
        uniform (``drawn``: a uniform draw the env has made already)."""
        n = self.num_endo_states
        if options and "endo_state" in options:
            return check_int(options["endo_state"], "options['endo_state']", 0, n - 1)
        if start is not None:
            return int(start)
        if goal is not None:
            return int(self.np_random.choice(np.delete(np.arange(n), goal)))
        return int(self.np_random.integers(n)) if drawn is None else int(drawn)

    @staticmethod
    def _goal_outcome(state: int, goal: int | None, info: dict[str, Any]) -> tuple[float, bool]:
        """Reward and termination of the goal task: 1 and terminated on reaching ``goal``
        (with ``info["is_success"]``); without a goal, 0 and never terminated."""
        if goal is None:
            return 0.0, False
        reached = bool(state == goal)
        info["is_success"] = reached
        return float(reached), reached

    # ------------------------------------------------------------ actions
    def _check_action(self, action: Any) -> int:
        """Return ``action`` as an ``int``, or raise naming the allowed values."""
        n = int(self.action_space.n)
        if isinstance(action, np.ndarray) and action.shape in ((), (1,)):
            action = action.reshape(()).item() if action.dtype.kind in "iu" else action
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise TypeError(
                f"action must be an integer in [0, {n}) for {type(self).__name__}, "
                f"got {action!r} of type {type(action).__name__}"
            )
        if not 0 <= action < n:
            raise ValueError(
                f"action must be in [0, {n}) for {type(self).__name__}"
                f" ({self.action_names()}), got {action}"
            )
        return int(action)

    def get_keys_to_action(self) -> dict[tuple[int, ...], int]:
        """Keys for :func:`gymnasium.utils.play.play`: the digit keys 0-9 for the first ten
        actions (envs whose actions are moves bind the arrows instead)."""
        return key_bindings({f"K_{i}": i for i in range(min(10, int(self.action_space.n)))})

    def action_names(self) -> list[str]:
        """Human-readable names of the actions, index by index."""
        return [str(a) for a in range(int(self.action_space.n))]

    # ------------------------------------------------------------ rendering
    @abstractmethod
    def _render_frame(self) -> np.ndarray:
        """The current RGB frame as ``uint8[H, W, 3]``."""

    def render(self) -> np.ndarray | None:
        """``rgb_array``: return the frame; ``human``: show it (``reset`` and ``step``
        already do) and return None."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array' or "
                "'human' to gym.make"
            )
            return None
        if self.render_mode == "rgb_array":
            return self._render_frame()
        self._show_frame()
        return None

    def _show_frame(self) -> None:
        """Draw the current frame in the pygame window (opened on first use)."""
        frame = self._render_frame()
        if self._viewer is None:
            self._viewer = HumanViewer(type(self).__name__, frame.shape)
        self._viewer.show(frame, fps=self.metadata["render_fps"])

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_viewer"] = None  # a pygame window does not survive pickling
        for name in HUMAN_DRAWN:  # nor do bound closures: they are made again
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._show_in_reset_and_step()
