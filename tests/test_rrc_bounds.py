"""The controller holds the platform's path bounds (height, tilt, spherical-joint cone) as hard
rows of its QP (planner.control.bounds): the excess and its twist gradient against the model and
finite differences, and closed loops whose target lies beyond a bound, in which the true
platform (forward kinematics of the motors) stops at the bound and never passes it."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DT, HOME

from planner import ControllerGains, MotorLimits, PlatformBounds, SingularityMargin
from planner.control.bounds import O_CORRECTIONS, pose_excess
from planner.control.rrc import ResolvedRateController
from planner.control.simulate import simulate
from planner.errors import LimitViolationError, UnsupportedLimitError
from planner.limits.platform import tilt_of
from planner.limits.pose_rows import SMOOTHING
from screwkin import Pose
from screwkin.manipulators import GoughStewart, ThreeRPS
from screwkin.pose import exp_so3

MARGIN = SingularityMargin(inverse=0.2, forward=0.05)
ADAPTIVE = ControllerGains(barrier=None)
#: Every bound kind at once on the Tsai-Tahmasebi robot of conftest (home: 0.17 m, level, cones
#: 47.2 deg).
ALL = PlatformBounds(z_min=0.12, z_max=0.2, tilt_max=np.radians(20), spherical_cone=1.0)


def _limits(q, travel=0.08):
    return MotorLimits(velocity=0.5, acceleration=5.0, lower=q - travel, upper=q + travel)


def _excess(ctrl, pose):
    g, coef = np.zeros(ctrl._bounds.k), np.zeros((ctrl._bounds.k, 6))
    pose_excess(ctrl.rows.bound_table, pose.position, pose.rotation, g, coef)
    return g, coef


def _moved(pose, twist, h):
    """The pose after the constant twist ``[omega; v_P]`` for ``h`` seconds."""
    return Pose(pose.position + h * twist[3:], exp_so3(h * twist[:3]) @ pose.rotation)


def _random_poses(model, rng, count):
    out = []
    while len(out) < count:
        pose = Pose.from_rotvec(
            HOME.position + rng.uniform(-0.03, 0.03, 3), rng.uniform(-0.3, 0.3, 3)
        )
        try:
            model.inverse_kinematics(pose)
        except Exception:
            continue
        out.append(pose)
    return out


def test_excess_is_the_models_height_tilt_and_cone(model, q_home):
    """Rows in the order height_min, height_max, tilt, cone[i] (the angles smoothed as
    ``phi(theta) = hypot(theta, SMOOTHING limit)``); the cone's value is checked against the
    model's own ``limb_base_cosines``."""
    ctrl = ResolvedRateController(model, _limits(q_home), MARGIN, DT, bounds=ALL)
    labels = ctrl.rows.labels[ctrl.rows.bound]
    assert labels == ("height_min", "height_max", "tilt", "cone[0]", "cone[1]", "cone[2]")
    for pose in _random_poses(model, np.random.default_rng(0), 20):
        g, _ = _excess(ctrl, pose)
        z = pose.position[2]
        cones = np.arccos(np.asarray(model.limb_base_cosines(pose)))
        angles = np.array([np.radians(20), tilt_of(pose.rotation), 1.0, *cones])
        phi = np.hypot(angles, SMOOTHING * np.repeat([np.radians(20), 1.0], [2, 4]))
        expected = [z - 0.12, 0.2 - z, phi[0] - phi[1], *(phi[2] - phi[3:])]
        np.testing.assert_allclose(g, expected, atol=1e-12)


def test_twist_gradients_match_finite_differences(model, q_home):
    ctrl = ResolvedRateController(model, _limits(q_home), MARGIN, DT, bounds=ALL)
    rng = np.random.default_rng(1)
    h = 1e-6
    for pose in _random_poses(model, rng, 20):
        _, coef = _excess(ctrl, pose)
        for _ in range(3):
            xi = rng.normal(size=6)
            fd = _excess(ctrl, _moved(pose, xi, h))[0] - _excess(ctrl, _moved(pose, xi, -h))[0]
            np.testing.assert_allclose(coef @ xi, fd / (2 * h), rtol=1e-6, atol=1e-8)


