"""Tests of planning from a moving start, replanning, smooth ends and jerk limits.

The checks are independent of the planner: continuity at the switch compares the states of the
old and the new plan (and of their splice from both sides), every limit is measured afresh on a
plain resampled copy of the plan (not the planner's cached check), motor velocities by finite
differences of the inverse kinematics of the sampled poses, jerks by third divided differences
of the same (a divided difference is a B-spline average of the third derivative, so it bounds
it from below and never exceeds its sup), and the double-integrator time by brute force.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from planner import (
    MotorLimits,
    PlannedTrajectory,
    PlanOptions,
    SingularityMargin,
    plan_trajectory,
    replan,
    splice,
    time_optimal_along_path,
)
from planner.errors import InfeasibleProblemError, InvalidArgumentError, UnsupportedLimitError
from planner.trajectory.result import KnotTrajectory
from planner.trajectory.verification import check_trajectory
from planner.trajopt.dense import CHUNKS, KnotSampler, chunk_sizes
from planner.trajopt.replan import REPLAN_MAX_ITERATIONS
from planner.trajopt.starts import bang_bang_bound, double_integrator_time, pose_line
from screwkin import Pose
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi

KNOTS = 25
TOL = 1e-3
MODEL = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
LIMITS = MotorLimits(velocity=0.5, acceleration=5.0)
MARGIN = SingularityMargin(inverse=0.2, forward=0.05)
HOME = Pose(np.array([0.0, 0.0, 0.18]), np.eye(3))
GOAL = Pose.from_rotvec(np.array([0.05, 0.03, 0.2]), np.array([0.1, 0.0, 0.2]))


def fresh_check(traj: KnotTrajectory, limits: MotorLimits = LIMITS):
    """Every limit at 1 kHz on a plain copy (no planner statistics to reuse)."""
    plain = KnotTrajectory(
        traj.model, traj.knot_times, traj.knot_poses, traj.knot_twists, traj.knot_twist_rates
    )
    return check_trajectory(plain, limits, MARGIN, rate=1000.0, tolerance=TOL)


def fd_motors(traj: KnotTrajectory, dt: float = 1e-3) -> tuple[np.ndarray, float]:
    """Motor coordinates by inverse kinematics on a uniform grid, and its step."""
    n = int(np.floor(traj.duration / dt))
    t = np.arange(n + 1) * dt
    return np.asarray(MODEL.inverse_kinematics(traj.pose_at(t)), dtype=float), dt


@pytest.fixture(scope="module")
def base() -> PlannedTrajectory:
    return plan_trajectory(MODEL, HOME, GOAL, LIMITS, MARGIN, knots=KNOTS)


@pytest.fixture(scope="module")
def replans(base):
    rng = np.random.default_rng(3)
    out = []
    for frac in (0.3, 0.55):
        t = frac * base.duration
        goal = Pose(GOAL.position + rng.normal(0.0, 0.004, 3), GOAL.rotation)
        out.append((t, goal, replan(base, t, goal)))
    return out


def test_replan_is_continuous_at_the_switch(base, replans):
    for t, goal, new in replans:
        assert new.pose_at(0.0).position == pytest.approx(base.pose_at(t).position, abs=1e-12)
        assert new.pose_at(0.0).rotation == pytest.approx(base.pose_at(t).rotation, abs=1e-12)
        assert new.twist_at(0.0) == pytest.approx(base.twist_at(t), abs=1e-9)
        assert new.twist_rate_at(0.0) == pytest.approx(base.twist_rate_at(t), abs=1e-9)
        assert new.pose_at(new.duration).position == pytest.approx(goal.position, abs=1e-9)
        assert np.abs(new.twist_at(new.duration)).max() < 1e-9
        assert new.stats.warm_started and new.stats.start == "warm_start"
        # The splice is the old plan before t and the new one after it.
        joined = splice(base, new, t)
        assert joined.duration == pytest.approx(t + new.duration)
        for s in (0.3 * t, 0.999 * t):
            assert joined.pose_at(s).position == pytest.approx(base.pose_at(s).position, abs=1e-9)
            assert joined.twist_at(s) == pytest.approx(base.twist_at(s), abs=1e-7)
        for s in (1e-4, 0.5 * new.duration):
            assert joined.twist_at(t + s) == pytest.approx(new.twist_at(s), abs=1e-7)
            assert joined.twist_rate_at(t + s) == pytest.approx(new.twist_rate_at(s), abs=1e-6)


def test_replan_holds_every_limit(replans):
    for _, _, new in replans:
        assert not new.stats.budget_exhausted
        assert new.stats.iterations <= REPLAN_MAX_ITERATIONS
        check = fresh_check(new)
        assert check.ok, check.broken
        q, dt = fd_motors(new)
        qdot = np.diff(q, axis=0) / dt
        assert np.abs(qdot).max() <= 0.5 * (1 + TOL)
        inv = np.asarray(MODEL.inverse_margins(new.pose_at(np.linspace(0, new.duration, 200))))
        assert inv.min() >= MARGIN.inverse * (1 - TOL)


def test_replan_bound_from_the_compiled_kinematics_is_the_models(replans):
    """A replan's bang-bang bound evaluates the switch and the goal by the old plan's compiled
    knot kinematics: the same bound as by the model's inverse kinematics and Jacobians."""
    for _, _, new in replans:
        assert new.stats.bound is not None
        assert new.stats.bound == pytest.approx(bang_bang_bound(new.problem), rel=1e-10)


