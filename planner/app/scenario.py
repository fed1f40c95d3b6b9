"""Scenario files: one TOML file per task, loaded and validated into typed dataclasses.

A scenario names a robot (model and geometry), its motor limits, the singularity margin, optional
platform bounds, the task (point to point, a waypoint tour or a fixed path), and the planner,
controller and output settings. Every physical key carries its unit in its name, SI throughout:

==========================  ==========================================================
suffix                      unit
==========================  ==========================================================
``_m``                      metre
``_m_per_s``                metre per second
``_m_per_s2``               metre per second squared
``_m_per_s3``               metre per second cubed
``_deg`` / ``_rad``         degree / radian (orientation: ``rotvec_deg`` or ``rotvec_rad``)
``_s``, ``_hz``             second, hertz
``_n``, ``_kg``, ``_kg_m2``  newton, kilogram, kilogram square metre
(none)                      dimensionless (margins, weights, counts, unit axis vectors)
==========================  ==========================================================

A minimal file::

    [scenario]
    name = "pick-and-place"

    [robot]
    model = "tsai_tahmasebi"
    platform_radius_m = 0.1
    limb_length_m = 0.25
    branches = [1, 1, 1]

    [limits]
    velocity_m_per_s = 0.5
    acceleration_m_per_s2 = 5.0

    [margin]
    inverse = 0.2
    forward = 0.05

    [task]
    kind = "point_to_point"
    start = { position_m = [0.0, 0.0, 0.20], rotvec_deg = [0, 0, 0] }
    goal = { position_m = [0.05, 0.03, 0.18], rotvec_deg = [0, 0, 15] }

The ``[robot]`` table is read by the robot registry (:mod:`planner.app.robots`): ``model`` is
one of its names (``tsai_tahmasebi``, ``gough_stewart``, ``three_rps``), the other keys are that
robot's geometry. Per-axis limits are a number or one value per motor (six, or three for a
3-RPS robot). Task poses are full poses, ``{ position_m = [...], rotvec_deg = [...] }``, except
for a 3-RPS robot (three dof), whose poses are given by their task coordinates,
``{ z_m = 0.25, tilt_deg = [alpha, beta] }`` (height of P, tilts about x and y), completed by
its constraints into a full pose (a full pose is accepted only on its motion manifold); a 3-RPS
robot takes no fixed path. Task poses are those of the tool centre point, ``[robot]
tool_offset_m`` (platform frame, default zero) from the platform's P; the loaded
:class:`Scenario` holds platform poses (:func:`planner.app.robots.platform_pose`).

Limit keys
----------
``[limits]``: ``velocity_m_per_s``, ``acceleration_m_per_s2`` (required), ``lower_m``,
``upper_m``, ``jerk_m_per_s3``; for robots whose motors drive planar feet (Tsai-Tahmasebi)
also ``foot_speed_m_per_s``, ``foot_acceleration_m_per_s2`` and ``[[limits.foot_regions]]``
(``center_m`` and ``radius_m``, or ``vertices_m``). ``[margin]``: ``inverse``, ``forward``.
``[bounds]`` (optional): ``z_min_m``, ``z_max_m``, ``tilt_max_deg``, ``spherical_cone_deg``
(robots with spherical-joint cones), ``platform_speed_max_m_per_s`` (the speed ``|v_P|`` of the
platform's reference point, :class:`~planner.limits.PlatformBounds` ``speed_max``).

Forces. ``[limits] force_n`` (a number or one per motor axis) bounds the motor forces
``|tau_j|`` (N; for the Tsai-Tahmasebi planar motors the force along each axis, for legs the
leg force), ``foot_force_n`` (per foot, planar feet only) the force ``|(tau_2i, tau_2i+1)|`` of
each foot's planar motor. They need the mass properties of the moving platform with its
payload, the optional ``[payload]`` table: ``mass_kg`` (required), ``inertia_kg_m2`` (about
the centre of mass, platform frame: a 3x3 tensor or its diagonal of 3; default 0, a point
mass), ``com_offset_m`` (the centre of mass from ``P``, platform frame; default 0),
``gravity_m_per_s2`` (base frame; default ``[0, 0, -9.81]``) and ``carriage_mass_kg`` (point
masses moving with the motor coordinates, one or one per axis; default none). A force key
without ``[payload]`` is refused, naming it. The payload reaches the fixed-path timing, the
free-path planner and the controller (``inertia=``, ``gravity=``, ``carriage_mass=``), which all
hold the force limits.

A limit the robot cannot hold at all (foot limits on a robot without planar feet, a cone on a
robot without spherical-joint cones) is refused at load, naming its key, with the limit's own
reason (:meth:`planner.limits.Limit.unsupported`); whether the planner, the fixed-path timing
and the controller lower a limit is checked when they are constructed.

Every bad file raises :class:`~planner.errors.ScenarioError` with the file, the dotted key and
what was expected: a missing key, a wrong type, a value out of range or in the wrong unit, an
unknown key (with the nearest known key as a suggestion), or a start, goal or path pose the robot
cannot reach or that already breaks its limits.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from screwkin import Pose
from screwkin.errors import ScrewkinError
from screwkin.manipulators.base import ParallelManipulator

from ..errors import PlannerError, ScenarioError
from ..limits import (
    MotorLimits,
    PlatformBounds,
    SingularityMargin,
)
from ..limits.limit_set import LimitSet
from .robots import (
    GoughStewartSpec,
    PoseSpec,
    RobotSpec,
    ThreeRPSSpec,
    TsaiTahmasebiSpec,
    read_branches,
    read_robot,
)
from .scenario_sections import (
    LIMIT_KEYS,
    capability_gap,
    read_bounds,
    read_controller,
    read_limits,
    read_margin,
    read_output,
    read_payload,
    read_planner,
    read_task,
)
from .scenario_types import (
    TRACKING_TOLERANCE_M,
    ControllerSettings,
    FixedPath,
    OutputSettings,
    PlannerSettings,
    Scenario,
    Task,
)
from .toml_table import TomlTable

__all__ = [
    "LIMIT_KEYS",
    "TRACKING_TOLERANCE_M",
    "ControllerSettings",
    "FixedPath",
    "GoughStewartSpec",
    "OutputSettings",
    "PlannerSettings",
    "PoseSpec",
    "RobotSpec",
    "Scenario",
    "Task",
    "ThreeRPSSpec",
    "TsaiTahmasebiSpec",
    "check_scenario_poses",
    "load_scenario",
    "read_branches",
    "scenarios_dir",
    "shipped_scenarios",
]

#: Environment variable that points ``screwplan`` at another folder of scenario files.
SCENARIOS_ENV = "SCREWPLAN_SCENARIOS"


# --------------------------------------------------------------------------------------------
# where the shipped scenarios live


def scenarios_dir() -> Path:
    """The folder of shipped scenario files.

    ``$SCREWPLAN_SCENARIOS`` if set; otherwise ``<repository>/scenarios`` next to the ``planner``
    package, which is where an editable install (``pip install -e .``) from the repository finds
    them.

    Raises
    ------
    ScenarioError
        When the folder does not exist (e.g. a wheel install without the repository): pass
        scenario files explicitly or set ``$SCREWPLAN_SCENARIOS``.
    """
    env = os.environ.get(SCENARIOS_ENV)
    folder = Path(env) if env else Path(__file__).resolve().parents[2] / "scenarios"
    if not folder.is_dir():
        raise ScenarioError(
            str(folder),
            "",
            f"no scenario folder here; pass scenario files explicitly or set ${SCENARIOS_ENV} "
            "to a folder of .toml scenarios",
        )
    return folder


def shipped_scenarios() -> list[Path]:
    """Every ``*.toml`` file in :func:`scenarios_dir`, sorted by name."""
    return sorted(scenarios_dir().glob("*.toml"))


# --------------------------------------------------------------------------------------------
# loading


def load_scenario(path: str | os.PathLike[str], *, check_poses: bool = True) -> Scenario:
    """Load and validate a scenario file.

    Parameters
    ----------
    path
        The ``.toml`` file.
    check_poses
        Check that the start, goal, waypoints and path poses are reachable (closed-form inverse
        kinematics) and hold the travel limits and the singularity margin. The robot's model is
        built in any case: every limit is checked against its capabilities.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Naming the file, the dotted key (e.g. ``limits.velocity_m_per_s``, ``task.goal``) and
        what was expected.
    """
    path = Path(path)
    root = TomlTable.from_file(path)
    meta = root.table("scenario", {})
    name = meta.string("name", path.stem)
    description = meta.string("description", "")
    meta.finish()

    entry, robot = read_robot(root.table("robot"))
    model = _build(path, robot)
    limits = read_limits(root.table("limits"), model)
    margin = read_margin(root.table("margin"))
    bounds_table = root.table("bounds", None)
    bounds = None if bounds_table is None else read_bounds(bounds_table)
    payload_table = root.table("payload", None)
    payload = None if payload_table is None else read_payload(payload_table, model)
    if payload is None and limits.has_force:
        key = "force_n" if limits.force is not None else "foot_force_n"
        raise ScenarioError(
            str(path),
            f"limits.{key}",
            "a motor force limit needs the mass properties of the moving platform: add a "
            "[payload] table with mass_kg (and inertia_kg_m2, com_offset_m, gravity_m_per_s2)",
        )
    _check_capabilities(path, model, limits, margin, bounds)
    task = read_task(root.table("task"), entry, robot)
    if task.kind == "fixed_path" and limits.jerk is not None:
        raise ScenarioError(
            str(path),
            "limits.jerk_m_per_s3",
            "a fixed_path task is timed to second order (velocity and acceleration), which "
            "cannot hold a jerk limit; remove the key or use kind 'point_to_point'/'waypoints'",
        )
    scenario = Scenario(
        path=path,
        name=name,
        description=description,
        robot=robot,
        limits=limits,
        margin=margin,
        bounds=bounds,
        task=task,
        planner=read_planner(root.table("planner", None)),
        controller=read_controller(root.table("controller", None)),
        output=read_output(root.table("output", None)),
        payload=payload,
    )
    root.finish()
    if check_poses:
        check_scenario_poses(scenario)
    return scenario


def _build(path: Path, robot: RobotSpec) -> ParallelManipulator:
    """The robot's model; an invalid design names the ``robot`` table."""
    try:
        return robot.build()
    except ScrewkinError as exc:
        raise ScenarioError(str(path), "robot", f"not a valid design: {exc}") from None


