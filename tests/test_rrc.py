"""Tests of the QP resolved-rate controller (planner.control.rrc, planner.control.qp,
planner.control._kernel, planner.control.assembly)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import qpsolvers
from conftest import DT, HOME
from hypothesis import given
from hypothesis import strategies as st

from planner import InvalidLimitsError, MotorLimits, SingularityMargin
from planner.control._kernel import _twist_map, pose_error
from planner.control.rrc import (
    ControllerGains,
    ResolvedRateController,
    TaskWeights,
    braking_velocity,
)
from planner.control.simulate import simulate
from planner.errors import InvalidStateError
from planner.limits import FootDisk
from screwkin import Pose
from screwkin._compiled.linalg import lu, lu_solve
from screwkin.errors import UnreachablePoseError

MARGIN = SingularityMargin(inverse=0.2, forward=0.05)


def limits_around(q, travel=0.05, **kw):
    return MotorLimits(velocity=0.5, acceleration=5.0, lower=q - travel, upper=q + travel, **kw)


# ---------------------------------------------------------------- braking damper


@given(
    d=st.floats(0.0, 1.0),
    a=st.floats(0.1, 100.0),
    dt=st.floats(1e-4, 1e-2),
)
def test_braking_velocity_is_the_root_and_recursively_feasible(d, a, dt):
    u = float(braking_velocity(d, a, dt))
    assert u >= 0
    assert u * dt + u * u / (2 * a) == pytest.approx(d, rel=1e-9, abs=1e-15)
    # one tick at u, then the next bound still admits u - a dt (the acceleration box allows it)
    d_next = d - u * dt
    assert d_next >= -1e-15
    u_next_max = float(braking_velocity(d_next, a, dt))
    assert u - a * dt <= u_next_max + 1e-12
    # beyond the limit: mirror image, i.e. head back
    assert float(braking_velocity(-d, a, dt)) == pytest.approx(-u)


def test_braking_velocity_limits():
    assert float(braking_velocity(np.inf, 2.0, 1e-3)) == np.inf
    big = float(braking_velocity(1.0, 2.0, 1e-3))
    assert big < math.sqrt(2 * 2.0 * 1.0)


# ---------------------------------------------------------------- kernel pieces


def test_pose_error_kernel_matches_error_to(model, q_home):
    ctrl = ResolvedRateController(model, limits_around(q_home), MARGIN, DT)
    rng = np.random.default_rng(1)
    for _ in range(20):
        target = Pose.from_rotvec(
            HOME.position + 0.02 * rng.standard_normal(3), 0.2 * rng.standard_normal(3)
        )
        ctrl.step(q_home, HOME, target)
        K = np.array([20.0] * 6)
        np.testing.assert_allclose(ctrl.last.desired_twist, K * HOME.error_to(target), atol=1e-12)


def test_cost_matches_numpy_assembly(model, q_home):
    """P and q of the compiled assembly against a numpy transcription of the formulas."""
    w = TaskWeights(position=2.0, orientation=0.05, posture=0.3, margin=0.01, damping=1e-5)
    g = ControllerGains(position=7.0, orientation=3.0, posture=2.0, barrier=20.0)
    q_ref = q_home + 0.01
    ctrl = ResolvedRateController(model, limits_around(q_home), MARGIN, DT, gains=g, weights=w)
    ctrl2 = ResolvedRateController(
        model, limits_around(q_home), MARGIN, DT, gains=g, weights=w, q_ref=q_ref
    )
    pose = Pose.from_rotvec([0.01, 0.0, 0.18], [0.05, 0.1, 0.0])
    target = Pose.from_rotvec([0.0, 0.02, 0.17], [0.0, -0.1, 0.2])
    q = np.asarray(model.inverse_kinematics(pose))
    ff = np.array([0.1, 0, 0, 0, 0.01, 0])
    for c in (ctrl, ctrl2):
        c.step(q, pose, target, ff)
    s = model.evaluate(pose, gradients=True)
    M = np.linalg.solve(s.Jx, s.Jq)
    Wd = np.diag([w.orientation] * 3 + [w.position] * 3)
    Kd = np.array([g.orientation] * 3 + [g.position] * 3)
    xd = ff + Kd * pose.error_to(target)
    margins = np.concatenate([s.inverse_margins, [s.forward_margin]])
    m_min = np.array([0.2, 0.2, 0.2, 0.05])
    c_m = (s.margin_gradients / np.maximum(margins - m_min, 1e-3)[:, None]).sum(0)
    P = M.T @ Wd @ M + (w.posture + w.damping) * np.eye(6)
    qv = -M.T @ Wd @ xd - w.posture * g.posture * (q_ref - q) - w.margin * M.T @ c_m
    np.testing.assert_allclose(ctrl2.last.qp.P, P, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ctrl2.last.qp.q, qv, rtol=1e-10, atol=1e-12)
    # barrier rows G M u >= -gamma (m - m_min) / dt (sent with a 1e-6 relative back-off)
    np.testing.assert_allclose(ctrl2.last.qp.A[:4], s.margin_gradients @ M, rtol=1e-12)
    lb = -g.barrier * DT * (margins - m_min) / DT
    np.testing.assert_allclose(ctrl2.last.qp.l[:4], lb, rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------- QP against a reference solver


def _random_tick(ctrl, model, rng):
    pose = Pose.from_rotvec(
        HOME.position + 0.015 * rng.standard_normal(3), 0.1 * rng.standard_normal(3)
    )
    q = np.asarray(model.inverse_kinematics(pose))
    ctrl.reset(qdot=rng.uniform(-0.4, 0.4, 6) * rng.choice([0.05, 1.0]))
    target = Pose.from_rotvec(
        HOME.position + 0.05 * rng.standard_normal(3), 0.3 * rng.standard_normal(3)
    )
    return q, pose, target


@pytest.mark.parametrize("solver", ["osqp", "daqp", "active-set"])
def test_qp_solution_matches_reference_solver(model, q_home, solver):
    """Random instances: the controller's solution solves the QP it reports, checked against
    qpsolvers' DAQP (dual active set, a different algorithm from OSQP's ADMM)."""
    rng = np.random.default_rng(7)
    lim = limits_around(q_home, travel=0.02, foot_speed=0.45, foot_acceleration=4.0)
    ctrl = ResolvedRateController(model, lim, MARGIN, DT, solver=solver)
    checked = 0
    for _ in range(40):
        q, pose, target = _random_tick(ctrl, model, rng)
        u = ctrl.step(q, pose, target)
        rep = ctrl.last
        if rep.status == "fallback":
            continue
        problem = rep.problem
        assert isinstance(problem, qpsolvers.Problem)
        ref = qpsolvers.solve_problem(problem, solver="daqp")
        assert ref.found
        P, qv = problem.P, problem.q

        def f(x, P=P, qv=qv):
            return 0.5 * x @ P @ x + qv @ x

        # same optimum: objective within OSQP's tolerance, and the minimiser (strictly convex)
        assert abs(f(u) - f(ref.x)) <= 1e-6 * (1 + abs(f(ref.x)))
        np.testing.assert_allclose(u, ref.x, atol=1e-5 if solver == "osqp" else 1e-9)
        # feasible for the QP as sent (rows backed off by ~1e-6 from the true limits)
        assert problem.G is not None and np.all(problem.G @ u <= problem.h + 1e-6)
        assert np.all(problem.lb - 1e-12 <= u) and np.all(u <= problem.ub + 1e-12)
        checked += 1
    assert checked >= 30


def test_qpsolvers_backend_by_name(model, q_home):
    rng = np.random.default_rng(3)
    a = ResolvedRateController(model, limits_around(q_home), MARGIN, DT, solver="daqp")
    b = ResolvedRateController(model, limits_around(q_home), MARGIN, DT, solver="qpsolvers:daqp")
    for _ in range(10):
        q, pose, target = _random_tick(a, model, rng)
        b.reset(qdot=a.previous_command)
        np.testing.assert_allclose(a.step(q, pose, target), b.step(q, pose, target), atol=1e-8)


# ---------------------------------------------------------------- closed-loop behaviour


def test_converges_to_reachable_target(model, q_home):
    ctrl = ResolvedRateController(model, limits_around(q_home), MARGIN, DT)
    target = Pose.from_rotvec([0.01, -0.01, 0.175], [0.05, -0.03, 0.08])
    res = simulate(model, ctrl, target, duration=1.0, pose0=HOME)
    assert res.completed and res.violations == []
    assert res.position_error[-1] < 1e-7
    assert res.orientation_error[-1] < 1e-7
    assert res.statuses.get("fallback", 0) == 0


def test_target_beyond_travel_is_held_at_the_boundary(model, q_home):
    lim = limits_around(q_home, travel=0.01)
    ctrl = ResolvedRateController(model, lim, MARGIN, DT)
    target = Pose(np.array([0.05, 0.0, 0.17]), np.eye(3))  # needs ~5 cm of foot travel
    res = simulate(model, ctrl, target, duration=1.0, pose0=HOME)
    assert res.completed and res.violations == []
    q_end = res.q[-1]
    gap = np.minimum(lim.upper - q_end, q_end - lim.lower)
    assert gap.min() < 1e-6  # some axis sits on its travel limit
    assert gap.min() > -1e-9
    assert res.position_error[-1] > 0.01  # and the target is not reached
    assert np.abs(res.qdot[-50:]).max() < 1e-6  # held still
    assert any(n.startswith("travel") for n in ctrl.last.active_constraints)


def test_target_beyond_margin_is_held_at_the_boundary(model, q_home):
    margin = SingularityMargin(inverse=0.6, forward=0.05)  # inverse margin 0.6 at z = 0.2
    lim = MotorLimits(velocity=0.5, acceleration=5.0)
    ctrl = ResolvedRateController(model, lim, margin, DT)
    target = Pose(np.array([0.0, 0.0, 0.23]), np.eye(3))
    res = simulate(model, ctrl, target, duration=1.5, pose0=HOME)
    assert res.completed and res.violations == []
    inv = res.margins[:, :3].min(axis=1)
    assert inv.min() >= 0.6 - 1e-9
    assert inv[-1] < 0.6 + 2e-4  # the barrier lets the margin close up to its bound
    assert res.positions[-1, 2] == pytest.approx(0.2, abs=1e-3)
    assert any(n.startswith("inverse_margin") for n in ctrl.last.active_constraints)


def test_start_outside_travel_heads_back_inside(model, q_home):
    lim = MotorLimits(velocity=0.5, acceleration=5.0, lower=q_home - 0.05, upper=q_home + 0.05)
    pose0 = Pose(np.array([0.0, 0.0, 0.17]), np.eye(3))
    q0 = q_home.copy()
    q0[1] = lim.upper[1] + 0.01  # foot 0 y is 1 cm beyond its upper limit
    ctrl = ResolvedRateController(model, lim, MARGIN, DT)
    target = Pose(np.array([0.0, 0.03, 0.17]), np.eye(3))  # pulls further out
    res = simulate(model, ctrl, target, duration=0.6, q0=q0, pose0=pose0)
    excess = res.q[:, 1] - lim.upper[1]
    assert excess[0] > 0.009
    assert np.all(np.diff(excess[excess > 1e-9]) < 0)  # monotone return
    assert excess[-1] <= 1e-9
    acc = np.abs(np.diff(np.vstack([np.zeros(6), res.qdot]), axis=0))
    assert acc.max() <= 5.0 * DT + 1e-12
    assert np.abs(res.qdot).max() <= 0.5 + 1e-12


def test_acceleration_bound_holds_when_it_conflicts_with_the_damper(model, q_home):
    """Fast toward a limit that is too close to brake for: tier 1 wins, the damper is relaxed."""
    lim = limits_around(q_home, travel=0.05)
    ctrl = ResolvedRateController(model, lim, MARGIN, DT)
    q = q_home.copy()
    q[0] = lim.upper[0] - 1e-3  # 1 mm from the limit at 0.4 m/s: needs 16 mm to stop
    pose = model.forward_kinematics(q, HOME)
    ctrl.reset(qdot=np.array([0.4, 0, 0, 0, 0, 0]))
    u = ctrl.step(q, pose, HOME)
    assert np.all(np.isfinite(u))
    assert ctrl.last.status == "relaxed" and "travel[0]" in ctrl.last.relaxed
    assert u[0] == pytest.approx(0.4 - 5.0 * DT, abs=1e-12)  # brakes at full deceleration


def test_foot_speed_and_acceleration_polygons_hold(model, q_home):
    lim = MotorLimits(velocity=0.5, acceleration=5.0, foot_speed=0.2, foot_acceleration=2.0)
    ctrl = ResolvedRateController(model, lim, MARGIN, DT, foot_polygon_sides=16)
    target = Pose.from_rotvec([0.04, 0.03, 0.17], [0.0, 0.0, 0.3])
    res = simulate(model, ctrl, target, duration=0.5, pose0=HOME)
    assert res.completed and res.violations == []
    speeds = np.linalg.norm(res.qdot.reshape(-1, 3, 2), axis=2)
    assert speeds.max() <= 0.2 + 1e-9  # the inscribed polygon's vertices are on the disk
    assert speeds.max() > 0.2 * math.cos(math.pi / 16)  # and it is used
    acc = np.diff(np.vstack([np.zeros(6), res.qdot]), axis=0).reshape(-1, 3, 2)
    assert np.linalg.norm(acc, axis=2).max() <= 2.0 * DT + 1e-12


@pytest.mark.parametrize("lag", [0.0, 0.01])
def test_osqp_does_not_stall_on_foot_polygons_from_rest(model, q_home, lag):
    """Issue 5: from rest with foot polygons the cold first QP needs ~7000 ADMM iterations;
    the controller used to drop OSQP's workspace after that failed tick, so every tick started
    cold, failed and braked: the robot never moved. It must now track like DAQP does."""
    lim = limits_around(q_home, travel=0.03, foot_speed=0.4, foot_acceleration=6.0)
    target = Pose.from_rotvec([0.04, 0.02, 0.18], [0.1, 0.0, 0.3])
    ctrl = ResolvedRateController(model, lim, MARGIN, DT, solver="osqp", motor_lag=lag)
    res = simulate(model, ctrl, target, duration=2000 * DT, pose0=HOME, motor_lag=lag)
    assert res.completed and res.violations == []
    assert res.statuses.get("fallback", 0) <= 1
    assert res.position_error[-1] < 0.5 * res.position_error[0]
    # the same end state as the active-set solver (the travel limits bind there)
    ref = ResolvedRateController(model, lim, MARGIN, DT, solver="daqp", motor_lag=lag)
    res_ref = simulate(model, ref, target, duration=2000 * DT, pose0=HOME, motor_lag=lag)
    assert np.allclose(res.q[-1], res_ref.q[-1], atol=1e-6)
    speeds = np.linalg.norm(res.qdot.reshape(-1, 3, 2), axis=2)
    assert speeds.max() <= 0.4 + 1e-9


def test_foot_regions_hold(model, q_home):
    feet = q_home.reshape(3, 2)
    regions = tuple(FootDisk(tuple(f), 0.01) for f in feet)
    lim = MotorLimits(velocity=0.5, acceleration=5.0, foot_regions=regions)
    ctrl = ResolvedRateController(model, lim, MARGIN, DT)
    target = Pose(np.array([0.05, 0.0, 0.17]), np.eye(3))
    res = simulate(model, ctrl, target, duration=0.6, pose0=HOME)
    assert res.completed and res.violations == []
    dist = np.linalg.norm(res.q.reshape(-1, 3, 2) - feet, axis=2)
    assert dist.max() <= 0.01 + 1e-9
    assert dist.max() > 0.0099


class _Unreachable:
    """A stand-in model whose kinematics fail: the controller must brake, not raise."""

    n_motors = 6
    n_limbs = 3

    def _fail(self, *args, **kwargs):
        raise UnreachablePoseError(0, "stand-in: never reachable")

    inverse_kinematics = forward_kinematics = jacobians = _fail
    inverse_margins = forward_margin = singularity = evaluate = _fail


def test_kinematics_failure_gives_braking_fallback(q_home):
    ctrl = ResolvedRateController(_Unreachable(), limits_around(q_home), MARGIN, DT)
    ctrl.reset(qdot=np.full(6, 0.3))
    for k in range(100):
        u = ctrl.step(q_home, HOME, HOME)
        assert ctrl.last.status == "fallback"
        assert np.all(np.isfinite(u))
        # every axis brakes at the full deceleration
        np.testing.assert_allclose(u, max(0.0, 0.3 - (k + 1) * 5.0 * DT), atol=1e-12)
    assert np.all(u == 0)


def test_introspection(model, q_home):
    ctrl = ResolvedRateController(model, limits_around(q_home), MARGIN, DT)
    target = Pose(np.array([0.03, 0.0, 0.17]), np.eye(3))
    ctrl.step(q_home, HOME, target)
    rep = ctrl.last
    assert rep.status == "solved"
    assert set(rep.active_constraints) == {f"acceleration[{j}]" for j in range(6)} or (
        len(rep.active_constraints) == rep.n_active
    )
    assert rep.n_active == len(rep.active_constraints)
    np.testing.assert_allclose(rep.task_residual, rep.twist - rep.desired_twist)
    assert rep.slack > 0  # the first tick cannot reach the desired twist (acceleration)


def test_pose_error_kernel_is_error_to_and_feedforward(model):
    """The shared compiled pose error against :meth:`Pose.error_to` (an independent numpy
    derivation) and ``xd = ff + K e``."""
    rng = np.random.default_rng(4)
    K = rng.uniform(0.5, 30.0, 6)
    for _ in range(30):
        m = Pose.from_rotvec(rng.standard_normal(3) * 0.1, rng.standard_normal(3) * 1.2)
        t = Pose.from_rotvec(rng.standard_normal(3) * 0.1, rng.standard_normal(3) * 1.2)
        ff = rng.standard_normal(6)
        err, xd = np.empty(6), np.empty(6)
        pose_error(m.rotation, m.position, t.rotation, t.position, ff, K, err, xd)
        np.testing.assert_allclose(err, m.error_to(t), atol=1e-12)
        np.testing.assert_allclose(xd, ff + K * m.error_to(t), atol=1e-11)


def test_cheap_accessors_match_the_report(model, q_home):
    """``last_status`` / ``last_n_active`` (live buffers, no report) equal ``last.status`` /
    ``last.n_active`` (copies) on solved, relaxed and fallback ticks, with and without rows."""
    lim = limits_around(q_home, travel=0.05)
    ctrl = ResolvedRateController(model, lim, MARGIN, DT)
    assert ctrl.last_status is None and ctrl.last_n_active == 0 and ctrl.last is None
    seen = set()

    def compare():
        seen.add(ctrl.last_status)
        assert ctrl.last_status == ctrl.last.status
        assert ctrl.last_n_active == ctrl.last.n_active == len(ctrl.last.active_constraints)

    # solved: a small step from home
    for _ in range(5):
        ctrl.step(q_home, HOME, Pose(np.array([0.005, 0.0, 0.17]), np.eye(3)))
        compare()
    # relaxed: too fast toward a limit that is too close
    q = q_home.copy()
    q[0] = lim.upper[0] - 1e-3
    pose = model.forward_kinematics(q, HOME)
    ctrl.reset(qdot=np.array([0.4, 0, 0, 0, 0, 0]))
    target = Pose(np.array([0.03, -0.01, 0.172]), np.eye(3))
    for _ in range(60):
        u = ctrl.step(q, pose, target)
        compare()
        q = q + DT * u
        pose = model.forward_kinematics(q, pose)
    # fallback before any row was built (the kinematics failed): no QP rows to count
    bad = ResolvedRateController(_Unreachable(), limits_around(q_home), MARGIN, DT)
    bad.reset(qdot=np.full(6, 0.3))
    for _ in range(3):
        bad.step(q_home, HOME, HOME)
        assert bad.last_status == "fallback" and bad.last.qp is None
        assert bad.last_n_active == bad.last.n_active
    assert {"solved", "relaxed"} <= seen
    # reading ``last`` in between does not change what the accessors say
    ctrl.step(q, pose, HOME)
    rep = ctrl.last
    assert (ctrl.last_status, ctrl.last_n_active) == (rep.status, rep.n_active)


def test_report_is_a_snapshot_of_its_tick(model, q_home):
    """``ctrl.last`` is built from copies: a report kept from one tick does not change when
    later ticks overwrite the controller's buffers, and the returned command is independent."""
    ctrl = ResolvedRateController(model, limits_around(q_home), MARGIN, DT)
    target = Pose(np.array([0.02, -0.01, 0.172]), np.eye(3))
    u1 = ctrl.step(q_home, HOME, target)
    rep1 = ctrl.last
    assert ctrl.last is rep1  # built once per tick
    kept = {k: np.array(getattr(rep1, k)) for k in ("qdot", "twist", "desired_twist", "margins")}
    kept_qp = [np.array(a) for a in (rep1.qp.P, rep1.qp.q, rep1.qp.A, rep1.qp.l, rep1.qp.u)]
    np.testing.assert_array_equal(u1, rep1.qdot)
    u1[:] = 123.0  # the caller's array is its own
    assert not np.any(rep1.qdot == 123.0)
    q = q_home + DT * rep1.qdot
    pose = model.forward_kinematics(q, HOME)
    ctrl.step(q, pose, Pose(np.array([-0.02, 0.01, 0.165]), np.eye(3)))
    rep2 = ctrl.last
    assert rep2 is not rep1
    for k, v in kept.items():
        np.testing.assert_array_equal(getattr(rep1, k), v)
    for a, b in zip((rep1.qp.P, rep1.qp.q, rep1.qp.A, rep1.qp.l, rep1.qp.u), kept_qp, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(rep2.qp.q, rep1.qp.q)
    # the acceleration reference is the (clipped) command of the last tick
    np.testing.assert_array_equal(ctrl.previous_command, rep2.qdot)
    # a rejected input leaves the last report as it was
    bad = q.copy()
    bad[0] = np.inf
    with pytest.raises(InvalidStateError, match="q"):
        ctrl.step(bad, pose, HOME)
    np.testing.assert_array_equal(ctrl.last.qdot, rep2.qdot)
    np.testing.assert_array_equal(ctrl.previous_command, rep2.qdot)


class _EvaluateOnly:
    """The Tsai-Tahmasebi model seen through ``evaluate`` only (no packed ``state_vector``)."""

    def __init__(self, model):
        self._m = model
        self.n_motors, self.n_limbs, self.n_feet = model.n_motors, model.n_limbs, model.n_feet
        for name in ("inverse_kinematics", "forward_kinematics", "jacobians", "singularity"):
            setattr(self, name, getattr(model, name))
        self.inverse_margins, self.forward_margin = model.inverse_margins, model.forward_margin

    def evaluate(self, pose, gradients=False):
        return self._m.evaluate(pose, gradients=gradients, fast=False)


def test_generic_model_path_matches_the_packed_state_path(model, q_home):
    """A model without ``state_vector`` (its ``KinematicState`` packed by the controller, from
    the reference numpy implementation) gives the same ticks as the compiled packed path."""
    rng = np.random.default_rng(11)
    lim = limits_around(q_home, travel=0.02, foot_speed=0.45, foot_acceleration=4.0)
    a = ResolvedRateController(model, lim, MARGIN, DT)
    b = ResolvedRateController(_EvaluateOnly(model), lim, MARGIN, DT)
    assert a._kinematics.packed is not None and b._kinematics.packed is None
    for _ in range(15):
        q, pose, target = _random_tick(a, model, rng)
        b.reset(qdot=a.previous_command)
        ua, ub = a.step(q, pose, target), b.step(q, pose, target)
        ra, rb = a.last, b.last
        assert ra.status == rb.status
        np.testing.assert_allclose(ra.margins, rb.margins, atol=1e-12)
        if ra.qp is not None:
            np.testing.assert_allclose(ra.qp.P, rb.qp.P, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(ra.qp.A, rb.qp.A, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(ua, ub, atol=1e-7)


def test_state_vector_is_evaluate_packed(model):
    """``TsaiTahmasebi.state_vector`` against the reference ``evaluate(fast=False)``."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        pose = Pose.from_rotvec(
            HOME.position + 0.02 * rng.standard_normal(3), 0.2 * rng.standard_normal(3)
        )
        for grad in (False, True):
            v = model.state_vector(pose, gradients=grad)
            s = model.evaluate(pose, gradients=True, fast=False)
            assert v.shape == (106,) and v.dtype == np.float64
            np.testing.assert_allclose(v[:6], s.q, atol=1e-12)
            np.testing.assert_allclose(v[6:42].reshape(6, 6), s.Jx, atol=1e-12)
            np.testing.assert_allclose(v[42:78].reshape(6, 6), s.Jq, atol=1e-12)
            np.testing.assert_allclose(v[78:81], s.inverse_margins, atol=1e-12)
            assert v[81] == pytest.approx(s.forward_margin, abs=1e-12)
            G = v[82:].reshape(4, 6)
            if grad:
                np.testing.assert_allclose(G, s.margin_gradients, rtol=1e-7, atol=1e-9)
            else:
                assert np.all(G == 0)
    with pytest.raises(UnreachablePoseError):
        model.state_vector(Pose(np.array([0.0, 0.0, 0.5]), np.eye(3)), gradients=True)


def test_dense_qp_views_and_setters():
    """The QP data lives in one flat array: assigning an attribute copies into it."""
    from planner.control.qp import DenseQP

    qp = DenseQP(3, np.ones((2, 3), dtype=bool), ["a", "b"])
    P = np.arange(9.0).reshape(3, 3)
    qp.P = P
    qp.A = np.ones((2, 3))
    qp.u = [1.0, 2.0]
    o = qp.offsets
    np.testing.assert_array_equal(qp.data[o[0] : o[1]], P.ravel())
    np.testing.assert_array_equal(qp.data[o[4] : o[5]], np.ones(6))
    np.testing.assert_array_equal(qp.data[o[6] : o[7]], [1.0, 2.0])
    assert np.shares_memory(qp.P, qp.data) and np.shares_memory(qp.l, qp.data)
    assert np.all(qp.lb == -np.inf) and np.all(qp.ub == np.inf)


# ---------------------------------------------------------------- validation


def test_bad_inputs_raise(model, q_home):
    with pytest.raises(InvalidLimitsError, match="dt"):
        ResolvedRateController(model, limits_around(q_home), MARGIN, 0.0)
    with pytest.raises(InvalidLimitsError, match="solver"):
        ResolvedRateController(model, limits_around(q_home), MARGIN, DT, solver="nope")
    with pytest.raises(InvalidLimitsError, match="axes"):
        ResolvedRateController(model, MotorLimits(1.0, 1.0, n_axes=4), MARGIN, DT)
    with pytest.raises(InvalidLimitsError, match="barrier"):
        ControllerGains(barrier=0.0)
    ctrl = ResolvedRateController(model, limits_around(q_home), MARGIN, DT)
    bad = q_home.copy()
    bad[2] = np.nan
    with pytest.raises(InvalidStateError, match="q"):
        ctrl.step(bad, HOME, HOME)
    with pytest.raises(InvalidStateError, match="feedforward"):
        ctrl.step(q_home, HOME, HOME, feedforward=np.ones(5))


def test_twist_map_is_the_lu_solve_of_each_column():
    """``M = J_x^-1 J_q`` with the columns solved together: the numbers of one
    ``lu_solve`` per column, bit for bit, and numpy's solve to rounding; a singular ``J_x``
    is refused."""
    rng = np.random.default_rng(3)
    work = np.zeros(48)
    for n in (3, 6):
        for _ in range(50):
            Jx, Jq = rng.standard_normal((6, 6)), rng.standard_normal((6, n))
            M = np.zeros((6, n))
            assert _twist_map(Jx, Jq, work, M)
            LU, perm, ref = Jx.copy(), np.zeros(6, dtype=np.int64), np.zeros((6, n))
            lu(LU, 6, perm)
            for j in range(n):
                x = np.zeros(6)
                lu_solve(LU, 6, perm, Jq[:, j].copy(), x)
                ref[:, j] = x
            assert np.array_equal(M, ref)
            np.testing.assert_allclose(M, np.linalg.solve(Jx, Jq), rtol=1e-9, atol=1e-12)
    Jx[5] = Jx[4]
    assert not _twist_map(Jx, np.eye(6), work, np.zeros((6, 6)))
