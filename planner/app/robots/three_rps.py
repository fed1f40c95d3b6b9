"""The 3-RPS robot in scenario files: :class:`ThreeRPSSpec`, its reader and its task-coordinate
poses (``{ z_m, tilt_deg }``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np

from screwkin import Pose
from screwkin.errors import ScrewkinError
from screwkin.manipulators import ThreeRPS
from screwkin.manipulators.base import ParallelManipulator
from screwkin.manipulators.three_rps.geometry import CONSTRAINT_TOL
from screwkin.pose import log_so3

from ...errors import ScenarioError
from ..grid_poses import three_rps_grid
from ..toml_table import TomlTable
from ._shared import circumradius, exclusive_designs, given, no_branches, zero_offset
from .poses import PoseSpec, platform_pose, read_pose_table
from .registry import MapExtent, RobotSpec

__all__ = [
    "ThreeRPSSpec",
    "read_three_rps",
    "read_three_rps_pose",
]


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
    tool_offset: np.ndarray = field(default_factory=zero_offset)
    model: Literal["three_rps"] = "three_rps"

    #: Motor axes of the robot (the three leg lengths).
    n_motors: ClassVar[int] = 3

    def build(self) -> ThreeRPS:
        """The :class:`~screwkin.manipulators.ThreeRPS` model."""
        if self.base_points is None:
            return ThreeRPS.symmetric(
                base_radius=given(self.base_radius, "base_radius", "symmetric"),
                platform_radius=given(self.platform_radius, "platform_radius", "symmetric"),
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
            return given(self.platform_radius, "platform_radius", "symmetric")
        return circumradius(self.platform_points)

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


def read_three_rps(t: TomlTable) -> ThreeRPSSpec:
    general = ("base_points_m", "base_axes", "platform_points_m", "characteristic_length_m")
    symmetric = ("base_radius_m", "platform_radius_m")
    if exclusive_designs(t, general, symmetric):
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
    no_branches(t, "3-RPS")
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
        pose = platform_pose(read_pose_table(t), spec.tool_offset)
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
