"""The ground truth an env may expose for evaluation, declared once as Protocols.

The learner never reads ground truth; metrics, plots and planning trials do. An env (or
any wrapper around it) declares what it can offer by having these members:

* :class:`EndoDynamics`: ``num_endo_states`` and ``endo_transition_table()``
  (``int64[num_endo_states, n_actions]``, deterministic endogenous dynamics), for the
  dynamics difference error and shortest paths;
* :class:`EndoResettable`: ``supports_endo_reset = True``, promising that
  ``reset(options={"endo_state": s})`` starts in ``s`` (and raises ``ValueError`` for
  an invalid ``s``), for planning trials from chosen starts;
* :class:`CellLayout`: ``cell_of(state) -> (row, col)`` and ``cell_grid_shape``, for
  maps of codes and visits laid out on a grid.

Every step's ``info["endo_state"]`` (an int) is read by data collection, separately.
:func:`ground_truth_of` checks an env once and returns what it found.

Example:
    >>> import gymnasium as gym, exo_envs
    >>> truth = ground_truth_of(gym.make("ExoEnvs/NineMaze-v0", obs_type="grid"))
    >>> truth.num_states, truth.transition_table.shape, truth.resettable, truth.cells.shape
    (36, (36, 4), True, (36, 2))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class EndoDynamics(Protocol):
    """Deterministic endogenous dynamics, known exactly."""

    @property
    def num_endo_states(self) -> int: ...

    def endo_transition_table(self) -> np.ndarray: ...


@runtime_checkable
class EndoResettable(Protocol):
    """``reset(options={"endo_state": s})`` starts in state ``s``."""

    supports_endo_reset: bool


@runtime_checkable
class CellLayout(Protocol):
    """Endogenous states laid out on a grid of cells."""

    @property
    def cell_grid_shape(self) -> tuple[int, int]: ...

    def cell_of(self, state: int) -> tuple[int, int]: ...


@dataclass(frozen=True)
class GroundTruth:
    """What an env exposes (None or False where it does not)."""

    num_states: int | None = None
    transition_table: np.ndarray | None = None
    resettable: bool = False
    cells: np.ndarray | None = None
    """``int64[num_states, 2]``: the grid cell of each state."""
    grid_shape: tuple[int, int] | None = None

    def require_dynamics(self, who: str) -> tuple[int, np.ndarray]:
        """``(num_states, transition_table)``, or a ValueError naming ``who`` needs them."""
        if self.num_states is None or self.transition_table is None:
            raise ValueError(
                f"{who} needs the env's endogenous dynamics: num_endo_states and "
                "endo_transition_table() on the env or one of its wrappers (see "
                "acstate_wrapper.ground_truth.EndoDynamics)"
            )
        return self.num_states, self.transition_table


def _layers(env: Any) -> list[Any]:
    """``env``, each wrapper below it, and the unwrapped env."""
    layers = [env]
    while hasattr(layers[-1], "env") and layers[-1].env is not layers[-1]:
        layers.append(layers[-1].env)
    unwrapped = getattr(env, "unwrapped", env)
    if unwrapped is not layers[-1]:
        layers.append(unwrapped)
    return layers


def _first(env: Any, protocol: type) -> Any | None:
    return next((layer for layer in _layers(env) if isinstance(layer, protocol)), None)


def ground_truth_of(env: Any) -> GroundTruth:
    """Check ``env`` (outermost wrapper first) once for each ground-truth Protocol."""
    dynamics = _first(env, EndoDynamics)
    resettable = _first(env, EndoResettable)
    layout = _first(env, CellLayout)
    num_states = None if dynamics is None else int(dynamics.num_endo_states)
    table = None if dynamics is None else np.asarray(dynamics.endo_transition_table())
    cells = None
    if layout is not None and num_states is not None:
        cells = np.array([layout.cell_of(s) for s in range(num_states)], dtype=np.int64)
    return GroundTruth(
        num_states=num_states,
        transition_table=table,
        resettable=bool(resettable is not None and resettable.supports_endo_reset),
        cells=cells,
        grid_shape=None if layout is None else tuple(layout.cell_grid_shape),
    )
