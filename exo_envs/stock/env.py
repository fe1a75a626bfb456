"""A stock Gymnasium env turned into an Ex-BMDP: frames, ground truth and exogenous noise.

:class:`StockExoEnv` owns the stock env and the wrapper stack over it
(stock env -> ground-truth adapter -> :class:`~exo_envs.noise.pixels.Pixels` with a frame
cache -> the noise wrappers), and is itself the unwrapped env, so the ground truth sits
where the project's metrics and jobs look for it: ``env.unwrapped.num_endo_states``,
``endo_transition``, ``endo_transition_table()``, ``info["endo_state"]`` and
``reset(options={"endo_state": s})``.

Example:
    >>> import gymnasium as gym
    >>> env = StockExoEnv("FrozenLake-v1", noise=[{"kind": "overlay"}])
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["endo_state"], env.num_endo_states
    ((48, 48, 3), 0, 16)
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from exo_envs.core import ExoBMDPEnv
from exo_envs.noise.pixels import Pixels
from exo_envs.noise.shift import noise_layers
from exo_envs.noise.stack import add_noise
from exo_envs.stock.ground_truth import GroundTruth
from exo_envs.validation import check_choice, check_int
from exo_envs.viewer import key_bindings

DEFAULT_CACHE_BYTES = 32 * 2**20
"""Frame cache bound of each base env (32 MiB: every state of the suite at 48x48)."""

DETERMINISTIC_TOY_TEXT: dict[str, dict[str, Any]] = {
    "FrozenLake": {"is_slippery": False},
    "CliffWalking": {"is_slippery": False},
    "Taxi": {"is_rainy": False, "fickle_passenger": False},
}
"""Stock kwargs that make each toy-text env deterministic (set unless given)."""


STOCK_KEYS: dict[str, dict[str, int]] = {
    "FrozenLake": {"K_LEFT": 0, "K_DOWN": 1, "K_RIGHT": 2, "K_UP": 3},
    "CliffWalking": {"K_UP": 0, "K_RIGHT": 1, "K_DOWN": 2, "K_LEFT": 3},
    "Taxi": {"K_DOWN": 0, "K_UP": 1, "K_RIGHT": 2, "K_LEFT": 3, "K_p": 4, "K_o": 5},
    "MiniGrid": {
        "K_LEFT": 0,
        "K_RIGHT": 1,
        "K_UP": 2,
        "K_p": 3,
        "K_o": 4,
        "K_t": 5,
        "K_RETURN": 6,
    },
}
"""pygame key names for each stock family's actions, in the family's own action order."""

NO_SDL_SIGNAL_HANDLERS = "SDL_NO_SIGNAL_HANDLERS"
"""SDL's hint (read from the environment when SDL starts) to leave SIGINT and SIGTERM to
the process: set by :func:`make_stock` unless the user has set it."""


def make_stock(stock: str, stock_kwargs: Mapping[str, Any] | None = None) -> gym.Env:
    """``gym.make`` of a stock id (importing ``minigrid`` for ``MiniGrid-`` ids).

    Only registered ids are made: the ``module:Env-v0`` form, which makes Gymnasium
    import ``module``, is refused (the id may come from a file's kwargs).
    """
    if not isinstance(stock, str):
        raise TypeError(f"stock must be a registered env id (a str), got {stock!r}")
    if stock.startswith("MiniGrid-"):
        from exo_envs.stock.minigrid_adapter import require_minigrid

        require_minigrid()
    if ":" in stock or stock not in gym.registry:
        raise ValueError(
            f"stock must be a registered Gymnasium id such as 'FrozenLake-v1' or "
            f"'MiniGrid-Empty-8x8-v0' (no 'module:' prefix), got {stock!r}"
        )
    if stock_kwargs is not None and not isinstance(stock_kwargs, Mapping):
        raise TypeError(f"stock_kwargs must be a dict of gym.make kwargs, got {stock_kwargs!r}")
    kwargs = dict(stock_kwargs or {})
    for family, deterministic in DETERMINISTIC_TOY_TEXT.items():
        if stock.startswith(family):
            kwargs = {**deterministic, **kwargs}
    # Gymnasium's toy-text renderers start SDL, whose signal handler would turn SIGTERM
    # into a window event nobody reads: `kill` or a time limit could not stop a run
    os.environ.setdefault(NO_SDL_SIGNAL_HANDLERS, "1")
    return gym.make(stock, disable_env_checker=True, **kwargs)


def make_adapter(env: gym.Env, layout_seed: int = 0, canonical: bool = True) -> GroundTruth:
    """The ground-truth adapter of a stock env (toy-text or MiniGrid).

    Raises:
        TypeError: an env no adapter knows.
    """
    from exo_envs.stock.toy_text import TOY_TEXT_CLASSES, ToyTextGroundTruth

    if type(env.unwrapped).__name__ in TOY_TEXT_CLASSES:
        return ToyTextGroundTruth(env, canonical=canonical)
    if type(env.unwrapped).__module__.startswith("minigrid"):
        from exo_envs.stock.minigrid_adapter import MiniGridGroundTruth

        return MiniGridGroundTruth(env, layout_seed=layout_seed, stock_observation=False)
    raise TypeError(
        f"no ground-truth adapter for {type(env.unwrapped).__name__} (known: MiniGrid, "
        "FrozenLake, CliffWalking, Taxi): wrap it with exo_envs.stock.GroundTruth(env, "
        "state_fn=...) and the noise wrappers yourself"
    )


def make_base(
    stock: str,
    stock_kwargs: Mapping[str, Any] | None,
    size: int | Sequence[int],
    cache_bytes: int,
    layout_seed: int,
    canonical: bool = True,
) -> Pixels:
    """Stock env -> ground-truth adapter -> cached frames: one noise-free base env."""
    adapter = make_adapter(make_stock(stock, stock_kwargs), layout_seed, canonical)
    return Pixels(
        adapter,
        size=tuple(size) if not isinstance(size, int) else size,
        source="render",
        cache_bytes=cache_bytes,
    )


class StockExoEnv(ExoBMDPEnv[np.ndarray]):
    """A stock env's frames with exogenous noise, and its ground truth.

    ## Description
    The stock env (MiniGrid, FrozenLake, CliffWalking or Taxi) is stepped by the agent;
    its frame (resized to ``size``, cached per ground-truth state) passes through the
    noise wrappers listed in ``noise``, innermost first. No noise ever reads the agent's
    actions. MiniGrid envs restart from one layout (``layout_seed``) every episode.

    ## Action Space
    The stock env's ``Discrete`` actions (MiniGrid: 7, FrozenLake and CliffWalking: 4,
    Taxi: 6).

    ## Observation Space
    ``Box(0, 255, (H, W, 3), uint8)``: ``size`` (48x48), or the panel's tiling of it.

    ## Rewards
    The stock env's.

    ## Termination
    The stock env's termination and truncation (MiniGrid's ``max_steps``, toy-text's
    registered time limits).

    ## Ground truth in info
    ``endo_state``: the stock state id (toy-text ``s``; MiniGrid: cell, heading, carried
    object and object layout, numbered by breadth-first search from the reset state);
    ``exo_state``: the noise wrappers' states, concatenated (float).

    ## Registered Configurations
    See :data:`exo_envs.suite.SUITE`.

    Args:
        stock: a Gymnasium id (``"MiniGrid-Empty-8x8-v0"``, ``"FrozenLake-v1"``, ...).
        stock_kwargs: keyword arguments of the stock env (toy-text envs default to their
            deterministic settings).
        size: frame height and width.
        noise: noise specs, ``{"kind": name, **kwargs}`` (see :mod:`exo_envs.noise.stack`).
        cache_bytes: frame cache bound of the base env and of each panel copy (0: off).
        layout_seed: MiniGrid's reset seed (the layout every episode starts from).
        canonical: toy-text only: draw Taxi's cab one way (see :mod:`.toy_text`).
        render_mode: ``rgb_array``, ``human`` or ``None``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        stock: str,
        stock_kwargs: dict[str, Any] | None = None,
        size: int | list[int] = 48,
        noise: list[dict[str, Any]] | None = None,
        cache_bytes: int = DEFAULT_CACHE_BYTES,
        layout_seed: int = 0,
        canonical: bool = True,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(render_mode)
        self.stock_id = stock
        cache_bytes = check_int(cache_bytes, "cache_bytes", low=0)
        make = functools.partial(
            make_base,
            stock,
            stock_kwargs,
            size,
            cache_bytes,
            check_int(layout_seed, "layout_seed", low=0),
            check_choice(canonical, "canonical", (True, False)),
        )
        self.base = make()
        self.adapter: GroundTruth = self.base.env
        if cache_bytes and not self.adapter.frames_follow_state:
            raise ValueError(
                "canonical=False draws Taxi's stock frames, whose cab faces its last move, "
                "so the frame cache cannot key them by state: pass cache_bytes=0 with it"
            )
        self.stack = add_noise(self.base, list(noise or []), make_copy=make)
        for layer in noise_layers(self.stack):  # a panel's copies draw the same frames
            for clone in getattr(layer, "copies", []):
                clone.share_cache(self.base)
        self.observation_space = self.stack.observation_space
        self.action_space = gym.spaces.Discrete(int(self.base.action_space.n))
        self._frame: np.ndarray | None = None

    def get_keys_to_action(self) -> dict[tuple[int, ...], int]:
        """Keys for :func:`gymnasium.utils.play.play`: arrows in each stock
        family's own action order, plus its extra actions (Taxi: P pick up, O drop off;
        MiniGrid: arrows turn and go forward, P pick up, O drop, T toggle, Enter done)."""
        family = next((name for name in STOCK_KEYS if self.stock_id.startswith(name)), None)
        if family is None:
            return super().get_keys_to_action()
        return key_bindings(STOCK_KEYS[family])

    # ------------------------------------------------------------ ground truth
    @property
    def num_endo_states(self) -> int:
        return self.adapter.num_endo_states

    def endo_transition(self, state: int, action: int) -> int:
        return self.adapter.endo_transition(state, action)

    def endo_transition_table(self) -> np.ndarray:
        return self.adapter.endo_transition_table()

    @property
    def endo_start_state(self) -> int:
        return self.adapter.endo_start_state

    # ------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        frame, info = self.stack.reset(seed=seed, options=options)
        info.setdefault("exo_state", np.zeros(0))  # (noise=[]: none)
        self._frame = _own(frame)
        if self.render_mode == "human":
            self.render()
        return self._frame, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._frame is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        action = self._check_action(action)
        frame, reward, terminated, truncated, info = self.stack.step(action)
        info.setdefault("exo_state", np.zeros(0))
        self._frame = _own(frame)
        if self.render_mode == "human":
            self.render()
        return self._frame, float(reward), bool(terminated), bool(truncated), info

    def _render_frame(self) -> np.ndarray:
        if self._frame is None:
            return np.zeros(self.observation_space.shape, dtype=np.uint8)
        return np.array(self._frame)

    def close(self) -> None:
        self.stack.close()
        super().close()


def _own(frame: np.ndarray) -> np.ndarray:
    """A frame the caller may keep and modify: cached frames (read-only) are copied."""
    return frame if frame.flags.writeable else frame.copy()
