"""Benchmark of the free-path trajectory optimiser (`planner.plan_trajectory`).

Prints, for the Tsai-Tahmasebi robot (r = 0.1 m, L = 0.25 m) moving from its home pose to a
shifted, tilted goal under |qdot| <= 0.5 m/s, |qddot| <= 5 m/s^2:

* the one-off per-model setup (the knot Functions and their derivatives, and their C
  compilation when a compiler is found and the disk cache does not hold them yet);
* cold solve at 50 knots (NLP built and cached beforehand; median of repeats) against the
  300 ms target, and warm replanning to a goal moved by 5 mm against the 50 ms target;
* the duration ratio to `time_optimal_along_path` on the straight path between the same poses;
* solve time against knots (25, 50, 100, 200), with the NLP construction time per grid;
* replanning from motion at 50 knots (`planner.replan`): from the plan to the benchmark's goal,
  ``--replans`` (default 20) replans at random times in [10 %, 80 %] of its duration to goals
  moved by N(0, 3 mm) per axis; median, p90 and max of the wall and CPU time of `replan`, of
  its IPOPT time and its iterations, and how many replans ran out of their iteration budget
  (``REPLAN_MAX_ITERATIONS``), against the 10 ms target (on a quiet machine);
* for rest-to-rest cases under |qdot| <= 0.5 m/s, |qddot| <= 2 m/s^2 (the issue's lift-and-tilt
  and cross-over, and this benchmark's own start and goal), the planned duration over the
  bang-bang bound max_j T_j, over TOPP on the straight pose path and over TOPP on the
  motor-space line, the start that won, and cold and warm (goal moved by 5 mm) solve times;
* new geometry: the wall time of the first plan on each of a few new designs (other platform
  radius, limb length and axis angle) against a plan on the known design (the knot blocks take
  the geometry as an input, so a new design compiles nothing: target at most 2x), with the
  number of C compiler runs; with ``--cold-cache`` also the first plan in a fresh process with an
  empty compile cache (the one-time compilation);
* against the fine-grid collocation reference of ``collocation_reference.py`` (the two bound
  cases and the shipped bend scenario): the plan's T over the bound, over TOPP on the straight
  pose path and on the motor-space line (``nan`` where a line breaks a limit), and over the
  reference, and the reference's own ratio to the bound (``--reference-intervals``, 0 skips).

Run: ``python benchmarks/bench_trajopt.py [--hessian exact|limited-memory] [--repeats 3]
[--interpreted] [--cold-cache]`` (``--interpreted``: CasADi's virtual machine, as on a machine
without a C compiler). Times are wall-clock medians; the machine is shared, so repeat runs vary.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from planner import (
    InfeasibleProblemError,
    MotorLimits,
    PlanOptions,
    SingularityMargin,
    plan_trajectory,
    replan,
    time_optimal_along_path,
)
from planner.trajopt import _compiled
from planner.trajopt.problem import grid_structure, state_problem
from planner.trajopt.replan import REPLAN_MAX_ITERATIONS
from planner.trajopt.transcription import transcription
from screwkin import Pose
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi
from screwkin.pose import exp_so3, log_so3

MODEL = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
LIMITS = MotorLimits(velocity=0.5, acceleration=5.0)
MARGIN = SingularityMargin(inverse=0.2, forward=0.05)
START = Pose(np.array([0.0, 0.0, 0.18]), np.eye(3))
GOAL = Pose.from_rotvec(np.array([0.05, 0.03, 0.2]), np.array([0.1, 0.0, 0.2]))
MOVED = Pose.from_rotvec(np.array([0.055, 0.03, 0.2]), np.array([0.1, 0.0, 0.2]))


def build_time(knots: int, options: PlanOptions) -> float:
    problem = state_problem(MODEL, START, GOAL, LIMITS, MARGIN, (), "time", None, None, options)
    t0 = time.perf_counter()
    transcription(MODEL, grid_structure(problem, options, knots), problem.limit_set.items)
    return time.perf_counter() - t0


def straight(n: int = 100) -> Pose:
    s = np.linspace(0.0, 1.0, n)
    d = log_so3(GOAL.rotation @ START.rotation.T)
    return Pose(
        START.position + s[:, None] * (GOAL.position - START.position),
        exp_so3(s[:, None] * d) @ START.rotation,
    )


CASES = {
    "lift_and_tilt": (
        Pose.from_rotvec(np.array([0.0, 0.0, 0.17]), np.zeros(3)),
        Pose.from_rotvec(np.array([0.03, -0.02, 0.21]), np.array([0.15, -0.1, 0.3])),
    ),
    "cross_over": (
        Pose.from_rotvec(np.array([-0.04, 0.03, 0.2]), np.array([0.1, 0.1, -0.3])),
        Pose.from_rotvec(np.array([0.04, -0.03, 0.19]), np.array([-0.1, -0.05, 0.3])),
    ),
    "bench_goal": (START, GOAL),
}


def optimum_table(options: PlanOptions, knots: int = 50) -> None:
    limits = MotorLimits(velocity=0.5, acceleration=2.0)
    print()
    print(f"rest-to-rest at {knots} knots, |qdot| <= 0.5 m/s, |qddot| <= 2 m/s^2:")
    print(
        f"{'case':>14} {'T s':>8} {'T/bound':>8} {'T/pose':>8} {'T/motor':>8} {'start':>11} "
        f"{'cold ms':>8} {'wall ms':>8} {'warm ms':>8}"
    )
    for name, (a, b) in CASES.items():
        t0 = time.perf_counter()
        cold = plan_trajectory(MODEL, a, b, limits, MARGIN, knots=knots, options=options)
        wall = time.perf_counter() - t0
        moved = Pose(b.position + np.array([0.005, 0.0, 0.0]), b.rotation)
        warm = plan_trajectory(
            MODEL, a, moved, limits, MARGIN, knots=knots, options=options, warm_start=cold
        )
        lines = cold.stats.line_durations
        ratio = {k: cold.duration / v for k, v in lines.items()}
        print(
            f"{name:>14} {cold.duration:>8.4f} {cold.stats.bound_ratio:>8.4f} "
            f"{ratio.get('pose_line', np.nan):>8.4f} {ratio.get('motor_line', np.nan):>8.4f} "
            f"{cold.stats.start:>11} {1e3 * cold.stats.solve_time:>8.1f} {1e3 * wall:>8.1f} "
            f"{1e3 * warm.stats.solve_time:>8.1f}"
        )


def replan_table(options: PlanOptions, n: int, knots: int = 50) -> None:
    base = plan_trajectory(MODEL, START, GOAL, LIMITS, MARGIN, knots=knots, options=options)
    rng = np.random.default_rng(12)
    walls, cpus, solves, iters, broken, hit, failed = [], [], [], [], 0, 0, 0
    replan(base, 0.5 * base.duration, GOAL, options=options)  # the replan solver's first build
    load = os.getloadavg()[0]
    for _ in range(n):
        t = rng.uniform(0.1, 0.8) * base.duration
        goal = Pose(GOAL.position + rng.normal(0.0, 0.003, 3), GOAL.rotation)
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            new = replan(base, t, goal, options=options)
        except InfeasibleProblemError:
            failed += 1
            continue
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        solves.append(new.stats.solve_time)
        iters.append(new.stats.iterations)
        broken += not new.stats.check.ok
        hit += new.stats.budget_exhausted
    print()
    print(
        f"replanning from motion at {knots} knots, {n} replans (random t, goal moved ~3 mm; "
        f"budget {REPLAN_MAX_ITERATIONS} IPOPT iterations; load {load:.1f}):"
    )
    print(f"{'':>10} {'wall ms':>8} {'cpu ms':>7} {'ipopt ms':>9} {'iters':>6}")
    stats = (("median", np.median), ("p90", lambda v: np.percentile(v, 90)), ("max", np.max))
    for name, f in stats:
        print(
            f"{name:>10} {1e3 * f(walls):>8.1f} {1e3 * f(cpus):>7.1f} {1e3 * f(solves):>9.1f} "
            f"{f(iters):>6.0f}"
        )
    print(
        f"  budget hit in {hit} of {n} (returned a limit-holding fallback), no plan in {failed}; "
        f"dense check broken in {broken}; target: wall <= 10 ms on a quiet machine"
    )


NEW_DESIGNS = ((0.105, 0.26, 0.0), (0.095, 0.24, 0.1), (0.11, 0.27, -0.15))

_COLD = """
import time, numpy as np
t0 = time.perf_counter()
from planner import MotorLimits, PlanOptions, SingularityMargin, plan_trajectory
from screwkin import Pose
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi
a = Pose(np.array([0.0, 0.0, 0.18]), np.eye(3))
b = Pose.from_rotvec(np.array([0.05, 0.03, 0.2]), np.array([0.1, 0.0, 0.2]))
lim, mar = MotorLimits(velocity=0.5, acceleration=5.0), SingularityMargin(inverse=0.2, forward=0.05)
t1 = time.perf_counter()
for r in (0.1, 0.105):
    plan_trajectory(TsaiTahmasebi.symmetric(r, 0.25), a, b, lim, mar, knots=50)
    t2 = time.perf_counter()
    print(f"{t2 - t1:.2f}")
    t1 = t2
