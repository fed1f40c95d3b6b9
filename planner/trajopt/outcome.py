"""One start of the planner: solved, refined and stretched into an :class:`Outcome`.

:func:`run_start` solves the knot NLP from one initial point (:func:`planner.trajopt.solve.
solve_nlp`), checks the trajectory through the knots densely at ``options.check_rate`` and, while
a limit is broken between knots, tightens its rows there or splits the grid
(:mod:`planner.trajopt.refine`), then stretches the timing uniformly so that the rate limits hold
exactly (not for a moving start, whose twist the stretch would change).

Every solve of a start after its first (a tightening round, a split grid, the untightened
problem) may take at most :data:`RESOLVE_MAX_ITER` iterations. A start tried once a plan exists
(``max_knots`` given: a straight line or a detour that may improve on it) is speculative: the
first solve that does not converge ends it (no repair by splitting or untightening), and it
splits its grid only while the grid is coarser than the plan's. Both bound the cost of a start
that leads IPOPT astray: from such a start a re-solve can run 500 iterations at 0.1-0.4 s each
(the regularisation of the KKT matrix at 1e6-1e10, refactorised many times per iteration), and a
speculative start grew the grid from 40 to 122 knots (the bend scenario under a height bound:
9.5 min of IPOPT, of which the winning start took 0.4 s).

The :class:`Outcome`
keeps the trajectory with the solve's bookkeeping (grid, solution, bounds, counts) and turns
into the returned :class:`~planner.trajopt.stats.PlannedTrajectory` (:meth:`Outcome.result`);
a start that ends without a solution raises :class:`StartFailedError`, and
:func:`failure_error` is the planner's error once every start failed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import InfeasibleProblemError
from ..trajectory.result import KnotTrajectory
from ..trajectory.verification import LimitCheck
from . import refine
from .guess import resample
from .problem import PlanOptions, TrajectoryProblem
from .solve import INFEASIBLE, NLPBounds, converged, knot_trajectory, solve_nlp
from .stats import PlannedTrajectory, PlanStats
from .transcription import GridStructure, NLPSolution, Transcription, transcription

__all__ = ["Grid", "Outcome", "StartFailedError", "failure_error", "run_start"]

#: Most IPOPT iterations of a start's solves after its first. Those that converge, warm-started
#: from the last solution or from its resampling onto a split grid, took 4-111 iterations on the
#: shipped scenarios and the tests' cases; those that would take more end infeasible or at
#: IPOPT's own limit (500) after many seconds.
RESOLVE_MAX_ITER = 150

#: ``(transcription, structure, fractions)`` of one grid.
Grid = tuple[Transcription, GridStructure, np.ndarray]


@dataclass
class Outcome:
    """One start's final (refined, stretched) trajectory and its bookkeeping.

    ``iterations``, ``solve_time`` (s) and ``build_time`` (s, NLPs built for grid splits) count
    this start's solves; ``refinements`` its re-solves; ``time_scale`` the final stretch;
    ``active`` the binding limits and their knots when they are not read from the solution's
    multipliers (a returned timed line).
    """

    start: str
    traj: KnotTrajectory
    check: LimitCheck
    sol: NLPSolution
    tr: Transcription
    structure: GridStructure
    fractions: np.ndarray
    nlp_bounds: NLPBounds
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
        """The returned plan of ``problem`` with the statistics over every start (the counts,
        times and starts given) and this outcome's own (status, grid, binding limits)."""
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


class StartFailedError(Exception):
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


def failure_error(failures: list[StartFailedError]) -> InfeasibleProblemError:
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


def run_start(
    problem: TrajectoryProblem,
    options: PlanOptions,
    specs: list[Any],
    grid: Grid,
    x0: np.ndarray,
    lam: tuple[np.ndarray, np.ndarray] | None,
    start: str,
    max_knots: int | None = None,
) -> Outcome:
    """Solve, refine and stretch from one initial point (raises :class:`StartFailedError`).

    ``max_knots``: the start is speculative (module docstring), the plan it may improve on has
    that many knots."""
    tr, structure, fractions = grid
    iterations, solve_time, refinements, build_time = 0, 0.0, 0, 0.0
    backoff: refine.Backoff = {}
    rounds_on_grid, splits = 0, 0
    last: tuple[KnotTrajectory, LimitCheck, Transcription] | None = None
    speculative = max_knots is not None
    opts = options
    resolve = _resolve_options(options)

    def may_split() -> bool:
        return _may_split(options, splits) and (max_knots is None or structure.n_knots < max_knots)

    while True:
        nlp_bounds = refine.bounds(tr, problem, options, specs, backoff)
        sol = solve_nlp(tr, problem, fractions, x0, lam, opts, nlp_bounds)
        opts = resolve
        iterations += sol.iterations
        solve_time += sol.solve_time
        if not converged(sol):
            if not speculative and backoff and last is not None and last[2] is tr and may_split():
                # The tightened knot rows cut the knot problem off: refine the grid instead.
                traj, check, old_tr = last
                tr, structure, fractions, x0, more = _split(
                    tr, problem, structure, fractions, traj, check
                )
                build_time += more
                lam, rounds_on_grid, splits, refinements = None, 0, splits + 1, refinements + 1
                backoff = refine.carry_backoff(backoff, old_tr, tr, traj, fractions)
                continue
            if not speculative and backoff:
                # Even the carried tightening is too much on this grid: solve it untightened
                # and split where that breaks.
                backoff, lam, rounds_on_grid = {}, None, options.max_refinements
                refinements += 1
                continue
            broken = [] if last is None else last[1].broken
            raise StartFailedError(
                start,
                sol.status,
                [*broken, *refine.binding(tr, sol, nlp_bounds, options, violated=True)],
                sol.status in INFEASIBLE,
                "no trajectory holds every limit at the knots"
                if last is None
                else "no trajectory holds every limit at the knots once the limits broken "
                "between knots are tightened",
                iterations,
                solve_time,
            )
        traj = knot_trajectory(tr, problem, fractions, sol)
        check = refine.verify(traj, problem, options)
        if check.ok:
            break
        last = (traj, check, tr)
        if rounds_on_grid < options.max_refinements and refine.tighten(backoff, check, traj, tr):
            rounds_on_grid += 1
            refinements += 1
            x0, lam = sol.x, (sol.lam_x, sol.lam_g)
            continue
        if not may_split():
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
        raise StartFailedError(
            start,
            "limits_broken_between_knots",
            check.broken,
            False,
            f"the solution breaks limits between knots after {refinements} refinements "
            f"({splits} grid splits)",
            iterations,
            solve_time,
        )
    return Outcome(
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


def _resolve_options(options: PlanOptions) -> PlanOptions:
    """``options`` with IPOPT's iterations capped at :data:`RESOLVE_MAX_ITER` (or lower, by the
    caller's own ``max_iter``)."""
    cap = min(int(options.ipopt.get("max_iter", RESOLVE_MAX_ITER)), RESOLVE_MAX_ITER)
    return replace(options, ipopt={**options.ipopt, "max_iter": cap})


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
