"""Free-path trajectory optimisation of the platform: the driver.

``plan_trajectory`` states the problem (start, goal, waypoints, limits, margin, bounds,
objective) and validates it (:mod:`planner.trajopt.problem`); every limit lowers itself into NLP
rows at the knots (:meth:`planner.limits.Limit.knot_rows`), which
:mod:`planner.trajopt.transcription` assembles with the platform kinematics into one NLP over
knots of platform pose, twist and twist rate, solved by IPOPT through CasADi from a straight
min-jerk guess or a warm start (:mod:`planner.trajopt.guess`). After each solve the trajectory is
sampled at ``options.check_rate`` (1 kHz by default) and the knot rows of every limit broken
between knots are tightened, the grid split where that does not suffice, and the timing finally
stretched uniformly so that the rate limits hold without slack (:mod:`planner.trajopt.refine`):
the returned trajectory holds every limit between the knots, rate limits exactly and path limits
(travel, margins, reach, platform bounds, foot regions) to ``options.check_tolerance``.

A rest-to-rest minimum-time plan is then solved again with its knots moved to its acceleration
switches (:func:`planner.trajopt.refine.regrid`: the twist rate is linear between knots, so a
step of a motor acceleration costs a fraction of the interval that holds it), kept while it
shortens the plan. Finally TOPP's timings of the straight pose path and motor-space line
(:mod:`planner.trajopt.starts`, under the stated limits) are starts of the NLP, and a line still
faster than every solution is returned itself, as knots (``stats.start`` ``"<line>_timed"``),
when it holds every limit on the dense check after a stretch that holds its rate limits exactly
(:func:`planner.trajopt.refine.stretch_sampled`: as knots, two about each TOPP gridpoint, the
line overshoots its acceleration by a few per cent inside the ramps, so this is the exception;
the NLP can end up to ~1.5 % above the fastest line at 20 knots and large accelerations).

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
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from screwkin.dynamics import GRAVITY, PlatformInertia
from screwkin.manipulators.base import LowerMobility, ParallelManipulator
from screwkin.pose import Pose, exp_so3

from ..errors import InfeasibleProblemError, InvalidArgumentError
from ..limits import MotorLimits, PlatformBounds, SingularityMargin
from ..limits.force import dynamics_of
from ..sizes import check_knots
from ..trajectory.result import KnotTrajectory
from ..trajectory.verification import LimitCheck
from . import refine
from .guess import initial_point, resample
from .model_rows import project_to_manifold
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
from .starts import (
    TimedLine,
    bang_bang_bound,
    detour_lines,
    rest_to_rest,
    straight_lines,
    timed_guess,
)
from .stats import PlannedTrajectory, PlanStats
from .transcription import GridStructure, NLPSolution, Transcription, transcription

__all__ = [
    "PlanOptions",
    "PlanStats",
    "PlannedTrajectory",
    "TrajectoryProblem",
    "plan_trajectory",
    "solve_problem",
]

_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

#: ``T / bound`` above which a rest-to-rest plan whose straight lines are both blocked is tried
#: again from the detours of :func:`~planner.trajopt.starts.detour_lines`.
DETOUR_TRIGGER = 1.002

#: Motor acceleration (m/s^2) up to which ``options.jerk_regularisation`` weighs the platform
#: jerk as given; above it the weight falls as ``JERK_REFERENCE_ACCELERATION / max_j a_j``, so
#: the smoothing term (which grows with the square of the accelerations used) does not outweigh
#: the duration on fast motors. Measured (plan over the TOPP-timed line, or over the collocation
#: reference of ``benchmarks/collocation_reference.py``): README move at 60 m/s^2 6.7 % with the
#: plain weight, 0.7 % with the scaled one; the bend scenario at 6 m/s^2 2.3 % -> 0.8 %.
JERK_REFERENCE_ACCELERATION = 0.6

#: Knot intervals a motor's velocity ramp ``v_j / a_j`` spans at least in the NLP: above the
#: acceleration ``v_j / (RAMP_INTERVALS h)`` (``h`` the knot interval of the kinematic time
#: ``max_j |dq_j| / v_j``) the grid cannot resolve the ramp, so the NLP plans with that
#: acceleration instead (stricter than the limit; the kinematic, velocity-only bound decides).
RAMP_INTERVALS = 1.0

#: Relative distance from its bound within which a limit counts as binding on a returned timed
#: line (``stats.active_constraints``; the NLP's own rows use their multipliers instead).
ACTIVE_SLACK = 1e-4

#: Re-solves of the fastest plan with its knots moved to its acceleration switches
#: (:func:`planner.trajopt.refine.regrid`), each kept while it shortens the plan (not with
#: ``smooth_ends``: the knots gathered at the ends would steepen the ramps of the accelerations).
REGRID_ROUNDS = 2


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
    outcomes: list[_Outcome] = []
    failures: list[_StartFailedError] = []

    def attempt(name: str, x: np.ndarray, multipliers: Any, opts: PlanOptions) -> None:
        try:
            outcomes.append(_run(problem, opts, specs, grid, x, multipliers, name))
        except _StartFailedError as exc:
            failures.append(exc)

    attempt(first, x0, lam, options)
    stated_problem = problem if stated is None else stated
    lines = _yardstick_lines(stated_problem, options, notes)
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
        starts = lines if problem is stated_problem else _yardstick_lines(problem, options, [])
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
        raise _failure_error(failures)
    best = min(outcomes, key=lambda o: o.traj.duration if problem.weights[0] > 0 else 0.0)
    polished: list[_Outcome] = []
    if problem.duration is None and problem.weights[0] > 0 and not problem.smooth_ends and can_win:
        for _ in range(REGRID_ROUNDS):
            finer = _regridded(problem, options, specs, best)
            if finer is not None:
                polished.append(finer)
            if finer is None or finer.traj.duration >= best.traj.duration:
                break
            notes.append(
                f"knots moved to the acceleration switches: {best.traj.duration:.6g} s -> "
                f"{finer.traj.duration:.6g} s"
            )
            best = finer
    kept = _faster_line(stated_problem, options, lines, best, notes)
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


def _regridded(
    problem: TrajectoryProblem, options: PlanOptions, specs: list[Any], best: _Outcome
) -> _Outcome | None:
    """``best`` solved again with its knots moved to its acceleration switches
    (:func:`planner.trajopt.refine.regrid`; the same NLP, new grid fractions), from its own
    trajectory resampled on the new grid; ``None`` when that solve fails."""
    acceleration = problem.limits.acceleration
    fractions = refine.regrid(best.structure, best.fractions, best.traj, acceleration)
    mu = best.tr.unpack(best.sol.x)[2]
    x0 = resample(best.tr, problem, fractions, best.traj, best.structure, mu)
    try:
        return _run(
            problem, options, specs, (best.tr, best.structure, fractions), x0, None, best.start
        )
    except _StartFailedError:
        return None


def _yardstick_lines(
    problem: TrajectoryProblem, options: PlanOptions, notes: list[str]
) -> list[TimedLine]:
    """The TOPP-timed straight lines of a rest-to-rest ``problem`` (its stated limits) that
    keep every path limit: the NLP's line starts and the durations a plan must not exceed
    (:func:`_faster_line`). Empty (with the reason in ``notes``) for a moving start or a jerk
    limit, which TOPP's lines cannot hold, and without ``options.line_starts``."""
    if not (options.line_starts and rest_to_rest(problem)):
        return []
    if problem.moving_start:
        notes.append("line starts skipped: the start is moving (TOPP's lines start at rest)")
        return []
    if problem.limits.jerk is not None:
        notes.append("line starts skipped: TOPP cannot hold the jerk limit (second order)")
        return []
    return straight_lines(problem, options.check_tolerance)


