"""The readers of a scenario file's tables (``[limits]``, ``[payload]``, ``[margin]``,
``[bounds]``, ``[task]``, ``[planner]``, ``[controller]``, ``[output]``): each checks its
table's keys, types, units and ranges and returns its typed value (the dataclasses of
:mod:`planner.app.scenario_types`, the limits of :mod:`planner.limits`). The file format is
described in :mod:`planner.app.scenario`.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import replace
from typing import Any

import numpy as np

from screwkin import PlatformInertia
from screwkin.dynamics import GRAVITY
from screwkin.errors import ScrewkinError
from screwkin.manipulators.base import ParallelManipulator, PlanarFeet
from screwkin.pose import exp_so3, log_so3

from ..errors import InvalidLimitsError
from ..limits import (
    FootDisk,
    FootPolygon,
    MotorLimits,
    PlatformBounds,
    SingularityMargin,
)
from ..limits.base import Limit
from ..limits.feet import FootAcceleration, FootRegions, FootSpeed
from ..limits.force import Dynamics, FootForce
from ..sizes import MAX_KNOTS, MAX_RATE_HZ
from .robots import (
    PoseSpec,
    RobotEntry,
    RobotSpec,
    read_full_pose,
    read_rotvec,
)
from .scenario_types import (
    ControllerSettings,
    FixedPath,
    OutputSettings,
    PlannerSettings,
    Task,
)
from .toml_table import MISSING, Interval, TomlTable, in_unit

__all__ = [
    "LIMIT_KEYS",
    "MAX_DURATION_S",
    "MAX_PATH_SAMPLES",
    "MAX_SETTLE_S",
    "capability_gap",
    "read_bounds",
    "read_controller",
    "read_limits",
    "read_margin",
    "read_output",
    "read_payload",
    "read_planner",
    "read_task",
]

_OBJECTIVES = ("time", "effort", "margin")
_TASK_KINDS = ("point_to_point", "waypoints", "fixed_path")
_SOLVERS = (
    "active-set",
    "osqp",
    "daqp",
    "proxqp",
    "quadprog",
    "clarabel",
    "highs",
    "piqp",
    "cvxopt",
)
#: The Python module each QP solver needs (checked at load, without importing it).
_SOLVER_MODULES = {"proxqp": "proxsuite", "highs": "highspy"}
#: Upper bounds of the size keys (they set array and problem sizes; see :mod:`planner.sizes`).
MAX_PATH_SAMPLES = 5000
MAX_DURATION_S = 3600.0
MAX_SETTLE_S = 60.0

#: The scenario key of each limit family (the label stem), for messages naming the key.
LIMIT_KEYS = {
    "travel": "limits.lower_m",
    "velocity": "limits.velocity_m_per_s",
    "acceleration": "limits.acceleration_m_per_s2",
    "jerk": "limits.jerk_m_per_s3",
    "foot_speed": "limits.foot_speed_m_per_s",
    "foot_acceleration": "limits.foot_acceleration_m_per_s2",
    "foot_region": "limits.foot_regions",
    "inverse_margin": "margin.inverse",
    "forward_margin": "margin.forward",
    "height": "bounds.z_min_m",
    "tilt": "bounds.tilt_max_deg",
    "cone": "bounds.spherical_cone_deg",
    "platform_speed": "bounds.platform_speed_max_m_per_s",
    "force": "limits.force_n",
    "foot_force": "limits.foot_force_n",
}


def capability_gap(item: Limit, model: ParallelManipulator) -> str | None:
    """Why ``model`` cannot hold ``item`` in any formulation (a missing capability), or ``None``.

    The reason is the limit's own (:meth:`Limit.unsupported`, whose capability check comes
    before, and does not depend on, the formulation); whether the planner, the fixed-path timing
    and the controller lower a limit the model can hold is checked by them at construction.
    """
    if all(isinstance(model, p) for p in item.requires):
        return None
    return item.unsupported(model, "plan")


def _length(t: TomlTable, key: str, default: Any = MISSING) -> Any:
    return t.length(key, default)


def read_limits(t: TomlTable, model: ParallelManipulator) -> MotorLimits:
    """The ``[limits]`` table for ``model``: per-axis arrays of ``model.n_motors`` entries,
    per-foot ones of ``model.n_feet`` (only for robots with planar feet)."""
    n_motors = int(model.n_motors)
    n_feet = int(model.n_feet) if isinstance(model, PlanarFeet) else None

    def per_axis(key: str, unit: str, default: Any = MISSING, positive: bool = True) -> Any:
        v = t.array(key, (n_motors,), default, unit=unit, scalar_ok=True)
        if v is None or v is default:
            return v
        if positive and np.any(np.asarray(v) <= 0):
            raise t.error(key, f"must be positive{in_unit(unit)}, got {v}")
        return v

    def per_foot(key: str, unit: str) -> Any:
        v = t.array(key, (n_feet or 3,), None, unit=unit, scalar_ok=True)
        if v is not None and np.any(np.asarray(v) <= 0):
            raise t.error(key, f"must be positive{in_unit(unit)}, got {v}")
        return v

    kwargs = dict(
        velocity=per_axis("velocity_m_per_s", "m/s"),
        acceleration=per_axis("acceleration_m_per_s2", "m/s^2"),
        lower=per_axis("lower_m", "m", -np.inf, positive=False),
        upper=per_axis("upper_m", "m", np.inf, positive=False),
        jerk=per_axis("jerk_m_per_s3", "m/s^3", None),
        foot_speed=per_foot("foot_speed_m_per_s", "m/s"),
        foot_acceleration=per_foot("foot_acceleration_m_per_s2", "m/s^2"),
        force=per_axis("force_n", "N", None),
        foot_force=per_foot("foot_force_n", "N"),
    )
    regions: list[FootDisk | FootPolygon] = []
    region_tables = t.tables("foot_regions")
    for r in region_tables:
        if r.has("vertices_m"):
            v = r.raw("vertices_m")
            if not (isinstance(v, list) and len(v) >= 3):
                raise r.error("vertices_m", "expected a list of at least 3 [x, y] vertices in m")
            verts = r.array("vertices_m", (len(v), 2), unit="m")
            try:
                regions.append(FootPolygon(verts))
            except InvalidLimitsError as exc:
                raise r.error("vertices_m", str(exc)) from None
        else:
            r.known.add("vertices_m")
            center = r.array("center_m", (2,), unit="m")
            radius = _length(r, "radius_m")
            regions.append(FootDisk((float(center[0]), float(center[1])), radius))
        r.finish()
    feet: list[tuple[str, Limit]] = []
    if kwargs["foot_speed"] is not None:
        feet.append(("foot_speed_m_per_s", FootSpeed(np.atleast_1d(kwargs["foot_speed"]))))
    if kwargs["foot_acceleration"] is not None:
        bound = np.atleast_1d(kwargs["foot_acceleration"])
        feet.append(("foot_acceleration_m_per_s2", FootAcceleration(bound)))
    if kwargs["foot_force"] is not None:
        feet.append(("foot_force_n", FootForce(np.atleast_1d(kwargs["foot_force"]))))
    if regions:
        feet.append(("foot_regions", FootRegions(tuple(regions))))
    for key, item in feet:
        reason = capability_gap(item, model)
        if reason is not None:
            raise t.error(key, reason)
    if region_tables and len(region_tables) != n_feet:
        raise t.error(
            "foot_regions", f"expected one region per foot ({n_feet}), got {len(regions)}"
        )
    if regions:
        kwargs["foot_regions"] = tuple(regions)
    t.finish()
    try:
        return MotorLimits(**kwargs, n_axes=n_motors)
    except InvalidLimitsError as exc:
        key = {"lower/upper": "lower_m"}.get(exc.name, exc.name)
        raise t.error(key, str(exc)) from None


def read_payload(t: TomlTable, model: ParallelManipulator) -> Dynamics:
    """The ``[payload]`` table: the moving platform's mass properties and gravity."""
    mass = t.number("mass_kg", low=0.0, low_open=True, high=1e5, unit="kg")
    raw = t.raw("inertia_kg_m2", None)
    if raw is None:
        inertia = np.zeros((3, 3))
    elif isinstance(raw, list) and raw and all(isinstance(r, list) for r in raw):
        inertia = t.array("inertia_kg_m2", (3, 3), unit="kg m^2")
    else:
        inertia = np.diag(t.array("inertia_kg_m2", (3,), unit="kg m^2"))
    com = t.array("com_offset_m", (3,), np.zeros(3), unit="m")
    gravity = t.array("gravity_m_per_s2", (3,), np.asarray(GRAVITY), unit="m/s^2")
    n = int(model.n_motors)
    carriage = t.array("carriage_mass_kg", (n,), None, unit="kg", scalar_ok=True)
    if carriage is not None and np.any(np.asarray(carriage) < 0):
        raise t.error("carriage_mass_kg", f"must be >= 0 kg, got {carriage}")
    t.finish()
    try:
        body = PlatformInertia.from_com(mass, inertia, com)
    except ScrewkinError as exc:
        raise t.error("inertia_kg_m2", str(exc)) from None
    return Dynamics(body, gravity, carriage)


