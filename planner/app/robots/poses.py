"""Task poses in scenario files: :class:`PoseSpec`, the tool centre point and the readers of
full poses (``{ position_m = [...], rotvec_deg = [...] }``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from screwkin import Pose

from ...errors import InvalidArgumentError
from ..toml_table import MAX_LENGTH_M, TomlTable

__all__ = [
    "PoseSpec",
    "platform_pose",
    "read_full_pose",
    "read_pose_table",
    "read_rotvec",
    "read_tool_offset",
]


if TYPE_CHECKING:
    from .registry import RobotSpec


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


def read_pose_table(t: TomlTable) -> PoseSpec:
    """``position_m`` and the optional ``rotvec_deg``/``rotvec_rad`` of ``t`` as a pose (level
    without an orientation); the table is not finished (the caller may read more keys)."""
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
    pose = read_pose_table(t)
    t.finish()
    return pose if spec is None else platform_pose(pose, spec.tool_offset)
