"""The stage constraints of the discretised problem, assembled from the limits' lowerings.

Stage ``i`` has the variables ``u_i = sddot`` (constant on ``[s_i, s_{i+1}]``) and
``x_i = sdot^2`` at ``s_i``; at the check point ``s_i + theta delta_i`` the path speed is
``x = x_i + 2 theta delta_i u_i``. Each limit lowers itself
(:meth:`planner.limits.Limit.stage_rows`, vocabulary in :mod:`planner.limits.topp_rows`) at the
check points of every stage:

* acceleration-type rows ``A u + B x <= C`` (``C = 1`` but for limits with an offset, the
  motor forces' static part) at both ends (``theta = 0, 1``) and at ``interior_checks``
  equally spaced interior points;
* speed-type coefficients ``c`` (``c x <= 1``): of all of them only the tightest per check
  point is kept, as the cap ``x_i <= 1 / c`` at ``theta = 0`` and the rows
  ``c (x_i + 2 theta delta_i u_i) <= 1`` at the interior points (the end ``theta = 1`` is the
  next stage's start).

With ``splits`` (``(N,)`` integers ``k_i >= 1``) interval ``i`` is checked as if it were
``k_i`` equal sub-intervals with ``interior_checks`` interior checks each, at
``theta = j / ((interior_checks + 1) k_i)``; its ``u`` stays one variable. Stages with fewer
check points repeat their ``theta = 1`` rows, so that every stage has the same width.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import UnsupportedLimitError
from ..limits import Dynamics, LimitSet, MotorLimits, PlatformBounds, SingularityMargin
from ..limits.base import model_name
from ..limits.topp_rows import ChordTerm, StageContext
from ..trajectory.path import SplinePath

__all__ = ["X_CAP", "StageConstraints", "stage_constraints", "topp_limits"]

#: Upper bound on ``sdot^2`` (1/s^2) where no speed-type limit binds (a motionless stretch).
X_CAP = 1e12


@dataclass(frozen=True)
class StageConstraints:
    """The stage constraints ``A u + B x <= C`` (``(N, m)`` each), the caps ``x <= x_cap``
    (``(N,)``), the limits' :class:`~planner.limits.topp_rows.ChordTerm` records, and the
    names of the limits that gave rows but no chord term (``sampled``: held at the check
    points, not certified between them; :func:`planner.topp.solve.solve_timing_adaptive`
    samples them between the check points)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    x_cap: np.ndarray
    terms: tuple[ChordTerm, ...]
    sampled: tuple[str, ...] = ()


def topp_limits(
    model: Any,
    limits: LimitSet | MotorLimits,
    margin: SingularityMargin | None = None,
    bounds: PlatformBounds | None = None,
    dynamics: Dynamics | None = None,
) -> LimitSet:
    """The :class:`LimitSet` of a fixed-path timing, every limit checked for support.

    A :class:`LimitSet` is taken as built (it must be of ``model``); :class:`MotorLimits` are
    built with ``margin``, ``bounds`` and ``dynamics`` (for the force limits) into one and
    checked.

    Raises
    ------
    InvalidLimitsError
        Objects of the wrong type, or motor limits for another number of axes.
    UnsupportedLimitError
        A limit of rate order above two (jerk: TOPP-RA is second order), or one that the model
        cannot hold (foot limits without planar feet, the cone without spherical-joint cones,
        a force limit without ``dynamics``).
    """
    if isinstance(limits, LimitSet):
        return limits
    out = LimitSet.build(model, limits, margin, bounds, dynamics=dynamics)
    for item in out:
        if item.rate_order is not None and item.rate_order > 2:
            raise UnsupportedLimitError(
                item.name,
                model_name(model),
                "topp",
                f"TOPP-RA is second order: a fixed-path timing holds velocities and "
                f"accelerations, not a limit of rate order {item.rate_order}; drop the "
                f"{item.name} limit, or plan a free path with plan_trajectory, which enforces it",
            )
    out.ensure_supported("topp")
    return out


