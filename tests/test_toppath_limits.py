"""Fixed-path timing of every limit on every model: held or refused by name; platform speed
against toppra; the 3-RPS (lower mobility) path against toppra on the same motor spline.

References: ``toppra`` (TOPP-RA, seidel solver) with the same motor spline, gridpoints and
limits, and a generic toppra constraint for the platform speed; the planner's between-knot
checker (:func:`planner.trajectory.check_trajectory`) on a 1 kHz resample; the model's own
forward kinematics of the motor spline for the 3-RPS interpolated poses.
"""

from __future__ import annotations

import numpy as np
import pytest
import toppra
import toppra.algorithm
import toppra.constraint
from toppra.constraint.linear_constraint import LinearConstraint

from planner import (
    FootDisk,
    LimitViolationError,
    MotorLimits,
    PlatformBounds,
    SingularityMargin,
    time_optimal_along_path,
)
from planner.errors import UnsupportedLimitError
from planner.topp.certificate import discretisation_bound
from planner.topp.check import MANIFOLD_TOL
from planner.topp.rows import topp_limits
from planner.trajectory import check_trajectory
from planner.trajectory.path import SplinePath
from screwkin.manipulators import GoughStewart, ThreeRPS, TsaiTahmasebi
from screwkin.manipulators.base import SphericalJointCones
from screwkin.pose import Pose, exp_so3

toppra.setup_logging("WARNING")

TT = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
GS = GoughStewart.symmetric()
RPS = ThreeRPS.symmetric()
GRID = np.linspace(0, 1, 100)


def tt_path(n=30):
    s = np.linspace(0, 1, n)
    pos = np.stack(
        [0.05 * np.sin(2 * np.pi * s), 0.04 * (1 - np.cos(2 * np.pi * s)), 0.15 + 0.02 * s], 1
    )
    rv = np.stack([0.1 * np.sin(np.pi * s), 0.1 * s, 0.2 * s], 1)
    return Pose(pos, exp_so3(rv))


def gs_path(n=20):
    s = np.linspace(0, 1, n)
    pos = np.stack([0.03 * np.sin(2 * np.pi * s), 0.02 * s, 0.3 + 0.02 * s], 1)
    return Pose(pos, exp_so3(np.stack([0.05 * s, 0 * s, 0.1 * s], 1)))


def rps_path(n=20, amp=0.15):
    """Poses on the 3-RPS motion manifold: height and two tilts, parasitic motion completed."""
    s = np.linspace(0, 1, n)
    poses = [
        RPS.complete_pose(
            0.22 + 0.04 * si, amp * np.sin(2 * np.pi * si), 0.7 * amp * (1 - np.cos(2 * np.pi * si))
        )
        for si in s
    ]
    return Pose(np.stack([p.position for p in poses]), np.stack([p.rotation for p in poses]))


PATHS = {
    "TsaiTahmasebi": (TT, tt_path()),
    "GoughStewart": (GS, gs_path()),
    "ThreeRPS": (RPS, rps_path()),
}


def _cone_angle(model, poses):
    return float(np.degrees(np.arccos(np.clip(model.limb_base_cosines(poses), -1, 1))).max())


