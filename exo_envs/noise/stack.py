"""Compose noise wrappers from JSON-able specs, innermost first.

A spec is a dict with a ``kind`` (a key of :data:`NOISE_KINDS`) and that wrapper's keyword
arguments; registered envs keep their noise as a list of such specs.

Example:
    >>> import gymnasium as gym
    >>> from exo_envs.noise.pixels import Pixels
    >>> frames = Pixels(gym.make("CartPole-v1", render_mode="rgb_array"), size=48)
    >>> env = add_noise(frames, [{"kind": "overlay", "num_sprites": 2}, {"kind": "lighting"}])
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["exo_state"].shape
    ((48, 48, 3), (8,))
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym

from exo_envs.noise.background import Background
from exo_envs.noise.camera import Camera
from exo_envs.noise.lighting import Lighting
from exo_envs.noise.overlay import Overlay
from exo_envs.noise.panel import Panel
from exo_envs.noise.shift import Shift

NOISE_KINDS: dict[str, Callable[..., gym.Wrapper]] = {
    "background": Background,
    "camera": Camera,
    "lighting": Lighting,
    "overlay": Overlay,
    "panel": Panel,
    "shift": Shift,
}
"""Every noise kind by name (``shift`` acts on the kinds under it)."""


def add_noise(
    env: gym.Env,
    specs: Sequence[Mapping[str, Any]],
    make_copy: Callable[[], gym.Env] | None = None,
) -> gym.Env:
    """``env`` wrapped in the noise of each spec, the first innermost.

    Args:
        env: an env with ``uint8[H, W, 3]`` observations (see :class:`Pixels`).
        specs: dicts ``{"kind": name, **kwargs}``.
        make_copy: passed to a ``panel`` (builds one copy of ``env``).

    Raises:
        ValueError: a spec without a known ``kind``.
    """
    for spec in specs:
        if not isinstance(spec, Mapping) or spec.get("kind") not in NOISE_KINDS:
            raise ValueError(
                f"each noise spec must be a dict with 'kind' one of {sorted(NOISE_KINDS)}, "
                f"got {spec!r}"
            )
        kwargs = {k: v for k, v in spec.items() if k != "kind"}
        if spec["kind"] == "panel" and make_copy is not None:
            kwargs.setdefault("make_copy", make_copy)
        env = NOISE_KINDS[spec["kind"]](env, **kwargs)
    return env
