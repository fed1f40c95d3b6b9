"""Tests of the free-path trajectory optimiser (`planner.trajopt.plan`).

Every check recomputes what it verifies independently of the optimiser: motor positions by the
model's inverse kinematics of the resampled poses, motor rates by finite differences of those,
margins by the model, bang-bang times in closed form, and the fixed-path optimum by
`time_optimal_along_path`. All tests share one grid size so the NLP is built once per process.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from planner import (
    FootDisk,
    FootPolygon,
    InfeasibleProblemError,
    LimitViolationError,
    MotorLimits,
    PlannedTrajectory,
    PlanOptions,
    PlatformBounds,
    SingularityMargin,
    Trajectory,
    plan_trajectory,
    time_optimal_along_path,
)
from planner.errors import InvalidArgumentError
from planner.trajectory.result import motor_rates
from planner.trajopt._compiled import compiler
from planner.trajopt.guess import straight_guess
from planner.trajopt.knot_kinematics import knot_function
from planner.trajopt.problem import grid_structure, state_problem, uniform_fractions
from planner.trajopt.solve import nlp_parameters
from planner.trajopt.transcription import transcription
from screwkin import Pose
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi
from screwkin.pose import exp_so3, log_so3

KNOTS = 25
RATE = 1000.0
TOL = 1e-3  # the planner's default check tolerance (relative)

MODEL = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
LIMITS = MotorLimits(velocity=0.5, acceleration=5.0, lower=-0.4, upper=0.4)
FREE_LIMITS = MotorLimits(velocity=0.5, acceleration=5.0)
MARGIN = SingularityMargin(inverse=0.2, forward=0.05)


def plan(*args, **kwargs) -> PlannedTrajectory:
    return plan_trajectory(*args, **kwargs)


HOME = Pose(np.array([0.0, 0.0, 0.18]), np.eye(3))
GOAL = Pose.from_rotvec(np.array([0.05, 0.03, 0.2]), np.array([0.1, 0.0, 0.2]))


@pytest.fixture(scope="module")
def min_time() -> PlannedTrajectory:
    return plan(MODEL, HOME, GOAL, LIMITS, MARGIN, knots=KNOTS)


def straight_poses(a: Pose, b: Pose, n: int = 60) -> Pose:
    s = np.linspace(0.0, 1.0, n)
    d = log_so3(b.rotation @ a.rotation.T)
    return Pose(
        a.position + s[:, None] * (b.position - a.position), exp_so3(s[:, None] * d) @ a.rotation
    )


def resampled(traj, rate: float = RATE):
    """Motor positions by IK at ``rate`` and their central-difference rates (independent)."""
    n = int(np.floor(traj.duration * rate))
    t = np.arange(n + 1) / rate
    poses = traj.pose_at(t)
    q = np.asarray(MODEL.inverse_kinematics(poses))
    dt = 1.0 / rate
    qdot = (q[2:] - q[:-2]) / (2 * dt)
    qddot = (q[2:] - 2 * q[1:-1] + q[:-2]) / dt**2
    return poses, q, qdot, qddot


def assert_limits_hold(traj, limits=LIMITS, margin=MARGIN, extra=2e-3):
    """Limits hold at 1 kHz through the IK (``extra``: finite-difference error allowance)."""
    poses, q, qdot, qddot = resampled(traj)
    assert np.all(q <= limits.upper + 1e-9) and np.all(q >= limits.lower - 1e-9)
    assert np.all(np.abs(qdot) <= limits.velocity * (1 + TOL + extra))
    assert np.all(np.abs(qddot) <= limits.acceleration * (1 + TOL + extra))
    inv = np.asarray(MODEL.inverse_margins(poses))
    fwd = np.asarray(MODEL.forward_margin(poses))
    assert inv.min() >= margin.inverse * (1 - TOL)
    assert fwd.min() >= margin.forward * (1 - TOL)


# -- building blocks ------------------------------------------------------------------------------


def test_knot_kinematics_match_ik_differences_and_trajectory_rates():
    """qdot = Jq^-1 Jx xi and the analytic qddot against IK finite differences / motor_rates."""
    kf = knot_function(MODEL).function
    rng = np.random.default_rng(3)
    for _ in range(5):
        r = rng.uniform(-0.2, 0.2, 3)
        x = np.concatenate(
            [[0.01, -0.02, 0.17], r, rng.uniform(-0.5, 0.5, 6), rng.uniform(-3, 3, 6)]
        )
        out = kf(x, ca.DM.eye(3))
        q, qdot, qddot = (np.asarray(o).ravel() for o in out[:3])
        pose = Pose.from_rotvec(x[:3], r)
        np.testing.assert_allclose(q, MODEL.inverse_kinematics(pose), atol=1e-12)
        xi, xid = x[6:12], x[12:18]

        def q_at(t, x=x, xi=xi, xid=xid, pose=pose):
            # second-order motion with twist xi and twist rate xid (left increments)
            w = t * xi[:3] + t**2 / 2 * xid[:3]
            p = x[:3] + t * xi[3:] + t**2 / 2 * xid[3:]
            return MODEL.inverse_kinematics(Pose(p, exp_so3(w) @ pose.rotation))

        e = 1e-4
        fd1 = (q_at(e) - q_at(-e)) / (2 * e)
        fd2 = (q_at(e) - 2 * q_at(0.0) + q_at(-e)) / e**2
        np.testing.assert_allclose(qdot, fd1, atol=1e-7)
        np.testing.assert_allclose(qddot, fd2, atol=1e-4)
        batch = Pose(pose.position[None], pose.rotation[None])
        qd_ref, qdd_ref = motor_rates(MODEL, batch, xi[None], xid[None])
        np.testing.assert_allclose(qdot, qd_ref[0], atol=1e-10)
        np.testing.assert_allclose(qddot, qdd_ref[0], atol=1e-6)


def _full_transcription(compiled: bool):
    """A small two-phase NLP with every optional constraint family and objective term."""
    limits = MotorLimits(
        velocity=0.5,
        acceleration=5.0,
        lower=-0.4,
        upper=0.4,
        jerk=200.0,
        foot_speed=0.6,
        foot_acceleration=6.0,
        foot_regions=(
            FootDisk((0.2, 0.0), 0.2),
            FootPolygon([[-0.3, -0.3], [0.3, -0.3], [0.3, 0.3], [-0.3, 0.3]]),
            FootDisk((-0.1, -0.17), 0.25),
        ),
    )
    bounds = PlatformBounds(z_min=0.1, z_max=0.22, tilt_max=0.6, spherical_cone=1.2)
    via = Pose.from_rotvec(np.array([-0.03, 0.04, 0.17]), np.array([0.0, 0.1, 0.0]))
    weights = {"time": 1.0, "effort": 0.3, "margin": 0.2}
    options = PlanOptions(compiled=compiled)
    problem = state_problem(
        MODEL, HOME, GOAL, limits, MARGIN, [via], weights, None, bounds, options
    )
    structure = grid_structure(problem, options, 8)
    tr = transcription(MODEL, structure, problem.limit_set.items)
    fractions = uniform_fractions(structure)
    p = nlp_parameters(tr, problem, fractions, options)
    p[9 + 7 + 3] = 1e-2  # a jerk weight large enough to matter
    rng = np.random.default_rng(5)
    x = straight_guess(tr, problem, fractions) + 1e-2 * rng.standard_normal(tr.n_x)
    return tr, x, p, rng.standard_normal(tr.n_g), 0.7


def _derivatives(tr, x, p, lam_g, lam_f):
    d = tr._derivatives
    return (
        np.asarray(d["grad_f"](x, p)[1]).ravel(),
        np.asarray(ca.DM(d["jac_g"](x, p)[1])),
        np.asarray(ca.DM(d["hess_lag"](x, p, lam_f, lam_g))),
    )


def test_explicit_nlp_derivatives_match_casadi_ad():
    """The chain-rule gradient, Jacobian and Hessian against CasADi's AD of the same NLP."""
    tr, x, p, lam_g, lam_f = _full_transcription(compiled=False)
    families = {b.name for b in tr.rows.blocks}
    assert {"jerk", "foot_speed", "foot_acceleration", "tilt", "cone", "reach"} <= families
    assert {"height", "travel", "inverse_margin", "forward_margin", "foot_region"} <= families
    labels = {lab for b in tr.rows.blocks for lab in b.labels}
    assert {"foot_region[0]", "foot_region[1]", "foot_region[2]", "height_max"} <= labels
    nlp = tr.nlp
    lag = lam_f * nlp["f"] + ca.dot(ca.DM(lam_g), nlp["g"])
    ref = ca.Function(
        "ref",
        [nlp["x"], nlp["p"]],
        [
            ca.gradient(nlp["f"], nlp["x"]),
            ca.jacobian(nlp["g"], nlp["x"]),
            ca.triu(ca.hessian(lag, nlp["x"])[0]),
        ],
    )
    expected = [np.asarray(ca.DM(v)) for v in ref(x, p)]
    got = _derivatives(tr, x, p, lam_g, lam_f)
    for name, a, b in zip(("gradient", "jacobian", "hessian"), got, expected, strict=True):
        np.testing.assert_allclose(
            a.reshape(b.shape), b, rtol=0, atol=1e-9 * np.abs(b).max(), err_msg=name
        )
    hess = tr._derivatives["hess_lag"].sparsity_out(0)
    assert np.all(np.asarray(hess.get_triplet()[0]) <= np.asarray(hess.get_triplet()[1]))


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_compiled_blocks_agree_with_interpreted():
    plain = _full_transcription(compiled=False)
    built = _full_transcription(compiled=True)
    assert built[0].compiled and not plain[0].compiled
    for a, b in zip(_derivatives(*built), _derivatives(*plain), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.abs(b).max()))


