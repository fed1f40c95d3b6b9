"""Scenario files: every shipped one loads; every kind of broken file names its key."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from planner import MotorLimits, ScenarioError, SingularityMargin
from planner.app.scenario import (
    LIMIT_KEYS,
    GoughStewartSpec,
    ThreeRPSSpec,
    TsaiTahmasebiSpec,
    check_scenario_poses,
    load_scenario,
    scenarios_dir,
    shipped_scenarios,
)
from screwkin.pose import log_so3

SHIPPED = shipped_scenarios()

GOOD = """\
[scenario]
name = "test"

[robot]
model = "tsai_tahmasebi"
platform_radius_m = 0.10
limb_length_m = 0.25
branches = [1, 1, 1]

[limits]
velocity_m_per_s = 0.5
acceleration_m_per_s2 = 5.0
lower_m = -0.45
upper_m = 0.45

[margin]
inverse = 0.2
forward = 0.05

[task]
kind = "point_to_point"
start = { position_m = [0.0, 0.0, 0.17], rotvec_deg = [0.0, 0.0, 0.0] }
goal = { position_m = [0.05, 0.02, 0.17], rotvec_deg = [0.0, 0.0, 20.0] }

[planner]
knots = 20
"""


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_the_shipped_set_covers_the_required_kinds() -> None:
    assert len(SHIPPED) >= 6
    assert scenarios_dir() == Path(__file__).resolve().parent.parent / "scenarios"
    loaded = [load_scenario(p) for p in SHIPPED]
    kinds = {s.task.kind for s in loaded}
    assert kinds == {"point_to_point", "waypoints", "fixed_path"}
    assert any(isinstance(s.robot, GoughStewartSpec) for s in loaded)
    assert any(isinstance(s.robot, ThreeRPSSpec) for s in loaded)
    assert len({s.name for s in loaded}) == len(loaded)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_scenario_loads_with_reachable_poses(path: Path) -> None:
    s = load_scenario(path)
    assert s.description
    assert isinstance(s.limits, MotorLimits)
    assert isinstance(s.margin, SingularityMargin)
    model = s.build_model()
    # The loader's own check, redone independently: the IK of start and goal holds the travel
    # limits and the margins are above their bounds.
    for spec in (s.task.start, s.task.goal, *s.task.waypoints):
        pose = spec.to_pose()
        q = np.asarray(model.inverse_kinematics(pose))
        assert np.all(q >= s.limits.lower) and np.all(q <= s.limits.upper)
        rep = model.singularity(pose)
        assert rep.inverse_margin >= s.margin.inverse
        assert rep.forward_margin >= s.margin.forward


def test_values_and_units_are_converted_to_si(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, GOOD))
    assert isinstance(s.robot, TsaiTahmasebiSpec)
    assert s.robot.platform_radius == 0.10
    np.testing.assert_allclose(s.limits.velocity, np.full(6, 0.5))
    np.testing.assert_allclose(s.task.goal.rotvec, [0, 0, math.radians(20.0)])
    np.testing.assert_allclose(log_so3(s.task.goal.to_pose().rotation), [0, 0, math.radians(20)])
    assert s.planner.knots == 20
    assert s.planner.weights() == {"time": 1.0}
    rad = GOOD.replace(
        "rotvec_deg = [0.0, 0.0, 20.0]", "rotvec_rad = [0.0, 0.0, 0.3490658503988659]"
    )
    s2 = load_scenario(write(tmp_path, rad, "rad.toml"))
    np.testing.assert_allclose(s2.task.goal.rotvec, s.task.goal.rotvec)
    quick = s.quick(knots=8)
    assert quick.planner.knots == 8 and s.planner.knots == 20


def test_the_barrier_gain_reaches_the_controller(tmp_path: Path) -> None:
    from planner.app.pipeline import controller_for

    s = load_scenario(
        write(
            tmp_path,
            GOOD.replace("[planner]", "[controller]\nbarrier_gain_per_s = 20.0\n[planner]", 1),
        )
    )
    assert s.controller.barrier_gain == 20.0
    assert load_scenario(write(tmp_path, GOOD, "default.toml")).controller.barrier_gain is None
    assert controller_for(s, s.build_model()).gains.barrier == 20.0


def test_fixed_path_samples_lie_on_the_circle(tmp_path: Path) -> None:
    path = next(p for p in SHIPPED if load_scenario(p, check_poses=False).task.kind == "fixed_path")
    s = load_scenario(path)
    fp = s.task.path
    poses = fp.poses(samples=50)
    r = np.linalg.norm(poses.position[:, :2] - fp.center[:2], axis=1)
    np.testing.assert_allclose(r, fp.radius, atol=1e-12)
    np.testing.assert_allclose(poses.position[:, 2], fp.center[2])
    np.testing.assert_allclose(poses.position[0], poses.position[-1], atol=1e-12)  # 360 deg


def test_polyline_path_interpolates_vertices(tmp_path: Path) -> None:
    text = GOOD.split("[task]")[0] + (
        '[task]\nkind = "fixed_path"\n[task.path]\nshape = "polyline"\nsamples = 41\n'
        "[[task.path.vertices]]\nposition_m = [0.0, 0.0, 0.17]\n"
        "[[task.path.vertices]]\nposition_m = [0.04, 0.0, 0.17]\nrotvec_deg = [0, 0, 10]\n"
    )
    s = load_scenario(write(tmp_path, text))
    poses = s.task.path.poses(s.robot.size)
    np.testing.assert_allclose(poses.position[0], [0, 0, 0.17])
    np.testing.assert_allclose(poses.position[-1], [0.04, 0, 0.17])
    np.testing.assert_allclose(log_so3(poses.rotation[-1]), [0, 0, math.radians(10)], atol=1e-12)
    # uniform in the length |dp| + size * |dtheta| of a single segment: equal steps
    steps = np.linalg.norm(np.diff(poses.position, axis=0), axis=1)
    np.testing.assert_allclose(steps, steps[0], rtol=1e-9)


# (description, replace this, with this, key the message must name, words it must contain)
BROKEN = [
    ("missing table", "[margin]\ninverse = 0.2\nforward = 0.05\n", "", "margin", "missing"),
    ("missing key", "velocity_m_per_s = 0.5\n", "", "limits.velocity_m_per_s", "missing"),
    (
        "unit left off the key",
        "velocity_m_per_s = 0.5",
        "velocity = 0.5",
        "limits.velocity_m_per_s",
        "did you mean",
    ),
    ("typo in a key", "knots = 20", "knotz = 20", "planner.knotz", "did you mean 'knots'"),
    ("unknown table", "[planner]", "[planer]", "planer", "did you mean 'planner'"),
    ("wrong type", "knots = 20", 'knots = "20"', "planner.knots", "integer"),
    ("float for an integer", "knots = 20", "knots = 20.5", "planner.knots", "integer"),
    ("boolean for a number", "inverse = 0.2", "inverse = true", "margin.inverse", "boolean"),
    ("margin out of range", "inverse = 0.2", "inverse = 1.2", "margin.inverse", "[0, 1)"),
    (
        "negative limit",
        "velocity_m_per_s = 0.5",
        "velocity_m_per_s = -0.5",
        "limits.velocity",
        "positive",
    ),
    (
        "wrong vector length",
        "velocity_m_per_s = 0.5",
        "velocity_m_per_s = [0.5, 0.5]",
        "limits.velocity_m_per_s",
        "6 numbers",
    ),
    ("lower above upper", "lower_m = -0.45", "lower_m = 0.5", "limits.lower_m", "lower < upper"),
    (
        "millimetres for metres",
        "limb_length_m = 0.25",
        "limb_length_m = 250",
        "robot.limb_length_m",
        "millimetres",
    ),
    (
        "degrees under a radian key",
        "rotvec_deg = [0.0, 0.0, 20.0]",
        "rotvec_rad = [0.0, 0.0, 20.0]",
        "task.goal.rotvec_rad",
        "rotvec_deg",
    ),
    (
        "both orientation units",
        "rotvec_deg = [0.0, 0.0, 20.0]",
        "rotvec_deg = [0.0, 0.0, 20.0], rotvec_rad = [0, 0, 0.3]",
        "task.goal.rotvec_rad",
        "once",
    ),
    ("bad branch", "branches = [1, 1, 1]", "branches = [1, 0, 1]", "robot.branches", "+1 or -1"),
    ("unknown model", '"tsai_tahmasebi"', '"tsai_tahmasbi"', "robot.model", "did you mean"),
    ("unknown task kind", '"point_to_point"', '"point2point"', "task.kind", "one of"),
    (
        "unreachable goal",
        "[0.05, 0.02, 0.17]",
        "[0.05, 0.02, 0.40]",
        "task.goal",
        "cannot reach",
    ),
    (
        "goal too close to a singularity",
        "inverse = 0.2",
        "inverse = 0.99",
        "task.start",
        "inverse margin",
    ),
    (
        "goal outside the travel",
        "upper_m = 0.45",
        "upper_m = 0.2",
        "task.start",
        "outside",
    ),
    (
        "waypoints for point to point",
        "[planner]",
        "[[task.waypoints]]\nposition_m = [0, 0, 0.17]\n[planner]",
        "task.waypoints",
        "'waypoints'",
    ),
    (
        "effort objective without duration",
        "knots = 20",
        'knots = 20\nobjective = "effort"',
        "planner.duration_s",
        "duration",
    ),
    (
        "a path for point to point",
        "[planner]",
        '[task.path]\nshape = "circle"\n[planner]',
        "task.path",
        "fixed_path",
    ),
    (
        "a start outside the spherical-joint cone",
        "[planner]",
        "[bounds]\nspherical_cone_deg = 5\n[planner]",
        "task.start",
        "outside the cone of 5 deg",
    ),
    (
        "a goal equal to the start",
        "goal = { position_m = [0.05, 0.02, 0.17], rotvec_deg = [0.0, 0.0, 20.0] }",
        "goal = { position_m = [0.0, 0.0, 0.17], rotvec_deg = [0.0, 0.0, 0.0] }",
        "task.goal",
        "repeats the previous pose (task.start)",
    ),
    (
        "solver typo",
        "[planner]",
        '[controller]\nsolver = "osq"\n[planner]',
        "controller.solver",
        "osqp",
    ),
    (
        "non-positive barrier gain",
        "[planner]",
        "[controller]\nbarrier_gain_per_s = 0.0\n[planner]",
        "controller.barrier_gain_per_s",
        "(0, inf)",
    ),
]


@pytest.mark.parametrize(
    ("old", "new", "key", "words"),
    [b[1:] for b in BROKEN],
    ids=[b[0] for b in BROKEN],
)
def test_broken_files_name_the_key(
    tmp_path: Path, old: str, new: str, key: str, words: str
) -> None:
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert err.path == str(path)
    assert err.key == key or err.key.startswith(key), (err.key, str(err))
    message = str(err)
    assert message.startswith(f"{path}: {err.key}: ")
    assert words in message, message


def test_unreadable_and_invalid_toml(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match=r"not valid TOML.*line 2"):
        load_scenario(write(tmp_path, "[robot]\nmodel = \n"))


def test_a_bad_design_names_the_robot_table(tmp_path: Path) -> None:
    text = GOOD.replace("platform_radius_m = 0.10\nlimb_length_m = 0.25\n", "").replace(
        "[robot]\n",
        "[robot]\nplatform_points_m = [[0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]]\n"
        "revolute_axes = [[0, 1, 0], [0, 1, 0], [0, 1, 0]]\nlimb_lengths_m = [0.25, 0.25, 0.25]\n",
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    assert info.value.key == "robot"
    # symmetric and general keys together
    both = GOOD.replace("[robot]\n", "[robot]\nlimb_lengths_m = [0.25, 0.25, 0.25]\n")
    with pytest.raises(ScenarioError, match=re.escape("robot.limb_lengths_m")):
        load_scenario(write(tmp_path, both, "both.toml"))


def test_check_poses_false_skips_the_model(tmp_path: Path) -> None:
    text = GOOD.replace("[0.05, 0.02, 0.17]", "[0.05, 0.02, 0.40]")
    s = load_scenario(write(tmp_path, text), check_poses=False)
    assert s.task.goal.position[2] == pytest.approx(0.40)


def test_scenarios_dir_follows_the_environment(tmp_path: Path, monkeypatch) -> None:
    write(tmp_path, GOOD, "mine.toml")
    monkeypatch.setenv("SCREWPLAN_SCENARIOS", str(tmp_path))
    assert shipped_scenarios() == [tmp_path / "mine.toml"]
    monkeypatch.setenv("SCREWPLAN_SCENARIOS", str(tmp_path / "nowhere"))
    with pytest.raises(ScenarioError, match="SCREWPLAN_SCENARIOS"):
        scenarios_dir()


def test_the_bend_scenario_really_needs_a_bend() -> None:
    """Its straight path (linear position, SO(3) geodesic) crosses the forward-margin bound, while
    a path through a lifted midpoint stays above it: the claim of the scenario's comment."""
    from screwkin.pose import exp_so3

    s = load_scenario(scenarios_dir() / "bend_around_singularity.toml")
    model = s.build_model()
    a, b = s.task.start.to_pose(), s.task.goal.to_pose()
    u = np.linspace(0.0, 1.0, 201)[:, None]
    turn = log_so3(b.rotation @ a.rotation.T)
    R = exp_so3(u * turn) @ a.rotation
    straight = model.evaluate_batch(a.position + u * (b.position - a.position), R)
    assert straight.reachable.all()
    assert straight.forward_margin[[0, -1]].min() >= s.margin.forward
    assert straight.forward_margin.min() < 0.75 * s.margin.forward
    lifted = a.position + np.sin(np.pi * u) * [0.0, 0.0, 0.03]
    bent = model.evaluate_batch(lifted, R)
    assert bent.reachable.all()
    assert bent.forward_margin.min() >= s.margin.forward
    assert bent.inverse_margin.min() >= s.margin.inverse


