"""The distractor-arm Ex-BMDP: a robot arm moving on a 3x3 grid among exogenous distractors.

A simulated stand-in for the AC-State paper's real AR3 robot-arm experiment. The
control-endogenous state is the grid cell of the end effector; the exogenous state is
everything else in the picture (TV, lamp, streamer lights, drinking birds, walkers,
lighting, camera shake), which no action affects.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, SupportsFloat

import numpy as np
from gymnasium import spaces

from exo_envs.arm.distractors import DISTRACTORS, DistractorSpec, make_distractors
from exo_envs.arm.render import CAMERAS, MIN_IMAGE_SIZE, ArmRenderer
from exo_envs.core import ExoBMDPEnv
from exo_envs.viewer import key_bindings

GRID_SIDE = 3
NUM_CELLS = GRID_SIDE * GRID_SIDE
MAX_IMAGE_SIZE = 1024
ACTION_NAMES = ("forward", "reverse", "left", "right", "stay")
FORWARD, REVERSE, LEFT, RIGHT, STAY = range(len(ACTION_NAMES))
MOVES = ((1, 0), (-1, 0), (0, -1), (0, 1), (0, 0))
"""``(d_row, d_col)`` of each action: forward is one row towards the front camera."""
WALLS = ((3, 4), (4, 5))
"""Pairs of neighbouring cells with a wall between them: the three middle-row cells."""
MIDDLE_ROW = (3, 4, 5)
CELLS = tuple(divmod(cell, GRID_SIDE) for cell in range(NUM_CELLS))
"""``(row, col)`` of each cell id; row 0 is the back row (next to the arm's base)."""


def transition_table(walls: Sequence[tuple[int, int]] = WALLS) -> np.ndarray:
    """``int64[9, 5]``: the cell each action leads to from each cell, given the walls.

    A move off the grid or through a wall leaves the arm where it is.
    """
    blocked = {frozenset(pair) for pair in walls}
    table = np.empty((NUM_CELLS, len(MOVES)), dtype=np.int64)
    for cell, (row, col) in enumerate(CELLS):
        for action, (d_row, d_col) in enumerate(MOVES):
            r, c = row + d_row, col + d_col
            target = r * GRID_SIDE + c
            inside = 0 <= r < GRID_SIDE and 0 <= c < GRID_SIDE
            table[cell, action] = target if inside and {cell, target} not in blocked else cell
    return table


@dataclass(frozen=True)
class DistractorArmConfig:
    """Everything that defines a distractor-arm world (all fields are ``gym.make`` kwargs).

    Attributes:
        image_size: side of each camera's square image, at least ``MIN_IMAGE_SIZE`` (32).
        camera: ``"front"`` (the paper's training view), ``"top"`` (looking down on the
            grid) or ``"both"`` (front left, top right, like the paper's appended images).
        distractors: names of the distractors to switch on (default: all; ``[]``: a clean
            scene), or a dict from name to parameter overrides (``{"tv": {"video": "a.mp4"}}``).
            Names and parameters: ``exo_envs.arm.distractors.DISTRACTORS[name].params``.
        distractor_shift_step: from this many steps after ``reset`` on, distractors are
            moved or removed (each class's ``shift`` says how); ``None``: never.
        start: the arm's start cell; ``None`` draws one uniformly at reset (never the goal).
        goal: ``None`` for the reward-free task; a cell for the goal task.
    """

    image_size: int = 256
    camera: str = "front"
    distractors: DistractorSpec = field(default_factory=lambda: tuple(DISTRACTORS))
    distractor_shift_step: int | None = None
    start: int | None = None
    goal: int | None = None


class DistractorArmEnv(ExoBMDPEnv[np.ndarray]):
    """A robot arm whose end effector moves between 9 cells, among exogenous distractors.

    ## Description
    The end effector moves at constant height between the cells of a 3x3 grid on a
    bench; joint angles come from inverse kinematics to each cell's centre. Walls stand
    between the three middle-row cells (top view, the arm's base at the back)::

                     [ arm base ]
                +-------+-------+-------+
        row 0   |   0   |   1   |   2   |   back
                +-------+-------+-------+
        row 1   |   3   #   4   #   5   |   middle ('#': wall)
                +-------+-------+-------+
        row 2   |   6   |   7   |   8   |   front
                +-------+-------+-------+
                      front camera

    This is the paper's counterexample for one-step inverse models. In the middle row
    left, right and stay all leave the arm in place, and each middle cell is entered and
    left only by forward/reverse from the cells above and below it. So a one-step
    inverse model that merges cells 3, 4 and 5 predicts the action exactly as well as
    one that tells them apart; a multi-step model cannot merge them (in two steps 0 is
    reachable from 3 but not from 5).

    Around the arm, temporally correlated distractors that no action affects (see
    :mod:`exo_envs.arm.distractors`): a TV playing a looping video, a colour-changing lamp,
    flashing streamer lights, drinking-bird toys, people walking behind the bench,
    lighting changes and camera jitter. ``distractor_shift_step`` moves or removes
    them part-way, as the paper did for the last half hour of six.

    ## Action Space
    ``Discrete(5)``: 0 forward (one row towards the front camera), 1 reverse (towards the
    base), 2 left, 3 right (as the front camera sees them), 4 stay. A move into a wall or
    off the grid leaves the arm in place. The effect of an action is deterministic.

    ## Observation Space
    ``Box(0, 255, (image_size, image_size, 3), uint8)``: the front (default) or top
    camera; ``camera="both"`` gives ``(image_size, 2 * image_size, 3)``.

    ## Rewards
    Reward-free by default (always 0). With ``goal=cell``: 1 on reaching the goal.

    ## Termination
    Never in the reward-free task (one endless trajectory); on reaching the goal in the
    goal task, with ``info["is_success"]``. Truncation comes from ``max_episode_steps``.

    ## Ground truth in ``info`` (for evaluation only)
    ``endo_state`` (cell id 0-8), ``cell`` ((row, col)), ``exo_state`` (``float64``: the
    distractors' phases, concatenated in drawing order), ``distractors_shifted`` (bool).

    ## Registered Configurations
    ``ExoEnvs/DistractorArm-v0`` (256x256, the paper's size), ``ExoEnvs/DistractorArmSmall-v0``
    (64x64, for fast CPU work), ``ExoEnvs/DistractorArmGoal-v0`` (64x64, goal cell 0,
    50 steps).
    """

    def __init__(
        self,
        render_mode: str | None = None,
        image_size: int = 256,
        camera: str = "front",
        distractors: DistractorSpec | None = None,
        distractor_shift_step: int | None = None,
        start: int | None = None,
        goal: int | None = None,
    ) -> None:
        super().__init__(render_mode)
        self.config = DistractorArmConfig(
            image_size=image_size,
            camera=camera,
            distractors=tuple(DISTRACTORS) if distractors is None else distractors,
            distractor_shift_step=distractor_shift_step,
            start=start,
            goal=goal,
        )
        self._validate()
        self.distractors = make_distractors(self.config.distractors)
        self.renderer = ArmRenderer(
            image_size,
            camera,
            self.distractors,
            CELLS,
            WALLS,
            shift=distractor_shift_step is not None,
        )
        self._table = transition_table()
        self.action_space = spaces.Discrete(len(ACTION_NAMES))
        self.observation_space = spaces.Box(0, 255, self.renderer.shape, np.uint8)
        self._cell = self.endo_start_state
        self._steps = 0
        self._frame = np.zeros(self.renderer.shape, dtype=np.uint8)

    def _validate(self) -> None:
        config = self.config
        size = config.image_size
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)):
            raise TypeError(f"image_size must be an int, got {size!r}")
        if not MIN_IMAGE_SIZE <= size <= MAX_IMAGE_SIZE:
            raise ValueError(
                f"image_size must be in [{MIN_IMAGE_SIZE}, {MAX_IMAGE_SIZE}] (smaller images "
                f"cannot show the arm's pose; larger ones take gigabytes), got {size}"
            )
        if config.camera not in CAMERAS:
            raise ValueError(f"camera must be one of {CAMERAS}, got {config.camera!r}")
        shift = config.distractor_shift_step
        if shift is not None and (
            isinstance(shift, bool) or not isinstance(shift, (int, np.integer)) or shift < 0
        ):
            raise ValueError(f"distractor_shift_step must be an int >= 0 or None, got {shift!r}")
        for name in ("start", "goal"):
            cell = getattr(config, name)
            if cell is not None and (
                isinstance(cell, bool)
                or not isinstance(cell, (int, np.integer))
                or not 0 <= cell < NUM_CELLS
            ):
                raise ValueError(
                    f"{name} must be a cell id in [0, {NUM_CELLS}) (3 * row + col) or None, "
                    f"got {cell!r}"
                )
        if config.goal is not None and config.start == config.goal:
            raise ValueError(f"start and goal must differ, got both {config.goal}")

    # ------------------------------------------------------------ ground truth
    @property
    def num_endo_states(self) -> int:
        return NUM_CELLS

    @property
    def endo_start_state(self) -> int:
        return 4 if self.config.start is None else int(self.config.start)

    def endo_transition(self, state: int, action: int) -> int:
        return int(self._table[state, action])

    def action_names(self) -> list[str]:
        return list(ACTION_NAMES)

    def get_keys_to_action(self) -> dict[tuple[int, ...], int]:
        """Keys for :func:`gymnasium.utils.play.play`, as the front camera shows the arm:
        down arrow forward (towards the camera), up reverse, left and right, space stays."""
        keys = {"K_DOWN": FORWARD, "K_UP": REVERSE, "K_LEFT": LEFT, "K_RIGHT": RIGHT}
        return key_bindings(keys | {"K_SPACE": STAY})

    # ------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode; ``options={"endo_state": s}`` puts the arm's end effector
        in cell ``s`` (an evaluation aid: planning benchmarks start from chosen cells)."""
        super().reset(seed=seed)
        rng = self.np_random
        config = self.config
        self._cell = self._draw_endo_start(options, config.start, config.goal)
        for distractor in self.distractors:
            distractor.reset(rng)
        self._steps = 0
        return self._observe(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        action = self._check_action(action)
        self._cell = int(self._table[self._cell, action])
        rng = self.np_random
        for distractor in self.distractors:
            distractor.step(rng)
        self._steps += 1
        obs, info = self._observe(), self._info()
        reward, terminated = self._goal_outcome(self._cell, self.config.goal, info)
        return obs, reward, terminated, False, info

    def _shifted(self) -> bool:
        shift = self.config.distractor_shift_step
        return shift is not None and self._steps >= shift

    def _observe(self) -> np.ndarray:
        self._frame = self.renderer.render(self._cell, self._shifted())
        return self._frame

    def _info(self) -> dict[str, Any]:
        phases = [distractor.phase() for distractor in self.distractors]
        return {
            "endo_state": self._cell,
            "cell": CELLS[self._cell],
            "exo_state": np.concatenate(phases) if phases else np.zeros(0),
            "distractors_shifted": self._shifted(),
        }

    def _render_frame(self) -> np.ndarray:
        return self._frame.copy()

    def config_dict(self) -> dict[str, Any]:
        """The constructor kwargs of this env."""
        return asdict(self.config)


def changing_pixel_fraction(
    steps: int = 200, seed: int = 0, threshold: int = 8, **env_kwargs: Any
) -> float:
    """Fraction of pixels that the distractors change while the arm stays still.

    Resets a :class:`DistractorArmEnv` made with ``env_kwargs``, takes ``steps`` stay
    actions and counts the pixels whose value moves more than ``threshold`` (any channel)
    from the first frame at some step.

    Example:
        >>> changing_pixel_fraction(steps=20, image_size=64, distractors=[])
        0.0
    """
    env = DistractorArmEnv(**env_kwargs)
    first, _ = env.reset(seed=seed)
    first = first.astype(np.int16)
    changed = np.zeros(first.shape[:2], dtype=bool)
    for _ in range(steps):
        frame, *_ = env.step(STAY)
        changed |= (np.abs(frame.astype(np.int16) - first) > threshold).any(axis=2)
    return float(changed.mean())