def _true_excess(model, run, bounds, kind):
    """The bound's excess along the true motion, from the simulation's poses (independent of
    the controller's tables)."""
    if kind == "height_max":
        return bounds.z_max - run.positions[:, 2]
    if kind == "height_min":
        return run.positions[:, 2] - bounds.z_min
    if kind == "tilt":
        return bounds.tilt_max - tilt_of(run.rotations)
    cones = np.arccos(np.asarray(model.limb_base_cosines(run.poses)))
    return bounds.spherical_cone - np.max(cones, axis=-1)


#: (bound, target beyond it, excess kind, final excess within which the platform has stopped)
TT_CASES = {
    "height_max": (PlatformBounds(z_max=0.19), Pose(np.array([0.0, 0.01, 0.21]), np.eye(3))),
    "height_min": (PlatformBounds(z_min=0.15), Pose(np.array([0.01, 0.0, 0.13]), np.eye(3))),
    "tilt": (
        PlatformBounds(tilt_max=np.radians(10)),
        Pose.from_rotvec([0.0, 0.0, 0.17], [np.radians(15), np.radians(3), 0.0]),
    ),
    "cone": (
        PlatformBounds(spherical_cone=np.radians(50)),
        Pose(np.array([0, 0, 0.13]), np.eye(3)),
    ),
}


@pytest.mark.parametrize("kind", list(TT_CASES))
@pytest.mark.parametrize("gains", [None, ADAPTIVE], ids=["fixed", "adaptive"])
def test_target_beyond_a_bound_stops_at_the_bound(model, q_home, kind, gains):
    """Fused tick (active-set solver): every tick's true pose keeps the bound (to 1e-12), the
    platform ends at the bound (the fixed 5/s barrier within its exponential tail, the adaptive
    one within 1e-4 of it) and no tick falls back."""
    bounds, target = TT_CASES[kind]
    ctrl = ResolvedRateController(model, _limits(q_home), MARGIN, DT, gains=gains, bounds=bounds)
    assert ctrl._fused is not None
    run = simulate(model, ctrl, target, duration=1.0, pose0=HOME)
    assert run.failure is None and run.violations == []
    assert run.statuses.get("fallback", 0) == 0
    g = _true_excess(model, run, bounds, kind)
    assert np.min(g) >= -1e-12
    assert g[-1] <= (1e-4 if gains is ADAPTIVE else 0.05 * g[0])


class _Counting:
    """A controller wrapper for :func:`simulate` that counts the ticks whose command the
    platform bounds' check corrected."""

    def __init__(self, ctrl):
        self.ctrl, self.dt, self.limit_set = ctrl, ctrl.dt, ctrl.limit_set
        self.corrected = 0

    def step(self, *args):
        u = self.ctrl.step(*args)
        self.corrected += self.ctrl._bounds.bw[O_CORRECTIONS] > 0
        return u

    last_status = property(lambda self: self.ctrl.last_status)
    last_n_active = property(lambda self: self.ctrl.last_n_active)
    last_iterations = property(lambda self: self.ctrl.last_iterations)


@pytest.mark.parametrize("fused", [True, False])
def test_a_tilt_turned_across_its_gradient_is_caught_by_the_exact_check(model, q_home, fused):
    """At the tilt bound about x, a target tilted about y asks for an angular velocity about
    y, which the row (its gradient lies along x) does not see while the tilt grows at second
    order: the check at the predicted pose corrects those commands and the bound holds."""
    bounds = PlatformBounds(tilt_max=np.radians(10))
    start = Pose.from_rotvec(HOME.position, [np.radians(10) - 1e-7, 0.0, 0.0])
    target = Pose.from_rotvec(HOME.position, [np.radians(10), np.radians(10), 0.0])
    ctrl = ResolvedRateController(model, _limits(q_home), MARGIN, DT, bounds=bounds)
    if not fused:
        ctrl._fused = None
    counting = _Counting(ctrl)
    run = simulate(model, counting, target, duration=0.3, pose0=start)
    assert run.failure is None and run.violations == []
    assert run.statuses.get("fallback", 0) == 0
    assert np.min(_true_excess(model, run, bounds, "tilt")) >= -1e-12
    assert counting.corrected > 0


