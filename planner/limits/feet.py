"""Limits of robots with planar feet: coupled foot speed and acceleration, foot travel regions.

Foot ``i`` of a :class:`~screwkin.manipulators.base.PlanarFeet` robot is driven by the motor
axes ``(2 i, 2 i + 1)``, its position ``q_i = (x_i, y_i)`` on the base plane (m). A coupled
limit bounds the foot's speed ``|qdot_i|`` or acceleration ``|qddot_i|`` in the plane (a disk in
the velocity or acceleration plane), for drivers whose limit is on the foot rather than per axis.
A travel region keeps ``q_i`` inside a :class:`FootDisk` or a convex :class:`FootPolygon`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from screwkin.manipulators.base import PlanarFeet

from ..errors import InvalidLimitsError
from .base import Limit, Violation, label
from .nlp_rows import KnotContext, KnotRows, pair_norms2
from .qp_rows import ConstantRows, LinearDampers, QPContext, QPRows, RadialDampers
from .topp_rows import StageContext, StageRows, acceleration_rows, speed_rows

__all__ = [
    "FootAcceleration",
    "FootDisk",
    "FootPolygon",
    "FootRegions",
    "FootSpeed",
    "inscribed_polygon",
]

#: Length (m) that a relative excess of 1 stands for on a polygon's edge.
EDGE_SCALE = 1e-3


@dataclass(frozen=True)
class FootDisk:
    """Travel region of one planar-motor foot: a disk of ``radius`` (m) about ``center`` (m)."""

    center: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=float)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise InvalidLimitsError("foot disk center", f"expected two finite numbers, got {c}")
        object.__setattr__(self, "center", (float(c[0]), float(c[1])))  # immutable, validated
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise InvalidLimitsError("foot disk radius", f"must be positive, got {self.radius}")

    def excess(self, xy: np.ndarray) -> np.ndarray:
        """Relative excess ``|xy - c| / r - 1`` of the points ``(..., 2)``."""
        d = np.linalg.norm(np.asarray(xy, dtype=float) - np.asarray(self.center), axis=-1)
        return d / self.radius - 1

    def contains(self, xy: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """True where the points ``(..., 2)`` lie inside the disk (within ``tol`` m)."""
        d = np.linalg.norm(np.asarray(xy, dtype=float) - np.asarray(self.center), axis=-1)
        return d <= self.radius + tol


@dataclass(frozen=True)
class FootPolygon:
    """Travel region of one foot: a convex polygon, vertices ``(k, 2)`` counter-clockwise (m).

    Stored as half-planes ``A xy <= b`` (one row per edge, unit normals), the form the
    optimisers use.
    """

    vertices: Any
    A: np.ndarray = field(init=False, repr=False)
    b: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
            raise InvalidLimitsError(
                "foot polygon", f"expected (k>=3, 2) finite vertices, got {v.shape}"
            )
        edges = np.roll(v, -1, axis=0) - v
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        lengths = np.linalg.norm(normals, axis=1)
        if np.any(lengths <= 0):
            raise InvalidLimitsError("foot polygon", "has repeated vertices")
        normals = normals / lengths[:, None]
        b = np.einsum("ij,ij->i", normals, v)
        if np.any(normals @ v.T - b[:, None] > 1e-12 * max(1.0, np.abs(v).max())):
            raise InvalidLimitsError(
                "foot polygon", "must be convex with vertices in counter-clockwise order"
            )
        for arr in (v, normals, b):
            arr.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "A", normals)
        object.__setattr__(self, "b", b)

    def excess(self, xy: np.ndarray) -> np.ndarray:
        """Largest signed distance past an edge, in units of :data:`EDGE_SCALE`."""
        return (np.asarray(xy, dtype=float) @ self.A.T - self.b).max(axis=-1) / EDGE_SCALE

    def contains(self, xy: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """True where the points ``(..., 2)`` lie inside the polygon (within ``tol`` m)."""
        return np.all(np.asarray(xy, dtype=float) @ self.A.T <= self.b + tol, axis=-1)


def inscribed_polygon(sides: int) -> tuple[np.ndarray, float]:
    """The regular ``sides``-gon inscribed in the unit disk, by half of its edge normals.

    Returns ``(normals, c)``: ``(sides // 2, 2)`` unit normals at the odd multiples
    ``(2 k + 1) pi / sides`` and ``c = cos(pi / sides)``. The polygon is
    ``{x : |n_k . x| <= c for every k}`` (the other half of the normals are the negatives):
    inside the disk, touching it at its vertices, so a disk limit replaced by the polygon
    gives away at most the fraction ``1 - c`` of the limit (1.9 % at 16 sides). The one
    convention of every formulation that linearises a foot disk.
    """
    if not (isinstance(sides, (int, np.integer)) and sides >= 4 and sides % 2 == 0):
        raise InvalidLimitsError(
            "foot_polygon_sides", f"expected an even integer >= 4, got {sides!r}"
        )
    k = np.arange(sides // 2)
    ang = (2 * k + 1) * np.pi / sides
    return np.stack([np.cos(ang), np.sin(ang)], axis=1), float(np.cos(np.pi / sides))


def _polygon_rows(name: str, bound: np.ndarray, order: int, ctx: QPContext) -> ConstantRows:
    """The inscribed polygon of every foot's disk ``|x_i| <= bound_i`` as constant rows
    ``|n_k . x_i| <= bound_i cos(pi/K)`` on the foot's two axes."""
    normals, cos = ctx.polygon
    k = len(normals)
    rows = np.zeros((len(bound) * k, ctx.n))
    for i in range(len(bound)):
        rows[i * k : (i + 1) * k, 2 * i : 2 * i + 2] = normals
    labels = tuple(label(name, i) for i in range(len(bound)) for _ in range(k))
    return ConstantRows(labels, rows, np.repeat(np.asarray(bound, dtype=float) * cos, k), order)


def _feet(x: np.ndarray) -> np.ndarray:
    """``(N, 2 F)`` motor values as ``(N, F, 2)`` foot vectors."""
    return x.reshape(len(x), -1, 2)


@dataclass(frozen=True, eq=False)
class _FootNorm(Limit):
    """``|x_i| <= bound_i`` for the foot vectors of a motor rate ``x``."""

    bound: np.ndarray
    requires: ClassVar[tuple[type, ...]] = (PlanarFeet,)

    def labels(self, model: Any) -> tuple[str, ...]:
        return tuple(label(self.name, i) for i in range(len(self.bound)))

    def _norms(self, x: np.ndarray) -> np.ndarray:
        return np.linalg.norm(_feet(x), axis=-1)


@dataclass(frozen=True, eq=False)
class FootSpeed(_FootNorm):
    """``|(xdot_i, ydot_i)| <= foot_speed_i`` (m/s)."""

    name: ClassVar[str] = "foot_speed"
    rate_order: ClassVar[int | None] = 1

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        n = self._norms(sample.qdot)
        return {label(self.name, i): n[:, i] / b - 1 for i, b in enumerate(self.bound)}

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``|qdot_i|^2 <= s_i^2`` at the moving knots (squared: smooth at rest)."""
        b2 = np.asarray(self.bound, float) ** 2
        expr = pair_norms2(ctx.at(ctx.qdot, "moving"))
        return [KnotRows(self.name, self.labels(ctx.model), expr, "moving", -np.inf, b2, "square")]

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """``|q_i'|^2 x <= foot_speed_i^2`` for the foot vectors ``q_i'`` (exact)."""
        return speed_rows(self.name, ctx.pairs(ctx.dq), self.bound)

    def qp_rows(self, ctx: QPContext) -> tuple[ConstantRows, ...]:
        """Tier 1: the inscribed ``K``-gon of each foot's speed disk, ``|n_k . u_i| <= V_i cos``."""
        return (_polygon_rows(self.name, self.bound, 1, ctx),)


@dataclass(frozen=True, eq=False)
class FootAcceleration(_FootNorm):
    """``|(xddot_i, yddot_i)| <= foot_acceleration_i`` (m/s^2)."""

    name: ClassVar[str] = "foot_acceleration"
    rate_order: ClassVar[int | None] = 2

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        n = self._norms(sample.qddot)
        return {label(self.name, i): n[:, i] / b - 1 for i, b in enumerate(self.bound)}

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``|qddot_i|^2 <= a_i^2`` at every knot."""
        b2 = np.asarray(self.bound, float) ** 2
        expr = pair_norms2(ctx.at(ctx.qddot, "every"))
        return [KnotRows(self.name, self.labels(ctx.model), expr, "every", -np.inf, b2, "square")]

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """The disk ``|q_i' u + q_i'' x| <= foot_acceleration_i`` replaced by its inscribed
        polygon (:func:`inscribed_polygon` with ``ctx.polygon_sides``): conservative."""
        return acceleration_rows(self.name, ctx, ctx.pairs(ctx.dq), ctx.pairs(ctx.ddq), self.bound)

    def qp_rows(self, ctx: QPContext) -> tuple[ConstantRows, ...]:
        """Tier 1: the inscribed ``K``-gon of each foot's acceleration disk,
        ``|n_k . (u_i - u_prev,i)| <= A_i cos(pi/K) dt``."""
        return (_polygon_rows(self.name, self.bound, 2, ctx),)


@dataclass(frozen=True, eq=False)
class FootRegions(Limit):
    """Each foot inside its travel region (a disk: ``|q_i - c| / r - 1``; a polygon: the
    signed distance past its nearest edge over :data:`EDGE_SCALE`)."""

    regions: tuple[FootDisk | FootPolygon, ...]
    name: ClassVar[str] = "foot_region"
    requires: ClassVar[tuple[type, ...]] = (PlanarFeet,)

    def labels(self, model: Any) -> tuple[str, ...]:
        return tuple(label(self.name, i) for i in range(len(self.regions)))

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        xy = _feet(sample.q)
        return {label(self.name, i): r.excess(xy[:, i]) for i, r in enumerate(self.regions)}

    def pose_violations(self, model: Any, pose: Any, q: np.ndarray) -> list[Violation]:
        xy = np.asarray(q, dtype=float).reshape(-1, 2)
        out = []
        for i, region in enumerate(self.regions):
            e = float(region.excess(xy[i]))
            if e > 1e-9:
                out.append(
                    Violation(
                        label(self.name, i),
                        e,
                        f"{label(self.name, i)}: foot {i} at ({xy[i, 0]:.4g}, {xy[i, 1]:.4g}) m "
                        "leaves its travel region",
                    )
                )
        return out

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """Per foot at the free knots: a disk as ``|q_i - c|^2 / r^2 <= 1`` (tightened as a
        squared radius), a polygon as ``A q_i - b <= 0`` (tightened by edge offsets of
        :data:`EDGE_SCALE`)."""
        q = ctx.at(ctx.q, "free")
        out = []
        for i, region in enumerate(self.regions):
            xy = q[2 * i : 2 * i + 2, :]
            lab = label(self.name, i)
            if isinstance(region, FootDisk):
                cx, cy = (float(v) for v in region.center)
                r = float(region.radius)
                expr = ((xy[0, :] - cx) ** 2 + (xy[1, :] - cy) ** 2) / r**2
                key: tuple = ("disk", cx, cy, r)
                out.append(
                    KnotRows(self.name, (lab,), expr, "free", -np.inf, 1.0, "square", key=key)
                )
            else:
                n = len(region.b)
                expr = ca.mtimes(ca.DM(region.A), xy) - ca.repmat(ca.DM(region.b), 1, xy.shape[1])
                key = ("polygon", *map(float, region.A.reshape(-1)), *map(float, region.b))
                out.append(
                    KnotRows(
                        self.name, (lab,) * n, expr, "free", -np.inf, 0.0, "offset", EDGE_SCALE, key
                    )
                )
        return out

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """None: the regions are path limits, checked along the path."""
        return StageRows.along_path()

    def qp_rows(self, ctx: QPContext) -> tuple[QPRows, ...]:
        """Tier-2 dampers on the foot's rest position ``X_i``.

        A polygon gives one :class:`LinearDampers` row per edge, ``n_e . u_i <=
        beta(b_e - n_e . X_i)``, braking at the deceleration available along ``n_e``. A disk of
        radius ``r`` gives one :class:`RadialDampers` row ``n . u_i <= beta(r' - |X_i - c|)``
        with ``r' = sqrt(r^2 - (dt V)^2)`` (at least ``r / 2``; ``V`` the foot's largest speed),
        shrunk so that the tangential step of one tick cannot carry the foot out; it brakes at
        the deceleration available in any direction.
        """
        n, dt = ctx.n, ctx.dt
        e_rows, e_labels, e_off, e_dec = [], [], [], []
        d_labels, d_axes, d_center, d_radius, d_dec = [], [], [], [], []
        for i, region in enumerate(self.regions):
            lab = label(self.name, i)
            if isinstance(region, FootPolygon):
                for e in range(len(region.b)):
                    row = np.zeros(n)
                    row[2 * i : 2 * i + 2] = region.A[e]
                    e_rows.append(row)
                    e_labels.append(lab)
                    e_off.append(float(region.b[e]))
                    e_dec.append(ctx.pair_brake(i, region.A[e]))
            else:
                r = float(region.radius)
                shrink = (dt * ctx.pair_speed(i)) ** 2
                d_labels.append(lab)
                d_axes.append((2 * i, 2 * i + 1))
                d_center.append(np.asarray(region.center, dtype=float))
                d_radius.append(math.sqrt(max(r * r - shrink, 0.25 * r * r)))
                d_dec.append(ctx.pair_brake(i))
        out: list[QPRows] = []
        if e_rows:
            out.append(
                LinearDampers(tuple(e_labels), np.array(e_rows), np.array(e_off), np.array(e_dec))
            )
        if d_labels:
            out.append(
                RadialDampers(
                    tuple(d_labels),
                    np.array(d_axes, dtype=np.int64),
                    np.array(d_center),
                    np.array(d_radius),
                    np.array(d_dec),
                )
            )
        return tuple(out)
