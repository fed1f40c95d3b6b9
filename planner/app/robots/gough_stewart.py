"""The Gough-Stewart robot in scenario files: :class:`GoughStewartSpec` and its reader."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np

from screwkin import Pose
from screwkin.manipulators import GoughStewart
from screwkin.manipulators.base import ParallelManipulator

from ..grid_poses import six_dof_grid
from ..toml_table import Interval, TomlTable
from ._shared import (
    circumradius,
    exclusive_designs,
    finite_max,
    given,
    no_branches,
    zero_offset,
)
from .registry import MapExtent

__all__ = [
    "GoughStewartSpec",
    "read_gough_stewart",
]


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
    tool_offset: np.ndarray = field(default_factory=zero_offset)
    model: Literal["gough_stewart"] = "gough_stewart"

    #: Motor axes of the robot.
    n_motors: ClassVar[int] = 6

    def build(self) -> GoughStewart:
        """The :class:`~screwkin.manipulators.GoughStewart` model."""
        if self.base_points is None:
            return GoughStewart.symmetric(
                base_radius=given(self.base_radius, "base_radius", "symmetric"),
                platform_radius=given(self.platform_radius, "platform_radius", "symmetric"),
                base_half_angle=self.base_half_angle,
                platform_half_angle=self.platform_half_angle,
            )
        return GoughStewart(self.base_points, self.platform_points)

    @property
    def size(self) -> float:
        """A characteristic length of the design, m (platform circumradius)."""
        if self.platform_points is None:
            return given(self.platform_radius, "platform_radius", "symmetric")
        return circumradius(self.platform_points)

    def map_extent(self, height: float, upper: np.ndarray) -> MapExtent:
        """Heights from half to 1.5 times ``height``; an x-y slice of half-width the longest
        leg travel (0.5 m without travel limits), where both margins change."""
        return MapExtent((0.5 * height, 1.5 * height), finite_max(upper, 0.5))

    def map_poses(
        self,
        model: ParallelManipulator,
        at: Pose,
        z: np.ndarray,
        tilt_x: np.ndarray,
        tilt_y: np.ndarray,
    ) -> tuple[Pose, np.ndarray]:
        """Poses at the ``(x, y)`` and yaw of ``at``
        (:func:`planner.app.grid_poses.six_dof_grid`)."""
        return six_dof_grid(at, z, tilt_x, tilt_y)


def read_gough_stewart(t: TomlTable) -> GoughStewartSpec:
    general = ("base_points_m", "platform_points_m")
    symmetric = (
        "base_radius_m",
        "platform_radius_m",
        "base_half_angle_deg",
        "platform_half_angle_deg",
    )
    if exclusive_designs(t, general, symmetric):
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
    no_branches(t, "Gough-Stewart")
    t.finish()
    return spec
