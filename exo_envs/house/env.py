"""House navigation: a procedural stand-in for the paper's Matterport experiment.

An agent moves between the viewpoints of a house of rooms and corridors (a navigation
graph, :mod:`exo_envs.house.layout`) and sees a panorama of 12 first-person views drawn
by a raycaster (:mod:`exo_envs.house.raycaster`). The camera's elevation (pitch) is changed at
random every step, independently of the action: exogenous noise that moves the horizon
in every view. The control-endogenous state is the viewpoint alone.

Every panorama of every (viewpoint, elevation) pair is rendered once at construction
(about 4 MB for the default house), so a step costs a copy, not a render.
"""

from __future__ import annotations

import colorsys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, SupportsFloat

import numpy as np
from gymnasium import spaces

from exo_envs.core import ExoBMDPEnv
from exo_envs.house.layout import (
    MOVE_NAMES,
    NUM_FURNITURE_STYLES,
    NUM_REGIONS,
    HouseLayout,
    generate_house,
)
from exo_envs.house.raycaster import GridScene, render_panoramas
from exo_envs.viewer import GRID_MOVE_KEYS, key_bindings

NUM_VIEWS = 12
ELEVATIONS_DEG = (-30.0, 0.0, 30.0)
"""Camera pitch of each elevation index: 0 looks down, 1 level, 2 up (as in Matterport)."""
NUM_ELEVATIONS = len(ELEVATIONS_DEG)
OBS_LAYOUTS = ("stack", "tiled")
MIN_VIEW_SIZE = 8
MAX_VIEW_SIZE = 1024
CACHE_LIMIT_BYTES = 256 << 20
"""Above this many bytes of panoramas, render each step instead of caching them all."""
TEXTURE_SIZE = 16
TEXTURE_SEED = 7
NUM_PICTURES = 6
PICTURE_PROB = 0.4
DEFAULT_NUM_ROOMS = 5
DEFAULT_HOUSE_SEED = 0


@dataclass(frozen=True)
class HouseNavConfig:
    """Everything that defines a house-navigation world (all fields are ``gym.make`` kwargs).

    Attributes:
        num_rooms: rooms of the generated house (1 to 26).
        house_seed: the seed of the generated house's layout (not of the episodes, which
            ``reset(seed=...)`` seeds).
        layout: a custom house drawn as rows of text
            (:class:`~exo_envs.house.layout.HouseLayout`) instead of a generated one.
        view_size: pixel side of each of the 12 square views (at least 8).
        obs_layout: ``"stack"`` for ``(12, H, W, 3)``; ``"tiled"`` for one ``(H, 12 * W, 3)``
            image, views left to right.
        elevation_stay_prob: probability that the elevation stays as it is on a step;
            otherwise it jumps to one of the two other levels, uniformly. The default 1/3
            redraws it uniformly and independently every step.
        start: the start viewpoint; ``None`` draws one uniformly at reset.
        goal: ``None`` for the reward-free task; a viewpoint id for the goal task
            (reward 1 and ``terminated=True`` on arrival).
    """

    num_rooms: int = DEFAULT_NUM_ROOMS
    house_seed: int = DEFAULT_HOUSE_SEED
    layout: tuple[str, ...] | None = None
    view_size: int = 32
    obs_layout: str = "stack"
    elevation_stay_prob: float = 1 / 3
    start: int | None = None
    goal: int | None = None


