"""Time-optimal timing along a fixed path (TOPP by reachability analysis, TOPP-RA).

Given platform poses at uniform ``s in [0, 1]``, the path in motor space is the spline ``q(s)``
of :class:`~planner.trajectory.path.SplinePath`. Along it, with ``x = sdot^2`` and ``u = sddot``,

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
stage LPs are solved by :mod:`planner.topp._core` (exact Fourier-Motzkin projection in the
backward pass, a greedy forward pass), ending and starting at rest. With
``interior_checks=0`` this is exactly toppra's problem (the same solution, to its 1e-4 safety
shave). The greedy pass is not exactly optimal for this scheme (a constraint at ``s_{i+1}``
involves ``u_i``): on some paths a timing with more checks, feasible for the same problem, is
about 2e-4 faster.

Between check points a limit ``g(s) <= 1`` can be exceeded by the chord error of ``g``:
``h^2/8 max|g''|`` (``h`` the check spacing) plus ``h/4`` times the kinks of ``g'``, which the
cubic spline puts at its knots (its third derivative jumps there). With ``x`` linear in ``s``
(slope ``2u``) and ``q'''`` piecewise constant:

* acceleration ``g = (q_j' u + q_j'' x)/a_j``: ``g'' = 5 u q_j'''/a_j``, and ``g'`` jumps by
  ``x [q_j''']/a_j`` at a knot;
* velocity ``g = q_j'^2 x/v_j^2``: ``g'' = (2 (q_j''^2 + q_j' q_j''') x + 8 u q_j' q_j'')/v_j^2``,
  so ``|q_j'| sdot <= v_j sqrt(1 + excess of g)``;
* foot speed and acceleration alike with vector norms (each polygon face exceeded by ``e``
  lets the disk be exceeded by ``e / cos(pi / P)``).

:func:`discretisation_bound` evaluates these with the largest ``|u|``, ``x``, check spacing and
spline derivatives over the whole path: a certificate, conservative (it charges the largest kink
to every check interval, even where the knots are gridpoints). By default
:func:`time_optimal_along_path` is adaptive: after a solve it evaluates the bound and, while it
allows some limit to be exceeded by more than ``tolerance`` (1 % by default), checks every grid
interval longer than the spacing the bound asks for as equal parts and solves again. The parts
add check points, not variables (``sddot`` stays one constant per given interval; the timing
gets knots at the part boundaries), so each solve is the given grid's problem with more
constraints. ``tolerance=None`` uses the grid exactly as given. The default grid holds
the path knots, and one interior check per interval keeps the actual excess at 1 kHz to about
1e-4 of the limit on the shipped examples.

Travel limits, foot travel regions and the singularity margin depend on the path only; they are
checked before the timing is computed and a broken one raises
:class:`~planner.errors.LimitViolationError` naming where along the path it breaks. Jerk limits
are not handled (TOPP-RA is a second-order method).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from screwkin.errors import InvalidInputError
from screwkin.pose import Pose

from ..errors import InfeasibleProblemError, InvalidLimitsError, LimitViolationError
from ..limits import MotorLimits, SingularityMargin
from ..sizes import check_gridpoints
from ..trajectory.path import PathTiming, SplinePath
from ..trajectory.result import PathTrajectory
from ._core import backward_pass, forward_pass

__all__ = [
    "DiscretisationBound",
    "StageRows",
    "check_path",
    "discretisation_bound",
    "solve_timing",
    "solve_timing_adaptive",
    "stage_rows",
    "time_optimal_along_path",
]

#: Default number of gridpoints (uniform in s) when none are given.
DEFAULT_GRIDPOINTS = 100

#: Default ``tolerance``: limits may be exceeded by at most 1 % between check points.
DEFAULT_TOLERANCE = 0.01

#: Largest grid the adaptive refinement builds before it gives up.
MAX_GRIDPOINTS = 20000

#: Refinement rounds before the adaptive solve gives up (one or two suffice in practice).
_MAX_ROUNDS = 8

#: The refined spacing is this fraction of the one the bound asks for (u and x move on re-solve).
_SPACING_SAFETY = 0.9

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
    splits: np.ndarray | None = None,
) -> StageRows:
    """Build the stage constraints of the discretised problem (see the module docstring).

    Rows are scaled so that ``C = 1``: acceleration rows are divided by the limit, velocity rows
    are ``(q_j'/v_j)^2 (x + 2 theta delta u) <= 1`` with only the tightest axis kept per point.
    With ``splits`` (``(N,)`` integers ``k_i >= 1``) interval ``i`` is checked as if it were
    ``k_i`` equal sub-intervals with ``interior_checks`` interior checks each, at the
    ``theta = j / ((interior_checks + 1) k_i)``; its ``u`` stays one variable. Stages with fewer
    check points repeat their ``theta = 1`` rows so that every stage has the same width.
    """
    N = len(grid) - 1
    d = np.diff(grid)
    k = np.ones(N, dtype=np.int64) if splits is None else np.asarray(splits, dtype=np.int64)
    per = (interior_checks + 1) * k  # check sub-intervals of each grid interval
    theta_acc = np.minimum(np.arange(per.max() + 1)[:, None] / per[None, :], 1.0)  # (T, N)
    T = len(theta_acc)
    # Motor derivatives at every check point, (T, N, n).
    s = grid[:-1][None, :] + theta_acc * d[None, :]
    _, dq, ddq = path.motor_derivatives(s.ravel())
    n = dq.shape[-1]
    dq = dq.reshape(T, N, n)
    ddq = ddq.reshape(T, N, n)
    lever = (2 * theta_acc * d[None, :])[..., None]  # dx/du at the check point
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
        fs = (dq.reshape(T, N, feet, 2) ** 2).sum(-1) / limits.foot_speed**2
        c = np.maximum(c, fs.max(axis=-1))
    x_cap = np.where(c[0] > 0, 1.0 / np.where(c[0] > 0, c[0], 1.0), _X_CAP)
    x_cap = np.minimum(x_cap, _X_CAP)
    if T > 2:
        cv = c[1:-1]
        rows_A.append((cv * lever[1:-1, ..., 0])[..., None])
        rows_B.append(cv[..., None])
    # Foot acceleration: inscribed polygon of the disk.
    if limits.foot_acceleration is not None:
        half = foot_polygon_sides // 2
        ang = np.pi * np.arange(half) / half
        nrm = np.stack([np.cos(ang), np.sin(ang)], -1)  # (half, 2)
        shrink = np.cos(np.pi / foot_polygon_sides)
        fq = (dq + lever * ddq).reshape(T, N, feet, 2)
        fb = ddq.reshape(T, N, feet, 2)
        bound = (limits.foot_acceleration * shrink)[:, None]
        Af = np.einsum("tnfi,ki->tnfk", fq, nrm) / bound
        Bf = np.einsum("tnfi,ki->tnfk", fb, nrm) / bound
        Af = Af.reshape(T, N, -1)
        Bf = Bf.reshape(T, N, -1)
        rows_A += [Af, -Af]
        rows_B += [Bf, -Bf]
    A = np.concatenate([np.moveaxis(r, 0, 1).reshape(N, -1) for r in rows_A], axis=1)
    B = np.concatenate([np.moveaxis(r, 0, 1).reshape(N, -1) for r in rows_B], axis=1)
    return StageRows(A, B, np.ones_like(A), x_cap)


@dataclass(frozen=True)
class DiscretisationBound:
    """How far a timed path can exceed its limits between the points where they are enforced.

    Each factor ``f >= 1`` bounds a limit everywhere along the path, not only at check points:
    ``|qdot_j| <= velocity[j] v_j``, ``|qddot_j| <= acceleration[j] a_j``, and the same for the
    foot speed and acceleration (``None`` when that limit is not set). See the module docstring
    for the chord-error formulas.

    Attributes
    ----------
    spacing
        Largest distance in ``s`` between two neighbouring check points.
    velocity, acceleration
        ``(n_motors,)`` factors on the per-axis limits.
    foot_speed, foot_acceleration
        ``(n_motors // 2,)`` factors on the foot limits, or ``None``.
    speed_terms
        ``gamma`` of every speed-type limit (axes, then feet): factor ``sqrt(1 + gamma h^2)``.
    accel_terms
        ``(m, 2)`` ``(alpha, beta)`` of every acceleration-type limit: factor
        ``1 + alpha h^2 + beta h`` (``h`` the check spacing, ``alpha`` from ``q'''``, ``beta``
        from its jumps at the knots).
    """

    spacing: float
    velocity: np.ndarray
    acceleration: np.ndarray
    foot_speed: np.ndarray | None
    foot_acceleration: np.ndarray | None
    speed_terms: np.ndarray
    accel_terms: np.ndarray

    @property
    def excess(self) -> float:
        """The largest relative amount by which any limit can be exceeded (``max f - 1``)."""
        factors = [self.velocity, self.acceleration, self.foot_speed, self.foot_acceleration]
        return float(max(np.max(f) for f in factors if f is not None) - 1.0)

    def spacing_for(self, tolerance: float) -> float:
        """The largest check spacing at which every factor is ``<= 1 + tolerance``.

        Keeps ``|u|`` and ``x`` of this timing; ``inf`` when no limit can be exceeded.
        """
        h = np.inf
        gamma = self.speed_terms[self.speed_terms > 0]
        if len(gamma):
            h = min(h, float(np.sqrt(((1 + tolerance) ** 2 - 1) / gamma.max())))
        alpha, beta = self.accel_terms[:, 0], self.accel_terms[:, 1]
        live = (alpha > 0) | (beta > 0)
        if np.any(live):
            a, b = alpha[live], beta[live]
            # Positive root of alpha h^2 + beta h = tolerance, in the form without cancellation.
            h = min(h, float(np.min(2 * tolerance / (b + np.sqrt(b**2 + 4 * a * tolerance)))))
        return h


def _spline_maxima(path: SplinePath) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per spline piece: ``max |q'|``, ``max |q''|`` ``(P, n)``, ``q''' (P, n)`` and the knots.

    ``q''`` is linear on a piece (largest at an end), ``q'`` quadratic (at an end or at its
    vertex); ``q'''`` is constant on a piece (signed); the interior knots are ``(P - 1,)``.
    """
    c = path.q.c  # (4, P, n): c0 t^3 + c1 t^2 + c2 t + c3 on each piece
    bp = path.q.x
    L = np.diff(bp)[:, None]
    dq_ends = path.dq(bp)
    ddq_ends = path.ddq(bp)
    M1 = np.maximum(np.abs(dq_ends[:-1]), np.abs(dq_ends[1:]))
    c0, c1, c2 = c[0], c[1], c[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.where(c0 != 0, -c1 / (3 * np.where(c0 != 0, c0, 1.0)), -1.0)
        at_vertex = np.abs(c2 - c1**2 / (3 * np.where(c0 != 0, c0, 1.0)))
    inside = (t_star > 0) & (t_star < L)
    M1 = np.where(inside, np.maximum(M1, at_vertex), M1)
    M2 = np.maximum(np.abs(ddq_ends[:-1]), np.abs(ddq_ends[1:]))
    D3 = 6 * c0
    return M1, M2, D3, bp[1:-1]


def _kinks_per_interval(jumps: np.ndarray, knots: np.ndarray, checks: np.ndarray) -> np.ndarray:
    """Largest total kink ``(k,)`` in one check interval, at least the largest single kink.

    ``jumps (P - 1, k)`` at ``knots``; a knot on a check point splits two intervals, where the
    chord error is zero at the kink itself, but it is charged anyway (conservative).
    """
    if len(knots) == 0:
        return np.zeros(jumps.shape[1])
    largest = jumps.max(axis=0)
    idx = np.clip(np.searchsorted(checks, knots, side="right") - 1, 0, len(checks) - 2)
    sums = np.zeros((len(checks) - 1, jumps.shape[1]))
    np.add.at(sums, idx, jumps)
    return np.maximum(largest, sums.max(axis=0))


def discretisation_bound(
    path: SplinePath,
    limits: MotorLimits,
    timing: PathTiming,
    interior_checks: int = 1,
    foot_polygon_sides: int = 16,
) -> DiscretisationBound:
    """Certified bound on how far ``timing`` along ``path`` can exceed ``limits`` anywhere.

    The limits hold at the check points (both ends and ``interior_checks`` equally spaced
    interior points of every grid interval of ``timing.s``); between them each constraint
    function deviates from its chord by at most ``h^2/8 max|g''| + h/4 (kinks of g')`` (module
    docstring), with the largest ``|u| = |sddot|``, ``x = sdot^2``, check spacing ``h`` and
    spline derivatives over the whole path. ``|q'|`` and ``|q''|`` are maximised exactly on each
    spline piece (``q''`` linear, ``q'`` quadratic: ends and vertex), so the bound holds for
    every ``s``, not only at samples.
    """
    grid = timing.s
    theta = np.arange(interior_checks + 1) / (interior_checks + 1)
    checks = np.append((grid[:-1, None] + theta[None, :] * np.diff(grid)[:, None]).ravel(), 1.0)
    h = float(np.diff(grid).max() / (interior_checks + 1))
    u = float(np.abs(timing.sddot).max())
    x = float((timing.sdot**2).max())
    n = path.n_motors
    M1, M2, D3, knots = _spline_maxima(path)
    d3 = np.abs(D3).max(axis=0)
    jumps = np.abs(np.diff(D3, axis=0))
    kink = _kinks_per_interval(jumps, knots, checks)
    m1, m2 = M1.max(axis=0), M2.max(axis=0)
    gpp = (2 * m2**2 + 2 * m1 * d3) * x + 8 * u * (M1 * M2).max(axis=0)
    speed = [gpp / (8 * limits.velocity**2)]
    accel = [np.stack([5 * u * d3, 2 * x * kink], axis=1) / (8 * limits.acceleration[:, None])]
    foot_speed = foot_accel = None
    feet = n // 2
    if limits.foot_speed is not None or limits.foot_acceleration is not None:
        F1 = np.linalg.norm(M1.reshape(-1, feet, 2), axis=-1)  # bounds |q_f'| by components
        F2 = np.linalg.norm(M2.reshape(-1, feet, 2), axis=-1)  # |q_f''| is convex: ends
        F3 = np.linalg.norm(D3.reshape(-1, feet, 2), axis=-1)
        f3 = F3.max(axis=0)
        fjumps = np.linalg.norm(np.diff(D3, axis=0).reshape(-1, feet, 2), axis=-1)
        fkink = _kinks_per_interval(fjumps, knots, checks)
        if limits.foot_speed is not None:
            f1, f2 = F1.max(axis=0), F2.max(axis=0)
            fgpp = (2 * f2**2 + 2 * f1 * f3) * x + 8 * u * (F1 * F2).max(axis=0)
            speed.append(fgpp / (8 * limits.foot_speed**2))
        if limits.foot_acceleration is not None:
            scale = 8 * limits.foot_acceleration * np.cos(np.pi / foot_polygon_sides)
            accel.append(np.stack([5 * u * f3, 2 * x * fkink], axis=1) / scale[:, None])
    gamma = np.concatenate(speed)
    ab = np.concatenate(accel)
    v_factor = np.sqrt(1 + gamma * h**2)
    a_factor = 1 + ab[:, 0] * h**2 + ab[:, 1] * h
    if limits.foot_speed is not None:
        foot_speed = v_factor[n:]
    if limits.foot_acceleration is not None:
        foot_accel = a_factor[n:]
    return DiscretisationBound(h, v_factor[:n], a_factor[:n], foot_speed, foot_accel, gamma, ab)


def _subdivide(grid: np.ndarray, splits: np.ndarray) -> np.ndarray:
    """The gridpoints with interval ``i`` split into ``splits[i]`` equal parts."""
    d = np.diff(grid)
    first = np.repeat(np.cumsum(splits) - splits, splits)
    frac = (np.arange(splits.sum()) - first) / np.repeat(splits, splits)
    return np.append(np.repeat(grid[:-1], splits) + frac * np.repeat(d, splits), grid[-1])


def solve_timing_adaptive(
    path: SplinePath,
    limits: MotorLimits,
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

    Raises
    ------
    InvalidInputError
        When the tolerance would need more than :data:`MAX_GRIDPOINTS` knots.
    InfeasibleProblemError
        As :func:`solve_timing`.
    """
    d = np.diff(grid)
    splits = np.ones(len(d), dtype=np.int64)
    for _ in range(_MAX_ROUNDS):
        timing = solve_timing(path, limits, grid, interior_checks, foot_polygon_sides, splits)
        bound = discretisation_bound(path, limits, timing, interior_checks, foot_polygon_sides)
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
    raise InvalidInputError(
        "tolerance",
        f"holding the limits to within {tolerance:.3g} between check points needs more than "
        f"{MAX_GRIDPOINTS} check intervals on this path (with {splits.sum()} the bound allows "
        f"{bound.excess:.3g}); raise the tolerance, or pass tolerance=None to keep the given grid",
    )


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
            _where(s[k], path), [*_margin_messages(margin, inv[k], fwd[k]), _FIX]
        )


def _margin_messages(margin: SingularityMargin, inv: np.ndarray, fwd: float) -> list[str]:
    out = (
        [f"inverse margin {inv.min():.4g} below {margin.inverse:.4g}"]
        if inv.min() < margin.inverse
        else []
    )
    if fwd < margin.forward:
        out.append(f"forward margin {fwd:.4g} below {margin.forward:.4g}")
    return out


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
    tolerance: float | None = DEFAULT_TOLERANCE,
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
        Number of uniform gridpoints, or an increasing array of ``s`` from 0 to 1: the initial
        grid, refined as ``tolerance`` asks. The default is 100 uniform points together with
        the path's own ``s_k`` (where the third derivative of ``q(s)`` jumps).
    interior_checks
        Interior points of each grid interval at which the limits are also enforced (0 with
        ``tolerance=None`` gives TOPP-RA's plain interpolation scheme on the given grid).
    foot_polygon_sides
        Sides of the polygon that replaces each foot-acceleration disk (even, >= 4).
    tolerance
        Relative amount (dimensionless, default 0.01 = 1 %) by which the returned trajectory
        may exceed any velocity or acceleration limit (per axis and per foot) anywhere along
        the path, between check points included. The grid is refined until
        :func:`discretisation_bound` certifies it (see the module docstring). ``None`` keeps
        the grid as given, without that guarantee.

    Returns
    -------
    PathTrajectory
        The timed path; its knots are the (possibly refined) gridpoints, ``traj.timing.s``.

    Raises
    ------
    InvalidInputError
        Too few poses, bad gridpoints or tolerance, a path that does not move the motors, or a
        tolerance that would need more than :data:`MAX_GRIDPOINTS` gridpoints.
    InvalidLimitsError
        Limits for a different number of motor axes, or with a jerk limit (the timing is second
        order: it cannot hold one).
    LimitViolationError
        A path pose that is unreachable, outside the travel limits or foot regions, or closer
        to a singularity than ``margin``; the message says where along the path.
    InfeasibleProblemError
        No timing holds the limits (an empty controllable set), naming the stage.
    """
    if not isinstance(limits, MotorLimits):
        raise InvalidLimitsError("limits", f"expected a MotorLimits, got {type(limits).__name__}")
    check_gridpoints(gridpoints, poses)
    if limits.jerk is not None:
        raise InvalidLimitsError(
            "jerk",
            "the fixed-path timing is second order (velocity and acceleration) and cannot hold "
            "a jerk limit; drop the jerk limit (MotorLimits(jerk=None)) or plan a free path "
            "with plan_trajectory, which enforces it",
        )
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
    if tolerance is not None and not (
        isinstance(tolerance, int | float | np.floating)
        and not isinstance(tolerance, bool)
        and np.isfinite(tolerance)
        and tolerance > 0
    ):
        raise InvalidInputError(
            "tolerance",
            f"expected a positive number (e.g. 0.01 for 1 %) or None, got {tolerance!r}",
        )
    limits = limits.bind(model)
    path = SplinePath(model, poses)
    if np.ptp(path.q_knots, axis=0).max() <= 1e-12 * max(1.0, np.abs(path.q_knots).max()):
        raise InvalidInputError("poses", "the path does not move the motors; nothing to time")
    grid = _grid(gridpoints, path.s)
    mids = 0.5 * (grid[1:] + grid[:-1])
    check_path(path, limits, margin, np.union1d(grid, mids))
    timing, _ = solve_timing_adaptive(
        path, limits, grid, interior_checks, foot_polygon_sides, tolerance
    )
    return PathTrajectory(model, path, timing)


def solve_timing(
    path: SplinePath,
    limits: MotorLimits,
    grid: np.ndarray,
    interior_checks: int = 1,
    foot_polygon_sides: int = 16,
    splits: np.ndarray | None = None,
) -> PathTiming:
    """TOPP-RA on prepared data: the rest-to-rest time-optimal :class:`PathTiming`.

    With ``splits`` (see :func:`stage_rows`) the timing gets knots at the split points too
    (``sdot^2`` is linear on each interval of ``grid``, so they change nothing but the knots).
    """
    rows = stage_rows(path, limits, grid, interior_checks, foot_polygon_sides, splits)
    deltas = np.diff(grid)
    K, bad = backward_pass(rows.A, rows.B, rows.C, deltas, rows.x_cap, 0.0)
    if bad >= 0:
        raise InfeasibleProblemError(
            "empty controllable set",
            [f"stage {bad} (s = {grid[bad]:.4f})"],
            f"no timing holds the motor limits from s = {grid[bad]:.4f} to the end at rest",
        )
    x, _ = forward_pass(rows.A, rows.B, rows.C, deltas, K, 0.0)
    if splits is not None and np.any(np.asarray(splits) > 1):
        fine = _subdivide(grid, np.asarray(splits, dtype=np.int64))
        return PathTiming.from_sdot_squared(fine, np.interp(fine, grid, x))
    return PathTiming.from_sdot_squared(grid, x)