# -- minimum time ---------------------------------------------------------------------------------


def test_endpoints_and_rest(min_time):
    traj = min_time
    assert isinstance(traj, PlannedTrajectory)
    assert traj.stats.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    for pose, t in ((HOME, 0.0), (GOAL, traj.duration)):
        got = traj.pose_at(t)
        np.testing.assert_allclose(got.position, pose.position, atol=1e-9)
        np.testing.assert_allclose(got.rotation, pose.rotation, atol=1e-9)
        np.testing.assert_allclose(traj.twist_at(t), 0.0, atol=1e-9)
        np.testing.assert_allclose(traj.sample(t).qdot, 0.0, atol=1e-9)


def test_limits_and_margins_hold_at_1khz_through_ik(min_time):
    assert_limits_hold(min_time)
    assert min_time.stats.check.ok
    # the minimum-time plan uses its limits: some motor saturates velocity or acceleration
    assert min_time.stats.active_constraints
    assert any(
        a.startswith(("velocity[", "acceleration[")) for a in min_time.stats.active_constraints
    )


def test_rate_limits_hold_without_slack_between_knots(min_time):
    """The final time scaling leaves no excess of the velocity and acceleration limits, even
    sampled twenty times finer than the planner's own check, and keeps the path."""
    smp = min_time.sample_at_rate(20 * RATE)
    assert np.all(np.abs(smp.qdot) <= LIMITS.velocity)
    assert np.all(np.abs(smp.qddot) <= LIMITS.acceleration)
    k = min_time.stats.time_scale
    assert 1.0 <= k < 1.01
    # stretching back by 1/k gives the solver's timing of the very same path
    t = np.linspace(0.0, min_time.duration, 50)
    unscaled = Trajectory.from_knots(
        MODEL,
        min_time.knot_times / k,
        min_time.knot_poses,
        min_time.knot_twists * k,
        min_time.knot_twist_rates * k**2,
    )
    np.testing.assert_allclose(
        unscaled.pose_at(t / k).position, min_time.pose_at(t).position, atol=1e-12
    )