class HouseNavEnv(ExoBMDPEnv[np.ndarray]):
    """Navigate the viewpoints of a house from panoramas while the camera tilts at random.

    ## Description
    A stand-in for the AC-State paper's Matterport house navigation, rendered
    procedurally (no dataset). A house of rooms and corridors is generated from
    ``house_seed``; its viewpoints form a navigation graph, each joined to its nearest
    neighbour in each compass direction. Each room has its own wall and floor textures,
    lighting and furniture, so every viewpoint's panorama is distinct. The endogenous
    state is the viewpoint; the exogenous state is the camera elevation, changed at
    random every step whatever the action.

    ## Action Space
    ``Discrete(4)``: 0 north, 1 south, 2 west, 3 east, each to the neighbouring viewpoint
    that way; a no-op where there is none. The viewpoint dynamics are deterministic.

    ## Observation Space
    A panorama of 12 views at compass headings 0, 30, ..., 330 degrees (view 0 looks
    north), each ``view_size`` pixels square with a 60-degree field of view, at one of 3
    elevations (pitch -30, 0 or +30 degrees: the horizon moves in every view).
    ``obs_layout="stack"``: ``Box(0, 255, (12, view_size, view_size, 3), uint8)``, the
    paper's model input. ``obs_layout="tiled"``: ``Box(0, 255, (view_size,
    12 * view_size, 3), uint8)``, one image for code that needs 3-D images (SB3's
    ``CnnPolicy``, whose default ``NatureCNN`` also needs ``view_size >= 36``).

    ## Rewards
    Reward-free by default (always 0). With ``goal=viewpoint``: 1 on reaching it.

    ## Termination
    Never in the reward-free task; on reaching the goal in the goal task, with
    ``info["is_success"]``. Truncation comes from ``max_episode_steps``.

    ``render()`` shows the panorama as two rows of six views (``rgb_array``: the image).

    ## Ground truth in ``info`` (for evaluation only)
    ``endo_state`` (int viewpoint id), ``exo_state`` (int elevation index: 0 down,
    1 level, 2 up).

    ## Registered Configurations
    ``ExoEnvs/HouseNav-v0`` (5 rooms, 34 viewpoints), ``ExoEnvs/HouseNavGoal-v0`` (the
    same house, goal viewpoint 33, 100 steps).

    Example:
        >>> env = HouseNavEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.num_endo_states, env.action_names()
        ((12, 32, 32, 3), 34, ['north', 'south', 'west', 'east'])
        >>> state = info["endo_state"]
        >>> obs, reward, terminated, truncated, info = env.step(3)  # east
        >>> info["endo_state"] == env.endo_transition(state, 3), info["exo_state"] in (0, 1, 2)
        (True, True)
    """

    def __init__(
        self,
        render_mode: str | None = None,
        num_rooms: int = DEFAULT_NUM_ROOMS,
        house_seed: int = DEFAULT_HOUSE_SEED,
        layout: Sequence[str] | None = None,
        view_size: int = 32,
        obs_layout: str = "stack",
        elevation_stay_prob: float = 1 / 3,
        start: int | None = None,
        goal: int | None = None,
    ) -> None:
        super().__init__(render_mode)
        if layout is not None and (num_rooms, house_seed) != (
            DEFAULT_NUM_ROOMS,
            DEFAULT_HOUSE_SEED,
        ):
            raise ValueError("pass either a custom layout or num_rooms/house_seed, not both")
        self.config = HouseNavConfig(
            num_rooms=num_rooms,
            house_seed=house_seed,
            layout=None if layout is None else tuple(layout),
            view_size=view_size,
            obs_layout=obs_layout,
            elevation_stay_prob=elevation_stay_prob,
            start=start,
            goal=goal,
        )
        self._validate_scalars()
        self.layout = (
            generate_house(num_rooms, house_seed)
            if layout is None
            else HouseLayout.from_rows(layout)
        )
        self._start = self._viewpoint(start, "start")
        self._goal = self._viewpoint(goal, "goal")
        if self._goal is not None and self.layout.num_viewpoints < 2:
            raise ValueError("a goal task needs a house with at least two viewpoints")
        if self._goal is not None and self._goal == self._start:
            raise ValueError(f"start and goal must differ, both are viewpoint {goal}")
        self.scene = house_scene(self.layout)
        self._positions = self.layout.viewpoints + 1.5  # cell centres, inside the wall border
        cache_bytes = self.layout.num_viewpoints * NUM_ELEVATIONS * NUM_VIEWS * 3 * view_size**2
        self._panoramas = (
            render_panoramas(self.scene, self._positions, ELEVATIONS_DEG, view_size, NUM_VIEWS)
            if cache_bytes <= CACHE_LIMIT_BYTES
            else None
        )

        self.action_space = spaces.Discrete(len(MOVE_NAMES))
        shape = (
            (NUM_VIEWS, view_size, view_size, 3)
            if obs_layout == "stack"
            else (view_size, NUM_VIEWS * view_size, 3)
        )
        self.observation_space = spaces.Box(0, 255, shape, np.uint8)
        self._viewpoint_id, self._elevation = 0, 1

    def _validate_scalars(self) -> None:
        config = self.config
        if config.obs_layout not in OBS_LAYOUTS:
            raise ValueError(f"obs_layout must be one of {OBS_LAYOUTS}, got {config.obs_layout!r}")
        size = config.view_size
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)):
            raise TypeError(f"view_size must be an int (pixels per side), got {size!r}")
        if not MIN_VIEW_SIZE <= size <= MAX_VIEW_SIZE:
            raise ValueError(
                f"view_size must be in [{MIN_VIEW_SIZE}, {MAX_VIEW_SIZE}] pixels, got {size}: "
                "smaller views cannot show the rooms apart, larger ones take gigabytes"
            )
        stay = config.elevation_stay_prob
        if isinstance(stay, bool) or not isinstance(stay, (int, float)) or not 0 <= stay <= 1:
            raise ValueError(f"elevation_stay_prob must be a probability in [0, 1], got {stay!r}")

    def _viewpoint(self, value: int | None, name: str) -> int | None:
        if value is None:
            return None
        count = self.layout.num_viewpoints
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise TypeError(f"{name} must be a viewpoint id (int) or None, got {value!r}")
        if not 0 <= value < count:
            raise ValueError(f"{name} must be a viewpoint id in [0, {count}), got {value}")
        return int(value)

    # ------------------------------------------------------------ ground truth
    @property
    def num_endo_states(self) -> int:
        return self.layout.num_viewpoints

    @property
    def endo_start_state(self) -> int:
        return 0 if self._start is None else self._start

    def endo_transition(self, state: int, action: int) -> int:
        return int(self.layout.transitions[state, action])

    def action_names(self) -> list[str]:
        return list(MOVE_NAMES)

    def get_keys_to_action(self) -> dict[tuple[int, ...], int]:
        """Keys for :func:`gymnasium.utils.play.play`: arrows (or WASD) move north, south,
        west and east on the house map."""
        return key_bindings(GRID_MOVE_KEYS)

    def panorama(self, viewpoint: int, elevation: int) -> np.ndarray:
        """The 12 views at ``viewpoint`` and ``elevation`` as ``uint8[12, H, W, 3]`` (a copy)."""
        if not (0 <= viewpoint < self.num_endo_states and 0 <= elevation < NUM_ELEVATIONS):
            raise ValueError(
                f"need a viewpoint in [0, {self.num_endo_states}) and an elevation in "
                f"[0, {NUM_ELEVATIONS}), got viewpoint={viewpoint}, elevation={elevation}"
            )
        if self._panoramas is not None:
            return self._panoramas[viewpoint, elevation].copy()
        position = self._positions[viewpoint : viewpoint + 1]
        pitch = (ELEVATIONS_DEG[elevation],)
        return render_panoramas(self.scene, position, pitch, self.config.view_size)[0, 0]

    # ------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode; ``options={"endo_state": s}`` starts at viewpoint ``s`` (an
        evaluation aid: planning benchmarks start from chosen viewpoints)."""
        super().reset(seed=seed)
        rng = self.np_random
        self._viewpoint_id = self._draw_endo_start(options, self._start, self._goal)
        self._elevation = int(rng.integers(NUM_ELEVATIONS))
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        action = self._check_action(action)
        self._viewpoint_id = self.endo_transition(self._viewpoint_id, action)
        # exogenous, whatever the action: one uniform draw; below stay_prob the elevation
        # stays, else each half of the rest of [0, 1) picks one of the two other levels
        stay = self.config.elevation_stay_prob
        draw = float(self.np_random.random())
        if draw >= stay:
            jump = 1 + min(int((draw - stay) / (1 - stay) * 2), 1)
            self._elevation = (self._elevation + jump) % NUM_ELEVATIONS
        info = self._info()
        reward, terminated = self._goal_outcome(self._viewpoint_id, self._goal, info)
        return self._observation(), reward, terminated, False, info

    def _observation(self) -> np.ndarray:
        views = self.panorama(self._viewpoint_id, self._elevation)
        if self.config.obs_layout == "stack":
            return views
        return tile_views(views)

    def _info(self) -> dict[str, Any]:
        return {"endo_state": self._viewpoint_id, "exo_state": self._elevation}

    def _render_frame(self) -> np.ndarray:
        # two rows of six views: a one-row strip is too wide for a window
        return tile_views(self.panorama(self._viewpoint_id, self._elevation), rows=2)

    def config_dict(self) -> dict[str, Any]:
        """The constructor kwargs of this env (JSON-serialisable)."""
        return asdict(self.config)


def tile_views(views: np.ndarray, rows: int = 1) -> np.ndarray:
    """``uint8[K, H, W, 3]`` views as one image of ``rows`` rows, in reading order.

    Example:
        >>> tile_views(np.zeros((12, 8, 8, 3), np.uint8), rows=2).shape
        (16, 48, 3)
    """
    num_views, height, width, channels = views.shape
    grid = views.reshape(rows, num_views // rows, height, width, channels)
    return grid.transpose(0, 2, 1, 3, 4).reshape(rows * height, -1, channels)


# ---------------------------------------------------------------- materials
def house_scene(layout: HouseLayout) -> GridScene:
    """The raycaster scene of a house: its map inside a wall border, textured and lit.

    Region ``r`` (0 corridor, ``1 + i`` room ``i``) has wall, floor and ceiling texture
    ``r`` and its own light; furniture style ``s`` has wall texture ``NUM_REGIONS + s``.
    Room materials depend only on the letter, so room ``a`` looks the same in every
    house. Corridors look alike, so a fixed draw hangs pictures on 40% of the walls along
    them (the next ``NUM_PICTURES`` wall textures): a marker for each stretch.
    """
    solid = np.pad(layout.solid, 1, constant_values=True)
    region = np.pad(layout.region, 1, constant_values=-1)
    furniture = np.pad(layout.furniture, 1, constant_values=-1)
    face_texture = np.where(furniture >= 0, NUM_REGIONS + furniture, -1)
    corridor = np.pad(region == 0, 1)
    beside = corridor[:-2, 1:-1] | corridor[2:, 1:-1] | corridor[1:-1, :-2] | corridor[1:-1, 2:]
    walls = np.argwhere(solid & (furniture < 0) & beside)
    rng = np.random.default_rng(TEXTURE_SEED)
    hung = walls[rng.random(len(walls)) < PICTURE_PROB]
    first_picture = NUM_REGIONS + NUM_FURNITURE_STYLES
    face_texture[tuple(hung.T)] = first_picture + rng.integers(NUM_PICTURES, size=len(hung))
    return GridScene(solid, face_texture, region, *_materials())


def _hsv(hue: float, saturation: float, value: float) -> np.ndarray:
    return 255.0 * np.array(colorsys.hsv_to_rgb(hue % 1.0, saturation, value), dtype=np.float32)


def _materials() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Wall textures (regions, furniture, pictures), floor and ceiling textures, lights."""
    size = TEXTURE_SIZE
    rng = np.random.default_rng(TEXTURE_SEED)
    y, x = np.mgrid[0:size, 0:size] / size  # y runs down the wall, x along it
    quarter = (y * 4).astype(int)
    mortar = (np.abs(y * 4 - np.rint(y * 4)) < 0.07) | (
        np.abs((x * 2 + 0.5 * (quarter % 2)) % 1.0) < 0.06
    )
    wall_patterns = [
        np.ones((size, size)),  # plain paint
        1.0 - 0.2 * ((x * 8).astype(int) % 2),  # striped wallpaper
        np.where(y > 0.6, 0.55, 1.0) - 0.3 * (np.abs(y - 0.6) < 0.05),  # wainscot and rail
        np.where(mortar, 0.6, 1.0),  # bricks
        1.0 - 0.25 * ((np.abs(x - 0.5) > 0.42) | (np.abs(y - 0.45) > 0.4)),  # panels
    ]
    floor_patterns = [
        np.where(((x * 2).astype(int) + (y * 2).astype(int)) % 2, 0.7, 1.0),  # tiles
        1.0 - 0.25 * (np.abs(y * 4 - np.rint(y * 4)) < 0.08) - 0.1 * ((y * 4).astype(int) % 2),
        np.ones((size, size)),  # carpet (noise below)
    ]

    beams = (np.minimum(x, 1 - x) < 0.07) | (np.minimum(y, 1 - y) < 0.07)
    walls, floors, ceilings, lights = [], [], [], []
    tints = [(1.1, 1.0, 0.82), (0.88, 0.97, 1.12), (1.0, 1.0, 1.0)]
    for r in range(NUM_REGIONS):
        hue = 0.08 if r == 0 else (r - 1) * 0.618
        saturation = 0.12 if r == 0 else 0.35 + 0.2 * (r % 3) / 2
        noise = 1.0 + 0.05 * rng.standard_normal((size, size))
        pattern = wall_patterns[0 if r == 0 else (r - 1) % len(wall_patterns)]
        walls.append((pattern * noise)[..., None] * _hsv(hue, saturation, 0.85))
        floor = floor_patterns[1 if r == 0 else (r - 1) % len(floor_patterns)]
        noise = 1.0 + 0.08 * rng.standard_normal((size, size))
        floors.append((floor * noise)[..., None] * _hsv(hue + 0.5, 0.3, 0.55))
        ceilings.append(np.where(beams, 0.88, 1.0)[..., None] * _hsv(hue, 0.1, 0.95))
        brightness = 0.75 if r == 0 else (0.85, 1.0, 1.15, 0.92)[r % 4]
        lights.append(brightness * np.array(tints[r % 3], dtype=np.float32))

    edge = (np.minimum(x, 1 - x - 1 / size) < 0.07) | (np.minimum(y, 1 - y - 1 / size) < 0.05)
    shelves = (np.abs(y * 4 - np.rint(y * 4)) < 0.07) & ~edge
    for style in range(NUM_FURNITURE_STYLES):
        pattern = np.where(edge, 0.55, 1.0) - (0.35 * shelves if style % 2 else 0.0)
        colour = _hsv(style * 0.1 + 0.03, 0.65 if style % 3 else 0.2, 0.75 - 0.3 * (style % 4 == 3))
        walls.append(pattern[..., None] * colour)
    frame = (np.abs(x - 0.5) < 0.32) & (np.abs(y - 0.42) < 0.22)
    canvas = (np.abs(x - 0.5) < 0.25) & (np.abs(y - 0.42) < 0.15)
    for picture in range(NUM_PICTURES):
        colour = _hsv(picture / NUM_PICTURES + 0.05, 0.8, 0.9)
        image = np.where(canvas[..., None], colour, np.where(frame[..., None], 60.0, walls[0]))
        walls.append(image)
    as_array = [np.asarray(a, dtype=np.float32) for a in (walls, floors, ceilings, lights)]
    return as_array[0], as_array[1], as_array[2], as_array[3]
