"""What the planner returns: the trajectory with its statistics."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..trajectory.result import KnotTrajectory
from ..trajectory.verification import LimitCheck
from .problem import TrajectoryProblem

__all__ = ["PlanStats", "PlannedTrajectory"]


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
        Knots of the final NLP grid (a warm start or a replan from this plan solves on it; a
        returned timed line, ``start`` ending in ``"_timed"``, has knots of its own).
    refinements
        Re-solves after the first one (limit tightenings and grid splits).
    active_constraints
        Labels of the limit components that bind at the solution (``"acceleration[2]"``,
        ``"inverse_margin[0]"``, ...; :func:`planner.limits.label`), most knots first.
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
    start
        The initial guess the returned plan came from: ``"min_jerk"`` (straight min-jerk
        segments), ``"warm_start"``, ``"pose_line"`` / ``"motor_line"`` (TOPP's timing of the
        straight pose path / motor-space line, :mod:`planner.trajopt.starts`), a lifted detour
        (``"lifted_20mm"``, ...), or one of the retries after failed solves
        (``"min_jerk_retry"``, ``"slowed_retry"``). ``"pose_line_timed"`` /
        ``"motor_line_timed"``: the returned trajectory is that TOPP-timed line itself (as
        knots, :meth:`~planner.trajopt.starts.TimedLine.as_knots`), because it was faster than
        every NLP solution and holds every limit on the dense check (``notes`` says by how
        much); it holds the rate limits to ``PlanOptions.check_tolerance`` (as TOPP's timing
        does: measured up to 3e-4 relative between its gridpoints) rather than exactly.
    starts
        Every start tried, in order.
    bound
        The bang-bang bound ``max_j T_j`` of a rest-to-rest phase (s,
        :func:`~planner.trajopt.starts.bang_bang_bound`; no plan is faster), ``None`` with
        waypoints or a fixed duration.
    bound_ratio
        ``duration / bound`` (``>= 1``; 1 is the optimum where the motor-space line keeps
        every path limit).
    line_durations
        Durations of the TOPP-timed straight lines (under the stated limits) that keep every
        path limit, by name (s; empty when they were not computed: waypoints, a fixed
        duration, an objective without a time term, a jerk limit, a moving start,
        ``PlanOptions(line_starts=False)``). With a pure minimum-time objective and without
        ``smooth_ends`` a line faster than the NLP's solutions is returned when it holds
        every limit (the plan can still be ~1 % slower than the fastest line: see
        :mod:`planner.trajopt.keep_best`).
    notes
        What the planner left out and why (e.g. the line starts of a moving start).
    budget_exhausted
        True when a bounded replan (:func:`~planner.trajopt.replan.replan` with
        ``max_iterations``) used up its iteration budget before IPOPT converged: the returned
        plan is then the best limit-holding candidate it had (the last iterate, or the shifted
        remainder of the old plan), feasible by the dense check but not optimal (``notes`` says
        which).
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
    start: str = "min_jerk"
    starts: tuple[str, ...] = ()
    bound: float | None = None
    bound_ratio: float | None = None
    line_durations: Mapping[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    budget_exhausted: bool = False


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
