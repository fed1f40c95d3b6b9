"""Time-optimal timing along a fixed path (TOPP by reachability analysis, TOPP-RA).

Given platform poses at uniform ``s in [0, 1]``, the path in motor space is the spline ``q(s)``
of :class:`~planner.trajectory.path.SplinePath`. Along it, with ``x = sdot^2`` and ``u = sddot``,

.. math:: \\dot q = q'(s)\\,\\dot s, \\qquad \\ddot q = q'(s)\\,u + q''(s)\\,x ,

and the same for the platform position ``p(s)``, so every rate limit of order one or two is a
set of half-planes in ``(u, x)``. The pipeline, one module per step:

1. :mod:`planner.topp.check`: the path limits (travel, foot regions, margins, height, tilt,
   cone; and the motion manifold of a lower-mobility robot) are checked on the path, since no
   timing can change them; a broken one raises :class:`~planner.errors.LimitViolationError`
   naming ``s`` and the label.
2. :mod:`planner.topp.rows`: each rate limit lowers itself into stage rows
   (:meth:`planner.limits.Limit.stage_rows`; vocabulary in :mod:`planner.limits.topp_rows`):
   velocity ``(q_j'/v_j)^2 x <= 1``, acceleration ``|q_j' u + q_j'' x| <= a_j``, foot speed
   (exact, a bound on ``x``), foot acceleration (its disk replaced by the inscribed polygon of
   :func:`planner.limits.inscribed_polygon`: at most ``1 - cos(pi / P)``, 2 % at 16 sides, of
   the limit given away) and platform speed ``|p'(s)|^2 x <= v_max^2`` (exact).
3. :mod:`planner.topp.solve` and :mod:`planner.topp._core`: the discretised problem (TOPP-RA's
   "interpolation" scheme: ``u_i`` constant on interval ``i``, so ``x`` is linear in
   ``(u_i, x_i)`` at every ``theta in [0, 1]``), each stage holding its limits at both ends and
   at ``interior_checks`` interior points, solved backward (controllable sets) and forward.
   With ``interior_checks=0`` this is exactly toppra's problem (the same solution, to its 1e-4
   safety shave). The greedy pass is not exactly optimal for this scheme (a constraint at
   ``s_{i+1}`` involves ``u_i``): on some paths a timing with more checks, feasible for the same
   problem, is about 2e-4 faster.
4. :mod:`planner.topp.certificate`: between check points a limit can be exceeded by its chord
   error; :func:`discretisation_bound` bounds it from the limits' chord terms, and by default
   the solve is repeated with more check points until every limit is certified to within
   ``tolerance`` (1 %) everywhere along the path. Where that would need more than
   :data:`MAX_GRIDPOINTS` check intervals (a sharply bending path: the chord bound charges the
   whole path's largest kink to every interval), :mod:`planner.topp.local_bound` certifies the
   timing segment by segment instead, adds check points where that bound exceeds the
   tolerance and removes the rest by a uniform stretch of the timing, so the returned timing
   holds every rate limit within ``tolerance`` everywhere either way (``traj.certificate``:
   its ``bound.method``, ``stretch`` and ``note``). The default grid holds the path knots,
   and one interior check per interval keeps the actual excess at 1 kHz to about 1e-4 of the
   limit on the shipped examples.

Motor forces (``MotorLimits(force=..., foot_force=...)``, with ``inertia=`` and ``gravity=``)
are linear in ``(u, x)`` too, ``tau = a(s) u + b(s) x + c(s)`` as TOPP-RA's joint-torque
constraint (:mod:`planner.limits.force`); they are held at the check points and sampled between
them (no chord certificate, :mod:`planner.topp.solve`).

Limits of rate order three (jerk) are refused by name: TOPP-RA is a second-order method.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from screwkin.dynamics import GRAVITY, PlatformInertia
from screwkin.errors import InvalidInputError
from screwkin.manipulators.base import ParallelManipulator
from screwkin.pose import Pose

from ..errors import InvalidArgumentError
from ..limits import MotorLimits, PlatformBounds, SingularityMargin
from ..limits.force import dynamics_of
from ..sizes import check_gridpoints
from ..trajectory.path import PosePath, SplinePath
from ..trajectory.result import PathTrajectory
from .certificate import DiscretisationBound, discretisation_bound
from .check import check_path
from .rows import StageConstraints, stage_constraints, topp_limits
from .solve import DEFAULT_TOLERANCE, MAX_GRIDPOINTS, solve_timing, solve_timing_adaptive

__all__ = [
    "DEFAULT_GRIDPOINTS",
    "DEFAULT_TOLERANCE",
    "MAX_GRIDPOINTS",
    "DiscretisationBound",
    "StageConstraints",
    "TimedPathTrajectory",
    "TimingCertificate",
    "check_path",
    "discretisation_bound",
    "solve_timing",
    "solve_timing_adaptive",
    "stage_constraints",
    "time_optimal_along_path",
    "topp_limits",
]

#: Default number of gridpoints (uniform in s) when none are given.
DEFAULT_GRIDPOINTS = 100


@dataclass(frozen=True)
class TimingCertificate:
    """How closely a fixed-path timing is certified to hold its rate limits.

    Attributes
    ----------
    tolerance
        The requested relative excess (dimensionless), or ``None`` (no refinement asked for).
    bound
        The :class:`DiscretisationBound` of the returned timing: every rate limit holds
        everywhere along the path to within ``1 + bound.excess`` times itself.
    check_intervals
        Check intervals along the path of the last solve (gridpoint intervals and their parts).

    Where the chord bound (:func:`discretisation_bound`) cannot reach ``tolerance`` within
    :data:`MAX_GRIDPOINTS` check intervals, the timing is certified by the local bound of
    :mod:`planner.topp.local_bound` (``bound.method == "local"``), after a uniform stretch
    (:attr:`stretch`) where that was needed; :attr:`note` says so.
    """

    tolerance: float | None
    bound: DiscretisationBound
    check_intervals: int

    @property
    def excess(self) -> float:
        """The certified relative excess ``max f - 1`` (dimensionless) that was reached."""
        return self.bound.excess

    @property
    def sampled_excess(self) -> float:
        """The largest excess of the sampled (not certified) limits between check points, e.g.
        force limits (:attr:`DiscretisationBound.sampled`); ``-inf`` when there are none."""
        return max(self.bound.sampled.values(), default=-np.inf)

    @property
    def met(self) -> bool:
        """True when the requested tolerance was reached (always for ``tolerance=None``): by the
        certified bound and by the sampled limits."""
        if self.tolerance is None:
            return True
        return self.bound.excess <= self.tolerance and self.sampled_excess <= self.tolerance

    @property
    def stretch(self) -> float:
        """The uniform time stretch ``k >= 1`` applied to the solved timing to hold the bound
        (1 for none): every speed was divided by ``k``, every acceleration by ``k^2``."""
        return self.bound.stretch

    @property
    def note(self) -> str:
        """How the bound was reached when the chord certificate could not reach it: by the
        local bound, with the stretch; ``""`` for the chord certificate."""
        if self.bound.method == "chord":
            return ""
        how = (
            f", the timing stretched by {self.stretch:.4g} (durations {self.stretch - 1:.2%} "
            "longer than the solve) to hold it"
            if self.stretch > 1
            else ""
        )
        return (
            f"the chord bound needed more than {MAX_GRIDPOINTS} check intervals; certified to "
            f"within {self.excess:.3g} by the local bound{how}"
        )

    @property
    def warning(self) -> str:
        """``""`` when :attr:`met`, else what fell short and how to read the timing."""
        if self.met:
            return ""
        sampled = self.sampled_excess
        also = f" (sampled limits: {sampled:.3g})" if np.isfinite(sampled) else ""
        return (
            f"the limits are certified to within {self.excess:.3g}{also} between check points, "
            f"not the requested {self.tolerance:.3g}: the refinement stopped at "
            f"{self.check_intervals} "
            f"check intervals (reaching the tolerance needs more than {MAX_GRIDPOINTS}); the "
            "timing holds the limits at every check point; check it densely "
            "(check_trajectory) if the gap matters"
        )


class TimedPathTrajectory(PathTrajectory):
    """A :class:`~planner.trajectory.result.PathTrajectory` with its accuracy certificate.

    Attributes
    ----------
    certificate
        :class:`TimingCertificate`: the tolerance asked for and the bound reached.
    """

    def __init__(
        self, model: Any, path: SplinePath, timing: Any, certificate: TimingCertificate
    ) -> None:
        super().__init__(model, path, timing)
        self.certificate = certificate

    @property
    def warning(self) -> str:
        """The certificate's warning (``""`` when the tolerance was reached)."""
        return self.certificate.warning


