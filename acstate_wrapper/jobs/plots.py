"""Figures for discovered codes: co-occurrence heat maps, code-to-cell maps, image grids.

Plotting is kept apart from computing: these functions take the arrays that
:mod:`acstate_wrapper.metrics` produces and write PNG files with matplotlib. Each figure
is a :class:`~matplotlib.figure.Figure` drawn on its own Agg canvas, never through
``pyplot``: they work without a display, and importing or calling them leaves the
process's matplotlib backend (a notebook's, say) as it was.

Example:
    >>> import tempfile
    >>> path = plot_cooccurrence(np.eye(3), tempfile.mkdtemp() + "/counts.png")
    >>> path.stat().st_size > 0
    True
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def _figure(**kwargs) -> Figure:
    """A figure on its own Agg canvas (no pyplot state, no backend switch)."""
    figure = Figure(**kwargs)
    FigureCanvasAgg(figure)
    return figure


def _save(figure: Figure, path: str | Path) -> Path:
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    return Path(path)


def _draw_cooccurrence(figure, axes, counts: np.ndarray, title: str) -> None:
    """One heat map of ``counts[ground, code]``, codes ordered by their most frequent state;
    each count one cell (no interpolation: 120 codes in a narrow panel would blur)."""
    used = np.flatnonzero(counts.sum(axis=0))
    order = used[np.argsort(counts[:, used].argmax(axis=0), kind="stable")]
    image = axes.imshow(
        np.log1p(counts[:, order]), aspect="auto", cmap="viridis", interpolation="nearest"
    )
    axes.set_xlabel(f"learned code ({len(order)} used, ordered by modal state)")
    axes.set_ylabel("ground-truth endogenous state")
    axes.set_title(title)
    figure.colorbar(image, ax=axes, label="log(1 + count)")


def plot_cooccurrence(counts: np.ndarray, path: str | Path, title: str = "") -> Path:
    """Heat map of ``counts[ground, code]``; codes ordered by their most frequent state."""
    n_used = int((counts.sum(axis=0) > 0).sum())
    figure = _figure(figsize=(max(4.0, 0.12 * n_used + 2), 4.5))
    axes = figure.subplots()
    _draw_cooccurrence(figure, axes, counts, title or "co-occurrence (log1p counts)")
    return _save(figure, path)


def plot_cooccurrences(
    panels: dict[str, np.ndarray], path: str | Path, title: str = "co-occurrence"
) -> Path:
    """Co-occurrence heat maps of several methods side by side, three panels a row."""
    n_cols = min(3, len(panels))
    n_rows = -(-len(panels) // n_cols)
    figure = _figure(figsize=(4.4 * n_cols, 3.8 * n_rows))
    axes = figure.subplots(n_rows, n_cols, squeeze=False)
    for axis, (name, counts) in zip(axes.flat, panels.items(), strict=False):
        _draw_cooccurrence(figure, axis, counts, name)
    for axis in list(axes.flat)[len(panels) :]:
        axis.set_visible(False)
    figure.suptitle(title)
    return _save(figure, path)


def plot_image_grid(
    rows: dict[str, list[np.ndarray]],
    columns: list[str],
    path: str | Path,
    title: str = "",
) -> Path:
    """A grid of ``uint8`` RGB images: one row per name, one column per title."""
    figure = _figure(figsize=(1.6 * len(columns), 1.7 * len(rows)))
    axes = figure.subplots(len(rows), len(columns), squeeze=False)
    for axis_row, (name, images) in zip(axes, rows.items(), strict=True):
        for axis, image in zip(axis_row, images, strict=True):
            axis.imshow(image)
            axis.set_xticks([])
            axis.set_yticks([])
        axis_row[0].set_ylabel(name, fontsize=8)
    for axis, column in zip(axes[0], columns, strict=True):
        axis.set_title(column, fontsize=8)
    if title:
        figure.suptitle(title, fontsize=9)
    return _save(figure, path)


def plot_code_map(
    cells: np.ndarray,
    mapping_codes: np.ndarray,
    grid_shape: tuple[int, int],
    path: str | Path,
    title: str = "",
) -> Path:
    """For a maze: each free cell coloured and labelled by the code most often seen there.

    Args:
        cells: ``int[num_states, 2]`` (row, col) of each ground state.
        mapping_codes: ``int[num_states]`` modal code of each ground state (-1 unseen).
        grid_shape: the maze's (rows, cols).
    """
    grid = np.full(grid_shape, np.nan)
    for (row, col), code in zip(cells, mapping_codes, strict=True):
        grid[row, col] = code if code >= 0 else np.nan
    figure = _figure(figsize=(0.45 * grid_shape[1] + 1.5, 0.45 * grid_shape[0] + 1))
    axes = figure.subplots()
    axes.imshow(grid, cmap="tab20", interpolation="nearest")
    for (row, col), code in zip(cells, mapping_codes, strict=True):
        if code >= 0:
            axes.text(col, row, str(code), ha="center", va="center", fontsize=7)
    axes.set_xticks([])
    axes.set_yticks([])
    axes.set_title(title or "modal code of each cell")
    return _save(figure, path)


def plot_visitation(
    maps: dict[str, np.ndarray], path: str | Path, title: str = "state visitation"
) -> Path:
    """Side-by-side heat maps of visit counts over a maze (NaN for walls)."""
    figure = _figure(figsize=(3.2 * len(maps), 3.4))
    axes = figure.subplots(1, len(maps), squeeze=False)
    for axis, (name, grid) in zip(axes[0], maps.items(), strict=True):
        image = axis.imshow(np.log1p(grid), cmap="magma")
        axis.set_title(name)
        axis.set_xticks([])
        axis.set_yticks([])
        figure.colorbar(image, ax=axis, fraction=0.046)
    figure.suptitle(title)
    return _save(figure, path)


def plot_exploration(
    curves: dict[str, list[tuple[int, int]]], num_states: int, path: str | Path, title: str = ""
) -> Path:
    """Ground-truth states explored against environment steps, one line per policy."""
    figure = _figure(figsize=(5.5, 3.6))
    axes = figure.subplots()
    for name, curve in curves.items():
        if curve:
            steps, states = zip(*curve, strict=True)
            axes.plot(steps, states, label=name)
    axes.axhline(num_states, color="grey", linestyle=":", label=f"all {num_states} states")
    axes.set_xlabel("environment steps")
    axes.set_ylabel("ground-truth states explored")
    axes.set_title(title or "exploration")
    axes.legend()
    return _save(figure, path)
