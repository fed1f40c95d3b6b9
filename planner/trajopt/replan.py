"""Replanning from motion: a new plan from the state of a running one, and the splice of both.

:func:`replan` takes a :class:`~planner.trajopt.stats.PlannedTrajectory` and a time ``t`` of it
and plans from its state there -- pose, twist ``xi(t)`` and twist rate ``xi_dot(t)``, the
first knot fixed to all three (:func:`~planner.trajopt.plan.plan_trajectory`'s
``start_twist``/``start_twist_rate``) -- to a new goal, at rest. The returned plan's time 0 is
time ``t`` of the old one: it is continuous with the old plan at the switch in pose, twist and
twist rate (to the solver's tolerance on the fixed variables, i.e. exactly), and
:func:`splice` joins the two into one :class:`~planner.trajectory.result.KnotTrajectory` (the
old one up to ``t``, the new one after it, on the old plan's clock).

Warm start
----------
The NLP of the same grid is cached (:func:`~planner.trajopt.transcription.transcription`; the
start, the goal and their rates enter only as variable bounds, so nothing is rebuilt). The
first iterate is the remainder of the old plan on the new grid: the knots of the new grid
spread uniformly over the old plan's ``[t, T]``, each sampled from it (pose, twist, twist rate),
and the goal's displacement blended in linearly in time (``tau (goal - old goal)`` in position
and in exponential coordinates). The multipliers are carried the same way: per row block of
the NLP, each new knot takes those of the old knot nearest in normalised time, and the limit
rows' inequality multipliers are scaled by the ratio of the interval lengths (they are
quadrature weights of the continuous multipliers), so IPOPT starts primal and dual from the
running plan.

Cost
----
A replan skips the line starts (a moving start), the final uniform stretch (it would change the
start's twist) and the start's own pose and rate checks (its state is the running plan's, which
holds every limit to ``options.check_tolerance`` by its own dense check; the first knot's
constant rows are left out of the NLP, see :func:`planner.trajopt.refine.bounds`); it keeps
the goal check and the final dense check of the new plan at ``options.check_rate`` (by the
compiled knot kinematics, :mod:`planner.trajopt.dense`, which also gives the bang-bang bound at
the switch and the goal). It does not regrid (one grid, whose NLP and IPOPT instance are
cached).

Where the time goes (``benchmarks/profile_replan.py``: 20 replans at 50 knots, CPU time, a
2-core machine under a load of 6-9): IPOPT is four fifths of a replan, about 8 ms for the solve
itself (MUMPS' symbolic analysis, the first evaluations) and 12-15 ms per iteration, of which
the function evaluations (the exact Hessian most) are two fifths and IPOPT's linear algebra the
rest; at 6-7 iterations that is 80-100 ms. The setup (problem, goal check, bound, shifted guess,
NLP bounds), the trajectory through the knots, the dense check and the result add 15-20 ms.
IPOPT's options do not change this much (measured: mu strategy and oracle, ``mu_init``,
scaling, fixed-variable treatment, MUMPS orderings, limited-memory Hessian, looser acceptable
tolerances -- fewer iterations only with plans up to 7 % longer).

Other solvers were measured on the same NLP and found slower. fatrop on its stage-wise form
(``benchmarks/fatrop_replan.py``: the knot state, duration and margin levels as the stage's
state, a copy of the next knot's state as its control, the same rows per stage, the compiled
derivatives) reaches the same durations (to ``4e-4`` relative) in about three times IPOPT's CPU
time: CasADi's fatrop interface starts from ``x0`` only (no multipliers), so it needs 6-25
iterations and 141 on the hardest replan where IPOPT needs 5-7, and its search direction costs
3-6 ms per iteration, not far below IPOPT's own linear algebra.

Budget
------
A replan's user is a running robot, so its worst case is bounded: at most ``max_iterations``
IPOPT iterations over all its solves (:data:`REPLAN_MAX_ITERATIONS` by default) on the one grid
(tightening rounds where the dense check finds a limit broken between knots, no grid split).
Measured on 60 replans at 50 knots (``benchmarks/bench_trajopt.py``'s cases): median 6, p90 9,
max 10 iterations with :data:`REPLAN_IPOPT`. When the budget runs out first, the replan returns
the last iterate if it holds every limit on the dense check, else the shifted remainder of the
old plan (the first iterate: it starts from the switch state and reaches the new goal at rest)
if that holds them, flagged ``stats.budget_exhausted`` with a note; otherwise it raises
:class:`~planner.errors.InfeasibleProblemError` saying the budget ran out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from screwkin.errors import ScrewkinError
from screwkin.pose import Pose, log_so3

from ..errors import InvalidArgumentError, LimitViolationError
from ..limits import Limit
from ..trajectory.result import KnotTrajectory
from .bounded import REPLAN_MAX_ITERATIONS, bounded_solve
from .guess import _min_jerk, straight_guess
from .model_rows import ManifoldConstraint, Reach, model_rows
from .plan import solve_problem
from .problem import (
    PlanOptions,
    TrajectoryProblem,
    describe,
    rotvec,
    state_problem,
)
from .starts import bang_bang_bound
from .stats import PlannedTrajectory
from .transcription import NLP_STATE_SIZE, Transcription, transcription

__all__ = ["REPLAN_IPOPT", "REPLAN_MAX_ITERATIONS", "replan", "splice"]

#: IPOPT settings of a replan (under ``options.ipopt``, which overrides them): stop at the
#: first iterate within IPOPT's "acceptable" optimality (``1e-4`` scaled, instead of the ``1e-8``
#: of a plan) and primal feasibility ``1e-6`` (the knot rows' own scale: the dynamics residuals
#: in m, m/s and rad, the limit rows relative; the returned trajectory is the knots'
#: interpolant and holds every limit by the dense check either way). From the running plan's
#: primal and dual this saves the last iterations, which only polish the optimality and
#: feasibility (measured on the benchmark's 20 replans at 50 knots: 5.9 iterations on average
#: against 7.2 with ``1e-8``, the duration at most ``5.5e-4`` relative longer).
#:
#: The barrier starts at ``mu_init = 1e-2`` (a plan's warm start uses ``1e-5``) with bound pushes
#: of ``1e-3``: when the goal moved against the motion the shifted remainder breaks the
#: acceleration rows (by up to 200 % at 16 knots in the benchmark's worst replan: the old plan
#: brakes at its limit and the goal's displacement adds to it), and from a barrier of ``1e-5``
#: IPOPT then crawls with primal steps of ``1e-4`` into its restoration phase (119 iterations,
#: 1.3 s). Measured on 60 replans at 50 knots (random switch time, goal moved by N(0, 3 mm)):
#: iterations median 5 / p90 8 / max 119 with ``mu_init = 1e-5`` and pushes ``1e-4``; median 6 /
#: p90 9 / max 10 with these settings (the same durations to ``2e-6`` relative on their sum).
REPLAN_IPOPT: dict[str, float | int] = {
    "acceptable_tol": 1e-4,
    "acceptable_iter": 1,
    "acceptable_constr_viol_tol": 1e-6,
    "mu_init": 1e-2,
    "warm_start_bound_push": 1e-3,
    "warm_start_slack_bound_push": 1e-3,
    "warm_start_mult_bound_push": 1e-3,
}


def replan(
    trajectory: PlannedTrajectory,
    t: float,
    goal: Pose,
    *,
    waypoints: Sequence[Pose] = (),
    knots: int | None = None,
    smooth_ends: bool | None = None,
    options: PlanOptions | None = None,
    max_iterations: int | None = REPLAN_MAX_ITERATIONS,
) -> PlannedTrajectory:
    """Plan from the state of ``trajectory`` at time ``t`` to ``goal`` (at rest).

    Parameters
    ----------
    trajectory
        A result of :func:`~planner.trajopt.plan.plan_trajectory` (or of this function): its
        problem's model, limits, margin, bounds and objective are kept.
    t
        Time of ``trajectory`` to switch at, s, in ``[0, trajectory.duration]``.
    goal
        The new goal pose (at rest there).
    waypoints
        Poses to pass on the way (the old plan's waypoints are not kept).
    knots
        Knots of the new grid (default: those of ``trajectory``'s final grid, whose NLP is
        cached).
    smooth_ends
        Zero twist rate at the new goal (default: as ``trajectory``'s problem). The start's
        twist rate is always the old plan's at ``t``.
    options
        :class:`~planner.trajopt.problem.PlanOptions` (default ``PlanOptions()``).
    max_iterations
        The replan's budget: most IPOPT iterations over all its solves (default
        :data:`REPLAN_MAX_ITERATIONS`), on the one grid of ``knots`` (no grid split, which
        would build a new NLP). When it runs out before a plan converges and holds every limit
        on the dense check, the replan returns the best limit-holding candidate it has -- the
        last iterate, else the shifted remainder of the old plan (the first iterate, which
        reaches the new goal) -- with ``stats.budget_exhausted`` set and ``stats.notes`` saying
        which, or raises :class:`~planner.errors.InfeasibleProblemError` when neither holds
        the limits. ``None``: no budget (the solve, refinement, grid splits and retries of
        :func:`~planner.trajopt.plan.plan_trajectory`).

    Returns
    -------
    PlannedTrajectory
        The new plan. Its time 0 is time ``t`` of ``trajectory``: at time ``s`` it is at the
        old plan's time ``t + s``; :func:`splice` gives both as one trajectory. A plan with a
        fixed duration keeps the old plan's end time (the new duration is ``T - t``).

    Raises
    ------
    InvalidArgumentError
        On malformed arguments, or ``t`` outside the trajectory.
    LimitViolationError
        When the goal or a waypoint breaks a limit.
    InfeasibleProblemError
        When no motion from the moving state reaches the goal within the limits (e.g. it
        cannot brake in time before a margin), or when the budget ran out without a
        limit-holding plan (the message says so; this does not show that none exists).
    """
    if not isinstance(trajectory, PlannedTrajectory):
        raise InvalidArgumentError("trajectory", "expected a result of plan_trajectory")
    options = PlanOptions() if options is None else options
    if not isinstance(options, PlanOptions):
        raise InvalidArgumentError("options", f"expected PlanOptions, got {type(options).__name__}")
    if max_iterations is not None and (
        not isinstance(max_iterations, (int, np.integer))
        or isinstance(max_iterations, bool)
        or max_iterations < 1
    ):
        raise InvalidArgumentError(
            "max_iterations", f"expected a positive integer or None, got {max_iterations!r}"
        )
    options = replace(options, ipopt={**REPLAN_IPOPT, **options.ipopt})
    T = trajectory.duration
    if not (isinstance(t, (int, float, np.floating)) and np.isfinite(t) and 0.0 <= t <= T):
        raise InvalidArgumentError("t", f"must be a time in [0, {T:.6g}] s, got {t!r}")
    t = float(t)
    old = trajectory.problem
    pose, xi, rate = trajectory.state_at(t)
    if t >= T:
        xi, rate = np.zeros(6), np.zeros(6)
    duration = None if old.duration is None else T - t
    if duration is not None and duration <= 0:
        raise InvalidArgumentError("t", "a fixed-duration plan has no time left at its end")
    problem = state_problem(
        old.model,
        pose,
        goal,
        old.limits,
        old.margin,
        waypoints,
        dict(zip(("time", "effort", "margin"), old.weights, strict=True)),
        duration,
        old.bounds,
        options,
        start_twist=xi,
        start_twist_rate=rate,
        smooth_ends=old.smooth_ends if smooth_ends is None else smooth_ends,
        dynamics=old.limit_set.dynamics,
        limit_set=old.limit_set if _same_model_rows(old, options) else None,
    )
    _check_targets(problem)
    n = trajectory.stats.n_knots if knots is None else knots
    if not isinstance(n, (int, np.integer)) or n < 3 * problem.n_phases + 1:
        raise InvalidArgumentError(
            "knots", f"need an integer >= {3 * problem.n_phases + 1}, got {knots!r}"
        )

    bound = bang_bang_bound(problem, trajectory.evaluator)

    def initial(tr: Transcription, fractions: np.ndarray):
        return shifted_guess(tr, problem, fractions, trajectory, t, bound)

    if max_iterations is None:
        return solve_problem(problem, int(n), options, initial=initial)
    return bounded_solve(problem, int(n), options, initial, bound, int(max_iterations))


def _same_model_rows(old: TrajectoryProblem, options: PlanOptions) -> bool:
    """Whether the old plan's LimitSet holds the model rows ``options`` ask for (the same reach
    margin): the rest of it (limits, margin, bounds, dynamics) is the replan's by construction."""

    def kinds(items: Sequence[Limit]) -> list[tuple[type, float | None]]:
        rows = (i for i in items if isinstance(i, (Reach, ManifoldConstraint)))
        return [(type(i), getattr(i, "margin", None)) for i in rows]

    wanted = model_rows(old.model, options.reach_margin)
    return kinds(old.limit_set.items) == kinds(wanted)


