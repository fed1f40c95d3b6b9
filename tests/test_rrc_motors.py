"""``step_from_motors`` (forward kinematics inside) and ``warmup``."""

from __future__ import annotations

import numpy as np
import pytest

from planner import MotorLimits, ResolvedRateController, SingularityMargin
from planner.control import AssemblyModeLostError
from planner.errors import InvalidStateError
from screwkin import Pose
from screwkin.manipulators import TsaiTahmasebi

DT = 1e-3
HOME = Pose(np.array([0.0, 0.0, 0.17]), np.eye(3))


@pytest.fixture(scope="module")
def model():
    return TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)


def _ctrl(model, **kw):
    q = np.asarray(model.inverse_kinematics(HOME), dtype=float)
    limits = MotorLimits(velocity=0.5, acceleration=5.0, lower=q - 0.05, upper=q + 0.05)
    return ResolvedRateController(model, limits, SingularityMargin(0.2, 0.05), DT, **kw), q


def test_step_from_motors_tracks_like_step_with_measured_poses(model):
    a, q = _ctrl(model)
    b, _ = _ctrl(model)
    target = Pose.from_rotvec(HOME.position + np.array([0.01, -0.01, 0.005]), [0.05, 0.0, -0.05])
    qa, qb, pose = q.copy(), q.copy(), HOME
    for k in range(300):
        ua = a.step(qa, pose, target)
        ub = b.step_from_motors(qb, target, guess=HOME if k == 0 else None)
        np.testing.assert_allclose(ub, ua, atol=1e-9)
        np.testing.assert_allclose(b.pose_estimate.position, pose.position, atol=1e-12)
        qa, qb = qa + DT * ua, qb + DT * ub
        pose = model.forward_kinematics(qa, pose)
    assert np.linalg.norm(pose.position - target.position) < 1e-3


def test_step_from_motors_needs_a_seed_and_reports_a_lost_mode(model):
    ctrl, q = _ctrl(model)
    with pytest.raises(InvalidStateError):
        ctrl.step_from_motors(q, HOME)
    ctrl.step_from_motors(q, HOME, guess=HOME)
    with pytest.raises(AssemblyModeLostError):
        ctrl.step_from_motors(5.0 * q, HOME)  # feet spread beyond reach: no assembly at all


def test_warmup_leaves_the_controller_as_constructed(model):
    cold, q = _ctrl(model)
    warm, _ = _ctrl(model, warmup=HOME)
    target = Pose.from_rotvec(HOME.position + np.array([0.01, 0.0, 0.0]), [0.0, 0.0, 0.05])
    pose = HOME
    for _ in range(50):
        u = cold.step(q, pose, target)
        np.testing.assert_allclose(warm.step(q, pose, target), u, atol=1e-9)
        q = q + DT * u
        pose = model.forward_kinematics(q, pose)
