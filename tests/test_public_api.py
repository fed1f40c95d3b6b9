"""The public names of DESIGN.md exist, with the documented signatures and meanings.

Scripts, benchmarks and scenario files rely on these; each line below mirrors a line of the
design's API listing and checks the meaning with an independent computation where one is short.
"""

import math

import numpy as np
import pytest

import planner
import screwkin
from planner import (
    MotorLimits,
    ResolvedRateController,
    SingularityMargin,
    plan_trajectory,
    simulate,
    time_optimal_along_path,
)
from screwkin import Limb, Pose, ScrewSystem, parallel_jacobians, reciprocal_product, screw
from screwkin.errors import UnreachablePoseError
from screwkin.joints import Cylindrical, Helical, Prismatic, Revolute, Spherical, Universal
from screwkin.manipulators import GoughStewart, TsaiTahmasebi


@pytest.mark.parametrize("module", [screwkin, planner, screwkin.manipulators])
def test_all_lists_only_existing_names(module):
    missing = [name for name in module.__all__ if not hasattr(module, name)]
    assert missing == []


def test_screws_and_systems():
    s = screw([0, 0, 2], [1, 0, 0], pitch=0.1)
    np.testing.assert_allclose(s, [0, 0, 1, 0, -1, 0.1])
    np.testing.assert_allclose(screw([3, 0, 0], [5, 5, 5], pitch=math.inf), [0, 0, 0, 1, 0, 0])
    line = screw([0, 0, 1], [0, 0, 0])
    assert reciprocal_product(line, screw([1, 0, 0], [0, 0, 0.3])) == pytest.approx(0.0)
    system = ScrewSystem([line])
    assert system.rank == 1 and system.basis.shape == (6, 1)
    assert system.reciprocal().rank == 5 and system.reciprocal().contains(line)
    assert system.intersection(system.reciprocal()).rank == 1  # a line is self-reciprocal


@pytest.mark.parametrize(
    ("joint", "rank"),
    [
        (Revolute([0, 0, 1], [0, 0, 0]), 1),
        (Prismatic([0, 0, 1]), 1),
        (Helical([0, 0, 1], [0, 0, 0], 0.01), 1),
        (Cylindrical([0, 0, 1], [0, 0, 0]), 2),
        (Universal([0, 0, 0], [1, 0, 0], [0, 1, 0]), 2),
        (Spherical([0, 0, 0]), 3),
    ],
)
def test_joints(joint, rank):
    assert joint.screw_system().rank == rank
    assert joint.reciprocal_system().rank == 6 - rank


def test_tsai_tahmasebi_contract():
    m = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25, branches=(1, 1, 1))
    pose = Pose.from_rotvec([0.01, -0.02, 0.17], [0.05, 0.02, 0.1])
    q = m.inverse_kinematics(pose)
    assert q.shape == (6,)
    # the feet are on the base plane at limb length from B_i = p + R b_i
    B = pose.position + m.platform_points @ pose.rotation.T
    feet = np.column_stack([q.reshape(3, 2), np.zeros(3)])
    np.testing.assert_allclose(np.linalg.norm(B - feet, axis=1), 0.25, atol=1e-12)
    guess = Pose.from_rotvec([0.012, -0.02, 0.171], [0.05, 0.02, 0.11])
    back = m.forward_kinematics(q, guess)
    np.testing.assert_allclose(back.position, pose.position, atol=1e-10)
    Jx, Jq = m.jacobians(pose)
    limbs = m.limbs(pose)
    assert len(limbs) == 3 and all(isinstance(limb, Limb) for limb in limbs)
    Gx, Gq = parallel_jacobians(limbs)
    np.testing.assert_allclose(np.linalg.solve(Jq, Jx), np.linalg.solve(Gq, Gx), atol=1e-9)
    report = m.singularity(pose)
    assert report.kind == "regular" and report.jq_nullity == 0 and report.jx_nullity == 0
    assert 0 < report.inverse_margin <= 1 and 0 < report.forward_margin <= 1
    with pytest.raises(UnreachablePoseError) as err:
        m.inverse_kinematics(Pose.from_rotvec([0, 0, 0.4], [0, 0, 0]))
    assert err.value.limb in (0, 1, 2)


def test_gough_stewart_contract():
    g = GoughStewart.symmetric()
    lengths = g.inverse_kinematics(g.home)
    assert lengths.shape == (6,)
    Jx, Jq = g.jacobians(g.home)
    np.testing.assert_allclose(Jq, np.eye(6))
    assert Jx.shape == (6, 6)
    back = g.forward_kinematics(lengths, Pose(g.home.position + 0.001, g.home.rotation))
    np.testing.assert_allclose(back.position, g.home.position, atol=1e-10)
    explicit = GoughStewart(g.base_points, g.platform_points)
    np.testing.assert_allclose(explicit.inverse_kinematics(g.home), lengths)


def test_planner_contract():
    m = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
    limits = MotorLimits(velocity=0.3, acceleration=3.0, lower=-0.4, upper=0.4)
    margin = SingularityMargin(inverse=0.2, forward=0.05)
    start = Pose.from_rotvec([0, 0, 0.17], [0, 0, 0])
    goal = Pose.from_rotvec([0.02, 0.0, 0.17], [0, 0, 0])
    s = np.linspace(0, 1, 20)[:, None]
    path = Pose.from_rotvec(
        start.position + s * (goal.position - start.position), 0 * s.repeat(3, 1)
    )
    timed = time_optimal_along_path(m, path, limits=limits, margin=None)
    sample = timed.sample(np.linspace(0, timed.duration, 7))
    assert sample.q.shape == (7, 6) and sample.qdot.shape == (7, 6)
    assert sample.qddot.shape == (7, 6) and len(sample.times) == 7
    np.testing.assert_allclose(sample.qdot[[0, -1]], 0, atol=1e-9)  # rest to rest
    planned = plan_trajectory(m, start, goal, limits=limits, margin=margin, knots=10)
    assert planned.duration > 0
    ctrl = ResolvedRateController(m, limits, margin, dt=0.002, solver="osqp")
    qdot = ctrl.step(m.inverse_kinematics(start), start, goal)
    assert qdot.shape == (6,) and np.all(np.abs(qdot) <= limits.velocity + 1e-9)
    result = simulate(m, ctrl, goal, duration=0.05, q0=m.inverse_kinematics(start), pose0=start)
    assert np.all(np.isfinite(result.q))
