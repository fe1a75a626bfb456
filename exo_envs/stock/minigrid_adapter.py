"""Ground truth of MiniGrid envs: the agent's cell and heading, what it carries, the objects.

Every episode starts from one layout (``reset(seed=layout_seed)``), so the state space is
fixed: the states are enumerated once by breadth-first search from the reset state,
stepping a scratch copy of the env through every action, and numbered in the order
found (contiguous ids, the reset state 0). A state is the agent's cell and heading, the
carried object and the grid's object encoding (doors open, closed or locked; where a
dropped key lies), because the full-grid frame shows all of them. The enumeration is
shared by every env of the same id, kwargs and layout seed in a process. An env whose
own moves draw random numbers (MiniGrid-Dynamic-Obstacles) is refused as it is
enumerated: its next state is not a function of the state and the action.

Frames are MiniGrid's full-grid render without the view highlight
(``get_frame(highlight=False)``), a function of the state.

Needs the ``minigrid`` extra (``pip install "acstate[minigrid]"``).

Example:
    >>> import gymnasium as gym
    >>> import minigrid  # noqa: F401
    >>> env = MiniGridGroundTruth(gym.make("MiniGrid-Empty-5x5-v0"))
    >>> _, info = env.reset(seed=0)
    >>> info["endo_state"], env.num_endo_states, env.describe(0)["agent_pos"]
    (0, 36, (1, 1))
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from exo_envs.stock.ground_truth import GroundTruth
from exo_envs.validation import check_int

MAX_STATES = 200_000
GRID_ACTIONS = (3, 4, 5)
"""pickup, drop, toggle: the only MiniGrid actions that change the grid in ``MiniGridEnv.step``."""

StateKey = tuple[int, int, int, tuple[int, int, int] | None, bytes]
"""(column, row, heading, carried object's encoding or None, grid encoding bytes)."""


def require_minigrid() -> Any:
    """Import ``minigrid``, or raise naming the extra that installs it."""
    try:
        import minigrid
    except ImportError:
        raise ImportError(
            'the MiniGrid envs need the minigrid extra: pip install "acstate[minigrid]" '
            '(or pip install "minigrid>=2.3")'
        ) from None
    return minigrid


@dataclass
class Enumeration:
    """Every state reachable from the reset state, and the transition table."""

    keys: list[StateKey]
    index: dict[StateKey, int]
    table: np.ndarray


_ENUMERATIONS: dict[tuple[str, str, int], Enumeration] = {}


class MiniGridGroundTruth(GroundTruth):
    """Ground truth and frames of a MiniGrid env with a fixed layout.

    Args:
        env: a MiniGrid env (``gym.make("MiniGrid-...")``) whose step is deterministic.
        layout_seed: the seed of every reset (the layout, the start, the objects).
        tile_size: pixels per cell of the full-grid render.
        stock_observation: keep MiniGrid's own observation (the agent's 7x7 view); False
            returns ``{}`` instead, for stacks that only use the frames: the view is 85% of
            a MiniGrid step (profiled on DoorKey-5x5: 14.7 of 17.5 s in ``gen_obs``).

    Raises:
        TypeError: not a MiniGrid env.
        ValueError: more than :data:`MAX_STATES` states.
    """

    def __init__(
        self,
        env: gym.Env,
        layout_seed: int = 0,
        tile_size: int = 8,
        stock_observation: bool = True,
    ) -> None:
        require_minigrid()
        from minigrid.minigrid_env import MiniGridEnv

        unwrapped = env.unwrapped
        if not isinstance(unwrapped, MiniGridEnv):
            raise TypeError(
                f"MiniGridGroundTruth needs a MiniGrid env, got {type(unwrapped).__name__}: use "
                "GroundTruth(env, state_fn=...) for other envs"
            )
        super().__init__(env, state_fn=None)
        gym.utils.RecordConstructorArgs.__init__(self, layout_seed=layout_seed, tile_size=tile_size)
        self.layout_seed = check_int(layout_seed, "layout_seed", low=0)
        self.tile_size = check_int(tile_size, "tile_size", low=1)
        self._grid_may_change_on_any_action = type(unwrapped).step is not MiniGridEnv.step
        self._enumeration: Enumeration | None = None
        self._key: StateKey | None = None
        if not stock_observation:  # this instance only: its step and reset skip the view
            unwrapped.gen_obs = _no_observation

    # ------------------------------------------------------------ states
    def _state_key(self, grid_bytes: bytes | None) -> StateKey:
        u = self.env.unwrapped
        return _key_of(u, u.grid.encode().tobytes() if grid_bytes is None else grid_bytes)

    @property
    def enumeration(self) -> Enumeration:
        """The states and table, computed on first use (shared in the process)."""
        if self._enumeration is None:
            spec = self.env.spec
            cache_key = (
                type(self.env.unwrapped).__qualname__ if spec is None else spec.id,
                "" if spec is None else json.dumps(spec.kwargs, sort_keys=True, default=str),
                self.layout_seed,
            )
            if cache_key not in _ENUMERATIONS:
                _ENUMERATIONS[cache_key] = self._enumerate()
            self._enumeration = _ENUMERATIONS[cache_key]
        return self._enumeration

    def _enumerate(self) -> Enumeration:
        scratch = copy.deepcopy(self.env.unwrapped)  # the live env is left as it is
        scratch.reset(seed=self.layout_seed)
        start = _key_of(scratch, scratch.grid.encode().tobytes())
        self._refuse_stochastic(scratch, start)
        keys, index, rows = [start], {start: 0}, []
        n_actions = int(scratch.action_space.n)
        current = start[4]
        while len(rows) < len(keys):
            key = keys[len(rows)]
            row = []
            for action in range(n_actions):
                current = _restore(scratch, key, current)
                scratch.step(action)
                if self._grid_may_change_on_any_action or action in GRID_ACTIONS:
                    current = scratch.grid.encode().tobytes()
                following = _key_of(scratch, current)
                if following not in index:
                    if len(keys) >= MAX_STATES:
                        raise ValueError(
                            f"{self.env.spec.id if self.env.spec else self.env} has more than "
                            f"{MAX_STATES} states from its reset state: pick a smaller env"
                        )
                    index[following] = len(keys)
                    keys.append(following)
                row.append(index[following])
            rows.append(row)
        return Enumeration(keys, index, np.array(rows, dtype=np.int64))

    def _refuse_stochastic(self, scratch: Any, start: StateKey) -> None:
        """Step every action from the reset state under two random streams: an env whose
        own moves draw random numbers (MiniGrid-Dynamic-Obstacles moves its obstacles at
        random) has no deterministic controllable state to enumerate. Leaves ``scratch``
        in ``start``."""
        name = self.env.spec.id if self.env.spec else type(self.env.unwrapped).__name__
        for action in range(int(scratch.action_space.n)):
            outcomes = set()
            for stream in (1, 2):
                _restore(scratch, start, b"")
                scratch.np_random = np.random.default_rng(stream)
                scratch.step(action)
                outcomes.add(_key_of(scratch, scratch.grid.encode().tobytes()))
            if len(outcomes) > 1:
                raise ValueError(
                    f"{name} is stochastic (from its reset state, action {action} leads to "
                    "different states under two random streams: its own moves draw random "
                    "numbers); an Ex-BMDP needs deterministic control: pick a MiniGrid env "
                    "whose moves are deterministic"
                )
        _restore(scratch, start, b"")

    def read_state(self) -> int:
        assert self._key is not None, "reset() first"
        try:
            return self.enumeration.index[self._key]
        except KeyError:
            raise RuntimeError(
                "the MiniGrid env reached a state its enumeration from the reset state does not "
                "hold (was it moved outside reset and step?)"
            ) from None

    @property
    def has_num_states(self) -> bool:
        return True

    @property
    def num_endo_states(self) -> int:
        return len(self.enumeration.keys)

    def endo_transition(self, state: int, action: int) -> int:
        return int(self.enumeration.table[state, action])

    def endo_transition_table(self) -> np.ndarray:
        return self.enumeration.table

    @property
    def endo_start_state(self) -> int:
        """The reset state (id 0)."""
        return 0

    def describe(self, state: int) -> dict[str, Any]:
        """State ``state`` in MiniGrid's terms: agent cell and heading, carried object, doors.

        Doors are ``(column, row, state)`` with MiniGrid's door states (0 open, 1 closed,
        2 locked); objects ``(column, row, type index, colour index)`` for keys, balls, boxes;
        the carried object is its ``(type, colour, state)`` encoding or ``None``.
        """
        return _describe(self.enumeration.keys[state], self.env.unwrapped)

    def live_description(self) -> dict[str, Any]:
        """:meth:`describe` of the state read from the env itself (for checks)."""
        u = self.env.unwrapped
        return _describe(_key_of(u, u.grid.encode().tobytes()), u)

    def set_endo_state(self, state: int) -> Any:
        u = self.env.unwrapped
        key = self.enumeration.keys[state]
        _restore(u, key, u.grid.encode().tobytes())
        self._key = key
        return u.gen_obs()

    # ------------------------------------------------------------ gymnasium API
    def _reset_env(self, seed: int | None, options: dict[str, Any] | None) -> tuple[Any, dict]:
        obs, info = self.env.reset(seed=self.layout_seed, options=options)
        self._key = self._state_key(None)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        assert self._key is not None
        changed = self._grid_may_change_on_any_action or int(action) in GRID_ACTIONS
        self._key = self._state_key(None if changed else self._key[4])
        return obs, reward, terminated, truncated, self.ground_truth_info(info)

    @property
    def render_mode(self) -> str | None:
        return "rgb_array"

    def render(self) -> np.ndarray:
        """The full-grid frame without the agent's view highlight."""
        return self.env.unwrapped.get_frame(highlight=False, tile_size=self.tile_size)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_enumeration"] = None  # shared and large: found again after unpickling
        return state


def _no_observation() -> dict[str, Any]:
    return {}


def _key_of(u: Any, grid_bytes: bytes) -> StateKey:
    col, row = (int(v) for v in u.agent_pos)
    carried = None if u.carrying is None else tuple(int(v) for v in u.carrying.encode())
    return (col, row, int(u.agent_dir), carried, grid_bytes)


def _restore(u: Any, key: StateKey, current_grid: bytes) -> bytes:
    """Put MiniGrid env ``u`` in state ``key``; returns its grid bytes."""
    from minigrid.core.grid import Grid
    from minigrid.core.world_object import WorldObj

    col, row, heading, carried, grid_bytes = key
    if grid_bytes != current_grid:
        array = np.frombuffer(grid_bytes, dtype=np.uint8).reshape(u.width, u.height, 3)
        u.grid = Grid.decode(array)[0]
    u.agent_pos = (col, row)
    u.agent_dir = heading
    u.carrying = None if carried is None else WorldObj.decode(*carried)
    u.step_count = 0
    return grid_bytes


def _describe(key: StateKey, u: Any) -> dict[str, Any]:
    from minigrid.core.constants import OBJECT_TO_IDX

    col, row, heading, carried, grid_bytes = key
    grid = np.frombuffer(grid_bytes, dtype=np.uint8).reshape(u.width, u.height, 3)
    kinds = grid[..., 0]
    doors = np.argwhere(kinds == OBJECT_TO_IDX["door"])
    movable = np.argwhere(np.isin(kinds, [OBJECT_TO_IDX[t] for t in ("key", "ball", "box")]))
    return {
        "agent_pos": (col, row),
        "agent_dir": heading,
        "carrying": carried,
        "doors": [(int(i), int(j), int(grid[i, j, 2])) for i, j in doors],
        "objects": [(int(i), int(j), int(grid[i, j, 0]), int(grid[i, j, 1])) for i, j in movable],
    }
