"""How much of the DistractorArm frame the distractors change while the arm stays still.

Usage:
    python benchmarks/arm_coverage.py [--steps N]

For each image size: the fraction of pixels that move by more than 8 (of 255, any
channel) from the first frame at some point during N ``stay`` steps, with all
distractors, with the objects only (no lighting or camera jitter), and with each alone.
"""

from __future__ import annotations

import argparse

from exo_envs.arm.distractors import DISTRACTORS
from exo_envs.arm.env import changing_pixel_fraction


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args()

    objects = [name for name, cls in DISTRACTORS.items() if not cls.camera_effect]
    settings = {"all distractors": list(DISTRACTORS), "objects only": objects}
    settings.update({name: [name] for name in DISTRACTORS})
    sizes = (64, 256)
    print(f"{'distractors':<18}" + "".join(f"{f'{s}x{s}':>10}" for s in sizes))
    for label, names in settings.items():
        fractions = [
            changing_pixel_fraction(args.steps, image_size=size, distractors=names)
            for size in sizes
        ]
        print(f"{label:<18}" + "".join(f"{f:>10.1%}" for f in fractions))


if __name__ == "__main__":
    main()
