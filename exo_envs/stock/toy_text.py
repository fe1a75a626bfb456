"""Ground truth of Gymnasium's toy-text envs (FrozenLake, CliffWalking, Taxi): the state ``s``.

``num_endo_states`` is ``nS`` and the transition table comes from ``P`` (the env must be
deterministic: ``is_slippery=False``, Taxi without ``is_rainy`` or ``fickle_passenger``).
Taxi's ``s`` also holds the destination, drawn at reset, which no action changes and on
which the cab's and the passenger's moves do not depend (a drop-off at the destination
leaves the passenger there, as at any other stand): it is exogenous, so Taxi's
control-endogenous state is ``s // 4``, the cab's cell and the passenger's place (125
states), while the frame, which draws the destination, is a function of ``s``
(``info["frame_state"]``, which the frame cache is keyed by).

Frames come from a private copy of the env's renderer, so the agent's env never holds a
pygame surface (it stays picklable) and the frame is a function of ``s`` alone. Taxi's
renderer draws the cab facing its last move, which ``s`` does not hold (measured in
``tests/test_suite.py``: two frames of one state differ at 48x48); ``canonical=True`` (the
default) draws every state facing south, ``canonical=False`` the stock way.
FrozenLake's renderer hides the agent in a hole, so the hole states look alike; they end
the episode, so a random-policy trajectory never shows them (its next frame is the reset).

Example:
    >>> import gymnasium as gym
    >>> env = ToyTextGroundTruth(gym.make("FrozenLake-v1", is_slippery=False))
    >>> _, info = env.reset(seed=0)
    >>> info["endo_state"], env.num_endo_states, env.endo_transition(0, 2)
    (0, 16, 1)
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np

from exo_envs.stock.ground_truth import GroundTruth

TOY_TEXT_CLASSES = ("FrozenLakeEnv", "CliffWalkingEnv", "TaxiEnv")
TAXI_DESTINATIONS = 4
"""Taxi's ``s`` is ``TAXI_DESTINATIONS * (cell, passenger) + destination``."""


def transition_table(unwrapped: Any) -> np.ndarray:
    """``int64[nS, nA]`` from a toy-text ``P``, or raise if any move is stochastic."""
    n_states, n_actions = int(unwrapped.observation_space.n), int(unwrapped.action_space.n)
    table = np.zeros((n_states, n_actions), dtype=np.int64)
    for s in range(n_states):
        for a in range(n_actions):
            outcomes = [o for o in unwrapped.P[s][a] if o[0] > 0]
            if len({int(o[1]) for o in outcomes}) != 1:
                raise ValueError(
                    f"{type(unwrapped).__name__} is stochastic (state {s}, action {a} leads to "
                    f"{[int(o[1]) for o in outcomes]}); an Ex-BMDP needs deterministic control: "
                    "make it with is_slippery=False (FrozenLake, CliffWalking) or "
                    "is_rainy=False (Taxi)"
                )
            table[s, a] = int(outcomes[0][1])
    return table


def without_destination(table: np.ndarray) -> np.ndarray:
    """Taxi's ``int64[500, 6]`` table of ``s`` as the table of ``s // 4``, or raise if the
    destination changes or the cab and passenger move differently for some destination.

    Example:
        >>> import gymnasium as gym
        >>> table = transition_table(gym.make("Taxi-v4").unwrapped)
        >>> without_destination(table).shape
        (125, 6)
    """
    n = TAXI_DESTINATIONS
    states = np.arange(len(table))[:, None]
    by_destination = (table // n).reshape(-1, n, table.shape[1])
    if (table % n != states % n).any() or (by_destination != by_destination[:, :1]).any():
        raise ValueError("this Taxi's destination is not exogenous: its moves depend on it")
    return by_destination[:, 0]


class ToyTextGroundTruth(GroundTruth):
    """Ground truth and canonical frames of a toy-text env.

    Args:
        env: a ``FrozenLake``, ``CliffWalking`` or ``Taxi`` env, deterministic.
        canonical: draw each state one way (Taxi's cab always facing south); ``False``
            draws the cab facing its last move, as the stock renderer does.

    Raises:
        TypeError: not one of those envs.
        ValueError: a stochastic one.
    """

    def __init__(self, env: gym.Env, canonical: bool = True) -> None:
        unwrapped = env.unwrapped
        if type(unwrapped).__name__ not in TOY_TEXT_CLASSES:
            raise TypeError(
                f"ToyTextGroundTruth supports {TOY_TEXT_CLASSES}, got {type(unwrapped).__name__}"
                ": use GroundTruth(env, state_fn=...) for other envs"
            )
        if getattr(unwrapped, "fickle_passenger", False):
            raise ValueError(
                "Taxi with fickle_passenger=True changes the destination at random; an Ex-BMDP "
                "needs deterministic control: make it with fickle_passenger=False"
            )
        table = transition_table(unwrapped)
        self._exo_values = TAXI_DESTINATIONS if type(unwrapped).__name__ == "TaxiEnv" else 1
        if self._exo_values > 1:
            table = without_destination(table)
        super().__init__(env, num_states=len(table))
        gym.utils.RecordConstructorArgs.__init__(self, canonical=canonical)
        self._table: np.ndarray = table
        self.canonical = bool(canonical)
        self._renderer: Any = None

    def read_state(self) -> Any:
        return int(self.env.unwrapped.s) // self._exo_values

    @property
    def frames_follow_state(self) -> bool:
        """False only for Taxi's stock frames: its cab faces its last move."""
        return self.canonical or not hasattr(self.env.unwrapped, "taxi_orientation")

    def endo_transition(self, state: int, action: int) -> int:
        return int(self._table[state, action])

    def endo_transition_table(self) -> np.ndarray:
        return self._table

    @property
    def endo_start_state(self) -> int:
        """The most likely start state (``argmax`` of the initial distribution)."""
        start = np.asarray(self.env.unwrapped.initial_state_distrib, dtype=np.float64)
        return int(np.argmax(start.reshape(-1, self._exo_values).sum(axis=1)))

    def set_endo_state(self, state: int) -> Any:
        """Put the env in ``state``, keeping the exogenous part (Taxi's destination)."""
        unwrapped = self.env.unwrapped
        unwrapped.s = int(state) * self._exo_values + int(unwrapped.s) % self._exo_values
        unwrapped.lastaction = None
        return int(unwrapped.s)

    def frame_state(self) -> int:
        """The stock state ``s``, which the frame is drawn from (with Taxi's destination)."""
        return int(self.env.unwrapped.s)

    @property
    def render_mode(self) -> str | None:
        return "rgb_array"

    def render(self) -> np.ndarray:
        """The frame of the current state, drawn by a private copy of the env's renderer."""
        live = self.env.unwrapped
        if self._renderer is None:
            self._renderer = copy.copy(live)  # shares P and the map; owns its surfaces
            for name in ("window_surface", "window", "clock"):
                if hasattr(self._renderer, name):
                    setattr(self._renderer, name, None)
            self._renderer.render_mode = "rgb_array"
        renderer = self._renderer
        renderer.s = live.s
        renderer.lastaction = None if self.canonical else live.lastaction
        if self.canonical and hasattr(renderer, "taxi_orientation"):
            renderer.taxi_orientation = 0
        return renderer.render()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # pygame surfaces do not pickle; redrawn on demand
        return state
