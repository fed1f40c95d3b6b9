"""Tests of planner.topp.toppath: time-optimal timing of a fixed path, against toppra and closed
form.

The reference is the ``toppra`` package (TOPP-RA, seidel solver) on the same motor spline
(``toppra.SplineInterpolator`` through the same IK knots), with the same gridpoints and limits.
"""

from __future__ import annotations

import numpy as np
import pytest
import toppra
import toppra.algorithm
import toppra.constraint
from _toy_model import LinearToy, ToyLegs
from hypothesis import example, given
from hypothesis import strategies as st

from planner import (
    InfeasibleProblemError,
    InvalidLimitsError,
    LimitViolationError,
    MotorLimits,
    SingularityMargin,
    time_optimal_along_path,
)
from planner.errors import InvalidArgumentError, UnsupportedLimitError
from planner.topp import solve
from planner.topp._core import backward_pass
from planner.topp.toppath import MAX_GRIDPOINTS, discretisation_bound, stage_constraints
from planner.trajectory.path import SplinePath
from screwkin.manipulators import TsaiTahmasebi
from screwkin.pose import Pose, exp_so3

toppra.setup_logging("WARNING")


def toppra_duration(path: SplinePath, limits: MotorLimits, grid: np.ndarray) -> float:
    """Duration of toppra's rest-to-rest TOPP-RA solution on the same motor spline."""
    limits = limits.bind(path.n_motors)
    spline = toppra.SplineInterpolator(path.s, path.q_knots)
    vel = toppra.constraint.JointVelocityConstraint(
        np.stack([-limits.velocity, limits.velocity], 1)
    )
    acc = toppra.constraint.JointAccelerationConstraint(
        np.stack([-limits.acceleration, limits.acceleration], 1)
    )
    algo = toppra.algorithm.TOPPRA([vel, acc], spline, gridpoints=grid, solver_wrapper="seidel")
    _, sd, _ = algo.compute_parameterization(0, 0)
    return float(np.sum(2 * np.diff(grid) / (sd[1:] + sd[:-1])))


def toy_path(n=20, amp=1.0, phase=0.0):
    s = np.linspace(0, 1, n)
    pos = np.stack(
        [
            amp * 0.08 * np.sin(3 * s + phase),
            amp * 0.05 * np.sin(5 * s),
            0.35 + 0.03 * s**2,
        ],
        1,
    )
    rv = np.stack([0.2 * s, amp * 0.15 * np.sin(4 * s + phase), 0.3 * s], 1)
    return Pose(pos, exp_so3(rv))


def tt_path(n=30):
    s = np.linspace(0, 1, n)
    pos = np.stack(
        [0.05 * np.sin(2 * np.pi * s), 0.04 * (1 - np.cos(2 * np.pi * s)), 0.15 + 0.02 * s], 1
    )
    rv = np.stack([0.1 * np.sin(np.pi * s), 0.1 * s, 0.2 * s], 1)
    return Pose(pos, exp_so3(rv))


TT = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
GRID = np.linspace(0, 1, 100)


def discretisation_tolerances(traj, limits, interior_checks=1):
    """Bounds on how far a limit can be exceeded between the points where it is enforced.

    On interval ``i`` each limit ``g(s) <= 1`` holds at check points ``h`` apart (both ends and
    the interior checks). Between them ``g`` deviates from its chord by at most
    ``h^2/8 max|g''|`` plus ``h/4`` times any jump of ``g'``. With ``x`` linear in ``s``
    (slope ``2u``) and ``q`` a cubic spline (``q'''`` piecewise constant, ``q'''' = 0``):

    * acceleration ``g = (q' u + q'' x)/a``: ``g'' = 5 u q'''/a``, ``g'`` jumps by
      ``x [q''']/a`` at spline knots;
    * velocity ``g = q'^2 x / v^2``: ``g'' = (2 (q''^2 + q' q''') x + 8 u q' q'')/v^2``.
    """
    path, timing = traj.path, traj.timing
    h = np.diff(timing.s).max() / (interior_checks + 1)
    u = np.abs(timing.sddot).max()
    x = (timing.sdot**2).max()
    s = np.linspace(0, 1, 2001)
    _, d1, d2 = path.motor_derivatives(s)
    d3 = np.abs(path.q.c[0] * 6)  # q''' on each spline piece
    jump = np.abs(np.diff(path.q.c[0] * 6, axis=0)).max(axis=0)
    acc = (h**2 / 8 * 5 * u * d3.max(axis=0) + h / 4 * x * jump) / limits.acceleration
    gpp = (2 * (d2**2).max(0) + 2 * np.abs(d1).max(0) * d3.max(0)) * x + 8 * u * np.abs(
        d1 * d2
    ).max(0)
    vel = h**2 / 8 * gpp / limits.velocity**2
    return np.sqrt(1 + vel), 1 + acc