def read_margin(t: TomlTable) -> SingularityMargin:
    unit_interval: Interval = {"low": 0.0, "high": 1.0, "high_open": True}
    inverse = t.number("inverse", **unit_interval)
    forward = t.number("forward", **unit_interval)
    t.finish()
    return SingularityMargin(inverse=inverse, forward=forward)


def read_bounds(t: TomlTable) -> PlatformBounds:
    z_min = t.number("z_min_m", -math.inf, unit="m")
    z_max = t.number("z_max_m", math.inf, unit="m")
    if z_min >= z_max:
        raise t.error("z_max_m", f"must be above z_min_m ({z_min:g} m), got {z_max:g} m")
    tilt = t.number("tilt_max_deg", 180.0, low=0.0, low_open=True, high=180.0, unit="deg")
    cone = t.number("spherical_cone_deg", None, low=0.0, low_open=True, high=180.0, unit="deg")
    speed = t.number(
        "platform_speed_max_m_per_s", None, low=0.0, low_open=True, high=1e3, unit="m/s"
    )
    t.finish()
    return PlatformBounds(
        z_min=z_min,
        z_max=z_max,
        tilt_max=math.radians(tilt),
        spherical_cone=None if cone is None else math.radians(cone),
        speed_max=speed,
    )


def _fixed_path(t: TomlTable) -> FixedPath:
    shape = t.string("shape", choices=("circle", "polyline"))
    samples = t.integer("samples", 100, low=10, high=MAX_PATH_SAMPLES)
    if shape == "circle":
        center = t.array("center_m", (3,), unit="m")
        radius = _length(t, "radius_m")
        rotvec = read_rotvec(t, required=False)
        start = t.number("start_angle_deg", 0.0, unit="deg")
        sweep = t.number("sweep_deg", 360.0, unit="deg")
        if sweep == 0:
            raise t.error("sweep_deg", "must not be zero")
        t.known.add("vertices")
        t.finish()
        return FixedPath(
            shape="circle",
            samples=samples,
            center=center,
            radius=radius,
            rotvec=np.zeros(3) if rotvec is None else rotvec,
            start_angle=math.radians(start),
            sweep=math.radians(sweep),
        )
    vertices = tuple(read_full_pose(None, v) for v in t.tables("vertices"))
    if len(vertices) < 2:
        raise t.error("vertices", f"a polyline needs at least 2 vertex poses, got {len(vertices)}")
    for i in range(len(vertices) - 1):
        if _coincide(vertices[i], vertices[i + 1]):
            raise t.error(f"vertices[{i + 1}]", "repeats the previous vertex")
    t.known.update(("center_m", "radius_m", "rotvec_deg", "start_angle_deg", "sweep_deg"))
    t.finish()
    return FixedPath(shape="polyline", samples=samples, vertices=vertices)


