"""The robot contract of the scenario layer (:class:`RobotSpec`, :class:`MapExtent`) and the
registry: name -> :class:`RobotEntry` -> spec -> model."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import Field, dataclass, replace
from typing import Any, ClassVar, Protocol

import numpy as np

from screwkin import Pose
from screwkin.manipulators.base import ParallelManipulator

from ...errors import InvalidArgumentError
from ..toml_table import TomlTable
from .poses import PoseSpec, read_full_pose, read_tool_offset

__all__ = [
    "MapExtent",
    "PoseReader",
    "RobotEntry",
    "RobotSpec",
    "read_robot",
    "register",
    "robot_entry",
    "robot_names",
]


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