@pytest.mark.parametrize("lag", [0.0, 0.01])
def test_fused_tick_equals_the_python_path_with_bounds(model, q_home, lag):
    """The same commands, bit for bit, with every bound kind active near its limit (and with
    the lag model, whose bound rows work at the rest position)."""
    bounds = PlatformBounds(z_max=0.18, tilt_max=np.radians(6), spherical_cone=np.radians(50))
    target = Pose.from_rotvec([0.01, 0.0, 0.2], [np.radians(9), 0.0, 0.0])
    runs = []
    for fused in (True, False):
        ctrl = ResolvedRateController(
            model, _limits(q_home), MARGIN, DT, bounds=bounds, motor_lag=lag
        )
        if not fused:
            ctrl._fused = None
        runs.append(simulate(model, ctrl, target, duration=0.3, pose0=HOME, motor_lag=lag))
    assert runs[0].violations == [] and runs[0].statuses == runs[1].statuses
    np.testing.assert_array_equal(runs[0].qdot, runs[1].qdot)


@pytest.mark.parametrize("kind", ["height_max", "tilt"])
@pytest.mark.parametrize(
    "robot", [GoughStewart.symmetric(), ThreeRPS.symmetric()], ids=["gough-stewart", "three-rps"]
)
def test_other_robots_hold_the_bounds_on_the_python_path(robot, kind):
    """Gough-Stewart (six dof) and 3-RPS (lower mobility: its check takes the forward
    kinematics of the predicted motor positions) from their home pose, 0.25 m up and level."""
    home = robot.home
    q0 = np.asarray(robot.inverse_kinematics(home), dtype=float)
    lim = MotorLimits(velocity=0.2, acceleration=2.0, lower=q0 - 0.1, upper=q0 + 0.1)
    if kind == "height_max":
        bounds = PlatformBounds(z_max=0.26)
        up = np.array([0.0, 0.0, 0.03])
        goal = Pose(home.position + up, home.rotation)
        if isinstance(robot, ThreeRPS):
            goal = robot.complete_pose(0.28, 0.0, 0.0)
    else:
        bounds = PlatformBounds(tilt_max=np.radians(5))
        goal = Pose.from_rotvec(home.position, np.radians([8.0, 2.0, 0.0]))
        if isinstance(robot, ThreeRPS):
            goal = robot.complete_pose(0.25, np.radians(8.0), np.radians(2.0))
    ctrl = ResolvedRateController(robot, lim, MARGIN, 0.002, bounds=bounds, gains=ADAPTIVE)
    assert ctrl._fused is None
    run = simulate(robot, ctrl, goal, duration=0.6, pose0=home)
    assert run.failure is None and run.violations == []
    assert run.statuses.get("fallback", 0) == 0
    g = _true_excess(robot, run, bounds, kind)
    assert np.min(g) >= -1e-12 and g[-1] <= 1e-3 * g[0]


def test_a_start_outside_a_bound_is_refused_by_name(model, q_home):
    ctrl = ResolvedRateController(
        model, _limits(q_home), MARGIN, DT, bounds=PlatformBounds(z_max=0.16)
    )
    with pytest.raises(LimitViolationError) as info:
        ctrl.step(q_home, HOME, HOME)
    assert "height_max" in str(info.value) and "start pose" in str(info.value)
    with pytest.raises(LimitViolationError):
        ResolvedRateController(
            model, _limits(q_home), MARGIN, DT, bounds=PlatformBounds(z_max=0.16), warmup=HOME
        )


def test_the_cone_needs_a_robot_with_spherical_joint_cones():
    robot = GoughStewart.symmetric()
    with pytest.raises(UnsupportedLimitError) as info:
        ResolvedRateController(
            robot, MotorLimits(0.5, 5.0), MARGIN, DT, bounds=PlatformBounds(spherical_cone=1.0)
        )
    assert info.value.limit == "cone" and info.value.formulation == "control"