def test_at_least_as_fast_as_the_fixed_straight_path(min_time):
    topp = time_optimal_along_path(MODEL, straight_poses(HOME, GOAL), LIMITS, MARGIN)
    # the free path may bend; 0.5 % covers the two discretisations (switching ramps over one
    # knot interval and the between-knot tightening)
    assert min_time.duration <= topp.duration * 1.005


def test_strictly_faster_where_the_path_can_bend():
    """A tilt reversal about x: the straight line in SE(3) is not the fastest way."""
    start = Pose.from_rotvec(HOME.position, np.array([-0.35, 0.0, 0.0]))
    goal = Pose.from_rotvec(HOME.position, np.array([0.35, 0.0, 0.0]))
    topp = time_optimal_along_path(MODEL, straight_poses(start, goal), LIMITS, MARGIN)
    traj = plan(MODEL, start, goal, LIMITS, MARGIN, knots=KNOTS)
    assert_limits_hold(traj)
    assert traj.duration < 0.95 * topp.duration


def test_pure_translation_matches_bang_bang_time():
    """An x shift at fixed orientation moves the three x motors by the same distance D and
    leaves the y motors still, so no path beats the 1-D bang-bang time of distance D."""
    D = 0.06
    goal = Pose(HOME.position + np.array([D, 0.0, 0.0]), np.eye(3))
    q0 = MODEL.inverse_kinematics(HOME)
    q1 = MODEL.inverse_kinematics(goal)
    np.testing.assert_allclose(q1 - q0, [D, 0, D, 0, D, 0], atol=1e-12)
    v, a = 0.5, 5.0
    t_bang = D / v + v / a if v**2 / a < D else 2 * np.sqrt(D / a)
    traj = plan(MODEL, HOME, goal, LIMITS, MARGIN, knots=KNOTS)
    assert_limits_hold(traj)
    assert t_bang * (1 - 1e-6) <= traj.duration <= t_bang * 1.02