def test_replan_keeps_the_old_plans_limit_set_unless_the_reach_margin_changes(base):
    """What a replan reuses of the old plan: its LimitSet and row specifications, unless the
    options ask for other model rows (another reach margin: then a LimitSet of its own)."""
    t = 0.4 * base.duration
    new = replan(base, t, GOAL, max_iterations=1)
    assert new.problem.limit_set is base.problem.limit_set
    assert new.problem.rows() is base.problem.rows()
    other = replan(base, t, GOAL, options=PlanOptions(reach_margin=0.02), max_iterations=1)
    assert other.problem.limit_set is not base.problem.limit_set
    reach = [i for i in other.problem.limit_set.items if i.name == "reach"]
    assert [i.margin for i in reach] == [0.02]


def test_state_at_is_the_pose_twist_and_twist_rate_at_once(base):
    """The replan's one-evaluation state of a plan: the pose, twist and twist rate of their own
    methods, the twist rate also the central difference of the twist and the twist's linear
    part that of the position."""
    t = np.linspace(0.05, 0.95, 7) * base.duration
    poses, twists, rates = base.state_at(t)
    assert poses.position == pytest.approx(base.pose_at(t).position, abs=1e-15)
    assert poses.rotation == pytest.approx(base.pose_at(t).rotation, abs=1e-15)
    assert twists == pytest.approx(base.twist_at(t), abs=1e-15)
    assert rates == pytest.approx(base.twist_rate_at(t), abs=1e-15)
    h = 1e-6
    fd_rate = (base.twist_at(t + h) - base.twist_at(t - h)) / (2 * h)
    assert rates == pytest.approx(fd_rate, abs=1e-4 * (1 + np.abs(rates).max()))
    fd_v = (base.pose_at(t + h).position - base.pose_at(t - h).position) / (2 * h)
    assert twists[:, 3:6] == pytest.approx(fd_v, abs=1e-7)
    pose, xi, rate = base.state_at(float(t[2]))
    assert pose.position == pytest.approx(poses.position[2], abs=1e-15)
    assert xi == pytest.approx(twists[2], abs=1e-15) and rate == pytest.approx(rates[2], abs=1e-15)


def moved(dx: float) -> Pose:
    return Pose(GOAL.position + np.array([dx, 0.0, 0.0]), GOAL.rotation)


@pytest.mark.parametrize("budget", [1, 2])
def test_replan_out_of_budget_returns_a_limit_holding_plan(base, budget):
    """With a budget too small to converge the replan returns the last iterate (1 iteration
    here) or the shifted remainder of the old plan (2: that iterate breaks a limit between
    knots), flagged; either reaches the new goal from the switch state and holds every limit."""
    t, goal = 0.3 * base.duration, moved(0.001)
    new = replan(base, t, goal, max_iterations=budget)
    assert new.stats.budget_exhausted and new.stats.iterations <= budget
    assert any("budget" in note for note in new.stats.notes)
    assert fresh_check(new).ok
    assert new.twist_at(0.0) == pytest.approx(base.twist_at(t), abs=1e-9)
    assert new.twist_rate_at(0.0) == pytest.approx(base.twist_rate_at(t), abs=1e-9)
    assert new.pose_at(new.duration).position == pytest.approx(goal.position, abs=1e-9)
    assert np.abs(new.twist_at(new.duration)).max() < 1e-9
    full = replan(base, t, goal)
    assert not full.stats.budget_exhausted
    assert full.duration <= new.duration * (1 + 1e-6)


