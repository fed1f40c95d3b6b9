"""Where a warm replan's time goes: a manual CPU-time split of `planner.replan` at 50 knots.

From the plan of ``bench_trajopt.py`` (Tsai-Tahmasebi, |qdot| <= 0.5 m/s, |qddot| <= 5 m/s^2)
it runs ``--replans`` replans at random times in [10 %, 80 %] of its duration to goals moved by
N(0, 3 mm) per axis (the replan section of ``bench_trajopt.py``) and prints, per replan, the
median CPU time of each part (ms) and its share of the whole:

* setup for the new state: ``state_problem`` (validation, the LimitSet), the goal check, the
  bang-bang bound, the row specifications, the grid and its cached NLP, the shifted guess of the
  old plan (primal and dual), the NLP bounds;
* IPOPT: the solver call, split into CasADi's function evaluations (f, g, grad_f, jac_g,
  hess_l, from the solver's statistics) and IPOPT's own linear algebra (the rest), with the
  iterations;
* the trajectory through the knots, the dense 1 kHz check, the result (binding rows, stats);
* everything else (the difference to the whole replan).

With ``--cprofile`` it also prints cProfile's top functions by cumulative time over the same
replans. The times are CPU (``time.process_time``) with the load beside them.

Run: ``python benchmarks/profile_replan.py [--replans 20] [--cprofile]``.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_trajopt import GOAL, LIMITS, MARGIN, MODEL, START

from planner import PlanOptions, plan_trajectory, replan
from planner.trajopt import bounded, outcome, problem, refine, transcription
from planner.trajopt import replan as replan_module
from screwkin import Pose

EVALUATIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


class Split:
    """CPU time (s) and calls per part, summed over the replans."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.iterations = 0

    def wrap(self, owner: Any, name: str, label: str) -> None:
        """Replace ``owner.name`` by a timed call of itself under ``label``."""
        inner: Callable[..., Any] = getattr(owner, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            c0 = time.process_time()
            try:
                return inner(*args, **kwargs)
            finally:
                self.cpu[label] += time.process_time() - c0
                self.calls[label] += 1

        setattr(owner, name, timed)

    def wrap_ipopt(self) -> None:
        """Time ``Transcription.solve`` and read the function evaluations off the solver."""
        inner = transcription.Transcription.solve

        def timed(tr: Any, *args: Any, **kwargs: Any) -> Any:
            c0 = time.process_time()
            sol = inner(tr, *args, **kwargs)
            self.cpu["ipopt (solver call)"] += time.process_time() - c0
            self.calls["ipopt (solver call)"] += 1
            warm = len(args) > 3 and args[3] is not None
            stats = tr._solver(warm, kwargs.get("ipopt", ())).stats()
            for e in EVALUATIONS:
                self.cpu[f"  eval {e[4:]}"] += stats.get(f"t_proc_{e}", 0.0)
                self.calls[f"  eval {e[4:]}"] += stats.get(f"n_call_{e}", 0)
            self.iterations += sol.iterations
            return sol

        transcription.Transcription.solve = timed  # type: ignore[method-assign]


def install(split: Split) -> None:
    """Wrap the replan's parts where :mod:`planner.trajopt.replan` and
    :mod:`planner.trajopt.bounded` call them."""
    split.wrap(replan_module, "state_problem", "setup: state_problem")
    split.wrap(replan_module, "_check_targets", "setup: goal check")
    split.wrap(replan_module, "bang_bang_bound", "setup: bang-bang bound")
    split.wrap(replan_module, "shifted_guess", "setup: shifted guess")
    split.wrap(problem.TrajectoryProblem, "rows", "setup: row specs")
    split.wrap(bounded, "grid_structure", "setup: grid structure")
    split.wrap(bounded, "transcription", "setup: NLP (cached)")
    split.wrap(refine, "bounds", "setup: NLP bounds")
    split.wrap_ipopt()
    split.wrap(bounded, "knot_trajectory", "knot trajectory")
    split.wrap(refine, "verify", "dense 1 kHz check")
    split.wrap(refine, "tighten", "tighten rows")
    split.wrap(outcome.Outcome, "result", "result (binding rows, stats)")


def cases(base: Any, n: int) -> list[tuple[float, Pose]]:
    rng = np.random.default_rng(12)
    out = []
    for _ in range(n):
        t = rng.uniform(0.1, 0.8) * base.duration
        out.append((t, Pose(GOAL.position + rng.normal(0.0, 0.003, 3), GOAL.rotation)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--replans", type=int, default=20)
    ap.add_argument("--knots", type=int, default=50)
    ap.add_argument("--cprofile", action="store_true", help="also print cProfile's top 30")
    args = ap.parse_args()
    options = PlanOptions()
    base = plan_trajectory(MODEL, START, GOAL, LIMITS, MARGIN, knots=args.knots, options=options)
    todo = cases(base, args.replans)
    replan(base, 0.5 * base.duration, GOAL, options=options)  # the replan solver's first build
    for t, goal in todo:  # once unmeasured: every cache warm
        replan(base, t, goal, options=options)
    split = Split()
    install(split)
    totals = []
    load = os.getloadavg()[0]
    for t, goal in todo:
        c0 = time.process_time()
        replan(base, t, goal, options=options)
        totals.append(time.process_time() - c0)
    n = len(todo)
    whole = float(np.sum(totals))
    print(
        f"replan at {args.knots} knots, {n} replans: CPU ms per replan (mean over replans; "
        f"median {1e3 * np.median(totals):.1f}, max {1e3 * np.max(totals):.1f}), "
        f"{split.iterations / n:.1f} IPOPT iterations; load {load:.1f}"
    )
    print(f"{'part':>32} {'ms':>7} {'share':>6} {'calls':>6}")
    top = 0.0
    order = [k for k in split.cpu if k.startswith("setup")]
    order += ["ipopt (solver call)", *(f"  eval {e[4:]}" for e in EVALUATIONS)]
    order += [k for k in split.cpu if not k.startswith(("setup", "ipopt", "  eval"))]
    evals = 0.0
    for label in order:
        ms = 1e3 * split.cpu[label] / n
        if label.startswith("  eval"):
            evals += split.cpu[label]
        else:
            top += split.cpu[label]
        share, calls = split.cpu[label] / whole, split.calls[label] / n
        print(f"{label:>32} {ms:>7.2f} {share:>6.1%} {calls:>6.1f}")
    own = split.cpu["ipopt (solver call)"] - evals
    print(f"{'  IPOPT own (linear algebra)':>32} {1e3 * own / n:>7.2f} {own / whole:>6.1%}")
    rest = whole - top
    print(f"{'other':>32} {1e3 * rest / n:>7.2f} {rest / whole:>6.1%}")
    print(f"{'whole replan':>32} {1e3 * whole / n:>7.2f} {1.0:>6.1%}")
    if args.cprofile:
        prof = cProfile.Profile()
        prof.enable()
        for t, goal in todo:
            replan(base, t, goal, options=options)
        prof.disable()
        pstats.Stats(prof).sort_stats("cumulative").print_stats(30)


if __name__ == "__main__":
    main()
