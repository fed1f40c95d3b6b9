"""The local certificate of a fixed-path timing (planner.topp.local_bound) and the stretch that
makes a timing hold its limits where the chord certificate cannot reach the tolerance.

Every claim is checked against an independent dense evaluation in ``s`` (100 001 points) of the
timing's own ``sdot^2`` (linear on each knot interval) and the splines' exact derivatives.
"""

from __future__ import annotations

import numpy as np
import pytest

from planner import MotorLimits, PlatformBounds, time_optimal_along_path
from planner.topp.local_bound import local_bound, stretch_factor, stretched
from planner.topp.rows import stage_constraints, topp_limits
from planner.topp.toppath import MAX_GRIDPOINTS, discretisation_bound
from planner.trajectory.path import PosePath, _unwrap_rotvecs
from screwkin.manipulators import TsaiTahmasebi
from screwkin.pose import Pose, exp_so3

TT = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)


def tt_path(n=30):
    s = np.linspace(0, 1, n)
    pos = np.stack(
        [0.05 * np.sin(2 * np.pi * s), 0.04 * (1 - np.cos(2 * np.pi * s)), 0.15 + 0.02 * s], 1
    )
    rv = np.stack([0.1 * np.sin(np.pi * s), 0.1 * s, 0.2 * s], 1)
    return Pose(pos, exp_so3(rv))


def polyline_path(samples=60):
    """A closed tour through five tilted poses, sampled along straight segments: the spline
    bends sharply at the corners (the sweep's waypoint tour)."""
    corners = np.array(
        [[0, 0, 0.16], [0.06, 0, 0.15], [0.03, 0.06, 0.18], [-0.05, 0.04, 0.16], [0, 0, 0.16]]
    )
    tilts = np.radians([[0, 0, 0], [0, 10, 0], [-10, 0, 20], [0, -10, -20], [0, 0, 0]])
    t = np.linspace(0, len(corners) - 1, samples)
    k = np.minimum(t.astype(int), len(corners) - 2)
    w = (t - k)[:, None]
    pos = (1 - w) * corners[k] + w * corners[k + 1]
    rv = (1 - w) * tilts[k] + w * tilts[k + 1]
    return Pose(pos, exp_so3(rv))


def dense_rates(traj, n=100001):
    """Motor rates and platform speed at ``n`` uniform ``s`` from the timing and the splines."""
    tm, path = traj.timing, traj.path
    s = np.linspace(0, 1, n)
    i = np.clip(np.searchsorted(tm.s, s, side="right") - 1, 0, len(tm.sddot) - 1)
    u = tm.sddot[i]
    x = np.maximum(tm.sdot[i] ** 2 + 2 * u * (s - tm.s[i]), 0.0)
    _, d1, d2 = path.motor_derivatives(s)
    speed = np.linalg.norm(path.position_spline(s, 1), axis=1) * np.sqrt(x)
    return d1 * np.sqrt(x)[:, None], d1 * u[:, None] + d2 * x[:, None], speed


def ratios(traj, limits, speed_max=None):
    """Dense ``max |rate| / limit`` per family and component (the disks by their true norm)."""
    qdot, qddot, speed = dense_rates(traj)
    out = {
        "velocity": np.abs(qdot).max(0) / limits.velocity,
        "acceleration": np.abs(qddot).max(0) / limits.acceleration,
    }
    if limits.foot_speed is not None:
        out["foot_speed"] = np.linalg.norm(qdot.reshape(-1, 3, 2), axis=-1).max(0) / 0.3
        out["foot_acceleration"] = np.linalg.norm(qddot.reshape(-1, 3, 2), axis=-1).max(0) / 2.5
    if speed_max is not None:
        out["platform_speed"] = np.array([speed.max() / speed_max])
    return out


@pytest.mark.parametrize(("gridpoints", "feet", "speed_max"), [(8, False, None), (12, True, 0.05)])
def test_local_bound_dominates_the_dense_excess_and_stays_close_to_it(gridpoints, feet, speed_max):
    """On coarse grids (no refinement) the local factors cover the dense maxima of every family
    and component, exceed them by little, and are far tighter than the chord bound."""
    foot = {"foot_speed": 0.3, "foot_acceleration": 2.5} if feet else {}
    limits = MotorLimits(velocity=[0.3, 0.2, 0.3, 0.25, 0.3, 0.3], acceleration=2.0, **foot)
    bounds = None if speed_max is None else PlatformBounds(speed_max=speed_max)
    traj = time_optimal_along_path(
        TT, tt_path(), limits, gridpoints=gridpoints, tolerance=None, bounds=bounds
    )
    limit_set = topp_limits(TT, limits, None, bounds)
    terms = stage_constraints(traj.path, limit_set, traj.timing.s[[0, -1]], 0).terms
    local = local_bound(traj.path, traj.timing, terms)
    dense = ratios(traj, limits, speed_max)
    assert set(local.factors) == set(dense)
    for name, r in dense.items():
        f = local.factors[name]
        # the polygon of a foot-acceleration disk: a face exceeded by e lets the disk be by e
        assert np.all(r <= f + 1e-12), name
        assert np.all(f - r <= 2e-3 + 0.05 * np.maximum(f - 1, 0)), name
    assert max(r.max() for r in dense.values()) > 1.002  # the coarse grid does exceed a limit
    chord = discretisation_bound(traj.path, limit_set, traj.timing)
    assert local.excess < chord.excess


