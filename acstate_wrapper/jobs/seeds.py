"""Figures over several seeds: mean, standard deviation and the worst seed.

"Worst" depends on the figure: the lowest accuracy, the highest error. A row measured
on each seed becomes one row whose numbers are the means, with ``spread[key]`` holding
the standard deviation and the worst value, and ``per_seed`` the rows it came from.

Example:
    >>> summarise([99.0, 100.0, 98.0])
    SeedSummary(mean=99.0, std=1.0, worst=98.0, n=3)
    >>> summarise([0.5, 0.0, 1.0], better="lower").worst
    1.0
    >>> row = aggregate_rows([[{"method": "a", "dde": 1.0, "ok": True}],
    ...                       [{"method": "a", "dde": 3.0, "ok": False}]])[0]
    >>> row["dde"], row["spread"]["dde"]["worst"], row["ok"]
    (2.0, 3.0, False)
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

Better = Literal["higher", "lower", "neither"]
"""Which way a figure improves: its worst seed is the lowest (``"higher"``), the highest
(``"lower"``), or not defined (``"neither"``: a count of codes, say)."""

DIRECTIONS: dict[str, Better] = {
    "dde": "lower",
    "dde_pct": "lower",
    "exo_probe": "lower",
    "minutes": "lower",
    "train_minutes": "lower",
    "reference_ms": "lower",
    "threads": "neither",
    "codes_used": "neither",
    "states": "neither",
}
"""The direction of the columns, by the names the tables and benchmarks give them, that
are not better higher; a table adds its own (:attr:`TableResult.better`)."""


@dataclass(frozen=True)
class SeedSummary:
    """A figure over ``n`` seeds: mean, sample standard deviation (0 for one seed) and
    the worst seed's value (None when ``better`` is ``"neither"``)."""

    mean: float
    std: float
    worst: float | None
    n: int


def summarise(values: Sequence[float], better: Better = "higher") -> SeedSummary:
    """Mean, standard deviation (``ddof=1``) and worst of one figure over seeds."""
    if better not in ("higher", "lower", "neither"):
        raise ValueError(f"better must be 'higher', 'lower' or 'neither', got {better!r}")
    if not values:
        raise ValueError("summarise needs at least one value")
    array = np.asarray(values, dtype=float)
    std = float(array.std(ddof=1)) if len(array) > 1 else 0.0
    worst = {"higher": array.min(), "lower": array.max()}.get(better)
    return SeedSummary(
        mean=float(array.mean()),
        std=std,
        worst=None if worst is None else float(worst),
        n=len(array),
    )


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def aggregate_values(values: Sequence[Any], better: Better = "higher") -> tuple[Any, dict | None]:
    """One value for a column from its per-seed values, and its spread (or None).

    Numbers: the mean, with ``{"std", "worst"}``; booleans: True
    only if every seed is (the worst seed decides); equal values: that value; other
    strings: each distinct value with its count (``"wrong (5) x2, correct (6) x3"``);
    anything else: the list of per-seed values.
    """
    if all(_is_number(v) for v in values):
        found = summarise(values, better)
        spread = {"std": found.std}
        if found.worst is not None:
            spread["worst"] = found.worst
        return found.mean, spread
    if all(isinstance(v, bool) for v in values):
        return all(values), None
    if all(v == values[0] for v in values):
        return values[0], None
    if all(isinstance(v, str) for v in values):
        return ", ".join(f"{v} x{n}" for v, n in Counter(values).most_common()), None
    return list(values), None


def aggregate_rows(
    per_seed: Sequence[Sequence[dict[str, Any]]],
    better: Mapping[str, Better] | None = None,
    key: str = "method",
) -> list[dict[str, Any]]:
    """One row per ``row[key]`` found in every seed's rows, in the first seed's order.

    Args:
        per_seed: the rows measured with each seed.
        better: the direction of columns beyond (or unlike) :data:`DIRECTIONS`.
        key: the column naming a row.

    Returns:
        Rows of :func:`aggregate_values` per column (a per-seed ``"seed"`` column is
        dropped), with ``spread`` (``{column: {"std", "worst"}}``), ``per_seed`` (the
        rows they came from) and ``n_seeds``.
    """
    better = {**DIRECTIONS, **(better or {})}
    if not per_seed:
        raise ValueError("aggregate_rows needs the rows of at least one seed")
    by_name = [{row[key]: row for row in rows} for rows in per_seed]
    found = []
    for name in by_name[0]:
        if not all(name in rows for rows in by_name):
            continue
        rows = [rows[name] for rows in by_name]
        merged: dict[str, Any] = {}
        spread: dict[str, dict] = {}
        for column in rows[0]:
            if column == "seed":
                continue
            values = [row.get(column) for row in rows]
            merged[column], column_spread = aggregate_values(values, better.get(column, "higher"))
            if column_spread is not None:
                spread[column] = column_spread
        found.append({**merged, "spread": spread, "per_seed": rows, "n_seeds": len(rows)})
    return found


def spread_cell(value: Any, spread: Mapping[str, Any] | None, fmt: str) -> str:
    """A Markdown cell: ``mean ± std (worst w)`` for a figure over seeds, the value
    formatted with ``fmt`` for a number, else as text.

    Example:
        >>> spread_cell(99.5, {"std": 0.5, "worst": 99.0}, ".1f")
        '99.5 ± 0.5 (worst 99.0)'
        >>> spread_cell(36.0, {"std": 0.0}, "d"), spread_cell("-", None, ".2f")
        ('36.0 ± 0.0', '-')
    """
    if isinstance(value, bool):
        return "yes" if value else "no"
    if not _is_number(value):
        return "-" if value is None else str(value)
    if spread is None:
        return format(value, fmt)
    fmt = ".1f" if fmt == "d" else fmt  # a mean count is not an integer
    cell = f"{format(value, fmt)} ± {format(spread['std'], fmt)}"
    if spread.get("worst") is not None:
        cell += f" (worst {format(spread['worst'], fmt)})"
    return cell
