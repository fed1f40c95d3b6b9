"""Benchmark of the free-path trajectory optimiser (`planner.plan_trajectory`).

Prints, for the Tsai-Tahmasebi robot (r = 0.1 m, L = 0.25 m) moving from its home pose to a
shifted, tilted goal under |qdot| <= 0.5 m/s, |qddot| <= 5 m/s^2:

* the one-off per-model setup (the knot Functions and their derivatives, and their C
  compilation when a compiler is found and the disk cache does not hold them yet);
* cold solve at 50 knots (NLP built and cached beforehand; median of repeats) against the
  300 ms target, and warm replanning to a goal moved by 5 mm against the 50 ms target;
* the duration ratio to `time_optimal_along_path` on the straight path between the same poses;
* solve time against knots (25, 50, 100, 200), with the NLP construction time per grid;
* for rest-to-rest cases under |qdot| <= 0.5 m/s, |qddot| <= 2 m/s^2 (the issue's lift-and-tilt
  and cross-over, and this benchmark's own start and goal), the planned duration over the
  bang-bang bound max_j T_j, over TOPP on the straight pose path and over TOPP on the
  motor-space line, the start that won, and cold and warm (goal moved by 5 mm) solve times.
* against the fine-grid collocation reference of ``collocation_reference.py`` (the two bound
  cases and the shipped bend scenario): the plan's T over the bound, over TOPP on the straight
  pose path and on the motor-space line (``nan`` where a line breaks a limit), and over the
  reference, and the reference's own ratio to the bound (``--reference-intervals``, 0 skips).

Run: ``python benchmarks/bench_trajopt.py [--hessian exact|limited-memory] [--repeats 3]
[--interpreted]`` (``--interpreted``: CasADi's virtual machine, as on a machine without a C
compiler). Times are wall-clock medians; the machine is shared, so repeat runs vary.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from planner import (
    InfeasibleProblemError,
    MotorLimits,
    PlanOptions,
    SingularityMargin,
    plan_trajectory,
    time_optimal_along_path,
)
from planner.trajopt.problem import grid_structure, state_problem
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
    optimum_table(options)
    if args.reference_intervals > 0:
        reference_table(options, args.reference_intervals)


if __name__ == "__main__":
    main()