"""


class _CountingPopen:
    """``subprocess.Popen`` counting the compiler runs of :mod:`planner.trajopt._compiled`."""

    def __init__(self) -> None:
        self.real, self.calls = subprocess.Popen, 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        return self.real(*args, **kwargs)


def new_geometry(options: PlanOptions, repeats: int, cold_cache: bool, knots: int = 50) -> None:
    """First plans on new designs against plans on the known one (wall time, s)."""
    known = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        plan_trajectory(MODEL, START, GOAL, LIMITS, MARGIN, knots=knots, options=options)
        known.append(time.perf_counter() - t0)
    counter = _CountingPopen()
    _compiled.subprocess.Popen = counter
    firsts = []
    try:
        for r, length, angle in NEW_DESIGNS:
            model = TsaiTahmasebi.symmetric(r, length, axis_angle=angle)
            t0 = time.perf_counter()
            plan_trajectory(model, START, GOAL, LIMITS, MARGIN, knots=knots, options=options)
            firsts.append(time.perf_counter() - t0)
    finally:
        _compiled.subprocess.Popen = counter.real
    base = float(np.median(known))
    print()
    print(f"new geometry at {knots} knots (warm compile cache, {os.getloadavg()[0]:.2f} load):")
    print(f"  plan on the known design: {base:.3f} s (median of {repeats})")
    for (r, length, angle), t in zip(NEW_DESIGNS, firsts, strict=True):
        print(
            f"  first plan, r = {r} m, L = {length} m, axis angle {angle} rad: {t:.3f} s "
            f"= {t / base:.2f}x the known design"
        )
    print(f"  C compiler runs for the new designs: {counter.calls} (target: 0; plan <= 2x)")
    if cold_cache:
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "SCREWPLAN_CACHE": cache}
            t0 = time.perf_counter()
            out = subprocess.run(
                [sys.executable, "-c", _COLD],
                env=env,
                cwd=Path(__file__).resolve().parent.parent,
                capture_output=True,
                text=True,
                check=True,
            )
            total = time.perf_counter() - t0
        first, second = (float(v) for v in out.stdout.split())
        print(
            f"  fresh process, empty cache: first plan {first:.1f} s (SX generation and the "
            f"one-time C compilation), then a new design {second:.2f} s; {total:.1f} s in all"
        )


def reference_table(options: PlanOptions, intervals: int, knots: int = 50) -> None:
    """The plan against the fine-grid collocation reference (``collocation_reference.py``):
    the issue's two bound cases and the shipped bend scenario (its own limits and knots)."""
    from collocation_reference import bang_bang_bound as ref_bound
    from collocation_reference import case as reference_case
    from collocation_reference import solve_reference

    print()
    print(f"against the collocation reference (N = {intervals} intervals, several guesses):")
    print(
        f"{'case':>14} {'knots':>5} {'T s':>8} {'ref T s':>8} {'T/bound':>8} {'T/pose':>8} "
        f"{'T/motor':>8} {'T/ref':>8} {'ref/bnd':>8} {'start':>12} {'ref guess':>12}"
    )
    for name, n in (("lift_and_tilt", knots), ("cross_over", knots), ("bend", 40)):
        c = reference_case(name)
        plan = plan_trajectory(
            c.model, c.start, c.goal, c.limits, c.margin, knots=n, options=options
        )
        ref = solve_reference(c, intervals)
        lines = plan.stats.line_durations
        bound = ref_bound(c)
        print(
            f"{name:>14} {n:>5} {plan.duration:>8.4f} {ref.duration:>8.4f} "
            f"{plan.duration / bound:>8.4f} {plan.duration / lines.get('pose_line', np.nan):>8.4f} "
            f"{plan.duration / lines.get('motor_line', np.nan):>8.4f} "
            f"{plan.duration / ref.duration:>8.4f} {ref.duration / bound:>8.5f} "
            f"{plan.stats.start:>12} {ref.guess:>12}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hessian", default="exact", choices=["limited-memory", "exact"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--knots", type=int, nargs="*", default=[25, 50, 100, 200])
    ap.add_argument("--interpreted", action="store_true", help="do not compile to C")
    ap.add_argument("--replans", type=int, default=20, help="replans from motion (0: skip)")

    ap.add_argument("--cold-cache", action="store_true", help="also time an empty compile cache")
    ap.add_argument(
        "--reference-intervals",
        type=int,
        default=200,
        help="grid intervals of the collocation reference (0: skip that table)",
    )
    args = ap.parse_args()
    options = PlanOptions(hessian=args.hessian, compiled=not args.interpreted)

    setup = build_time(4, options)
    problem = state_problem(MODEL, START, GOAL, LIMITS, MARGIN, (), "time", None, None, options)
    structure = grid_structure(problem, options, 4)
    compiled = transcription(MODEL, structure, problem.limit_set.items).compiled
    print(f"hessian: {args.hessian}, repeats: {args.repeats}, compiled blocks: {compiled}")
    print(f"one-off per-model setup (knot Functions, C compilation if not cached): {setup:.2f} s")
    print(
        f"{'knots':>6} {'build s':>9} {'solve ms':>9} {'wall ms':>9} {'iters':>6} "
        f"{'re-solves':>9} {'T s':>8} {'warm ms':>8} {'warm it':>8}"
    )
    topp = time_optimal_along_path(MODEL, straight(), LIMITS, MARGIN)
    results = {}
    for n in args.knots:
        b = build_time(n, options)
        solves, walls, warms = [], [], []
        try:
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                cold = plan_trajectory(MODEL, START, GOAL, LIMITS, MARGIN, knots=n, options=options)
                walls.append(time.perf_counter() - t0)
                solves.append(cold.stats.solve_time)
                warm = plan_trajectory(
                    MODEL, START, MOVED, LIMITS, MARGIN, knots=n, options=options, warm_start=cold
                )
                warms.append(warm.stats.solve_time)
        except InfeasibleProblemError as exc:
            print(f"{n:>6} {b:>9.2f}  failed: solver status {exc.status}")
            continue
        results[n] = cold
        print(
            f"{n:>6} {b:>9.2f} {1e3 * np.median(solves):>9.1f} {1e3 * np.median(walls):>9.1f} "
            f"{cold.stats.iterations:>6} {cold.stats.refinements:>9} {cold.duration:>8.4f} "
            f"{1e3 * np.median(warms):>8.1f} {warm.stats.iterations:>8}"
        )
    print()
    print(f"time_optimal_along_path on the straight path: T = {topp.duration:.4f} s")
    for n, tr in results.items():
        print(f"  knots {n:>4}: free-path T / straight-path T = {tr.duration / topp.duration:.4f}")
    if 50 in results:
        print()
        print("targets at 50 knots: cold solve <= 300 ms, warm replanning <= 50 ms (see table)")
    if args.replans > 0:
        replan_table(options, args.replans)
    optimum_table(options)
    new_geometry(options, args.repeats, args.cold_cache)
    if args.reference_intervals > 0:
        reference_table(options, args.reference_intervals)


if __name__ == "__main__":
    main()
