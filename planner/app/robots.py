"""The robot registry of scenario files: name -> spec -> model.

A scenario's ``[robot]`` table names a model (``model = "tsai_tahmasebi"``); the registry maps
the name to a :class:`RobotEntry`, which reads the rest of the table into a typed *spec* (a
frozen dataclass of SI values, read from unit-suffixed keys) and reads the task's poses in the
robot's pose format. The spec knows its number of motors (:attr:`RobotSpec.n_motors`), a length
scale (:attr:`RobotSpec.size`) and builds the model (:meth:`RobotSpec.build`).

==================  ===========================================================================
``model``           ``[robot]`` keys
==================  ===========================================================================
``tsai_tahmasebi``  symmetric: ``platform_radius_m``, ``limb_length_m``,
                    ``revolute_axis_angle_deg`` (default 0, tangential axes); general:
                    ``platform_points_m`` (3 x 3), ``revolute_axes`` (3 unit vectors),
                    ``limb_lengths_m`` (3), ``characteristic_length_m``; both: ``branches``
                    (three of +1/-1, default all +1)
``gough_stewart``   symmetric: ``base_radius_m``, ``platform_radius_m``,
                    ``base_half_angle_deg``, ``platform_half_angle_deg`` (default 10); general:
                    ``base_points_m``, ``platform_points_m`` (6 x 3 each)
``three_rps``       symmetric: ``base_radius_m``, ``platform_radius_m``; general:
                    ``base_points_m``, ``platform_points_m`` (3 x 3 each), ``base_axes`` (3 unit
                    revolute axes), ``characteristic_length_m``
(every model)       ``tool_offset_m`` (3, platform frame, default zero): the tool centre point T
==================  ===========================================================================

Tool centre point
-----------------
Task poses (start, goal, waypoints, fixed paths) are poses of the tool frame: the platform frame
moved to the tool centre point T, ``p_T = p_P + R o`` with ``o = tool_offset_m``, same
orientation. They are converted to platform poses at load, ``pose_P = pose_T (I, -o)``:
``p_P = p_T - R o`` (:func:`platform_pose`); everything after the loader (planner, controller,
exports, maps) works on platform poses of P.

Poses
-----
Six-dof robots take a full pose: ``{ position_m = [x, y, z], rotvec_deg = [rx, ry, rz] }``
(or ``rotvec_rad``). A 3-RPS robot has three dof, so a pose is given by its task coordinates,
``{ z_m = 0.25, tilt_deg = [alpha, beta] }`` (or ``tilt_rad``): the height of P and the tilts
about x and y in ``R = R_z(gamma) R_y(beta) R_x(alpha)``; the parasitic ``(x, y, gamma)`` follow
from the three revolute constraints (:meth:`~screwkin.manipulators.ThreeRPS.complete_pose`). A
full pose is also accepted for a 3-RPS robot when it lies on the motion manifold (constraint
residuals at most ``CONSTRAINT_TOL``, 1 nm, e.g. written out by a program); otherwise it is
refused with the miss. Fixed paths (``kind = "fixed_path"``) are poses interpolated in the
six-dimensional pose space, which leave a 3-RPS robot's motion manifold: they are refused for it.

Adding a robot: its model module in :mod:`screwkin.manipulators`, a spec and a reader here and
one :func:`register` call, and its tests.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import Field, dataclass, field, replace
from typing import Any, ClassVar, Literal, Protocol, TypeVar

import numpy as np

from screwkin import Pose
from screwkin.errors import ScrewkinError
from screwkin.manipulators import GoughStewart, ThreeRPS, TsaiTahmasebi
from screwkin.manipulators.base import ParallelManipulator
from screwkin.manipulators.three_rps.geometry import CONSTRAINT_TOL
from screwkin.pose import log_so3

from ..errors import InvalidArgumentError, ScenarioError
from .grid_poses import six_dof_grid, three_rps_grid
from .toml_table import MAX_LENGTH_M, Interval, TomlTable, type_name

__all__ = [
    "GoughStewartSpec",
    "MapExtent",
    "PoseSpec",
    "RobotEntry",
    "RobotSpec",
    "ThreeRPSSpec",
    "TsaiTahmasebiSpec",
    "platform_pose",
    "read_branches",
    "read_full_pose",
    "read_robot",
    "read_rotvec",
    "read_tool_offset",
    "register",
    "robot_entry",
    "robot_names",
]


# --------------------------------------------------------------------------------------------
# poses


@dataclass(frozen=True)
class PoseSpec:
    """A platform pose from a scenario file.

    Attributes
    ----------
    position
        Position of the platform's reference point P in the base frame, m, ``(3,)``.
    rotvec
        Orientation as a rotation vector (axis times angle), rad, ``(3,)``.
    """

    position: np.ndarray
    rotvec: np.ndarray

    def __post_init__(self) -> None:
        """Store both as read-only float64 copies, so a spec validated once cannot change.

        Raises
        ------
        InvalidArgumentError
            When either is not three finite real numbers.
        """
        for name in ("position", "rotvec"):
            value = getattr(self, name)
            try:
                if np.iscomplexobj(value):
                    raise TypeError("complex")
                arr = np.array(value, dtype=float)
            except (TypeError, ValueError) as exc:
                raise InvalidArgumentError(
                    f"PoseSpec.{name}", f"must be three real numbers, got {value!r}"
                ) from exc
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise InvalidArgumentError(
                    f"PoseSpec.{name}", f"must be three finite numbers, got {value!r}"
                )
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def to_pose(self) -> Pose:
        """The :class:`~screwkin.Pose`."""
        return Pose.from_rotvec(self.position, self.rotvec)


def platform_pose(tool: PoseSpec, offset: np.ndarray) -> PoseSpec:
    """The platform pose of a tool pose: ``p_P = p_T - R o``, same orientation (``o`` in the
    platform frame, m)."""
    if not np.any(offset):
        return tool
    R = Pose.from_rotvec(tool.position, tool.rotvec).rotation
    return PoseSpec(tool.position - R @ offset, tool.rotvec)


def read_tool_offset(t: TomlTable) -> np.ndarray:
    """``tool_offset_m`` of the ``[robot]`` table: the tool centre point in the platform frame,
    m, ``(3,)`` (default zero)."""
    offset = np.asarray(t.array("tool_offset_m", (3,), np.zeros(3), unit="m"), dtype=float)
    if np.abs(offset).max() > MAX_LENGTH_M:
        raise t.error("tool_offset_m", "lengths are in metres; this looks like millimetres")
    return offset


def read_rotvec(t: TomlTable, *, required: bool = True) -> np.ndarray | None:
    """``rotvec_deg`` or ``rotvec_rad`` (one of them) in rad, angle at most 180 deg."""
    has_deg, has_rad = t.has("rotvec_deg"), t.has("rotvec_rad")
    if has_deg and has_rad:
        raise t.error("rotvec_rad", "give the orientation once: rotvec_deg or rotvec_rad")
    if not (has_deg or has_rad):
        if required:
            raise t.error("rotvec_deg", "missing required key (or rotvec_rad)")
        return None
    if has_deg:
        r = t.array("rotvec_deg", (3,), unit="deg")
        if np.linalg.norm(r) > 180.0 + 1e-9:
            raise t.error("rotvec_deg", f"rotation angle |rotvec| must be <= 180 deg, got {r}")
        return np.radians(r)
    r = t.array("rotvec_rad", (3,), unit="rad")
    if np.linalg.norm(r) > math.pi + 1e-9:
        raise t.error(
            "rotvec_rad",
            f"rotation angle |rotvec| must be <= pi rad, got {np.linalg.norm(r):.4g} "
            "(degrees? use rotvec_deg)",
        )
    return r


def _full_pose(t: TomlTable) -> PoseSpec:
    position = t.array("position_m", (3,), unit="m")
    if np.abs(position).max() > MAX_LENGTH_M:
        raise t.error("position_m", "lengths are in metres; this looks like millimetres")
    rotvec = read_rotvec(t, required=False)
    return PoseSpec(position, np.zeros(3) if rotvec is None else rotvec)


def read_full_pose(spec: RobotSpec | None, t: TomlTable) -> PoseSpec:
    """``{ position_m = [...], rotvec_deg = [...] }`` (orientation optional, default level).

    With a ``spec``, the pose read is the tool's and the platform pose is returned
    (:func:`platform_pose`); without one (fixed-path vertices) the tool pose itself.
    """
    pose = _full_pose(t)
    t.finish()
    return pose if spec is None else platform_pose(pose, spec.tool_offset)


# --------------------------------------------------------------------------------------------
# the contract


class RobotSpec(Protocol):
    """What the scenario layer needs of a robot spec (frozen dataclass, SI units).

    Attributes
    ----------
    model
        The registry name (the ``[robot] model`` value).
    n_motors
        Motor axes of the robot (the length of per-axis limit arrays).
    size
        A characteristic length of the design, m (weighs rotation against translation in a
        polyline's length).
    tool_offset
        The tool centre point in the platform frame, m, ``(3,)`` (task poses are its poses).
    """

    n_motors: ClassVar[int]
    #: Every spec is a dataclass (so :func:`dataclasses.replace` applies).
    __dataclass_fields__: ClassVar[dict[str, Field[Any]]]

    @property
    def model(self) -> str: ...

    @property
    def size(self) -> float: ...

    @property
    def tool_offset(self) -> np.ndarray: ...

    def build(self) -> ParallelManipulator:
        """The robot model (built fresh on each call)."""
        ...

    def map_extent(self, height: float, upper: np.ndarray) -> MapExtent:
        """What the analysis maps span and show, about a pose at ``height`` (m) with motor
        travel upper limits ``upper`` ``(n_motors,)`` (m, maybe infinite)."""
        ...

    def map_poses(
        self,
        model: ParallelManipulator,
        at: Pose,
        z: np.ndarray,
        tilt_x: np.ndarray,
        tilt_y: np.ndarray,
    ) -> tuple[Pose, np.ndarray]:
        """Platform poses with height ``z`` (m) and tilts (rad) near the pose ``at``, and the
        mask of those that exist (:mod:`planner.app.grid_poses`)."""
        ...


@dataclass(frozen=True)
class MapExtent:
    """The span of a robot's analysis maps (:mod:`planner.app.maps`).

    Attributes
    ----------
    heights
        ``(low, high)`` platform heights of the height-tilt map, m.
    xy_reach
        Half-width of the x-y slice about the reference pose, m; ``None`` when x and y are not
        task coordinates (they follow from the others, as for a 3-RPS robot).
    xy_margins_vary
        Whether the margins change on an x-y slice. ``False`` when they are invariant under
        x-y translation (the motors move with the platform, Tsai-Tahmasebi): then only the
        reachability within the travel limits changes there.
    """

    heights: tuple[float, float]
    xy_reach: float | None
    xy_margins_vary: bool = True


#: Reads one task pose (a table) of a robot in its pose format.
PoseReader = Callable[[RobotSpec, TomlTable], PoseSpec]


@dataclass(frozen=True)
class RobotEntry:
    """One registered robot.

    Attributes
    ----------
    name
        The ``[robot] model`` value.
    read
        ``TomlTable -> spec``: reads (and finishes) the ``[robot]`` table; the ``model`` key has
        been read already.
    read_pose
        Reads (and finishes) one task pose table of this robot.
    fixed_paths
        Whether a ``fixed_path`` task (poses interpolated in pose space) suits the robot.
    """

    name: str
    read: Callable[[TomlTable], RobotSpec]
    read_pose: PoseReader = read_full_pose
    fixed_paths: bool = True


_REGISTRY: dict[str, RobotEntry] = {}


def register(entry: RobotEntry) -> RobotEntry:
    """Add a robot to the registry (returns ``entry``).

    Raises
    ------
    InvalidArgumentError
        When the name is taken or not a lower-case identifier.
    """
    if not (entry.name.isidentifier() and entry.name == entry.name.lower()):
        raise InvalidArgumentError("name", f"expected a lower-case identifier, got {entry.name!r}")
    if entry.name in _REGISTRY:
        raise InvalidArgumentError("name", f"a robot {entry.name!r} is registered already")
    _REGISTRY[entry.name] = entry
    return entry


def robot_names() -> tuple[str, ...]:
    """The registered robot names, in registration order."""
    return tuple(_REGISTRY)


def robot_entry(name: str) -> RobotEntry:
    """The registered robot ``name``.

    Raises
    ------
    InvalidArgumentError
        For an unknown name, listing the known ones.
    """
    try:
        return _REGISTRY[name]
    except KeyError:
        known = ", ".join(map(repr, _REGISTRY))
        raise InvalidArgumentError("model", f"unknown robot {name!r} (known: {known})") from None


def read_robot(t: TomlTable) -> tuple[RobotEntry, RobotSpec]:
    """The entry and the spec of the ``[robot]`` table ``t`` (which is finished); the common
    ``tool_offset_m`` is read here and set on the spec (a field of every spec).

    Raises
    ------
    ScenarioError
        Naming ``robot.model`` for an unknown model (with the nearest name) or the key at fault.
    """
    entry = robot_entry(t.string("model", choices=robot_names()))
    offset = read_tool_offset(t)
    spec = entry.read(t)
    return entry, (replace(spec, tool_offset=offset) if np.any(offset) else spec)


def _zero_offset() -> np.ndarray:
    return np.zeros(3)


_T = TypeVar("_T")


def _given(value: _T | None, name: str, design: str) -> _T:
    """``value`` of a spec field that the ``design`` (symmetric or general) needs.

    Raises
    ------
    InvalidArgumentError
        Naming the field when it is ``None``.
    """
    if value is None:
        raise InvalidArgumentError(name, f"the {design} design needs {name}; it is None")
    return value


def _finite_max(upper: np.ndarray, default: float) -> float:
    upper = np.asarray(upper, dtype=float)
    finite = upper[np.isfinite(upper)]
    return float(finite.max()) if finite.size else default


def _exclusive(t: TomlTable, general: tuple[str, ...], symmetric: tuple[str, ...]) -> bool:
    """True for the general design; refuses keys of both designs."""
    given_general = [k for k in general if t.has(k)]
    given_symmetric = [k for k in symmetric if t.has(k)]
    if given_general and given_symmetric:
        raise t.error(
            given_general[0],
            f"give either the symmetric design ({', '.join(symmetric)}) or the general one "
            f"({', '.join(general)}), not both",
        )
    t.known.update((*general, *symmetric))
    return bool(given_general)


def _no_branches(t: TomlTable, robot: str) -> None:
    t.known.add("branches")
    if t.has("branches"):
        raise t.error("branches", f"a {robot} robot has no IK branches; remove the key")


# --------------------------------------------------------------------------------------------
# Tsai-Tahmasebi


@dataclass(frozen=True)
class TsaiTahmasebiSpec:
    """Geometry of a Tsai-Tahmasebi robot, either symmetric or general (SI units).

    Symmetric: ``platform_radius`` and ``limb_length`` (m), ``axis_angle`` (rad, the revolute
    axes turned outward from tangential). General: ``platform_points`` ``(3, 3)`` in the platform
    frame (m), ``revolute_axes`` ``(3, 3)`` (unit, platform frame) and ``limb_lengths`` ``(3,)``
    (m). ``branches`` holds the IK branch (+1 or -1) of each limb.
    """

    branches: tuple[int, int, int]
    platform_radius: float | None = None
    limb_length: float | None = None
    axis_angle: float = 0.0
    platform_points: np.ndarray | None = None
    revolute_axes: np.ndarray | None = None
    limb_lengths: np.ndarray | None = None
    characteristic_length: float | None = None
    tool_offset: np.ndarray = field(default_factory=_zero_offset)
    model: Literal["tsai_tahmasebi"] = "tsai_tahmasebi"

    #: Motor axes of the robot.
    n_motors: ClassVar[int] = 6

    def build(self) -> TsaiTahmasebi:
        """The :class:`~screwkin.manipulators.TsaiTahmasebi` model."""
        if self.platform_points is None:
            return TsaiTahmasebi.symmetric(
                platform_radius=_given(self.platform_radius, "platform_radius", "symmetric"),
                limb_length=_given(self.limb_length, "limb_length", "symmetric"),
                branches=self.branches,
                axis_angle=self.axis_angle,
            )
        return TsaiTahmasebi(
            self.platform_points,
            self.revolute_axes,
            self.limb_lengths,
            self.branches,
            characteristic_length=self.characteristic_length,
        )

    @property
    def size(self) -> float:
        """A characteristic length of the design, m (platform circumradius)."""
        if self.platform_radius is not None:
            return self.platform_radius
        points = _given(self.platform_points, "platform_points", "general")
        return float(np.linalg.norm(points, axis=1).max())

    def map_extent(self, height: float, upper: np.ndarray) -> MapExtent:
        """Heights from 5 % of the longest limb ``L`` to ``L`` (above it no limb reaches); an
        x-y slice of half-width ``1.5 (size + L)`` that shows reachability only: translating
        the platform moves every foot alike, so the margins are the same everywhere on it."""
        if self.limb_lengths is None:
            top = _given(self.limb_length, "limb_length", "symmetric")
        else:
            top = float(max(self.limb_lengths))
        return MapExtent((0.05 * top, top), 1.5 * (self.size + top), xy_margins_vary=False)

    def map_poses(
        self,
        model: ParallelManipulator,
        at: Pose,
        z: np.ndarray,
        tilt_x: np.ndarray,
        tilt_y: np.ndarray,
    ) -> tuple[Pose, np.ndarray]:
        """Poses at the ``(x, y)`` and yaw of ``at`` (:func:`.grid_poses.six_dof_grid`)."""
        return six_dof_grid(at, z, tilt_x, tilt_y)


def read_branches(t: TomlTable) -> tuple[int, int, int]:
    """The IK branch of each limb, ``t.branches``: three entries, each 1 or -1 (default all 1).

    Raises
    ------
    ScenarioError
        Naming ``<table>.branches`` for anything else.
    """
    b = t.raw("branches", [1, 1, 1])
    if not (isinstance(b, list) and len(b) == 3 and all(v in (1, -1) for v in b)):
        got = repr(b) if isinstance(b, list) else type_name(b)
        raise t.error("branches", f"expected three entries, each +1 or -1, got {got}")
    if any(isinstance(v, bool) for v in b):
        raise t.error("branches", "entries must be the integers 1 or -1, not booleans")
    return (int(b[0]), int(b[1]), int(b[2]))


def _read_tsai_tahmasebi(t: TomlTable) -> TsaiTahmasebiSpec:
    general = ("platform_points_m", "revolute_axes", "limb_lengths_m")
    symmetric = ("platform_radius_m", "limb_length_m", "revolute_axis_angle_deg")
    is_general = _exclusive(t, general, symmetric)
    branches = read_branches(t)
    if is_general:
        axes = t.unit_vectors("revolute_axes", 3)
        lengths = t.array("limb_lengths_m", (3,), unit="m")
        if np.any(lengths <= 0) or np.any(lengths > MAX_LENGTH_M):
            raise t.error("limb_lengths_m", f"must be in (0, {MAX_LENGTH_M:g}] m, got {lengths}")
        spec = TsaiTahmasebiSpec(
            branches=branches,
            platform_points=t.points("platform_points_m", 3),
            revolute_axes=axes,
            limb_lengths=lengths,
            characteristic_length=t.length("characteristic_length_m", None),
        )
    else:
        angle = t.number("revolute_axis_angle_deg", 0.0, low=-90.0, high=90.0, unit="deg")
        spec = TsaiTahmasebiSpec(
            branches=branches,
            platform_radius=t.length("platform_radius_m"),
            limb_length=t.length("limb_length_m"),
            axis_angle=math.radians(angle),
        )
        t.known.add("characteristic_length_m")
        if t.has("characteristic_length_m"):
            raise t.error(
                "characteristic_length_m", "only used with the general design (platform_points_m)"
            )
    t.finish()
    return spec


# --------------------------------------------------------------------------------------------
# Gough-Stewart


@dataclass(frozen=True)
class GoughStewartSpec:
    """Geometry of a Gough-Stewart robot (SI units).

    Symmetric (the 6-6 hexapod of :meth:`~screwkin.manipulators.GoughStewart.symmetric`):
    ``base_radius``, ``platform_radius`` (m), ``base_half_angle``, ``platform_half_angle``
    (rad). General: ``base_points`` ``(6, 3)`` in the base frame and ``platform_points``
    ``(6, 3)`` in the platform frame (m).
    """

    base_radius: float | None = None
    platform_radius: float | None = None
    base_half_angle: float = math.radians(10.0)
    platform_half_angle: float = math.radians(10.0)
    base_points: np.ndarray | None = None
    platform_points: np.ndarray | None = None
    tool_offset: np.ndarray = field(default_factory=_zero_offset)
    model: Literal["gough_stewart"] = "gough_stewart"

    #: Motor axes of the robot.
    n_motors: ClassVar[int] = 6

    def build(self) -> GoughStewart:
        """The :class:`~screwkin.manipulators.GoughStewart` model."""
        if self.base_points is None:
            return GoughStewart.symmetric(
                base_radius=_given(self.base_radius, "base_radius", "symmetric"),
                platform_radius=_given(self.platform_radius, "platform_radius", "symmetric"),
                base_half_angle=self.base_half_angle,
                platform_half_angle=self.platform_half_angle,
            )
        return GoughStewart(self.base_points, self.platform_points)

    @property
    def size(self) -> float:
        """A characteristic length of the design, m (platform circumradius)."""
        if self.platform_points is None:
            return _given(self.platform_radius, "platform_radius", "symmetric")
        return float(np.linalg.norm(self.platform_points, axis=1).max())

    def map_extent(self, height: float, upper: np.ndarray) -> MapExtent:
        """Heights from half to 1.5 times ``height``; an x-y slice of half-width the longest
        leg travel (0.5 m without travel limits), where both margins change."""
        return MapExtent((0.5 * height, 1.5 * height), _finite_max(upper, 0.5))

    def map_poses(
        self,
        model: ParallelManipulator,
        at: Pose,
        z: np.ndarray,
        tilt_x: np.ndarray,
        tilt_y: np.ndarray,
    ) -> tuple[Pose, np.ndarray]:
        """Poses at the ``(x, y)`` and yaw of ``at`` (:func:`.grid_poses.six_dof_grid`)."""
        return six_dof_grid(at, z, tilt_x, tilt_y)


def _read_gough_stewart(t: TomlTable) -> GoughStewartSpec:
    general = ("base_points_m", "platform_points_m")
    symmetric = (
        "base_radius_m",
        "platform_radius_m",
        "base_half_angle_deg",
        "platform_half_angle_deg",
    )
    if _exclusive(t, general, symmetric):
        spec = GoughStewartSpec(
            base_points=t.points("base_points_m", 6),
            platform_points=t.points("platform_points_m", 6),
        )
    else:
        half: Interval = {"low": 0.0, "low_open": True, "high": 60.0, "high_open": True}
        spec = GoughStewartSpec(
            base_radius=t.length("base_radius_m"),
            platform_radius=t.length("platform_radius_m"),
            base_half_angle=math.radians(t.number("base_half_angle_deg", 10.0, unit="deg", **half)),
            platform_half_angle=math.radians(
                t.number("platform_half_angle_deg", 10.0, unit="deg", **half)
            ),
        )
    _no_branches(t, "Gough-Stewart")
    t.finish()
    return spec


# --------------------------------------------------------------------------------------------
# 3-RPS


@dataclass(frozen=True)
class ThreeRPSSpec:
    """Geometry of a 3-RPS robot (SI units).

    Symmetric (:meth:`~screwkin.manipulators.ThreeRPS.symmetric`: joints at 90, 210, 330 deg,
    tangential revolute axes): ``base_radius``, ``platform_radius`` (m). General:
    ``base_points`` ``(3, 3)`` (base frame), ``base_axes`` ``(3, 3)`` (unit revolute axes, base
    frame), ``platform_points`` ``(3, 3)`` (platform frame), m; ``characteristic_length`` (m).
    """

    base_radius: float | None = None
    platform_radius: float | None = None
    base_points: np.ndarray | None = None
    base_axes: np.ndarray | None = None
    platform_points: np.ndarray | None = None
    characteristic_length: float | None = None
    tool_offset: np.ndarray = field(default_factory=_zero_offset)
    model: Literal["three_rps"] = "three_rps"

    #: Motor axes of the robot (the three leg lengths).
    n_motors: ClassVar[int] = 3

    def build(self) -> ThreeRPS:
        """The :class:`~screwkin.manipulators.ThreeRPS` model."""
        if self.base_points is None:
            return ThreeRPS.symmetric(
                base_radius=_given(self.base_radius, "base_radius", "symmetric"),
                platform_radius=_given(self.platform_radius, "platform_radius", "symmetric"),
            )
        return ThreeRPS(
            self.base_points,
            self.base_axes,
            self.platform_points,
            characteristic_length=self.characteristic_length,
        )

    @property
    def size(self) -> float:
        """A characteristic length of the design, m (platform circumradius)."""
        if self.platform_points is None:
            return _given(self.platform_radius, "platform_radius", "symmetric")
        return float(np.linalg.norm(self.platform_points, axis=1).max())

    def map_extent(self, height: float, upper: np.ndarray) -> MapExtent:
        """Heights from half to 1.5 times ``height``; no x-y slice (x and y are parasitic)."""
        return MapExtent((0.5 * height, 1.5 * height), None)

    def map_poses(
        self,
        model: ParallelManipulator,
        at: Pose,
        z: np.ndarray,
        tilt_x: np.ndarray,
        tilt_y: np.ndarray,
    ) -> tuple[Pose, np.ndarray]:
        """Feasible poses of the task coordinates ``(z, tilt_x, tilt_y)``
        (:func:`~planner.app.grid_poses.three_rps_grid`; ``at`` is not needed)."""
        assert isinstance(model, ThreeRPS)
        return three_rps_grid(model, z, tilt_x, tilt_y)


def _read_three_rps(t: TomlTable) -> ThreeRPSSpec:
    general = ("base_points_m", "base_axes", "platform_points_m", "characteristic_length_m")
    symmetric = ("base_radius_m", "platform_radius_m")
    if _exclusive(t, general, symmetric):
        spec = ThreeRPSSpec(
            base_points=t.points("base_points_m", 3),
            base_axes=t.unit_vectors("base_axes", 3),
            platform_points=t.points("platform_points_m", 3),
            characteristic_length=t.length("characteristic_length_m", None),
        )
    else:
        spec = ThreeRPSSpec(
            base_radius=t.length("base_radius_m"), platform_radius=t.length("platform_radius_m")
        )
    _no_branches(t, "3-RPS")
    t.finish()
    return spec


def _three_rps_model(spec: RobotSpec, t: TomlTable) -> ThreeRPS:
    try:
        model = spec.build()
    except ScrewkinError as exc:
        raise ScenarioError(str(t.path), "robot", f"not a valid design: {exc}") from None
    assert isinstance(model, ThreeRPS)
    return model


def read_three_rps_pose(spec: RobotSpec, t: TomlTable) -> PoseSpec:
    """A 3-RPS pose: task coordinates ``{ z_m, tilt_deg = [alpha, beta] }`` completed by
    :meth:`~screwkin.manipulators.ThreeRPS.complete_pose`, or a full pose on the manifold.

    Both are the tool's (``z_m`` is the height of the tool centre point T). With a tool offset
    ``o`` the platform's height is ``z_P = z_T - (R o)_z``, where ``(R o)_z = (R_y(beta)
    R_x(alpha) o)_z`` does not depend on the parasitic yaw, so the tilts and ``z_P`` fix the
    platform pose as without an offset.
    """
    full = ("position_m", "rotvec_deg", "rotvec_rad")
    task = ("z_m", "tilt_deg", "tilt_rad")
    given_full = [k for k in full if t.has(k)]
    if given_full and any(t.has(k) for k in task):
        raise t.error(
            given_full[0],
            "give a 3-RPS pose once: its task coordinates (z_m, tilt_deg) or a full pose "
            "(position_m, rotvec_deg), not both",
        )
    model = _three_rps_model(spec, t)
    if given_full:
        pose = platform_pose(_full_pose(t), spec.tool_offset)
        t.known.update(task)
        t.finish()
        c = np.abs(np.asarray(model.constraint_residuals(pose.to_pose()), dtype=float))
        if c.max() > CONSTRAINT_TOL:
            i = int(np.argmax(c))
            raise t.error(
                "position_m",
                f"this pose is off the 3-RPS motion manifold: B_{i} misses the plane of its "
                f"revolute joint by {c[i]:.3g} m (more than {CONSTRAINT_TOL:g} m); give the task "
                "coordinates { z_m = ..., tilt_deg = [alpha, beta] } instead",
            )
        return pose
    z = t.length("z_m")
    if t.has("tilt_deg") and t.has("tilt_rad"):
        raise t.error("tilt_rad", "give the tilts once: tilt_deg or tilt_rad")
    key = "tilt_rad" if t.has("tilt_rad") else "tilt_deg"
    unit = key.removeprefix("tilt_")
    tilt = t.array(key, (2,), np.zeros(2), unit=unit)
    tilt = np.asarray(tilt if unit == "rad" else np.radians(tilt), dtype=float)
    if np.abs(tilt).max() >= math.pi / 2:
        raise t.error(key, "each tilt must be below 90 deg in magnitude")
    t.known.update(full)
    t.finish()
    a, b = float(tilt[0]), float(tilt[1])
    o = spec.tool_offset
    z -= -math.sin(b) * o[0] + math.cos(b) * (math.sin(a) * o[1] + math.cos(a) * o[2])
    try:
        completed = model.complete_pose(z, a, b)
    except ScrewkinError as exc:
        raise t.error(key, f"no feasible 3-RPS pose: {exc}") from None
    return PoseSpec(completed.position.copy(), log_so3(completed.rotation))


# --------------------------------------------------------------------------------------------
# the registrations

register(RobotEntry("tsai_tahmasebi", _read_tsai_tahmasebi))
register(RobotEntry("gough_stewart", _read_gough_stewart))
register(RobotEntry("three_rps", _read_three_rps, read_three_rps_pose, fixed_paths=False))
