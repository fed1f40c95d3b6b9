"""Free-path trajectory optimisation of the platform (the problem statement and its driver).

``plan_trajectory`` states the problem (start, goal, waypoints, limits, margin, bounds,
objective) and validates it; :mod:`planner.trajopt.transcription` turns it into an NLP over knots of
platform pose, twist and twist rate, solved by IPOPT through CasADi. After each solve the
trajectory is sampled at ``options.check_rate`` (1 kHz by default) through the inverse kinematics
(:mod:`planner.trajectory.verification`); intervals where a limit breaks are split and the problem
is solved
again, warm-started from the last solution, so the returned trajectory holds its limits between
knots too (to ``options.check_tolerance``, relative). What is left of a rate limit's excess
(velocity, acceleration, jerk, per-foot speed and acceleration) is then removed exactly by a
uniform time scaling ``t -> k t`` of the same path (rates scale by ``1/k``, ``1/k^2``,
``1/k^3``), so those limits hold without slack; path limits (travel, margins, platform bounds)
hold to the tolerance.

Problem
-------
.. math::

    \\min_{x(\\cdot), T}\\ w_t T + w_e \\int_0^T |\\ddot q / \\ddot q_{\\max}|^2 dt
        - w_m (\\mu_{inv} + \\mu_{fwd})

subject to the platform kinematics (``dR/dt = [omega]x R``, ``dp/dt = v_P``), rest at start and
goal (zero twist), the waypoints reached in order (timing free), and at every time the motor
travel, velocity, acceleration (and optional jerk, per-foot and platform) limits, every per-limb
inverse margin ``>= max(mu_inv, margin.inverse)`` and the forward margin
``>= max(mu_fwd, margin.forward)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from screwkin.errors import InvalidInputError, ScrewkinError
from screwkin.pose import Pose, exp_so3, log_so3

from ..errors import InfeasibleProblemError, LimitViolationError
from ..limits import FootDisk, LimitSet, MotorLimits, PlatformBounds, SingularityMargin
from ..sizes import check_knots
from ..trajectory.result import KnotTrajectory
from ..trajectory.verification import LimitCheck, check_trajectory
from ._compiled import compiler
from .transcription import GridStructure, NLPSolution, Transcription, transcription

__all__ = [
    "PlanOptions",
    "PlanStats",
    "PlannedTrajectory",
    "TrajectoryProblem",
    "plan_trajectory",
]

_OBJECTIVES = ("time", "effort", "margin")
_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class PlanOptions:
    """Settings of the transcription, the solver and the between-knot check.

    Parameters
    ----------
    hessian
        ``"exact"`` (default) or ``"limited-memory"`` for IPOPT. The exact Hessian converges
        in far fewer iterations (14 against about 80 at 50 knots, Tsai-Tahmasebi,
        ``benchmarks/bench_trajopt.py``) and costs little more to build.
    check_rate
        Rate at which the solution is resampled and checked, Hz.
    check_tolerance
        Relative slack of the check (see :mod:`planner.trajectory.verification`): ``1e-3`` accepts a
        motor acceleration 0.1 % over its limit between knots.
    max_refinements
        Re-solves with the knot limits tightened where the check found a limit broken between
        knots (by the excess found there, warm-started), before the grid is split.
    split_intervals
        When the tightening rounds do not suffice, split every interval that still breaks a
        limit (more knots where broken; a new NLP) and repeat the rounds once.
    reach_margin
        Lower bound on the IK square-root argument ``cos^2 phi_i`` at the knots (dimensionless).
    regularisation
        Weight of the effort term added to a pure minimum-time objective (makes the optimum
        unique where the time does not depend on the acceleration; shifts the time by about
        this relative amount).
    jerk_regularisation
        Weight of ``int |d^3 x / dt^3|^2 dt`` of the platform (twist-rate changes; exact for the
        piecewise-constant jerk of the transcription). A small value removes the chattering of
        the minimum-time optimum on saturated arcs, which otherwise breaks limits between knots.
    max_duration
        Upper bound on each phase's duration, s.
    strict
        Raise :class:`InfeasibleProblemError` when the check still fails after the refinements
        (otherwise return the trajectory with ``stats.check`` showing the excess).
    compiled
        Compile the per-knot and per-interval Functions and their derivatives to C when a C
        compiler is found (once per model and machine, cached on disk; see
        :mod:`planner.trajopt._compiled`), which makes each IPOPT iteration several times cheaper.
        Without a compiler, or with ``False``, CasADi interprets them; results agree to
        rounding.
    ipopt
        Extra IPOPT options (names without the ``ipopt.`` prefix).
    """

    hessian: str = "exact"
    check_rate: float = 1000.0
    check_tolerance: float = 1e-3
    max_refinements: int = 4
    split_intervals: bool = True
    reach_margin: float = 0.01
    regularisation: float = 1e-3
    jerk_regularisation: float = 1e-6
    max_duration: float = 60.0
    strict: bool = True
    compiled: bool = True
    ipopt: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.hessian not in ("exact", "limited-memory"):
            raise InvalidInputError(
                "options.hessian", f"expected 'exact' or 'limited-memory', got {self.hessian!r}"
            )
        for name in ("check_rate", "max_duration"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InvalidInputError(f"options.{name}", f"must be positive, got {v!r}")
        for name in ("check_tolerance", "reach_margin", "regularisation", "jerk_regularisation"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidInputError(f"options.{name}", f"must be non-negative, got {v!r}")
        if not isinstance(self.max_refinements, int) or self.max_refinements < 0:
            raise InvalidInputError(
                "options.max_refinements",
                f"must be a non-negative integer, got {self.max_refinements!r}",
            )


@dataclass(frozen=True)
class PlanStats:
    """How the plan was found.

    Attributes
    ----------
    status
        IPOPT's return status of the last solve.
    iterations
        IPOPT iterations over all solves.
    solve_time
        Wall time in IPOPT over all solves, s (NLP construction excluded).
    build_time
        Wall time spent building NLPs in this call (zero when all were cached), s.
    n_knots
        Knots of the final grid.
    refinements
        Re-solves after the first one (limit tightenings and grid splits).
    active_constraints
        Constraint families that bind at the solution (``"qddot[2]"``, ``"inverse_margin[0]"``,
        ...), most knots first.
    active_knots
        Per active family, the knots where it binds.
    objective
        Final objective value.
    warm_started
        Whether the first solve was warm-started (primal and dual) from ``warm_start``.
    check
        The final between-knot :class:`~planner.trajectory.verification.LimitCheck`.
    time_scale
        Factor ``k >= 1`` by which the solved timing was stretched so that every rate limit
        holds exactly between knots (``1.0`` when none was exceeded).
    """

    status: str
    iterations: int
    solve_time: float
    build_time: float
    n_knots: int
    refinements: int
    active_constraints: tuple[str, ...]
    active_knots: Mapping[str, tuple[int, ...]]
    objective: float
    warm_started: bool
    check: LimitCheck
    time_scale: float = 1.0


class PlannedTrajectory(KnotTrajectory):
    """A :class:`~planner.trajectory.result.KnotTrajectory` with the planner's statistics.

    Attributes
    ----------
    stats
        :class:`PlanStats`.
    problem
        The :class:`TrajectoryProblem` solved.
    """

    def __init__(
        self, base: KnotTrajectory, stats: PlanStats, problem: TrajectoryProblem, raw: Any
    ):
        self.__dict__.update(base.__dict__)
        self.stats = stats
        self.problem = problem
        self._raw = raw


@dataclass(frozen=True)
class TrajectoryProblem:
    """The validated problem statement (no transcription or solver detail).

    Attributes
    ----------
    model
        The robot model.
    poses
        Start, waypoints and goal, in order (single numeric :class:`~screwkin.pose.Pose`).
    limits, margin, bounds
        Motor limits, singularity margin, optional platform bounds.
    weights
        ``(w_time, w_effort, w_margin)``.
    duration
        Fixed total duration (s) or ``None`` (free).
    """

    model: Any
    poses: tuple[Pose, ...]
    limits: MotorLimits
    margin: SingularityMargin
    bounds: PlatformBounds | None
    weights: tuple[float, float, float]
    duration: float | None

    @property
    def limit_set(self) -> LimitSet:
        """The problem's limits as a :class:`~planner.limits.LimitSet`."""
        return LimitSet.build(self.model, self.limits, self.margin, self.bounds)

    @property
    def n_phases(self) -> int:
        """Number of phases between consecutive poses."""
        return len(self.poses) - 1