def _faster_line(
    problem: TrajectoryProblem,
    options: PlanOptions,
    lines: list[TimedLine],
    best: _Outcome,
    notes: list[str],
) -> _Outcome | None:
    """The fastest timed line that beats the NLP's ``best`` and holds every limit of the
    stated ``problem`` on the dense check (:meth:`TimedLine.as_knots`), or ``None``.

    Only for a pure minimum-time objective (with effort or margin terms a slower plan may be
    the better one) without ``smooth_ends`` (TOPP's lines step in acceleration at both ends).
    The line keeps ``best``'s NLP bookkeeping (its grid and solution serve a later warm start
    or replan); its binding limits are those within :data:`ACTIVE_SLACK` of their bound at
    the line's knots.
    """
    if not lines or problem.weights[1:] != (0.0, 0.0):
        return None
    if problem.smooth_ends:
        if min(line.duration for line in lines) < best.traj.duration:
            notes.append(
                "timed lines not returned: smooth_ends (they step in acceleration at the ends)"
            )
        return None
    for line in sorted(lines, key=lambda item: item.duration):
        if line.duration >= best.traj.duration:
            return None
        traj = line.as_knots(best.traj.evaluator)
        check = refine.verify(traj, problem, options)
        if not check.ok:
            notes.append(f"{line.name} not returned: it breaks {', '.join(check.broken)}")
            continue
        # a coarse sampling bounds the stretch from below: most lines lose already there
        low = line.duration * refine.stretch_sampled(traj, problem.limit_set, 4)[1]
        if low >= best.traj.duration:
            notes.append(_slower_line(line, low, best))
            continue
        # TOPP holds the rates at its gridpoints; stretched by the excess sampled finely
        # between them, the line holds them there too (the NLP's plans are stretched by a
        # chord bound, far too loose for the line's short segments)
        traj, scale = refine.stretch_sampled(traj, problem.limit_set)
        if scale > 1.0:
            check = refine.verify(traj, problem, options)
            if not check.ok or traj.duration >= best.traj.duration:
                notes.append(_slower_line(line, traj.duration, best))
                continue
        notes.append(
            f"returned the TOPP-timed {line.name} ({line.duration:.6g} s, stretched by "
            f"{scale:.6g} to hold the rate limits exactly): faster than the NLP's best "
            f"({best.traj.duration:.6g} s, from {best.start})"
        )
        excess = problem.limit_set.excess(traj.sample(traj.knot_times))
        where = {
            lab: tuple(int(k) for k in np.flatnonzero(e >= -ACTIVE_SLACK))
            for lab, e in excess.items()
        }
        where = {lab: k for lab, k in where.items() if k}
        active = sorted(where, key=lambda lab: -len(where[lab]))
        return replace(
            best,
            start=f"{line.name}_timed",
            traj=traj,
            check=check,
            time_scale=scale,
            active=(active, where),
        )
    return None


