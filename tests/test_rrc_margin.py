"""The singularity margin is a hard constraint in closed loop.

The start/goal pair of the issue made the linearised barrier let the forward margin fall
0.069 -> 0.0023 and lose forward kinematics; the soak (``tests/_soak.py``) drives the robot
toward random reachable targets (a new one every 0.3 s) from that start, in several
configurations. The true margins are evaluated by the model at
the true poses of :func:`planner.control.simulate.simulate` (forward kinematics of the motors).
"""

from __future__ import annotations

import _soak
import numpy as np
import pytest

from planner import ControllerGains, MotorLimits, ResolvedRateController, SingularityMargin
from planner.control.simulate import simulate
from screwkin import Pose
from screwkin.manipulators import TsaiTahmasebi

START = Pose.from_rotvec([-0.0405, -0.0882, 0.0456], np.radians([24.98, 50.13, 33.72]))
GOAL = Pose.from_rotvec([-0.1264, -0.0683, 0.2027], np.radians([13.23, -7.75, -1.74]))
MARGIN = SingularityMargin(0.2, 0.05)
DT = 0.002


@pytest.fixture(scope="module")
def robot():
    return TsaiTahmasebi.symmetric()


def _limits():
    return MotorLimits(velocity=0.6, acceleration=6.0, lower=-0.4, upper=0.4)


def _bounds_held(run):
    inv, fwd = run.margins[:, :-1], run.margins[:, -1]
    return float(np.min(inv)) >= MARGIN.inverse, float(np.min(fwd)) >= MARGIN.forward


class _Reasons:
    """A controller that records the reason of every fallback tick."""

    def __init__(self, ctrl):
        self.ctrl, self.dt, self.limit_set = ctrl, ctrl.dt, ctrl.limit_set
        self.reasons = []

    def step(self, q, pose, target, feedforward=None):
        u = self.ctrl.step(q, pose, target, feedforward)
        if self.ctrl.last_status == "fallback":
            self.reasons.append(self.ctrl.last.solver_status)
        return u

    def __getattr__(self, name):
        return getattr(self.ctrl, name)


@pytest.mark.parametrize("solver", ["osqp", "daqp", "active-set"])
def test_issue_pose_pair_never_crosses_the_forward_bound(robot, solver):
    """The pair holds its margins with every tick solved; with OSQP, whose ADMM converges
    slowly to the vertex solutions of braking against the barrier and stop rows (up to its
    4000 + 4000 iterations), a tick may end at the iteration cap and fall back, never for the
    margin."""
    start = robot.evaluate(START)
    assert start.forward_margin > MARGIN.forward  # the case is legal at the start
    ctrl = _Reasons(ResolvedRateController(robot, _limits(), MARGIN, DT, solver=solver))
    run = simulate(robot, ctrl, GOAL, duration=1.0, pose0=START)
    assert run.failure is None
    assert run.violations == []
    assert _bounds_held(run) == (True, True)
    if solver == "osqp":
        assert all("maximum iterations reached" in why for why in ctrl.reasons), ctrl.reasons
        assert len(ctrl.reasons) <= 2
    else:
        assert ctrl.reasons == []


@pytest.mark.parametrize("seed", [0, 1, 2, 4])
@pytest.mark.parametrize("config", _soak.CONFIGS, ids=lambda c: c.name)
def test_soak_random_targets_never_cross_a_margin_bound(robot, config, seed):
    """Six random reachable targets, 0.3 s each, from the issue's start (even seeds; seed 0
    toward its goal first) or a random reachable pose, in every configuration of
    ``tests/_soak.py`` (travel, foot polygons, modelled lag, pose and reading noise): the
    true robot keeps every margin bound, travel and motor limit, and forward kinematics
    follows. ``benchmarks/soak_rrc.py`` runs the long version."""
    run = _soak.soak(config, seed, 6, model=robot)
    assert not run.fk_lost, run.result.failure
    assert run.ticks == _soak.ticks_of(6)
    assert run.violations == []
    assert run.min_excess >= 0.0


# ---------------------------------------------------------------- the adaptive barrier