def plan_trajectory(
    model: Any,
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
) -> PlannedTrajectory:
    """Plan a rest-to-rest motion from ``start`` to ``goal`` (through ``waypoints``).

    Parameters
    ----------
    model
        A robot model (e.g. :class:`~screwkin.manipulators.tsai_tahmasebi.model.TsaiTahmasebi`).
    start, goal
        Single numeric poses; the platform is at rest there.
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
    InvalidInputError
        On malformed arguments.
    """
    check_knots(knots)
    options = options or PlanOptions()
    problem = _state_problem(
        model, start, goal, limits, margin, waypoints, objective, duration, bounds
    )
    _check_fixed_poses(problem, options)
    structure = _structure(problem, options, _initial_knots(knots, problem.n_phases))
    fractions = _uniform_fractions(structure)
    tr = transcription(model, structure)
    build_time = tr.take_build_time()
    x0, lam = _initial_point(tr, problem, fractions, warm_start, options)
    iterations, solve_time, refinements = 0, 0.0, 0
    warm_started = lam is not None
    backoff: dict[str, np.ndarray] = {}
    rounds_on_grid, split = 0, False

    def verify(trajectory: KnotTrajectory) -> LimitCheck:
        return check_trajectory(
            trajectory,
            problem.limits,
            problem.margin,
            problem.bounds,
            options.check_rate,
            options.check_tolerance,
        )

    while True:
        sol = _solve(tr, problem, fractions, x0, lam, options, backoff)
        iterations += sol.iterations
        solve_time += sol.solve_time
        if not sol.success and sol.status not in _SUCCESS:
            raise InfeasibleProblemError(
                sol.status,
                _binding(tr, problem, fractions, sol, options, backoff, violated=True),
                "no trajectory holds every limit at the knots",
            )
        traj = _trajectory(tr, problem, fractions, sol)
        check = verify(traj)
        if check.ok:
            break
        if rounds_on_grid < options.max_refinements and _tighten(backoff, check, traj, tr):
            rounds_on_grid += 1
            refinements += 1
            x0, lam = sol.x, (sol.lam_x, sol.lam_g)
            continue
        if split or not options.split_intervals:
            break
        structure, fractions = _refine(structure, fractions, traj, check)
        new_tr = transcription(model, structure)
        build_time += new_tr.take_build_time()
        x0 = _resample(new_tr, problem, fractions, traj, tr.structure, tr.unpack(sol.x)[2])
        tr, lam, backoff = new_tr, None, {}
        rounds_on_grid, split = 0, True
        refinements += 1
    time_scale = 1.0
    if check.ok:
        traj, time_scale = _stretch_to_rate_limits(traj, check)
        if time_scale > 1.0:
            check = verify(traj)
    if not check.ok and options.strict:
        raise InfeasibleProblemError(
            "limits_broken_between_knots",
            check.broken,
            f"the solution breaks limits between knots after {refinements} grid refinements",
        )
    active, where = _binding(tr, problem, fractions, sol, options, backoff, violated=False)
    stats = PlanStats(
        status=sol.status,
        iterations=iterations,
        solve_time=solve_time,
        build_time=build_time,
        n_knots=structure.n_knots,
        refinements=refinements,
        active_constraints=tuple(active),
        active_knots=where,
        objective=sol.objective,
        warm_started=warm_started,
        check=check,
        time_scale=time_scale,
    )
    return PlannedTrajectory(traj, stats, problem, (structure, fractions, sol))


