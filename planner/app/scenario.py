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

import importlib.util
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from screwkin import PlatformInertia, Pose
from screwkin.dynamics import GRAVITY
from screwkin.errors import ScrewkinError
from screwkin.manipulators.base import ParallelManipulator, PlanarFeet
from screwkin.pose import exp_so3, log_so3

from ..errors import InvalidArgumentError, InvalidLimitsError, PlannerError, ScenarioError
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
from ..limits.limit_set import LimitSet
from ..sizes import MAX_KNOTS, MAX_RATE_HZ
from .robots import (
    GoughStewartSpec,
    PoseSpec,
    RobotEntry,
    RobotSpec,
    ThreeRPSSpec,
    TsaiTahmasebiSpec,
    read_branches,
    read_full_pose,
    read_robot,
    read_rotvec,
)
from .toml_table import MISSING, Interval, TomlTable, in_unit

__all__ = [
    "LIMIT_KEYS",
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
#: Default of ``[controller] tracking_tolerance_m``: the largest closed-loop position error
#: ``track`` accepts before it exits 1 (1 cm; the shipped scenarios track to about 1 mm).
TRACKING_TOLERANCE_M = 0.01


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
# typed results


@dataclass(frozen=True)
class FixedPath:
    """A fixed platform path, timed by the time-optimal path parametrisation.

    ``shape = "circle"``: the platform centroid runs on a horizontal circle (``center``,
    ``radius``, from ``start_angle`` over ``sweep``, rad) at a constant orientation ``rotvec``.
    ``shape = "polyline"``: geodesic segments between ``vertices`` (positions linear,
    orientations along ``exp(s log(R_1 R_0^T)) R_0``), parametrised by the length
    ``|dp| + size * |dtheta|``.

    ``samples`` poses at uniform ``s`` in ``[0, 1]`` are handed to the planner. The path is
    that of the tool centre point, ``tool_offset`` (m, platform frame) from P; :meth:`poses`
    gives the platform's poses, ``p_P = p_T - R tool_offset``.
    """

    shape: Literal["circle", "polyline"]
    samples: int
    center: np.ndarray | None = None
    radius: float | None = None
    rotvec: np.ndarray | None = None
    start_angle: float = 0.0
    sweep: float = 2 * math.pi
    vertices: tuple[PoseSpec, ...] = ()
    tool_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def poses(self, size: float = 0.1, samples: int | None = None) -> Pose:
        """``samples`` platform poses at uniform ``s`` in ``[0, 1]``, a batched :class:`Pose`.

        ``size`` (m) weighs rotation against translation in a polyline's length.
        """
        n = samples or self.samples
        s = np.linspace(0.0, 1.0, n)
        if self.shape == "circle":
            if self.center is None or self.radius is None or self.rotvec is None:
                raise InvalidArgumentError("path", "a circle needs its center, radius and rotvec")
            th = self.start_angle + s * self.sweep
            p = self.center + self.radius * np.stack([np.cos(th), np.sin(th), 0 * th], axis=1)
            R = np.broadcast_to(exp_so3(self.rotvec), (n, 3, 3)).copy()
            return Pose(p - R @ self.tool_offset, R)
        P = np.array([v.position for v in self.vertices])
        Rs = exp_so3(np.array([v.rotvec for v in self.vertices]))
        rel = log_so3(Rs[1:] @ np.swapaxes(Rs[:-1], -1, -2))
        seg = np.linalg.norm(np.diff(P, axis=0), axis=1) + size * np.linalg.norm(rel, axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)]) / seg.sum()
        k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        u = (s - cum[k]) / (cum[k + 1] - cum[k])
        p = P[k] + u[:, None] * (P[k + 1] - P[k])
        R = exp_so3(u[:, None] * rel[k]) @ Rs[k]
        return Pose(p - R @ self.tool_offset, R)


@dataclass(frozen=True)
class Task:
    """What the platform has to do.

    Attributes
    ----------
    kind
        ``"point_to_point"``, ``"waypoints"`` (through ``waypoints`` in order, timing free) or
        ``"fixed_path"`` (along ``path``).
    start, goal
        End poses (for a fixed path: its first and last pose).
    waypoints
        Intermediate poses for ``"waypoints"``.
    path
        The fixed path, for ``"fixed_path"``.
    """

    kind: Literal["point_to_point", "waypoints", "fixed_path"]
    start: PoseSpec
    goal: PoseSpec
    waypoints: tuple[PoseSpec, ...] = ()
    path: FixedPath | None = None


@dataclass(frozen=True)
class PlannerSettings:
    """Settings of the free-path optimiser (:func:`planner.trajopt.plan.plan_trajectory`).

    ``knots``: knots of the first grid; ``objective``: the main term, ``"time"``, ``"effort"``
    or ``"margin"`` (weight 1); ``effort_weight`` and ``margin_weight``: extra weights of the
    effort and margin terms (dimensionless, >= 0); ``duration``: a fixed duration (s), required
    when the objective has no time term; ``smooth_ends``: zero platform twist rate at start and
    goal, so the motor accelerations ramp from and to zero instead of stepping there (TOML key
    ``smooth_ends``, a boolean).
    """

    knots: int = 30
    objective: str = "time"
    duration: float | None = None
    effort_weight: float = 0.0
    margin_weight: float = 0.0
    smooth_ends: bool = False

    def weights(self) -> dict[str, float]:
        """The objective as the planner's weight mapping."""
        w = {"time": 0.0, "effort": self.effort_weight, "margin": self.margin_weight}
        w[self.objective] = w[self.objective] + 1.0
        return {k: v for k, v in w.items() if v > 0}