def _check_capabilities(
    path: Path,
    model: ParallelManipulator,
    limits: MotorLimits,
    margin: SingularityMargin,
    bounds: PlatformBounds | None,
) -> None:
    """Refuse, naming its key, every limit the model cannot hold (a missing capability)."""
    try:
        items = LimitSet.build(model, limits, margin, bounds)
    except PlannerError as exc:
        raise ScenarioError(str(path), "limits", str(exc)) from None
    for item in items:
        reason = capability_gap(item, model)
        if reason is not None:
            raise ScenarioError(str(path), LIMIT_KEYS.get(item.name, "limits"), reason)


def check_scenario_poses(scenario: Scenario) -> None:
    """Check that the task's poses are reachable and hold the limits and the margin.

    A pose at or below the base plane (:func:`_base_height`) is refused too: it is reachable
    (the mirror assembly) but not a pose of the robot as built.

    Raises
    ------
    ScenarioError
        Naming the ``robot`` table when the model cannot be built, or the pose's key
        (``task.start``, ``task.goal``, ``task.waypoints[i]``, ``task.path``) otherwise.
    """
    path = str(scenario.path)
    try:
        model = scenario.build_model()
    except ScrewkinError as exc:
        raise ScenarioError(path, "robot", f"not a valid design: {exc}") from None
    task = scenario.task
    named: list[tuple[str, Pose]] = []
    if task.path is not None:
        poses = task.path.poses(scenario.robot.size)
        named += [
            (f"task.path (s = {i / (len(poses) - 1):.3f})", poses[i]) for i in range(len(poses))
        ]
    else:
        named.append(("task.start", task.start.to_pose()))
        named += [(f"task.waypoints[{i}]", w.to_pose()) for i, w in enumerate(task.waypoints)]
        named.append(("task.goal", task.goal.to_pose()))
    floor = _base_height(scenario, model)
    for key, pose in named:
        if float(pose.position[2]) <= floor:
            raise ScenarioError(
                path,
                key,
                f"the platform is at z = {float(pose.position[2]):.4g} m, not above the base "
                f"(z = {floor:.4g} m): that assembly is the mirror image below the base plane; "
                "give positions with z above the base",
            )
        _check_pose(scenario, model, key, pose)


def _base_height(scenario: Scenario, model: Any) -> float:
    """Height of the base plane, m: the feet's plane ``z = 0`` of a Tsai-Tahmasebi robot, the
    mean height of the base joints of a Gough-Stewart one."""
    if isinstance(scenario.robot, GoughStewartSpec):
        return float(np.mean(model.base_points[:, 2]))
    return 0.0


def _check_pose(scenario: Scenario, model: Any, key: str, pose: Pose) -> None:
    path = str(scenario.path)
    try:
        limits = LimitSet.build(
            model, scenario.limits, scenario.margin, scenario.bounds, dynamics=scenario.payload
        )
        broken = limits.pose_violations(pose)
    except ScrewkinError as exc:
        raise ScenarioError(path, key, f"the robot cannot reach this pose: {exc}") from None
    except PlannerError as exc:
        raise ScenarioError(path, "limits", str(exc)) from None
    if broken:
        raise ScenarioError(
            path, key, "the pose breaks the robot's limits: " + "; ".join(map(str, broken))
        )