def assert_holds_limits(traj, limits, interior_checks=1, rate=1000.0, loosest=1.01):
    smp = traj.sample_at_rate(rate)
    v_tol, a_tol = discretisation_tolerances(traj, limits, interior_checks)
    assert np.all(np.abs(smp.qdot) <= limits.velocity * v_tol + 1e-12)
    assert np.all(np.abs(smp.qddot) <= limits.acceleration * a_tol + 1e-12)
    # A bound that allows the observed violations is useful only if it is tight.
    assert np.all(v_tol < loosest) and np.all(a_tol < loosest)
    return smp


# --------------------------------------------------------------------------- against toppra


@pytest.mark.parametrize(
    ("model", "poses", "limits"),
    [
        (ToyLegs(), toy_path(), MotorLimits(velocity=0.2, acceleration=1.5)),
        (ToyLegs(), toy_path(12, 0.5, 1.0), MotorLimits(velocity=0.05, acceleration=3.0)),
        (TT, tt_path(), MotorLimits(velocity=[0.3, 0.2, 0.3, 0.25, 0.3, 0.3], acceleration=2.0)),
        (TT, tt_path(40), MotorLimits(velocity=1.0, acceleration=0.5)),
    ],
)
def test_duration_matches_toppra(model, poses, limits):
    ref = toppra_duration(SplinePath(model, poses), limits, GRID)
    plain = time_optimal_along_path(
        model, poses, limits, gridpoints=GRID, interior_checks=0, tolerance=None
    )
    # Same discretisation as toppra: the same optimum up to toppra's 1e-4 safety shave.
    assert plain.duration == pytest.approx(ref, rel=2e-4)
    traj = time_optimal_along_path(model, poses, limits, gridpoints=GRID)
    assert ref * (1 - 2e-4) <= traj.duration <= 1.01 * ref
    assert_holds_limits(traj, limits)


@given(
    amp=st.floats(0.2, 1.0),
    phase=st.floats(0.0, 3.0),
    v=st.floats(0.02, 0.5),
    a=st.floats(0.2, 5.0),
)
@example(amp=1.0, phase=0.0, v=0.5, a=1.0)  # 60 fixed gridpoints certified only 1.07 %
def test_random_paths_match_toppra_and_hold_limits(amp, phase, v, a):
    model = ToyLegs()
    poses = toy_path(15, amp, phase)
    limits = MotorLimits(velocity=v, acceleration=a)
    traj = time_optimal_along_path(model, poses, limits, gridpoints=60)
    grid = np.linspace(0, 1, 60)
    ref = toppra_duration(traj.path, limits, grid)
    assert traj.duration <= 1.01 * ref
    # Faster than toppra is allowed only as a feasible point of toppra's own problem: its greedy
    # forward pass is not optimal for this discretisation (a constraint at s_{i+1} depends on
    # u_i), and on some paths the interior checks find a timing up to ~3e-4 shorter.
    assert_feasible_on_toppra_grid(traj, limits, grid)
    assert_holds_limits(traj, limits, rate=400.0)