def test_a_fixed_path_task_takes_no_start_pose(tmp_path: Path) -> None:
    text = GOOD.split("[task]")[0] + (
        '[task]\nkind = "fixed_path"\nstart = { position_m = [0, 0, 0.17] }\n'
        '[task.path]\nshape = "circle"\ncenter_m = [0, 0, 0.17]\nradius_m = 0.02\n'
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    assert info.value.key == "task.start" and "task.path" in str(info.value)


def test_a_repeated_waypoint_names_its_key(tmp_path: Path) -> None:
    tour = GOOD.replace('kind = "point_to_point"', 'kind = "waypoints"')
    wp = "[[task.waypoints]]\nposition_m = [0.02, 0.01, 0.18]\n"
    # a waypoint equal to the start, one equal to the waypoint before it, the goal equal to the
    # last waypoint; a loop back to the start (not consecutive) is a valid tour
    start = "[[task.waypoints]]\nposition_m = [0.0, 0.0, 0.17]\n"
    goal = "[[task.waypoints]]\nposition_m = [0.05, 0.02, 0.17]\nrotvec_deg = [0.0, 0.0, 20.0]\n"
    cases = [(start, "task.waypoints[0]"), (wp + wp, "task.waypoints[1]"), (wp + goal, "task.goal")]
    for i, (extra, key) in enumerate(cases):
        path = write(tmp_path, tour.replace("[planner]", extra + "[planner]"), f"t{i}.toml")
        with pytest.raises(ScenarioError, match="repeats the previous pose") as info:
            load_scenario(path)
        assert info.value.key == key, str(info.value)
    loop = tour.replace(
        "goal = { position_m = [0.05, 0.02, 0.17], rotvec_deg = [0.0, 0.0, 20.0] }",
        "goal = { position_m = [0.0, 0.0, 0.17] }",
    ).replace("[planner]", wp + "[planner]")
    assert len(load_scenario(write(tmp_path, loop, "loop.toml")).task.waypoints) == 1


def test_the_same_orientation_by_another_rotation_vector_repeats_the_pose(tmp_path: Path) -> None:
    """+180 and -180 deg about z are one rotation: the goal repeats the start."""
    text = GOOD.replace(
        "start = { position_m = [0.0, 0.0, 0.17], rotvec_deg = [0.0, 0.0, 0.0] }",
        "start = { position_m = [0.0, 0.0, 0.17], rotvec_deg = [0.0, 0.0, 180.0] }",
    ).replace(
        "goal = { position_m = [0.05, 0.02, 0.17], rotvec_deg = [0.0, 0.0, 20.0] }",
        "goal = { position_m = [0.0, 0.0, 0.17], rotvec_deg = [0.0, 0.0, -180.0] }",
    )
    with pytest.raises(ScenarioError, match="repeats the previous pose") as info:
        load_scenario(write(tmp_path, text), check_poses=False)
    assert info.value.key == "task.goal"


def test_a_jerk_limit_on_a_fixed_path_task_is_rejected(tmp_path: Path) -> None:
    text = (scenarios_dir() / "machining_circle.toml").read_text(encoding="utf-8")
    assert "[limits]\n" in text and "jerk" not in text
    path = write(tmp_path, text.replace("[limits]\n", "[limits]\njerk_m_per_s3 = 10\n"))
    with pytest.raises(ScenarioError, match="second order") as info:
        load_scenario(path, check_poses=False)
    assert info.value.key == "limits.jerk_m_per_s3"
    # a jerk limit on a free-path task stays valid
    jerk = GOOD.replace("[limits]\n", "[limits]\njerk_m_per_s3 = 10\n")
    assert load_scenario(write(tmp_path, jerk, "free.toml")).limits.jerk[0] == 10.0


def test_the_loader_and_the_planner_check_fixed_poses_alike(tmp_path: Path) -> None:
    """One pose check: the loader's ScenarioError lists exactly the planner's violations."""
    from planner import LimitViolationError, PlatformBounds, plan_trajectory

    text = GOOD.replace(
        "[planner]", "[bounds]\nspherical_cone_deg = 5\ntilt_max_deg = 10\n[planner]"
    ).replace("rotvec_deg = [0.0, 0.0, 0.0]", "rotvec_deg = [15.0, 0.0, 0.0]", 1)
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    s = load_scenario(path, check_poses=False)
    assert isinstance(s.bounds, PlatformBounds)
    with pytest.raises(LimitViolationError) as planned:
        plan_trajectory(
            s.build_model(),
            s.task.start.to_pose(),
            s.task.goal.to_pose(),
            limits=s.limits,
            margin=s.margin,
            bounds=s.bounds,
            knots=10,
        )
    assert info.value.key == "task.start"
    assert str(info.value).endswith("; ".join(planned.value.violations))
    assert any("tilt 15 deg above 10 deg" in v for v in planned.value.violations)
    assert any("cone of 5 deg" in v for v in planned.value.violations)


def test_pose_violations_against_the_limb_angles_from_the_joint_points() -> None:
    """The cone check, against the limb angle computed from the foot A_i = (q_2i, q_2i+1, 0)
    and the joint B_i = p + R b_i: it holds just above the largest angle and fails just below."""
    from planner import PlatformBounds
    from planner.limits import LimitSet
    from screwkin import Pose

    model = TsaiTahmasebiSpec(branches=(1, 1, 1), platform_radius=0.1, limb_length=0.25).build()
    limits = MotorLimits(velocity=0.5, acceleration=5.0)
    rng = np.random.default_rng(3)
    for _ in range(5):
        pose = Pose.from_rotvec(
            np.array([*rng.uniform(-0.04, 0.04, 2), rng.uniform(0.15, 0.2)]),
            rng.uniform(-0.2, 0.2, 3),
        )
        q = np.asarray(model.inverse_kinematics(pose)).reshape(3, 2)
        A = np.column_stack([q, np.zeros(3)])
        B = pose.position + model.platform_points @ pose.rotation.T
        d = B - A
        worst = float(np.arccos(d[:, 2] / np.linalg.norm(d, axis=1)).max())
        holds = LimitSet.build(model, limits, None, PlatformBounds(spherical_cone=worst + 1e-6))
        assert holds.pose_violations(pose) == []
        fails = LimitSet.build(model, limits, None, PlatformBounds(spherical_cone=worst - 1e-6))
        broken = fails.pose_violations(pose)
        assert len(broken) == 1 and "spherical joint" in str(broken[0])
        assert broken[0].label.startswith("cone[")


def test_a_missing_optional_table_reads_as_an_empty_table(tmp_path: Path) -> None:
    from planner.app.toml_table import TomlTable

    root = TomlTable(tmp_path / "f.toml", "", {"given": {"a": 1}})
    missing = root.table("absent", {})
    assert isinstance(missing, TomlTable) and missing.prefix == "absent"
    assert missing.number("x", 2.0) == 2.0
    missing.finish()
    assert root.table("absent", None) is None
    assert root.table("given", {}).integer("a") == 1
    with pytest.raises(ScenarioError, match="missing required key") as info:
        missing.number("y")
    assert info.value.key == "absent.y"


# ---------------------------------------------------------------- limits against the model

GOUGH_STEWART = """\
[robot]
model = "gough_stewart"
base_radius_m = 0.25
platform_radius_m = 0.15

[limits]
velocity_m_per_s = 0.25
acceleration_m_per_s2 = 3.0

[margin]
inverse = 0.0
forward = 0.02

[task]
kind = "point_to_point"
start = { position_m = [0.0, 0.0, 0.25] }
goal = { position_m = [0.02, 0.0, 0.28] }
"""

THREE_RPS = """\
[robot]
model = "three_rps"
base_radius_m = 0.20
platform_radius_m = 0.10

[limits]
velocity_m_per_s = 0.2
acceleration_m_per_s2 = 2.0

[margin]
inverse = 0.0
forward = 0.3

[task]
kind = "point_to_point"
start = { z_m = 0.22 }
goal = { z_m = 0.28, tilt_deg = [10.0, -8.0] }
"""

_FEET = {
    "foot_speed": "foot_speed_m_per_s = 0.3\n",
    "foot_acceleration": "foot_acceleration_m_per_s2 = [3.0, 3.0, 3.0]\n",
    "foot_region": "".join(
        f"[[limits.foot_regions]]\ncenter_m = [{x}, {y}]\nradius_m = 0.1\n"
        for x, y in ((0.0, 0.27), (-0.234, -0.135), (0.234, -0.135))
    ),
}


@pytest.mark.parametrize("robot", ["gough_stewart", "three_rps"])
@pytest.mark.parametrize("limit", sorted(_FEET))
def test_foot_limits_on_a_robot_without_planar_feet_name_the_key(
    tmp_path: Path, robot: str, limit: str
) -> None:
    """Foot limits need PlanarFeet: refused by their key with the limit's reason, never applied
    to pairs of leg lengths."""
    text = GOUGH_STEWART if robot == "gough_stewart" else THREE_RPS
    text = text.replace("\n[margin]", "\n" + _FEET[limit] + "\n[margin]")
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text), check_poses=False)
    assert info.value.key == LIMIT_KEYS[limit]
    assert f"{limit} needs a robot with PlanarFeet" in str(info.value)
    model = {"gough_stewart": "GoughStewart", "three_rps": "ThreeRPS"}[robot]
    assert model in str(info.value)


