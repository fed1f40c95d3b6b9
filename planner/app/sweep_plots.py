"""Plots of a design sweep: the Pareto front and the scores against the design parameters.

Only the ``screwplan sweep`` command imports this module; matplotlib is imported inside the
functions (Agg canvas, object API, as :mod:`planner.app.plots`), never by the sweep library.

Every design is drawn in every panel where it has a value. A value that is not a finite number
(``inf``: a task the design cannot perform; missing: the design failed) is drawn apart, in a
shaded band beyond the top or right edge of the panel labelled "inf / failed", so a design
with one infinite score still shows in the panels of its other scores.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import combinations
from typing import Any, Required, TypedDict

from .plots import figure
from .sweep_spec import SweepSpec, SweepSummary

__all__ = ["parameters_figure", "pareto_figure"]

#: Where a non-finite value is drawn: this fraction of the finite span beyond its largest value.
_BAND = 0.14


class _Style(TypedDict, total=False):
    """Keyword arguments of ``Axes.scatter`` for one group of designs."""

    color: Required[str]
    s: float
    marker: str
    lw: float
    alpha: float
    edgecolor: str
    zorder: int


_STYLE: dict[str, _Style] = {
    "failed": dict(color="k", s=14, marker="v", lw=0.0, zorder=2),
    "infeasible": dict(color="0.6", s=12, marker="x", lw=0.8, zorder=1),
    "feasible": dict(color="tab:blue", s=14, alpha=0.75, zorder=2),
    "Pareto front": dict(color="tab:red", s=30, edgecolor="k", lw=0.5, zorder=3),
}


def _label(spec: SweepSpec | SweepSummary, name: str) -> str:
    if name in spec.score_names:
        return f"{name} ({spec.senses([name])[0]})"
    return name


def _group(row: dict[str, Any], on: set[int]) -> str:
    if row["status"] != "ok":
        return "failed"
    if not row["feasible"]:
        return "infeasible"
    return "Pareto front" if row["design_id"] in on else "feasible"


def _finite(v: Any) -> bool:
    return v is not None and math.isfinite(v)


class _Axis:
    """Positions on one panel axis: finite values as they are, the others in the band."""

    def __init__(self, values: Sequence[Any]) -> None:
        finite = [float(v) for v in values if _finite(v)]
        lo, hi = (min(finite), max(finite)) if finite else (0.0, 1.0)
        span = hi - lo if hi > lo else max(abs(hi), 1.0) * 0.1
        self.lo, self.hi = lo, hi
        self.band = hi + _BAND * span
        self.edge = hi + 0.5 * _BAND * span
        self.top = hi + 1.5 * _BAND * span
        self.bottom = lo - 0.05 * span
        self.any_apart = any(not _finite(v) for v in values)

    def position(self, v: Any) -> float:
        return float(v) if _finite(v) else self.band


def _scatter(ax: Any, table: Sequence[dict[str, Any]], on: set[int], a: str, b: str) -> None:
    """Draw every row at ``(row[a], row[b])``, non-finite coordinates in the bands."""
    xa, ya = _Axis([r[a] for r in table]), _Axis([r[b] for r in table])
    by_group: dict[str, list[tuple[float, float]]] = {}
    for r in table:
        by_group.setdefault(_group(r, on), []).append((xa.position(r[a]), ya.position(r[b])))
    for label in _STYLE:
        pts = by_group.get(label)
        if pts:
            ax.scatter([p[0] for p in pts], [p[1] for p in pts], **_STYLE[label])
    for axis, which in ((xa, "x"), (ya, "y")):
        if not axis.any_apart:
            continue
        if which == "x":
            ax.axvspan(axis.edge, axis.top, color="0.92", zorder=0)
            ax.set_xlim(right=axis.top)
            ax.text(
                axis.band,
                1.0,
                "inf /\nfailed",
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="bottom",
                fontsize=7,
            )
        else:
            ax.axhspan(axis.edge, axis.top, color="0.92", zorder=0)
            ax.set_ylim(top=axis.top)
            ax.text(
                1.0,
                axis.band,
                " inf / failed",
                transform=ax.get_yaxis_transform(),
                ha="left",
                va="center",
                fontsize=7,
            )


def _legend(fig: Any, table: Sequence[dict[str, Any]], on: set[int]) -> None:
    from matplotlib.lines import Line2D

    present = {_group(r, on) for r in table}
    handles = []
    for label, style in _STYLE.items():
        if label in present:
            marker = style.get("marker", "o")
            handles.append(
                Line2D(
                    [],
                    [],
                    ls="",
                    marker=marker,
                    color=style["color"],
                    label=label,
                    markeredgecolor=style.get("edgecolor", style["color"]),
                )
            )
    if handles:
        fig.legend(
            handles=handles,
            loc="outside lower center",
            ncol=len(handles),
            fontsize=8,
            frameon=False,
        )


def _counts(table: Sequence[dict[str, Any]], on: set[int]) -> str:
    n_failed = sum(1 for r in table if r["status"] != "ok")
    scored = len(table) - n_failed
    return f"{len(on)} on the Pareto front, {scored} scored, {n_failed} failed"


def pareto_figure(
    spec: SweepSpec | SweepSummary, table: Sequence[dict[str, Any]], front: Sequence[int]
) -> Any:
    """Every pair of the Pareto scores: every design by its group (failed, infeasible,
    feasible, on the front); infinite or missing scores in the bands (module docstring)."""
    names = list(spec.pareto)
    pairs = list(combinations(names, 2)) or [("design_id", names[0])]
    ncols = min(3, len(pairs))
    nrows = math.ceil(len(pairs) / ncols)
    fig, axes = figure(nrows, ncols, size=(4.4 * ncols, 3.8 * nrows + 0.6))
    on = set(front)
    for k, (a, b) in enumerate(pairs):
        ax = axes[k // ncols, k % ncols]
        _scatter(ax, table, on, a, b)
        ax.set_xlabel(_label(spec, a))
        ax.set_ylabel(_label(spec, b))
        ax.grid(alpha=0.3)
    for k in range(len(pairs), nrows * ncols):
        axes[k // ncols, k % ncols].set_visible(False)
    _legend(fig, table, on)
    fig.suptitle(f"{spec.name}: {_counts(table, on)} of {len(table)} designs")
    return fig


def parameters_figure(
    spec: SweepSpec | SweepSummary, table: Sequence[dict[str, Any]], front: Sequence[int]
) -> Any:
    """Each Pareto score against each swept parameter (rows: scores, columns: parameters)."""
    names = list(spec.pareto)
    params = list(spec.swept_names)
    fig, axes = figure(len(names), len(params), size=(3.5 * len(params), 2.9 * len(names) + 0.6))
    on = set(front)
    for i, score in enumerate(names):
        for j, param in enumerate(params):
            ax = axes[i, j]
            _scatter(ax, table, on, param, score)
            if i == len(names) - 1:
                ax.set_xlabel(param)
            if j == 0:
                ax.set_ylabel(_label(spec, score))
            ax.grid(alpha=0.3)
    _legend(fig, table, on)
    fig.suptitle(f"{spec.name}: scores against the design parameters ({_counts(table, on)})")
    return fig
