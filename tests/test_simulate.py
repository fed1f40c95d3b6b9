"""Tests of the closed-loop simulation (planner.control.simulate) and a long soak of the
controller."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import DT, HOME

from planner import MotorLimits, SingularityMargin
from planner.control.rrc import ResolvedRateController
from planner.control.simulate import simulate
from planner.errors import InvalidStateError
from screwkin import Pose
from screwkin.pose import exp_so3


class PiecewiseTargets:
    """A trajectory-like object: a new fixed target every ``hold`` seconds, zero twist."""

    def __init__(self, positions, rotvecs, hold):
        self.p = np.asarray(positions)
        self.R = exp_so3(np.asarray(rotvecs))
        self.hold = hold
        self.duration = hold * len(self.p)

    def _index(self, t):
        return np.minimum((np.asarray(t) / self.hold).astype(int), len(self.p) - 1)

    def pose_at(self, t):
        i = self._index(t)
        return Pose(self.p[i], self.R[i])

    def twist_at(self, t):
        return np.zeros((*np.shape(t), 6))


class Circle:
    """A circle of radius r (m) in the horizontal plane at angular rate w (rad/s)."""

    def __init__(self, r=0.01, w=2 * math.pi, duration=1.0):
        self.r, self.w, self.duration = r, w, duration

    def pose_at(self, t):
        t = np.asarray(t, dtype=float)
        c = np.stack([self.r * np.sin(self.w * t), self.r * (1 - np.cos(self.w * t))], -1)
        p = np.concatenate([c, np.full((*t.shape, 1), 0.17)], -1)
        return Pose(p, np.broadcast_to(np.eye(3), (*t.shape, 3, 3)))

    def twist_at(self, t):
        t = np.asarray(t, dtype=float)
        v = np.stack(
            [self.r * self.w * np.cos(self.w * t), self.r * self.w * np.sin(self.w * t)], -1
        )
        z = np.zeros((*t.shape, 1))
        return np.concatenate([np.zeros((*t.shape, 3)), v, z], -1)


def test_motor_lag_is_the_exact_first_order_response(model, q_home):
    """A constant command through the lag: q(t) = q0 + u (t - tau (1 - exp(-t / tau)))."""
    tau = 0.01

    class Constant(ResolvedRateController):
        """A controller that commands a constant velocity on axis 1."""

        def step(self, q, pose, target, feedforward=None):
            return np.array([0.0, 0.01, 0.0, 0.0, 0.0, 0.0])

        @property
        def last_status(self):
            return "solved"

        @property
        def last_n_active(self):
            return 0

    traj = Circle(r=0.0, duration=0.05)
    ctrl = Constant(model, MotorLimits(1.0, 100.0), SingularityMargin(0.0, 0.0), DT)
    res = simulate(model, ctrl, traj, motor_lag=tau)
    t = res.times
    expected = q_home[1] + 0.01 * (t - tau * (1 - np.exp(-t / tau)))
    np.testing.assert_allclose(res.q[:, 1], expected, atol=1e-15)
    np.testing.assert_allclose(res.motor_velocity[:, 1], 0.01 * (1 - np.exp(-t / tau)), atol=1e-15)


def test_feedforward_tracking_of_a_trajectory(model, q_home):
    lim = MotorLimits(velocity=0.5, acceleration=5.0, lower=q_home - 0.05, upper=q_home + 0.05)
    ctrl = ResolvedRateController(model, lim, SingularityMargin(0.2, 0.05), DT)
    res = simulate(model, ctrl, Circle(r=0.01, duration=1.0))
    assert res.completed and res.violations == []
    # the circle starts with a velocity step of 6 cm/s: after the transient, tracking is tight
    assert res.position_error[500:].max() < 2e-5
    assert res.tick_times.shape == (1000,) and np.all(res.tick_times > 0)
    assert res.poses.batch_shape == (1001,)


def test_simulate_validates_its_inputs(model, q_home):
    lim = MotorLimits(velocity=0.5, acceleration=5.0)
    ctrl = ResolvedRateController(model, lim, SingularityMargin(0.2, 0.05), DT)
    with pytest.raises(InvalidStateError, match="duration"):
        simulate(model, ctrl, HOME, pose0=HOME)
    with pytest.raises(InvalidStateError, match="pose0"):
        simulate(model, ctrl, HOME, duration=0.1)
    with pytest.raises(InvalidStateError, match="motor_lag"):
        simulate(model, ctrl, HOME, duration=0.1, pose0=HOME, motor_lag=-1.0)
    with pytest.raises(InvalidStateError, match="trajectory"):
        simulate(model, ctrl, "not a target", duration=0.1, pose0=HOME)


def test_soak_random_targets_lag_and_noise(model, q_home):
    """100000 ticks (100 s at 1 kHz) of random targets, many beyond the travel limits or the
    margins, with motor lag and pose noise: no hard limit is broken and no margin is crossed,
    and the controller never fails to return a finite command."""
    rng = np.random.default_rng(2024)
    n_targets, hold = 500, 0.2  # 500 targets x 200 ticks
    positions = HOME.position + rng.uniform([-0.05, -0.05, -0.04], [0.05, 0.05, 0.06], (500, 3))
    rotvecs = rng.uniform(-0.4, 0.4, (n_targets, 3))
    targets = PiecewiseTargets(positions, rotvecs, hold)
    lim = MotorLimits(
        velocity=0.4,
        acceleration=4.0,
        lower=q_home - 0.03,
        upper=q_home + 0.03,
        foot_speed=0.45,
        foot_acceleration=5.0,
    )
    margin = SingularityMargin(inverse=0.55, forward=0.3)
    tau = 0.004
    ctrl = ResolvedRateController(model, lim, margin, DT, motor_lag=tau)
    res = simulate(model, ctrl, targets, pose0=HOME, motor_lag=tau, noise=(2e-7, 2e-7), seed=5)
    assert res.completed, res.failure
    assert len(res.qdot) == 100_000
    assert np.all(np.isfinite(res.qdot))
    assert res.violations == []
    assert res.margins[:, :3].min() >= 0.55 - 1e-9
    assert res.margins[:, 3].min() >= 0.3 - 1e-9
    assert res.statuses.get("fallback", 0) < 0.002 * len(res.qdot)  # rare joint conflicts
    # the limits were exercised, not avoided
    assert res.active_counts.max() > 0
    gap = np.minimum(lim.upper - res.q, res.q - lim.lower).min()
    assert gap < 1e-4


def test_deadline_statistics_summarise_ticks_and_iterations():
    from planner import MotorLimits, ResolvedRateController, SingularityMargin
    from planner.control.simulate import simulate as _simulate
    from screwkin import Pose as _Pose
    from screwkin.manipulators import TsaiTahmasebi as Tsai

    model = Tsai.symmetric(platform_radius=0.1, limb_length=0.25)
    home = _Pose(np.array([0.0, 0.0, 0.17]), np.eye(3))
    q = np.asarray(model.inverse_kinematics(home), dtype=float)
    limits = MotorLimits(velocity=0.5, acceleration=5.0, lower=q - 0.05, upper=q + 0.05)
    ctrl = ResolvedRateController(model, limits, SingularityMargin(0.2, 0.05), 1e-3)
    target = _Pose(home.position + np.array([0.01, 0.0, 0.0]), np.eye(3))
    run = _simulate(model, ctrl, target, duration=0.2, pose0=home)
    d = run.deadline
    t = run.tick_times
    assert d["tick_median"] == np.median(t) and d["tick_max"] == np.max(t)
    assert d["tick_median"] <= d["tick_p99"] <= d["tick_p99_9"] <= d["tick_max"]
    assert d["ticks_over_period"] == int(np.sum(t > 1e-3))
    assert run.iterations.shape == t.shape and np.all(run.iterations >= 0)
    assert d["iterations_max"] == int(np.max(run.iterations)) >= 1
