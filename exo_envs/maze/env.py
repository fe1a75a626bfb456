"""The multi-maze Ex-BMDP: one controlled maze beside ``num_exo`` exogenous ones.

Each maze holds one agent. The action moves the controlled agent only; every exogenous
agent takes a uniformly random move from ``env.np_random`` on every step, before the
step's observation is rendered. The observation shows all mazes side by side, so the
control-endogenous state (the controlled agent's cell) is a tiny part of a large,
ever-changing observation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, SupportsFloat

import numpy as np
from gymnasium import spaces

from exo_envs.core import ExoBMDPEnv
from exo_envs.grid import MOVE_NAMES, NUM_MOVES
from exo_envs.maze.layout import LAYOUTS, MazeLayout
from exo_envs.maze.render import MazeRenderer
from exo_envs.validation import MAX_NUM_EXO, check_frame_bytes, check_int
from exo_envs.viewer import GRID_MOVE_KEYS, key_bindings

OBS_TYPES = ("pixels", "grid")
EXO_BLOCK = 1024

LayoutSpec = str | Sequence[str] | MazeLayout


@dataclass(frozen=True)
class MultiMazeConfig:
    """Everything that defines a multi-maze world (all fields are ``gym.make`` kwargs).

    Attributes:
        layout: a named layout family (``"nine_mazes"``: nine different 6x6 mazes, the
            first controlled; ``"four_rooms"``: the paper's 11x11 four-room maze for every
            maze), or one custom layout as a list of strings (a ``#``/``.`` cell grid or a
            ``+--+`` drawing) used for every maze.
        num_exo: how many exogenous mazes stand right of the controlled one.
        obs_type: ``"pixels"`` (RGB tiles side by side) or ``"grid"`` (integer cells).
        tile_size: pixel side of each maze's square tile.
        num_reset_actions: extra actions after the four moves that send the controlled
            agent to ``reset_cell``; exogenous agents never reset.
        reset_cell: where reset actions send the agent; ``None`` is the first free cell.
        start: the controlled agent's start cell; ``None`` draws one uniformly at reset.
        goal: ``None`` for the reward-free task; a cell for the goal task (reward 1 and
            ``terminated=True`` on arrival).
    """

    layout: LayoutSpec = "nine_mazes"
    num_exo: int = 8
    obs_type: str = "pixels"
    tile_size: int = 80
    num_reset_actions: int = 0
    reset_cell: tuple[int, int] | None = None
    start: tuple[int, int] | None = None
    goal: tuple[int, int] | None = None


def resolve_layouts(layout: LayoutSpec, num_mazes: int) -> list[MazeLayout]:
    """The layout of each maze, controlled first, from a :class:`MultiMazeConfig` layout."""
    if isinstance(layout, MazeLayout):
        family = [layout]
    elif isinstance(layout, str):
        if layout not in LAYOUTS:
            raise ValueError(
                f"unknown layout {layout!r}; use one of {sorted(LAYOUTS)} or a list of rows"
            )
        made = LAYOUTS[layout]()
        family = made if isinstance(made, list) else [made]
    else:
        rows = list(layout)
        if not rows or not all(isinstance(row, str) for row in rows):
            raise TypeError(
                "layout must be a layout name, a MazeLayout, or a non-empty list of strings"
            )
        parse = MazeLayout.from_drawing if rows[0].startswith("+") else MazeLayout.from_cells
        family = [parse(rows, name="custom")]
    if len(family) == 1:
        return family * num_mazes
    # controlled maze uses the first layout; exogenous mazes cycle through the others
    return [family[0]] + [family[1 + i % (len(family) - 1)] for i in range(num_mazes - 1)]


class MultiMazeEnv(ExoBMDPEnv[np.ndarray]):
    """Side-by-side mazes: one agent you control, ``num_exo`` that move at random.

    ## Description
    An Exogenous Block MDP from the AC-State paper. The control-endogenous state is the
    controlled agent's cell in the leftmost maze; the exogenous state is the cells of the
    other agents, each taking a uniformly random move every step. All agents look alike.

    ## Action Space
    ``Discrete(4 + num_reset_actions)``: 0 up, 1 down, 2 left, 3 right; then reset
    actions that send the controlled agent to ``reset_cell``. Moves into walls are no-ops.

    ## Observation Space
    ``obs_type="pixels"``: ``Box(0, 255, (tile_size, tile_size * (1 + num_exo), 3), uint8)``.
    ``obs_type="grid"``: ``Box(0, 2, (H, W * (1 + num_exo)), uint8)`` with 0 free,
    1 wall cell and 2 agent (thin walls between cells are static and not shown).

    ## Rewards
    Reward-free by default (always 0). With ``goal=(row, col)``: 1 on reaching the goal.

    ## Termination
    Never in the reward-free task (one endless trajectory); on reaching the goal in the
    goal task, with ``info["is_success"]``. Truncation comes from ``max_episode_steps``.

    ## Ground truth in ``info`` (for evaluation only)
    ``endo_state`` (int), ``exo_state`` (``int64[num_exo]`` states of the other agents),
    ``agent_pos`` ((row, col) of the controlled agent).

    ## Registered Configurations
    ``ExoEnvs/NineMaze-v0``, ``ExoEnvs/NineMazeGoal-v0``, ``ExoEnvs/ResetMaze-v0``,
    ``ExoEnvs/ResetMazeGoal-v0``.
    """

    def __init__(
        self,
        render_mode: str | None = None,
        layout: LayoutSpec = "nine_mazes",
        num_exo: int = 8,
        obs_type: str = "pixels",
        tile_size: int = 80,
        num_reset_actions: int = 0,
        reset_cell: Sequence[int] | None = None,
        start: Sequence[int] | None = None,
        goal: Sequence[int] | None = None,
    ) -> None:
        super().__init__(render_mode)
        self.config = MultiMazeConfig(
            layout=layout,
            num_exo=num_exo,
            obs_type=obs_type,
            tile_size=tile_size,
            num_reset_actions=num_reset_actions,
            reset_cell=_as_cell(reset_cell, "reset_cell"),
            start=_as_cell(start, "start"),
            goal=_as_cell(goal, "goal"),
        )
        self._validate_scalars()
        self.layouts = resolve_layouts(layout, 1 + num_exo)
        self.renderer = MazeRenderer(self.layouts, tile_size)
        controlled = self.layouts[0]
        self._tables = [layout.transition_table() for layout in self.layouts]
        # all exogenous tables in one flat array: next = flat[offset[m] + 4 * state + move]
        self._exo_flat = np.concatenate([t.ravel() for t in self._tables[1:]] or [np.zeros(0)])
        sizes = [t.size for t in self._tables[1:]]
        self._exo_offsets = np.cumsum([0, *sizes[:-1]]).astype(np.int64)
        self._exo_moves = np.zeros((0, num_exo), dtype=np.int64)  # pre-drawn random moves
        self._exo_cursor = 0
        self._cells = [tuple(int(v) for v in cell) for cell in controlled.cells]
        self._reset_state = (
            0 if reset_cell is None else self._cell_state(self.config.reset_cell, "reset_cell")
        )
        self._start_state = None if start is None else self._cell_state(self.config.start, "start")
        self._goal_state = None if goal is None else self._cell_state(self.config.goal, "goal")
        if self._goal_state is not None and controlled.num_states < 2:
            raise ValueError("a goal task needs a layout with at least two free cells")

        self.action_space = spaces.Discrete(NUM_MOVES + num_reset_actions)
        if obs_type == "pixels":
            self.observation_space = spaces.Box(0, 255, self.renderer.pixel_shape, np.uint8)
        else:
            self.observation_space = spaces.Box(0, 2, self.renderer.grid_shape, np.uint8)
        self._states = np.zeros(1 + num_exo, dtype=np.int64)

    def _validate_scalars(self) -> None:
        config = self.config
        if config.obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {config.obs_type!r}")
        # bounded so that an absurd value fails here, not after building a billion mazes
        check_int(config.num_exo, "num_exo", 0, MAX_NUM_EXO)
        check_int(config.num_reset_actions, "num_reset_actions", 0, MAX_NUM_EXO)
        check_int(config.tile_size, "tile_size", 1, 1024)
        if config.obs_type == "pixels":
            check_frame_bytes(
                (config.tile_size, config.tile_size * (1 + config.num_exo), 3),
                f"tile_size={config.tile_size} with num_exo={config.num_exo}",
                "use a smaller tile_size, fewer mazes, or obs_type='grid'",
            )

    def _cell_state(self, cell: tuple[int, int] | None, name: str) -> int:
        assert cell is not None
        try:
            return self.layouts[0].state_of(*cell)
        except ValueError as error:
            raise ValueError(f"{name}={cell}: {error}") from None

    # ------------------------------------------------------------ ground truth
    @property
    def num_endo_states(self) -> int:
        return self.layouts[0].num_states

    @property
    def endo_start_state(self) -> int:
        return self._reset_state if self._start_state is None else self._start_state

    def endo_transition(self, state: int, action: int) -> int:
        if action >= NUM_MOVES:
            return self._reset_state
        return int(self._tables[0][state, action])

    def action_names(self) -> list[str]:
        resets = [f"reset_{i}" for i in range(self.config.num_reset_actions)]
        return list(MOVE_NAMES) + resets

    def get_keys_to_action(self) -> dict[tuple[int, ...], int]:
        """Keys for :func:`gymnasium.utils.play.play`: arrows (or WASD) move, 1-9 are the
        first nine reset actions."""
        resets = {f"K_{i + 1}": NUM_MOVES + i for i in range(min(self.config.num_reset_actions, 9))}
        return key_bindings(GRID_MOVE_KEYS | resets)

    def cell_of(self, state: int) -> tuple[int, int]:
        """The (row, col) of endogenous state ``state`` in the controlled maze."""
        return self._cells[state]

    @property
    def cell_grid_shape(self) -> tuple[int, int]:
        """(rows, cols) of the controlled maze's grid, walls included."""
        return self.layouts[0].shape

    # ------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode; ``options={"endo_state": s}`` puts the agent in state ``s``
        (an evaluation aid: planning benchmarks start from chosen cells)."""
        super().reset(seed=seed)
        self._exo_moves, self._exo_cursor = self._exo_moves[:0], 0
        rng = self.np_random
        for i, layout in enumerate(self.layouts):
            self._states[i] = rng.integers(layout.num_states)
        self._states[0] = self._draw_endo_start(
            options, self._start_state, self._goal_state, drawn=int(self._states[0])
        )
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        action = self._check_action(action)
        self._states[0] = self.endo_transition(int(self._states[0]), action)
        if self.config.num_exo:
            self._states[1:] = self._exo_flat[NUM_MOVES * self._states[1:] + self._next_moves()]
        info = self._info()
        reward, terminated = self._goal_outcome(int(self._states[0]), self._goal_state, info)
        return self._observation(), reward, terminated, False, info

    def _next_moves(self) -> np.ndarray:
        """The exogenous agents' moves for this step, plus their table offsets.

        Drawing one random block from ``np_random`` per ``EXO_BLOCK`` steps is much cheaper
        than one small draw per step; the sequence is still fixed by the seed.
        """
        if self._exo_cursor == len(self._exo_moves):
            moves = self.np_random.integers(NUM_MOVES, size=(EXO_BLOCK, self.config.num_exo))
            self._exo_moves, self._exo_cursor = moves + self._exo_offsets, 0
        self._exo_cursor += 1
        return self._exo_moves[self._exo_cursor - 1]

    def _observation(self) -> np.ndarray:
        if self.config.obs_type == "pixels":
            return self.renderer.pixels(self._states)
        return self.renderer.grid(self._states)

    def _info(self) -> dict[str, Any]:
        return {
            "endo_state": int(self._states[0]),
            "exo_state": self._states[1:].copy(),
            "agent_pos": self._cells[self._states[0]],
        }

    def _render_frame(self) -> np.ndarray:
        return self.renderer.pixels(self._states)

    def config_dict(self) -> dict[str, Any]:
        """The constructor kwargs of this env (JSON-serialisable for named layouts)."""
        return asdict(self.config)


def _as_cell(cell: Sequence[int] | None, name: str) -> tuple[int, int] | None:
    if cell is None:
        return None
    values = tuple(cell)
    if len(values) != 2 or not all(isinstance(v, (int, np.integer)) for v in values):
        raise TypeError(f"{name} must be a (row, col) pair of ints or None, got {cell!r}")
    return int(values[0]), int(values[1])


class NineMazeEnv(MultiMazeEnv):
    """``ExoEnvs/NineMaze-v0``: nine different 6x6 mazes, the first one controlled.

    The paper's multi-maze world: 36 endogenous states; 8 exogenous agents moving at
    random in their own mazes; with 3,000 random-policy samples AC-State recovers the
    controlled agent's cell and ignores the rest. Defaults: ``layout="nine_mazes"``,
    80x80 tiles (observation ``uint8[80, 720, 3]``), 4 move actions, random start.
    The layouts are fixed (:data:`exo_envs.maze.layout.NINE_MAZE_DRAWINGS`).
    """

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__(render_mode, **{"layout": "nine_mazes", **kwargs})


class ResetMazeEnv(MultiMazeEnv):
    """``ExoEnvs/ResetMaze-v0``: the four-room maze with reset actions (68 states).

    The paper's hard-exploration maze: 4 moves plus 2 reset actions (a third of all
    actions) that send the controlled agent back to (1, 1), where it starts, so a random
    walk rarely leaves the first room. Eight exogenous four-room mazes beside it; they
    never reset.
    """

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        defaults = {"layout": "four_rooms", "num_reset_actions": 2, "start": (1, 1)}
        super().__init__(render_mode, **{**defaults, **kwargs})
