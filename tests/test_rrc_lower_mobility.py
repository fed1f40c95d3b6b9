"""The controller on a lower-mobility robot (3-RPS): the twist map from the full Jacobian, the
task in the allowed twist space, the limits held, no fallback, and the closed-loop simulation."""

from __future__ import annotations

import numpy as np
import pytest

from planner import MotorLimits, SingularityMargin
from planner.control.rrc import ResolvedRateController
from planner.control.simulate import simulate
from planner.errors import InvalidArgumentError
from screwkin import Pose
from screwkin.manipulators import ThreeRPS
from screwkin.pose import log_so3

DT = 2e-3
MARGIN = SingularityMargin(inverse=0.2, forward=0.05)


@pytest.fixture(scope="module")
def rps():
    return ThreeRPS.symmetric()


@pytest.fixture(scope="module")
def q0(rps):
    return np.asarray(rps.inverse_kinematics(rps.home), dtype=float)


def limits_around(q, travel=0.1):
    return MotorLimits(velocity=0.2, acceleration=2.0, lower=q - travel, upper=q + travel)


def test_twist_is_the_full_jacobian_solution_and_feasible(rps, q0):
    """``M u`` solves ``J_full xdot = [u; 0]`` (ThreeRPS.full_jacobian, an independent
    assembly) and is reciprocal to every constraint wrench."""
    ctrl = ResolvedRateController(rps, limits_around(q0), MARGIN, DT)
    pose = rps.complete_pose(0.26, 0.05, -0.04)
    q = np.asarray(rps.inverse_kinematics(pose))
    ctrl.reset(qdot=[0.01, -0.02, 0.005])
    u = ctrl.step(q, pose, rps.complete_pose(0.27, -0.05, 0.08))
    rep = ctrl.last
    assert rep.status == "solved"
    twist = np.linalg.solve(rps.full_jacobian(pose), np.concatenate([u, np.zeros(3)]))
    np.testing.assert_allclose(rep.twist, twist, atol=1e-12)
    W = rps.constraint_wrenches(pose)
    np.testing.assert_allclose(W[:, :3] @ twist[3:] + W[:, 3:] @ twist[:3], 0.0, atol=1e-12)
    assert rep.qp.P.shape == (3, 3) and np.all(np.linalg.eigvalsh(rep.qp.P) > 0)


@pytest.mark.parametrize("solver", ["osqp", "daqp"])
def test_tracks_a_reachable_target_within_its_limits(rps, q0, solver):
    lim = limits_around(q0)
    ctrl = ResolvedRateController(rps, lim, MARGIN, DT, solver=solver)
    target = rps.complete_pose(0.28, 0.15, -0.1)
    res = simulate(rps, ctrl, target, duration=0.8, pose0=rps.home)
    assert res.completed and res.violations == []
    assert res.statuses == {"solved": len(res.qdot)}  # never a fallback, nothing relaxed
    assert res.position_error[-1] < 1e-7 and res.orientation_error[-1] < 1e-6
    assert np.abs(res.qdot).max() <= 0.2 + 1e-9
    assert np.abs(np.diff(np.vstack([np.zeros(3), res.qdot]), axis=0)).max() <= 2.0 * DT + 1e-12
    assert np.abs(res.qdot).max() > 0.19  # the velocity bound was reached on the way
    # every simulated pose stays on the motion manifold
    res_c = rps.constraint_residuals(res.poses)
    assert np.abs(res_c).max() < 1e-9


def test_target_beyond_travel_is_held_at_the_boundary(rps, q0):
    lim = limits_around(q0, travel=0.01)
    ctrl = ResolvedRateController(rps, lim, MARGIN, DT, solver="daqp")
    target = rps.complete_pose(0.30, 0.0, 0.0)  # 5 cm up, the legs may only grow 1 cm
    res = simulate(rps, ctrl, target, duration=0.6, pose0=rps.home)
    assert res.completed and res.violations == []
    assert "fallback" not in res.statuses
    assert np.max(res.q - lim.upper) <= 1e-12
    assert np.min(lim.upper - res.q[-1]) < 1e-6
    assert any(n.startswith("travel[") for n in ctrl.last.active_constraints)


class _Reference:
    """A planned-like motion of the task coordinates ``(z, tilt_x, tilt_y)``, completed on the
    motion manifold; the twist by central differences of the poses."""

    duration = 0.6

    def __init__(self, rps):
        self.rps = rps

    def _task(self, t):
        s = np.clip(t / self.duration, 0.0, 1.0)
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        return 0.25 + 0.02 * blend, 0.1 * blend, -0.08 * blend

    def pose_at(self, t):
        if np.ndim(t) == 0:
            return self.rps.complete_pose(*self._task(float(t)))
        poses = [self.rps.complete_pose(*self._task(tk)) for tk in np.asarray(t, dtype=float)]
        return Pose(np.array([p.position for p in poses]), np.array([p.rotation for p in poses]))

    def twist_at(self, t, h=1e-5):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        a, b = self.pose_at(t - h), self.pose_at(t + h)
        w = log_so3(b.rotation @ np.swapaxes(a.rotation, -1, -2)) / (2 * h)
        return np.concatenate([w, (b.position - a.position) / (2 * h)], axis=-1)


def test_tracks_a_planned_like_reference_with_feedforward(rps, q0):
    ref = _Reference(rps)
    ctrl = ResolvedRateController(rps, limits_around(q0), MARGIN, DT)
    res = simulate(rps, ctrl, ref, duration=0.8)
    assert res.completed and res.violations == []
    assert res.statuses == {"solved": len(res.qdot)}
    assert res.position_error.max() < 1e-4  # feedforward: tight along the whole motion
    assert res.position_error[-1] < 1e-6 and res.orientation_error[-1] < 1e-5


def test_a_model_whose_rows_do_not_make_a_square_system_is_refused(rps):
    class FourDof(ThreeRPS):
        n_dof = 4

    robot = FourDof(rps.base_points, rps.base_axes, rps.platform_points, home=rps.home)
    with pytest.raises(InvalidArgumentError, match="constraint wrenches"):
        ResolvedRateController(robot, MotorLimits(0.2, 2.0), MARGIN, DT)
