"""A picture of every noise kind on one stock env (the README's ``docs/noise_kinds.png``).

Run:
    python -m exo_envs.noise.gallery docs/noise_kinds.png

Each column is one noise kind over the same MiniGrid-Empty-8x8 walk (seed 0); the rows
are steps 0, 10 and 20 of it. The panel's 96x96 tiling is shown at half size.

Example:
    >>> sheet = contact_sheet(steps=(0, 1), scale=1)
    >>> sheet.shape[2], sheet.dtype
    (3, dtype('uint8'))
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

COLUMNS: list[tuple[str, list[dict[str, Any]]]] = [
    ("none", []),
    ("overlay", [{"kind": "overlay"}]),
    ("panel", [{"kind": "panel", "copies": 3}]),
    ("background", [{"kind": "background", "key_colour": [0, 0, 0]}]),
    ("lighting", [{"kind": "lighting"}]),
    ("camera", [{"kind": "camera", "jitter": 2, "drift": 4}]),
    ("shift", [{"kind": "overlay"}, {"kind": "shift", "at_step": 10, "mode": "move"}]),
]
"""(title, noise specs) of each column."""


def contact_sheet(
    stock: str = "MiniGrid-Empty-8x8-v0", steps: Sequence[int] = (0, 10, 20), scale: int = 3
) -> np.ndarray:
    """``uint8[H, W, 3]``: each column a noise kind, each row a step of one random walk."""
    from exo_envs.stock.env import StockExoEnv

    actions = np.random.default_rng(1).integers(3, size=max(steps)).tolist()
    tile, label_height = 48 * scale, 14 * scale
    columns = []
    for title, noise in COLUMNS:
        env = StockExoEnv(stock, noise=noise)
        frame, _ = env.reset(seed=0)
        frames = [frame]
        for action in actions:
            frames.append(env.step(action)[0])
        cells = [
            cv2.resize(frames[t], (tile, tile), interpolation=cv2.INTER_NEAREST) for t in steps
        ]
        label = np.full((label_height, tile, 3), 255, np.uint8)
        cv2.putText(
            label,
            title,
            (4 * scale, 10 * scale),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.27 * scale,
            (0, 0, 0),
            max(1, scale // 2),
            cv2.LINE_AA,
        )
        gap = np.full((2 * scale, tile, 3), 255, np.uint8)
        column = [label]
        for cell in cells:
            column += [cell, gap]
        columns.append(np.concatenate(column))
        columns.append(np.full((columns[-1].shape[0], 2 * scale, 3), 255, np.uint8))
        env.close()
    return np.concatenate(columns[:-1], axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", default="docs/noise_kinds.png")
    parser.add_argument("--stock", default="MiniGrid-Empty-8x8-v0")
    args = parser.parse_args()
    sheet = contact_sheet(args.stock)
    cv2.imwrite(args.out, cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]})")


if __name__ == "__main__":
    main()
