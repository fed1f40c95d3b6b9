"""Bounds on the platform and the passive joints: height, tilt, spherical-joint cone, speed.

Height, tilt and cone are path limits: they restrict where the platform goes, not how fast, so
a time stretch does not change them; the platform speed is a rate limit. The height is that of
the platform's reference point ``P`` (m), the tilt the angle between the platform normal
``w = R e_z`` and the base ``z`` axis (rad), the cone the angle between a limb and the base
normal at its spherical joint (rad; robots with
:class:`~screwkin.manipulators.base.SphericalJointCones`), the speed that of ``P`` (m/s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from screwkin.manipulators.base import SphericalJointCones

from ..errors import InvalidLimitsError
from .base import Limit, Violation, label
from .nlp_rows import KnotContext, KnotRows
from .pose_rows import PoseBarriers, cone_points
from .qp_rows import QPContext, TwistRows, inscribed_polyhedron
from .topp_rows import StageContext, StageRows, speed_rows

__all__ = ["HEIGHT_SCALE", "Height", "PlatformBounds", "PlatformSpeed", "SphericalCone", "Tilt"]

#: Length (m) that a relative excess of 1 stands for on the platform height.
HEIGHT_SCALE = 1e-3


@dataclass(frozen=True)
class PlatformBounds:
    """Optional bounds on the platform pose and the passive joints.

    Parameters
    ----------
    z_min, z_max
        Height range of the platform's reference point, m.
    tilt_max
        Largest angle between the platform normal ``w`` and the base ``z`` axis, rad.
    spherical_cone
        Largest angle between a limb and the base normal at its spherical joint, rad (the
        joint's cone), or ``None``.
    speed_max
        Largest speed ``|v_P|`` of the platform's reference point, m/s, or ``None``.
    """

    z_min: float = -np.inf
    z_max: float = np.inf
    tilt_max: float = np.pi
    spherical_cone: float | None = None
    speed_max: float | None = None

    def __post_init__(self) -> None:
        for name in ("z_min", "z_max", "tilt_max"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating, np.integer)) or np.isnan(v):
                raise InvalidLimitsError(name, f"expected a number, got {v!r}")
        if not self.z_min < self.z_max:
            raise InvalidLimitsError(
                "z_min/z_max", f"need z_min < z_max, got {self.z_min}, {self.z_max}"
            )
        if not 0 < self.tilt_max <= np.pi:
            raise InvalidLimitsError("tilt_max", f"must be in (0, pi], got {self.tilt_max}")
        if self.spherical_cone is not None and not 0 < self.spherical_cone <= np.pi:
            raise InvalidLimitsError(
                "spherical_cone", f"must be in (0, pi], got {self.spherical_cone}"
            )
        if self.speed_max is not None and not (np.isfinite(self.speed_max) and self.speed_max > 0):
            raise InvalidLimitsError("speed_max", f"must be positive m/s, got {self.speed_max}")

    def limits(self) -> list[Limit]:
        """The :class:`Limit` objects of these bounds (the unbounded ones impose nothing)."""
        out: list[Limit] = []
        if np.isfinite(self.z_min) or np.isfinite(self.z_max):
            out.append(Height(float(self.z_min), float(self.z_max)))
        if self.tilt_max < np.pi:
            out.append(Tilt(float(self.tilt_max)))
        if self.spherical_cone is not None:
            out.append(SphericalCone(float(self.spherical_cone)))
        if self.speed_max is not None:
            out.append(PlatformSpeed(float(self.speed_max)))
        return out


@dataclass(frozen=True, eq=False)
class Height(Limit):
    """``z_min <= p_z <= z_max`` (m); labels ``height_min`` and ``height_max``.

    Relative excess: the overshoot in units of :data:`HEIGHT_SCALE`.
    """

    z_min: float
    z_max: float
    name: ClassVar[str] = "height"

    def labels(self, model: Any) -> tuple[str, ...]:
        return tuple(
            n for n, v in (("height_min", self.z_min), ("height_max", self.z_max)) if np.isfinite(v)
        )

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        z = sample.poses.position[:, 2]
        out = {}
        if np.isfinite(self.z_max):
            out["height_max"] = (z - self.z_max) / HEIGHT_SCALE
        if np.isfinite(self.z_min):
            out["height_min"] = (self.z_min - z) / HEIGHT_SCALE
        return out

    def pose_violations(self, model: Any, pose: Any, q: np.ndarray) -> list[Violation]:
        z = float(pose.position[2])
        if self.z_min - 1e-12 <= z <= self.z_max + 1e-12:
            return []
        side = "height_max" if z > self.z_max else "height_min"
        over = z - self.z_max if z > self.z_max else self.z_min - z
        return [
            Violation(
                side,
                over / HEIGHT_SCALE,
                f"height {z:.4g} m outside bounds [{self.z_min:.4g}, {self.z_max:.4g}] m",
            )
        ]

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``p_z <= z_max`` and ``p_z >= z_min`` at the free knots, tightened by offsets of
        :data:`HEIGHT_SCALE`."""
        z = ctx.at(ctx.position, "free")[2, :]
        out = []
        if np.isfinite(self.z_max):
            out.append(
                KnotRows(
                    self.name,
                    ("height_max",),
                    z,
                    "free",
                    -np.inf,
                    self.z_max,
                    "offset",
                    HEIGHT_SCALE,
                )
            )
        if np.isfinite(self.z_min):
            out.append(
                KnotRows(
                    self.name,
                    ("height_min",),
                    z,
                    "free",
                    self.z_min,
                    np.inf,
                    "offset",
                    HEIGHT_SCALE,
                )
            )
        return out

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """None: the height is a path limit, checked along the path."""
        return StageRows.along_path()

    def qp_rows(self, ctx: QPContext) -> tuple[PoseBarriers, ...]:
        """Barriers ``p_z >= z_min`` and ``p_z <= z_max`` (:mod:`planner.limits.pose_rows`),
        linear in the twist: ``d p_z / dt = v_z``."""
        out = []
        if np.isfinite(self.z_min):
            out.append(PoseBarriers.height("height_min", self.z_min, lower=True))
        if np.isfinite(self.z_max):
            out.append(PoseBarriers.height("height_max", self.z_max, lower=False))
        return tuple(out)


def tilt_of(rotation: np.ndarray) -> np.ndarray:
    """Angle between the platform normal ``R e_z`` and the base ``z`` axis, rad."""
    return np.arccos(np.clip(np.asarray(rotation)[..., 2, 2], -1.0, 1.0))


@dataclass(frozen=True, eq=False)
class Tilt(Limit):
    """``acos(R_zz) <= tilt_max`` (rad)."""

    tilt_max: float
    name: ClassVar[str] = "tilt"

    def labels(self, model: Any) -> tuple[str, ...]:
        return (self.name,)

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        return {self.name: tilt_of(sample.poses.rotation) / self.tilt_max - 1}

    def pose_violations(self, model: Any, pose: Any, q: np.ndarray) -> list[Violation]:
        tilt = float(tilt_of(pose.rotation))
        if tilt <= self.tilt_max + 1e-12:
            return []
        return [
            Violation(
                self.name,
                tilt / self.tilt_max - 1,
                f"tilt {np.degrees(tilt):.3g} deg above {np.degrees(self.tilt_max):.3g} deg",
            )
        ]

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``R_zz >= cos(tilt_max)`` at the free knots (tightened as an angle)."""
        expr = ctx.at(ctx.Rzz, "free")
        lo = np.cos(self.tilt_max)
        return [KnotRows(self.name, (self.name,), expr, "free", lo, np.inf, "angle", self.tilt_max)]

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """None: the tilt is a path limit, checked along the path."""
        return StageRows.along_path()

    def qp_rows(self, ctx: QPContext) -> tuple[PoseBarriers, ...]:
        """The barrier ``acos(w_z) <= tilt_max`` on the platform normal ``w = R e_z``
        (:mod:`planner.limits.pose_rows`; ``w_dot = omega x w``)."""
        return (PoseBarriers.angles((self.name,), 0.0, np.array([0.0, 0.0, 1.0]), 1.0,
                                    self.tilt_max),)  # fmt: skip


@dataclass(frozen=True, eq=False)
class SphericalCone(Limit):
    """Every limb within ``cone`` (rad) of the base normal at its spherical joint."""

    cone: float
    name: ClassVar[str] = "cone"
    requires: ClassVar[tuple[type, ...]] = (SphericalJointCones,)

    def labels(self, model: Any) -> tuple[str, ...]:
        return tuple(label(self.name, i) for i in range(model.n_limbs))

    def _angles(self, model: Any, poses: Any) -> np.ndarray:
        c = np.asarray(model.limb_base_cosines(poses), dtype=float)
        return np.arccos(np.clip(c, -1.0, 1.0))

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        a = self._angles(model, sample.poses)
        return {label(self.name, i): a[:, i] / self.cone - 1 for i in range(a.shape[1])}

    def pose_violations(self, model: Any, pose: Any, q: np.ndarray) -> list[Violation]:
        a = self._angles(model, pose).reshape(-1)
        return [
            Violation(
                label(self.name, i),
                float(v / self.cone - 1),
                f"limb {i} at {np.degrees(v):.3g} deg from the base normal at its spherical "
                f"joint, outside the cone of {np.degrees(self.cone):.3g} deg",
            )
            for i, v in enumerate(a)
            if v > self.cone + 1e-12
        ]

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``cos(limb, base normal) >= cos(cone)`` per limb at the free knots (an angle)."""
        expr = ctx.at(ctx.limb_cos, "free")
        labels = self.labels(ctx.model)
        return [
            KnotRows(self.name, labels, expr, "free", np.cos(self.cone), np.inf, "angle", self.cone)
        ]

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """None: the cone is a path limit, checked along the path."""
        return StageRows.along_path()

    def unsupported(self, model: Any, formulation: Any) -> str | None:
        """The controller's rows need the limb geometry of :func:`~planner.limits.pose_rows.
        cone_points` (feet on the base plane)."""
        reason = super().unsupported(model, formulation)
        if reason is None and formulation == "control" and cone_points(model) is None:
            return (
                "the resolved-rate controller holds the cone for robots whose "
                f"feet ride on the base plane (TsaiTahmasebi); {type(model).__name__} is not "
                "one: remove spherical_cone from the controller's bounds"
            )
        return reason

    def qp_rows(self, ctx: QPContext) -> tuple[PoseBarriers, ...]:
        """Per limb the barrier ``acos((B_i)_z / L_i) <= cone`` with ``B_i = p + R b_i``
        (:mod:`planner.limits.pose_rows`: the feet lie on the base plane)."""
        geometry = cone_points(ctx.model)
        assert geometry is not None  # refused by unsupported()
        b, L = geometry
        return (PoseBarriers.angles(self.labels(ctx.model), 1.0, b, L, self.cone),)


@dataclass(frozen=True, eq=False)
class PlatformSpeed(Limit):
    """``|v_P| <= speed_max`` (m/s): the speed of the platform's reference point ``P``.

    A rate limit of order 1 on the platform twist ``[omega; v_P]``; any model.
    """

    speed_max: float
    name: ClassVar[str] = "platform_speed"
    rate_order: ClassVar[int | None] = 1

    def labels(self, model: Any) -> tuple[str, ...]:
        return (self.name,)

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        speed = np.linalg.norm(np.asarray(sample.twists)[:, 3:6], axis=1)
        return {self.name: speed / self.speed_max - 1}

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``|v_P|^2 <= speed_max^2`` at the moving knots and at every interval's midpoint.

        The planner's position is the cubic through the knot values (linear twist rate), whose
        velocity at the midpoint is ``(v_k + v_{k+1}) / 2 + h_k (a_k - a_{k+1}) / 8``; bounding
        it too keeps the minimum-time optimum from speeding up between the knots.
        """
        v = ctx.at(ctx.twist, "moving")[3:6, :]
        hi = self.speed_max**2
        lab = (self.name,)
        v0, v1 = ctx.twist[3:6, :-1], ctx.twist[3:6, 1:]
        a0, a1 = ctx.twist_rate[3:6, :-1], ctx.twist_rate[3:6, 1:]
        mid = (v0 + v1) / 2 + ca.repmat(ctx.h, 3, 1) * (a0 - a1) / 8
        return [
            KnotRows(self.name, lab, ca.sum1(v**2), "moving", -np.inf, hi, "square"),
            KnotRows(self.name, lab, ca.sum1(mid**2), "interval", -np.inf, hi, "square"),
        ]

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """``|p'(s)|^2 x <= speed_max^2`` (exact): ``v_P = p'(s) sdot`` on the path."""
        return speed_rows(
            self.name,
            ctx.xi[..., None, 3:6],
            np.array([self.speed_max]),
            source="position",
            groups=np.arange(3)[None, :],
        )

    def qp_rows(self, ctx: QPContext) -> tuple[TwistRows, ...]:
        """Tier-2 rows ``|n_k . v_P| <= speed_max c`` on the twist ``M u``: the polyhedron of
        :func:`~planner.limits.qp_rows.inscribed_polyhedron` (``ctx.polyhedron_level``), inside
        the ball ``|v_P| <= speed_max`` and touching it at its vertices (conservative by at most
        the fraction ``1 - c``, 7.7 % at the default level)."""
        normals, c = inscribed_polyhedron(ctx.polyhedron_level)
        coef = np.zeros((len(normals), 6))
        coef[:, 3:6] = normals
        h = np.full(len(normals), self.speed_max * c)
        return (TwistRows((self.name,) * len(normals), coef, -h, h),)
