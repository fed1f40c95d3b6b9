"""Plots of a design sweep: the Pareto front and the scores against the design parameters.

Only the ``screwplan sweep`` command imports this module; matplotlib is imported inside the
functions (Agg canvas, object API, as :mod:`planner.app.plots`), never by the sweep library.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import combinations
from typing import Any

from .plots import figure
from .sweep import SweepSpec

__all__ = ["parameters_figure", "pareto_figure"]


def _label(spec: SweepSpec, name: str) -> str:
    senses = {s.name: s.sense for s in spec.scores}
    return f"{name} ({senses[name]})" if name in senses else name


def _groups(
    table: Sequence[dict[str, Any]], front: Sequence[int], names: Sequence[str]
) -> dict[str, list[dict[str, Any]]]:
    on = set(front)
    finite = [
        r
        for r in table
        if r["status"] == "ok" and all(r[n] is not None and math.isfinite(r[n]) for n in names)
    ]
    return {
        "infeasible": [r for r in finite if not r["feasible"]],
        "feasible": [r for r in finite if r["feasible"] and r["design_id"] not in on],
        "Pareto front": [r for r in finite if r["design_id"] in on],
    }


_STYLE = {
    "infeasible": dict(color="0.7", s=10, marker="x", lw=0.8),
    "feasible": dict(color="tab:blue", s=14, alpha=0.7),
    "Pareto front": dict(color="tab:red", s=30, edgecolor="k", lw=0.5, zorder=3),
}


def pareto_figure(spec: SweepSpec, table: Sequence[dict[str, Any]], front: Sequence[int]) -> Any:
    """Every pair of the Pareto scores: all evaluated designs, the feasible ones and the front.

    Designs with an infinite score (a task they cannot perform) or that failed are left out.
    """
    names = list(spec.pareto)
    pairs = list(combinations(names, 2)) or [("design_id", names[0])]
    ncols = min(3, len(pairs))
    nrows = math.ceil(len(pairs) / ncols)
    fig, axes = figure(nrows, ncols, size=(4.2 * ncols, 3.6 * nrows))
    groups = _groups(table, front, names)
    for k, (a, b) in enumerate(pairs):
        ax = axes[k // ncols, k % ncols]
        for label, rows in groups.items():
            if rows:
                ax.scatter([r[a] for r in rows], [r[b] for r in rows], label=label, **_STYLE[label])
        ax.set_xlabel(_label(spec, a))
        ax.set_ylabel(_label(spec, b))
        ax.grid(alpha=0.3)
    for k in range(len(pairs), nrows * ncols):
        axes[k // ncols, k % ncols].set_visible(False)
    axes[0, 0].legend(fontsize=8)
    n_front = len(groups["Pareto front"])
    fig.suptitle(f"{spec.name}: {n_front} designs on the Pareto front of {len(table)}")
    return fig


def parameters_figure(
    spec: SweepSpec, table: Sequence[dict[str, Any]], front: Sequence[int]
) -> Any:
    """Each Pareto score against each swept parameter (rows: scores, columns: parameters)."""
    names = list(spec.pareto)
    params = [p.name for p in spec.parameters]
    fig, axes = figure(len(names), len(params), size=(3.4 * len(params), 2.8 * len(names)))
    groups = _groups(table, front, names)
    for i, score in enumerate(names):
        for j, param in enumerate(params):
            ax = axes[i, j]
            for label, rows in groups.items():
                if rows:
                    ax.scatter([r[param] for r in rows], [r[score] for r in rows], **_STYLE[label])
            if i == len(names) - 1:
                ax.set_xlabel(param)
            if j == 0:
                ax.set_ylabel(_label(spec, score))
            ax.grid(alpha=0.3)
    fig.suptitle(f"{spec.name}: scores against the design parameters (red: Pareto front)")
    return fig