# -- the problem statement ------------------------------------------------------------------------


def _single_pose(pose: Any, name: str) -> Pose:
    if not isinstance(pose, Pose) or pose.is_symbolic or pose.batch_shape != ():
        raise InvalidInputError(name, "expected a single numeric screwkin.Pose")
    return pose


def _weights(objective: str | Mapping[str, float]) -> tuple[float, float, float]:
    if isinstance(objective, str):
        if objective not in _OBJECTIVES:
            raise InvalidInputError(
                "objective",
                f"expected one of {_OBJECTIVES} or a mapping of weights, got {objective!r}",
            )
        spec = {objective: 1.0}
    elif isinstance(objective, Mapping):
        unknown = set(objective) - set(_OBJECTIVES)
        if unknown:
            raise InvalidInputError(
                "objective", f"unknown terms {sorted(unknown)}; use {list(_OBJECTIVES)}"
            )
        spec = dict(objective)
    else:
        raise InvalidInputError("objective", f"expected a string or a mapping, got {objective!r}")
    w = tuple(float(spec.get(name, 0.0)) for name in _OBJECTIVES)
    if not all(np.isfinite(v) and v >= 0 for v in w) or sum(w) == 0:
        raise InvalidInputError("objective", f"weights must be non-negative, not all zero: {w}")
    return w  # type: ignore[return-value]