def _slower_line(line: TimedLine, stretched: float, best: _Outcome) -> str:
    """The note of a timed line that, holding its rate limits between TOPP's gridpoints,
    is no faster than the NLP's plan."""
    return (
        f"{line.name} ({line.duration:.6g} s) not returned: holding its rate limits between "
        f"TOPP's gridpoints it takes {stretched:.6g} s or more, the NLP's plan "
        f"{best.traj.duration:.6g} s"
    )


class _StartFailedError(Exception):
    """One start that ended without a solution (carried to the error if every start fails)."""

    def __init__(
        self,
        start: str,
        status: str,
        labels: list[str],
        shown: bool,
        message: str,
        iterations: int,
        solve_time: float,
    ) -> None:
        super().__init__(message)
        self.start, self.status, self.labels, self.shown = start, status, labels, shown
        self.message, self.iterations, self.solve_time = message, iterations, solve_time


#: IPOPT statuses that show (locally) that the knot problem has no feasible point.
_INFEASIBLE = ("Infeasible_Problem_Detected",)


def _failure_error(failures: list[_StartFailedError]) -> InfeasibleProblemError:
    """The error after every start failed: infeasibility only when a solve showed it."""
    shown = [f for f in failures if f.shown]
    f = shown[0] if shown else failures[0]
    tried = ", ".join(x.start for x in failures)
    if shown:
        return InfeasibleProblemError(f.status, f.labels, f"{f.message} (starts tried: {tried})")
    return InfeasibleProblemError(
        f.status,
        f.labels,
        f"the solver failed to converge from every start ({tried}; last status "
        f"{failures[-1].status!r}); this does not show that no trajectory holds every limit",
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


@dataclass
class _Outcome:
    """One start's final (refined, stretched) trajectory and its bookkeeping."""

    start: str
    traj: KnotTrajectory
    check: LimitCheck
    sol: NLPSolution
    tr: Transcription
    structure: GridStructure
    fractions: np.ndarray
    nlp_bounds: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    iterations: int
    solve_time: float
    build_time: float
    refinements: int
    time_scale: float
    active: tuple[list[str], dict[str, tuple[int, ...]]] | None = None

    def result(
        self,
        problem: TrajectoryProblem,
        options: PlanOptions,
        build_time: float,
        iterations: int,
        solve_time: float,
        warm_started: bool,
        bound: float | None,
        lines: dict[str, float],
        starts: list[str],
        notes: list[str],
    ) -> PlannedTrajectory:
        if self.active is None:
            active, where = refine.binding(
                self.tr, self.sol, self.nlp_bounds, options, violated=False
            )
        else:
            active, where = self.active
        stats = PlanStats(
            status=self.sol.status,
            iterations=iterations,
            solve_time=solve_time,
            build_time=build_time,
            n_knots=self.structure.n_knots,
            refinements=self.refinements,
            active_constraints=tuple(active),
            active_knots=where,
            objective=self.sol.objective,
            warm_started=warm_started,
            check=self.check,
            time_scale=self.time_scale,
            start=self.start,
            starts=tuple(starts),
            bound=bound,
            bound_ratio=None if bound is None else self.traj.duration / bound,
            line_durations=lines,
            notes=tuple(notes),
        )
        return PlannedTrajectory(
            self.traj, stats, problem, (self.structure, self.fractions, self.sol)
        )


def _run(
    problem: TrajectoryProblem,
    options: PlanOptions,
    specs: list[Any],
    grid: tuple[Transcription, GridStructure, np.ndarray],
    x0: np.ndarray,
    lam: tuple[np.ndarray, np.ndarray] | None,
    start: str,
) -> _Outcome:
    """Solve, refine and stretch from one initial point (raises :class:`_StartFailedError`)."""
    tr, structure, fractions = grid
    iterations, solve_time, refinements, build_time = 0, 0.0, 0, 0.0
    backoff: refine.Backoff = {}
    rounds_on_grid, splits = 0, 0
    last: tuple[KnotTrajectory, LimitCheck, Transcription] | None = None
    while True:
        nlp_bounds = refine.bounds(tr, problem, options, specs, backoff)
        sol = _solve(tr, problem, fractions, x0, lam, options, nlp_bounds)
        iterations += sol.iterations
        solve_time += sol.solve_time
        if not sol.success and sol.status not in _SUCCESS:
            if backoff and last is not None and last[2] is tr and _may_split(options, splits):
                # The tightened knot rows cut the knot problem off: refine the grid instead.
                traj, check, old_tr = last
                tr, structure, fractions, x0, more = _split(
                    tr, problem, structure, fractions, traj, check
                )
                build_time += more
                lam, rounds_on_grid, splits, refinements = None, 0, splits + 1, refinements + 1
                backoff = refine.carry_backoff(backoff, old_tr, tr, traj, fractions)
                continue
            if backoff:
                # Even the carried tightening is too much on this grid: solve it untightened
                # and split where that breaks.
                backoff, lam, rounds_on_grid = {}, None, options.max_refinements
                refinements += 1
                continue
            broken = [] if last is None else last[1].broken
            raise _StartFailedError(
                start,
                sol.status,
                [*broken, *refine.binding(tr, sol, nlp_bounds, options, violated=True)],
                sol.status in _INFEASIBLE,
                "no trajectory holds every limit at the knots"
                if last is None
                else "no trajectory holds every limit at the knots once the limits broken "
                "between knots are tightened",
                iterations,
                solve_time,
            )
        traj = _trajectory(tr, problem, fractions, sol)
        check = refine.verify(traj, problem, options)
        if check.ok:
            break
        last = (traj, check, tr)
        if rounds_on_grid < options.max_refinements and refine.tighten(backoff, check, traj, tr):
            rounds_on_grid += 1
            refinements += 1
            x0, lam = sol.x, (sol.lam_x, sol.lam_g)
            continue
        if not _may_split(options, splits):
            break
        old_tr = tr
        tr, structure, fractions, x0, more = _split(
            tr, problem, structure, fractions, traj, check, sol
        )
        build_time += more
        backoff = refine.carry_backoff(backoff, old_tr, tr, traj, fractions)
        lam, rounds_on_grid, splits, refinements = None, 0, splits + 1, refinements + 1
    time_scale = 1.0
    if check.ok and not problem.moving_start:
        traj, time_scale = refine.stretch_to_rate_limits(traj, check, problem.limit_set)
        if time_scale > 1.0:
            check = refine.verify(traj, problem, options)
    if not check.ok and options.strict:
        raise _StartFailedError(
            start,
            "limits_broken_between_knots",
            check.broken,
            False,
            f"the solution breaks limits between knots after {refinements} refinements "
            f"({splits} grid splits)",
            iterations,
            solve_time,
        )
    return _Outcome(
        start,
        traj,
        check,
        sol,
        tr,
        structure,
        fractions,
        nlp_bounds,
        iterations,
        solve_time,
        build_time,
        refinements,
        time_scale,
    )


def _may_split(options: PlanOptions, splits: int) -> bool:
    return options.split_intervals and splits < options.max_splits


def _split(
    tr: Transcription,
    problem: TrajectoryProblem,
    structure: GridStructure,
    fractions: np.ndarray,
    traj: KnotTrajectory,
    check: LimitCheck,
    sol: NLPSolution | None = None,
) -> tuple[Transcription, GridStructure, np.ndarray, np.ndarray, float]:
    """The finer grid where ``check`` is broken, its NLP, the resampled initial point and the
    NLP's build time."""
    new_structure, new_fractions = refine.split_grid(structure, fractions, traj, check)
    new_tr = transcription(problem.model, new_structure, problem.limit_set.items)
    mu = None if sol is None else tr.unpack(sol.x)[2]
    x0 = resample(new_tr, problem, new_fractions, traj, structure, mu)
    return new_tr, new_structure, new_fractions, x0, new_tr.take_build_time()


def _parameters(
    tr: Transcription, problem: TrajectoryProblem, fractions: np.ndarray, options: PlanOptions
) -> np.ndarray:
    """The NLP parameters: ``R_ref``, grid fractions, weights and acceleration scales."""
    a_max = float(np.max(problem.limits.acceleration))
    jerk = options.jerk_regularisation * min(1.0, JERK_REFERENCE_ACCELERATION / a_max)
    w = np.array([*problem.weights, jerk], dtype=float)
    if w[1] == 0 and w[2] == 0:
        w[1] = options.regularisation
    return np.concatenate(
        [
            problem.poses[0].rotation.reshape(-1, order="F"),
            fractions,
            w,
            problem.limits.acceleration,
        ]
    )


def _solve(
    tr: Transcription,
    problem: TrajectoryProblem,
    fractions: np.ndarray,
    x0: np.ndarray,
    lam: tuple[np.ndarray, np.ndarray] | None,
    options: PlanOptions,
    nlp_bounds: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> NLPSolution:
    p = _parameters(tr, problem, fractions, options)
    lbx, ubx = nlp_bounds[0], nlp_bounds[1]
    x0 = np.clip(x0, lbx, ubx)
    extra = tuple(sorted(options.ipopt.items()))
    if lam is None:
        return tr.solve(x0, p, nlp_bounds, ipopt=extra)
    return tr.solve(x0, p, nlp_bounds, lam[0], lam[1], ipopt=extra)


def _trajectory(
    tr: Transcription, problem: TrajectoryProblem, fractions: np.ndarray, sol: NLPSolution
) -> KnotTrajectory:
    states, durations, _ = tr.unpack(sol.x)
    st = tr.structure
    h = durations[st.interval_phase()] * fractions
    times = np.concatenate([[0.0], np.cumsum(h)])
    R = exp_so3(states[:, 3:6]) @ problem.poses[0].rotation
    # Re-orthonormalise (IPOPT's iterate is exact to rounding) and pin the fixed poses exactly.
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    p = states[:, 0:3].copy()
    twists, rates = states[:, 6:12].copy(), states[:, 12:18].copy()
    fixed = np.zeros(st.n_knots, dtype=bool)
    for j, k in enumerate(st.phase_knots):
        p[k] = problem.poses[j].position
        R[k] = problem.poses[j].rotation
        fixed[k] = True
    poses = Pose(p, R)
    if isinstance(problem.model, LowerMobility):
        poses, twists, rates = project_to_manifold(problem.model, poses, twists, rates, fixed)
    return KnotTrajectory(problem.model, times, poses, twists, rates, evaluator=tr.sampler)
