"""Time-optimal timing along a fixed path: planner.topp.toppath against the toppra package.

Both solve the same problem: the motor spline through the IK of the same path poses (scipy
``CubicSpline`` here, ``toppra.SplineInterpolator`` there, both not-a-knot), per-axis velocity
and acceleration limits, the same 100 uniform gridpoints, rest to rest; toppra with its
``seidel`` solver wrapper. Timings are medians over repeats in one run.

* "solve": toppra's ``compute_parameterization`` (its constraint data were evaluated on the path
  when the ``TOPPRA`` object was built) against ``planner.topp.toppath.solve_timing`` (which also
  evaluates ``q'``, ``q''`` on the grid and builds the stage rows);
* "end to end": toppra from motor knots (interpolator, constraints, algorithm object, solve)
  against ``time_optimal_along_path`` from poses (IK, splines, travel and margin checks on the
  path, solve).

The planner rows: ``checks=0`` and ``checks=1`` on toppra's grid exactly (``tolerance=None``);
``default`` is what ``time_optimal_along_path`` does unless told otherwise: the 100 points plus
the path knots, one interior check, and adaptive checks until the limits are certified to hold
within 1 % everywhere (its "solve" is ``solve_timing_adaptive``: every solve, bound and
refinement). A third case, a fast sweep on a sparse grid, makes the adaptive loop refine.

A fourth case adds motor force limits (a 20 kg payload, ``force`` 1.3 times the static peak):
toppra's ``JointTorqueConstraint`` (interpolation scheme) is fed the inverse dynamics in motor
coordinates (forward kinematics, the twist from the Jacobians, ``xi_dot`` from ``qddot`` minus
its velocity-product part, ``model.inverse_dynamics``; docs/forces.md), timed once (its
per-gridpoint callbacks take seconds); the planner's force rows come from the batched
``path_force_coefficients``. The planner's "default" row samples the force between check points
(``sampled``), which is not part of the certified excess.

Run: ``python benchmarks/bench_toppath.py``.
"""

from __future__ import annotations

import functools
import time

import _timing
import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint

from planner import MotorLimits, SingularityMargin, time_optimal_along_path
from planner.limits import Dynamics, LimitSet
from planner.topp.toppath import discretisation_bound, solve_timing, solve_timing_adaptive
from planner.trajectory.path import SplinePath
from screwkin import PlatformInertia
from screwkin.dynamics import motor_accelerations
from screwkin.manipulators import TsaiTahmasebi
from screwkin.pose import Pose, exp_so3

REPEATS = 60
GRIDPOINTS = 100


#: ``median_time(fn)``: median over REPEATS single calls of ``fn``, s (one untimed call first).
median_time = functools.partial(_timing.median_time, number=1, repeats=REPEATS)


def tt_path(n=30):
    """The test loop of ``tests/test_toppath.py`` (its copy stays there: tests do not import
    benchmarks)."""
    s = np.linspace(0, 1, n)
    pos = np.stack(
        [0.05 * np.sin(2 * np.pi * s), 0.04 * (1 - np.cos(2 * np.pi * s)), 0.15 + 0.02 * s], 1
    )
    rv = np.stack([0.1 * np.sin(np.pi * s), 0.1 * s, 0.2 * s], 1)
    return Pose(pos, exp_so3(rv))


def toppra_solver(path: SplinePath, limits: MotorLimits, grid: np.ndarray):
    spline = toppra.SplineInterpolator(path.s, path.q_knots)
    vel = toppra.constraint.JointVelocityConstraint(
        np.stack([-limits.velocity, limits.velocity], 1)
    )
    acc = toppra.constraint.JointAccelerationConstraint(
        np.stack([-limits.acceleration, limits.acceleration], 1)
    )
    return toppra.algorithm.TOPPRA([vel, acc], spline, gridpoints=grid, solver_wrapper="seidel")


def toppra_duration(algo, grid):
    _, sd, _ = algo.compute_parameterization(0, 0)
    return float(np.sum(2 * np.diff(grid) / (sd[1:] + sd[:-1])))


def run_case(name, model, poses, limits, margin, gridpoints=GRIDPOINTS):
    grid = np.linspace(0, 1, gridpoints)
    limits = limits.bind(model)
    path = SplinePath(model, poses)
    algo = toppra_solver(path, limits, grid)
    t_ref = toppra_duration(algo, grid)
    rows = []
    for checks in (0, 1):
        traj = time_optimal_along_path(
            model, poses, limits, margin, gridpoints=grid, interior_checks=checks, tolerance=None
        )
        bound = discretisation_bound(path, limits, traj.timing, checks)
        solve = median_time(lambda c=checks: solve_timing(path, limits, grid, c))
        total = median_time(
            lambda c=checks: time_optimal_along_path(
                model, poses, limits, margin, gridpoints=grid, interior_checks=c, tolerance=None
            )
        )
        rows.append((f"checks={checks}", traj, bound, solve, total))
    # The default grid: the uniform points and the path knots.
    start = np.union1d(grid, path.s) if gridpoints == GRIDPOINTS else grid
    given = None if gridpoints == GRIDPOINTS else grid
    traj = time_optimal_along_path(model, poses, limits, margin, gridpoints=given)
    bound = discretisation_bound(path, limits, traj.timing, 1)
    solve = median_time(lambda: solve_timing_adaptive(path, limits, start))
    total = median_time(
        lambda: time_optimal_along_path(model, poses, limits, margin, gridpoints=given)
    )
    rows.append(("default", traj, bound, solve, total))
    ref_solve = median_time(lambda: algo.compute_parameterization(0, 0))
    ref_total = median_time(
        lambda: toppra_solver(path, limits, grid).compute_parameterization(0, 0)
    )
    print(f"\n{name}: {len(poses)} path poses, {gridpoints} gridpoints, {path.n_motors} motors")
    print(
        f"  toppra (seidel)          duration {t_ref:.6f} s   solve {1e3 * ref_solve:7.3f} ms"
        f"   end to end {1e3 * ref_total:7.3f} ms"
    )
    for label, traj, bound, solve, total in rows:
        dur = traj.duration
        print(
            f"  {'planner (' + label + ')':<24} duration {dur:.6f} s   solve {1e3 * solve:7.3f} ms"
            f"   end to end {1e3 * total:7.3f} ms"
        )
        print(
            f"  {'':<24} duration ratio {dur / t_ref:.6f} (<= 1.01)   solve-time ratio "
            f"{solve / ref_solve:.3f} (<= 3)   end-to-end ratio {total / ref_total:.3f}"
        )
        print(
            f"  {'':<24} knots {len(traj.timing.s)}   certified excess {100 * bound.excess:.3f} %"
        )