def test_start_and_end_at_rest_on_the_path():
    poses = tt_path()
    traj = time_optimal_along_path(TT, poses, MotorLimits(velocity=0.3, acceleration=2.0))
    ends = traj.sample([0.0, traj.duration])
    np.testing.assert_allclose(ends.qdot, 0.0, atol=1e-14)
    np.testing.assert_allclose(ends.twists, 0.0, atol=1e-14)
    np.testing.assert_allclose(ends.poses.position, poses.position[[0, -1]], atol=1e-14)
    np.testing.assert_allclose(ends.q, TT.inverse_kinematics(poses[[0, -1]]), atol=1e-14)
    s, sdot, _ = traj.path_parameter(np.linspace(0, traj.duration, 500))
    assert np.all(np.diff(s) > 0) and np.all(sdot >= 0)


def test_finer_checks_reduce_violations_between_gridpoints():
    limits = MotorLimits(velocity=0.2, acceleration=1.5)
    worst_v, worst_a = [], []
    for checks in (0, 1, 3):
        # The grid fixed (no adaptive checks), to see what the checks alone do.
        traj = time_optimal_along_path(
            ToyLegs(), toy_path(), limits, gridpoints=40, interior_checks=checks, tolerance=None
        )
        smp = assert_holds_limits(traj, limits, checks, loosest=1.05)
        worst_v.append(np.abs(smp.qdot / limits.velocity).max())
        worst_a.append(np.abs(smp.qddot / limits.acceleration).max())
    assert worst_v[0] > worst_v[1] > worst_v[2] >= 1 - 1e-9
    # The worst acceleration may sit where the interval's end check binds and its midpoint
    # does not, so one midpoint need not change it; more checks do.
    assert worst_a[0] >= worst_a[1] > worst_a[2] >= 1 - 1e-9


def dense_motor_rates(traj, n=100001):
    """``qdot``, ``qddot`` at ``n`` uniform ``s``, from the timing's own ``sdot^2`` (linear on
    each knot interval) and the spline: an evaluation in ``s``, independent of time samples."""
    tm = traj.timing
    s = np.linspace(0, 1, n)
    i = np.clip(np.searchsorted(tm.s, s, side="right") - 1, 0, len(tm.sddot) - 1)
    u = tm.sddot[i]
    x = np.maximum(tm.sdot[i] ** 2 + 2 * u * (s - tm.s[i]), 0.0)
    _, d1, d2 = traj.path.motor_derivatives(s)
    return d1 * np.sqrt(x)[:, None], d1 * u[:, None] + d2 * x[:, None]


def assert_feasible_on_toppra_grid(traj, limits, grid):
    """The timing has ``sdot^2`` linear on every interval of ``grid`` (so it is a point of
    TOPP-RA's problem there) and meets every constraint of that problem (no interior checks)."""
    x = traj.timing.sdot**2
    on_grid = np.isin(traj.timing.s, grid)
    assert on_grid.sum() == len(grid)
    np.testing.assert_allclose(x, np.interp(traj.timing.s, grid, x[on_grid]), atol=1e-12)
    rows = stage_constraints(traj.path, limits, grid, interior_checks=0)
    xg = x[on_grid]
    u = np.diff(xg) / (2 * np.diff(grid))
    assert np.all(rows.A * u[:, None] + rows.B * xg[:-1, None] <= 1 + 1e-9)