def test_replan_out_of_budget_without_a_limit_holding_plan_says_so(base):
    """The goal moved back by 6 mm late in the motion: the shifted remainder brakes beyond the
    acceleration limit and one iteration does not repair it."""
    t, goal = 0.7 * base.duration, moved(-0.006)
    with pytest.raises(InfeasibleProblemError, match="budget of 1 iterations"):
        replan(base, t, goal, max_iterations=1)
    assert fresh_check(replan(base, t, goal)).ok


def test_planner_sampler_matches_the_model(replans):
    """The planner's dense sampler (compiled knot kinematics, exact time derivatives) against
    the model's numpy methods (``qddot`` by a central difference of ``M``, ~1e-9 relative)."""
    new = replans[0][2]
    assert isinstance(new._evaluator, KnotSampler)
    plain = KnotTrajectory(
        MODEL, new.knot_times, new.knot_poses, new.knot_twists, new.knot_twist_rates
    )
    a, b = new.sample_at_rate(1000.0), plain.sample_at_rate(1000.0)
    assert len(a.times) > 128  # more than one chunk of the mapped block
    for name, tol in (("q", 1e-12), ("qdot", 1e-12), ("inverse_margins", 1e-12)):
        assert getattr(a, name) == pytest.approx(getattr(b, name), abs=tol)
    assert a.forward_margin == pytest.approx(b.forward_margin, abs=1e-12)
    assert a.qddot == pytest.approx(b.qddot, abs=1e-7)
    # Every chunking: a few states, a remainder of each chunk size, several chunks.
    for k in (1, 2, 9, 40, 161):
        assert 0 <= sum(chunk_sizes(k)) - k < min(CHUNKS)
        t = np.linspace(0.0, new.duration, k)
        a, b = new.sample(t), plain.sample(t)
        assert a.q == pytest.approx(b.q, abs=1e-12)
        assert a.qdot == pytest.approx(b.qdot, abs=1e-12)
        assert a.forward_margin == pytest.approx(b.forward_margin, abs=1e-12)
    # A pose out of reach: the sampler declines (NaN), the model names the limb.
    far = Pose(np.array([[0.0, 0.0, 0.5]]), np.eye(3)[None])
    assert new._evaluator(far, np.zeros((1, 6)), np.zeros((1, 6))) is None
    # A pickled copy drops the compiled evaluator and samples with the model.
    fast = KnotTrajectory(
        MODEL,
        new.knot_times,
        new.knot_poses,
        new.knot_twists,
        new.knot_twist_rates,
        evaluator=new._evaluator,
    )
    copy = pickle.loads(pickle.dumps(fast))
    assert copy._evaluator is None
    assert copy.sample(a.times[:5]).qddot == pytest.approx(b.qddot[:5], abs=1e-12)


def test_spliced_motion_holds_every_limit(base, replans):
    t, _, new = replans[0]
    check = fresh_check(splice(base, new, t))
    assert check.ok, check.broken


def test_moving_start_plan(base):
    t = 0.4 * base.duration
    xi0, a0 = base.twist_at(t), base.twist_rate_at(t)
    moving = plan_trajectory(
        MODEL,
        base.pose_at(t),
        GOAL,
        LIMITS,
        MARGIN,
        knots=KNOTS,
        start_twist=xi0,
        start_twist_rate=a0,
    )
    assert moving.twist_at(0.0) == pytest.approx(xi0, abs=1e-9)
    assert moving.twist_rate_at(0.0) == pytest.approx(a0, abs=1e-9)
    assert fresh_check(moving).ok
    assert any("line starts skipped" in note for note in moving.stats.notes)
    assert moving.stats.start == "min_jerk"
    # No motion reaches the goal faster than the motors' double-integrator bound; by the
    # principle of optimality the rest of the old plan is a candidate, so about as fast.
    assert moving.stats.bound <= moving.duration
    assert moving.duration <= (base.duration - t) * (1 + 5e-3)


