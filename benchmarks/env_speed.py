"""Environment steps per second on this machine, beside MiniGrid's RGB rendering.

Usage:
    python benchmarks/env_speed.py [--steps N] [--json PATH] [--rows all|exo|suite|noise]

Each configuration is made through ``gym.make`` (with its usual wrappers, as a user gets
it), reset once and stepped with uniformly random actions; the figure is the median of
three timed runs. MiniGrid's ``MiniGrid-FourRooms-v0`` with ``RGBImgObsWrapper`` runs in
the same process for a ratio (``pip install -e ".[bench]"``).

``suite`` rows time every stock-env id of :mod:`exo_envs.suite` at 48x48 (frames cached
per ground-truth state, so after the first visits no stock render runs); ``noise`` rows
time each noise wrapper alone over a fixed 48x48 frame (the panel steps its 3 copies of
that env too).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import exo_envs  # noqa: F401  (registers the ids)
from exo_envs.noise import NOISE_KINDS, Panel, Shift
from exo_envs.noise.overlay import Overlay
from exo_envs.suite import SUITE_SPECS

CONFIGS: list[tuple[str, str, dict]] = [
    # (label, env id, kwargs)
    ("NineMaze pixels 80x720", "ExoEnvs/NineMaze-v0", {"obs_type": "pixels"}),
    ("NineMaze grid 6x54", "ExoEnvs/NineMaze-v0", {"obs_type": "grid"}),
    ("ResetMaze pixels 80x720", "ExoEnvs/ResetMaze-v0", {"obs_type": "pixels"}),
    ("ResetMaze grid 11x99", "ExoEnvs/ResetMaze-v0", {"obs_type": "grid"}),
    ("HouseNav stack 12x32x32", "ExoEnvs/HouseNav-v0", {}),
    ("HouseNav tiled 32x384", "ExoEnvs/HouseNav-v0", {"obs_layout": "tiled"}),
    ("DistractorArm 64x64, all distractors", "ExoEnvs/DistractorArmSmall-v0", {}),
    ("DistractorArm 256x256, all distractors", "ExoEnvs/DistractorArm-v0", {}),
]
"""Every configuration timed; other environments add their rows here."""


class StaticFrames(gym.Env):
    """A fixed 48x48 frame: what a noise wrapper costs on its own."""

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(0, 255, (48, 48, 3), np.uint8)
        self.action_space = gym.spaces.Discrete(4)
        self._frame = np.random.default_rng(0).integers(0, 256, (48, 48, 3), dtype=np.uint8)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._frame, {}

    def step(self, action):
        return self._frame, 0.0, False, False, {}


NOISE_ROWS: dict[str, Callable[[], gym.Env]] = {
    "noise alone: none (the fixed frame)": StaticFrames,
    **{
        f"noise alone: {kind} 48x48": (lambda wrapper=wrapper: wrapper(StaticFrames()))
        for kind, wrapper in NOISE_KINDS.items()
        if kind not in ("panel", "shift")
    },
    "noise alone: panel, 3 copies (96x96)": lambda: Panel(StaticFrames(), copies=3),
    "noise alone: overlay + shift (moved)": lambda: Shift(
        Overlay(StaticFrames()), at_step=0, mode="move"
    ),
}
"""Each noise wrapper alone over :class:`StaticFrames`."""


def steps_per_second(make: Callable[[], gym.Env], steps: int, repeats: int = 3) -> float:
    env = make()
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(env.action_space.n, size=steps).tolist()
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        rates.append(steps / (time.perf_counter() - start))
    env.close()
    return float(np.median(rates))


def minigrid_maker() -> Callable[[], gym.Env] | None:
    try:
        import minigrid  # noqa: F401
        from minigrid.wrappers import RGBImgObsWrapper
    except ImportError:
        return None
    return lambda: RGBImgObsWrapper(gym.make("MiniGrid-FourRooms-v0"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    parser.add_argument(
        "--rows",
        default="all",
        choices=["all", "exo", "suite", "noise"],
        help="exo: the built-in envs; suite: stock envs with noise; noise: each wrapper alone",
    )
    args = parser.parse_args()

    results: dict[str, float] = {}
    reference = minigrid_maker()
    if reference is not None:
        results["MiniGrid-FourRooms-v0 RGBImgObsWrapper"] = steps_per_second(
            reference, max(500, args.steps // 5)
        )
    else:
        print("minigrid not installed: pip install -e '.[bench]' for the reference ratio")
    if args.rows in ("all", "exo"):
        for label, env_id, kwargs in CONFIGS:
            results[label] = steps_per_second(
                lambda env_id=env_id, kwargs=kwargs: gym.make(env_id, **kwargs), args.steps
            )
    if args.rows in ("all", "suite"):
        for env_id in SUITE_SPECS:
            results[env_id] = steps_per_second(lambda env_id=env_id: gym.make(env_id), args.steps)
    if args.rows in ("all", "noise"):
        for label, make in NOISE_ROWS.items():
            results[label] = steps_per_second(make, args.steps)

    base = results.get("MiniGrid-FourRooms-v0 RGBImgObsWrapper")
    print(f"{'configuration':<44} {'steps/s':>10} {'x MiniGrid-RGB':>15}")
    for label, rate in results.items():
        ratio = f"{rate / base:>15.1f}" if base else f"{'-':>15}"
        print(f"{label:<44} {rate:>10,.0f} {ratio}")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=2)


if __name__ == "__main__":
    main()
