"""Tests of planner.trajectory.result (and the path/timing/interpolation pieces it is built from).

Every derivative the trajectory reports is checked against finite differences of the quantity
it differentiates (poses, inverse kinematics, the reported velocities), which use none of the
Jacobian or left-Jacobian algebra of the implementation.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from _toy_model import ToyLegs
from hypothesis import given
from hypothesis import strategies as st

from planner import Trajectory, TrajectorySample
from planner.trajectory._interp import left_jacobian, left_jacobian_derivative
from planner.trajectory.path import PathTiming, SplinePath
from planner.trajectory.result import KnotTrajectory, PathTrajectory
from screwkin.errors import InvalidInputError
from screwkin.manipulators import TsaiTahmasebi
from screwkin.pose import Pose, exp_so3

H = 1e-5


def _omega_fd(p: Pose, m: Pose, mid: Pose, h: float) -> np.ndarray:
    """Spatial angular velocity from ``dR/dt R^T`` by central differences."""
    W = (p.rotation - m.rotation) / (2 * h) @ np.swapaxes(mid.rotation, -1, -2)
    return np.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], -1)


def _random_knots(rng, K, z=0.35, scale=0.05):
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.3, 0.7, K - 1))]) + 2.0
    pos = np.array([0.0, 0.0, z]) + scale * rng.standard_normal((K, 3))
    rot = exp_so3(0.3 * rng.standard_normal((K, 3)))
    return t, Pose(pos, rot), 0.2 * rng.standard_normal((K, 6)), 0.5 * rng.standard_normal((K, 6))


def _check_derivatives(traj: Trajectory, model, n=31, atol_scale=1e-6):
    # Off the knots: the jerk may jump there (C2 segments), which biases central differences of
    # qdot by about h * jump / 4.
    tt = np.linspace(0, traj.duration, n)[1:-1] + 0.37 * traj.duration / n
    mid, p, m = traj.sample(tt), traj.sample(tt + H), traj.sample(tt - H)
    q_p = model.inverse_kinematics(p.poses)
    q_m = model.inverse_kinematics(m.poses)
    np.testing.assert_allclose(mid.q, model.inverse_kinematics(mid.poses), atol=1e-6)
    scale_v = max(1.0, np.abs(mid.qdot).max())
    scale_a = max(1.0, np.abs(mid.qddot).max())
    np.testing.assert_allclose(mid.qdot, (q_p - q_m) / (2 * H), atol=atol_scale * scale_v)
    np.testing.assert_allclose(mid.qddot, (p.qdot - m.qdot) / (2 * H), atol=atol_scale * scale_a)
    v_fd = (p.poses.position - m.poses.position) / (2 * H)
    np.testing.assert_allclose(mid.twists[:, 3:], v_fd, atol=1e-7)
    np.testing.assert_allclose(
        mid.twists[:, :3], _omega_fd(p.poses, m.poses, mid.poses, H), atol=1e-7
    )


# --------------------------------------------------------------------------- SO(3) helpers


@given(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6))
def test_left_jacobian_maps_tangent_rates_to_spatial_omega(vals):
    phi, d = np.array(vals[:3]), np.array(vals[3:]) * 0.5
    h = 1e-6
    R = exp_so3(phi)
    W = (exp_so3(phi + h * d) - exp_so3(phi - h * d)) / (2 * h) @ R.T
    omega_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
    np.testing.assert_allclose(left_jacobian(phi) @ d, omega_fd, atol=1e-8)
    dJ_fd = (left_jacobian(phi + h * d) - left_jacobian(phi - h * d)) / (2 * h)
    np.testing.assert_allclose(left_jacobian_derivative(phi, d), dJ_fd, atol=1e-8)


def test_left_jacobian_series_branch_is_continuous():
    d = np.array([0.3, -0.2, 0.5])
    for t in (0.0999999, 0.1000001, 1e-7, 0.0):
        phi = t * np.array([0.6, 0.0, 0.8])
        h = 1e-6
        dJ_fd = (left_jacobian(phi + h * d) - left_jacobian(phi - h * d)) / (2 * h)
        np.testing.assert_allclose(left_jacobian_derivative(phi, d), dJ_fd, atol=1e-8)


# --------------------------------------------------------------------------- knot trajectories


@pytest.mark.parametrize("with_rates", [False, True])
def test_knot_trajectory_interpolates_knot_data(with_rates):
    rng = np.random.default_rng(1)
    t, poses, tw, rates = _random_knots(rng, 6)
    traj = Trajectory.from_knots(ToyLegs(), t, poses, tw, rates if with_rates else None)
    assert isinstance(traj, KnotTrajectory)
    assert traj.degree == (5 if with_rates else 3)
    np.testing.assert_allclose(traj.knot_times, t - t[0])
    assert traj.duration == pytest.approx(t[-1] - t[0])
    smp = traj.sample(traj.knot_times)
    np.testing.assert_allclose(smp.poses.position, poses.position, atol=1e-14)
    np.testing.assert_allclose(smp.poses.rotation, poses.rotation, atol=1e-14)
    np.testing.assert_allclose(smp.twists, tw, atol=1e-13)
    if with_rates:
        np.testing.assert_allclose(traj.twist_rate_at(traj.knot_times), rates, atol=1e-12)


@pytest.mark.parametrize("with_rates", [False, True])
def test_knot_trajectory_derivatives_match_finite_differences(with_rates):
    rng = np.random.default_rng(2)
    t, poses, tw, rates = _random_knots(rng, 5)
    model = ToyLegs()
    traj = Trajectory.from_knots(model, t, poses, tw, rates if with_rates else None)
    _check_derivatives(traj, model)
    # The twist rate is the derivative of the twist.
    tt = np.linspace(0, traj.duration, 23)[1:-1]
    rate_fd = (traj.twist_at(tt + H) - traj.twist_at(tt - H)) / (2 * H)
    np.testing.assert_allclose(traj.twist_rate_at(tt), rate_fd, atol=1e-6)


def test_quintic_knots_are_c2_across_knots():
    rng = np.random.default_rng(3)
    t, poses, tw, rates = _random_knots(rng, 4)
    traj = Trajectory.from_knots(ToyLegs(), t, poses, tw, rates)
    k = traj.knot_times[1:-1]
    e = 1e-9
    np.testing.assert_allclose(traj.twist_rate_at(k - e), traj.twist_rate_at(k + e), atol=1e-6)


def test_knot_trajectory_on_tsai_tahmasebi():
    model = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
    K = 4
    t = np.array([0.0, 0.4, 0.9, 1.2])
    pos = np.array([[0, 0, 0.15], [0.02, 0.01, 0.16], [0.03, -0.01, 0.15], [0.0, 0.02, 0.14]])
    rot = exp_so3(np.array([[0, 0, 0], [0.05, 0, 0.1], [0, 0.08, 0.15], [0.02, 0.02, 0.0]]))
    tw = np.zeros((K, 6))
    tw[1:-1] = [[0.1, 0.0, 0.2, 0.05, 0.0, 0.01], [0.0, -0.1, 0.1, -0.02, 0.05, -0.02]]
    traj = Trajectory.from_knots(model, t, Pose(pos, rot), tw, np.zeros((K, 6)))
    _check_derivatives(traj, model)
    smp = traj.sample([0.0, traj.duration])
    np.testing.assert_allclose(smp.qdot, 0, atol=1e-12)
    assert smp.inverse_margins.shape == (2, 3) and smp.forward_margin.shape == (2,)


def test_knot_trajectory_rejects_bad_input():
    rng = np.random.default_rng(4)
    t, poses, tw, _ = _random_knots(rng, 4)
    model = ToyLegs()
    with pytest.raises(InvalidInputError, match="strictly increasing"):
        Trajectory.from_knots(model, t[::-1], poses, tw)
    with pytest.raises(InvalidInputError, match="knot times"):
        Trajectory.from_knots(model, t[:3], poses, tw)
    with pytest.raises(InvalidInputError, match="twists"):
        Trajectory.from_knots(model, t, poses, tw[:, :3])
    with pytest.raises(InvalidInputError, match="twist_rates"):
        Trajectory.from_knots(model, t, poses, tw, np.full((4, 6), np.nan))
    traj = Trajectory.from_knots(model, t, poses, tw)
    with pytest.raises(InvalidInputError, match="duration"):
        traj.sample([traj.duration + 0.1])
    with pytest.raises(InvalidInputError, match="rate"):
        traj.sample_at_rate(0.0)


# --------------------------------------------------------------------------- path trajectories


def _toy_path(N=25):
    s = np.linspace(0, 1, N)
    pos = np.stack([0.05 * np.sin(3 * s), 0.03 * s, 0.35 + 0.02 * s**2], 1)
    rv = np.stack([0.2 * s, 0.1 * np.sin(2 * s), 0.3 * s], 1)
    return Pose(pos, exp_so3(rv))


def test_path_timing_is_consistent():
    g = np.linspace(0, 1, 30)
    b = np.sin(np.pi * g) ** 2 + 0.1 * g
    b[0] = 0.0
    timing = PathTiming.from_sdot_squared(g, b)
    s, sdot, _ = timing.evaluate(timing.times)
    np.testing.assert_allclose(s, g, atol=1e-14)
    np.testing.assert_allclose(sdot, np.sqrt(b), atol=1e-12)
    # sdot is the derivative of s, sddot of sdot.
    t = np.linspace(0, timing.duration, 200)[1:-1]
    h = 1e-7
    sp, vp, _ = timing.evaluate(t + h)
    sm, vm, _ = timing.evaluate(t - h)
    _, v, a = timing.evaluate(t)
    np.testing.assert_allclose((sp - sm) / (2 * h), v, atol=1e-6)
    on_grid = np.isclose(t[:, None], timing.times[None, :], atol=2 * h).any(axis=1)
    np.testing.assert_allclose(((vp - vm) / (2 * h))[~on_grid], a[~on_grid], atol=1e-5)
    with pytest.raises(InvalidInputError, match="never traversed"):
        PathTiming.from_sdot_squared([0, 0.5, 1], [0, 0, 1])


def test_path_trajectory_derivatives_match_finite_differences():
    model = ToyLegs()
    path = SplinePath(model, _toy_path())
    g = np.linspace(0, 1, 40)
    b = 0.5 * np.sin(np.pi * g) ** 2
    traj = Trajectory.from_path(model, path, PathTiming.from_sdot_squared(g, b))
    assert isinstance(traj, PathTrajectory)
    # q comes from the motor spline, the pose from the pose spline: they agree to the
    # interpolation error of 25 path points (the IK check inside uses atol 1e-6).
    _check_derivatives(traj, model, atol_scale=1e-5)


def test_path_trajectory_from_poses_and_list_input():
    model = ToyLegs()
    poses = _toy_path(6)
    timing = PathTiming.from_sdot_squared(np.linspace(0, 1, 5), [0, 1, 1, 1, 0])
    a = Trajectory.from_path(model, poses, timing)
    b = Trajectory.from_path(model, [poses[i] for i in range(6)], timing)
    np.testing.assert_allclose(a.sample([0.3]).q, b.sample([0.3]).q)
    ends = a.sample([0.0, a.duration])
    np.testing.assert_allclose(ends.poses.position, poses.position[[0, -1]], atol=1e-14)
    with pytest.raises(InvalidInputError, match="at least 2"):
        SplinePath(model, poses[:1])


def test_pose_and_twist_at_scalar_and_batch():
    model = ToyLegs()
    timing = PathTiming.from_sdot_squared(np.linspace(0, 1, 5), [0, 1, 1, 1, 0])
    traj = Trajectory.from_path(model, _toy_path(8), timing)
    p = traj.pose_at(0.4)
    assert p.batch_shape == ()
    assert traj.twist_at(0.4).shape == (6,)
    assert traj.twist_at([0.1, 0.4]).shape == (2, 6)
    np.testing.assert_allclose(traj.sample([0.4]).poses.position[0], p.position)


# --------------------------------------------------------------------------- export


def test_csv_and_npz_export(tmp_path):
    model = ToyLegs()
    timing = PathTiming.from_sdot_squared(np.linspace(0, 1, 9), [0, 1, 2, 2, 2, 2, 2, 1, 0])
    traj = Trajectory.from_path(model, _toy_path(8), timing)
    rate = 250.0
    traj.to_csv(tmp_path / "t.csv", rate)
    traj.to_npz(tmp_path / "t.npz", rate)
    with open(tmp_path / "t.csv") as f:
        header = next(csv.reader(f))
    assert header[:2] == ["t_s", "motor1_m"] and "motor6_velocity_m_per_s" in header
    assert "motor1_acceleration_m_per_s2" in header and header[-1] == "forward_margin"
    assert header[header.index("pz_m") + 1 : header.index("pz_m") + 5] == [
        "quat_x",
        "quat_y",
        "quat_z",
        "quat_w",
    ]
    data = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    npz = np.load(tmp_path / "t.npz")
    n = int(np.floor(traj.duration * rate)) + 1
    assert data.shape == (n + (traj.duration * rate % 1 > 1e-6), len(header))
    np.testing.assert_allclose(data[:, 0], npz["times"], rtol=1e-11)
    assert npz["times"][-1] == pytest.approx(traj.duration)
    np.testing.assert_allclose(np.diff(npz["times"])[:-1], 1 / rate)
    smp = traj.sample(npz["times"])
    assert isinstance(smp, TrajectorySample)
    np.testing.assert_allclose(npz["q"], smp.q)
    np.testing.assert_allclose(data[:, 1:7], smp.q, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(npz["qddot"], smp.qddot)
    assert float(npz["rate"]) == rate


def test_exports_of_a_ready_sample_are_the_same_files(tmp_path):
    """``to_csv`` / ``to_npz`` with ``sample=sample_at_rate(rate)`` write what they write when
    they sample themselves; anything but a TrajectorySample is refused."""
    model = ToyLegs()
    timing = PathTiming.from_sdot_squared(np.linspace(0, 1, 9), [0, 1, 2, 2, 2, 2, 2, 1, 0])
    traj = Trajectory.from_path(model, _toy_path(8), timing)
    rate = 250.0
    smp = traj.sample_at_rate(rate)
    traj.to_csv(tmp_path / "a.csv", rate)
    traj.to_csv(tmp_path / "b.csv", rate, sample=smp)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    traj.to_npz(tmp_path / "a.npz", rate)
    traj.to_npz(tmp_path / "b.npz", rate, sample=smp)
    a, b = np.load(tmp_path / "a.npz"), np.load(tmp_path / "b.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k])
    with pytest.raises(InvalidInputError, match="sample"):
        traj.to_csv(tmp_path / "c.csv", rate, sample=smp.q)
    with pytest.raises(InvalidInputError, match="sample"):
        traj.to_npz(tmp_path / "c.npz", rate, sample={"times": smp.times})


def _same_check(a, b):
    np.testing.assert_array_equal(a.times, b.times)
    np.testing.assert_array_equal(a.worst, b.worst)
    assert a.families == b.families and a.excess.keys() == b.excess.keys()
    for k in a.excess:
        np.testing.assert_array_equal(a.excess[k], b.excess[k])


def test_check_trajectory_reuses_a_sample_and_the_planner_check():
    """``sample=`` gives the check of the trajectory's own resampling; a planner's stored check
    (``stats.check``) is returned only for the same rate, tolerance and limit objects."""
    from types import SimpleNamespace

    from planner import MotorLimits, SingularityMargin
    from planner.trajectory.verification import check_trajectory

    model = ToyLegs()
    timing = PathTiming.from_sdot_squared(np.linspace(0, 1, 9), [0, 1, 2, 2, 2, 2, 2, 1, 0])
    traj = Trajectory.from_path(model, _toy_path(8), timing)
    lim = MotorLimits(velocity=0.05, acceleration=0.2)
    mar = SingularityMargin(inverse=0.1, forward=0.05)
    fresh = check_trajectory(traj, lim, mar, None, 250.0, 1e-3)
    assert fresh.rate == 250.0 and not fresh.ok  # a check with something to find
    given_sample = check_trajectory(
        traj, lim, mar, None, 250.0, 1e-3, sample=traj.sample_at_rate(250.0)
    )
    _same_check(given_sample, fresh)
    assert given_sample.rate is None  # not offered for reuse: its rate is the caller's word

    traj.stats = SimpleNamespace(check=fresh)
    traj.problem = SimpleNamespace(limits=lim, margin=mar, bounds=None)
    assert check_trajectory(traj, lim, mar, None, 250.0, 1e-3) is fresh
    for args in (
        (lim, mar, None, 250.0, 2e-3),  # another tolerance
        (lim, mar, None, 500.0, 1e-3),  # another rate
        (MotorLimits(velocity=0.05, acceleration=0.2), mar, None, 250.0, 1e-3),  # equal copy
        (lim, None, None, 250.0, 1e-3),  # no margin
    ):
        other = check_trajectory(traj, *args)
        assert other is not fresh
        del traj.stats, traj.problem
        _same_check(other, check_trajectory(traj, *args))
        traj.stats = SimpleNamespace(check=fresh)
        traj.problem = SimpleNamespace(limits=lim, margin=mar, bounds=None)
