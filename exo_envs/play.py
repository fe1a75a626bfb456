"""Drive an environment from the keyboard: ``python -m exo_envs.play ENV_ID``.

A thin layer over :func:`gymnasium.utils.play.play`: the env is made with
``render_mode="rgb_array"``, its frames are zoomed to a comfortable window size, its
``get_keys_to_action()`` bindings are printed, and it steps only while a key is held
(``wait_on_player``), so the exogenous noise moves when the agent does. Each step's
reward and ground-truth states are printed when the episode ends or a reward arrives.
Close the window (or press Escape) to stop.

Example:
    >>> main(["ExoEnvs/NoSuchEnv-v0"])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    SystemExit: exo_envs.play: unknown env id 'ExoEnvs/NoSuchEnv-v0'; registered ExoEnvs ids: ...
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym

import exo_envs  # noqa: F401  (registers the envs)
from exo_envs.validation import check_float, check_int
from exo_envs.viewer import key_names

WINDOW_HEIGHT = 480
"""Frames are zoomed (by a whole factor, never shrunk) to about this many pixels high."""


def play(
    env_id: str,
    seed: int | None = None,
    zoom: float | None = None,
    fps: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    callback: Callable[..., None] | None = None,
    **play_kwargs: Any,
) -> None:
    """Play ``env_id`` from the keyboard in a pygame window until it is closed.

    Args:
        env_id: a registered id (``ExoEnvs/...`` or any env with ``get_keys_to_action``).
        seed: seeds the first reset (later episodes continue the env's random stream).
        zoom: window scale; None zooms to about :data:`WINDOW_HEIGHT` pixels high.
        fps: steps per second while a key is held; None uses the env's ``render_fps``.
        env_kwargs: constructor kwargs for ``gym.make``.
        callback: called after every step as ``callback(obs, next_obs, action, reward,
            terminated, truncated, info)``; None prints rewards and episode ends.
        **play_kwargs: passed on to :func:`gymnasium.utils.play.play`.
    """
    from gymnasium.utils.play import play as gym_play

    env = gym.make(env_id, render_mode="rgb_array", **(env_kwargs or {}))
    if fps is not None:
        fps = check_int(fps, "fps", low=1)
    if zoom is None:
        env.reset(seed=seed)
        zoom = float(max(1, WINDOW_HEIGHT // env.render().shape[0]))
    zoom = check_float(zoom, "zoom", low=0.1)
    keys = env.get_wrapper_attr("get_keys_to_action")()
    names = env.unwrapped.action_names()
    print(f"{env_id}: " + "; ".join(f"{names[a]} = {k}" for a, k in key_names(keys).items()))
    gym_play(
        env,
        keys_to_action=keys,
        zoom=zoom,
        fps=fps,
        seed=seed,
        wait_on_player=True,
        callback=callback or _report,
        **play_kwargs,
    )
    env.close()


def _report(
    obs: Any, next_obs: Any, action: int, reward: float, terminated: bool, truncated: bool,
    info: dict[str, Any],
) -> None:  # fmt: skip
    """Print a step's outcome when something happens (a reward or the episode's end)."""
    if reward or terminated or truncated:
        end = " (terminated)" if terminated else " (truncated)" if truncated else ""
        ground = {k: info[k] for k in ("endo_state", "exo_state") if k in info}
        print(f"action {action}: reward {reward}{end} {ground}")


def main(argv: Sequence[str] | None = None) -> None:
    """The command line: ``python -m exo_envs.play ENV_ID [--seed N] [--zoom Z] ...``."""
    parser = argparse.ArgumentParser(
        prog="python -m exo_envs.play",
        description="Drive an environment from the keyboard (its key bindings are printed).",
    )
    parser.add_argument("env_id", help="a registered env id, e.g. ExoEnvs/NineMaze-v0")
    parser.add_argument("--seed", type=int, default=None, help="seed of the first reset")
    parser.add_argument("--zoom", type=float, default=None, help="window scale (default: fit)")
    parser.add_argument("--fps", type=int, default=None, help="steps per second while held")
    parser.add_argument(
        "--env-kwargs", default="{}", help="JSON constructor kwargs, e.g. '{\"num_exo\": 2}'"
    )
    args = parser.parse_args(argv)
    prog = "exo_envs.play"
    if args.env_id not in gym.registry:
        known = ", ".join(sorted(i for i in gym.registry if i.startswith("ExoEnvs/")))
        raise SystemExit(f"{prog}: unknown env id {args.env_id!r}; registered ExoEnvs ids: {known}")
    try:
        env_kwargs = json.loads(args.env_kwargs)
    except json.JSONDecodeError as error:
        raise SystemExit(f"{prog}: --env-kwargs is not valid JSON ({error})") from None
    if not isinstance(env_kwargs, dict):
        raise SystemExit(f"{prog}: --env-kwargs must be a JSON object, got {args.env_kwargs}")
    play(args.env_id, seed=args.seed, zoom=args.zoom, fps=args.fps, env_kwargs=env_kwargs)


if __name__ == "__main__":
    main()