def _coincide(a: PoseSpec, b: PoseSpec) -> bool:
    """True when two poses are the same (positions and rotation matrices equal to ``allclose``)."""
    return np.allclose(a.position, b.position) and np.allclose(exp_so3(a.rotvec), exp_so3(b.rotvec))


def read_task(t: TomlTable, entry: RobotEntry, robot: RobotSpec) -> Task:
    kind = t.string("kind", choices=_TASK_KINDS)
    if kind == "fixed_path" and not entry.fixed_paths:
        raise t.error(
            "kind",
            f"a {entry.name} robot cannot follow a fixed path given in pose space (its poses "
            "leave the robot's motion manifold between vertices); use 'point_to_point' or "
            "'waypoints'",
        )
    if kind == "fixed_path":
        path = replace(_fixed_path(t.table("path")), tool_offset=robot.tool_offset)
        for key in ("start", "goal", "waypoints"):
            if t.has(key):
                raise t.error(key, "kind 'fixed_path' takes its poses from [task.path]; remove it")
        t.finish()
        first = path.poses(samples=path.samples)
        spec = [PoseSpec(first.position[i], log_so3(first.rotation[i])) for i in (0, -1)]
        return Task(kind=kind, start=spec[0], goal=spec[1], path=path)
    start = entry.read_pose(robot, t.table("start"))
    goal = entry.read_pose(robot, t.table("goal"))
    waypoints = tuple(entry.read_pose(robot, w) for w in t.tables("waypoints"))
    if kind == "waypoints" and not waypoints:
        raise t.error("waypoints", "kind 'waypoints' needs at least one [[task.waypoints]] pose")
    if kind == "point_to_point" and waypoints:
        raise t.error("waypoints", "kind 'point_to_point' takes no waypoints; use 'waypoints'")
    if t.has("path"):
        raise t.error("path", f"kind {kind!r} takes no fixed path; use kind 'fixed_path'")
    names = ["start", *(f"waypoints[{i}]" for i in range(len(waypoints))), "goal"]
    poses = (start, *waypoints, goal)
    for i in range(1, len(poses)):
        if _coincide(poses[i - 1], poses[i]):
            raise t.error(
                names[i],
                f"repeats the previous pose (task.{names[i - 1]}): there is nothing to plan "
                "between them; move or drop it",
            )
    t.finish()
    return Task(kind=kind, start=start, goal=goal, waypoints=waypoints)


