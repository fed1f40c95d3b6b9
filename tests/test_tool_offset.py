"""The tool-centre-point offset ``[robot] tool_offset_m``: task poses are the tool's, the loaded
scenario and the plan hold the platform's (``p_P = p_T - R o``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from planner.app.cli import EXIT_OK, main
from planner.app.pipeline import plan_scenario
from planner.app.scenario import load_scenario
from planner.errors import ScenarioError

OFFSET = [0.012, -0.008, -0.03]

TT = """\
[robot]
model = "tsai_tahmasebi"
platform_radius_m = 0.10
limb_length_m = 0.25
{offset}
[limits]
velocity_m_per_s = 0.6
acceleration_m_per_s2 = 6.0
lower_m = -0.45
upper_m = 0.45

[margin]
inverse = 0.2
forward = 0.05

[task]
kind = "point_to_point"
start = {{ position_m = {start}, rotvec_deg = {start_rot} }}
goal = {{ position_m = {goal}, rotvec_deg = {goal_rot} }}

[planner]
knots = 30
"""

START, START_ROT = [-0.04, -0.02, 0.14], [0.0, 8.0, 0.0]
GOAL, GOAL_ROT = [0.05, 0.03, 0.145], [10.0, 0.0, 30.0]


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def tt_file(tmp_path: Path, offset: list[float] | None, name: str = "s.toml", **poses) -> Path:
    keys = dict(start=START, start_rot=START_ROT, goal=GOAL, goal_rot=GOAL_ROT) | poses
    line = "" if offset is None else f"tool_offset_m = {offset}\n"
    return write(tmp_path, TT.format(offset=line, **keys), name)


def tool_point(position: np.ndarray, rotvec_deg: list[float]) -> np.ndarray:
    """``p_P + R o`` with ``R`` from SciPy (independent of screwkin's exponential map)."""
    R = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    return np.asarray(position) + R @ np.asarray(OFFSET)


def test_task_poses_are_the_tools_and_the_loader_holds_the_platforms(tmp_path: Path) -> None:
    s = load_scenario(tt_file(tmp_path, OFFSET))
    np.testing.assert_array_equal(s.robot.tool_offset, OFFSET)
    for spec, p, r in ((s.task.start, START, START_ROT), (s.task.goal, GOAL, GOAL_ROT)):
        np.testing.assert_allclose(spec.rotvec, np.radians(r), atol=1e-15)
        np.testing.assert_allclose(tool_point(spec.position, r), p, atol=1e-15)
    # without the key the offset is zero and the poses are those of the file
    plain = load_scenario(tt_file(tmp_path, None, "plain.toml"))
    np.testing.assert_array_equal(plain.robot.tool_offset, np.zeros(3))
    np.testing.assert_allclose(plain.task.start.position, START)


def test_a_plan_with_an_offset_ends_at_the_right_platform_poses(tmp_path: Path) -> None:
    s = load_scenario(tt_file(tmp_path, OFFSET))
    traj = plan_scenario(s).trajectory
    poses = traj.sample_at_rate(200.0).poses
    for k, p, r in ((0, START, START_ROT), (-1, GOAL, GOAL_ROT)):
        R_expected = Rotation.from_rotvec(np.radians(r)).as_matrix()
        np.testing.assert_allclose(poses.rotation[k], R_expected, atol=1e-9)
        # the tool point of the planned platform pose is the file's pose
        tool = poses.position[k] + poses.rotation[k] @ np.asarray(OFFSET)
        np.testing.assert_allclose(tool, p, atol=1e-9)


def test_round_trip_through_platform_poses_and_a_zero_offset(tmp_path: Path) -> None:
    """The platform poses of a file with an offset, written to a file without one, load to the
    same scenario poses; adding the offset back gives the tool poses of the first file."""
    s = load_scenario(tt_file(tmp_path, OFFSET))
    start, goal = s.task.start, s.task.goal
    text = tt_file(
        tmp_path,
        None,
        "platform.toml",
        start=start.position.tolist(),
        start_rot=np.degrees(start.rotvec).tolist(),
        goal=goal.position.tolist(),
        goal_rot=np.degrees(goal.rotvec).tolist(),
    )
    again = load_scenario(text)
    for a, b in ((again.task.start, start), (again.task.goal, goal)):
        np.testing.assert_allclose(a.position, b.position, atol=1e-15)
        np.testing.assert_allclose(a.rotvec, b.rotvec, atol=1e-15)
    np.testing.assert_allclose(tool_point(again.task.goal.position, GOAL_ROT), GOAL, atol=1e-15)


def test_a_fixed_path_is_the_tools_path(tmp_path: Path) -> None:
    text = TT.split("[task]")[0].format(offset=f"tool_offset_m = {OFFSET}\n") + (
        '[task]\nkind = "fixed_path"\n[task.path]\nshape = "circle"\n'
        "center_m = [0.0, 0.0, 0.14]\nradius_m = 0.03\nrotvec_deg = [10.0, 0.0, 0.0]\n"
        "samples = 40\n"
    )
    s = load_scenario(write(tmp_path, text))
    poses = s.task.path.poses()
    tool = np.array([tool_point(p, [10.0, 0.0, 0.0]) for p in poses.position])
    np.testing.assert_allclose(np.linalg.norm(tool[:, :2], axis=1), 0.03, atol=1e-15)
    np.testing.assert_allclose(tool[:, 2], 0.14, atol=1e-15)
    np.testing.assert_allclose(s.task.start.position, poses.position[0])


def test_a_three_rps_task_pose_names_the_tools_height(tmp_path: Path) -> None:
    text = f"""\
[robot]
model = "three_rps"
base_radius_m = 0.20
platform_radius_m = 0.10
tool_offset_m = {OFFSET}

[limits]
velocity_m_per_s = 0.2
acceleration_m_per_s2 = 2.0

[margin]
inverse = 0.0
forward = 0.3

[task]
kind = "point_to_point"
start = {{ z_m = 0.22, tilt_deg = [0.0, 0.0] }}
goal = {{ z_m = 0.26, tilt_deg = [10.0, -8.0] }}
"""
    s = load_scenario(write(tmp_path, text))
    model = s.build_model()
    for spec, z, tilt in ((s.task.start, 0.22, (0, 0)), (s.task.goal, 0.26, (10, -8))):
        pose = spec.to_pose()
        np.testing.assert_allclose(model.constraint_residuals(pose), 0.0, atol=1e-12)
        # R = R_z(gamma) R_y(beta) R_x(alpha): the tilts from SciPy's intrinsic ZYX angles
        _gamma, beta, alpha = Rotation.from_matrix(pose.rotation).as_euler("ZYX")
        assert (math.degrees(alpha), math.degrees(beta)) == pytest.approx(tilt, abs=1e-9)
        assert (pose.position + pose.rotation @ np.asarray(OFFSET))[2] == pytest.approx(z)


@pytest.mark.parametrize(
    ("value", "words"),
    [("[0.0, 0.0]", "3"), ("[0.0, 0.0, -30.0]", "millimetres"), ('"down"', "list of 3")],
)
def test_a_bad_offset_names_its_key(tmp_path: Path, value: str, words: str) -> None:
    text = TT.format(
        offset=f"tool_offset_m = {value}\n",
        start=START,
        start_rot=START_ROT,
        goal=GOAL,
        goal_rot=GOAL_ROT,
    )
    with pytest.raises(ScenarioError, match=words) as info:
        load_scenario(write(tmp_path, text))
    assert info.value.key == "robot.tool_offset_m"


def test_plan_json_says_which_point_the_poses_are_of(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(["plan", str(tt_file(tmp_path, OFFSET)), "-o", str(out), "--no-plots"]) == EXIT_OK
    meta = json.loads((out / "plan.json").read_text())["trajectory"]
    assert meta["tool_offset_m"] == OFFSET
    assert meta["pose_point"].startswith("platform P")