def test_adaptive_checks_certify_the_limits_between_gridpoints():
    """The regression: 60 fixed gridpoints with one interior check left the acceleration limit
    certified only to 1.07 %; by default checks are added until the bound is within 1 %."""
    model, poses = ToyLegs(), toy_path(15, 1.0, 0.0)
    limits = MotorLimits(velocity=0.5, acceleration=1.0)
    grid = np.linspace(0, 1, 60)
    fixed = time_optimal_along_path(model, poses, limits, gridpoints=60, tolerance=None)
    assert discretisation_bound(fixed.path, limits, fixed.timing).excess > 0.01
    traj = time_optimal_along_path(model, poses, limits, gridpoints=60)
    bound = discretisation_bound(traj.path, limits, traj.timing)
    assert bound.excess <= 0.01
    assert len(traj.timing.s) > 60 and np.all(np.isin(grid, traj.timing.s))
    # The exact maxima of the spline derivatives give at least the sampled formula's bound.
    v_tol, a_tol = discretisation_tolerances(traj, limits)
    v_bound, a_bound = bound.factor("velocity"), bound.factor("acceleration")
    assert np.all(v_tol <= v_bound + 1e-12) and np.all(a_tol <= a_bound + 1e-12)
    qdot, qddot = dense_motor_rates(traj)
    assert np.all(np.abs(qdot).max(0) <= limits.velocity * v_bound)
    assert np.all(np.abs(qddot).max(0) <= limits.acceleration * a_bound)
    # The added checks add no freedom: sdot^2 stays linear on every given interval, so the
    # timing is a feasible point of TOPP-RA's problem on the given grid ...
    assert_feasible_on_toppra_grid(traj, limits, grid)
    # ... and within 1 % of toppra's duration there.
    ref = toppra_duration(traj.path, limits, grid)
    assert ref * (1 - 2e-4) <= traj.duration <= 1.01 * ref


@pytest.mark.parametrize(("gridpoints", "feet"), [(8, False), (12, True), (25, True)])
def test_bound_dominates_the_excess_on_coarse_grids(gridpoints, feet):
    """Where the excess is large the bound must still cover it, per axis and per foot."""
    foot = {"foot_speed": 0.3, "foot_acceleration": 2.5} if feet else {}
    limits = MotorLimits(velocity=[0.3, 0.2, 0.3, 0.25, 0.3, 0.3], acceleration=2.0, **foot)
    traj = time_optimal_along_path(TT, tt_path(), limits, gridpoints=gridpoints, tolerance=None)
    bound = discretisation_bound(traj.path, limits, traj.timing)
    qdot, qddot = dense_motor_rates(traj)
    ratios = [np.abs(qdot).max(0) / limits.velocity, np.abs(qddot).max(0) / limits.acceleration]
    factors = [bound.factor("velocity"), bound.factor("acceleration")]
    if feet:
        ratios.append(np.linalg.norm(qdot.reshape(-1, 3, 2), axis=-1).max(0) / 0.3)
        ratios.append(np.linalg.norm(qddot.reshape(-1, 3, 2), axis=-1).max(0) / 2.5)
        factors += [bound.factor("foot_speed"), bound.factor("foot_acceleration")]
    else:
        assert bound.factor("foot_speed") is None and bound.factor("foot_acceleration") is None
    for r, f in zip(ratios, factors, strict=True):
        assert np.all(r <= f)
    # The coarse grid does exceed a limit between check points, so the check can fail.
    assert max(r.max() for r in ratios) > 1.002
    assert bound.excess == pytest.approx(max(f.max() for f in factors) - 1)


@pytest.mark.parametrize("tolerance", [1e-2, 1e-3])
def test_tolerance_holds_every_limit_everywhere(tolerance):
    limits = MotorLimits(velocity=0.6, acceleration=1.0, foot_speed=0.5, foot_acceleration=1.2)
    traj = time_optimal_along_path(TT, tt_path(), limits, gridpoints=30, tolerance=tolerance)
    bound = discretisation_bound(traj.path, limits, traj.timing)
    assert bound.excess <= tolerance
    qdot, qddot = dense_motor_rates(traj)
    assert np.abs(qdot / limits.velocity).max() <= 1 + tolerance
    assert np.abs(qddot / limits.acceleration).max() <= 1 + tolerance
    assert np.linalg.norm(qdot.reshape(-1, 3, 2), axis=-1).max() <= 0.5 * (1 + tolerance)
    assert np.linalg.norm(qddot.reshape(-1, 3, 2), axis=-1).max() <= 1.2 * (1 + tolerance)
    smp = traj.sample_at_rate(1000.0)
    assert np.abs(smp.qddot / limits.acceleration).max() <= 1 + tolerance