def _boolean(t: TomlTable, key: str, default: bool) -> bool:
    value = t.raw(key, default)
    if not isinstance(value, bool):
        raise t.error(key, f"expected true or false, got {value!r}")
    return value


def read_planner(t: TomlTable | None) -> PlannerSettings:
    if t is None:
        return PlannerSettings()
    d = PlannerSettings()
    s = PlannerSettings(
        knots=t.integer("knots", d.knots, low=4, high=MAX_KNOTS),
        objective=t.string("objective", d.objective, choices=_OBJECTIVES),
        duration=t.number(
            "duration_s", None, low=0.0, low_open=True, high=MAX_DURATION_S, unit="s"
        ),
        effort_weight=t.number("effort_weight", d.effort_weight, low=0.0),
        margin_weight=t.number("margin_weight", d.margin_weight, low=0.0),
        smooth_ends=_boolean(t, "smooth_ends", d.smooth_ends),
    )
    if s.objective != "time" and s.duration is None:
        raise t.error("duration_s", f"objective {s.objective!r} needs a fixed duration in s")
    t.finish()
    return s


def read_controller(t: TomlTable | None) -> ControllerSettings:
    if t is None:
        return ControllerSettings()
    d = ControllerSettings()
    positive: Interval = {"low": 0.0, "low_open": True}
    nonneg: Interval = {"low": 0.0}
    s = ControllerSettings(
        rate=t.number("rate_hz", d.rate, low=0.0, low_open=True, high=MAX_RATE_HZ, unit="Hz"),
        solver=_solver(t, d.solver),
        position_gain=t.number("position_gain_per_s", d.position_gain, unit="1/s", **positive),
        orientation_gain=t.number(
            "orientation_gain_per_s", d.orientation_gain, unit="1/s", **positive
        ),
        barrier_gain=t.number("barrier_gain_per_s", d.barrier_gain, unit="1/s", **positive),
        motor_lag=t.number("motor_lag_s", d.motor_lag, unit="s", **nonneg),
        noise_position=t.number("noise_position_m", d.noise_position, unit="m", **nonneg),
        noise_orientation=t.number(
            "noise_orientation_rad", d.noise_orientation, unit="rad", **nonneg
        ),
        settle=t.number("settle_s", d.settle, low=0.0, high=MAX_SETTLE_S, unit="s"),
        seed=t.integer("seed", d.seed, low=0, high=2**63 - 1),
        tracking_tolerance=t.number(
            "tracking_tolerance_m",
            d.tracking_tolerance,
            low=0.0,
            low_open=True,
            high=1.0,
            unit="m",
        ),
    )
    t.finish()
    return s


def _solver(t: TomlTable, default: str) -> str:
    """``controller.solver``: a known name whose Python package is installed (checked with
    ``importlib.util.find_spec``, without the import)."""
    name = t.string("solver", default, choices=_SOLVERS)
    if name == "active-set":  # the controller's own, compiled with the package
        return name
    module = _SOLVER_MODULES.get(name, name)
    if importlib.util.find_spec(module) is None:
        raise t.error(
            "solver",
            f"QP solver {name!r} is not installed (no Python module {module!r}); install it "
            "(e.g. pip install qpsolvers[" + name + "]) or use 'osqp'",
        )
    return name


def read_output(t: TomlTable | None) -> OutputSettings:
    if t is None:
        return OutputSettings()
    s = OutputSettings(
        sample_rate=t.number(
            "sample_rate_hz",
            OutputSettings.sample_rate,
            low=0,
            low_open=True,
            high=MAX_RATE_HZ,
            unit="Hz",
        )
    )
    t.finish()
    return s
