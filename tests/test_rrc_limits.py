"""The controller's lowering of the limits (planner.limits.qp_rows, planner.control.assembly):
every limit is lowered or refused by name, the rows follow one label scheme, the row kinds are
assembled like their numpy transcriptions, and the new platform-speed limit holds."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DT, HOME

from planner import MotorLimits, PlatformBounds, SingularityMargin
from planner.control.rrc import ResolvedRateController
from planner.control.simulate import simulate
from planner.errors import InvalidArgumentError, UnsupportedLimitError
from planner.limits import FootPolygon, inscribed_polygon
from planner.limits.qp_rows import inscribed_polyhedron
from screwkin import Pose
from screwkin.manipulators import GoughStewart, ThreeRPS

MARGIN = SingularityMargin(inverse=0.2, forward=0.05)


def limits_around(q, travel=0.05, **kw):
    return MotorLimits(velocity=0.5, acceleration=5.0, lower=q - travel, upper=q + travel, **kw)


# ---------------------------------------------------------------- contract


def test_limits_without_a_controller_lowering_are_refused_by_name(model, q_home):
    lim = limits_around(q_home, jerk=50.0)
    with pytest.raises(UnsupportedLimitError) as info:
        ResolvedRateController(model, lim, MARGIN, DT)
    assert info.value.limit == "jerk" and info.value.formulation == "control"
    assert info.value.model == "TsaiTahmasebi"
    assert "jerk" in str(info.value)


@pytest.mark.parametrize("model_class", [GoughStewart, ThreeRPS])
@pytest.mark.parametrize("field", ["foot_speed", "foot_acceleration"])
def test_foot_limits_on_robots_without_planar_feet_are_refused(model_class, field):
    robot = model_class.symmetric()
    with pytest.raises(UnsupportedLimitError) as info:
        ResolvedRateController(robot, MotorLimits(0.5, 5.0, **{field: 0.4}), MARGIN, DT)
    assert info.value.limit == field and info.value.model == model_class.__name__
    assert "PlanarFeet" in str(info.value)


def test_a_non_model_is_refused(q_home):
    class NotARobot:
        n_motors = 6
        n_limbs = 3

    with pytest.raises(InvalidArgumentError, match="ParallelManipulator"):
        ResolvedRateController(NotARobot(), limits_around(q_home), MARGIN, DT)


def test_every_row_carries_a_label_of_its_limit_set(model, q_home):
    feet = q_home.reshape(3, 2)
    square = [[-0.01, -0.01], [0.01, -0.01], [0.01, 0.01], [-0.01, 0.01]]
    regions = tuple(FootPolygon(np.asarray(square) + f) for f in feet)
    lim = limits_around(q_home, foot_speed=0.4, foot_acceleration=4.0, foot_regions=regions)
    ctrl = ResolvedRateController(model, lim, MARGIN, DT, bounds=PlatformBounds(speed_max=0.1))
    known = set(ctrl.limit_set.labels())
    assert set(ctrl.rows.labels) <= known
    assert {a for pair in ctrl.rows.poly_sources for a in pair if a} <= known
    assert ctrl.rows.box_names == ("velocity", "acceleration", "travel")
    # the speed and acceleration polygons share their rows: one row per normal and foot
    k = len(inscribed_polygon(16)[0])
    assert len(ctrl.rows.poly_rows) == 3 * k
    assert all(s == (f"foot_speed[{i}]", f"foot_acceleration[{i}]")
               for i in range(3) for s in ctrl.rows.poly_sources[i * k : (i + 1) * k])  # fmt: skip
    n_ps = len(inscribed_polyhedron(1)[0])
    assert ctrl.rows.labels[:4] == (*(f"inverse_margin[{i}]" for i in range(3)), "forward_margin")
    assert ctrl.rows.labels[4 : 4 + n_ps] == ("platform_speed",) * n_ps
    assert ctrl.rows.labels[ctrl.rows.lin] == tuple(
        f"foot_region[{i}]" for i in range(3) for _ in range(4)
    )


def test_binding_polygons_are_named_by_the_bound_that_binds(model, q_home):
    """From rest toward a far target the acceleration polygons bind first (``foot_acceleration``),
    later the speed polygons (``foot_speed``); no old spelling appears."""
    lim = MotorLimits(velocity=0.5, acceleration=5.0, foot_speed=0.05, foot_acceleration=2.0)
    ctrl = ResolvedRateController(model, lim, MARGIN, DT, solver="daqp")
    target = Pose.from_rotvec([0.04, 0.03, 0.17], [0.0, 0.0, 0.0])
    q, pose, seen = q_home.copy(), HOME, set()
    for _ in range(120):
        u = ctrl.step(q, pose, target)
        seen.update(ctrl.last.active_constraints)
        q = q + DT * u
        pose = model.forward_kinematics(q, pose)
    assert any(s.startswith("foot_acceleration[") for s in seen)
    assert any(s.startswith("foot_speed[") for s in seen)
    assert not any(s.startswith(("foot_polygon", "qdot", "qddot", "q[")) for s in seen)


# ---------------------------------------------------------------- row kinds against numpy


def test_twist_and_damper_rows_match_numpy(model, q_home):
    """Platform-speed rows ``[0, n_k] M``, polygon-edge dampers ``n_e . u <= beta(b - n_e . X)``
    and the barrier rows, against a numpy transcription at a random state."""
    from planner.control.rrc import braking_velocity

    feet = q_home.reshape(3, 2)
    square = np.array([[-0.01, -0.01], [0.01, -0.01], [0.01, 0.01], [-0.01, 0.01]])
    regions = tuple(FootPolygon(square + f) for f in feet)
    lim = limits_around(q_home, foot_regions=regions)
    ctrl = ResolvedRateController(model, lim, MARGIN, DT, bounds=PlatformBounds(speed_max=0.1))
    pose = Pose.from_rotvec([0.004, -0.003, 0.172], [0.02, -0.01, 0.03])
    q = np.asarray(model.inverse_kinematics(pose))
    ctrl.step(q, pose, HOME)
    rep = ctrl.last
    s = model.evaluate(pose, gradients=True)
    M = np.linalg.solve(s.Jx, s.Jq)
    normals, c = inscribed_polyhedron(1)
    rows = ctrl.rows
    A = rep.qp.A
    np.testing.assert_allclose(A[:4], s.margin_gradients @ M, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(A[4 : 4 + len(normals)], normals @ M[3:6], rtol=1e-12, atol=1e-13)
    # bounds are sent backed off by 1e-6 (1 + |row|_1 + |bound|)
    gap = 0.1 * c - rep.qp.u[4 : 4 + len(normals)]
    assert np.all(gap > 0) and np.all(gap < 1e-5)
    assert np.all(rep.qp.l[4 : 4 + len(normals)] + 0.1 * c > 0)
    # edge dampers: braking along the edge normal at the deceleration available along it
    xy = q.reshape(3, 2)
    for r in range(rows.lin.start, rows.lin.stop):
        e = r - rows.lin.start
        i, k = divmod(e, 4)
        nrm = regions[i].A[k]
        a_n = np.min(np.where(np.abs(nrm) > 1e-12, 5.0 / np.maximum(np.abs(nrm), 1e-300), np.inf))
        beta = braking_velocity(regions[i].b[k] - nrm @ xy[i], a_n, DT)
        np.testing.assert_allclose(A[r, 2 * i : 2 * i + 2], nrm, atol=0)
        assert 0 < beta - rep.qp.u[r] < 1e-5


# ---------------------------------------------------------------- platform speed


def test_inscribed_polyhedron_lies_in_the_ball_and_touches_it():
    """Independent of the hull: along 200 000 random directions the polyhedron's radius
    ``c / max_k |n_k . d|`` never exceeds 1, and it comes within 1e-3 of 1 (its vertices)."""
    rng = np.random.default_rng(3)
    d = rng.standard_normal((200_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    for level in (0, 1, 2):
        normals, c = inscribed_polyhedron(level)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-15)
        radius = c / np.abs(d @ normals.T).max(axis=1)
        assert radius.max() <= 1 + 1e-12
        assert radius.max() > 1 - 1e-3
        assert radius.min() >= c - 1e-12


def test_platform_speed_holds_in_closed_loop(model, q_home):
    v_max = 0.04
    lim = limits_around(q_home, travel=0.04)
    ctrl = ResolvedRateController(model, lim, MARGIN, DT, bounds=PlatformBounds(speed_max=v_max))
    target = Pose.from_rotvec([0.03, -0.02, 0.18], [0.1, 0.0, 0.1])
    res = simulate(model, ctrl, target, duration=0.8, pose0=HOME)
    assert res.completed and res.violations == [] and "fallback" not in res.statuses
    twist_speed = []
    q, pose = res.q, res.poses
    for k in range(len(res.qdot)):
        p = Pose(pose.position[k], pose.rotation[k])
        Jx, Jq = model.jacobians(p)
        twist_speed.append(np.linalg.norm(np.linalg.solve(Jx, Jq @ res.qdot[k])[3:6]))
    twist_speed = np.asarray(twist_speed)
    assert twist_speed.max() <= v_max * (1 + 1e-6)
    assert twist_speed.max() > v_max * inscribed_polyhedron(1)[1]  # the limit was used
    # and without the limit the same move is faster
    free = ResolvedRateController(model, lim, MARGIN, DT)
    res_free = simulate(model, free, target, duration=0.8, pose0=HOME)
    chord = np.linalg.norm(np.diff(res_free.positions, axis=0), axis=1) / DT
    assert chord.max() > 1.5 * v_max
    assert len(q) == len(res.times)


def test_foot_polygon_regions_hold_in_closed_loop(model, q_home):
    """Square travel regions (linear dampers, one per edge) hold while the target pulls the feet
    out of them, and the edges bind."""
    feet = q_home.reshape(3, 2)
    square = np.array([[-0.004, -0.004], [0.004, -0.004], [0.004, 0.004], [-0.004, 0.004]])
    regions = tuple(FootPolygon(square + f) for f in feet)
    lim = MotorLimits(velocity=0.5, acceleration=5.0, foot_regions=regions)
    ctrl = ResolvedRateController(model, lim, MARGIN, DT)
    target = Pose(np.array([0.03, 0.02, 0.17]), np.eye(3))
    res = simulate(model, ctrl, target, duration=0.5, pose0=HOME)
    assert res.completed and res.violations == [] and "fallback" not in res.statuses
    offset = np.abs(res.q.reshape(-1, 3, 2) - feet)
    assert offset.max() <= 0.004 + 1e-9
    assert offset.max() > 0.0039
    assert any(n.startswith("foot_region[") for n in ctrl.last.active_constraints)
