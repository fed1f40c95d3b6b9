"""Time-optimal timing along a fixed path (TOPP by reachability analysis, TOPP-RA).

Given platform poses at uniform ``s in [0, 1]``, the path in motor space is the spline ``q(s)``
of :class:`~planner.path.SplinePath`. Along it, with ``x = sdot^2`` and ``u = sddot``,

.. math:: \\dot q = q'(s)\\,\\dot s, \\qquad \\ddot q = q'(s)\\,u + q''(s)\\,x ,

so the per-axis limits are linear in ``(u, x)``:

* velocity ``|q_j'| sdot <= v_j``  <=>  ``x <= (v_j / |q_j'|)^2``;
* acceleration ``|q_j' u + q_j'' x| <= a_j``;
* coupled planar-motor foot speed ``|(q_{2f}', q_{2f+1}')| sdot <= v_f`` is again a bound on
  ``x`` (exact); foot acceleration ``|q_f' u + q_f'' x| <= a_f`` (a disk in the 2-D image) is
  replaced by the regular polygon with ``foot_polygon_sides`` sides inscribed in the disk,
  ``|n_k . (q_f' u + q_f'' x)| <= a_f cos(pi / P)``: conservative, at most
  ``1 - cos(pi / P)`` (2 % for 16 sides) of the limit is given away.

Discretisation (as TOPP-RA's "interpolation" scheme): on interval ``i`` the acceleration ``u_i`` is
constant, so ``x(s_i + theta delta_i) = x_i + 2 theta delta_i u_i`` is linear in ``(u_i, x_i)``
for every ``theta in [0, 1]``. Each stage enforces the acceleration limits at both ends
(``theta = 0, 1``) and every limit at ``interior_checks`` equally spaced interior points. The
stage LPs are solved by :mod:`planner._topp_core` (exact Fourier-Motzkin projection in the
backward pass, a greedy forward pass), ending and starting at rest. With
``interior_checks=0`` this is exactly toppra's problem (same optimum, to its 1e-4 safety shave).

Between check points a limit can be exceeded by the chord error of the constraint function
``g(s)``: ``h^2/8 max|g''|`` (``h`` the check spacing) plus ``h/4`` times any kink of ``g'``,
which the cubic spline puts at its knots (its third derivative jumps there). The default grid
therefore contains the path knots, and one interior check per interval keeps the excess at
1 kHz resampling to about 1e-4 of the limit on the shipped examples (the tests bound it by the
formula above); raise ``interior_checks`` or the number of gridpoints to shrink it further.

Travel limits, foot travel regions and the singularity margin depend on the path only; they are
checked before the timing is computed and a broken one raises
:class:`~planner.errors.LimitViolationError` naming where along the path it breaks. Jerk limits
are not handled (TOPP-RA is a second-order method).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from screwkin.errors import InvalidInputError
from screwkin.pose import Pose

from ._topp_core import backward_pass, forward_pass
from .errors import InfeasibleProblemError, InvalidLimitsError, LimitViolationError
from .limits import MotorLimits, SingularityMargin
from .path import PathTiming, SplinePath
from .trajectory import PathTrajectory

__all__ = ["StageRows", "check_path", "stage_rows", "time_optimal_along_path"]

#: Default number of gridpoints (uniform in s) when none are given.
DEFAULT_GRIDPOINTS = 100

#: Upper bound on ``sdot^2`` (1/s^2) where no velocity limit binds (a motionless stretch).
_X_CAP = 1e12


class StageRows:
    """The stage constraints ``A u + B x <= C`` (``(N, m)`` each) and the caps ``x <= x_cap``."""

    def __init__(self, A: np.ndarray, B: np.ndarray, C: np.ndarray, x_cap: np.ndarray) -> None:
        self.A = np.ascontiguousarray(A)
        self.B = np.ascontiguousarray(B)
        self.C = np.ascontiguousarray(C)
        self.x_cap = np.ascontiguousarray(x_cap)


def _grid(gridpoints: Any, knots: np.ndarray) -> np.ndarray:
    if gridpoints is None:
        # The path knots join the grid: the third derivative of the spline jumps there, so a
        # limit can bend sharply; on a gridpoint it is enforced on both sides.
        return np.union1d(np.linspace(0.0, 1.0, DEFAULT_GRIDPOINTS), knots)
    if np.ndim(gridpoints) == 0:
        if int(gridpoints) != gridpoints or gridpoints < 2:
            raise InvalidInputError(
                "gridpoints", f"expected an integer >= 2 or an array of s, got {gridpoints!r}"
            )
        return np.linspace(0.0, 1.0, int(gridpoints))
    g = np.asarray(gridpoints, dtype=float)
    if (
        g.ndim != 1
        or len(g) < 2
        or not np.all(np.isfinite(g))
        or g[0] != 0.0
        or g[-1] != 1.0
        or np.any(np.diff(g) <= 0)
    ):
        raise InvalidInputError(
            "gridpoints", "an array of gridpoints must increase strictly from s = 0 to s = 1"
        )
    return g


def stage_rows(
    path: SplinePath,
    limits: MotorLimits,
    grid: np.ndarray,
    interior_checks: int = 1,
    foot_polygon_sides: int = 16,
) -> StageRows:
    """Build the stage constraints of the discretised problem (see the module docstring).

    Rows are scaled so that ``C = 1``: acceleration rows are divided by the limit, velocity rows
    are ``(q_j'/v_j)^2 (x + 2 theta delta u) <= 1`` with only the tightest axis kept per point.
    """
    N = len(grid) - 1
    d = np.diff(grid)
    theta_acc = np.concatenate([[0.0], np.arange(1, interior_checks + 1) / (interior_checks + 1)])
    theta_acc = np.append(theta_acc, 1.0)
    theta_vel = theta_acc[1:-1]
    # Motor derivatives at every check point, (T, N, n).
    s = grid[:-1][None, :] + theta_acc[:, None] * d[None, :]
    _, dq, ddq = path.motor_derivatives(s.ravel())
    n = dq.shape[-1]
    dq = dq.reshape(len(theta_acc), N, n)
    ddq = ddq.reshape(len(theta_acc), N, n)
    lever = (2 * theta_acc[:, None] * d[None, :])[..., None]  # dx/du at the check point
    rows_A, rows_B = [], []
    # Acceleration: +-(q' + 2 theta d q'') u +- q'' x <= a_max.
    a_lim = limits.acceleration
    Aa = (dq + lever * ddq) / a_lim
    Ba = ddq / a_lim
    rows_A += [Aa, -Aa]
    rows_B += [Ba, -Ba]
    # Velocity (and foot speed): c (x + 2 theta d u) <= 1 with c the tightest coefficient.
    c = (dq / limits.velocity) ** 2
    c = c.max(axis=-1)
    feet = n // 2
    if limits.foot_speed is not None:
        fs = (dq.reshape(len(theta_acc), N, feet, 2) ** 2).sum(-1) / limits.foot_speed**2
        c = np.maximum(c, fs.max(axis=-1))
    x_cap = np.where(c[0] > 0, 1.0 / np.where(c[0] > 0, c[0], 1.0), _X_CAP)
    x_cap = np.minimum(x_cap, _X_CAP)
    if len(theta_vel):
        cv = c[1:-1]
        rows_A.append((cv * lever[1:-1, ..., 0])[..., None])
        rows_B.append(cv[..., None])
    # Foot acceleration: inscribed polygon of the disk.
    if limits.foot_acceleration is not None:
        half = foot_polygon_sides // 2
        ang = np.pi * np.arange(half) / half
        nrm = np.stack([np.cos(ang), np.sin(ang)], -1)  # (half, 2)
        shrink = np.cos(np.pi / foot_polygon_sides)
        fq = (dq + lever * ddq).reshape(len(theta_acc), N, feet, 2)
        fb = ddq.reshape(len(theta_acc), N, feet, 2)
        bound = (limits.foot_acceleration * shrink)[:, None]
        Af = np.einsum("tnfi,ki->tnfk", fq, nrm) / bound
        Bf = np.einsum("tnfi,ki->tnfk", fb, nrm) / bound
        Af = Af.reshape(len(theta_acc), N, -1)
        Bf = Bf.reshape(len(theta_acc), N, -1)
        rows_A += [Af, -Af]
        rows_B += [Bf, -Bf]
    A = np.concatenate([np.moveaxis(r, 0, 1).reshape(N, -1) for r in rows_A], axis=1)
    B = np.concatenate([np.moveaxis(r, 0, 1).reshape(N, -1) for r in rows_B], axis=1)
    return StageRows(A, B, np.ones_like(A), x_cap)


def check_path(
    path: SplinePath,
    limits: MotorLimits,
    margin: SingularityMargin | None,
    s_check: np.ndarray,
) -> None:
    """Raise :class:`LimitViolationError` where the path itself breaks a limit.

    Travel limits and foot regions are checked on ``q(s)`` at ``s_check`` and at the path poses;
    the singularity margin at the path poses and at the interpolated poses at ``s_check``.
    """
    s_all = np.union1d(path.s, s_check)
    q = path.q(s_all)
    above = q - limits.upper
    below = limits.lower - q
    bad = np.flatnonzero(np.any(above > 1e-12, axis=1) | np.any(below > 1e-12, axis=1))
    if len(bad):
        k = bad[0]
        msgs = [
            f"q[{j}] = {q[k, j]:.6g} outside travel [{limits.lower[j]:.6g}, {limits.upper[j]:.6g}]"
            for j in range(q.shape[1])
            if above[k, j] > 1e-12 or below[k, j] > 1e-12
        ]
        raise LimitViolationError(_where(s_all[k], path), [*msgs, _FIX])
    if limits.foot_regions is not None:
        xy = q.reshape(len(s_all), -1, 2)
        for f, region in enumerate(limits.foot_regions):
            inside = region.contains(xy[:, f])
            if not np.all(inside):
                k = int(np.flatnonzero(~inside)[0])
                raise LimitViolationError(
                    _where(s_all[k], path), [f"foot {f} leaves its travel region", _FIX]
                )
    if margin is None:
        return
    # One batch: the path poses, then the interpolated poses at s_check.
    extra = path.pose(s_check)
    s = np.concatenate([path.s, s_check])
    poses = Pose(
        np.concatenate([path.poses.position, extra.position]),
        np.concatenate([path.poses.rotation, extra.rotation]),
    )
    inv = np.asarray(path.model.inverse_margins(poses), dtype=float).reshape(len(s), -1)
    fwd = np.asarray(path.model.forward_margin(poses), dtype=float).reshape(len(s))
    low = (inv.min(axis=1) < margin.inverse) | (fwd < margin.forward)
    if np.any(low):
        bad = np.flatnonzero(low)
        k = int(bad[np.argmin(s[bad])])
        raise LimitViolationError(
            _where(s[k], path), [*margin.violations(inv[k], fwd[k], tol=0.0), _FIX]
        )


_FIX = "the timing cannot fix a fixed path: change the path, the limits or the margin"


def _where(s: float, path: SplinePath) -> str:
    n = len(path.s) - 1
    k = round(s * n)
    if abs(s * n - k) < 1e-9:
        return f"the path at pose {k} of {n + 1} (s = {s:.4f})"
    i = int(np.floor(s * n))
    return f"the path between poses {i} and {i + 1} (s = {s:.4f})"


def time_optimal_along_path(
    model: Any,
    poses: Pose | Sequence[Pose],
    limits: MotorLimits,
    margin: SingularityMargin | None = None,
    gridpoints: Any = None,
    *,
    interior_checks: int = 1,
    foot_polygon_sides: int = 16,
) -> PathTrajectory:
    """Fastest timing of a fixed pose path under motor limits, from rest to rest.

    Parameters
    ----------
    model
        The robot model (inverse kinematics, margins).
    poses
        At least two platform poses at uniform ``s in [0, 1]`` (a batched Pose or a list).
    limits
        Motor limits: per-axis velocity and acceleration are enforced; travel limits and foot
        regions are checked on the path; foot speed and acceleration are enforced (the latter
        conservatively, see the module docstring).
    margin
        Singularity margin checked on the path, or ``None``.
    gridpoints
        Number of uniform gridpoints, or an increasing array of ``s`` from 0 to 1. The default
        is 100 uniform points together with the path's own ``s_k`` (where the third derivative
        of ``q(s)`` jumps).
    interior_checks
        Interior points of each grid interval at which the limits are also enforced (0 gives
        TOPP-RA's plain interpolation scheme).
    foot_polygon_sides
        Sides of the polygon that replaces each foot-acceleration disk (even, >= 4).

    Returns
    -------
    PathTrajectory
        The timed path; its knots are the gridpoints.

    Raises
    ------
    InvalidInputError
        Too few poses, bad gridpoints, or a path that does not move the motors.
    InvalidLimitsError
        Limits for a different number of motor axes.
    LimitViolationError
        A path pose that is unreachable, outside the travel limits or foot regions, or closer
        to a singularity than ``margin``; the message says where along the path.
    InfeasibleProblemError
        No timing holds the limits (an empty controllable set), naming the stage.
    """
    if not isinstance(limits, MotorLimits):
        raise InvalidLimitsError("limits", f"expected a MotorLimits, got {type(limits).__name__}")
    if margin is not None and not isinstance(margin, SingularityMargin):
        raise InvalidLimitsError("margin", "expected a SingularityMargin or None")
    if not (isinstance(interior_checks, int) and interior_checks >= 0):
        raise InvalidInputError("interior_checks", "expected a non-negative integer")
    if not (
        isinstance(foot_polygon_sides, int)
        and foot_polygon_sides >= 4
        and foot_polygon_sides % 2 == 0
    ):
        raise InvalidInputError("foot_polygon_sides", "expected an even integer >= 4")
    path = SplinePath(model, poses)
    if path.n_motors != limits.n_axes:
        raise InvalidLimitsError(
            "limits", f"given for {limits.n_axes} axes but the model has {path.n_motors} motors"
        )
    if np.ptp(path.q_knots, axis=0).max() <= 1e-12 * max(1.0, np.abs(path.q_knots).max()):
        raise InvalidInputError("poses", "the path does not move the motors; nothing to time")
    grid = _grid(gridpoints, path.s)
    mids = 0.5 * (grid[1:] + grid[:-1])
    check_path(path, limits, margin, np.union1d(grid, mids))
    timing = solve_timing(path, limits, grid, interior_checks, foot_polygon_sides)
    return PathTrajectory(model, path, timing)


def solve_timing(
    path: SplinePath,
    limits: MotorLimits,
    grid: np.ndarray,
    interior_checks: int = 1,
    foot_polygon_sides: int = 16,
) -> PathTiming:
    """TOPP-RA on prepared data: the rest-to-rest time-optimal :class:`PathTiming`."""
    rows = stage_rows(path, limits, grid, interior_checks, foot_polygon_sides)
    deltas = np.diff(grid)
    K, bad = backward_pass(rows.A, rows.B, rows.C, deltas, rows.x_cap, 0.0)
    if bad >= 0:
        raise InfeasibleProblemError(
            "empty controllable set",
            [f"stage {bad} (s = {grid[bad]:.4f})"],
            f"no timing holds the motor limits from s = {grid[bad]:.4f} to the end at rest",
        )
    x, _ = forward_pass(rows.A, rows.B, rows.C, deltas, K, 0.0)
    return PathTiming.from_sdot_squared(grid, x)