# -- other objectives, waypoints, replanning -----------------------------------------------------


def test_effort_objective_with_fixed_duration(min_time):
    T = 1.5 * min_time.duration
    traj = plan(MODEL, HOME, GOAL, LIMITS, MARGIN, knots=KNOTS, objective="effort", duration=T)
    assert traj.duration == pytest.approx(T, rel=1e-9)
    assert_limits_hold(traj)

    def effort(tr):
        _, _, _, qddot = resampled(tr)
        return np.sum((qddot / LIMITS.acceleration) ** 2) / RATE

    # slower and smoother than the minimum-time plan, and no worse than a rest-to-rest
    # min-jerk straight line of the same duration
    tau = np.linspace(0, 1, 400)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    dd = log_so3(GOAL.rotation @ HOME.rotation.T)
    line = Pose(
        HOME.position + s[:, None] * (GOAL.position - HOME.position),
        exp_so3(s[:, None] * dd) @ HOME.rotation,
    )
    q = np.asarray(MODEL.inverse_kinematics(line))
    dt = T / (len(tau) - 1)
    qdd = np.gradient(np.gradient(q, dt, axis=0), dt, axis=0)
    line_effort = np.sum((qdd / LIMITS.acceleration) ** 2) * dt
    assert effort(traj) <= line_effort * 1.01
    assert effort(traj) < effort(min_time)


# Two poses whose straight line dips in limb 2's inverse margin (0.633 and 0.631 at the ends,
# 0.618 inside); found by a random search over the workspace.
DIP_START = Pose.from_rotvec(np.array([0.037, 0.096, 0.13]), np.array([-0.549, 0.094, -0.29]))
DIP_GOAL = Pose.from_rotvec(np.array([-0.039, 0.021, 0.134]), np.array([-0.56, 0.207, 0.467]))


def interior_inverse_margin(traj) -> float:
    t = np.linspace(0.0, traj.duration, 401)[1:-1]
    return float(np.asarray(MODEL.inverse_margins(traj.pose_at(t))).min())


def test_goes_around_where_the_straight_line_breaks_the_margin():
    margin = SingularityMargin(inverse=0.622, forward=0.05)
    line = straight_poses(DIP_START, DIP_GOAL, 401)
    inv_line = np.asarray(MODEL.inverse_margins(line)).min(axis=1)
    assert inv_line[0] > 0.622 and inv_line[-1] > 0.622
    assert inv_line.min() < 0.62  # the straight line crosses the margin
    with pytest.raises(LimitViolationError):
        time_optimal_along_path(MODEL, line, FREE_LIMITS, margin)
    traj = plan(MODEL, DIP_START, DIP_GOAL, FREE_LIMITS, margin, knots=KNOTS)
    assert_limits_hold(traj, FREE_LIMITS, margin=margin)
    assert any(a.startswith("inverse_margin") for a in traj.stats.active_constraints)


