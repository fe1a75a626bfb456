"""Which encoder the data ask for where the observation's shape cannot tell.

A frame whose width is a multiple of its height may be a row of side-by-side tiles
(NineMaze's nine mazes, a row of copies of an env) or one picture whose agent crosses
its whole width (CliffWalking's 4x12 grid rendered at 16x48). The tile-token encoder,
which codes one selected tile, is the right prior for the first and merges every state
outside the selected tile in the second: ``ExoEnvs/CliffWalkingOverlay-v0`` at
``size=[16, 48]``, 20,000 samples, seed 0, the tile encoder held 88.10% held out on 62
codes for 36 states (62.72% DDE) and nothing was flagged; the CNN 99.27% on 42 codes
(10.64% DDE), the figures of the suite's square 48x48 frames
(``benchmarks/results/NOTES.md``, session 30).

The data tell the two apart. In an Ex-BMDP whose exogenous parts are tiles of their own,
the elements whose change depends on the agent's action (the F statistic of
:mod:`~acstate_wrapper.training.action_dependence`) all lie in the agent's tile; in one
picture they lie wherever the agent goes. The trainer keeps the tiles where at least
:data:`MIN_TILE_SHARE` of the action-dependent elements share one tile, or where no
element depends on the action at all (nothing speaks against the shape), and reads the
frame whole otherwise (:meth:`TileCheck.keeps_tiles`). The share is near 1 for
independent tiles: an element outside the agent's tile passes the critical F by chance
with probability :data:`~acstate_wrapper.training.action_dependence.SIGNIFICANCE`
over all elements at once. On the 16x48 CliffWalking frames above the agent leaves its
first tile on 12% of the steps, and that tile still holds 94% of the dependent
elements (218, 13 and 0 per tile), so the bar is high.
"""

from __future__ import annotations

from dataclasses import dataclass

from acstate_wrapper.training.action_dependence import ActionDependence

MIN_TILE_SHARE = 0.99
"""The least share of the action-dependent elements in one tile that keeps the tiles."""


@dataclass(frozen=True)
class TileCheck:
    """Where the action acts in an observation that may be a row of tiles.

    Attributes:
        dependent: per tile, the elements whose change depends on the first action.
    """

    dependent: tuple[int, ...]

    @classmethod
    def of(cls, dependence: ActionDependence) -> TileCheck:
        """Count, per tile, the elements whose change depends on the first action, from
        the :func:`~acstate_wrapper.training.action_dependence.action_dependence` of the
        tile encoder's prepared input (its statistic shaped ``[n_tiles, token_size]``).

        Example:
            >>> import numpy as np, torch
            >>> from acstate_wrapper.data import Trajectory
            >>> from acstate_wrapper.training.action_dependence import action_dependence
            >>> rng = np.random.default_rng(0)
            >>> actions = rng.integers(2, size=600)
            >>> grid = np.zeros((601, 8, 16), np.float32)    # two 8x8 tiles
            >>> grid[1:, 0, 0] = np.cumsum(actions)          # the agent, in tile 0
            >>> grid[:, 0, 8] = rng.random(601)              # noise, in tile 1
            >>> part = Trajectory(grid, actions, 2, np.ones(600, bool), np.arange(600, 0, -1))
            >>> tiles = lambda t: torch.from_numpy(grid[t]).reshape(len(t), 8, 2, 8)
            >>> rows = lambda t: tiles(t).transpose(1, 2).reshape(len(t), 2, 64)
            >>> TileCheck.of(action_dependence(part, rows, max_k=1))
            TileCheck(dependent=(1, 0))
            >>> grid[1:, 0, 8] = np.cumsum(actions)          # the agent acts in both tiles
            >>> TileCheck.of(action_dependence(part, rows, max_k=1)).keeps_tiles
            False
        """
        per_tile = (dependence.statistic > dependence.critical).sum(1)
        return cls(tuple(int(n) for n in per_tile))

    @property
    def top_share(self) -> float | None:
        """The share of the action-dependent elements in the tile that holds most of
        them (None where no element depends on the action)."""
        total = sum(self.dependent)
        return max(self.dependent) / total if total else None

    @property
    def keeps_tiles(self) -> bool:
        """Whether the tile-token encoder suits the data (see the module docstring)."""
        share = self.top_share
        return share is None or share >= MIN_TILE_SHARE
