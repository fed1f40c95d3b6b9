"""The free-path problem statement: options, the validated problem, its grid structure.

:func:`state_problem` validates the arguments of :func:`~planner.trajopt.plan.plan_trajectory`
(errors: :class:`~planner.errors.InvalidArgumentError`), builds the problem's
:class:`~planner.limits.LimitSet` for the planner (the user's limits plus the model's own rows,
:mod:`planner.trajopt.model_rows`; a limit the model cannot hold is refused by name with
:class:`~planner.errors.UnsupportedLimitError`) and :func:`check_fixed_poses` checks the start,
the waypoints and the goal against it (for a lower-mobility robot: on its motion manifold).
:func:`grid_structure` gives the NLP's shape, whose cache key holds the structural signature of
the limits' rows.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from screwkin.errors import ScrewkinError
from screwkin.manipulators.base import LowerMobility, ParallelManipulator
from screwkin.pose import Pose, log_so3

from ..errors import InvalidArgumentError, LimitViolationError
from ..limits import LimitSet, MotorLimits, PlatformBounds, SingularityMargin
from ..limits.force import Dynamics
from ..limits.nlp_rows import KnotRows, signature
from ..trajectory.result import TrajectorySample, motor_rates
from ._compiled import compiler
from .model_rows import _manifold_function as manifold_function
from .model_rows import model_rows
from .transcription import GridStructure, row_specs

__all__ = [
    "OBJECTIVES",
    "PlanOptions",
    "TrajectoryProblem",
    "check_fixed_poses",
    "check_start_state",
    "grid_structure",
    "initial_knots",
    "rotvec",
    "state_problem",
    "uniform_fractions",
]

OBJECTIVES = ("time", "effort", "margin")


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
        Re-solves per grid with the knot rows tightened where the check found a limit broken
        between knots (by the excess found there, each limit by its own rule,
        :mod:`planner.limits.nlp_rows`; warm-started), before the grid is split.
    split_intervals
        When the tightening rounds do not suffice, split every interval that still breaks a
        limit (more knots where broken; a new NLP) and repeat the rounds.
    max_splits
        Most grid splits (each followed by up to ``max_refinements`` tightening rounds).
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
        Applied as given up to motor accelerations of
        :data:`~planner.trajopt.solve.JERK_REFERENCE_ACCELERATION`, scaled down in proportion
        above (the term grows with the accelerations used and would otherwise cost duration).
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
    line_starts
        For a rest-to-rest phase (no waypoints, free duration): time the straight pose path and
        the straight motor-space line by TOPP (:mod:`planner.trajopt.starts`); without a warm
        start, when the plan from the min-jerk guess is slower than the faster of them by more
        than ``regularisation`` (relative; the shift of the regularised optimum), solve again
        from each of them and keep the fastest plan. With a pure minimum-time objective and
        without ``smooth_ends`` a line that is still faster than every solution and holds
        every limit on the dense check, stretched to hold the rates exactly, is returned
        itself. When margins or platform bounds block both
        lines and the plan is more than 0.2 % above the bang-bang bound, the lifted detours of
        :func:`~planner.trajopt.starts.detour_lines` are tried as starts too.
    """

    hessian: str = "exact"
    check_rate: float = 1000.0
    check_tolerance: float = 1e-3
    max_refinements: int = 4
    split_intervals: bool = True
    max_splits: int = 3
    reach_margin: float = 0.01
    regularisation: float = 1e-3
    jerk_regularisation: float = 1e-6
    max_duration: float = 60.0
    strict: bool = True
    compiled: bool = True
    ipopt: Mapping[str, Any] = field(default_factory=dict)
    line_starts: bool = True

    def __post_init__(self) -> None:
        if self.hessian not in ("exact", "limited-memory"):
            raise InvalidArgumentError(
                "options.hessian", f"expected 'exact' or 'limited-memory', got {self.hessian!r}"
            )
        for name in ("check_rate", "max_duration"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InvalidArgumentError(f"options.{name}", f"must be positive, got {v!r}")
        for name in ("check_tolerance", "reach_margin", "regularisation", "jerk_regularisation"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidArgumentError(f"options.{name}", f"must be non-negative, got {v!r}")
        for name in ("max_refinements", "max_splits"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise InvalidArgumentError(
                    f"options.{name}", f"must be a non-negative integer, got {v!r}"
                )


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
        Motor limits (bound to the model), singularity margin, optional platform bounds.
    weights
        ``(w_time, w_effort, w_margin)``.
    duration
        Fixed total duration (s) or ``None`` (free).
    limit_set
        Every limit of the problem (:class:`~planner.limits.LimitSet`): the user's and the
        model's own (:func:`~planner.trajopt.model_rows.model_rows`), checked for support by the
        planner.
    start_twist
        Platform twist ``[omega; v_P]`` at the start, ``(6,)`` rad/s and m/s (zeros: at rest).
    start_twist_rate
        Twist rate at the start, ``(6,)`` rad/s^2 and m/s^2, or ``None`` (free; zero with
        ``smooth_ends``).
    smooth_ends
        Zero twist rate at the goal, and at the start unless ``start_twist_rate`` gives it.
    """

    model: ParallelManipulator
    poses: tuple[Pose, ...]
    limits: MotorLimits
    margin: SingularityMargin
    bounds: PlatformBounds | None
    weights: tuple[float, float, float]
    duration: float | None
    limit_set: LimitSet = field(repr=False, compare=False, default=None)  # type: ignore[assignment]
    start_twist: np.ndarray = field(default_factory=lambda: np.zeros(6), compare=False)
    start_twist_rate: np.ndarray | None = field(default=None, compare=False)
    smooth_ends: bool = False

    @property
    def moving_start(self) -> bool:
        """True when the start is not at rest (a twist or twist rate other than zero)."""
        rate = self.start_twist_rate
        return bool(np.any(self.start_twist != 0) or (rate is not None and np.any(rate != 0)))

    @cached_property
    def start_sample(self) -> TrajectorySample:
        """The start state as a one-sample :class:`~planner.trajectory.result.TrajectorySample`
        (motor coordinates, velocities ``M xi_0`` and accelerations, margins; the twist rate
        zero where it is free), computed once per problem."""
        model, pose = self.model, self.poses[0]
        xi = self.start_twist
        rate = self.fixed_start_rate
        a0 = np.zeros(6) if rate is None else rate
        batch = Pose(pose.position[None], pose.rotation[None])
        q = np.asarray(model.inverse_kinematics(batch), dtype=float).reshape(1, -1)
        qdot, qddot = motor_rates(model, batch, xi[None], a0[None])
        inv = np.asarray(model.inverse_margins(batch), dtype=float).reshape(1, -1)
        fwd = np.asarray(model.forward_margin(batch), dtype=float).reshape(1)
        return TrajectorySample(np.zeros(1), batch, q, qdot, qddot, xi[None], inv, fwd, a0[None])

    @cached_property
    def start_motors(self) -> tuple[np.ndarray, np.ndarray]:
        """Motor coordinates and velocities ``qdot_0 = J_q^-1 J_x xi_0`` at the start, m and
        m/s (one Jacobian evaluation; computed once per problem)."""
        pose = self.poses[0]
        q = np.asarray(self.model.inverse_kinematics(pose), dtype=float).reshape(-1)
        if not self.moving_start:
            return q, np.zeros_like(q)
        Jx, Jq = (np.asarray(J, dtype=float) for J in self.model.jacobians(pose))
        return q, np.linalg.solve(Jq, Jx @ self.start_twist)

    @property
    def fixed_start_rate(self) -> np.ndarray | None:
        """The twist rate the first knot is fixed to, or ``None`` when it is free."""
        if self.start_twist_rate is not None:
            return self.start_twist_rate
        return np.zeros(6) if self.smooth_ends else None

    def __post_init__(self) -> None:
        if self.limit_set is None:
            built = LimitSet.build(
                self.model, self.limits, self.margin, self.bounds, formulation="plan"
            )
            object.__setattr__(self, "limit_set", built)

    @cached_property
    def _rows(self) -> list[KnotRows]:
        key = (id(self.limit_set), self.n_phases)
        hit = _ROWS.get(key)
        if hit is not None and hit[0] is self.limit_set:
            return hit[1]
        rows = row_specs(self.model, self.limit_set.items, self.n_phases)
        _ROWS[key] = (self.limit_set, rows)
        while len(_ROWS) > ROWS_CACHE_SIZE:
            del _ROWS[next(iter(_ROWS))]
        return rows

    def rows(self) -> list[KnotRows]:
        """The limits' NLP row blocks (bounds, rules, labels; probe expressions)."""
        return self._rows

    @property
    def n_phases(self) -> int:
        """Number of phases between consecutive poses."""
        return len(self.poses) - 1


#: Row specifications kept per LimitSet and phase count (problems that share a LimitSet, such as
#: a plan and its replans, share them); the oldest is dropped beyond this.
ROWS_CACHE_SIZE = 32

_ROWS: dict[tuple[int, int], tuple[LimitSet, list[KnotRows]]] = {}


def _single_pose(pose: Any, name: str) -> Pose:
    if not isinstance(pose, Pose) or pose.is_symbolic or pose.batch_shape != ():
        raise InvalidArgumentError(name, "expected a single numeric screwkin.Pose")
    return pose


def _weights(objective: str | Mapping[str, float]) -> tuple[float, float, float]:
    if isinstance(objective, str):
        if objective not in OBJECTIVES:
            raise InvalidArgumentError(
                "objective",
                f"expected one of {OBJECTIVES} or a mapping of weights, got {objective!r}",
            )
        spec = {objective: 1.0}
    elif isinstance(objective, Mapping):
        unknown = set(objective) - set(OBJECTIVES)
        if unknown:
            raise InvalidArgumentError(
                "objective", f"unknown terms {sorted(unknown)}; use {list(OBJECTIVES)}"
            )
        spec = dict(objective)
    else:
        raise InvalidArgumentError(
            "objective", f"expected a string or a mapping, got {objective!r}"
        )
    w = tuple(float(spec.get(name, 0.0)) for name in OBJECTIVES)
    if not all(np.isfinite(v) and v >= 0 for v in w) or sum(w) == 0:
        raise InvalidArgumentError("objective", f"weights must be non-negative, not all zero: {w}")
    return w  # type: ignore[return-value]


def state_problem(
    model: ParallelManipulator,
    start: Pose,
    goal: Pose,
    limits: MotorLimits,
    margin: SingularityMargin | None,
    waypoints: Any,
    objective: str | Mapping[str, float],
    duration: float | None,
    bounds: PlatformBounds | None,
    options: PlanOptions | None = None,
    dynamics: Dynamics | None = None,
    *,
    start_twist: Any = None,
    start_twist_rate: Any = None,
    smooth_ends: bool = False,
    limit_set: LimitSet | None = None,
) -> TrajectoryProblem:
    """The validated :class:`TrajectoryProblem` (see
    :func:`~planner.trajopt.plan.plan_trajectory` for the arguments; ``dynamics`` is its
    ``inertia=``, ``gravity=`` and ``carriage_mass=``, :func:`planner.limits.force.dynamics_of`).
    ``limit_set``: a :class:`~planner.limits.LimitSet` built from the same model, limits,
    margin, bounds, dynamics and ``options.reach_margin`` (a replan's, from the old plan), kept
    instead of building another (its row specifications are then shared too).

    Raises
    ------
    InvalidArgumentError
        On malformed arguments.
    UnsupportedLimitError
        When the model cannot hold one of the limits in the planner (named).
    """
    options = options or PlanOptions()
    if not isinstance(getattr(model, "n_motors", None), (int, np.integer)):
        raise InvalidArgumentError(
            "model",
            f"expected a robot model (screwkin.manipulators.base.ParallelManipulator), got "
            f"{type(model).__name__}",
        )
    try:
        waypoints = tuple(waypoints)
    except TypeError as exc:
        raise InvalidArgumentError("waypoints", "expected a sequence of poses") from exc
    poses = (
        _single_pose(start, "start"),
        *[_single_pose(w, f"waypoints[{i}]") for i, w in enumerate(waypoints)],
        _single_pose(goal, "goal"),
    )
    if not isinstance(limits, MotorLimits):
        raise InvalidArgumentError("limits", "expected a planner.MotorLimits")
    limits = limits.bind(model)
    margin = SingularityMargin() if margin is None else margin
    if not isinstance(margin, SingularityMargin):
        raise InvalidArgumentError("margin", "expected a planner.SingularityMargin")
    if bounds is not None and not isinstance(bounds, PlatformBounds):
        raise InvalidArgumentError("bounds", "expected a planner.PlatformBounds or None")
    w = _weights(objective)
    if duration is not None:
        if not (np.isfinite(duration) and duration > 0):
            raise InvalidArgumentError(
                "duration", f"must be a positive number of s, got {duration!r}"
            )
        duration = float(duration)
    elif w[0] == 0:
        raise InvalidArgumentError(
            "duration",
            "an objective without a time term needs a fixed duration (s); pass duration=... or "
            "add a 'time' weight",
        )
    for k in range(len(poses) - 1):
        if np.allclose(poses[k].position, poses[k + 1].position, atol=1e-9) and np.allclose(
            poses[k].rotation, poses[k + 1].rotation, atol=1e-9
        ):
            raise InvalidArgumentError(
                "goal" if k == len(poses) - 2 else f"waypoints[{k}]",
                "coincides with the previous pose; drop it (there is nothing to plan)",
            )
    if limit_set is None:
        limit_set = LimitSet.build(
            model,
            limits,
            margin,
            bounds,
            extra=model_rows(model, options.reach_margin),
            formulation="plan",
            dynamics=dynamics,
        )
    if not isinstance(smooth_ends, bool):
        raise InvalidArgumentError("smooth_ends", f"expected True or False, got {smooth_ends!r}")
    xi0 = np.zeros(6) if start_twist is None else _six(start_twist, "start_twist")
    a0 = None if start_twist_rate is None else _six(start_twist_rate, "start_twist_rate")
    return TrajectoryProblem(
        model,
        poses,
        limits,
        margin,
        bounds,
        w,
        duration,
        limit_set,
        start_twist=xi0,
        start_twist_rate=a0,
        smooth_ends=smooth_ends,
    )


def _six(x: Any, name: str) -> np.ndarray:
    """A finite 6-vector ``[angular; linear]`` (a twist or twist rate) or an error naming it."""
    try:
        arr = np.array(x, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidArgumentError(name, "expected 6 numbers [omega; v_P]") from exc
    if arr.shape != (6,) or not np.all(np.isfinite(arr)):
        raise InvalidArgumentError(
            name, f"expected 6 finite numbers [angular; linear] (rad, m per s^k), got {x!r}"
        )
    return arr


def describe(k: int, n: int) -> str:
    """Name of fixed pose ``k`` of ``n`` in messages."""
    return "start" if k == 0 else "goal" if k == n - 1 else f"waypoint {k - 1}"


def check_fixed_poses(problem: TrajectoryProblem) -> None:
    """Raise :class:`LimitViolationError` if a given pose already breaks a limit
    (:meth:`planner.limits.LimitSet.pose_violations`) or the robot cannot take it (for a
    lower-mobility robot: a pose off its motion manifold)."""
    n = len(problem.poses)
    for k, pose in enumerate(problem.poses):
        what = describe(k, n)
        try:
            bad = problem.limit_set.pose_violations(pose)
        except ScrewkinError as exc:
            raise LimitViolationError(what, [f"unreachable: {exc}"]) from exc
        if bad:
            raise LimitViolationError(what, bad)


#: Relative tolerance of a moving start's tangency to a lower-mobility robot's motion manifold
#: (``|J_c xi| / (1 + |xi|)``, ``|cddot| / (1 + |xi_dot| + |xi|^2)``): the state of a planned
#: trajectory between its knots leaves the manifold by the Hermite interpolation error
#: (measured about 1e-7 for the twist rate of ThreeRPS at 30 knots).
MANIFOLD_TOLERANCE = 1e-5


def check_start_state(problem: TrajectoryProblem, tolerance: float = 1e-3) -> None:
    """Raise :class:`~planner.errors.InvalidArgumentError` when a moving start already breaks
    a rate limit or leaves the robot's motion.

    The start's twist (and twist rate, when fixed) are mapped to the motors
    (:func:`~planner.trajectory.result.motor_rates`) and checked by every limit of the problem
    on that one state (velocity, foot and platform speed; with a fixed twist rate also
    acceleration and foot acceleration), to ``tolerance`` relative (the between-knot check's,
    ``PlanOptions.check_tolerance``, so the state of a returned plan is always accepted). For a
    lower-mobility robot the twist must be tangent to its motion manifold (``J_c xi = 0``, and
    ``cddot = 0`` for a fixed twist rate, to :data:`MANIFOLD_TOLERANCE`).
    """
    if not problem.moving_start and problem.fixed_start_rate is None:
        return
    model, pose = problem.model, problem.poses[0]
    xi = problem.start_twist
    rate = problem.fixed_start_rate
    if isinstance(model, LowerMobility):
        fn = manifold_function(model)
        _, J, cdd = (
            np.asarray(v)
            for v in fn(pose.position, pose.rotation, xi, np.zeros(6) if rate is None else rate)
        )
        scale = 1.0 + float(np.linalg.norm(xi))
        if np.linalg.norm(J @ xi) > MANIFOLD_TOLERANCE * scale:
            raise InvalidArgumentError(
                "start_twist",
                f"is not a motion of the robot at the start (constraint rate |J_c xi| = "
                f"{np.linalg.norm(J @ xi):.3g}); project it onto the motion manifold",
            )
        scale = (
            1.0 + float(np.linalg.norm(rate)) + float(np.linalg.norm(xi)) ** 2
            if rate is not None
            else 1.0
        )
        if rate is not None and np.linalg.norm(cdd) > MANIFOLD_TOLERANCE * scale:
            raise InvalidArgumentError(
                "start_twist_rate",
                f"leaves the motion manifold at the start (|cddot| = {np.linalg.norm(cdd):.3g})",
            )
    sample = problem.start_sample
    bad: dict[int, list[str]] = {1: [], 2: []}
    for item in problem.limit_set.items:
        order = item.rate_order
        if order not in bad or (order == 2 and rate is None):
            continue
        for lab, e in item.excess(model, sample).items():
            worst = float(np.max(e))
            if worst > tolerance:
                bad[order].append(f"{lab} (by {100 * worst:.3g}%)")
    if bad[1] or bad[2]:
        which = "start_twist" if bad[1] else "start_twist_rate"
        raise InvalidArgumentError(
            which,
            f"the start state already breaks {', '.join(bad[1] + bad[2])}; start from a state "
            "within the limits (e.g. the state of a planned trajectory, planner.trajopt.replan)",
        )


def initial_knots(knots: int, n_phases: int) -> int:
    if not isinstance(knots, (int, np.integer)) or knots < 3 * n_phases + 1:
        raise InvalidArgumentError(
            "knots", f"need an integer >= {3 * n_phases + 1} for {n_phases} phase(s), got {knots!r}"
        )
    return int(knots)


def grid_structure(
    problem: TrajectoryProblem,
    options: PlanOptions,
    n_knots: int,
    rows: list[KnotRows] | None = None,
) -> GridStructure:
    """The :class:`~planner.trajopt.transcription.GridStructure` of ``n_knots`` uniform knots
    (phases split evenly), keyed by the rows' structural signature."""
    n_ph = problem.n_phases
    phase_knots = tuple(round(j * (n_knots - 1) / n_ph) for j in range(n_ph + 1))
    return GridStructure(
        n_knots=n_knots,
        phase_knots=phase_knots,
        rows=signature(problem.rows() if rows is None else rows),
        hessian=options.hessian,
        compiled=bool(options.compiled) and compiler() is not None,
    )


def uniform_fractions(structure: GridStructure) -> np.ndarray:
    """Grid fractions of uniform intervals per phase (summing to one per phase)."""
    f = np.empty(structure.n_knots - 1)
    pk = structure.phase_knots
    for j in range(structure.n_phases):
        f[pk[j] : pk[j + 1]] = 1.0 / (pk[j + 1] - pk[j])
    return f


def rotvec(problem: TrajectoryProblem, pose: Pose) -> np.ndarray:
    """Exponential coordinates of ``pose`` about the start orientation (the NLP's ``r``)."""
    return log_so3(pose.rotation @ problem.poses[0].rotation.T)
