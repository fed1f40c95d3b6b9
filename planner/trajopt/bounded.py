"""A solve within an iteration budget on one grid: the replan's real-time bound.

A replan's user is a running robot, so its worst case matters as much as its median.
:func:`bounded_solve` runs IPOPT on the one grid of the replan (no grid split: a new NLP would cost
far more than the budget) with ``max_iter`` set to the budget; while the dense check finds a limit
broken between knots it tightens the rows there and re-solves warm in rounds of
:data:`TIGHTEN_ITERATIONS` that fit in what is left. When the budget runs out before a converged
plan holds the check, it returns the best limit-holding candidate it has -- the last iterate,
else the first iterate (for a replan the shifted remainder of the old plan, which starts from the
switch state and reaches the new goal at rest) -- with ``stats.budget_exhausted`` and a note, or
raises :class:`~planner.errors.InfeasibleProblemError` saying so. Any trajectory through the
knots is a motion from the fixed start state to the goal (the knots' Hermite interpolant); the
dense check at ``options.check_rate`` decides whether it holds the limits.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import InfeasibleProblemError
from ..trajectory.result import KnotTrajectory
from ..trajectory.verification import LimitCheck
from . import refine
from .outcome import Outcome
from .problem import PlanOptions, TrajectoryProblem, grid_structure, uniform_fractions
from .solve import INFEASIBLE, converged, knot_trajectory, solve_nlp
from .stats import PlannedTrajectory
from .transcription import NLPSolution, Transcription, transcription

__all__ = ["REPLAN_MAX_ITERATIONS", "TIGHTEN_ITERATIONS", "bounded_solve"]

#: Default budget of a replan: most IPOPT iterations over all its solves
#: (``replan(max_iterations=...)``); about 10 ms each at 50 knots (a quiet machine). The
#: benchmark's replans need at most 10 (:data:`planner.trajopt.replan.REPLAN_IPOPT`).
REPLAN_MAX_ITERATIONS = 15

#: Most IPOPT iterations of each re-solve of a bounded replan with the knot rows tightened where
#: the dense check found a limit broken between knots (warm-started from the last solve); a
#: round runs only when it fits in what is left of the budget.
TIGHTEN_ITERATIONS = 5

#: IPOPT's status when it stops at ``max_iter`` (the replan's budget).
_MAX_ITER = "Maximum_Iterations_Exceeded"


def bounded_solve(
    problem: TrajectoryProblem,
    n: int,
    options: PlanOptions,
    initial: Callable[[Transcription, np.ndarray], tuple[np.ndarray, Any]],
    bound: float | None,
    budget: int,
) -> PlannedTrajectory:
    """Solve ``problem`` on one grid of ``n`` uniform knots within ``budget`` IPOPT iterations,
    from ``initial(tr, fractions) -> (x0, (lam_x, lam_g) | None)`` (the replan's shifted
    remainder of the old plan, :func:`planner.trajopt.replan.shifted_guess`); ``bound`` is the
    bang-bang bound of ``problem`` (reported for a free duration).

    The first solve may use the whole budget (``max_iter``); while the dense check finds a
    limit broken between knots, the rows there are tightened (:func:`planner.trajopt.refine.
    tighten`) and the problem re-solved, warm, in rounds of :data:`TIGHTEN_ITERATIONS` that fit
    in what is left (at most ``options.max_refinements``). The result is the converged plan
    that holds the check; failing that, the first of the last iterate and the shifted
    remainder of the old plan (``x0``) that holds it, marked ``budget_exhausted``.
    """
    specs = problem.rows()
    structure = grid_structure(problem, options, n, specs)
    fractions = uniform_fractions(structure)
    tr = transcription(problem.model, structure, problem.limit_set.items)
    build_time = tr.take_build_time()
    x0, lam = initial(tr, fractions)
    backoff: refine.Backoff = {}
    x, multipliers, cap = x0, lam, budget
    used, solve_time, rounds = 0, 0.0, 0
    last: tuple[NLPSolution, KnotTrajectory, LimitCheck, Any] | None = None
    done = out_of_budget = False
    while True:
        nlp_bounds = refine.bounds(tr, problem, options, specs, backoff)
        capped = replace(options, ipopt={**options.ipopt, "max_iter": cap})
        sol = solve_nlp(tr, problem, fractions, x, multipliers, capped, nlp_bounds)
        used += sol.iterations
        solve_time += sol.solve_time
        done = converged(sol)
        if not done and sol.status in INFEASIBLE:
            raise InfeasibleProblemError(
                sol.status,
                refine.binding(tr, sol, nlp_bounds, options, violated=True),
                "no motion from the moving state reaches the goal within the limits at the knots",
            )
        out_of_budget = sol.status == _MAX_ITER
        traj = knot_trajectory(tr, problem, fractions, sol)
        check = refine.verify(traj, problem, options)
        last = (sol, traj, check, nlp_bounds)
        if check.ok or not done:
            break
        if used + TIGHTEN_ITERATIONS > budget:
            out_of_budget = True
            break
        if rounds >= options.max_refinements or not refine.tighten(backoff, check, traj, tr):
            break
        rounds += 1
        x, multipliers, cap = sol.x, (sol.lam_x, sol.lam_g), TIGHTEN_ITERATIONS
    sol, traj, check, nlp_bounds = last
    notes: list[str] = []
    if not (done and check.ok):
        if not done:
            what = (
                f"IPOPT stopped at the replan's budget of {budget} iterations"
                if out_of_budget
                else f"IPOPT ended without converging ({sol.status})"
            )
        else:
            what = f"the plan breaks {', '.join(check.broken)} between knots"
            if out_of_budget:
                what += f" and no tightening round fits in the budget of {budget} iterations"
        if check.ok:
            notes.append(f"{what}: returned the last iterate (it holds every limit)")
        else:
            status = sol.status
            sol, traj, check, nlp_bounds = _guess_candidate(tr, problem, fractions, options, x0)
            if not check.ok:
                raise InfeasibleProblemError(
                    "budget_exhausted" if out_of_budget else status,
                    check.broken,
                    f"no replan holding every limit: {what}, and the shifted remainder of the "
                    f"old plan breaks {', '.join(check.broken)}; this does not show that none "
                    "exists: pass a larger max_iterations, or None for the unbounded solve",
                )
            notes.append(
                f"{what}: returned the shifted remainder of the old plan (it holds every limit)"
            )
    outcome = Outcome(
        "warm_start",
        traj,
        check,
        sol,
        tr,
        structure,
        fractions,
        nlp_bounds,
        iterations=used,
        solve_time=solve_time,
        build_time=0.0,
        refinements=rounds,
        time_scale=1.0,
    )
    result = outcome.result(
        problem,
        options,
        build_time,
        used,
        solve_time,
        lam is not None,
        bound if problem.duration is None else None,
        {},
        ["warm_start"],
        notes,
    )
    if out_of_budget and notes:
        result.stats = replace(result.stats, budget_exhausted=True)
    return result


def _guess_candidate(
    tr: Transcription,
    problem: TrajectoryProblem,
    fractions: np.ndarray,
    options: PlanOptions,
    x0: np.ndarray,
) -> tuple[NLPSolution, KnotTrajectory, LimitCheck, Any]:
    """The first iterate ``x0`` as a candidate plan: its trajectory and dense check (no
    multipliers, so no row is reported as binding)."""
    nlp_bounds = refine.bounds(tr, problem, options, problem.rows())
    x = np.clip(x0, nlp_bounds[0], nlp_bounds[1])
    sol = NLPSolution(
        x,
        np.zeros(tr.n_g),
        np.zeros(tr.n_x),
        np.zeros(tr.n_g),
        float("nan"),
        "shifted_remainder",
        False,
        0,
        0.0,
    )
    traj = knot_trajectory(tr, problem, fractions, sol)
    return sol, traj, refine.verify(traj, problem, options), nlp_bounds
