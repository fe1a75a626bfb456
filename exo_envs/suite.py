"""The registered suite: stock Gymnasium envs with exogenous noise, under ``ExoEnvs/``.

Every id is a :class:`~exo_envs.stock.env.StockExoEnv` (entry point by string: importing
this module imports neither minigrid, cv2 nor pygame). Frames are 48x48 per tile; a
``Panel`` id tiles the agent with 3 randomly driven copies (96x96); ``Overlay`` sprites are
translucent (:data:`SPRITE_OPACITY`). ``MiniGrid`` ids need
the ``minigrid`` extra and say so at ``gym.make``. Every kwarg can be overridden:
``gym.make("ExoEnvs/TaxiOverlay-v0", size=64, noise=[{"kind": "lighting"}])``.

Example:
    >>> import gymnasium as gym
    >>> env = gym.make("ExoEnvs/CliffWalkingOverlay-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["endo_state"], env.unwrapped.num_endo_states
    ((48, 48, 3), 36, 48)
"""

from __future__ import annotations

from typing import Any

ENTRY_POINT = "exo_envs.stock.env:StockExoEnv"
SPRITE_OPACITY = 0.5
"""Sprites in the suite are translucent: the agent shows through them, so the frame still
tells the endogenous state, as an Ex-BMDP requires. Opaque sprites (``opacity=1``) hide
the agent outright in some frames, and then no encoder can tell the state from the frame
alone (measured by ``benchmarks/overlay_occlusion.py`` over 3,000 random steps: fully
hidden in 15% of MiniGridEmpty8x8 frames, 7% of FrozenLake8x8's, 4% of CliffWalking's)."""
OVERLAY: list[dict[str, Any]] = [{"kind": "overlay", "num_sprites": 3, "opacity": SPRITE_OPACITY}]
PANEL: list[dict[str, Any]] = [{"kind": "panel", "copies": 3}]
MIXED: list[dict[str, Any]] = [
    {"kind": "background", "key_colour": [0, 0, 0]},  # MiniGrid's black floor
    {"kind": "overlay", "num_sprites": 2, "shape": "disc", "opacity": SPRITE_OPACITY},
    {"kind": "lighting"},
    {"kind": "camera"},
]
SHIFTED: list[dict[str, Any]] = [
    *OVERLAY,
    {"kind": "lighting"},
    {"kind": "shift", "at_step": 100, "mode": "move"},
]

STOCK: dict[str, str] = {
    "MiniGridEmpty8x8": "MiniGrid-Empty-8x8-v0",
    "MiniGridEmpty16x16": "MiniGrid-Empty-16x16-v0",
    "MiniGridDoorKey5x5": "MiniGrid-DoorKey-5x5-v0",
    "FrozenLake": "FrozenLake-v1",
    "FrozenLake8x8": "FrozenLake8x8-v1",
    "CliffWalking": "CliffWalking-v1",
    "Taxi": "Taxi-v4",
}
"""Suite name of each stock env."""

VARIANTS: list[tuple[str, str, list[dict[str, Any]]]] = [
    ("MiniGridEmpty8x8", "Overlay", OVERLAY),
    ("MiniGridEmpty8x8", "Panel", PANEL),
    ("MiniGridEmpty8x8", "Mixed", MIXED),
    ("MiniGridEmpty8x8", "Shift", SHIFTED),
    ("MiniGridEmpty16x16", "Overlay", OVERLAY),
    ("MiniGridDoorKey5x5", "Overlay", OVERLAY),
    ("MiniGridDoorKey5x5", "Panel", PANEL),
    ("FrozenLake", "Overlay", OVERLAY),
    ("FrozenLake", "Panel", PANEL),
    ("FrozenLake8x8", "Overlay", OVERLAY),
    ("CliffWalking", "Overlay", OVERLAY),
    ("CliffWalking", "Panel", PANEL),
    ("Taxi", "Overlay", OVERLAY),
    ("Taxi", "Panel", PANEL),
]
"""(stock name, variant, noise specs) of every suite id."""

SUITE_SPECS: dict[str, dict[str, Any]] = {
    f"ExoEnvs/{name}{variant}-v0": {
        "entry_point": ENTRY_POINT,
        "kwargs": {"stock": STOCK[name], "size": 48, "noise": noise},
    }
    for name, variant, noise in VARIANTS
}
"""Registration arguments of every suite id (kwargs are JSON-serialisable)."""
