"""The robot registry of scenario files: names, specs, models and the 3-RPS pose format."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
import pytest
from _toy_model import ToyLegs

from planner.app import robots
from planner.app.robots import (
    GoughStewartSpec,
    RobotEntry,
    ThreeRPSSpec,
    TsaiTahmasebiSpec,
    read_robot,
    register,
    robot_entry,
    robot_names,
)
from planner.app.scenario import check_scenario_poses, load_scenario
from planner.app.toml_table import TomlTable
from planner.errors import InvalidArgumentError, ScenarioError
from screwkin.manipulators import GoughStewart, ThreeRPS, TsaiTahmasebi

THREE_RPS = """\
[robot]
model = "three_rps"
base_radius_m = 0.20
platform_radius_m = 0.10

[limits]
velocity_m_per_s = 0.2
acceleration_m_per_s2 = 2.0
lower_m = 0.20
upper_m = 0.36

[margin]
inverse = 0.0
forward = 0.3

[task]
kind = "point_to_point"
start = { z_m = 0.22, tilt_deg = [0.0, 0.0] }
goal = { z_m = 0.28, tilt_deg = [10.0, -8.0] }
"""


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def table(data: dict, prefix: str = "robot") -> TomlTable:
    return TomlTable(Path("mem.toml"), prefix, data)


def zyx_angles(R: np.ndarray) -> tuple[float, float, float]:
    """``(gamma, beta, alpha)`` of ``R = R_z(gamma) R_y(beta) R_x(alpha)`` (|beta| < 90 deg):
    ``R[2, 0] = -sin beta``, ``R[2, 1] = cos beta sin alpha``, ``R[1, 0] = sin gamma cos beta``."""
    beta = -math.asin(R[2, 0])
    alpha = math.atan2(R[2, 1], R[2, 2])
    gamma = math.atan2(R[1, 0], R[0, 0])
    return gamma, beta, alpha


# ---------------------------------------------------------------- the registry


def test_the_three_robots_are_registered_with_their_motor_counts() -> None:
    assert robot_names()[:3] == ("tsai_tahmasebi", "gough_stewart", "three_rps")
    cases = [
        ({"platform_radius_m": 0.1, "limb_length_m": 0.25}, TsaiTahmasebiSpec, TsaiTahmasebi),
        ({"base_radius_m": 0.25, "platform_radius_m": 0.15}, GoughStewartSpec, GoughStewart),
        ({"base_radius_m": 0.2, "platform_radius_m": 0.1}, ThreeRPSSpec, ThreeRPS),
    ]
    for (keys, spec_type, model_type), name in zip(cases, robot_names(), strict=False):
        entry, spec = read_robot(table({"model": name, **keys}))
        assert entry is robot_entry(name) and entry.name == name == spec.model
        assert isinstance(spec, spec_type)
        model = spec.build()
        assert isinstance(model, model_type)
        assert model.n_motors == spec.n_motors
        assert spec.size == pytest.approx(keys["platform_radius_m"])


def test_unknown_and_duplicate_names_are_refused() -> None:
    with pytest.raises(InvalidArgumentError, match=r"unknown robot 'scara'.*three_rps"):
        robot_entry("scara")
    with pytest.raises(ScenarioError, match="did you mean 'three_rps'"):
        read_robot(table({"model": "three_rsp"}))
    with pytest.raises(InvalidArgumentError, match="registered already"):
        register(RobotEntry("gough_stewart", robots.read_gough_stewart))
    with pytest.raises(InvalidArgumentError, match="identifier"):
        register(RobotEntry("Bad Name", robots.read_gough_stewart))


@dataclass(frozen=True)
class ToySpec:
    """The test model of ``tests/_toy_model.py`` as a registered robot."""

    radius: float
    tool_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    model: Literal["toy_legs"] = "toy_legs"
    n_motors: ClassVar[int] = 6

    def build(self) -> ToyLegs:
        return ToyLegs(radius_platform=self.radius)

    @property
    def size(self) -> float:
        return self.radius


def _read_toy(t: TomlTable) -> ToySpec:
    spec = ToySpec(t.length("platform_radius_m"))
    t.finish()
    return spec


@pytest.fixture
def toy_registered():
    entry = register(RobotEntry("toy_legs", _read_toy))
    yield entry
    del robots.registry._REGISTRY["toy_legs"]


def test_a_new_robot_is_one_registration(tmp_path: Path, toy_registered: RobotEntry) -> None:
    """A scenario names the new robot; its limits bind to its motors; a foot limit, which it
    cannot hold (no PlanarFeet), is refused naming the key."""
    text = THREE_RPS.replace('model = "three_rps"\nbase_radius_m = 0.20\n', 'model = "toy_legs"\n')
    text = text.replace("lower_m = 0.20\nupper_m = 0.36\n", "")
    text = text.replace("forward = 0.3", "forward = 0.0")
    text = text.split("[task]")[0] + (
        '[task]\nkind = "point_to_point"\n'
        "start = { position_m = [0.0, 0.0, 0.35] }\ngoal = { position_m = [0.02, 0.0, 0.36] }\n"
    )
    s = load_scenario(write(tmp_path, text))
    assert isinstance(s.robot, ToySpec) and isinstance(s.build_model(), ToyLegs)
    assert s.limits.n_axes == 6
    bad = text.replace("[margin]", "foot_speed_m_per_s = 0.3\n[margin]")
    with pytest.raises(ScenarioError, match="PlanarFeet") as info:
        load_scenario(write(tmp_path, bad, "bad.toml"))
    assert info.value.key == "limits.foot_speed_m_per_s"


# ---------------------------------------------------------------- specs


def test_general_designs_build_the_same_models_as_the_symmetric_ones() -> None:
    sym = ThreeRPS.symmetric(0.2, 0.1)
    _, spec = read_robot(
        table(
            {
                "model": "three_rps",
                "base_points_m": sym.base_points.tolist(),
                "base_axes": sym.base_axes.tolist(),
                "platform_points_m": sym.platform_points.tolist(),
            }
        )
    )
    model = spec.build()
    pose = sym.complete_pose(0.25, 0.1, -0.05)
    np.testing.assert_allclose(model.inverse_kinematics(pose), sym.inverse_kinematics(pose))
    tt = TsaiTahmasebi.symmetric(0.1, 0.25, axis_angle=math.radians(20))
    _, spec = read_robot(
        table(
            {
                "model": "tsai_tahmasebi",
                "platform_radius_m": 0.1,
                "limb_length_m": 0.25,
                "revolute_axis_angle_deg": 20,
            }
        )
    )
    np.testing.assert_allclose(spec.build().revolute_axes, tt.revolute_axes, atol=1e-15)


@pytest.mark.parametrize(
    ("keys", "key", "words"),
    [
        ({"base_radius_m": 0.2, "base_points_m": [[0, 0, 0]] * 3}, "robot.base_points_m", "both"),
        (
            {"base_radius_m": 0.2, "platform_radius_m": 0.1, "branches": [1, 1, 1]},
            "robot.branches",
            "no IK branches",
        ),
        ({"base_radius_m": 200, "platform_radius_m": 0.1}, "robot.base_radius_m", "metres"),
        (
            {
                "base_points_m": [[0.2, 0, 0], [0, 0.2, 0], [-0.2, 0, 0]],
                "base_axes": [[0, 1, 0], [1, 0, 0], [0, 2, 0]],
                "platform_points_m": [[0.1, 0, 0], [0, 0.1, 0], [-0.1, 0, 0]],
            },
            "robot.base_axes",
            "unit vector",
        ),
    ],
)
def test_bad_three_rps_geometry_names_the_key(keys: dict, key: str, words: str) -> None:
    with pytest.raises(ScenarioError, match=words) as info:
        read_robot(table({"model": "three_rps", **keys}))
    assert info.value.key.startswith(key) or info.value.key == f"robot.{key}"


# ---------------------------------------------------------------- the 3-RPS pose format


@pytest.mark.parametrize(("z", "alpha", "beta"), [(0.22, 0.0, 0.0), (0.28, 10.0, -8.0)])
def test_task_coordinates_complete_to_a_feasible_pose(z: float, alpha: float, beta: float) -> None:
    spec = ThreeRPSSpec(base_radius=0.2, platform_radius=0.1)
    pose = robots.read_three_rps_pose(spec, table({"z_m": z, "tilt_deg": [alpha, beta]}, "p"))
    P = pose.to_pose()
    model = spec.build()
    assert np.abs(model.constraint_residuals(P)).max() < 1e-12
    _, b, a = zyx_angles(P.rotation)
    assert P.position[2] == pytest.approx(z, abs=1e-15)
    assert (math.degrees(a), math.degrees(b)) == pytest.approx((alpha, beta), abs=1e-12)
    rad = robots.read_three_rps_pose(
        spec, table({"z_m": z, "tilt_rad": [math.radians(alpha), math.radians(beta)]}, "p")
    )
    np.testing.assert_allclose(rad.position, pose.position, atol=1e-15)
    # a full pose on the manifold is accepted as it is
    full = {"position_m": pose.position.tolist(), "rotvec_rad": pose.rotvec.tolist()}
    again = robots.read_three_rps_pose(spec, table(full, "p"))
    np.testing.assert_allclose(again.position, pose.position)


@pytest.mark.parametrize(
    ("pose", "key", "words"),
    [
        ({"position_m": [0.01, 0, 0.25], "rotvec_deg": [5, 0, 0]}, "p.position_m", "manifold"),
        ({"z_m": 0.25, "position_m": [0, 0, 0.25]}, "p.position_m", "once"),
        ({"z_m": 0.25, "tilt_deg": [95, 0]}, "p.tilt_deg", "90 deg"),
        ({"z_m": 0.25, "tilt_deg": [5, 0], "tilt_rad": [0, 0]}, "p.tilt_rad", "once"),
        ({"tilt_deg": [5, 0]}, "p.z_m", "missing"),
        ({"z_m": 0.25, "tilt": [5, 0]}, "p.tilt", "unknown key"),
    ],
)
def test_bad_three_rps_poses_name_the_key(pose: dict, key: str, words: str) -> None:
    spec = ThreeRPSSpec(base_radius=0.2, platform_radius=0.1)
    with pytest.raises(ScenarioError, match=words) as info:
        robots.read_three_rps_pose(spec, table(pose, "p"))
    assert info.value.key == key


def test_the_three_rps_scenario_loads_with_three_element_limits(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, THREE_RPS))
    assert isinstance(s.robot, ThreeRPSSpec)
    assert s.limits.n_axes == 3
    per_axis = THREE_RPS.replace("velocity_m_per_s = 0.2", "velocity_m_per_s = [0.2, 0.25, 0.3]")
    s3 = load_scenario(write(tmp_path, per_axis, "axes.toml"))
    np.testing.assert_allclose(s3.limits.velocity, [0.2, 0.25, 0.3])
    six = THREE_RPS.replace("velocity_m_per_s = 0.2", "velocity_m_per_s = [0.2, 0.2, 0.2] * 2")
    six = six.replace("[0.2, 0.2, 0.2] * 2", "[0.2, 0.2, 0.2, 0.2, 0.2, 0.2]")
    with pytest.raises(ScenarioError, match="3 numbers") as info:
        load_scenario(write(tmp_path, six, "six.toml"))
    assert info.value.key == "limits.velocity_m_per_s"
    fixed = THREE_RPS.split("[task]")[0] + (
        '[task]\nkind = "fixed_path"\n[task.path]\nshape = "circle"\ncenter_m = [0, 0, 0.25]\n'
        "radius_m = 0.01\n"
    )
    with pytest.raises(ScenarioError, match="motion manifold") as info:
        load_scenario(write(tmp_path, fixed, "fixed.toml"))
    assert info.value.key == "task.kind"
    check_scenario_poses(s)