def case_limits(limit, model, poses):
    """``(MotorLimits, margin, bounds)`` with ``limit`` set (loosely: it holds on the path)."""
    q0 = np.asarray(model.inverse_kinematics(poses[0]))
    motor = {"velocity": 0.3, "acceleration": 2.0}
    margin = bounds = None
    if limit == "jerk":
        motor["jerk"] = 50.0
    elif limit == "foot_speed":
        motor["foot_speed"] = 0.25
    elif limit == "foot_acceleration":
        motor["foot_acceleration"] = 1.5
    elif limit == "foot_region":
        motor["foot_regions"] = tuple(
            FootDisk(tuple(c), 1.0) for c in q0[: len(q0) // 2 * 2].reshape(-1, 2)
        )
    elif limit == "travel":
        q = np.asarray(model.inverse_kinematics(poses))
        motor["lower"], motor["upper"] = q.min(0) - 0.01, q.max(0) + 0.01
    elif limit == "margin":
        margin = SingularityMargin(inverse=0.01, forward=0.001)
    elif limit == "height":
        z = poses.position[:, 2]
        bounds = PlatformBounds(z_min=z.min() - 0.01, z_max=z.max() + 0.01)
    elif limit == "tilt":
        bounds = PlatformBounds(tilt_max=np.pi / 2)
    elif limit == "cone":
        cone = _cone_angle(model, poses) + 1 if isinstance(model, SphericalJointCones) else 89.0
        bounds = PlatformBounds(spherical_cone=np.radians(cone))
    elif limit == "platform_speed":
        bounds = PlatformBounds(speed_max=0.05)
    return MotorLimits(**motor), margin, bounds


LIMITS = [
    "travel",
    "jerk",
    "foot_speed",
    "foot_acceleration",
    "foot_region",
    "margin",
    "height",
    "tilt",
    "cone",
    "platform_speed",
]
#: What each model refuses, and the capability it lacks (None: the formulation refuses).
REFUSED = (
    {("jerk", name): "second order" for name in PATHS}
    | {
        (lim, name): "PlanarFeet"
        for lim in ("foot_speed", "foot_acceleration", "foot_region")
        for name in ("GoughStewart", "ThreeRPS")
    }
    | {("cone", name): "SphericalJointCones" for name in ("GoughStewart", "ThreeRPS")}
)


@pytest.mark.parametrize("model_name", list(PATHS))
@pytest.mark.parametrize("limit", LIMITS)
def test_every_limit_on_every_model_is_held_or_refused_by_name(limit, model_name):
    model, poses = PATHS[model_name]
    limits, margin, bounds = case_limits(limit, model, poses)
    reason = REFUSED.get((limit, model_name))
    if reason is not None:
        # Refused before any work: an unreachable path would otherwise be the error.
        far = Pose(poses.position + np.array([0.0, 0.0, 5.0]), poses.rotation)
        with pytest.raises(UnsupportedLimitError, match=reason) as info:
            time_optimal_along_path(model, far, limits, margin, bounds=bounds)
        assert info.value.limit == limit and info.value.formulation == "topp"
        assert info.value.model == model_name and limit in str(info.value)
        return
    traj = time_optimal_along_path(model, poses, limits, margin, bounds=bounds)
    check = check_trajectory(traj, limits, margin, bounds, rate=1000.0, tolerance=0.01)
    assert check.ok, check.broken
    assert traj.duration > 0


# --------------------------------------------------------------------------- platform speed


class PlatformSpeedConstraint(LinearConstraint):
    """``|p'(s)| sdot <= v_max`` for toppra, from its own spline of the platform positions."""

    def __init__(self, positions, s, v_max, dof):
        super().__init__()
        self.position = toppra.SplineInterpolator(s, positions)
        self.v_max = v_max
        self.dof = dof

    def compute_constraint_params(self, path, gridpoints):
        speed2 = (self.position(gridpoints, 1) ** 2).sum(axis=1)
        xbound = np.stack([np.zeros(len(gridpoints)), self.v_max**2 / speed2], axis=1)
        return None, None, None, None, None, None, xbound


def toppra_duration(path, limits, grid, extra=()):
    limits = limits.bind(path.n_motors)
    spline = toppra.SplineInterpolator(path.s, path.q_knots)
    vel = toppra.constraint.JointVelocityConstraint(
        np.stack([-limits.velocity, limits.velocity], 1)
    )
    acc = toppra.constraint.JointAccelerationConstraint(
        np.stack([-limits.acceleration, limits.acceleration], 1)
    )
    algo = toppra.algorithm.TOPPRA(
        [vel, acc, *extra], spline, gridpoints=grid, solver_wrapper="seidel"
    )
    _, sd, _ = algo.compute_parameterization(0, 0)
    return float(np.sum(2 * np.diff(grid) / (sd[1:] + sd[:-1])))


def dense_platform_speed(traj, n=20001):
    """``|v_P|`` at ``n`` uniform ``s`` from the timing's ``sdot^2`` (linear per knot interval)."""
    tm = traj.timing
    s = np.linspace(0, 1, n)
    i = np.clip(np.searchsorted(tm.s, s, side="right") - 1, 0, len(tm.sddot) - 1)
    x = np.maximum(tm.sdot[i] ** 2 + 2 * tm.sddot[i] * (s - tm.s[i]), 0.0)
    _, xi, _ = traj.path.pose_derivatives(s)
    return np.linalg.norm(xi[:, 3:6], axis=1) * np.sqrt(x)


@pytest.mark.parametrize("model_name", ["TsaiTahmasebi", "ThreeRPS"])
def test_platform_speed_binds_holds_and_matches_toppra(model_name):
    model, poses = PATHS[model_name]
    limits = MotorLimits(velocity=1.0, acceleration=5.0)
    v_max = 0.05
    bounds = PlatformBounds(speed_max=v_max)
    free = time_optimal_along_path(model, poses, limits)
    plain = time_optimal_along_path(
        model, poses, limits, gridpoints=GRID, bounds=bounds, interior_checks=0, tolerance=None
    )
    path = plain.path
    extra = PlatformSpeedConstraint(poses.position, path.s, v_max, path.n_motors)
    ref = toppra_duration(path, limits, GRID, [extra])
    assert plain.duration == pytest.approx(ref, rel=2e-4)
    traj = time_optimal_along_path(model, poses, limits, gridpoints=GRID, bounds=bounds)
    assert traj.duration > 1.5 * free.duration  # the platform speed binds
    assert ref * (1 - 2e-4) <= traj.duration <= 1.01 * ref
    speed = dense_platform_speed(traj)
    assert speed.max() > 0.99 * v_max
    bound = discretisation_bound(traj.path, topp_limits(model, limits, None, bounds), traj.timing)
    assert speed.max() <= v_max * bound.factor("platform_speed")[0] <= v_max * 1.01
    smp = traj.sample_at_rate(1000.0)
    assert np.linalg.norm(smp.twists[:, 3:6], axis=1).max() <= v_max * 1.01


# --------------------------------------------------------------------------- lower mobility


def test_three_rps_path_matches_toppra_and_holds_its_limits():
    poses = rps_path()
    assert np.abs(RPS.constraint_residuals(poses)).max() < 1e-12
    limits = MotorLimits(velocity=[0.05, 0.04, 0.05], acceleration=0.3)
    path = SplinePath(RPS, poses)
    ref = toppra_duration(path, limits, GRID)
    plain = time_optimal_along_path(
        RPS, poses, limits, gridpoints=GRID, interior_checks=0, tolerance=None
    )
    assert plain.duration == pytest.approx(ref, rel=2e-4)
    traj = time_optimal_along_path(RPS, poses, limits, gridpoints=GRID)
    assert ref * (1 - 2e-4) <= traj.duration <= 1.01 * ref
    check = check_trajectory(traj, limits, rate=1000.0, tolerance=0.01)
    assert check.ok, check.broken
    assert max(check.families[f"velocity[{j}]"] for j in range(3)) > -0.01  # binds
    # The interpolated poses the limits are judged on are the robot's: FK of the motor spline.
    t = np.linspace(0, traj.duration, 41)
    smp = traj.sample(t)
    for k in range(len(t)):
        fk = RPS.forward_kinematics(smp.q[k], smp.poses[k])
        assert np.linalg.norm(fk.position - smp.poses.position[k]) < 2 * MANIFOLD_TOL
    assert np.abs(RPS.constraint_residuals(smp.poses)).max() <= MANIFOLD_TOL


def test_three_rps_height_is_checked_on_the_path():
    poses = rps_path()
    limits = MotorLimits(velocity=0.05, acceleration=0.3)
    z = poses.position[:, 2]
    with pytest.raises(LimitViolationError, match=r"\(s = 0\.\d+\).*height_max") as info:
        time_optimal_along_path(
            RPS, poses, limits, bounds=PlatformBounds(z_max=0.5 * (z.min() + z.max()))
        )
    assert "height_max" in [v.label for v in info.value.records]


def test_three_rps_path_too_sparse_for_the_manifold_is_refused():
    with pytest.raises(LimitViolationError, match=r"constraint\[\d\].*off the motion manifold"):
        time_optimal_along_path(RPS, rps_path(5), MotorLimits(0.05, 0.3))