@pytest.mark.parametrize("robot", ["gough_stewart", "three_rps"])
def test_a_cone_on_a_robot_without_spherical_joint_cones_names_the_key(
    tmp_path: Path, robot: str
) -> None:
    text = GOUGH_STEWART if robot == "gough_stewart" else THREE_RPS
    text = text.replace("[task]", "[bounds]\nspherical_cone_deg = 40\n\n[task]")
    with pytest.raises(ScenarioError, match="cone needs a robot with SphericalJointCones") as info:
        load_scenario(write(tmp_path, text))
    assert info.value.key == "bounds.spherical_cone_deg"


def test_the_same_limits_load_on_the_robot_that_holds_them(tmp_path: Path) -> None:
    """The foot limits and the cone of the tests above are the Tsai-Tahmasebi robot's own."""
    text = GOOD.replace("[margin]", _FEET["foot_speed"] + "[margin]")
    text = text.replace("[planner]", "[bounds]\nspherical_cone_deg = 60\n[planner]")
    s = load_scenario(write(tmp_path, text))
    np.testing.assert_allclose(s.limits.foot_speed, [0.3, 0.3, 0.3])
    assert s.bounds.spherical_cone == pytest.approx(math.radians(60))


def test_the_platform_speed_key(tmp_path: Path) -> None:
    from planner.limits import LimitSet
    from planner.limits.platform import PlatformSpeed

    text = GOOD.replace("[planner]", "[bounds]\nplatform_speed_max_m_per_s = 0.3\n[planner]")
    s = load_scenario(write(tmp_path, text))
    assert s.bounds.speed_max == 0.3
    item = LimitSet.build(s.build_model(), s.limits, s.margin, s.bounds).get(PlatformSpeed)
    assert item is not None and item.speed_max == 0.3 and item.labels(None) == ("platform_speed",)
    for bad, words in (("0.0", "(0, 1000]"), ("-1", "(0, 1000]"), ('"fast"', "number")):
        broken = text.replace("= 0.3\n[planner]", f"= {bad}\n[planner]")
        with pytest.raises(ScenarioError, match=re.escape(words)) as info:
            load_scenario(write(tmp_path, broken, "bad.toml"))
        assert info.value.key == "bounds.platform_speed_max_m_per_s"
    rps = load_scenario(
        write(tmp_path, THREE_RPS + "\n[bounds]\nplatform_speed_max_m_per_s = 0.3\n", "r.toml")
    )
    assert rps.bounds.speed_max == 0.3