def _check_targets(problem: TrajectoryProblem) -> None:
    """The fixed-pose check of the waypoints and the goal (the start lies on the old plan)."""
    n = len(problem.poses)
    for k in range(1, n):
        try:
            bad = problem.limit_set.pose_violations(problem.poses[k])
        except ScrewkinError as exc:
            raise LimitViolationError(describe(k, n), [f"unreachable: {exc}"]) from exc
        if bad:
            raise LimitViolationError(describe(k, n), bad)


def shifted_guess(
    tr: Transcription,
    problem: TrajectoryProblem,
    fractions: np.ndarray,
    old: PlannedTrajectory,
    t: float,
    bound: float | None = None,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
    """The first iterate and multipliers of a replan from ``old`` at ``t`` (module docstring).

    ``bound`` is :func:`~planner.trajopt.starts.bang_bang_bound` of ``problem`` when the
    caller has it (computed here otherwise). Falls back to the min-jerk guess (no multipliers)
    with waypoints or when less than one old interval is left.
    """
    T = old.duration
    left = T - t
    st = tr.structure
    if st.n_phases != 1 or left < T / max(len(old.knot_times) - 1, 1):
        return straight_guess(tr, problem, fractions), None
    tau = np.concatenate([[0.0], np.cumsum(fractions)])
    tau[-1] = 1.0
    old_goal = old.problem.poses[-1]
    goal = problem.poses[-1]
    # A goal the platform must brake and turn back for needs more time than is left: the
    # remainder is slowed to the motors' double-integrator bound from the moving start
    # (planner.trajopt.starts.bang_bang_bound) when that is longer, by the time warp
    # sigma(s) = left * u(s / T_new), u = tau + (k - 1) H_1(tau) (k = T_new / left, H_1 the
    # Hermite basis of planner.trajopt.guess._start_blend: u' = k, u'' = 0 at the start, so
    # the start's twist and twist rate are kept; monotone for k <= 3).
    if bound is None:
        bound = bang_bang_bound(problem)
    k = 1.0 if bound is None else min(max(1.0, 1.05 * bound / left), 3.0)
    T_new = k * left
    om = 1.0 - tau
    u = tau + (k - 1) * tau * om**3 * (1 + 3 * tau)
    du = 1 + (k - 1) * (1 - 18 * tau**2 + 32 * tau**3 - 15 * tau**4)
    ddu = (k - 1) * (-36 * tau + 96 * tau**2 - 60 * tau**3)
    times = t + left * np.clip(u, 0.0, 1.0)
    rate_1 = du / k  # d sigma / ds
    rate_2 = ddu / (k * T_new)  # d^2 sigma / ds^2
    poses, twists, old_rates = old.state_at(times)
    states = np.zeros((st.n_knots, NLP_STATE_SIZE))
    states[:, 0:3] = poses.position
    states[:, 3:6] = log_so3(poses.rotation @ problem.poses[0].rotation.T)
    states[:, 6:12] = twists * rate_1[:, None]
    states[:, 12:18] = old_rates * rate_1[:, None] ** 2 + twists * rate_2[:, None]
    # The goal's displacement, blended in by the min-jerk law s(tau) (zero rate and
    # curvature at both ends, so the start's state and the rest at the goal are kept).
    s, ds, dds = _min_jerk(tau)
    shift = np.concatenate(
        [rotvec(problem, goal) - rotvec(problem, old_goal), goal.position - old_goal.position]
    )
    states[:, 0:3] += s[:, None] * shift[3:6]
    states[:, 3:6] += s[:, None] * shift[0:3]
    states[:, 6:12] += (ds / T_new)[:, None] * shift
    states[:, 12:18] += (dds / T_new**2)[:, None] * shift
    states[0, 6:12] = problem.start_twist
    if problem.fixed_start_rate is not None:
        states[0, 12:18] = problem.fixed_start_rate
    structure, old_fractions, sol = old._raw
    old_tr = transcription(problem.model, structure, problem.limit_set.items)
    _, old_durations, mu = old_tr.unpack(sol.x)
    scale = old.stats.time_scale
    x0 = tr.pack(states, np.array([T_new]), mu)
    if old_tr.rows.count == 0 or [b.name for b in old_tr.rows.blocks] != [
        b.name for b in tr.rows.blocks
    ]:
        return x0, None
    # Normalised time of the old knots and of the new ones on the old plan.
    old_tau = np.concatenate([[0.0], np.cumsum(old_fractions)])
    old_tau /= old_tau[-1]
    near = np.clip(np.rint(np.interp(times / T, old_tau, np.arange(len(old_tau)))), 0, None)
    near = near.astype(int)
    h_ratio = T_new / (old_durations.sum() * scale)
    lam_g = np.zeros(tr.n_g)
    for new_b, old_b in zip(tr.rows.blocks, old_tr.rows.blocks, strict=True):
        found, j = _occurrences(np.asarray(old_b.knots), np.asarray(new_b.knots), near)
        w = 1.0 if new_b.equality else h_ratio
        lam_g[np.asarray(new_b.index)[found]] = w * sol.lam_g[np.asarray(old_b.index)[j[found]]]
    lam_x = np.zeros(tr.n_x)
    knot_states = slice(0, NLP_STATE_SIZE * st.n_knots)
    old_lam = sol.lam_x[: NLP_STATE_SIZE * old_tr.n_knots].reshape(-1, NLP_STATE_SIZE)
    lam_x[knot_states] = old_lam[near].reshape(-1)
    lam_x[tr.margin_index] = sol.lam_x[old_tr.margin_index]
    return x0, (lam_x, lam_g)


def _occurrences(
    old_knots: np.ndarray, new_knots: np.ndarray, near: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per occurrence of a new row block (its knot ``k``, ``-1`` for a global row) whether the
    old block has one at knot ``near[k]`` (``-1``: the global row), and its position there."""
    target = np.where(new_knots < 0, -1, near[np.clip(new_knots, 0, None)])
    order = np.argsort(old_knots, kind="stable")
    pos = np.clip(np.searchsorted(old_knots[order], target), 0, max(len(order) - 1, 0))
    if len(order) == 0:
        return np.zeros(len(target), dtype=bool), np.zeros(len(target), dtype=int)
    j = order[pos]
    return old_knots[j] == target, j


def splice(old: KnotTrajectory, new: KnotTrajectory, t: float) -> KnotTrajectory:
    """``old`` up to its time ``t`` followed by ``new`` (planned from there by :func:`replan`),
    as one :class:`~planner.trajectory.result.KnotTrajectory` on ``old``'s clock.

    The knots are ``old``'s before ``t``, the switch state (``new``'s first knot) and ``new``'s
    after it shifted by ``t``. The quintic segment of ``old`` that holds ``t`` is cut there: the
    Hermite segment through its start knot and the switch state is the same polynomial (a
    quintic is its own interpolant), so the splice is ``old`` exactly before ``t`` and ``new``
    after it. Both need twist rates at their knots (planned trajectories have them).
    """
    for name, traj in (("old", old), ("new", new)):
        if not isinstance(traj, KnotTrajectory) or traj.knot_twist_rates is None:
            raise InvalidArgumentError(name, "expected a KnotTrajectory with twist rates")
    if not (np.isfinite(t) and 0.0 <= t <= old.duration):
        raise InvalidArgumentError("t", f"must lie in [0, {old.duration:.6g}] s, got {t!r}")
    kt = old.knot_times
    keep = np.flatnonzero(kt < t - 1e-9 * max(1.0, old.duration))
    times = np.concatenate([kt[keep], t + new.knot_times])
    a, b = old.knot_poses[keep], new.knot_poses
    poses = Pose(np.concatenate([a.position, b.position]), np.concatenate([a.rotation, b.rotation]))
    twists = np.concatenate([old.knot_twists[keep], new.knot_twists])
    assert old.knot_twist_rates is not None and new.knot_twist_rates is not None  # checked above
    rates = np.concatenate([old.knot_twist_rates[keep], new.knot_twist_rates])
    return KnotTrajectory(old.model, times, poses, twists, rates)