def _state_problem(
    model, start, goal, limits, margin, waypoints, objective, duration, bounds
) -> TrajectoryProblem:
    poses = (
        _single_pose(start, "start"),
        *[_single_pose(w, f"waypoints[{i}]") for i, w in enumerate(waypoints)],
        _single_pose(goal, "goal"),
    )
    if not isinstance(limits, MotorLimits):
        raise InvalidInputError("limits", "expected a planner.MotorLimits")
    limits = limits.bind(model)
    margin = SingularityMargin() if margin is None else margin
    if not isinstance(margin, SingularityMargin):
        raise InvalidInputError("margin", "expected a planner.SingularityMargin")
    if bounds is not None and not isinstance(bounds, PlatformBounds):
        raise InvalidInputError("bounds", "expected a planner.PlatformBounds or None")
    w = _weights(objective)
    if duration is not None:
        if not (np.isfinite(duration) and duration > 0):
            raise InvalidInputError("duration", f"must be a positive number of s, got {duration!r}")
        duration = float(duration)
    elif w[0] == 0:
        raise InvalidInputError(
            "duration",
            "an objective without a time term needs a fixed duration (s); pass duration=... or "
            "add a 'time' weight",
        )
    for k in range(len(poses) - 1):
        if np.allclose(poses[k].position, poses[k + 1].position, atol=1e-9) and np.allclose(
            poses[k].rotation, poses[k + 1].rotation, atol=1e-9
        ):
            raise InvalidInputError(
                "goal" if k == len(poses) - 2 else f"waypoints[{k}]",
                "coincides with the previous pose; drop it (there is nothing to plan)",
            )
    return TrajectoryProblem(model, poses, limits, margin, bounds, w, duration)


def _describe(k: int, n: int) -> str:
    return "start" if k == 0 else "goal" if k == n - 1 else f"waypoint {k - 1}"


def _check_fixed_poses(problem: TrajectoryProblem, options: PlanOptions) -> None:
    """Raise :class:`LimitViolationError` if a given pose already breaks a limit
    (:meth:`planner.limits.LimitSet.pose_violations`)."""
    n = len(problem.poses)
    for k, pose in enumerate(problem.poses):
        what = _describe(k, n)
        try:
            bad = problem.limit_set.pose_violations(pose)
        except ScrewkinError as exc:
            raise LimitViolationError(what, [f"unreachable: {exc}"]) from exc
        if bad:
            raise LimitViolationError(what, bad)


def _initial_knots(knots: int, n_phases: int) -> int:
    if not isinstance(knots, (int, np.integer)) or knots < 3 * n_phases + 1:
        raise InvalidInputError(
            "knots", f"need an integer >= {3 * n_phases + 1} for {n_phases} phase(s), got {knots!r}"
        )
    return int(knots)


def _structure(problem: TrajectoryProblem, options: PlanOptions, n_knots: int) -> GridStructure:
    n_ph = problem.n_phases
    phase_knots = tuple(round(j * (n_knots - 1) / n_ph) for j in range(n_ph + 1))
    lim, b = problem.limits, problem.bounds
    regions: tuple[tuple, ...] = ()
    if lim.foot_regions is not None:
        regions = tuple(
            ("disk", float(r.center[0]), float(r.center[1]), float(r.radius))
            if isinstance(r, FootDisk)
            else ("polygon", *map(float, r.A.reshape(-1)), *map(float, r.b))
            for r in lim.foot_regions
        )
    return GridStructure(
        n_knots=n_knots,
        phase_knots=phase_knots,
        jerk=lim.jerk is not None,
        foot_speed=lim.foot_speed is not None,
        foot_acceleration=lim.foot_acceleration is not None,
        tilt=b is not None and b.tilt_max < np.pi,
        cone=b is not None and b.spherical_cone is not None,
        foot_regions=regions,
        hessian=options.hessian,
        compiled=bool(options.compiled) and compiler() is not None,
    )


def _uniform_fractions(structure: GridStructure) -> np.ndarray:
    f = np.empty(structure.n_knots - 1)
    pk = structure.phase_knots
    for j in range(structure.n_phases):
        f[pk[j] : pk[j + 1]] = 1.0 / (pk[j + 1] - pk[j])
    return f


# -- bounds and parameters ------------------------------------------------------------------------


def _rotvec(problem: TrajectoryProblem, pose: Pose) -> np.ndarray:
    return log_so3(pose.rotation @ problem.poses[0].rotation.T)


def _parameters(tr: Transcription, problem: TrajectoryProblem, fractions, options) -> np.ndarray:
    w = np.array([*problem.weights, options.jerk_regularisation], dtype=float)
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


