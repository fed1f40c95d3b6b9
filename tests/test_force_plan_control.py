"""Motor force limits in the free-path planner and in the resolved-rate controller.

The references are independent of the rows under test: ``model.inverse_dynamics`` on a dense
(1 kHz) resample of the planned motion, the fixed-path timing (TOPP) of the planned path, the
platform wrench of :func:`screwkin.dynamics.platform_wrench` by finite differences, and the
inverse dynamics of the closed loop's realised command twists.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from planner import MotorLimits, SingularityMargin, plan_trajectory, time_optimal_along_path
from planner.app.pipeline import plan_scenario, result_of, track_scenario
from planner.app.scenario import load_scenario, scenarios_dir
from planner.control.rrc import ResolvedRateController
from planner.control.simulate import command_sample, simulate
from planner.errors import UnsupportedLimitError
from planner.limits import Dynamics
from planner.limits.force_dynamics import _wrench_linearisation
from planner.trajopt.knot_kinematics import knot_function
from screwkin import PlatformInertia
from screwkin.dynamics import platform_wrench
from screwkin.manipulators import GoughStewart, TsaiTahmasebi
from screwkin.pose import Pose, exp_so3
from screwkin.statics import force_maps

TT = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
GS = GoughStewart.symmetric()
PAYLOAD = PlatformInertia.from_com(25.0, np.diag([0.1, 0.1, 0.15]), (0.0, 0.0, 0.03))
LIFT = scenarios_dir() / "payload_lift.toml"
MARGIN = SingularityMargin(inverse=0.2, forward=0.05)
TT_START = Pose(np.array([0.0, 0.0, 0.13]), np.eye(3))
TT_GOAL = Pose(np.array([0.02, 0.01, 0.20]), exp_so3(np.array([0.0, 0.0, np.deg2rad(20.0)])))
TT_LIMITS = MotorLimits(velocity=2.0, acceleration=80.0, lower=-0.45, upper=0.45)


def dense_forces(traj, model, inertia=PAYLOAD, **kw) -> np.ndarray:
    """``model.inverse_dynamics`` on the trajectory resampled at 1 kHz, ``(N, n_motors)``."""
    s = traj.sample_at_rate(1000.0)
    tau = model.inverse_dynamics(s.poses, s.twists, s.twist_rates, inertia, **kw)
    return np.asarray(tau).reshape(len(s.times), -1)


# -- the knot function and the controller's linearisation ----------------------------------------


@pytest.mark.parametrize("model", [TT, GS], ids=["tsai_tahmasebi", "gough_stewart"])
def test_knot_force_output_is_the_inverse_dynamics_of_the_knot(model) -> None:
    d = Dynamics(PAYLOAD, carriage_mass=0.5)
    kf = knot_function(model, d)
    assert kf.sizes[-1] == model.n_motors and knot_function(model).sizes[-1] == 0
    rng = np.random.default_rng(3)
    R_ref = exp_so3(np.array([0.02, -0.01, 0.1]))
    z = 0.13 if model is TT else 0.25
    for _ in range(3):
        x = np.concatenate(
            [[0.01, -0.01, z], 0.05 * rng.standard_normal(3), rng.standard_normal(12)]
        )
        tau = np.asarray(kf.function(x, R_ref)[-1]).ravel()
        pose = Pose(x[0:3], exp_so3(x[3:6]) @ R_ref)
        ref = model.inverse_dynamics(pose, x[6:12], x[12:18], PAYLOAD, carriage_mass=0.5)
        np.testing.assert_allclose(tau, ref, rtol=1e-9, atol=1e-9)


def test_wrench_linearisation_matches_finite_differences_of_the_platform_wrench() -> None:
    rng = np.random.default_rng(0)
    pose = Pose(np.array([0.01, 0.0, 0.15]), exp_so3(np.array([0.1, -0.2, 0.3])))
    g = np.array([0.0, 0.0, -9.81])
    for _ in range(3):
        xi = rng.standard_normal(6)
        w0, D, MP = _wrench_linearisation(pose, xi, PAYLOAD, g, None)
        np.testing.assert_allclose(w0, platform_wrench(pose, xi, np.zeros(6), PAYLOAD), atol=1e-12)
        h = 1e-6
        fd = np.stack(
            [
                (
                    platform_wrench(pose, xi + h * e, np.zeros(6), PAYLOAD)
                    - platform_wrench(pose, xi - h * e, np.zeros(6), PAYLOAD)
                )
                / (2 * h)
                for e in np.eye(6)
            ],
            axis=1,
        )
        np.testing.assert_allclose(D, fd, atol=1e-6)
        rate = rng.standard_normal(6)
        lin = platform_wrench(pose, xi, rate, PAYLOAD) - w0
        np.testing.assert_allclose(MP @ rate, lin, atol=1e-10)


def test_controller_force_rows_are_the_inverse_dynamics_to_second_order() -> None:
    """The rows ``C xi + rest`` against ``inverse_dynamics(pose, xi, (xi - xi_prev) / dt)``:
    exact in the twist rate, with a remainder quadratic in the twist change."""
    d = Dynamics(PAYLOAD)
    pose = Pose(np.array([0.0, 0.01, 0.15]), exp_so3(np.array([0.05, 0.0, 0.2])))
    prev = np.array([0.5, -0.3, 1.0, 0.05, 0.02, 0.1])
    dt = 0.002
    T = np.asarray(force_maps(TT, pose).motor)
    fast = d.linearised(TT, pose, prev, T)
    slow = d.linearised(TT, pose, prev)
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)
    tau0, D, K = fast
    errors = []
    for step in (1e-2, 5e-3):
        xi = prev + step * np.array([1.0, 0.5, -0.7, 0.2, 0.1, -0.3])
        row = tau0 + D @ (xi - prev) + K @ (xi - prev) / dt
        true = TT.inverse_dynamics(pose, xi, (xi - prev) / dt, PAYLOAD)
        errors.append(np.abs(row - true).max())
    assert errors[0] > 0 and errors[1] == pytest.approx(errors[0] / 4, rel=1e-3)


# -- the refusals --------------------------------------------------------------------------------


def test_force_limits_without_inertia_are_refused_by_name_in_the_planner_and_controller() -> None:
    lim = replace(TT_LIMITS, force=150.0)
    with pytest.raises(UnsupportedLimitError, match=r"force.*inertia=PlatformInertia.*plan_traj"):
        plan_trajectory(TT, TT_START, TT_GOAL, lim, MARGIN)
    with pytest.raises(UnsupportedLimitError, match=r"force.*inertia=PlatformInertia.*controller"):
        ResolvedRateController(TT, lim, MARGIN, 0.002)
    with pytest.raises(UnsupportedLimitError, match=r"foot_force.*PlanarFeet"):
        plan_trajectory(
            GS,
            Pose(np.array([0.0, 0.0, 0.25]), np.eye(3)),
            Pose(np.array([0.0, 0.0, 0.27]), np.eye(3)),
            MotorLimits(velocity=0.5, acceleration=5.0, foot_force=100.0),
            inertia=PAYLOAD,
        )


# -- the free-path planner ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tt_plans():
    free = plan_trajectory(TT, TT_START, TT_GOAL, TT_LIMITS, MARGIN)
    lim = replace(TT_LIMITS, force=150.0)
    forced = plan_trajectory(TT, TT_START, TT_GOAL, lim, MARGIN, inertia=PAYLOAD)
    return free, forced, lim


def test_planner_holds_motor_forces_on_a_dense_resample_and_they_bind(tt_plans) -> None:
    free, forced, _ = tt_plans
    assert forced.stats.check.ok
    peak = np.abs(dense_forces(forced, TT)).max()
    assert peak <= 150.0 * (1 + 1e-3)
    assert peak >= 150.0 * 0.99  # the force limit binds ...
    assert np.abs(dense_forces(free, TT)).max() > 1.5 * 150.0  # ... and would be broken without
    assert forced.duration > 1.1 * free.duration


def test_planned_force_limited_path_is_as_fast_as_its_own_time_optimal_timing(tt_plans) -> None:
    """TOPP of the planner's own path under the same limits is the physical bound for that
    path: the plan may not beat it, and a good plan is not much slower. The path is resampled
    finely (400 poses: the bang-bang plan's corners need it; at 80 the spline through the poses
    bends more than the plan and TOPP's timing of it came out 3 % slower)."""
    _, forced, lim = tt_plans
    t = np.linspace(0.0, forced.duration, 400)
    path = forced.pose_at(t)
    timed = time_optimal_along_path(TT, path, lim, MARGIN, inertia=PAYLOAD)
    assert forced.duration >= timed.duration * (1 - 0.01)
    assert forced.duration <= timed.duration * 1.05


def test_planner_holds_foot_forces_and_gough_stewart_leg_forces() -> None:
    foot = MotorLimits(velocity=2.0, acceleration=80.0, foot_force=180.0)
    traj = plan_trajectory(TT, TT_START, TT_GOAL, foot, MARGIN, inertia=PAYLOAD)
    tau = dense_forces(traj, TT)
    norms = np.linalg.norm(tau.reshape(len(tau), 3, 2), axis=-1)
    assert norms.max() <= 180.0 * (1 + 1e-3) and norms.max() >= 0.99 * 180.0

    start = Pose(np.array([0.0, 0.0, 0.25]), np.eye(3))
    goal = Pose.from_rotvec(np.array([0.05, 0.03, 0.1]), np.array([0.03, 0.0, 0.28]))
    static = np.abs(
        Dynamics(PAYLOAD).static(
            GS,
            Pose(
                np.stack([start.position, goal.position]), np.stack([start.rotation, goal.rotation])
            ),
        )
    )
    F = 1.3 * float(static.max())
    lim = MotorLimits(velocity=0.5, acceleration=20.0, force=F)
    gs = plan_trajectory(GS, start, goal, lim, knots=30, inertia=PAYLOAD)
    legs = np.abs(dense_forces(gs, GS))
    assert legs.max() <= F * (1 + 1e-3) and legs.max() >= 0.99 * F


# -- the controller -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lift():
    s = load_scenario(LIFT)
    return s, plan_scenario(s)


def test_controller_holds_the_force_limit_on_the_payload_lift(lift) -> None:
    s, plan = lift
    tr = track_scenario(s, plan)
    assert not tr.violations and tr.raw.statuses.get("fallback", 0) == 0
    r = result_of(s, plan, tr)
    assert r.closed_loop_force_ratio is not None
    assert 0.99 <= r.closed_loop_force_ratio <= 1 + 1e-6


def test_without_the_force_rows_the_closed_loop_breaks_the_force_limit(lift) -> None:
    """The same closed loop with the force limit dropped from the controller: the realised
    command forces exceed 150 N, so the test above is not passing by accident."""
    s, plan = lift
    model = s.build_model()
    c = s.controller
    loose = ResolvedRateController(
        model, replace(s.limits, force=None), s.margin, 1.0 / c.rate, solver=c.solver
    )
    held = ResolvedRateController(
        model, s.limits, s.margin, 1.0 / c.rate, solver=c.solver, inertia=s.payload.inertia
    )
    peaks = []
    for ctl in (loose, held):
        res = simulate(model, ctl, plan.trajectory, duration=plan.trajectory.duration + 0.05)
        assert res.completed
        smp = command_sample(
            model, res.q, res.qdot, res.positions, res.rotations, res.margins, res.period, True
        )
        peaks.append(float(np.abs(s.payload.on_sample(model, smp)).max()))
    assert peaks[0] > 150.0 * 1.01
    assert peaks[1] <= 150.0 * (1 + 1e-6)