def test_margin_term_raises_the_smallest_margin():
    T = 1.5
    base = plan(
        MODEL, DIP_START, DIP_GOAL, FREE_LIMITS, MARGIN, knots=KNOTS, objective="effort", duration=T
    )
    mixed = plan(
        MODEL,
        DIP_START,
        DIP_GOAL,
        FREE_LIMITS,
        MARGIN,
        knots=KNOTS,
        objective={"effort": 1.0, "margin": 10.0},
        duration=T,
    )
    assert_limits_hold(mixed, FREE_LIMITS)
    assert interior_inverse_margin(base) < 0.622
    assert interior_inverse_margin(mixed) > interior_inverse_margin(base) + 5e-3


def test_waypoint_is_reached(min_time):
    via = Pose.from_rotvec(np.array([-0.03, 0.04, 0.17]), np.array([0.0, 0.1, 0.0]))
    traj = plan(MODEL, HOME, GOAL, LIMITS, MARGIN, knots=KNOTS, waypoints=[via])
    assert_limits_hold(traj)
    kp = traj.knot_poses
    d = np.linalg.norm(kp.position - via.position, axis=1)
    k = int(np.argmin(d))
    assert d[k] < 1e-9
    np.testing.assert_allclose(kp.rotation[k], via.rotation, atol=1e-9)
    assert 0 < k < len(d) - 1
    # passing through, not stopping, and slower than going straight
    assert np.linalg.norm(traj.knot_twists[k]) > 1e-3
    assert traj.duration > min_time.duration


def test_warm_start_replanning_reaches_the_moved_goal(min_time):
    moved = Pose.from_rotvec(
        GOAL.position + np.array([0.005, -0.003, 0.0]), np.array([0.1, 0, 0.2])
    )
    warm = plan(MODEL, HOME, moved, LIMITS, MARGIN, knots=KNOTS, warm_start=min_time)
    cold = plan(MODEL, HOME, moved, LIMITS, MARGIN, knots=KNOTS)
    assert warm.stats.warm_started and not cold.stats.warm_started
    np.testing.assert_allclose(warm.pose_at(warm.duration).position, moved.position, atol=1e-9)
    assert warm.duration == pytest.approx(cold.duration, rel=1e-3)
    assert warm.stats.iterations < cold.stats.iterations


# -- failures -------------------------------------------------------------------------------------


def test_too_short_a_duration_is_infeasible(min_time):
    with pytest.raises(InfeasibleProblemError) as info:
        plan(
            MODEL,
            HOME,
            GOAL,
            LIMITS,
            MARGIN,
            knots=KNOTS,
            objective="effort",
            duration=0.5 * min_time.duration,
            options=PlanOptions(hessian="limited-memory", ipopt={"max_iter": 150}),
        )
    err = info.value
    assert err.status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert err.active_constraints
    assert any(
        a.startswith(("velocity[", "acceleration[", "dynamics")) for a in err.active_constraints
    )


def test_start_that_breaks_limits_is_rejected_before_solving():
    tight = MotorLimits(velocity=0.5, acceleration=5.0, lower=-0.2, upper=0.2)
    with pytest.raises(LimitViolationError, match="start"):
        plan(MODEL, HOME, GOAL, tight, MARGIN, knots=KNOTS)
    # the goal's inverse margin is 0.543, the start's 0.694
    with pytest.raises(LimitViolationError, match="goal"):
        plan(MODEL, HOME, GOAL, LIMITS, SingularityMargin(inverse=0.6), knots=KNOTS)
    far = Pose(np.array([0.0, 0.0, 0.4]), np.eye(3))
    with pytest.raises(LimitViolationError, match="unreachable"):
        plan(MODEL, HOME, far, LIMITS, MARGIN, knots=KNOTS)


def test_bad_arguments_raise_package_errors():
    with pytest.raises(InvalidArgumentError, match="duration"):
        plan(MODEL, HOME, GOAL, LIMITS, MARGIN, knots=KNOTS, objective="effort")
    with pytest.raises(InvalidArgumentError, match="objective"):
        plan(MODEL, HOME, GOAL, LIMITS, MARGIN, knots=KNOTS, objective="speed")
    with pytest.raises(InvalidArgumentError, match="knots"):
        plan(MODEL, HOME, GOAL, LIMITS, MARGIN, knots=2)
    with pytest.raises(InvalidArgumentError, match="coincides"):
        plan(MODEL, HOME, HOME, LIMITS, MARGIN, knots=KNOTS)
    with pytest.raises(InvalidArgumentError, match="hessian"):
        PlanOptions(hessian="bfgs")