def _grid(gridpoints: Any, knots: np.ndarray) -> np.ndarray:
    if gridpoints is None:
        # The path knots join the grid: the third derivative of the spline jumps there, so a
        # limit can bend sharply; on a gridpoint it is enforced on both sides.
        return np.union1d(np.linspace(0.0, 1.0, DEFAULT_GRIDPOINTS), knots)
    if np.ndim(gridpoints) == 0:
        if int(gridpoints) != gridpoints or gridpoints < 2:
            raise InvalidArgumentError(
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
        raise InvalidArgumentError(
            "gridpoints", "an array of gridpoints must increase strictly from s = 0 to s = 1"
        )
    return g


def _check_options(interior_checks: Any, foot_polygon_sides: Any, tolerance: Any) -> None:
    if not (
        isinstance(interior_checks, int)
        and not isinstance(interior_checks, bool)
        and interior_checks >= 0
    ):
        raise InvalidArgumentError("interior_checks", "expected a non-negative integer")
    if not (
        isinstance(foot_polygon_sides, int)
        and foot_polygon_sides >= 4
        and foot_polygon_sides % 2 == 0
    ):
        raise InvalidArgumentError("foot_polygon_sides", "expected an even integer >= 4")
    if tolerance is not None and not (
        isinstance(tolerance, int | float | np.floating)
        and not isinstance(tolerance, bool)
        and np.isfinite(tolerance)
        and tolerance > 0
    ):
        raise InvalidArgumentError(
            "tolerance",
            f"expected a positive number (e.g. 0.01 for 1 %) or None, got {tolerance!r}",
        )


def time_optimal_along_path(
    model: ParallelManipulator,
    poses: Pose | Sequence[Pose] | PosePath,
    limits: MotorLimits,
    margin: SingularityMargin | None = None,
    gridpoints: Any = None,
    *,
    bounds: PlatformBounds | None = None,
    interior_checks: int = 1,
    foot_polygon_sides: int = 16,
    tolerance: float | None = DEFAULT_TOLERANCE,
    inertia: PlatformInertia | None = None,
    gravity: Any = GRAVITY,
    carriage_mass: Any = None,
) -> PathTrajectory:
    """Fastest timing of a fixed pose path under its limits, from rest to rest.

    Parameters
    ----------
    model
        The robot model. A :class:`~screwkin.manipulators.base.LowerMobility` robot (3-RPS)
        takes poses on its motion manifold (e.g. from ``ThreeRPS.complete_pose``); the
        interpolated path must stay within :data:`planner.topp.check.MANIFOLD_TOL` of it.
    poses
        At least two platform poses at uniform ``s in [0, 1]`` (a batched Pose or a list), or
        their :class:`~planner.trajectory.path.PosePath` (the pose curve built once for a path
        that many robots follow, as a design sweep does).
    limits
        Motor limits: per-axis velocity and acceleration, foot speed and acceleration (the
        latter conservatively, by the inscribed polygon), motor forces per axis and per foot
        (the latter by the inscribed polygon; both need ``inertia``) are enforced; travel
        limits and foot regions are checked on the path. A jerk limit is refused.
    margin
        Singularity margin checked on the path, or ``None``.
    gridpoints
        Number of uniform gridpoints, or an increasing array of ``s`` from 0 to 1: the initial
        grid, refined as ``tolerance`` asks. The default is 100 uniform points together with
        the path's own ``s_k`` (where the third derivative of ``q(s)`` jumps).
    bounds
        Platform bounds: the platform speed ``speed_max`` (m/s) is enforced; height, tilt and
        the spherical-joint cone are checked on the path.
    interior_checks
        Interior points of each grid interval at which the limits are also enforced (0 with
        ``tolerance=None`` gives TOPP-RA's plain interpolation scheme on the given grid).
    foot_polygon_sides
        Sides of the polygon that replaces each foot-acceleration disk (even, >= 4).
    tolerance
        Relative amount (dimensionless, default 0.01 = 1 %) by which the returned trajectory
        may exceed any rate limit anywhere along the path, between check points included. The
        grid is refined until :func:`discretisation_bound` certifies it (force limits: until
        their excess sampled midway between the check points is within it, not a
        certificate: :attr:`DiscretisationBound.sampled`). ``None`` keeps the grid as given,
        without that guarantee.
    inertia
        The platform with its payload (:class:`screwkin.PlatformInertia`), for force limits;
        a force limit without it is refused (:class:`~planner.errors.UnsupportedLimitError`
        naming ``force``).
    gravity
        Gravity in the base frame, m/s^2 (default ``(0, 0, -9.81)``).
    carriage_mass
        Point masses moving with the motor coordinates, kg (one, or one per axis), or ``None``.

    Returns
    -------
    TimedPathTrajectory
        The timed path; its knots are the (possibly refined) gridpoints, ``traj.timing.s``.
        ``traj.certificate`` holds the bound reached: when the chord bound would need more
        than :data:`MAX_GRIDPOINTS` check intervals, the local bound certifies the timing,
        stretched uniformly where needed (``certificate.stretch``, ``certificate.note``).
        Only a force limit (sampled, not certified) can leave ``traj.certificate.met`` False,
        with ``traj.warning`` saying so (not an error: the timing holds the limits at every
        check point).

    Raises
    ------
    InvalidArgumentError
        Too few poses, bad gridpoints, options or tolerance, a path that does not move the
        motors.
    InvalidLimitsError
        Limits of the wrong type or for a different number of motor axes.
    UnsupportedLimitError
        A jerk limit (TOPP-RA is second order), a force limit without ``inertia``, or a limit
        the model does not support; raised before any work.
    LimitViolationError
        A path pose that is unreachable, or a path that breaks a path limit (or leaves a
        lower-mobility robot's motion manifold); the message says where along the path.
    InfeasibleProblemError
        No timing holds the limits (an empty controllable set), naming the stage.
    """
    _check_options(interior_checks, foot_polygon_sides, tolerance)
    check_gridpoints(gridpoints, poses.poses if isinstance(poses, PosePath) else poses)
    dynamics = dynamics_of(inertia, gravity, carriage_mass)
    limit_set = topp_limits(model, limits, margin, bounds, dynamics)
    try:
        path = SplinePath(model, poses)
    except InvalidInputError as exc:
        raise InvalidArgumentError(exc.name, str(exc).split(": ", 1)[-1]) from exc
    if np.ptp(path.q_knots, axis=0).max() <= 1e-12 * max(1.0, np.abs(path.q_knots).max()):
        raise InvalidArgumentError("poses", "the path does not move the motors; nothing to time")
    grid = _grid(gridpoints, path.s)
    mids = 0.5 * (grid[1:] + grid[:-1])
    check_path(path, limit_set, s_check=np.union1d(grid, mids))
    timing, bound = solve_timing_adaptive(
        path, limit_set, grid, interior_checks, foot_polygon_sides, tolerance
    )
    certificate = TimingCertificate(tolerance, bound, len(timing.s) - 1)
    return TimedPathTrajectory(model, path, timing, certificate)
