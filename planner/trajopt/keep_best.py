"""Keep the best: the regrid of the fastest plan and the TOPP-timed lines it must beat.

A minimum-time plan whose duration is measurably above the bang-bang bound of the limits the
NLP solves (:func:`regrid_wanted`) is solved again with its knots moved to its acceleration
switches (:func:`regridded`, :func:`planner.trajopt.refine.regrid`: the twist rate is linear
between knots, so a step of a motor acceleration costs a fraction of the interval that holds
it), kept while it shortens the plan. A plan already at the bound -- the optimum, where the
motor-space line keeps every limit -- is not solved again.

TOPP's timings of the straight pose path and of the motor-space line of a rest-to-rest problem
(:func:`yardstick_lines`, :mod:`planner.trajopt.starts`) are the durations a plan must not
exceed: a line still faster than every solution is returned itself, as knots, when it holds
every limit on the dense check after a stretch that holds its rate limits exactly
(:func:`faster_line`, :func:`planner.trajopt.refine.stretch_sampled`: as knots, two about each
TOPP gridpoint, the line overshoots its acceleration by a few per cent inside the ramps, so this
is the exception; the NLP can end up to ~1.5 % above the fastest line at 20 knots and large
accelerations).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from . import refine
from .guess import resample
from .outcome import Outcome, StartFailedError, run_start
from .problem import PlanOptions, TrajectoryProblem
from .starts import TimedLine, rest_to_rest, straight_lines

__all__ = [
    "ACTIVE_SLACK",
    "REGRID_ROUNDS",
    "REGRID_TRIGGER",
    "faster_line",
    "regrid_best",
    "regrid_wanted",
    "yardstick_lines",
]

#: Relative distance from its bound within which a limit counts as binding on a returned timed
#: line (``stats.active_constraints``; the NLP's own rows use their multipliers instead).
ACTIVE_SLACK = 1e-4

#: Re-solves of the fastest plan with its knots moved to its acceleration switches
#: (:func:`planner.trajopt.refine.regrid`), each kept while it shortens the plan (not with
#: ``smooth_ends``: the knots gathered at the ends would steepen the ramps of the accelerations).
REGRID_ROUNDS = 2

#: ``T / bound - 1`` above which a plan is regridded (:func:`regrid_wanted`): a plan within it
#: of the bang-bang bound is at the optimum to a quarter of the planner's 0.2 % target, and a
#: regrid could gain at most that much.
REGRID_TRIGGER = 5e-4


def regrid_wanted(duration: float, bound: float | None) -> bool:
    """Whether a plan of ``duration`` (s) is measurably above ``bound`` (s), the bang-bang
    bound of the limits its NLP solves (no plan is faster): ``duration > bound (1 +``
    :data:`REGRID_TRIGGER` ``)``, or no bound to measure against (waypoints)."""
    return bound is None or duration > bound * (1.0 + REGRID_TRIGGER)


def regrid_best(
    problem: TrajectoryProblem,
    options: PlanOptions,
    specs: list[Any],
    best: Outcome,
    bound: float | None,
    notes: list[str],
) -> tuple[Outcome, list[Outcome]]:
    """``best`` regridded while that shortens it (at most :data:`REGRID_ROUNDS` solves, each
    only while :func:`regrid_wanted` of ``bound``), and every regridded outcome solved (their
    counts go into the statistics); ``notes`` says what moved."""
    polished: list[Outcome] = []
    for _ in range(REGRID_ROUNDS):
        if not regrid_wanted(best.traj.duration, bound):
            break
        finer = regridded(problem, options, specs, best)
        if finer is not None:
            polished.append(finer)
        if finer is None or finer.traj.duration >= best.traj.duration:
            break
        notes.append(
            f"knots moved to the acceleration switches: {best.traj.duration:.6g} s -> "
            f"{finer.traj.duration:.6g} s"
        )
        best = finer
    return best, polished


def regridded(
    problem: TrajectoryProblem, options: PlanOptions, specs: list[Any], best: Outcome
) -> Outcome | None:
    """``best`` solved again with its knots moved to its acceleration switches
    (:func:`planner.trajopt.refine.regrid`; the same NLP, new grid fractions), from its own
    trajectory resampled on the new grid; ``None`` when that solve fails."""
    acceleration = problem.limits.acceleration
    fractions = refine.regrid(best.structure, best.fractions, best.traj, acceleration)
    mu = best.tr.unpack(best.sol.x)[2]
    x0 = resample(best.tr, problem, fractions, best.traj, best.structure, mu)
    try:
        return run_start(
            problem, options, specs, (best.tr, best.structure, fractions), x0, None, best.start
        )
    except StartFailedError:
        return None


def yardstick_lines(
    problem: TrajectoryProblem, options: PlanOptions, notes: list[str]
) -> list[TimedLine]:
    """The TOPP-timed straight lines of a rest-to-rest ``problem`` (its stated limits) that
    keep every path limit: the NLP's line starts and the durations a plan must not exceed
    (:func:`faster_line`). Empty (with the reason in ``notes``) for a moving start or a jerk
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


def faster_line(
    problem: TrajectoryProblem,
    options: PlanOptions,
    lines: list[TimedLine],
    best: Outcome,
    notes: list[str],
) -> Outcome | None:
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


def _slower_line(line: TimedLine, stretched: float, best: Outcome) -> str:
    """The note of a timed line that, holding its rate limits between TOPP's gridpoints,
    is no faster than the NLP's plan."""
    return (
        f"{line.name} ({line.duration:.6g} s) not returned: holding its rate limits between "
        f"TOPP's gridpoints it takes {stretched:.6g} s or more, the NLP's plan "
        f"{best.traj.duration:.6g} s"
    )
