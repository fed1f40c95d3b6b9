"""The controller's QP rows: what :meth:`~planner.limits.Limit.qp_rows` returns.

The resolved-rate controller (:mod:`planner.control`) solves one QP per tick in the motor
velocities ``u = qdot`` (``n`` of them, m/s), with ``u_prev`` the last command, ``X`` the motors'
rest position (``q`` plus the lag's run-out, m), ``dt`` the period (s) and ``xdot = M u`` the
platform twist ``[omega; v_P]``. A limit lowers itself into one or more *row kinds*; the
controller assembles every limit's rows of one kind into one table and runs one compiled loop
per kind, so the tick costs the same whichever limits produced the rows.

======================  ====  ===========================================================
kind                    tier  constraint
======================  ====  ===========================================================
:class:`AxisBox`        1     ``|u_j| <= b_j`` (order 1) or ``|u_j - u_prev,j| <= b_j dt``
                              (order 2): a box on ``u``
:class:`AxisDamper`     2     ``-beta(X_j - lower_j) <= u_j <= beta(upper_j - X_j)``
:class:`ConstantRows`   1     ``|a_r . u| <= b_r`` (order 1) or ``|a_r . (u - u_prev)| <= b_r dt``
                              (order 2): constant rows, bounds per tick
:class:`LinearDampers`  2     ``a_r . u <= beta(h_r - a_r . X)``: braking along a constant row
:class:`RadialDampers`  2     ``n . (u_i, u_k) <= beta(r - |X_(i,k) - c|)``, ``n`` the unit
                              radial direction at ``X``: a state-dependent row
:class:`MarginBarriers` 2     ``G_s M u >= -gamma (m_s - bound) / dt``: linearised barrier on
                              the model's margin ``s`` (``G`` its gradient per unit twist)
:class:`TwistRows`      2     ``lower_r <= c_r . (M u) <= upper_r``: constant rows on the twist
:class:`ForceRows`      2     twist rows whose ``c_r`` and bounds the controller recomputes each
                              tick from the pose and the last command's twist (motor forces)
======================  ====  ===========================================================

``beta(d) = sign(d)(sqrt(a^2 dt^2 + 2 a |d|) - a dt)`` is the braking-consistent bound
(:func:`screwkin._compiled.braking.braking`) with ``a`` the row's deceleration. Tier 1 is never
relaxed (it always contains ``u_prev``); tier 2 is relaxed to the best value reachable inside the
tier-1 box when it cannot be met there (the controller's module docstring). Each row carries its
limit's label (``"travel[3]"``, ``"foot_speed[0]"``, ``"forward_margin"``); a box carries its
family name, the label of axis ``j`` being ``name[j]``.

:class:`QPContext` is what a lowering may read: the model, the period, the polygon convention
and the braking decelerations the tier-1 rate limits leave every axis.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..errors import InvalidLimitsError

__all__ = [
    "AxisBox",
    "AxisDamper",
    "ConstantRows",
    "ForceRows",
    "LinearDampers",
    "MarginBarriers",
    "QPContext",
    "QPRows",
    "RadialDampers",
    "TwistRows",
    "inscribed_polyhedron",
]


class QPRows:
    """Base of the row kinds (module docstring); :attr:`tier` 1 is never relaxed."""

    tier: ClassVar[int]


@dataclass(frozen=True)
class AxisBox(QPRows):
    """Tier-1 box ``|Delta^(order-1) u_j| <= bound_j dt^(order-1)`` (``inf`` = none).

    ``order`` 1 bounds the velocity ``u``, 2 its change per tick ``(u - u_prev) / dt``.
    """

    name: str
    bound: np.ndarray
    order: int
    tier: ClassVar[int] = 1


@dataclass(frozen=True)
class AxisDamper(QPRows):
    """Tier-2 braking dampers keeping each rest position in ``[lower_j, upper_j]`` (m), braking
    at ``decel_j`` (m/s^2)."""

    name: str
    lower: np.ndarray
    upper: np.ndarray
    decel: np.ndarray
    tier: ClassVar[int] = 2


@dataclass(frozen=True)
class ConstantRows(QPRows):
    """Tier-1 rows ``|a_r . Delta^(order-1) u| <= bound_r dt^(order-1)``; ``rows (m, n)``.

    Rows of several limits that are equal (a foot's speed and acceleration polygons) are
    assembled into one row with both bounds.
    """

    labels: tuple[str, ...]
    rows: np.ndarray
    bound: np.ndarray
    order: int
    tier: ClassVar[int] = 1


@dataclass(frozen=True)
class LinearDampers(QPRows):
    """Tier-2 ``a_r . u <= beta(offset_r - a_r . X)`` at the deceleration ``decel_r``."""

    labels: tuple[str, ...]
    rows: np.ndarray
    offset: np.ndarray
    decel: np.ndarray
    tier: ClassVar[int] = 2


@dataclass(frozen=True)
class RadialDampers(QPRows):
    """Tier-2 radial dampers keeping the axis pair ``axes_r`` within ``radius_r`` of
    ``center_r`` (m), braking at ``decel_r``; the row is the unit radial direction at ``X``."""

    labels: tuple[str, ...]
    axes: np.ndarray
    center: np.ndarray
    radius: np.ndarray
    decel: np.ndarray
    tier: ClassVar[int] = 2


@dataclass(frozen=True)
class MarginBarriers(QPRows):
    """Tier-2 barriers ``G_s M u >= -gamma (m_s - bound_s) / dt`` on the margins ``s`` of
    ``[inverse_margins; forward_margin]`` (``index``); ``gamma`` is the controller's."""

    labels: tuple[str, ...]
    index: np.ndarray
    bound: np.ndarray
    tier: ClassVar[int] = 2


@dataclass(frozen=True)
class TwistRows(QPRows):
    """Tier-2 constant rows on the platform twist, ``lower_r <= c_r . (M u) <= upper_r``;
    ``coefficients (m, 6)`` against ``[omega; v_P]``."""

    labels: tuple[str, ...]
    coefficients: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    tier: ClassVar[int] = 2


@dataclass(frozen=True)
class ForceRows(TwistRows):
    """Tier-2 twist rows ``lower_r <= c_r . (M u) <= upper_r`` that change every tick.

    ``at(pose, twist_prev, force_map) -> (coefficients (m, 6), lower (m,), upper (m,))`` gives
    them at the measured pose with ``twist_prev`` the twist of the last command (rad/s, m/s)
    and ``force_map`` the statics map ``J_q^T [J_F^{-T} Delta]`` there (or ``None``); the
    ``coefficients``, ``lower`` and ``upper`` attributes are placeholders until the first tick.
    Used by the motor force limits (:meth:`planner.limits.force.ForceLimit.qp_rows`).
    """

    at: Callable[[Any, np.ndarray, Any], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None


def inscribed_polyhedron(level: int = 1) -> tuple[np.ndarray, float]:
    """A centrally symmetric polyhedron inscribed in the unit ball, by half of its face normals.

    Returns ``(normals, c)``: ``(k, 3)`` unit normals (one of each antipodal pair) and the
    offset ``c`` such that ``{x : |n . x| <= c for every normal}`` lies inside the unit ball
    and touches it: the 3-D counterpart of :func:`~planner.limits.inscribed_polygon`. ``c`` is
    exact, not estimated: the farthest points of the polyhedron are its vertices, the polar
    images ``f / o`` of the facets ``f . y = o`` of the convex hull of the normals, so
    ``c = min_f o``; a ball limit replaced by the polyhedron gives away at most the fraction
    ``1 - c`` (in the directions of its vertices) and nothing along its normals.

    ``level`` 0: the 6 axes of the icosahedron's vertices (``c = 0.795``); 1 (default): those and
    the 10 of the dodecahedron's (16 rows, ``c = 0.923``); 2: also the 15 edge midpoints of the
    icosahedron (31 rows, ``c = 0.947``).
    """
    if level not in (0, 1, 2):
        raise InvalidLimitsError("platform_speed_level", f"expected 0, 1 or 2, got {level!r}")
    from scipy.spatial import ConvexHull

    phi = (1 + math.sqrt(5)) / 2
    ico = np.array(
        [[0, s1, s2 * phi] for s1 in (1, -1) for s2 in (1, -1)]
        + [[s1, s2 * phi, 0] for s1 in (1, -1) for s2 in (1, -1)]
        + [[s2 * phi, 0, s1] for s1 in (1, -1) for s2 in (1, -1)],
        dtype=float,
    )
    dirs = [ico]
    faces = ConvexHull(ico).simplices
    if level >= 1:
        dirs.append(ico[faces].sum(axis=1))  # face centres: the dodecahedron's vertices
    if level >= 2:
        edges = {tuple(sorted((int(f[i]), int(f[(i + 1) % 3])))) for f in faces for i in range(3)}
        dirs.append(np.array([ico[a] + ico[b] for a, b in sorted(edges)]))
    full = np.vstack(dirs)
    full /= np.linalg.norm(full, axis=1, keepdims=True)
    # one of each antipodal pair: the first nonzero coordinate positive
    keep = []
    for v in full:
        lead = v[np.flatnonzero(np.abs(v) > 1e-12)[0]]
        if lead > 0:
            keep.append(v)
    half = np.array(keep)
    hull = ConvexHull(np.vstack([half, -half]))
    c = float(np.min(-hull.equations[:, 3]))
    return half, c


@dataclass(frozen=True)
class QPContext:
    """What a limit's :meth:`~planner.limits.Limit.qp_rows` may read.

    Attributes
    ----------
    model
        The robot.
    n
        Number of motor axes (the QP's variables).
    dt
        Control period, s.
    polygon_sides
        Sides ``K`` of the polygons that replace a foot's speed/acceleration disk
        (:func:`~planner.limits.inscribed_polygon`).
    velocity, acceleration
        Per axis the velocity (m/s) and acceleration (m/s^2) bounds of the motor limits.
    foot_speed, foot_acceleration
        Per foot the coupled bounds, or ``None``.
    polyhedron_level
        :func:`inscribed_polyhedron` level of the platform-speed rows.
    """

    model: Any
    n: int
    dt: float
    polygon_sides: int
    velocity: np.ndarray
    acceleration: np.ndarray
    foot_speed: np.ndarray | None = None
    foot_acceleration: np.ndarray | None = None
    polyhedron_level: int = 1

    @property
    def polygon(self) -> tuple[np.ndarray, float]:
        """``(normals, cos(pi / K))`` of the inscribed ``K``-gon
        (:func:`~planner.limits.inscribed_polygon`)."""
        from .feet import inscribed_polygon  # feet imports this module

        return inscribed_polygon(self.polygon_sides)

    @property
    def brake_acc(self) -> np.ndarray:
        """Per axis the deceleration (m/s^2) the axis can always use, also while the other axis
        of its foot brakes: ``a_j``, reduced to ``A_i cos(pi/K) / sqrt 2`` under a foot
        acceleration limit (both components of a braking foot then fit its polygon)."""
        acc = np.array(self.acceleration, dtype=float)
        if self.foot_acceleration is not None:
            cos = self.polygon[1]
            acc = np.minimum(acc, np.repeat(self.foot_acceleration, 2) * cos / math.sqrt(2))
        return acc

    def pair_brake(self, foot: int, direction: np.ndarray | None = None) -> float:
        """Deceleration (m/s^2) available to foot ``foot`` along a unit ``direction`` of its
        plane (``None``: any direction): each axis' bound over the direction's component, and
        the foot acceleration polygon's inscribed radius."""
        a = self.acceleration[2 * foot : 2 * foot + 2]
        if direction is None:
            out = float(np.min(a))
        else:
            d = np.abs(np.asarray(direction, dtype=float))
            with np.errstate(divide="ignore"):
                out = float(np.min(np.where(d > 1e-12, a / np.maximum(d, 1e-300), np.inf)))
        if self.foot_acceleration is not None:
            out = min(out, float(self.foot_acceleration[foot]) * self.polygon[1])
        return out

    def pair_speed(self, foot: int) -> float:
        """Largest speed (m/s) foot ``foot`` can have: the axes' box diagonal, or its foot
        speed bound."""
        v = float(np.hypot(self.velocity[2 * foot], self.velocity[2 * foot + 1]))
        if self.foot_speed is not None:
            v = min(v, float(self.foot_speed[foot]))
        return v