def torque_solver(model, path, limits, inertia, grid):
    """toppra with velocity, acceleration and JointTorqueConstraint limits (module docstring)."""
    from toppra.constraint import DiscretizationType

    def inv_dyn(q, qd, qdd):
        k = int(np.argmin(np.linalg.norm(path.q_knots - q, axis=1)))
        pose = model.forward_kinematics(q, path.poses[k])
        Jx, Jq = (np.asarray(J, dtype=float) for J in model.jacobians(pose))
        M = np.linalg.solve(Jq, Jx)
        xi = np.linalg.solve(M, qd)
        h = motor_accelerations(model, pose, xi, np.zeros(6))[1]
        xid = np.linalg.solve(M, qdd - h)
        return np.asarray(model.inverse_dynamics(pose, xi, xid, inertia)).reshape(-1)

    spline = toppra.SplineInterpolator(path.s, path.q_knots)
    constraints = [
        toppra.constraint.JointVelocityConstraint(np.stack([-limits.velocity, limits.velocity], 1)),
        toppra.constraint.JointAccelerationConstraint(
            np.stack([-limits.acceleration, limits.acceleration], 1)
        ),
        toppra.constraint.JointTorqueConstraint(
            inv_dyn,
            np.stack([-limits.force, limits.force], 1),
            np.zeros(6),
            discretization_scheme=DiscretizationType.Interpolation,
        ),
    ]
    return toppra.algorithm.TOPPRA(constraints, spline, gridpoints=grid, solver_wrapper="seidel")


def run_force_case(name, model, poses, inertia, factor=1.3):
    grid = np.linspace(0, 1, GRIDPOINTS)
    path = SplinePath(model, poses)
    static = np.abs(Dynamics(inertia).static(model, path.poses)).max()
    limits = MotorLimits(velocity=0.5, acceleration=5.0, force=factor * static).bind(model)
    t0 = time.perf_counter()
    algo = torque_solver(model, path, limits, inertia, grid)
    t_ref = toppra_duration(algo, grid)
    ref_total = time.perf_counter() - t0
    free = time_optimal_along_path(model, poses, MotorLimits(velocity=0.5, acceleration=5.0))
    print(
        f"\n{name}: {len(poses)} path poses, {GRIDPOINTS} gridpoints, force {limits.force[0]:.1f} N"
    )
    print(
        f"  toppra (seidel, torque)  duration {t_ref:.6f} s   end to end (once) "
        f"{1e3 * ref_total:9.1f} ms   (without the force limit {free.duration:.6f} s)"
    )
    dyn = Dynamics(inertia)
    for label, kw in (
        ("checks=0", dict(gridpoints=grid, interior_checks=0, tolerance=None)),
        ("default", {}),
    ):

        def call(kw=kw):
            return time_optimal_along_path(model, poses, limits, inertia=inertia, **kw)

        traj = call()
        total = _timing.median_time(call, number=1, repeats=5)
        smp = traj.sample_at_rate(1000)
        ex = LimitSet.build(model, limits, dynamics=dyn).excess(smp)
        dense = max(v.max() for k, v in ex.items() if k.startswith("force"))
        print(
            f"  {'planner (' + label + ')':<24} duration {traj.duration:.6f} s   end to end "
            f"{1e3 * total:9.1f} ms   ratio {traj.duration / t_ref:.6f} (<= 1.01)"
        )
        print(f"  {'':<24} knots {len(traj.timing.s)}   force excess at 1 kHz {100 * dense:.3f} %")


def main():
    toppra.setup_logging("WARNING")
    tt = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
    run_case(
        "Tsai-Tahmasebi, loop with tilt",
        tt,
        tt_path(30),
        MotorLimits(velocity=0.3, acceleration=2.0),
        SingularityMargin(inverse=0.2, forward=0.05),
    )
    run_case(
        "Tsai-Tahmasebi, per-axis limits",
        tt,
        tt_path(60),
        MotorLimits(velocity=[0.3, 0.2, 0.3, 0.25, 0.3, 0.3], acceleration=[2, 1, 2, 1.5, 2, 2]),
        None,
    )
    run_case(
        "Tsai-Tahmasebi, sparse grid (refined)",
        tt,
        tt_path(30),
        MotorLimits(velocity=0.6, acceleration=1.0),
        None,
        gridpoints=30,
    )
    run_force_case(
        "Tsai-Tahmasebi, loop with a 20 kg payload and force limits",
        tt,
        tt_path(30),
        PlatformInertia.from_com(20.0, np.diag([0.05, 0.05, 0.08]), (0.0, 0.0, 0.03)),
    )


if __name__ == "__main__":
    main()
