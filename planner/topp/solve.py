"""TOPP-RA on prepared data: one solve, and the adaptive loop that certifies the limits.

The stage constraints (:mod:`planner.topp.rows`) are solved by :mod:`planner.topp._core`
(exact Fourier-Motzkin projection in the backward pass, a greedy forward pass), ending and
starting at rest. :func:`solve_timing_adaptive` evaluates the :func:`discretisation_bound` after
each solve and, while it allows some limit to be exceeded by more than ``tolerance``, checks
every grid interval longer than the spacing the bound asks for as equal parts and solves again.
The parts add check points, not variables (``sddot`` stays one constant per given interval;
the timing gets knots at the part boundaries), so each solve is the given grid's problem with
more constraints.

Limits without a chord term (the motor forces, :mod:`planner.limits.force`: their coefficients
go through the inverse of ``J_F`` and are no spline) are not covered by the bound. For them
the loop samples their rows at the midpoint of every check interval with the solved ``(u, x)``
(:func:`sampled_excess`) and, where a midpoint exceeds the limit by more than ``tolerance``,
halves that interval's check spacing and solves again. The sampled excess is reported in
:attr:`DiscretisationBound.sampled`; it is a sample, not a certificate.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import InfeasibleProblemError
from ..limits import LimitSet, MotorLimits
from ..trajectory.path import PathTiming, SplinePath
from ._core import backward_pass, forward_pass
from .certificate import DiscretisationBound, discretisation_bound
from .local_bound import local_bound, segment_bounds, stretch_factor, stretched
from .rows import StageConstraints, stage_constraints, stage_context, topp_limits

__all__ = [
    "DEFAULT_TOLERANCE",
    "MAX_GRIDPOINTS",
    "sampled_excess",
    "solve_timing",
    "solve_timing_adaptive",
]

#: Default ``tolerance``: limits may be exceeded by at most 1 % between check points.
DEFAULT_TOLERANCE = 0.01

#: Largest grid the adaptive refinement builds before it gives up.
MAX_GRIDPOINTS = 20000

#: Refinement rounds before the adaptive solve gives up (one or two suffice in practice).
_MAX_ROUNDS = 8

#: The refined spacing is this fraction of the one the bound asks for (u and x move on re-solve).
_SPACING_SAFETY = 0.9

#: Local refinement: an interval whose worst segment exceeds the tolerance ``r`` times gets
#: ``ceil(1.2 sqrt(r))`` times the parts (the excess is quadratic in the spacing), 2 to 16.
_SPLIT_SAFETY = 1.2
_MAX_SPLIT = 16


def _solve(
    path: SplinePath,
    limits: LimitSet,
    grid: np.ndarray,
    interior_checks: int,
    foot_polygon_sides: int,
    splits: np.ndarray | None,
) -> tuple[PathTiming, StageConstraints, np.ndarray, np.ndarray]:
    """One solve: the timing, its stage constraints, ``x`` at ``grid`` and ``u`` per interval."""
    rows = stage_constraints(path, limits, grid, interior_checks, foot_polygon_sides, splits)
    deltas = np.diff(grid)
    K, bad = backward_pass(rows.A, rows.B, rows.C, deltas, rows.x_cap, 0.0)
    if bad >= 0:
        raise InfeasibleProblemError(
            "empty controllable set",
            [f"stage {bad} (s = {grid[bad]:.4f})"],
            f"no timing holds the limits from s = {grid[bad]:.4f} to the end at rest",
        )
    x, u = forward_pass(rows.A, rows.B, rows.C, deltas, K, 0.0)
    if splits is not None and np.any(np.asarray(splits) > 1):
        fine = _subdivide(grid, np.asarray(splits, dtype=np.int64))
        return PathTiming.from_sdot_squared(fine, np.interp(fine, grid, x)), rows, x, u
    return PathTiming.from_sdot_squared(grid, x), rows, x, u


def solve_timing(
    path: SplinePath,
    limits: LimitSet | MotorLimits,
    grid: np.ndarray,
    interior_checks: int = 1,
    foot_polygon_sides: int = 16,
    splits: np.ndarray | None = None,
) -> PathTiming:
    """The rest-to-rest time-optimal :class:`PathTiming` on ``grid``.

    With ``splits`` (see :mod:`planner.topp.rows`) the timing gets knots at the split points
    too (``sdot^2`` is linear on each interval of ``grid``, so they change nothing but the
    knots).

    Raises
    ------
    InfeasibleProblemError
        When a controllable set is empty, naming the stage.
    """
    limits = topp_limits(path.model, limits)
    return _solve(path, limits, grid, interior_checks, foot_polygon_sides, splits)[0]


def sampled_excess(
    path: SplinePath,
    limits: LimitSet,
    names: tuple[str, ...],
    grid: np.ndarray,
    x: np.ndarray,
    u: np.ndarray,
    interior_checks: int = 1,
    foot_polygon_sides: int = 16,
    splits: np.ndarray | None = None,
) -> tuple[dict[str, float], np.ndarray]:
    """The excess of the limits ``names`` at the midpoints between the check points.

    With ``x`` (``sdot^2`` at ``grid``) and ``u`` (``sddot`` per interval) of a solve, the
    rows ``A u + B x <= C`` of each such limit are evaluated at the check points of a context
    with ``2 interior_checks + 1`` interior points (the check points and the midpoints between
    them); ``A u + B x - C`` is the excess as a fraction of the limit (the rows are divided by
    the bound). Returns per family its largest excess and per interval ``(N,)`` the largest
    excess of any of them.
    """
    ctx = stage_context(path, limits, grid, 2 * interior_checks + 1, foot_polygon_sides, splits)
    per_interval = np.full(len(grid) - 1, -np.inf)
    out: dict[str, float] = {}
    for item in limits:
        if item.name not in names:
            continue
        part = item.stage_rows(ctx)
        C = np.ones_like(part.A) if part.C is None else part.C
        value = part.A * u[None, :, None] + part.B * x[:-1][None, :, None] - C
        worst = value.max(axis=(0, 2))
        per_interval = np.maximum(per_interval, worst)
        out[item.name] = float(worst.max())
    return out, per_interval


def _subdivide(grid: np.ndarray, splits: np.ndarray) -> np.ndarray:
    """The gridpoints with interval ``i`` split into ``splits[i]`` equal parts."""
    d = np.diff(grid)
    first = np.repeat(np.cumsum(splits) - splits, splits)
    frac = (np.arange(splits.sum()) - first) / np.repeat(splits, splits)
    return np.append(np.repeat(grid[:-1], splits) + frac * np.repeat(d, splits), grid[-1])


def solve_timing_adaptive(
    path: SplinePath,
    limits: LimitSet | MotorLimits,
    grid: np.ndarray,
    interior_checks: int = 1,
    foot_polygon_sides: int = 16,
    tolerance: float | None = DEFAULT_TOLERANCE,
) -> tuple[PathTiming, DiscretisationBound]:
    """TOPP-RA with check points added until :func:`discretisation_bound` is within tolerance.

    Solves on ``grid``; while the bound lets some limit be exceeded by more than ``tolerance``,
    splits (for checking) every interval longer than ``0.9 (interior_checks + 1) h*`` into
    equal parts no longer than that (``h*`` the check spacing the bound asks for at this
    timing's ``|u|`` and ``x``; the longest intervals get at least one more part) and solves
    again. Limits without a chord term (forces) are sampled at the midpoints between the check
    points (:func:`sampled_excess`); intervals where they exceed ``tolerance`` get twice the
    parts, and the solve is repeated (module docstring). The split intervals keep one constant
    ``sddot`` each, so every solve is TOPP-RA's problem on ``grid`` with more constraints and
    its timing a feasible point of that problem.
    (Its duration is not bounded below by TOPP-RA's greedy solution of that problem exactly:
    the greedy pass is not optimal for the interpolation scheme, and more checks can steer it
    to a timing a little faster, by 2e-4 on some test paths.) The returned timing has a knot at
    every split point, and its bound is that of ``interior_checks`` checks per knot interval.
    With ``tolerance=None`` solves once.

    When the chord bound would need more than :data:`MAX_GRIDPOINTS` check intervals (or more
    than the refinement rounds allow), the timing is certified by the local bound
    (:mod:`planner.topp.local_bound`) instead: check points are added where it exceeds
    ``tolerance``, and what remains is removed by a uniform stretch of the timing, so the
    returned bound (``method = "local"``, ``stretch >= 1``) is within ``tolerance``.

    Returns
    -------
    timing, bound
        The timing and its :class:`DiscretisationBound` (``interior_checks`` checks per knot
        interval; ``bound.stretch`` the stretch applied, 1 for none).

    Raises
    ------
    InfeasibleProblemError
        As :func:`solve_timing`.
    """
    limits = topp_limits(path.model, limits)
    d = np.diff(grid)
    splits = np.ones(len(d), dtype=np.int64)
    for _ in range(_MAX_ROUNDS):
        timing, rows, x, u = _solve(path, limits, grid, interior_checks, foot_polygon_sides, splits)
        solved_splits = splits
        bound = discretisation_bound(
            path, limits, timing, interior_checks, foot_polygon_sides, rows.terms
        )
        sampled_bad = np.zeros(len(d), dtype=bool)
        if rows.sampled:
            found, per_interval = sampled_excess(
                path, limits, rows.sampled, grid, x, u, interior_checks, foot_polygon_sides, splits
            )
            bound = replace(bound, sampled=found)
            if tolerance is not None:
                sampled_bad = per_interval > tolerance
        if tolerance is None or (bound.excess <= tolerance and not sampled_bad.any()):
            return timing, bound
        more = splits.copy()
        if bound.excess > tolerance:
            step = _SPACING_SAFETY * (interior_checks + 1) * bound.spacing_for(tolerance)
            part = d / splits
            longest = part >= part.max() * (1 - 1e-12)
            need = np.minimum(
                np.ceil(d / max(step, np.finfo(float).tiny) - 1e-9), MAX_GRIDPOINTS + 1
            )
            more = np.maximum(splits, need.astype(np.int64))
            more = np.where(longest, np.maximum(more, splits + 1), more)
        more = np.where(sampled_bad, np.maximum(more, 2 * splits), more)
        if more.sum() + 1 > MAX_GRIDPOINTS:
            break
        splits = more
    assert tolerance is not None  # tolerance=None returns from the first round
    if bound.excess <= tolerance:
        return timing, bound  # only the sampled (force) limits fell short
    solved = _Solved(timing, rows, x, u, solved_splits)
    return _certify_locally(
        path, limits, grid, interior_checks, foot_polygon_sides, tolerance, solved
    )


@dataclass(frozen=True)
class _Solved:
    """One solve: its timing, stage constraints, ``x`` at the grid, ``u`` per interval and the
    check parts of every grid interval."""

    timing: PathTiming
    rows: StageConstraints
    x: np.ndarray
    u: np.ndarray
    splits: np.ndarray


def _certify_locally(
    path: SplinePath,
    limits: LimitSet,
    grid: np.ndarray,
    interior_checks: int,
    foot_polygon_sides: int,
    tolerance: float,
    last: _Solved,
) -> tuple[PathTiming, DiscretisationBound]:
    """The timing certified by :func:`~planner.topp.local_bound.local_bound` where the chord
    bound cannot reach ``tolerance``: check points are added to the grid intervals whose local
    bound exceeds it (:data:`_SPLIT_SAFETY`), for at most :data:`_MAX_ROUNDS` more solves within
    :data:`MAX_GRIDPOINTS`, and what remains is removed by a uniform stretch of the timing
    (:func:`~planner.topp.local_bound.stretch_factor`), so the returned timing holds every
    rate limit within ``tolerance`` everywhere. The sampled (force) limits are sampled again
    on the stretched timing."""
    for round_ in range(_MAX_ROUNDS + 1):
        local, worst, mids = segment_bounds(path, last.timing, last.rows.terms, foot_polygon_sides)
        if local.excess <= tolerance or round_ == _MAX_ROUNDS:
            break
        where = np.clip(np.searchsorted(grid, mids, side="right") - 1, 0, len(grid) - 2)
        # the excess between check points falls with the square of their spacing: split each
        # interval by the factor that would bring its worst segment within the tolerance
        ratio = np.zeros(len(grid) - 1)
        np.maximum.at(ratio, where, np.maximum(worst, 0.0) / tolerance)
        factor = np.clip(np.ceil(_SPLIT_SAFETY * np.sqrt(ratio)), 2, _MAX_SPLIT).astype(np.int64)
        more = np.where(ratio > 1, factor * last.splits, last.splits)
        if more.sum() + 1 > MAX_GRIDPOINTS:
            break
        last = _Solved(*_solve(path, limits, grid, interior_checks, foot_polygon_sides, more), more)
    terms = last.rows.terms
    k = stretch_factor(local, terms, tolerance)
    timing = last.timing
    if k > 1.0:
        timing = stretched(timing, k)
        local = local_bound(path, timing, terms, foot_polygon_sides)
    sampled: dict[str, float] = {}
    if last.rows.sampled:
        sampled, _ = sampled_excess(
            path,
            limits,
            last.rows.sampled,
            grid,
            last.x / k**2,
            last.u / k**2,
            interior_checks,
            foot_polygon_sides,
            last.splits,
        )
    return timing, replace(local, sampled=sampled, stretch=k)
