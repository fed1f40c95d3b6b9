"""Plots of trajectories, margins, tracking and workspace maps, on plain arrays.

Only the command line and the reports import this module (matplotlib is never imported by
:mod:`screwkin` or the core planner modules). Figures are built on matplotlib's object API with
the Agg canvas, so nothing touches pyplot's global state or needs a display; every function
returns a :class:`matplotlib.figure.Figure` and :func:`save` writes it as PNG.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "bench_summary",
    "figure",
    "margin_maps",
    "margins",
    "motor_profiles",
    "platform_path",
    "save",
    "tracking",
    "workspace_map",
]


def figure(nrows: int = 1, ncols: int = 1, *, size: tuple[float, float] = (8.0, 6.0), **kw: Any):
    """A new Agg-backed figure and its ``(nrows, ncols)`` array of axes (``size`` in inches;
    ``kw`` goes to :meth:`matplotlib.figure.Figure.subplots`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def save(fig: Any, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` as a PNG file and return its path."""
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    return path


def _limit_lines(ax: Any, lo: Any, hi: Any) -> None:
    for bound in (lo, hi):
        if bound is None:
            continue
        b = np.atleast_1d(np.asarray(bound, dtype=float))
        for v in np.unique(b[np.isfinite(b)]):
            ax.axhline(v, color="k", lw=0.8, ls="--", alpha=0.6)


def motor_profiles(
    times: np.ndarray,
    q: np.ndarray,
    qdot: np.ndarray,
    qddot: np.ndarray,
    *,
    velocity_limit: Any = None,
    acceleration_limit: Any = None,
    lower: Any = None,
    upper: Any = None,
    labels: Sequence[str] | None = None,
    unit: str = "m",
    title: str = "",
    forces: Any = None,
    force_limit: Any = None,
) -> Any:
    """Motor positions, velocities and accelerations (and forces) against time, limits dashed.

    Parameters
    ----------
    times
        ``(N,)`` s.
    q, qdot, qddot
        ``(N, n)`` motor coordinates and their rates (``unit``, ``unit/s``, ``unit/s^2``).
    velocity_limit, acceleration_limit
        Scalar or ``(n,)`` limits, drawn at ``+-limit``.
    lower, upper
        Travel limits (drawn where finite).
    labels
        One name per motor axis, the model's ``motor_names`` (default ``q1, q2, ...``).
    forces, force_limit
        Optional ``(N, n)`` motor forces, N (the inverse dynamics of the motion, e.g.
        :meth:`planner.limits.Dynamics.on_sample`), drawn in a fourth panel with ``+-force_limit``.
    """
    times, q, qdot, qddot = (np.asarray(a, dtype=float) for a in (times, q, qdot, qddot))
    n = q.shape[1]
    labels = list(labels) if labels is not None else [f"q{j + 1}" for j in range(n)]
    rows = [
        (q, f"position ({unit})", lower, upper),
        (qdot, f"velocity ({unit}/s)", _neg(velocity_limit), velocity_limit),
        (qddot, f"acceleration ({unit}/s²)", _neg(acceleration_limit), acceleration_limit),
    ]
    if forces is not None:
        rows.append((np.asarray(forces, dtype=float), "force (N)", _neg(force_limit), force_limit))
    fig, axes = figure(len(rows), 1, size=(8.0, 2.5 * len(rows)), sharex=True)
    for ax, (data, ylabel, lo, hi) in zip(axes[:, 0], rows, strict=True):
        for j in range(n):
            ax.plot(times, data[:, j], lw=1.2, label=labels[j])
        _limit_lines(ax, lo, hi)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(ncol=min(n, 6), fontsize="small", loc="best")
    axes[-1, 0].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    return fig


def _neg(x: Any) -> Any:
    return None if x is None else -np.asarray(x, dtype=float)


def margins(
    times: np.ndarray,
    inverse_margins: np.ndarray,
    forward_margin: np.ndarray,
    *,
    inverse_bound: float | None = None,
    forward_bound: float | None = None,
    title: str = "",
) -> Any:
    """Per-limb inverse margins and the forward margin against time, bounds dashed.

    ``inverse_margins`` is ``(N, n_limbs)``, ``forward_margin`` ``(N,)`` (dimensionless).
    """
    times = np.asarray(times, dtype=float)
    inv = np.asarray(inverse_margins, dtype=float).reshape(len(times), -1)
    fwd = np.asarray(forward_margin, dtype=float).reshape(len(times))
    fig, axes = figure(2, 1, size=(8.0, 5.0), sharex=True)
    ax = axes[0, 0]
    for i in range(inv.shape[1]):
        ax.plot(times, inv[:, i], lw=1.2, label=f"limb {i + 1}")
    if inverse_bound is not None:
        ax.axhline(inverse_bound, color="r", lw=1, ls="--", label="bound")
    ax.set_ylabel("inverse margin")
    ax.legend(fontsize="small", ncol=4)
    ax.grid(alpha=0.3)
    ax = axes[1, 0]
    ax.plot(times, fwd, lw=1.4, color="C3")
    if forward_bound is not None:
        ax.axhline(forward_bound, color="r", lw=1, ls="--")
    ax.set_ylabel("forward margin")
    ax.set_xlabel("time (s)")
    ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return fig


def platform_path(
    positions: np.ndarray,
    *,
    reference: np.ndarray | None = None,
    waypoints: np.ndarray | None = None,
    title: str = "",
) -> Any:
    """The platform centroid's path in 3D (m), optionally with a reference path and waypoints."""
    p = np.asarray(positions, dtype=float)
    fig, axes = figure(1, 1, size=(6.5, 5.5), subplot_kw={"projection": "3d"})
    ax = axes[0, 0]
    if reference is not None:
        r = np.asarray(reference, dtype=float)
        ax.plot(r[:, 0], r[:, 1], r[:, 2], "k--", lw=1, label="reference")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], lw=1.8, label="platform")
    ax.scatter(*p[0], color="g", s=30, label="start")
    ax.scatter(*p[-1], color="r", s=30, label="end")
    if waypoints is not None and len(waypoints):
        w = np.asarray(waypoints, dtype=float)
        ax.scatter(w[:, 0], w[:, 1], w[:, 2], color="k", marker="x", s=40, label="waypoints")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)
    return fig


def tracking(
    times: np.ndarray,
    position_error: np.ndarray,
    orientation_error: np.ndarray,
    tick_times: np.ndarray | None = None,
    *,
    title: str = "",
) -> Any:
    """Closed-loop tracking errors against time and, if given, the tick-time histogram.

    ``position_error`` (m) and ``orientation_error`` (rad) are ``(N,)`` norms; ``tick_times``
    in seconds.
    """
    times = np.asarray(times, dtype=float)
    ncols = 2 if tick_times is not None else 1
    fig, axes = figure(2, ncols, size=(9.0 if ncols == 2 else 7.0, 5.0))
    ax = axes[0, 0]
    ax.plot(times, 1e3 * np.asarray(position_error, dtype=float), lw=1.2)
    ax.set_ylabel("position error (mm)")
    ax.grid(alpha=0.3)
    ax = axes[1, 0]
    ax.plot(times, np.degrees(np.asarray(orientation_error, dtype=float)), lw=1.2, color="C1")
    ax.set_ylabel("orientation error (deg)")
    ax.set_xlabel("time (s)")
    ax.grid(alpha=0.3)
    if tick_times is not None:
        ticks = 1e6 * np.asarray(tick_times, dtype=float)
        gs = axes[0, 1].get_gridspec()
        axes[0, 1].remove()
        axes[1, 1].remove()
        ax = fig.add_subplot(gs[:, 1])
        if ticks.size:
            hi = np.percentile(ticks, 99.5)
            ax.hist(np.clip(ticks, 0, hi), bins=50, color="C2")
            ax.axvline(np.median(ticks), color="k", ls="--", lw=1, label="median")
            ax.legend(fontsize="small")
        ax.set_xlabel("tick time (µs)")
        ax.set_ylabel("ticks")
    if title:
        fig.suptitle(title)
    return fig


def workspace_map(
    x: np.ndarray,
    y: np.ndarray,
    values: np.ndarray,
    *,
    reachable: np.ndarray | None = None,
    bound: float | None = None,
    label: str = "margin",
    title: str = "",
    path_xy: np.ndarray | None = None,
    xlabel: str = "x (m)",
    ylabel: str = "y (m)",
    equal_aspect: bool = True,
) -> Any:
    """A scalar map on an x-y grid (e.g. a margin), unreachable cells blanked.

    Parameters
    ----------
    x, y
        Grid coordinates ``(nx,)``, ``(ny,)`` (m).
    values
        ``(ny, nx)`` values (non-finite or unreachable cells are left blank).
    reachable
        Optional ``(ny, nx)`` boolean mask.
    bound
        Draw the contour ``values == bound`` (e.g. the margin bound).
    path_xy
        Optional ``(N, 2)`` path drawn over the map.
    xlabel, ylabel, equal_aspect
        Axis labels (the grid need not be x-y) and whether to draw both axes to one scale.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    v = np.array(values, dtype=float)
    if reachable is not None:
        v = np.where(np.asarray(reachable, dtype=bool), v, np.nan)
    fig, axes = figure(1, 1, size=(6.5, 5.2))
    ax = axes[0, 0]
    mesh = ax.pcolormesh(x, y, np.ma.masked_invalid(v), shading="auto", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=label)
    finite = np.isfinite(v)
    if bound is not None and finite.any() and np.nanmin(v) < bound < np.nanmax(v):
        ax.contour(x, y, np.ma.masked_invalid(v), levels=[bound], colors="r", linewidths=1.2)
    if path_xy is not None:
        pxy = np.asarray(path_xy, dtype=float)
        ax.plot(pxy[:, 0], pxy[:, 1], "w-", lw=1.5)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if equal_aspect:
        ax.set_aspect("equal")
    if title:
        ax.set_title(title)
    return fig


def margin_maps(
    u: np.ndarray,
    v: np.ndarray,
    inverse_margin: np.ndarray | None,
    forward_margin: np.ndarray,
    *,
    reachable: np.ndarray,
    inverse_bound: float | None = None,
    forward_bound: float | None = None,
    task: np.ndarray | None = None,
    xlabel: str = "",
    ylabel: str = "",
    title: str = "",
    equal_aspect: bool = False,
) -> Any:
    """The inverse and the forward margin side by side on one grid, unreachable cells blank.

    Parameters
    ----------
    u, v
        Grid coordinates ``(nu,)``, ``(nv,)`` in the units of the labels.
    inverse_margin, forward_margin, reachable
        ``(nv, nu)`` (dimensionless; bool). ``inverse_margin=None`` draws the forward margin
        alone (e.g. when the inverse margin is the same everywhere, as for prismatic legs).
    inverse_bound, forward_bound
        Bounds drawn as red contours where the map crosses them.
    task
        ``(k, 2)`` task poses in ``(u, v)``, drawn as a white line from a circle (start) to a
        cross (goal).
    """
    u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
    mask = np.asarray(reachable, dtype=bool)
    panels = [(forward_margin, forward_bound, "forward margin")]
    if inverse_margin is not None:
        panels.insert(0, (inverse_margin, inverse_bound, "inverse margin (smallest over limbs)"))
    fig, axes = figure(1, len(panels), size=(5.75 * len(panels) + 0.5, 4.8))
    for ax, (values, bound, label) in zip(axes[0], panels, strict=True):
        vals = np.where(mask, np.asarray(values, dtype=float), np.nan)
        mesh = ax.pcolormesh(u, v, np.ma.masked_invalid(vals), shading="auto", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=label)
        if bound is not None and mask.any() and np.nanmin(vals) < bound < np.nanmax(vals):
            ax.contour(u, v, np.ma.masked_invalid(vals), levels=[bound], colors="r", linewidths=1.2)
        if task is not None and len(task):
            t = np.asarray(task, dtype=float)
            ax.plot(t[:, 0], t[:, 1], "w-", lw=1.5)
            ax.plot(*t[0], "wo", ms=6, mfc="none", mew=1.5)
            ax.plot(*t[-1], "wx", ms=7, mew=1.8)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(f"{label}; red: bound {bound:g}" if bound is not None else label)
        if equal_aspect:
            ax.set_aspect("equal")
    if title:
        fig.suptitle(title)
    return fig


def bench_summary(
    names: Sequence[str],
    speed_ratio: Sequence[float | None],
    acceleration_ratio: Sequence[float | None],
    durations: Sequence[float | None],
    *,
    title: str = "screwplan bench",
) -> Any:
    """Bar charts of the peak speed and acceleration as fractions of their limits, and durations."""
    names = list(names)

    def clean(xs: Sequence[float | None]) -> np.ndarray:
        return np.array([np.nan if v is None else v for v in xs], dtype=float)

    idx = np.arange(len(names))
    fig, axes = figure(1, 2, size=(10.0, max(3.0, 0.5 * len(names) + 1.5)))
    ax = axes[0, 0]
    ax.barh(idx - 0.2, clean(speed_ratio), height=0.4, label="speed")
    ax.barh(idx + 0.2, clean(acceleration_ratio), height=0.4, label="acceleration")
    ax.axvline(1.0, color="k", ls="--", lw=1)
    ax.set_yticks(idx, names)
    ax.set_xlabel("peak / limit")
    ax.legend(fontsize="small")
    ax = axes[0, 1]
    ax.barh(idx, clean(durations), color="C2")
    ax.set_yticks(idx, names)
    ax.set_xlabel("duration (s)")
    fig.suptitle(title)
    return fig
