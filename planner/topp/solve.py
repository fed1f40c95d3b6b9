"""TOPP-RA on prepared data: one solve, and the adaptive loop that certifies the limits.

The stage constraints (:mod:`planner.topp.rows`) are solved by :mod:`planner.topp._core`
(exact Fourier-Motzkin projection in the backward pass, a greedy forward pass), ending and
starting at rest. :func:`solve_timing_adaptive` evaluates the :func:`discretisation_bound` after
each solve and, while it allows some limit to be exceeded by more than ``tolerance``, checks
every grid interval longer than the spacing the bound asks for as equal parts and solves again.
The parts add check points, not variables (``sddot`` stays one constant per given interval;
the timing gets knots at the part boundaries), so each solve is the given grid's problem with
more constraints.
"""

from __future__ import annotations

import numpy as np

from ..errors import InfeasibleProblemError
from ..limits import LimitSet, MotorLimits
from ..trajectory.path import PathTiming, SplinePath
from ._core import backward_pass, forward_pass
from .certificate import DiscretisationBound, discretisation_bound
from .rows import StageConstraints, stage_constraints, topp_limits

__all__ = [
    "DEFAULT_TOLERANCE",
    "MAX_GRIDPOINTS",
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


def _solve(
    path: SplinePath,
    limits: LimitSet,
    grid: np.ndarray,
    interior_checks: int,
    foot_polygon_sides: int,
    splits: np.ndarray | None,
) -> tuple[PathTiming, StageConstraints]:
    rows = stage_constraints(path, limits, grid, interior_checks, foot_polygon_sides, splits)
    deltas = np.diff(grid)
    K, bad = backward_pass(rows.A, rows.B, rows.C, deltas, rows.x_cap, 0.0)
    if bad >= 0:
        raise InfeasibleProblemError(
            "empty controllable set",
            [f"stage {bad} (s = {grid[bad]:.4f})"],
            f"no timing holds the limits from s = {grid[bad]:.4f} to the end at rest",
        )
    x, _ = forward_pass(rows.A, rows.B, rows.C, deltas, K, 0.0)
    if splits is not None and np.any(np.asarray(splits) > 1):
        fine = _subdivide(grid, np.asarray(splits, dtype=np.int64))
        return PathTiming.from_sdot_squared(fine, np.interp(fine, grid, x)), rows
    return PathTiming.from_sdot_squared(grid, x), rows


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
    again. The split intervals keep one constant ``sddot`` each, so every solve is TOPP-RA's
    problem on ``grid`` with more constraints and its timing a feasible point of that problem.
    (Its duration is not bounded below by TOPP-RA's greedy solution of that problem exactly:
    the greedy pass is not optimal for the interpolation scheme, and more checks can steer it
    to a timing a little faster, by 2e-4 on some test paths.) The returned timing has a knot at
    every split point, and its bound is that of ``interior_checks`` checks per knot interval.
    With ``tolerance=None`` solves once.

    When the tolerance would need more than :data:`MAX_GRIDPOINTS` check intervals (or more
    than the refinement rounds allow), the last timing is returned with the bound it reached:
    the caller sees the shortfall as ``bound.excess > tolerance`` (a valid timing of the given
    grid's problem, certified only to within ``bound.excess``).

    Returns
    -------
    timing, bound
        The timing and its :class:`DiscretisationBound` (``interior_checks`` checks per knot
        interval).

    Raises
    ------
    InfeasibleProblemError
        As :func:`solve_timing`.
    """
    limits = topp_limits(path.model, limits)
    d = np.diff(grid)
    splits = np.ones(len(d), dtype=np.int64)
    for _ in range(_MAX_ROUNDS):
        timing, rows = _solve(path, limits, grid, interior_checks, foot_polygon_sides, splits)
        bound = discretisation_bound(
            path, limits, timing, interior_checks, foot_polygon_sides, rows.terms
        )
        if tolerance is None or bound.excess <= tolerance:
            return timing, bound
        step = _SPACING_SAFETY * (interior_checks + 1) * bound.spacing_for(tolerance)
        part = d / splits
        longest = part >= part.max() * (1 - 1e-12)
        need = np.minimum(np.ceil(d / max(step, np.finfo(float).tiny) - 1e-9), MAX_GRIDPOINTS + 1)
        more = np.maximum(splits, need.astype(np.int64))
        more = np.where(longest, np.maximum(more, splits + 1), more)
        if more.sum() + 1 > MAX_GRIDPOINTS:
            break
        splits = more
    return timing, bound
