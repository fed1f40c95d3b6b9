"""The free-path planner against every limit and every model (`planner.trajopt`).

* Path limits held between knots: the two regression cases (the bend scenario under
  a height bound, pick-and-place under foot disks 1 mm smaller than its feet need) and binding
  height, tilt, cone and foot regions, each checked by the planner's own 1 kHz check and by an
  independent dense resample (inverse kinematics of the sampled poses, motor rates by finite
  differences, path quantities from their closed forms).
* Lower mobility: a 3-RPS rest-to-rest plan whose sampled poses stay on the motion manifold.
* Every limit on every model either plans and holds, or is refused at construction by name.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from planner import (
    FootDisk,
    FootPolygon,
    LimitViolationError,
    MotorLimits,
    PlanOptions,
    PlatformBounds,
    SingularityMargin,
    plan_trajectory,
)
from planner.app.scenario import load_scenario
from planner.errors import InvalidArgumentError, UnsupportedLimitError
from planner.limits import (
    Acceleration,
    FootAcceleration,
    FootRegions,
    FootSpeed,
    ForwardMargin,
    Height,
    InverseMargin,
    Jerk,
    PlatformSpeed,
    SphericalCone,
    Tilt,
    Travel,
    Velocity,
)
from planner.limits.nlp_rows import KnotRows
from planner.trajectory.verification import check_trajectory
from planner.trajopt.problem import state_problem
from planner.trajopt.transcription import row_specs
from screwkin import Pose
from screwkin.manipulators.gough_stewart.model import GoughStewart
from screwkin.manipulators.three_rps.model import ThreeRPS
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
TOL = PlanOptions().check_tolerance
#: Rate of the independent resample, Hz (finite differences over 1/RATE).
RATE = 4000.0


def _scenario_plan(name: str, **changes):
    """The planner call of planner/app/pipeline.py for a point-to-point scenario."""
    sc = load_scenario(SCENARIOS / name)
    model = sc.build_model()
    task, p = sc.task, sc.planner
    kwargs = {
        "limits": sc.limits,
        "margin": sc.margin,
        "knots": max(p.knots, 3 * (len(task.waypoints) + 1) + 1),
        "waypoints": [w.to_pose() for w in task.waypoints],
        "objective": p.weights(),
        "duration": p.duration,
        "bounds": sc.bounds,
    }
    kwargs.update(changes)
    traj = plan_trajectory(model, task.start.to_pose(), task.goal.to_pose(), **kwargs)
    return sc, model, traj, kwargs


def _dense(model, traj):
    """Independent resample: poses, IK coordinates and their central differences."""
    n = int(np.ceil(traj.duration * RATE)) + 1
    t = np.linspace(0.0, traj.duration, n)
    dt = t[1] - t[0]
    poses = traj.pose_at(t)
    q = np.asarray(model.inverse_kinematics(poses), dtype=float)
    qdot = (q[2:] - q[:-2]) / (2 * dt)
    qddot = (q[2:] - 2 * q[1:-1] + q[:-2]) / dt**2
    return poses, q, qdot, qddot


def _assert_holds(model, traj, limits: MotorLimits, margin, bounds, slack: float = 2e-3) -> None:
    """Every limit on the planner's 1 kHz check, a 2 kHz check and the independent resample.

    ``slack``: relative allowance of the finite differences (``O(dt^2)`` of the rates).
    """
    assert traj.stats.check.ok and traj.stats.check.rate >= 1000.0
    assert check_trajectory(traj, limits, margin, bounds, rate=2000.0).ok
    lim = limits.bind(model)
    poses, q, qdot, qddot = _dense(model, traj)
    assert np.all(np.abs(qdot) <= lim.velocity * (1 + TOL + slack))
    assert np.all(np.abs(qddot) <= lim.acceleration * (1 + TOL + slack))
    assert np.all(q <= lim.upper + TOL * 1e-3) and np.all(q >= lim.lower - TOL * 1e-3)
    if margin is not None:
        assert np.all(np.asarray(model.inverse_margins(poses)) >= margin.inverse * (1 - TOL))
        assert np.all(np.asarray(model.forward_margin(poses)) >= margin.forward * (1 - TOL))
    if lim.foot_regions is not None:
        xy = q.reshape(len(q), -1, 2)
        for i, region in enumerate(lim.foot_regions):
            if isinstance(region, FootDisk):
                d = np.linalg.norm(xy[:, i] - np.asarray(region.center), axis=1)
                assert d.max() <= region.radius * (1 + TOL)
            else:
                assert np.max(xy[:, i] @ region.A.T - region.b) <= TOL * 1e-3
    if bounds is not None:
        z = poses.position[:, 2]
        assert z.max() <= bounds.z_max + TOL * 1e-3 and z.min() >= bounds.z_min - TOL * 1e-3
        tilt = np.arccos(np.clip(poses.rotation[:, 2, 2], -1, 1))
        assert tilt.max() <= bounds.tilt_max * (1 + TOL)
        if bounds.spherical_cone is not None:
            cone = np.arccos(np.clip(np.asarray(model.limb_base_cosines(poses)), -1, 1))
            assert cone.max() <= bounds.spherical_cone * (1 + TOL)
        if bounds.speed_max is not None:
            v = np.linalg.norm(
                traj.twist_at(np.arange(0.0, traj.duration, 1 / RATE))[:, 3:], axis=1
            )
            assert v.max() <= bounds.speed_max * (1 + TOL)


# -- the two regression cases --------------------------------------------------------------------


def test_bend_scenario_under_a_height_bound_holds_every_limit():
    """Used to end in limits_broken_between_knots (forward margin broken by 99.9 %); an
    independent collocation found a feasible 1.17 s motion under z <= 0.1885 m."""
    bounds = PlatformBounds(z_max=0.1885)
    sc, model, traj, _ = _scenario_plan("bend_around_singularity.toml", bounds=bounds)
    _assert_holds(model, traj, sc.limits, sc.margin, bounds)
    z = traj.pose_at(np.linspace(0, traj.duration, 4001)).position[:, 2]
    assert z.max() > 0.1885 - 1e-3  # the bound binds: the unbounded path rises higher
    assert traj.duration <= 1.05 * 1.17
    # The lifted detours, tried after the min-jerk start's plan, are speculative: they end at
    # their first unconverged solve instead of splitting the grid to 122 knots (3572 IPOPT
    # iterations and 9 minutes before; 560 iterations now).
    assert traj.stats.starts == ("min_jerk", "lifted_20mm", "lifted_40mm")
    assert traj.stats.iterations < 1200


def test_bend_scenario_on_a_coarse_grid_plans_within_a_bounded_effort():
    """`--quick` plans on 12 knots; there the repairs of a start (re-solves after a split grid
    or an untightened problem) ran 500 IPOPT iterations each at up to 0.4 s an iteration (more
    than 10 minutes in all). Each re-solve now has RESOLVE_MAX_ITER iterations."""
    from planner.trajopt.outcome import RESOLVE_MAX_ITER

    sc, model, traj, _ = _scenario_plan("bend_around_singularity.toml", knots=12)
    _assert_holds(model, traj, sc.limits, sc.margin, sc.bounds)
    assert traj.stats.iterations < 8 * RESOLVE_MAX_ITER


def _min_disk(pts: np.ndarray, seed: int = 0) -> tuple[np.ndarray, float]:
    """Smallest disk containing the points ``(n, 2)`` (Welzl's incremental algorithm)."""
    pts = np.random.default_rng(seed).permutation(pts)

    def two(a, b):
        c = (a + b) / 2
        return c, float(np.linalg.norm(a - c))

    def three(a, b, c):
        d = 2 * (a[0] * (b[1] - c[1]) + b[0] * (c[1] - a[1]) + c[0] * (a[1] - b[1]))
        aa, bb, cc = a @ a, b @ b, c @ c
        ux = (aa * (b[1] - c[1]) + bb * (c[1] - a[1]) + cc * (a[1] - b[1])) / d
        uy = (aa * (c[0] - b[0]) + bb * (a[0] - c[0]) + cc * (b[0] - a[0])) / d
        o = np.array([ux, uy])
        return o, float(np.linalg.norm(a - o))

    def out(p, c, r):
        return np.linalg.norm(p - c) > r + 1e-14

    c, r = pts[0], 0.0
    for i in range(1, len(pts)):
        if not out(pts[i], c, r):
            continue
        c, r = pts[i], 0.0
        for j in range(i):
            if not out(pts[j], c, r):
                continue
            c, r = two(pts[i], pts[j])
            for k in range(j):
                if out(pts[k], c, r):
                    c, r = three(pts[i], pts[j], pts[k])
    return c, r


def test_min_disk_is_the_smallest_enclosing_disk():
    rng = np.random.default_rng(3)
    pts = rng.standard_normal((300, 2))
    c, r = _min_disk(pts)
    d = np.linalg.norm(pts - c, axis=1)
    assert d.max() <= r + 1e-12
    assert np.sum(d > r - 1e-9) >= 2  # on the boundary: no smaller disk about c
    for shift in rng.standard_normal((50, 2)) * 1e-3:  # nor about a nearby centre
        assert np.linalg.norm(pts - (c + shift), axis=1).max() > r


def test_pick_and_place_with_foot_disks_smaller_than_needed():
    """Each foot's disk is the smallest containing its unconstrained planned path; for the foot
    whose path bows most beyond the chord from start to goal the disk is made smaller by half
    that bow (at most 1 mm), the start and the goal just inside it (the others keep theirs).
    Used to fail with foot_region[0] over by 0.108 %.
    """
    sc, model, free, _ = _scenario_plan("pick_and_place.toml")
    _, q, _, _ = _dense(model, free)
    xy = q.reshape(len(q), -1, 2)
    fits = [_min_disk(xy[:, i]) for i in range(xy.shape[1])]
    bows = [r - np.linalg.norm(xy[0, i] - xy[-1, i]) / 2 for i, (_, r) in enumerate(fits)]
    bowed = int(np.argmax(bows))
    assert bows[bowed] > 2e-4  # room to shrink that disk and still hold the start and the goal
    c, r = fits[bowed]
    a, b = xy[0, bowed], xy[-1, bowed]
    mid, half = (a + b) / 2, np.linalg.norm(b - a) / 2
    smaller = r - min(1e-3, 0.5 * bows[bowed])
    chord = (b - a) / np.linalg.norm(b - a)
    side = (c - mid) - ((c - mid) @ chord) * chord  # along the chord's perpendicular bisector
    side /= np.linalg.norm(side)
    # the start and the goal 0.1 mm inside the circle (the planner checks them at rest)
    centre = mid + side * np.sqrt((smaller - 1e-4) ** 2 - half**2)
    disks = tuple(
        FootDisk((float(ci[0]), float(ci[1])), ri + 1e-12)
        if i != bowed
        else FootDisk((float(centre[0]), float(centre[1])), smaller + 1e-12)
        for i, (ci, ri) in enumerate(fits)
    )
    limits = replace(sc.limits, foot_regions=disks)
    _, model, traj, _ = _scenario_plan("pick_and_place.toml", limits=limits)
    _assert_holds(model, traj, limits, sc.margin, sc.bounds)
    assert f"foot_region[{bowed}]" in traj.stats.active_constraints


# -- lower mobility -------------------------------------------------------------------------------

RPS = ThreeRPS.symmetric()


def test_three_rps_plans_on_its_motion_manifold():
    """Rest to rest between two poses of ThreeRPS.complete_pose: every limit holds on a dense
    resample and every sampled pose satisfies the revolute constraints to 1e-9 m (the model's
    own feasibility tolerance; measured about 1e-13 m)."""
    start = RPS.complete_pose(0.25, 0.0, 0.0)
    goal = RPS.complete_pose(0.28, 0.15, -0.1)
    limits = MotorLimits(velocity=0.2, acceleration=2.0)
    margin = SingularityMargin(inverse=0.0, forward=0.05)
    bounds = PlatformBounds(speed_max=0.12)
    traj = plan_trajectory(RPS, start, goal, limits, margin, knots=30, bounds=bounds)
    _assert_holds(RPS, traj, limits, margin, bounds)
    t = np.linspace(0.0, traj.duration, 8001)
    c = np.asarray(RPS.constraint_residuals(traj.pose_at(t)))
    assert np.abs(c).max() <= 1e-9
    assert {"velocity", "platform_speed"} & {a.split("[")[0] for a in traj.stats.active_constraints}
    for pose, when in ((start, 0.0), (goal, traj.duration)):
        np.testing.assert_allclose(traj.pose_at(when).position, pose.position, atol=1e-12)


def test_three_rps_start_off_the_manifold_is_refused():
    bad = Pose(np.array([0.01, 0.0, 0.25]), np.eye(3))
    goal = RPS.complete_pose(0.28, 0.1, 0.0)
    with pytest.raises(LimitViolationError, match="complete_pose"):
        plan_trajectory(RPS, bad, goal, MotorLimits(velocity=0.2, acceleration=2.0), knots=10)


# -- every limit on every model -------------------------------------------------------------------

TT = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
GS = GoughStewart.symmetric()
MODELS = {
    "tsai_tahmasebi": (
        TT,
        Pose(np.array([0.0, 0.0, 0.18]), np.eye(3)),
        Pose.from_rotvec(np.array([0.05, 0.03, 0.2]), np.array([0.05, 0.0, 0.19])),
    ),
    "gough_stewart": (
        GS,
        Pose(np.array([0.0, 0.0, 0.25]), np.eye(3)),
        Pose.from_rotvec(np.array([0.05, 0.03, 0.1]), np.array([0.03, 0.0, 0.26])),
    ),
    "three_rps": (RPS, RPS.complete_pose(0.25, 0.0, 0.0), RPS.complete_pose(0.27, 0.1, -0.05)),
}

#: Per limit family: the planner arguments that request it (from the model's start and goal).
LIMITS = {
    "travel": lambda q0, q1: {"limits": {"lower": np.minimum(q0, q1) - 0.01, "upper": 0.6}},
    "velocity": lambda q0, q1: {"limits": {"velocity": 0.15}},
    "acceleration": lambda q0, q1: {"limits": {"acceleration": 1.5}},
    "jerk": lambda q0, q1: {"limits": {"jerk": 60.0}},
    "foot_speed": lambda q0, q1: {"limits": {"foot_speed": 0.2}},
    "foot_acceleration": lambda q0, q1: {"limits": {"foot_acceleration": 2.0}},
    "foot_region": lambda q0, q1: {
        "limits": {
            "foot_regions": tuple(
                FootDisk(tuple((q0[2 * i : 2 * i + 2] + q1[2 * i : 2 * i + 2]) / 2), 0.08)
                for i in range(len(q0) // 2)
            )
        }
    },
    "inverse_margin": lambda q0, q1: {"margin": SingularityMargin(inverse=0.2, forward=0.0)},
    "forward_margin": lambda q0, q1: {"margin": SingularityMargin(inverse=0.0, forward=0.05)},
    "height": lambda q0, q1: {"bounds": PlatformBounds(z_min=0.1, z_max=0.3)},
    "tilt": lambda q0, q1: {"bounds": PlatformBounds(tilt_max=0.3)},
    "cone": lambda q0, q1: {"bounds": PlatformBounds(spherical_cone=1.3)},
    "platform_speed": lambda q0, q1: {"bounds": PlatformBounds(speed_max=0.1)},
}
#: The combinations the planner refuses (the model lacks the capability the limit needs).
REFUSED = {
    (m, f)
    for m in ("gough_stewart", "three_rps")
    for f in ("foot_speed", "foot_acceleration", "foot_region", "cone")
}


@pytest.mark.parametrize("family", sorted(LIMITS))
@pytest.mark.parametrize("name", sorted(MODELS))
def test_every_limit_on_every_model_plans_or_is_refused_by_name(name, family):
    model, start, goal = MODELS[name]
    q0 = np.asarray(model.inverse_kinematics(start), dtype=float)
    q1 = np.asarray(model.inverse_kinematics(goal), dtype=float)
    args = LIMITS[family](q0, q1)
    limits = MotorLimits(**{"velocity": 0.3, "acceleration": 3.0, **args.get("limits", {})})
    margin = args.get("margin", SingularityMargin(inverse=0.0, forward=0.0))
    bounds = args.get("bounds")
    options = PlanOptions(compiled=False)
    if (name, family) in REFUSED:
        with pytest.raises(UnsupportedLimitError, match=family) as info:
            plan_trajectory(model, start, goal, limits, margin, 20, bounds=bounds, options=options)
        assert info.value.model == type(model).__name__ and info.value.formulation == "plan"
        return
    traj = plan_trajectory(model, start, goal, limits, margin, 20, bounds=bounds, options=options)
    _assert_holds(model, traj, limits, margin, bounds, slack=5e-3)
    labels = traj.problem.limit_set.labels()
    assert any(lab.split("[")[0] == family or lab.startswith(family) for lab in labels)


def test_every_limit_lowers_itself_into_rows_with_its_labels():
    """Each limit's knot rows carry exactly its labels, with a known tightening rule."""
    items = [
        Travel(np.full(6, -0.4), np.full(6, 0.4)),
        Velocity(np.full(6, 0.5)),
        Acceleration(np.full(6, 5.0)),
        Jerk(np.full(6, 100.0)),
        FootSpeed(np.full(3, 0.5)),
        FootAcceleration(np.full(3, 5.0)),
        FootRegions(
            (
                FootDisk((0.2, 0.0), 0.2),
                FootPolygon([[0, 0], [1, 0], [0, 1]]),
                FootDisk((0.0, 0.0), 1.0),
            )
        ),
        InverseMargin(0.2),
        ForwardMargin(0.05),
        Height(0.1, 0.3),
        Tilt(0.5),
        SphericalCone(1.0),
        PlatformSpeed(0.3),
    ]
    specs = row_specs(TT, items)
    for item in items:
        mine = [r for r in specs if r.stem == item.name]
        assert mine and all(isinstance(r, KnotRows) for r in mine)
        assert {lab for r in mine for lab in r.labels} == set(item.labels(TT))


def test_planner_argument_errors_are_planner_errors():
    model, start, goal = MODELS["tsai_tahmasebi"]
    limits = MotorLimits(velocity=0.3, acceleration=3.0)
    with pytest.raises(InvalidArgumentError, match="model"):
        state_problem(object(), start, goal, limits, None, (), "time", None, None)
    with pytest.raises(InvalidArgumentError, match="options"):
        plan_trajectory(model, start, goal, limits, options={"hessian": "exact"})
    with pytest.raises(InvalidArgumentError, match="max_splits"):
        PlanOptions(max_splits=-1)