def test_bad_tolerance():
    poses, limits = toy_path(), MotorLimits(0.2, 1.5)
    for bad in (0.0, -0.01, float("nan"), float("inf"), "1%", True):
        with pytest.raises(InvalidArgumentError, match="tolerance"):
            time_optimal_along_path(ToyLegs(), poses, limits, tolerance=bad)


def test_a_tolerance_the_chord_bound_cannot_reach_is_certified_locally():
    """A tolerance beyond MAX_GRIDPOINTS for the chord bound: the timing comes back certified
    by the local bound (planner.topp.local_bound), stretched to reach it, and says so."""
    poses, limits = toy_path(), MotorLimits(0.2, 1.5)
    traj = time_optimal_along_path(ToyLegs(), poses, limits, tolerance=1e-12)
    cert = traj.certificate
    assert cert.met and cert.tolerance == 1e-12 and traj.warning == ""
    assert cert.excess <= 1e-12 and cert.bound.method == "local" and cert.stretch > 1
    assert "stretched by" in cert.note
    assert cert.check_intervals == len(traj.timing.s) - 1 <= MAX_GRIDPOINTS
    qdot, qddot = dense_motor_rates(traj)
    assert np.abs(qdot / limits.velocity).max() <= 1 + 1e-12
    assert np.abs(qddot / limits.acceleration).max() <= 1 + 1e-12
    reached = time_optimal_along_path(ToyLegs(), poses, limits, tolerance=0.01)
    assert reached.certificate.met and reached.warning == "" and reached.certificate.note == ""
    assert reached.certificate.excess <= 0.01
    assert traj.duration == pytest.approx(reached.duration, rel=1e-2)


# --------------------------------------------------------------------------- closed form


@pytest.mark.parametrize(("length", "v", "a"), [(0.3, 0.2, 1.0), (0.05, 0.5, 1.0)])
def test_straight_line_is_bang_coast_bang(length, v, a):
    """``q(s) = q0 + s dq``: ``sdot <= v/max|dq|``, ``|sddot| <= a/max|dq|``, closed form."""
    model = LinearToy()
    direction = np.array([0.6, -0.48, 0.64])
    s = np.linspace(0, 1, 11)
    poses = Pose(
        np.array([0.1, 0.0, 0.3]) + length * s[:, None] * direction,
        np.eye(3)[None] + 0 * s[:, None, None],
    )
    dq = model.W @ (length * direction)
    limits = MotorLimits(velocity=v, acceleration=a)
    sd_max = v / np.abs(dq).max()
    sdd_max = a / np.abs(dq).max()
    trapezoid = sd_max**2 / sdd_max < 1  # ramps of sd_max/sdd_max and a coast, or a triangle
    expected = 1 / sd_max + sd_max / sdd_max if trapezoid else 2 / np.sqrt(sdd_max)
    traj = time_optimal_along_path(model, poses, limits, gridpoints=401)
    # Only the interval where the ramp meets the cap (or the two ramps meet) is cut: O(ds).
    assert traj.duration == pytest.approx(expected, rel=2e-3)
    assert traj.duration >= expected * (1 - 1e-12)
    smp = traj.sample(np.linspace(0, traj.duration, 1001))
    j = np.argmax(np.abs(dq))
    assert np.abs(smp.qdot).max() <= v * (1 + 1e-12)
    assert np.abs(smp.qddot).max() <= a * (1 + 1e-12)
    peak = np.abs(smp.qdot[:, j]).max()
    if trapezoid:
        assert peak == pytest.approx(v, rel=1e-9)
        ramp = smp.times < 0.9 * sd_max / sdd_max
        np.testing.assert_allclose(np.abs(smp.qddot[ramp, j]), a, rtol=1e-9)
    else:
        assert peak == pytest.approx(np.sqrt(sdd_max) * abs(dq[j]), rel=2e-3)