def _bounds(
    tr: Transcription,
    problem: TrajectoryProblem,
    options: PlanOptions,
    backoff: Mapping[str, np.ndarray] | None = None,
):
    st = tr.structure
    N = st.n_knots
    lbx = np.full(tr.n_x, -np.inf)
    ubx = np.full(tr.n_x, np.inf)
    for k in range(N):
        r = tr.state_index(k, slice(3, 6))
        lbx[r], ubx[r] = -0.99 * np.pi, 0.99 * np.pi
        if problem.bounds is not None:
            z = tr.state_index(k, slice(2, 3))
            lbx[z], ubx[z] = problem.bounds.z_min, problem.bounds.z_max
    for j, k in enumerate(st.phase_knots):
        pose = problem.poses[j]
        ip, ir = tr.state_index(k, slice(0, 3)), tr.state_index(k, slice(3, 6))
        lbx[ip] = ubx[ip] = pose.position
        lbx[ir] = ubx[ir] = _rotvec(problem, pose)
    for k in (0, N - 1):
        ixi = tr.state_index(k, slice(6, 12))
        lbx[ixi] = ubx[ixi] = 0.0
    it = tr.time_index
    lbx[it], ubx[it] = 1e-3, options.max_duration
    im = tr.margin_index
    mg = np.array([problem.margin.inverse, problem.margin.forward])
    lbx[im] = mg
    ubx[im] = 1.0 if problem.weights[2] > 0 else mg

    lbg = np.full(tr.n_g, -np.inf)
    ubg = np.full(tr.n_g, np.inf)
    lim = problem.limits
    fam = tr.rows.families

    backoff = backoff or {}

    def scale(name: str) -> np.ndarray:
        """Per-row tightening factors ``s <= 1`` of a family (ones if none)."""
        if name not in backoff:
            return np.ones(fam[name].shape)
        return backoff[name][tr.rows.knots[name]]

    def set_rows(name: str, lo: Any, hi: Any) -> None:
        if name not in fam:
            return
        lo = np.broadcast_to(lo, fam[name].shape).astype(float)
        hi = np.broadcast_to(hi, fam[name].shape).astype(float)
        s = scale(name)
        if name in ("inverse_margin", "forward_margin"):
            m = problem.margin.inverse if name == "inverse_margin" else problem.margin.forward
            lo = lo + m * (1 / s - 1)
        elif name == "q":
            span = np.where(np.isfinite(hi - lo), hi - lo, 1e-3)
            lo, hi = lo + (1 - s) * span, hi - (1 - s) * span
        elif name in ("foot_speed", "foot_acceleration"):
            hi = hi * s**2
        elif name in ("qdot", "qddot", "jerk"):
            lo, hi = lo * s, hi * s
        lbg[fam[name]] = lo
        ubg[fam[name]] = hi

    for name in ("dynamics_twist", "dynamics_position", "dynamics_rotation"):
        set_rows(name, 0.0, 0.0)
    set_rows("q", lim.lower, lim.upper)
    set_rows("qdot", -lim.velocity, lim.velocity)
    set_rows("qddot", -lim.acceleration, lim.acceleration)
    set_rows("inverse_margin", 0.0, np.inf)
    set_rows("forward_margin", 0.0, np.inf)
    set_rows("reach", options.reach_margin, np.inf)
    if lim.jerk is not None:
        set_rows("jerk", -lim.jerk, lim.jerk)
    if lim.foot_speed is not None:
        set_rows("foot_speed", -np.inf, lim.foot_speed**2)
    if lim.foot_acceleration is not None:
        set_rows("foot_acceleration", -np.inf, lim.foot_acceleration**2)
    if lim.foot_regions is not None:
        for i, region in enumerate(lim.foot_regions):
            set_rows(f"foot_region[{i}]", -np.inf, 1.0 if isinstance(region, FootDisk) else 0.0)
    if problem.bounds is not None:
        set_rows("tilt", np.cos(problem.bounds.tilt_max), np.inf)
        if problem.bounds.spherical_cone is not None:
            set_rows("cone", np.cos(problem.bounds.spherical_cone), np.inf)
    if problem.duration is not None:
        set_rows("duration", problem.duration, problem.duration)
    return lbx, ubx, lbg, ubg


def _solve(tr, problem, fractions, x0, lam, options, backoff) -> NLPSolution:
    bounds = _bounds(tr, problem, options, backoff)
    p = _parameters(tr, problem, fractions, options)
    lbx, ubx = bounds[0], bounds[1]
    x0 = np.clip(x0, lbx, ubx)
    extra = tuple(sorted(options.ipopt.items()))
    if lam is None:
        return tr.solve(x0, p, bounds, ipopt=extra)
    return tr.solve(x0, p, bounds, lam[0], lam[1], ipopt=extra)


# -- initial guess --------------------------------------------------------------------------------