@dataclass(frozen=True)
class ControllerSettings:
    """Settings of the resolved-rate controller and its closed-loop simulation.

    ``rate``: control rate (Hz, ``dt = 1 / rate``); ``solver``: ``"active-set"`` (the
    default: the controller's own compiled solver), ``"osqp"``, ``"daqp"`` or another
    qpsolvers backend name;
    ``position_gain`` and ``orientation_gain`` (1/s); ``barrier_gain`` (1/s): ``None`` (default)
    for the controller's adaptive barrier, or a fixed rate, ``dm/dt >= -barrier_gain (m - m_min)``;
    ``motor_lag`` (s, 0 for none);
    ``noise_position`` (m) and ``noise_orientation`` (rad): standard deviations of the measurement
    noise; ``settle``: extra time simulated after the trajectory ends (s); ``seed`` of the noise;
    ``tracking_tolerance`` (m): the largest position tracking error ``screwplan track`` accepts
    (exit code 1 above it).
    """

    rate: float = 500.0
    solver: str = "active-set"
    position_gain: float = 20.0
    orientation_gain: float = 20.0
    barrier_gain: float | None = None
    motor_lag: float = 0.0
    noise_position: float = 0.0
    noise_orientation: float = 0.0
    settle: float = 0.2
    seed: int = 0
    tracking_tolerance: float = TRACKING_TOLERANCE_M


@dataclass(frozen=True)
class OutputSettings:
    """``sample_rate``: rate of the exported motor setpoints (CSV, NPZ), Hz."""

    sample_rate: float = 200.0


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes
    ----------
    path
        The file it was loaded from.
    name, description
        Short name (default: the file stem) and one-line description.
    robot
        The robot's spec from the registry (:mod:`planner.app.robots`): its geometry,
        ``n_motors`` and ``build()``.
    limits, margin, bounds
        Motor limits, singularity margin and optional platform bounds, as the planner takes them.
    task, planner, controller, output
        The task and the settings.
    payload
        The ``[payload]`` table as the planners' force-limit context
        (:class:`~planner.limits.force.Dynamics`: inertia, gravity, carriage masses), or
        ``None``.
    """

    path: Path
    name: str
    description: str
    robot: RobotSpec
    limits: MotorLimits
    margin: SingularityMargin
    bounds: PlatformBounds | None
    task: Task
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    output: OutputSettings = field(default_factory=OutputSettings)
    payload: Dynamics | None = None

    def build_model(self) -> ParallelManipulator:
        """The robot model (built fresh on each call)."""
        return self.robot.build()

    def quick(self, knots: int = 12) -> Scenario:
        """A cheaper copy for smoke tests: fewer knots and at most 60 path samples.

        The planner gets ``knots`` knots, but at least 6 per phase of a waypoint tour (fewer
        cannot hold the limits between knots), and never more than the file asks for.
        """
        task = self.task
        if task.path is not None:
            task = replace(task, path=replace(task.path, samples=min(task.path.samples, 60)))
        wanted = max(knots, 6 * (len(task.waypoints) + 1) + 1)
        planner = replace(self.planner, knots=min(self.planner.knots, wanted))
        return replace(self, task=task, planner=planner)


# --------------------------------------------------------------------------------------------
# sections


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


def _capability_gap(item: Limit, model: ParallelManipulator) -> str | None:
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


def _limits(t: TomlTable, model: ParallelManipulator) -> MotorLimits:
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
        reason = _capability_gap(item, model)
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


def _payload(t: TomlTable, model: ParallelManipulator) -> Dynamics:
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


def _margin(t: TomlTable) -> SingularityMargin:
    unit_interval: Interval = {"low": 0.0, "high": 1.0, "high_open": True}
    inverse = t.number("inverse", **unit_interval)
    forward = t.number("forward", **unit_interval)
    t.finish()
    return SingularityMargin(inverse=inverse, forward=forward)


def _bounds(t: TomlTable) -> PlatformBounds:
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


def _task(t: TomlTable, entry: RobotEntry, robot: RobotSpec) -> Task:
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


def _planner(t: TomlTable | None) -> PlannerSettings:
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


def _controller(t: TomlTable | None) -> ControllerSettings:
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


def _output(t: TomlTable | None) -> OutputSettings:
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
    limits = _limits(root.table("limits"), model)
    margin = _margin(root.table("margin"))
    bounds_table = root.table("bounds", None)
    bounds = None if bounds_table is None else _bounds(bounds_table)
    payload_table = root.table("payload", None)
    payload = None if payload_table is None else _payload(payload_table, model)
    if payload is None and limits.has_force:
        key = "force_n" if limits.force is not None else "foot_force_n"
        raise ScenarioError(
            str(path),
            f"limits.{key}",
            "a motor force limit needs the mass properties of the moving platform: add a "
            "[payload] table with mass_kg (and inertia_kg_m2, com_offset_m, gravity_m_per_s2)",
        )
    _check_capabilities(path, model, limits, margin, bounds)
    task = _task(root.table("task"), entry, robot)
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
        planner=_planner(root.table("planner", None)),
        controller=_controller(root.table("controller", None)),
        output=_output(root.table("output", None)),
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
        reason = _capability_gap(item, model)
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