# --------------------------------------------------------------------------- coupled foot limits


def test_foot_speed_and_acceleration_limits():
    poses = tt_path()
    loose = MotorLimits(velocity=10.0, acceleration=100.0)
    feet = MotorLimits(velocity=10.0, acceleration=100.0, foot_speed=0.2, foot_acceleration=1.0)
    fast = time_optimal_along_path(TT, poses, loose)
    traj = time_optimal_along_path(TT, poses, feet)
    assert traj.duration > fast.duration
    smp = traj.sample_at_rate(1000.0)
    speed = np.linalg.norm(smp.qdot.reshape(-1, 3, 2), axis=-1)
    accel = np.linalg.norm(smp.qddot.reshape(-1, 3, 2), axis=-1)
    assert speed.max() <= 0.2 * 1.005
    assert accel.max() <= 1.0 * 1.005
    # The polygon gives away at most 1 - cos(pi/16) of the acceleration: the speed limit or
    # the acceleration limit binds somewhere.
    assert speed.max() > 0.2 * 0.99 or accel.max() > np.cos(np.pi / 16) * 0.99


# --------------------------------------------------------------------------- bad input


def test_too_few_poses():
    with pytest.raises(InvalidArgumentError, match="at least 2 poses"):
        time_optimal_along_path(ToyLegs(), toy_path()[:1], MotorLimits(0.1, 1.0))


def test_unreachable_pose_is_named():
    poses = toy_path(10)
    pos = poses.position.copy()
    pos[6, 2] = 0.9
    bad = Pose(pos, poses.rotation)
    with pytest.raises(LimitViolationError, match=r"pose 6 of 10 \(s = 0\.6667\).*unreachable"):
        time_optimal_along_path(ToyLegs(), bad, MotorLimits(0.1, 1.0))


def test_path_crossing_the_margin_is_named():
    # Rise and fall: the Tsai-Tahmasebi inverse margin |n_z| drops as the platform rises.
    s = np.linspace(0, 1, 21)
    pos = np.stack([0.02 * s, 0 * s, 0.12 + 0.1 * np.sin(np.pi * s)], 1)
    poses = Pose(pos, np.broadcast_to(np.eye(3), (21, 3, 3)))
    inv = TT.inverse_margins(poses).min(axis=1)
    bound = 0.5 * (inv.min() + inv.max())
    first = int(np.flatnonzero(inv < bound)[0])
    limits = MotorLimits(0.5, 2.0)
    with pytest.raises(LimitViolationError, match=r"inverse margin .* below") as info:
        time_optimal_along_path(TT, poses, limits, margin=SingularityMargin(bound, 0.0))
    msg = str(info.value)
    assert f"pose {first} of 21" in msg or f"between poses {first - 1} and {first}" in msg
    # With a margin it keeps, the same path is timed.
    ok = SingularityMargin(inverse=0.9 * inv.min(), forward=0.0)
    assert time_optimal_along_path(TT, poses, limits, margin=ok).duration > 0


def test_travel_limits_are_checked_on_the_path():
    poses = toy_path()
    q = ToyLegs().inverse_kinematics(poses)
    upper = q.max(axis=0) + 1.0
    upper[3] = q[:, 3].max() - 1e-3
    with pytest.raises(LimitViolationError, match=r"travel\[3\]: q = .* outside") as info:
        time_optimal_along_path(ToyLegs(), poses, MotorLimits(0.1, 1.0, upper=upper))
    assert [v.label for v in info.value.records] == ["travel[3]"]
    assert "s = " in str(info.value)


