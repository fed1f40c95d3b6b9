"""Free-path trajectory optimisation of the platform: the driver.

``plan_trajectory`` states the problem (start, goal, waypoints, limits, margin, bounds,
objective) and validates it (:mod:`planner.trajopt.problem`); every limit lowers itself into NLP
rows at the knots (:meth:`planner.limits.Limit.knot_rows`), which
:mod:`planner.trajopt.transcription` assembles with the platform kinematics into one NLP over
knots of platform pose, twist and twist rate, solved by IPOPT through CasADi
(:mod:`planner.trajopt.solve`) from a straight min-jerk guess or a warm start
(:mod:`planner.trajopt.guess`). Each start is solved, checked densely at ``options.check_rate``
(1 kHz by default), the knot rows of every limit broken between knots tightened, the grid split
where that does not suffice, and the timing finally stretched uniformly so that the rate limits
hold without slack (:mod:`planner.trajopt.outcome`, :mod:`planner.trajopt.refine`): the returned
trajectory holds every limit between the knots, rate limits exactly and path limits (travel,
margins, reach, platform bounds, foot regions) to ``options.check_tolerance``.

TOPP's timings of the straight pose path and motor-space line (:mod:`planner.trajopt.starts`,
under the stated limits) are starts of the NLP when the first solve is slower than them; when
both are blocked and the plan is above the bang-bang bound, so are detours around the blocking
set. A minimum-time plan measurably above the bound is solved again with its knots moved to its
acceleration switches, and a line still faster than every solution is returned itself, as knots
(``stats.start`` ``"<line>_timed"``), when it holds every limit on the dense check
(:mod:`planner.trajopt.keep_best`).

A lower-mobility robot (:class:`~screwkin.manipulators.base.LowerMobility`, e.g. 3-RPS) has its
constraint residuals as equality rows at every knot (:mod:`planner.trajopt.model_rows`); the
knots of the solution are projected onto the motion manifold to second order (pose, feasible
twist ``J_c xi = 0`` and its time derivative), so the Hermite segments between them stay on it to
the interpolation error.

Problem
-------
.. math::

    \\min_{x(\\cdot), T}\\ w_t T + w_e \\int_0^T |\\ddot q / \\ddot q_{\\max}|^2 dt
        - w_m (\\mu_{inv} + \\mu_{fwd})

subject to the platform kinematics (``dR/dt = [omega]x R``, ``dp/dt = v_P``), the start's twist
(zero, or ``start_twist``; its twist rate too when given or with ``smooth_ends``), rest at the
goal (zero twist; zero twist rate with ``smooth_ends``), the waypoints reached in order (timing
free), and at every time every limit of the problem's :class:`~planner.limits.LimitSet` (motor
travel, velocity, acceleration, optional jerk, per-foot and platform limits, every per-limb
inverse margin ``>= max(mu_inv, margin.inverse)``, the forward margin ``>= max(mu_fwd,
margin.forward)``, the model's reach and manifold rows).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from screwkin.dynamics import GRAVITY, PlatformInertia
from screwkin.manipulators.base import ParallelManipulator
from screwkin.pose import Pose

from ..errors import InvalidArgumentError
from ..limits import MotorLimits, PlatformBounds, SingularityMargin
from ..limits.force import dynamics_of
from ..sizes import check_knots
from .guess import initial_point
from .keep_best import faster_line, regrid_best, yardstick_lines
from .outcome import Outcome, StartFailedError, failure_error, run_start
from .problem import (
    PlanOptions,
    TrajectoryProblem,
    check_fixed_poses,
    check_start_state,
    grid_structure,
    initial_knots,
    state_problem,
    uniform_fractions,
)
from .starts import bang_bang_bound, detour_lines, rest_to_rest, timed_guess
from .stats import PlannedTrajectory, PlanStats
from .transcription import Transcription, transcription

__all__ = [
    "PlanOptions",
    "PlanStats",
    "PlannedTrajectory",
    "TrajectoryProblem",
    "plan_trajectory",
    "solve_problem",
]

#: ``T / bound`` above which a rest-to-rest plan whose straight lines are both blocked is tried
#: again from the detours of :func:`~planner.trajopt.starts.detour_lines`.
DETOUR_TRIGGER = 1.002

#: Knot intervals a motor's velocity ramp ``v_j / a_j`` spans at least in the NLP: above the
#: acceleration ``v_j / (RAMP_INTERVALS h)`` (``h`` the knot interval of the kinematic time
#: ``max_j |dq_j| / v_j``) the grid cannot resolve the ramp, so the NLP plans with that
#: acceleration instead (stricter than the limit; the kinematic, velocity-only bound decides).
RAMP_INTERVALS = 1.0


def plan_trajectory(
    model: ParallelManipulator,
    start: Pose,
    goal: Pose,
    limits: MotorLimits,
    margin: SingularityMargin | None = None,
    knots: int = 50,
    waypoints: Sequence[Pose] = (),
    objective: str | Mapping[str, float] = "time",
    duration: float | None = None,
    bounds: PlatformBounds | None = None,
    warm_start: PlannedTrajectory | None = None,
    options: PlanOptions | None = None,
    *,
    inertia: PlatformInertia | None = None,
    gravity: Any = GRAVITY,
    carriage_mass: Any = None,
    start_twist: Any = None,
    start_twist_rate: Any = None,
    smooth_ends: bool = False,
) -> PlannedTrajectory:
    """Plan a motion from ``start`` to ``goal`` (through ``waypoints``), ending at rest.

    Parameters
    ----------
    model
        A robot model (:class:`~screwkin.manipulators.base.ParallelManipulator`, e.g.
        :class:`~screwkin.manipulators.tsai_tahmasebi.model.TsaiTahmasebi`; a
        :class:`~screwkin.manipulators.base.LowerMobility` robot such as
        :class:`~screwkin.manipulators.three_rps.model.ThreeRPS` plans on its motion manifold).
    start, goal
        Single numeric poses; the platform is at rest there (feasible poses of the robot: for
        a lower-mobility robot on its motion manifold, e.g. ``ThreeRPS.complete_pose``).
    limits
        :class:`~planner.limits.MotorLimits` (``n_axes`` = the model's motors).
    margin
        :class:`~planner.limits.SingularityMargin` (default ``SingularityMargin()``).
    knots
        Number of knots of the first grid (at least 3 per phase plus one).
    waypoints
        Poses to pass through in order, with free timing (the platform does not stop).
    objective
        ``"time"``, ``"effort"``, ``"margin"`` or a mapping of weights, e.g.
        ``{"time": 1.0, "effort": 0.1, "margin": 0.5}``: ``w_time * T + w_effort * E -
        w_margin * (mu_inv + mu_fwd)``, ``E`` the time integral of the squared motor
        accelerations normalised by their limits (s), ``mu`` the smallest margins along the
        motion.
    duration
        Fixed total duration, s (required when the objective has no time term).
    bounds
        Optional :class:`~planner.limits.PlatformBounds`.
    warm_start
        A previous result of this function to start from (primal and dual when the grid is
        the same), e.g. when replanning to a moved goal.
    options
        :class:`PlanOptions`.
    inertia
        The platform with its payload (:class:`screwkin.PlatformInertia`), for the motor force
        limits (``MotorLimits(force=..., foot_force=...)``): at every knot the inverse dynamics
        of the knot's pose, twist and twist rate is bounded, checked between the knots like
        the other limits, and the final stretch uses the forces' own time scaling
        (:meth:`planner.limits.force.ForceLimit.stretch`). A force limit without it is refused
        (:class:`~planner.errors.UnsupportedLimitError` naming the limit).
    gravity
        Gravity in the base frame, m/s^2 (default ``(0, 0, -9.81)``).
    carriage_mass
        Point masses moving with the motor coordinates, kg (one, or one per axis), or ``None``.
    start_twist
        Platform twist ``[omega; v_P]`` at the start, 6 numbers (rad/s, m/s; default: at rest).
        The first knot's twist is fixed to it; it must hold the rate limits at the start
        (motor velocity, foot and platform speed), else :class:`InvalidArgumentError`. With a
        moving start the TOPP line starts (which start at rest) are skipped (``stats.notes``)
        and the final uniform time stretch is not applied (it would change the start's twist):
        the rate limits then hold to ``options.check_tolerance`` by the refinement.
    start_twist_rate
        Twist rate at the start, 6 numbers (rad/s^2, m/s^2); the first knot's twist rate is
        fixed to it and checked against the acceleration limits at the start. Default: free
        (zero with ``smooth_ends``). See :func:`planner.trajopt.replan.replan` to plan from the
        state of a running plan.
    smooth_ends
        Zero platform twist rate at the goal and at the start (unless ``start_twist_rate``
        gives it), so the motor accelerations start and end at zero instead of stepping
        there (the plan's own jerk rows and the time objective then ramp them).

    Returns
    -------
    PlannedTrajectory
        The trajectory with ``stats`` (:class:`PlanStats`).

    Raises
    ------
    LimitViolationError
        If the start, the goal or a waypoint already breaks a limit or the margin (or cannot be
        reached).
    InfeasibleProblemError
        If IPOPT finds no solution, naming the binding or violated constraints.
    InvalidArgumentError
        On malformed arguments.
    UnsupportedLimitError
        When the model cannot hold a requested limit (e.g. ``foot_speed`` on a robot without
        planar feet, a spherical-joint cone on a robot without spherical-joint cones), naming
        the limit and the model.
    """
    check_knots(knots)
    if options is None:
        options = PlanOptions()
    if not isinstance(options, PlanOptions):
        raise InvalidArgumentError("options", f"expected PlanOptions, got {type(options).__name__}")
    dynamics = dynamics_of(inertia, gravity, carriage_mass)

    def stated_with(motor_limits: MotorLimits) -> TrajectoryProblem:
        return state_problem(
            model,
            start,
            goal,
            motor_limits,
            margin,
            waypoints,
            objective,
            duration,
            bounds,
            options,
            start_twist=start_twist,
            start_twist_rate=start_twist_rate,
            smooth_ends=smooth_ends,
            dynamics=dynamics,
        )

    problem = stated_with(limits)
    check_fixed_poses(problem)
    check_start_state(problem, options.check_tolerance)
    stated = problem
    bound = bang_bang_bound(problem) if problem.duration is None else None
    capped = _kinematic_limits(problem, knots)
    if capped is not problem.limits:
        problem = stated_with(capped)
    return solve_problem(
        problem,
        initial_knots(knots, problem.n_phases),
        options,
        warm_start,
        bound=bound,
        stated=stated,
    )


def solve_problem(
    problem: TrajectoryProblem,
    knots: int,
    options: PlanOptions,
    warm_start: PlannedTrajectory | None = None,
    initial: Callable[[Transcription, np.ndarray], Any] | None = None,
    *,
    bound: float | None = None,
    stated: TrajectoryProblem | None = None,
) -> PlannedTrajectory:
    """Solve a validated ``problem`` on a first grid of ``knots`` uniform knots.

    ``initial(tr, fractions)`` (used by :func:`planner.trajopt.replan.replan`) gives the first
    iterate and multipliers ``(x0, (lam_x, lam_g) | None)`` in place of the min-jerk guess or
    ``warm_start``'s solution. ``bound`` is the bang-bang bound of the stated limits (default:
    that of ``problem``, for a free duration) and ``stated`` the problem as the caller stated it
    (default ``problem``), which the result keeps when ``problem`` solves capped limits
    (:func:`_kinematic_limits`).
    """
    if bound is None and problem.duration is None:
        bound = bang_bang_bound(problem)
    specs = problem.rows()
    structure = grid_structure(problem, options, knots, specs)
    fractions = uniform_fractions(structure)
    if isinstance(warm_start, PlannedTrajectory) and warm_start._raw[0] == structure:
        # The warm start's own grid (moved to its acceleration switches), primal and dual.
        fractions = np.array(warm_start._raw[1], dtype=float)
    tr = transcription(problem.model, structure, problem.limit_set.items)
    build_time = tr.take_build_time()
    if initial is not None:
        x0, lam = initial(tr, fractions)
    else:
        x0, lam = initial_point(tr, problem, fractions, warm_start)
    warm = warm_start is not None or initial is not None
    first = "warm_start" if warm else "min_jerk"
    grid = (tr, structure, fractions)
    notes: list[str] = []
    outcomes: list[Outcome] = []
    failures: list[StartFailedError] = []

    def attempt(name: str, x: np.ndarray, multipliers: Any, opts: PlanOptions) -> None:
        # once a plan exists, a further start is speculative (planner.trajopt.outcome)
        knots = min((o.structure.n_knots for o in outcomes), default=None)
        try:
            outcomes.append(run_start(problem, opts, specs, grid, x, multipliers, name, knots))
        except StartFailedError as exc:
            failures.append(exc)

    attempt(first, x0, lam, options)
    stated_problem = problem if stated is None else stated
    lines = yardstick_lines(stated_problem, options, notes)
    best_line = min((line.duration for line in lines), default=np.inf)
    slack = 1.0 + options.regularisation
    # No plan under the (capped) limits the NLP solves beats their bang-bang bound: when a
    # line of the stated limits is faster still, more NLP solves cannot win.
    capped_bound = bang_bang_bound(problem) if problem is not stated_problem else bound
    can_win = capped_bound is None or capped_bound < best_line
    if (
        not warm
        and can_win
        and (not outcomes or min(o.traj.duration for o in outcomes) > best_line * slack)
    ):
        # Start from the lines timed under the limits the NLP solves (capped accelerations
        # would be broken many times over by the lines of the stated ones).
        starts = lines if problem is stated_problem else yardstick_lines(problem, options, [])
        for line in sorted(starts, key=lambda item: item.duration):
            attempt(line.name, timed_guess(tr, problem, fractions, line.trajectory), None, options)
    if (
        options.line_starts
        and not warm
        and rest_to_rest(problem)
        and not problem.moving_start
        and bound is not None
        and not lines
        and (not outcomes or min(o.traj.duration for o in outcomes) > bound * DETOUR_TRIGGER)
    ):
        # Margins or bounds block both lines: start from detours around them too.
        for line in detour_lines(problem, options.check_tolerance):
            attempt(line.name, timed_guess(tr, problem, fractions, line.trajectory), None, options)
    if not outcomes:
        # Retry before claiming infeasibility: more iterations and a gradient-based scaling,
        # from the first guess and from the same guess slowed down (more room for the rates).
        retry = replace(
            options,
            ipopt={
                "max_iter": 3000,
                "nlp_scaling_method": "gradient-based",
                "bound_relax_factor": 1e-9,
                **options.ipopt,
            },
        )
        attempt(f"{first}_retry", x0, None, retry)
        if not outcomes:
            attempt("slowed_retry", _slowed(tr, x0, 2.0), None, retry)
    if not outcomes:
        raise failure_error(failures)
    best = min(outcomes, key=lambda o: o.traj.duration if problem.weights[0] > 0 else 0.0)
    polished: list[Outcome] = []
    if problem.duration is None and problem.weights[0] > 0 and not problem.smooth_ends and can_win:
        best, polished = regrid_best(problem, options, specs, best, capped_bound, notes)
    kept = faster_line(stated_problem, options, lines, best, notes)
    solved = outcomes + polished
    return (best if kept is None else kept).result(
        stated_problem,
        options,
        build_time + sum(o.build_time for o in solved),
        sum(o.iterations for o in solved) + sum(f.iterations for f in failures),
        sum(o.solve_time for o in solved) + sum(f.solve_time for f in failures),
        lam is not None and best.start == first,
        bound,
        {line.name: line.duration for line in lines},
        [o.start for o in outcomes] + [f.start for f in failures],
        notes,
    )


def _kinematic_limits(problem: TrajectoryProblem, knots: int) -> MotorLimits:
    """``problem.limits`` with each acceleration capped at ``v_j / (RAMP_INTERVALS h)`` for a
    single phase of free duration, ``h = max_j(|dq_j| / v_j) / (knots - 1)``; the same object
    when no cap applies.

    A plan that holds the capped accelerations holds the given ones; the cap costs at most
    about ``RAMP_INTERVALS h`` of duration against the bang-bang bound and keeps the NLP's
    acceleration rows (scaled by the limits) and its velocity ramps of the order of the grid,
    so limits of 1e4-1e12 m/s^2 solve like the cap.
    """
    lim = problem.limits
    if problem.n_phases != 1 or problem.duration is not None or problem.moving_start:
        return lim
    model = problem.model
    q0 = np.asarray(model.inverse_kinematics(problem.poses[0]), dtype=float).reshape(-1)
    q1 = np.asarray(model.inverse_kinematics(problem.poses[1]), dtype=float).reshape(-1)
    v = np.asarray(lim.velocity, dtype=float)
    a = np.asarray(lim.acceleration, dtype=float)
    t_kin = float(np.max(np.abs(q1 - q0) / v))
    if t_kin <= 0.0:
        return lim
    cap = v / (RAMP_INTERVALS * t_kin / (knots - 1))
    if np.all(a <= cap):
        return lim
    return replace(lim, acceleration=np.minimum(a, cap))


def _slowed(tr: Transcription, x0: np.ndarray, k: float) -> np.ndarray:
    """``x0`` timed ``k`` times slower (twists / k, twist rates / k^2, durations * k)."""
    states, durations, mu = tr.unpack(x0)
    states = states.copy()
    states[:, 6:12] /= k
    states[:, 12:18] /= k**2
    return tr.pack(states, durations * k, mu)