def _per_stage(rows: list[np.ndarray], N: int) -> np.ndarray:
    """``(T, N, m)`` row blocks as one ``(N, sum T m)`` matrix, stage by stage."""
    blocks = [np.moveaxis(r, 0, 1).reshape(N, -1) for r in rows]
    return np.concatenate(blocks, axis=1) if blocks else np.zeros((N, 0))


def stage_context(
    path: SplinePath,
    limits: LimitSet,
    grid: np.ndarray,
    interior_checks: int = 1,
    foot_polygon_sides: int = 16,
    splits: np.ndarray | None = None,
) -> StageContext:
    """The motor derivatives (and, on demand, the path twists) at every check point."""
    N = len(grid) - 1
    d = np.diff(grid)
    k = np.ones(N, dtype=np.int64) if splits is None else np.asarray(splits, dtype=np.int64)
    per = (interior_checks + 1) * k  # check sub-intervals of each grid interval
    theta = np.minimum(np.arange(per.max() + 1)[:, None] / per[None, :], 1.0)  # (T, N)
    T = len(theta)
    s = grid[:-1][None, :] + theta * d[None, :]
    _, dq, ddq = path.motor_derivatives(s.ravel())
    n = dq.shape[-1]
    return StageContext(
        model=limits.model,
        path=path,
        s=s,
        lever=2 * theta * d[None, :],
        dq=dq.reshape(T, N, n),
        ddq=ddq.reshape(T, N, n),
        polygon_sides=foot_polygon_sides,
    )


def stage_constraints(
    path: SplinePath,
    limits: LimitSet | MotorLimits,
    grid: np.ndarray,
    interior_checks: int = 1,
    foot_polygon_sides: int = 16,
    splits: np.ndarray | None = None,
) -> StageConstraints:
    """Assemble every limit's stage rows on ``grid`` (see the module docstring).

    Rows are scaled so that ``C = 1``, except those of limits with an offset (a force limit:
    ``C = 1 -+ c / F``). ``limits`` must have been checked for the ``"topp"``
    formulation (:meth:`LimitSet.ensure_supported`).
    """
    limits = topp_limits(path.model, limits)
    ctx = stage_context(path, limits, grid, interior_checks, foot_polygon_sides, splits)
    T, N = ctx.s.shape
    rows_A: list[np.ndarray] = []
    rows_B: list[np.ndarray] = []
    rows_C: list[np.ndarray] = []
    speeds: list[np.ndarray] = []
    terms: list[ChordTerm] = []
    sampled: list[str] = []
    for item in limits:
        part = item.stage_rows(ctx)
        if part.A is not None and part.B is not None:
            if not part.terms:
                sampled.append(item.name)
            rows_A.append(part.A)
            rows_B.append(part.B)
            rows_C.append(np.ones_like(part.A) if part.C is None else part.C)
        if part.c is not None:
            speeds.append(part.c.max(axis=-1))
        terms += part.terms
    c = np.max(speeds, axis=0) if speeds else np.zeros((T, N))
    safe = np.where(c[0] > 0, c[0], 1.0)
    x_cap = np.minimum(np.where(c[0] > 0, 1.0 / safe, X_CAP), X_CAP)
    if T > 2:
        cv = c[1:-1]
        rows_A.append((cv * ctx.lever[1:-1])[..., None])
        rows_B.append(cv[..., None])
        rows_C.append(np.ones_like(cv)[..., None])
    A = _per_stage(rows_A, N)
    B = _per_stage(rows_B, N)
    C = _per_stage(rows_C, N)
    return StageConstraints(
        np.ascontiguousarray(A),
        np.ascontiguousarray(B),
        np.ascontiguousarray(C),
        np.ascontiguousarray(x_cap),
        tuple(terms),
        tuple(sampled),
    )