def test_other_bad_inputs():
    poses = toy_path()
    with pytest.raises(InvalidLimitsError, match="2 motor axes"):
        time_optimal_along_path(ToyLegs(), poses, MotorLimits(0.1, 1.0, n_axes=2))
    with pytest.raises(InvalidLimitsError, match="MotorLimits"):
        time_optimal_along_path(ToyLegs(), poses, {"velocity": 1})
    with pytest.raises(InvalidArgumentError, match="gridpoints"):
        time_optimal_along_path(
            ToyLegs(), poses, MotorLimits(0.1, 1.0), gridpoints=[0, 0.7, 0.5, 1]
        )
    with pytest.raises(InvalidArgumentError, match="does not move"):
        still = Pose(
            np.broadcast_to(poses.position[0], (5, 3)), np.broadcast_to(np.eye(3), (5, 3, 3))
        )
        time_optimal_along_path(ToyLegs(), still, MotorLimits(0.1, 1.0))


def test_an_empty_controllable_set_raises(monkeypatch):
    """Rest-to-rest problems with these limits are always feasible (x = u = 0); corrupt one
    stage to check that the backward pass finds the gap and the error names it."""
    path = SplinePath(ToyLegs(), toy_path())
    grid = np.linspace(0, 1, 20)
    rows = stage_constraints(path, MotorLimits(0.2, 1.5), grid)
    rows.A[7, :2] = 0.0
    rows.B[7, :2] = [1.0, -1.0]
    rows.C[7, :2] = [-1.0, 0.0]  # x <= -1 and x >= 0
    _, bad = backward_pass(rows.A, rows.B, rows.C, np.diff(grid), rows.x_cap, 0.0)
    assert bad == 7
    monkeypatch.setattr(solve, "stage_constraints", lambda *args: rows)
    with pytest.raises(InfeasibleProblemError, match=r"stage 7 \(s = 0\.3684\)"):
        solve.solve_timing(path, MotorLimits(0.2, 1.5), grid)


def test_gough_stewart_default_grid_holds_limits():
    from screwkin.manipulators import GoughStewart

    model = GoughStewart.symmetric()
    s = np.linspace(0, 1, 20)
    pos = np.stack([0.03 * np.sin(2 * np.pi * s), 0.02 * s, 0.3 + 0.02 * s], 1)
    poses = Pose(pos, exp_so3(np.stack([0.05 * s, 0 * s, 0.1 * s], 1)))
    limits = MotorLimits(0.2, 1.0)
    traj = time_optimal_along_path(model, poses, limits, SingularityMargin(0.0, 0.01))
    assert np.all(np.isin(s, traj.timing.s))  # the path knots are gridpoints
    smp = assert_holds_limits(traj, limits)
    # What the default settings give in practice: within 0.1 % of every limit at 1 kHz.
    assert np.abs(smp.qdot).max() <= 0.2 * 1.001
    assert np.abs(smp.qddot).max() <= 1.0 * 1.001


def test_foot_travel_region_is_checked_on_the_path():
    from planner import FootDisk

    poses = tt_path()
    q = TT.inverse_kinematics(poses).reshape(-1, 3, 2)
    centre = q[0, 1]
    reach = np.linalg.norm(q[:, 1] - centre, axis=1)
    regions = (
        FootDisk(tuple(q[0, 0]), 1.0),
        FootDisk(tuple(centre), 0.5 * reach.max()),
        FootDisk(tuple(q[0, 2]), 1.0),
    )
    limits = MotorLimits(0.3, 2.0, foot_regions=regions)
    with pytest.raises(LimitViolationError, match=r"foot_region\[1\]: foot 1 .* leaves its travel"):
        time_optimal_along_path(TT, poses, limits)


def test_a_jerk_limit_is_refused_not_ignored():
    """The timing is second order: a jerk limit cannot be held, so it is an error."""
    poses = toy_path()
    limits = MotorLimits(0.1, 1.0, jerk=10.0)
    with pytest.raises(UnsupportedLimitError, match=r"second order.*plan_trajectory") as info:
        time_optimal_along_path(ToyLegs(), poses, limits)
    assert info.value.limit == "jerk" and info.value.formulation == "topp"
    assert time_optimal_along_path(ToyLegs(), poses, MotorLimits(0.1, 1.0)).duration > 0