def test_a_stretch_divides_speeds_by_k_and_accelerations_by_k_squared():
    limits = MotorLimits(velocity=0.3, acceleration=2.0)
    traj = time_optimal_along_path(TT, tt_path(), limits, gridpoints=8, tolerance=None)
    terms = stage_constraints(traj.path, limits, traj.timing.s[[0, -1]], 0).terms
    local = local_bound(traj.path, traj.timing, terms)
    k = stretch_factor(local, terms, 0.01)
    assert k > 1
    slow = stretched(traj.timing, k)
    assert slow.duration == pytest.approx(k * traj.duration, rel=1e-12)
    again = local_bound(traj.path, slow, terms)
    np.testing.assert_allclose(again.factors["velocity"], local.factors["velocity"] / k)
    np.testing.assert_allclose(again.factors["acceleration"], local.factors["acceleration"] / k**2)
    assert again.excess <= 0.01


def test_a_sharply_bending_path_is_certified_locally_and_holds_its_limits_densely():
    """The regression (the sweep's waypoint tour): the chord bound on a splined polyline stays
    above 100 % at any grid it can afford, and the timing came back exceeding the acceleration
    limit by ~10 % between check points (here 4 %). Now it is certified by the local bound to
    1 % and a dense evaluation holds every limit to 1 %."""
    limits = MotorLimits(velocity=0.6, acceleration=6.0)
    poses = polyline_path()
    coarse = time_optimal_along_path(TT, poses, limits, tolerance=None)
    chord = discretisation_bound(coarse.path, limits, coarse.timing)
    assert chord.excess > 1.0  # the chord certificate cannot be reached within MAX_GRIDPOINTS
    assert ratios(coarse, limits)["acceleration"].max() > 1.03  # the excess being fixed
    traj = time_optimal_along_path(TT, poses, limits)
    cert = traj.certificate
    assert cert.met and traj.warning == "" and cert.bound.method == "local"
    assert cert.excess <= 0.01 and cert.check_intervals <= MAX_GRIDPOINTS
    assert "local bound" in cert.note
    for name, r in ratios(traj, limits).items():
        assert r.max() <= 1.01, name
        assert r.max() <= 1 + cert.excess + 1e-12, name
    smp = traj.sample_at_rate(4000.0)
    assert np.abs(smp.qddot / limits.acceleration).max() <= 1.01
    assert np.abs(smp.qdot / limits.velocity).max() <= 1.01
    # Certified, not slowed down for nothing: within a few percent of the unchecked timing.
    assert coarse.duration < traj.duration < 1.05 * coarse.duration


def _unwrap_by_search(w):
    """The definition: each rotation vector moved by 2 pi n along its axis, n in -2..2, to the
    candidate nearest the previous unwrapped one."""
    out = w.copy()
    for k in range(1, len(w)):
        t = np.linalg.norm(w[k])
        if t < 1e-12:
            continue
        cands = [w[k] + 2 * np.pi * n * w[k] / t for n in range(-2, 3)]
        out[k] = min(cands, key=lambda c: float(np.linalg.norm(c - out[k - 1])))
    return out


def test_rotation_vectors_unwrap_as_the_nearest_candidate():
    rng = np.random.default_rng(3)
    for _ in range(50):
        w = rng.normal(size=(40, 3)) * rng.uniform(0.1, 3.0)
        w[rng.random(40) < 0.1] = 0.0
        np.testing.assert_allclose(_unwrap_rotvecs(w), _unwrap_by_search(w), rtol=0, atol=1e-12)


def test_a_shared_pose_curve_gives_the_same_path_and_timing():
    """A PosePath built once (a sweep's task) times like the poses themselves."""
    poses, limits = polyline_path(), MotorLimits(velocity=0.6, acceleration=6.0)
    curve = PosePath(poses)
    for model in (TT, TsaiTahmasebi.symmetric(platform_radius=0.12, limb_length=0.26)):
        a = time_optimal_along_path(model, poses, limits)
        b = time_optimal_along_path(model, curve, limits)
        assert b.path.curve is curve
        assert a.duration == b.duration
        np.testing.assert_array_equal(a.timing.s, b.timing.s)
        s = np.linspace(0, 1, 333)
        np.testing.assert_array_equal(a.path.pose(s).rotation, b.path.pose(s).rotation)
        np.testing.assert_array_equal(a.path.q(s), b.path.q(s))