def test_the_shipped_three_rps_scenario_is_feasible_at_its_ends() -> None:
    """``three_rps_tilt.toml``: the poses are the completions of the task coordinates, lie on the
    motion manifold and hold the travel, the margin and the bounds (checked independently)."""
    s = load_scenario(scenarios_dir() / "three_rps_tilt.toml")
    check_scenario_poses(s)
    model = s.build_model()
    assert s.limits.n_axes == model.n_motors == 3
    for spec, (z, alpha, beta) in ((s.task.start, (0.22, 0, 0)), (s.task.goal, (0.28, 10, -8))):
        pose = spec.to_pose()
        expected = model.complete_pose(z, math.radians(alpha), math.radians(beta))
        np.testing.assert_allclose(pose.position, expected.position, atol=1e-14)
        np.testing.assert_allclose(pose.rotation, expected.rotation, atol=1e-14)
        assert np.abs(model.constraint_residuals(pose)).max() < 1e-12
        d = pose.position + model.platform_points @ pose.rotation.T - model.base_points
        q = np.linalg.norm(d, axis=1)
        assert np.all(q > s.limits.lower) and np.all(q < s.limits.upper)
        assert model.forward_margin(pose) > s.margin.forward
        assert s.bounds.z_min < pose.position[2] < s.bounds.z_max
        assert math.acos(pose.rotation[2, 2]) < s.bounds.tilt_max