def test_adaptive_barrier_rows_match_the_braking_formula(robot):
    """``G M u >= -c / dt`` with ``c = max(min(dt beta(d; kappa sum_j |(G M)_j| a_j), d / 4),
    5/s dt d)`` at a first tick from rest (no carried curvature, no lag, nothing pinned),
    against a numpy transcription; the fixed rate gives ``c = gamma d``."""
    from planner.control.rrc import ControllerGains, braking_velocity
    from planner.control.settings import BARRIER_CLOSURE_CAP, BARRIER_FLOOR_RATE

    gains = ControllerGains(barrier=None, barrier_braking=0.5)
    ctrl = ResolvedRateController(robot, _limits(), MARGIN, DT, gains=gains)
    fixed = ResolvedRateController(robot, _limits(), MARGIN, DT)
    q = np.asarray(robot.inverse_kinematics(START))
    for c in (ctrl, fixed):
        c.step(q, START, GOAL)
    s = robot.evaluate(START, gradients=True)
    A = s.margin_gradients @ np.linalg.solve(s.Jx, s.Jq)
    d = np.concatenate([s.inverse_margins, [s.forward_margin]]) - [0.2, 0.2, 0.2, 0.05]
    a_mu = 0.5 * np.abs(A) @ ctrl.rows.brake_acc
    close = np.minimum(DT * braking_velocity(d, a_mu, DT), BARRIER_CLOSURE_CAP * d)
    close = np.maximum(close, BARRIER_FLOOR_RATE * DT * d)
    assert np.any(close > 1.5 * BARRIER_FLOOR_RATE * DT * d)  # the adaptive part acts here
    np.testing.assert_allclose(ctrl.last.qp.A[:4], A, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(ctrl.last.qp.l[:4], -close / DT, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(fixed.last.qp.l[:4], -5.0 * d, rtol=1e-5, atol=1e-5)


def test_adaptive_barrier_holds_the_issue_pair(robot):
    """The issue's pose pair with the adaptive barrier: no margin crossed, FK never lost."""
    ctrl = ResolvedRateController(robot, _limits(), MARGIN, DT, gains=ControllerGains(barrier=None))
    run = simulate(robot, ctrl, GOAL, duration=1.0, pose0=START)
    assert run.failure is None
    assert run.violations == []
    assert _bounds_held(run) == (True, True)


# ---------------------------------------------------------------- the stop-point rows


def _stop_excess(robot, q, guess):
    """``[inverse margins; forward margin] - bounds`` at the forward kinematics of ``q``."""
    st = robot.evaluate(robot.forward_kinematics(q, guess))
    return np.concatenate([st.inverse_margins, [st.forward_margin]]) - [0.2, 0.2, 0.2, 0.05]


def test_stop_rows_match_the_margins_at_the_braking_stop_point(robot):
    """After a tick with the previous command ``u0`` the stop rows are ``e(u) ~ e(b) + a . (u -
    b)`` about the braking command ``b = sign(u0) max(|u0| - a_j dt, 0)``: their value at ``b``
    equals the margin excess at the forward kinematics of ``q_stop(b) = q + dt b + b |b| / (2
    a_j)``, and their coefficients the central differences of that excess in ``u``."""
    from planner.control.layout import F

    ctrl = ResolvedRateController(robot, _limits(), MARGIN, DT, solver="daqp")
    q = np.asarray(robot.inverse_kinematics(START))
    dq = np.asarray(robot.inverse_kinematics(GOAL)) - q
    u0 = 0.3 * dq / np.max(np.abs(dq))
    ctrl.reset(qdot=u0)
    ctrl.step(q, START, GOAL)
    rows = ctrl.rows
    A = ctrl.last.qp.A[rows.stop]
    lin = ctrl._layout.view(F.STOP_LIN)
    labels = ctrl.last.qp.labels
    assert labels[rows.stop] == (*(f"inverse_margin[{i}]" for i in range(3)), "forward_margin")
    a = rows.brake_acc
    b = np.sign(u0) * np.maximum(np.abs(u0) - a * DT, 0.0)

    def excess(u):
        return _stop_excess(robot, q + DT * u + u * np.abs(u) / (2 * a), START)

    e_b = excess(b)
    assert np.min(np.abs(e_b)) < 0.5  # a stop point the rows see
    np.testing.assert_allclose(lin + A @ b, e_b, atol=1e-7)
    h = 1e-3
    fd = np.array([(excess(b + h * e) - excess(b - h * e)) / (2 * h) for e in np.eye(6)]).T
    # the gradient is that of the last Newton iterate, within a step of 1e-5 of the stop pose
    np.testing.assert_allclose(A, fd, rtol=1e-3, atol=1e-5)


def test_stop_prediction_matches_forward_kinematics(robot):
    """The guard's margins at a command's stop point (Newton steps from the first-order pose,
    2.6 cm of motor travel at 0.6 m/s) against the model's forward kinematics there, and
    again from the stop seed the first prediction leaves (a command 12 mm/s away)."""
    ctrl = ResolvedRateController(robot, _limits(), MARGIN, DT, solver="daqp")
    q = np.asarray(robot.inverse_kinematics(START))
    ctrl.step(q, START, GOAL)
    guard = ctrl._guard
    a = ctrl.rows.brake_acc
    dq = np.asarray(robot.inverse_kinematics(GOAL)) - q
    for speed in (0.55, 0.55 - 0.012):
        u = speed * dq / np.max(np.abs(dq))
        pred = guard.predicted_stop_margins(q, START, u)
        assert pred is not None
        ref = _stop_excess(robot, q + DT * u + u * np.abs(u) / (2 * a), START)
        np.testing.assert_allclose(pred - [0.2, 0.2, 0.2, 0.05], ref, atol=1e-8)