def test_start_twist_validation():
    with pytest.raises(InvalidArgumentError, match="start_twist"):
        plan_trajectory(MODEL, HOME, GOAL, LIMITS, MARGIN, knots=KNOTS, start_twist=[0.0, 1.0])
    with pytest.raises(InvalidArgumentError, match="start_twist_rate"):
        plan_trajectory(
            MODEL, HOME, GOAL, LIMITS, MARGIN, knots=KNOTS, start_twist_rate=[np.nan] * 6
        )
    # 2 m/s of platform speed drives some motor far beyond 0.5 m/s.
    with pytest.raises(InvalidArgumentError, match=r"start_twist.*velocity\["):
        plan_trajectory(
            MODEL, HOME, GOAL, LIMITS, MARGIN, knots=KNOTS, start_twist=[0, 0, 0, 2.0, 0, 0]
        )
    with pytest.raises(InvalidArgumentError, match=r"start_twist_rate.*acceleration\["):
        plan_trajectory(
            MODEL,
            HOME,
            GOAL,
            LIMITS,
            MARGIN,
            knots=KNOTS,
            start_twist=[0, 0, 0, 0.01, 0, 0],
            start_twist_rate=[0, 0, 0, 50.0, 0, 0],
        )
    with pytest.raises(InvalidArgumentError, match="smooth_ends"):
        plan_trajectory(MODEL, HOME, GOAL, LIMITS, MARGIN, knots=KNOTS, smooth_ends="yes")


def test_replan_arguments(base):
    with pytest.raises(InvalidArgumentError, match="t"):
        replan(base, -0.1, GOAL)
    with pytest.raises(InvalidArgumentError, match="t"):
        replan(base, base.duration + 1.0, GOAL)
    with pytest.raises(InvalidArgumentError, match="trajectory"):
        replan(object(), 0.1, GOAL)  # type: ignore[arg-type]
    for bad in (0, 2.5, True):
        with pytest.raises(InvalidArgumentError, match="max_iterations"):
            replan(base, 0.1, GOAL, max_iterations=bad)  # type: ignore[arg-type]


def test_smooth_ends(base):
    smooth = plan_trajectory(MODEL, HOME, GOAL, LIMITS, MARGIN, knots=KNOTS, smooth_ends=True)
    T = smooth.duration
    for s in (0.0, T):
        assert np.abs(smooth.twist_rate_at(s)).max() < 1e-9
        assert np.abs(smooth.twist_at(s)).max() < 1e-9
    # The motor accelerations vanish at the ends (independently: second differences of the
    # IK 1 ms from each end are O(dt * jerk)); the plain plan's do not.
    for traj, small in ((smooth, True), (base, False)):
        tt = np.array([0.0, 1e-3, 2e-3, traj.duration - 2e-3, traj.duration - 1e-3, traj.duration])
        q = np.asarray(MODEL.inverse_kinematics(traj.pose_at(tt)))
        acc = np.abs(np.array([q[0] - 2 * q[1] + q[2], q[3] - 2 * q[4] + q[5]]) / 1e-6).max()
        assert (acc < 0.5) if small else (acc > 2.0)
    assert fresh_check(smooth).ok
    assert smooth.duration >= base.duration * (1 - 1e-3)


def test_jerk_held_on_dense_check():
    jerk = 150.0
    limits = MotorLimits(velocity=0.5, acceleration=5.0, jerk=jerk)
    traj = plan_trajectory(MODEL, HOME, GOAL, limits, MARGIN, knots=KNOTS, smooth_ends=True)
    assert fresh_check(traj, limits).ok
    assert any("jerk" in note for note in traj.stats.notes)
    q, dt = fd_motors(traj, 2e-3)
    third = (q[4:] - 2 * q[3:-1] + 2 * q[1:-3] - q[:-4]) / (2 * dt**3)
    assert np.abs(third).max() <= jerk * (1 + TOL)
    # ... and it binds (the limit is not vacuous here).
    assert np.abs(third).max() >= 0.5 * jerk


