"""The Tsai-Tahmasebi robot in scenario files: :class:`TsaiTahmasebiSpec` and its reader."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np

from screwkin import Pose
from screwkin.manipulators import TsaiTahmasebi
from screwkin.manipulators.base import ParallelManipulator

from ..grid_poses import six_dof_grid
from ..toml_table import MAX_LENGTH_M, TomlTable, type_name
from ._shared import circumradius, exclusive_designs, given, zero_offset
from .registry import MapExtent

__all__ = [
    "TsaiTahmasebiSpec",
    "read_branches",
    "read_tsai_tahmasebi",
]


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
    tool_offset: np.ndarray = field(default_factory=zero_offset)
    model: Literal["tsai_tahmasebi"] = "tsai_tahmasebi"

    #: Motor axes of the robot.
    n_motors: ClassVar[int] = 6

    def build(self) -> TsaiTahmasebi:
        """The :class:`~screwkin.manipulators.TsaiTahmasebi` model."""
        if self.platform_points is None:
            return TsaiTahmasebi.symmetric(
                platform_radius=given(self.platform_radius, "platform_radius", "symmetric"),
                limb_length=given(self.limb_length, "limb_length", "symmetric"),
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
        return circumradius(given(self.platform_points, "platform_points", "general"))

    def map_extent(self, height: float, upper: np.ndarray) -> MapExtent:
        """Heights from 5 % of the longest limb ``L`` to ``L`` (above it no limb reaches); an
        x-y slice of half-width ``1.5 (size + L)`` that shows reachability only: translating
        the platform moves every foot alike, so the margins are the same everywhere on it."""
        if self.limb_lengths is None:
            top = given(self.limb_length, "limb_length", "symmetric")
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
        """Poses at the ``(x, y)`` and yaw of ``at``
        (:func:`planner.app.grid_poses.six_dof_grid`)."""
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


def read_tsai_tahmasebi(t: TomlTable) -> TsaiTahmasebiSpec:
    general = ("platform_points_m", "revolute_axes", "limb_lengths_m")
    symmetric = ("platform_radius_m", "limb_length_m", "revolute_axis_angle_deg")
    is_general = exclusive_designs(t, general, symmetric)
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