def _min_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``s, ds/dtau, d2s/dtau2`` of ``10 tau^3 - 15 tau^4 + 6 tau^5``."""
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


def _segment_duration(problem: TrajectoryProblem, a: Pose, b: Pose) -> float:
    """Shortest duration of the min-jerk straight segment ``a -> b`` that holds the limits."""
    model, lim = problem.model, problem.limits
    tau = np.linspace(0.0, 1.0, 201)
    s, _, _ = _min_jerk(tau)
    delta = log_so3(b.rotation @ a.rotation.T)
    poses = Pose(
        a.position + s[:, None] * (b.position - a.position),
        exp_so3(s[:, None] * delta) @ a.rotation,
    )
    try:
        q = np.asarray(model.inverse_kinematics(poses), dtype=float)
    except ScrewkinError:
        span = np.linalg.norm(b.position - a.position) + 0.1 * np.linalg.norm(delta)
        return float(max(2.0 * span / lim.velocity.min(), 0.1))
    dq = np.gradient(q, tau, axis=0, edge_order=2)
    ddq = np.gradient(dq, tau, axis=0, edge_order=2)
    T = np.max(np.abs(dq).max(axis=0) / lim.velocity)
    T = max(T, np.sqrt(np.max(np.abs(ddq).max(axis=0) / lim.acceleration)))
    if lim.jerk is not None:
        dddq = np.gradient(ddq, tau, axis=0, edge_order=2)
        T = max(T, np.cbrt(np.max(np.abs(dddq).max(axis=0) / lim.jerk)))
    n_feet = q.shape[1] // 2
    if lim.foot_speed is not None:
        sp = np.linalg.norm(dq.reshape(-1, n_feet, 2), axis=-1).max(axis=0)
        T = max(T, np.max(sp / lim.foot_speed))
    if lim.foot_acceleration is not None:
        ac = np.linalg.norm(ddq.reshape(-1, n_feet, 2), axis=-1).max(axis=0)
        T = max(T, np.sqrt(np.max(ac / lim.foot_acceleration)))
    return float(max(1.1 * T, 1e-2))


def _straight_guess(tr: Transcription, problem: TrajectoryProblem, fractions: np.ndarray):
    """Rest-to-rest min-jerk straight segments between consecutive poses (stops at waypoints)."""
    st = tr.structure
    states = np.zeros((st.n_knots, 18))
    durations = np.array(
        [
            _segment_duration(problem, problem.poses[j], problem.poses[j + 1])
            for j in range(st.n_phases)
        ]
    )
    if problem.duration is not None:
        durations *= problem.duration / durations.sum()
    R0 = problem.poses[0].rotation
    for j in range(st.n_phases):
        a, b = problem.poses[j], problem.poses[j + 1]
        T = durations[j]
        k0, k1 = st.phase_knots[j], st.phase_knots[j + 1]
        tau = np.concatenate([[0.0], np.cumsum(fractions[k0:k1])])
        tau[-1] = 1.0
        s, ds, dds = _min_jerk(tau)
        delta = log_so3(b.rotation @ a.rotation.T)
        dp = b.position - a.position
        R = exp_so3(s[:, None] * delta) @ a.rotation
        rows = slice(k0, k1 + 1)
        states[rows, 0:3] = a.position + s[:, None] * dp
        states[rows, 3:6] = log_so3(R @ R0.T)
        direction = np.concatenate([delta, dp])
        states[rows, 6:12] = (ds / T)[:, None] * direction
        states[rows, 12:18] = (dds / T**2)[:, None] * direction
    mu = np.array([problem.margin.inverse, problem.margin.forward])
    return tr.pack(states, durations, mu)


def _initial_point(tr, problem, fractions, warm_start, options):
    if warm_start is None:
        return _straight_guess(tr, problem, fractions), None
    if not isinstance(warm_start, PlannedTrajectory):
        raise InvalidInputError("warm_start", "expected a previous result of plan_trajectory")
    structure, old_fractions, sol = warm_start._raw
    old = warm_start.problem
    same = (
        structure == tr.structure
        and np.allclose(old_fractions, fractions)
        and warm_start.model is problem.model
        and len(old.poses) == len(problem.poses)
    )
    if not same:
        return _resample(tr, problem, fractions, warm_start, structure, None), None
    states, durations, mu = tr.unpack(sol.x)
    states = states.copy()
    # Move the old solution towards the new fixed poses: each phase's displacement of its end
    # poses is blended linearly in time.
    st = tr.structure
    for j in range(st.n_phases):
        k0, k1 = st.phase_knots[j], st.phase_knots[j + 1]
        tau = np.concatenate([[0.0], np.cumsum(fractions[k0:k1])])
        tau[-1] = 1.0
        d0p = problem.poses[j].position - old.poses[j].position
        d1p = problem.poses[j + 1].position - old.poses[j + 1].position
        d0r = _rotvec(problem, problem.poses[j]) - _rotvec(old, old.poses[j])
        d1r = _rotvec(problem, problem.poses[j + 1]) - _rotvec(old, old.poses[j + 1])
        states[k0 : k1 + 1, 0:3] += (1 - tau)[:, None] * d0p + tau[:, None] * d1p
        states[k0 : k1 + 1, 3:6] += (1 - tau)[:, None] * d0r + tau[:, None] * d1r
    x0 = tr.pack(states, durations, mu)
    return x0, (sol.lam_x, sol.lam_g)


def _resample(tr, problem, fractions, traj, old_struct, mu) -> np.ndarray:
    """Initial point on a new grid from a trajectory (its durations scaled per phase)."""
    st = tr.structure
    old_times = traj.knot_times
    T_total = traj.duration
    scale = problem.duration / T_total if problem.duration is not None else 1.0
    durations = np.empty(st.n_phases)
    if old_struct.n_phases == st.n_phases:
        pk = old_struct.phase_knots
        durations[:] = [old_times[pk[j + 1]] - old_times[pk[j]] for j in range(st.n_phases)]
    else:
        durations[:] = T_total / st.n_phases
    times = []
    start = 0.0
    for j in range(st.n_phases):
        k0, k1 = st.phase_knots[j], st.phase_knots[j + 1]
        tau = np.concatenate([[0.0], np.cumsum(fractions[k0:k1])])
        local = start + durations[j] * tau
        times.append(local if j == 0 else local[1:])
        start += durations[j]
    t = np.clip(np.concatenate(times), 0.0, T_total)
    poses = traj.pose_at(t)
    states = np.zeros((st.n_knots, 18))
    states[:, 0:3] = poses.position
    states[:, 3:6] = log_so3(poses.rotation @ problem.poses[0].rotation.T)
    states[:, 6:12] = traj.twist_at(t) / scale
    states[:, 12:18] = traj.twist_rate_at(t) / scale**2
    if mu is None:
        mu = np.array([problem.margin.inverse, problem.margin.forward])
    return tr.pack(states, durations * scale, mu)


# -- results --------------------------------------------------------------------------------------


def _trajectory(tr, problem, fractions, sol) -> KnotTrajectory:
    states, durations, _ = tr.unpack(sol.x)
    st = tr.structure
    h = durations[st.interval_phase()] * fractions
    times = np.concatenate([[0.0], np.cumsum(h)])
    R = exp_so3(states[:, 3:6]) @ problem.poses[0].rotation
    # Re-orthonormalise (IPOPT's iterate is exact to rounding) and pin the fixed poses exactly.
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    p = states[:, 0:3].copy()
    for j, k in enumerate(st.phase_knots):
        p[k] = problem.poses[j].position
        R[k] = problem.poses[j].rotation
    return KnotTrajectory(problem.model, times, Pose(p, R), states[:, 6:12], states[:, 12:18])


_TIGHTENED = ("q", "qdot", "qddot", "jerk", "foot_speed", "foot_acceleration")

#: NLP row family of each checker label stem.
_NLP_FAMILY = {
    "travel": "q",
    "velocity": "qdot",
    "acceleration": "qddot",
    "jerk": "jerk",
    "foot_speed": "foot_speed",
    "foot_acceleration": "foot_acceleration",
    "inverse_margin": "inverse_margin",
    "forward_margin": "forward_margin",
}

#: Rate-limit families and the power of the time scale ``k`` that divides them.
_RATE_ORDER = {"velocity": 1, "foot_speed": 1, "acceleration": 2, "foot_acceleration": 2, "jerk": 3}


def _stretch_to_rate_limits(
    traj: KnotTrajectory, check: LimitCheck
) -> tuple[KnotTrajectory, float]:
    """The same path timed ``k`` times slower, with ``k`` the least that clears every rate limit.

    A family of order ``r`` whose relative excess can reach ``e`` needs ``k^r >= 1 + e``. ``e``
    is the largest sampled excess plus the chord bound ``max|Delta^2 e_i| / 8`` on how much a
    smooth function can rise between samples (its second difference over one sample step), so
    the limit holds between the samples too. The knot times scale by ``k``, twists by ``1/k``
    and twist rates by ``1/k^2``; the Hermite segments are written in normalised time, so the
    path is unchanged point for point.
    """
    k = 1.0
    for label, series in check.excess.items():
        order = _RATE_ORDER.get(label.split("[", 1)[0])
        if order is None or len(series) < 3:
            continue
        e = float(series.max()) + float(np.abs(np.diff(series, 2)).max()) / 8
        if e > 0:
            k = max(k, (1.0 + e) ** (1.0 / order))
    if k == 1.0:
        return traj, 1.0
    rates = None if traj.knot_twist_rates is None else traj.knot_twist_rates / k**2
    stretched = KnotTrajectory(
        traj.model, traj.knot_times * k, traj.knot_poses, traj.knot_twists / k, rates
    )
    return stretched, k


def _tighten(backoff: dict[str, np.ndarray], check: LimitCheck, traj, tr) -> bool:
    """Tighten the knot limits around every interval where the check found an excess.

    The limit of the broken family at the interval's two knots is divided by
    ``1 + excess + tolerance``. Returns False when nothing could be tightened (a broken family
    that has no knot rows, e.g. the platform height).
    """
    kt = traj.knot_times
    N = len(kt)
    tol = check.tolerance
    changed = False
    for label, excess in check.excess.items():
        if excess.max() <= tol:
            continue
        stem, _, comp = label.partition("[")
        j = int(comp[:-1]) if comp else 0
        name = _NLP_FAMILY.get(stem, stem)
        if name not in (*_TIGHTENED, "inverse_margin", "forward_margin"):
            return False
        if name not in tr.rows.families:
            return False
        size = tr.rows.families[name].shape[1]
        arr = backoff.setdefault(name, np.ones((N, size)))
        bad = excess > tol
        k = np.clip(np.searchsorted(kt, check.times[bad], side="right") - 1, 0, N - 2)
        for kk in np.unique(k):
            e = float(excess[bad][k == kk].max())
            knots = (kk,) if name == "jerk" else (kk, kk + 1)
            for kn in knots:
                arr[kn, j] /= 1 + e + tol
        changed = True
    return changed


def _refine(structure, fractions, traj, check):
    """Split every interval that holds a sample breaking a limit; return the new grid."""
    bad_t = check.times[check.worst > check.tolerance]
    kt = traj.knot_times
    bad = np.unique(np.clip(np.searchsorted(kt, bad_t, side="right") - 1, 0, len(kt) - 2))
    new_f: list[float] = []
    phase_knots = [0]
    pk = structure.phase_knots
    for j in range(structure.n_phases):
        for k in range(pk[j], pk[j + 1]):
            if k in bad:
                new_f += [fractions[k] / 2, fractions[k] / 2]
            else:
                new_f.append(fractions[k])
        phase_knots.append(len(new_f))
    new_structure = replace(structure, n_knots=len(new_f) + 1, phase_knots=tuple(phase_knots))
    return new_structure, np.array(new_f)


def _binding(tr, problem, fractions, sol, options, backoff, violated: bool):
    """Names of the constraint rows that bind (or, with ``violated``, are broken) at ``sol``."""
    _, _, lbg, ubg = _bounds(tr, problem, options, backoff)
    g = sol.g
    scale = 1.0 + np.maximum(
        np.where(np.isfinite(lbg), np.abs(lbg), 0), np.where(np.isfinite(ubg), np.abs(ubg), 0)
    )
    excess = np.maximum(lbg - g, g - ubg) / scale
    gap = np.minimum(np.abs(g - lbg), np.abs(ubg - g)) / scale
    per_family: dict[str, tuple[float, set[int]]] = {}
    for name, idx in tr.rows.families.items():
        equality = name.startswith("dynamics") or name == "duration"
        knots = tr.rows.knots[name]
        for comp in range(idx.shape[1]):
            rows = idx[:, comp]
            label = name if idx.shape[1] == 1 else f"{name}[{comp}]"
            if violated:
                hit = excess[rows] > 1e-6
                score = float(excess[rows].max(initial=0.0))
            else:
                if equality:
                    continue
                hit = (gap[rows] < 1e-6) & (np.abs(sol.lam_g[rows]) > 1e-9)
                score = float(np.abs(sol.lam_g[rows][hit]).sum())
            if np.any(hit):
                per_family[label] = (score, {int(k) for k in knots[hit]})
    order = sorted(per_family, key=lambda k: (-per_family[k][0], k))
    if violated:
        if sol.x[tr.time_index].max() >= options.max_duration * (1 - 1e-6):
            order.append("max_duration")
        return order
    where = {k: tuple(sorted(per_family[k][1])) for k in order}
    order = sorted(order, key=lambda k: -len(where[k]))
    return order, where