def test_topp_refuses_jerk_by_name():
    limits = MotorLimits(velocity=0.5, acceleration=5.0, jerk=150.0)
    with pytest.raises(UnsupportedLimitError, match="jerk"):
        time_optimal_along_path(MODEL, pose_line(HOME, GOAL), limits, MARGIN)


def brute_double_integrator(d: float, v0: float, v: float, a: float) -> float:
    """Least time over accelerate(-cruise)-brake profiles on a fine grid of switch times."""
    best = np.inf
    for sign in (1.0, -1.0):
        for t1 in np.linspace(0.0, 2.0, 8001):
            vp = v0 + sign * a * t1
            if abs(vp) > v + 1e-12:
                break
            x1 = v0 * t1 + 0.5 * sign * a * t1**2
            t3 = abs(vp) / a
            rest = d - x1 - vp * t3 / 2
            if abs(abs(vp) - v) < 1e-9 and rest * vp >= 0:
                best = min(best, t1 + t3 + abs(rest) / v)
            elif abs(rest) < 1e-4:
                best = min(best, t1 + t3)
    return best


@pytest.mark.parametrize(
    "d, v0", [(0.05, 0.3), (0.05, -0.3), (-0.02, 0.4), (0.3, 0.2), (0.0, 0.3), (0.1, 0.0)]
)
def test_double_integrator_time(d, v0):
    got = double_integrator_time(np.array([d]), np.array([v0]), 0.5, 2.0)[0]
    assert got == pytest.approx(brute_double_integrator(d, v0, 0.5, 2.0), abs=2e-3)


def test_scenario_smooth_ends_key(tmp_path):
    from planner.app.scenario import load_scenario
    from planner.errors import ScenarioError

    text = """\
[scenario]
name = "smooth"

[robot]
model = "tsai_tahmasebi"
platform_radius_m = 0.10
limb_length_m = 0.25
branches = [1, 1, 1]

[limits]
velocity_m_per_s = 0.5
acceleration_m_per_s2 = 5.0

[margin]
inverse = 0.2
forward = 0.05

[task]
kind = "point_to_point"
start = { position_m = [0.0, 0.0, 0.17], rotvec_deg = [0.0, 0.0, 0.0] }
goal = { position_m = [0.05, 0.02, 0.17], rotvec_deg = [0.0, 0.0, 20.0] }

[planner]
knots = 20
smooth_ends = VALUE
"""
    path = tmp_path / "s.toml"
    path.write_text(text.replace("VALUE", "true"))
    assert load_scenario(path).planner.smooth_ends is True
    path.write_text(text.replace("VALUE", "1"))
    with pytest.raises(ScenarioError, match="smooth_ends"):
        load_scenario(path)


def test_replan_on_a_lower_mobility_robot():
    """ThreeRPS: the replan stays on the motion manifold (revolute constraints to 1e-9 m) and
    is continuous at the switch to the manifold projection of the first knot (the old plan's
    state between knots leaves the manifold by its interpolation error only)."""
    from planner import PlatformBounds
    from screwkin.manipulators.three_rps.model import ThreeRPS

    rps = ThreeRPS.symmetric()
    limits = MotorLimits(velocity=0.2, acceleration=2.0)
    margin = SingularityMargin(inverse=0.0, forward=0.05)
    bounds = PlatformBounds(speed_max=0.12)
    start, goal = rps.complete_pose(0.25, 0.0, 0.0), rps.complete_pose(0.28, 0.15, -0.1)
    old = plan_trajectory(rps, start, goal, limits, margin, knots=30, bounds=bounds)
    t = 0.4 * old.duration
    new = replan(old, t, rps.complete_pose(0.275, 0.13, -0.08))
    assert new.pose_at(0.0).position == pytest.approx(old.pose_at(t).position, abs=1e-12)
    assert new.twist_at(0.0) == pytest.approx(old.twist_at(t), abs=1e-8)
    assert new.twist_rate_at(0.0) == pytest.approx(old.twist_rate_at(t), abs=1e-6)
    plain = KnotTrajectory(
        rps, new.knot_times, new.knot_poses, new.knot_twists, new.knot_twist_rates
    )
    assert check_trajectory(plain, limits, margin, bounds, tolerance=TOL).ok
    c = np.asarray(rps.constraint_residuals(new.pose_at(np.linspace(0, new.duration, 2000))))
    assert np.abs(c).max() <= 1e-9
