"""The free-path planner across motor accelerations from 10 to 1e12 m/s^2.

The README's start and goal with acceleration 60 m/s^2 used to end in
``Maximum_Iterations_Exceeded`` and "no trajectory holds every limit", and limits of
1e4-1e12 m/s^2 failed erratically. Here every acceleration plans (or fails with a typed error
that does not claim infeasibility), the plan holds the true limits at 1 kHz (checked afresh,
with new limit objects), it is never faster than the bang-bang bound of the true limits
(computed here from the motor displacements), and at 60 m/s^2 it is within 0.5 % of TOPP's
timing of the straight pose path (computed here) in a bounded number of iterations.
"""

from __future__ import annotations

import numpy as np
import pytest

from planner import (
    InfeasibleProblemError,
    MotorLimits,
    SingularityMargin,
    plan_trajectory,
    time_optimal_along_path,
)
from planner.trajectory.verification import check_trajectory
from planner.trajopt.plan import RAMP_INTERVALS, _kinematic_limits
from planner.trajopt.problem import PlanOptions, state_problem
from screwkin import Pose
from screwkin.manipulators import TsaiTahmasebi
from screwkin.pose import exp_so3, log_so3

ROBOT = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25, branches=(1, 1, 1))
START = Pose.from_rotvec([-0.06, -0.02, 0.17], [0.0, 0.0, 0.0])
GOAL = Pose.from_rotvec([0.06, 0.03, 0.17], np.radians([0.0, 0.0, 30.0]))
V = 0.6


def limits(a: float) -> MotorLimits:
    return MotorLimits(velocity=V, acceleration=a, lower=-0.45, upper=0.45)


def margin() -> SingularityMargin:
    return SingularityMargin(inverse=0.2, forward=0.05)


def bang_bang(a: float) -> float:
    d = np.abs(ROBOT.inverse_kinematics(GOAL) - ROBOT.inverse_kinematics(START))
    return float(np.max(np.where(d <= V**2 / a, 2 * np.sqrt(d / a), d / V + V / a)))


def pose_line(n: int = 101) -> Pose:
    s = np.linspace(0.0, 1.0, n)
    d = log_so3(GOAL.rotation @ START.rotation.T)
    return Pose(
        START.position + s[:, None] * (GOAL.position - START.position),
        exp_so3(s[:, None] * d) @ START.rotation,
    )


def holds_true_limits(traj, a: float) -> None:
    check = check_trajectory(traj, limits(a), margin(), rate=1000.0, tolerance=1e-3)
    assert check.ok, check.broken
    smp = traj.sample_at_rate(5000.0)
    assert np.all(np.abs(smp.qdot) <= V * (1 + 1e-3))
    assert np.all(np.abs(smp.qddot) <= a * (1 + 1e-3))


def test_acceleration_60_plans_near_the_timed_line() -> None:
    traj = plan_trajectory(ROBOT, START, GOAL, limits(60.0), margin())
    topp = time_optimal_along_path(ROBOT, pose_line(), limits(60.0), margin())
    assert traj.stats.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    # within 0.5 % of the timed line (0.40 % measured at 50 knots; the line as knots would
    # break the acceleration limit inside its ramps, see planner.trajopt.refine.stretch_sampled)
    assert bang_bang(60.0) * (1 - 1e-9) <= traj.duration <= topp.duration * 1.005
    assert traj.stats.iterations < 400
    holds_true_limits(traj, 60.0)


@pytest.mark.parametrize("a", [1e1, 1e2, 1e3, 1e4, 1e6, 1e8, 1e10, 1e12])
def test_acceleration_sweep_plans_or_fails_typed(a: float) -> None:
    try:
        traj = plan_trajectory(ROBOT, START, GOAL, limits(a), margin(), knots=30)
    except InfeasibleProblemError as exc:  # the problem is feasible: never claimed infeasible
        assert "no trajectory holds every limit" not in str(exc)
        pytest.fail(f"the solver failed at a = {a:g}: {exc}")
    assert traj.duration >= bang_bang(a) * (1 - 1e-9)
    assert traj.stats.bound == pytest.approx(bang_bang(a), rel=1e-12)
    holds_true_limits(traj, a)


def test_kinematic_cap_of_the_acceleration() -> None:
    """The NLP's acceleration is capped at ``v (knots - 1) / (RAMP_INTERVALS t_kin)``, ``t_kin
    = max |dq| / v`` (computed here), only when the limit is above it."""
    dq = np.abs(ROBOT.inverse_kinematics(GOAL) - ROBOT.inverse_kinematics(START))
    knots = 30
    cap = V * (knots - 1) / (RAMP_INTERVALS * dq.max() / V)
    for a, want in ((1e6, cap), (0.5 * cap, 0.5 * cap)):
        problem = state_problem(
            ROBOT, START, GOAL, limits(a), margin(), (), "time", None, None, PlanOptions()
        )
        got = _kinematic_limits(problem, knots)
        assert np.allclose(got.acceleration, want, rtol=1e-12)
        assert (got is problem.limits) == (a < cap)
