"""Screws: construction, the reciprocal product, axis and pitch, frame changes, eq. (4).

A screw is a 6-vector in axis coordinates, ``[s; s_o x s + pitch * s]`` (eq. 1 of the reference
paper), with ``s`` the direction of its axis and ``s_o`` any point on it, both in the frame the
screw is expressed in. A twist is ``[omega; v_O]`` and a wrench ``[f; m_O]``, both about the
frame's origin O; a screw of infinite pitch is ``[0; s]`` (a pure translation or a couple).

The *reciprocal product* (eq. 3) is the virtual power of a wrench on a twist,

.. math:: \\$_r^T \\$ = \\mathbf{s}_r \\cdot \\mathbf{m} + \\mathbf{m}_r \\cdot \\mathbf{s},

and two screws are reciprocal when it vanishes. It is invariant under a change of frame.

Every function accepts numpy arrays of shape ``(..., 6)`` (broadcast over leading axes) or
CasADi ``6 x 1`` expressions and returns the same kind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .backend import (
    as_vector,
    concat,
    cross,
    dot,
    fmax,
    head,
    is_symbolic,
    matvec,
    norm,
    tail,
    where,
)
from .errors import DegenerateGeometryError, InvalidInputError
from .pose import Pose, hat

__all__ = [
    "ScrewAxis",
    "adjoint",
    "common_perpendicular",
    "geometric_reciprocity",
    "intensity",
    "is_reciprocal",
    "line",
    "plucker_line",
    "reciprocal_product",
    "reciprocity_matrix",
    "screw",
    "screw_axis",
    "shift_reference",
    "swap_halves",
    "transform",
]

#: Directions shorter than this are treated as zero. It is also the one infinite-pitch threshold:
#: a screw ``[w; v]`` has infinite pitch when ``|w| <= DIRECTION_EPS * max(1, |v|)``
#: (:func:`intensity`, :func:`screw_axis`).
DIRECTION_EPS = 1e-12

#: Default absolute tolerance of :func:`is_reciprocal` for unit screws.
RECIPROCITY_TOL = 1e-9

#: ``Delta`` of eq. (3): ``reciprocal_product(a, b) = a @ DELTA @ b``.
DELTA = np.block([[np.zeros((3, 3)), np.eye(3)], [np.eye(3), np.zeros((3, 3))]])


def _unit(direction: Any, name: str) -> Any:
    d = as_vector(direction, 3, name)
    n = norm(d)
    if is_symbolic(d):
        return d / n
    if np.any(n < DIRECTION_EPS):
        raise DegenerateGeometryError(
            f"{name} has zero length ({np.min(n):.3g}); a screw axis needs a non-zero direction"
        )
    return d / n[..., None]


def screw(direction: Any, point: Any, pitch: float = 0.0) -> Any:
    """Unit screw on the axis through ``point`` along ``direction`` (eq. 1).

    .. math:: \\hat\\$ = [\\mathbf{s};\\ \\mathbf{s}_o \\times \\mathbf{s} + \\lambda \\mathbf{s}],
              \\qquad \\mathbf{s} = \\text{direction} / |\\text{direction}|

    Parameters
    ----------
    direction
        Direction of the axis, ``(..., 3)``; normalised here (any non-zero length).
    point
        Any point on the axis, metres, ``(..., 3)``. Ignored for infinite pitch.
    pitch
        Pitch ``lambda`` in metres per radian; ``math.inf`` gives the free vector ``[0; s]``.

    Returns
    -------
    numpy.ndarray or casadi.SX
        ``(..., 6)`` unit screw, or a ``6 x 1`` expression.

    Raises
    ------
    DegenerateGeometryError
        If the direction is (numerically) zero.
    InvalidInputError
        On wrong shapes or non-finite entries.
    """
    s = _unit(direction, "direction")
    if not is_symbolic(pitch):
        pitch = float(pitch)
        if math.isnan(pitch):
            raise DegenerateGeometryError("pitch is NaN; give a finite pitch or math.inf")
        if math.isinf(pitch):
            return concat(0.0 * s, s)
    p = as_vector(point, 3, "point")
    return concat(s, cross(p, s) + pitch * s)


def line(direction: Any, point: Any) -> Any:
    """Unit zero-pitch screw: the line through ``point`` along ``direction``."""
    return screw(direction, point, 0.0)


def reciprocal_product(a: Any, b: Any) -> Any:
    """Reciprocal (orthogonal) product of eq. (3): ``a[:3]·b[3:] + a[3:]·b[:3]``.

    Zero means the screws are reciprocal: a wrench on ``a`` does no work on a twist on ``b``.
    Broadcasts over leading axes; symmetric in its arguments; invariant under :func:`transform`.
    """
    a = as_vector(a, 6, "a")
    b = as_vector(b, 6, "b")
    return dot(head(a), tail(b)) + dot(tail(a), head(b))


def swap_halves(s: Any) -> Any:
    """``Delta s``: the screw with its two halves exchanged, ``[s[3:]; s[:3]]``.

    ``swap_halves(a) @ b == reciprocal_product(a, b)``, so a wrench ``r`` becomes the row
    ``swap_halves(r)`` that maps twists to virtual power (a row of ``J_x``, eq. 6). Works on
    ``(..., 6)`` arrays (so ``(k, 6)`` rows), ``6 x 1`` CasADi vectors and ``k x 6`` CasADi
    matrices of rows (``k = 1`` included: a ``1 x 6`` row stays a row).
    """
    if is_symbolic(s):
        if s.shape == (6, 1):
            return ca.vertcat(s[3:6], s[0:3])
        if s.shape[1] == 6:
            return ca.horzcat(s[:, 3:6], s[:, 0:3])
        raise InvalidInputError("s", f"expected a 6-vector or k x 6 rows, got {s.shape}")
    s = as_vector(s, 6, "s")
    return np.concatenate([s[..., 3:6], s[..., 0:3]], axis=-1)


def reciprocity_matrix(A: Any, B: Any) -> Any:
    """All pairwise reciprocal products ``A_i^T Delta B_j`` of the rows of ``A`` and ``B``.

    ``A`` is ``(k, 6)``, ``B`` is ``(l, 6)``; the result is ``(k, l)``.
    """
    if is_symbolic(A, B):
        return ca.mtimes(ca.mtimes(A, ca.DM(DELTA)), B.T)
    return np.asarray(A, dtype=float) @ DELTA @ np.asarray(B, dtype=float).T


def is_reciprocal(a: Any, b: Any, tol: float = RECIPROCITY_TOL) -> Any:
    """True where ``|reciprocal_product(a, b)| <= tol * |a| * |b|`` (numeric only).

    The tolerance is relative to the screws' sizes, so intensities do not matter; for unit screws
    with axes near the origin it is an absolute tolerance on eq. (3).
    """
    a = as_vector(a, 6, "a")
    b = as_vector(b, 6, "b")
    scale = np.maximum(norm(a) * norm(b), np.finfo(float).tiny)
    return np.abs(reciprocal_product(a, b)) <= tol * scale


def intensity(s: Any) -> Any:
    """Intensity ``rho`` of ``rho * unit``: ``|s[:3]|``, or ``|s[3:]|`` at infinite pitch.

    A screw counts as infinite-pitch when ``|s[:3]| <= DIRECTION_EPS * max(1, |s[3:]|)``
    (:data:`DIRECTION_EPS`; the same rule as :func:`screw_axis`). Numeric ``(..., 6)`` gives
    ``(...)``; a CasADi ``6 x 1`` gives a scalar expression (``if_else`` on the same rule).
    """
    s = as_vector(s, 6, "s")
    w, v = norm(head(s)), norm(tail(s))
    return where(w > DIRECTION_EPS * fmax(1.0, v), w, v)


@dataclass(frozen=True)
class ScrewAxis:
    """Geometry of a screw: its axis, pitch and intensity.

    Attributes
    ----------
    direction
        Unit direction of the axis, ``(..., 3)``.
    point
        Point of the axis nearest to the frame origin, metres (zeros for infinite pitch).
    pitch
        Pitch in metres per radian (``inf`` for ``[0; s]``).
    intensity
        ``rho`` such that ``s = rho * screw(direction, point, pitch)``.
    """

    direction: Any
    point: Any
    pitch: Any
    intensity: Any


def screw_axis(s: Any) -> ScrewAxis:
    """Direction, nearest point, pitch and intensity of a screw (inverse of :func:`screw`).

    For ``s = rho [d; m]`` with ``|d| = 1``: ``pitch = d·m``, and the point of the axis nearest
    the origin is ``d x m`` (since ``m = s_o x d + pitch d``). A pure ``[0; v]`` has infinite
    pitch and direction ``v/|v|``. The CasADi path assumes a finite pitch.

    Raises
    ------
    DegenerateGeometryError
        For the zero screw.
    """
    s = as_vector(s, 6, "s")
    w, v = head(s), tail(s)
    if is_symbolic(s):
        rho = ca.norm_2(w)
        d = w / rho
        m = v / rho
        return ScrewAxis(d, ca.cross(d, m), ca.dot(d, m), rho)
    wn, vn = norm(w), norm(v)
    if np.any(np.maximum(wn, vn) < DIRECTION_EPS):
        raise DegenerateGeometryError("the zero screw has no axis")
    finite = wn > DIRECTION_EPS * np.maximum(1.0, vn)
    rho = np.where(finite, wn, vn)
    safe_w = np.where(finite[..., None], w / np.where(finite, wn, 1.0)[..., None], 0.0)
    m = v / rho[..., None]
    direction = np.where(finite[..., None], safe_w, m)
    pitch = np.where(finite, dot(safe_w, m), np.inf)
    point = np.where(finite[..., None], cross(safe_w, m), 0.0)
    return ScrewAxis(direction, point, pitch, rho)


def plucker_line(s: Any) -> Any:
    """The axis of a finite-pitch screw as a unit Plücker line ``[d; p x d]``, ``(..., 6)``."""
    ax = screw_axis(s)
    return concat(ax.direction, cross(ax.point, ax.direction))


def shift_reference(s: Any, point: Any) -> Any:
    """The same screw with its moment taken about ``point`` instead of the origin.

    ``[w; v] -> [w; v - point x w]`` (for a twist, ``v_Q = v_O + omega x Q``).
    """
    s = as_vector(s, 6, "s")
    q = as_vector(point, 3, "point")
    return concat(head(s), tail(s) - cross(q, head(s)))


def adjoint(pose: Pose) -> Any:
    """Adjoint matrix of ``pose``: maps screws in the platform frame to the base frame.

    .. math:: \\mathrm{Ad}_T = \\begin{bmatrix} R & 0 \\\\ [p]_\\times R & R \\end{bmatrix}

    Twists ``[omega; v]`` and wrenches ``[f; m]`` are both line-first and transform alike.
    Shape ``(..., 6, 6)`` (or ``6 x 6`` CasADi).
    """
    R, p = pose.rotation, pose.position
    if pose.is_symbolic:
        Z = ca.DM.zeros(3, 3)
        return ca.vertcat(ca.horzcat(R, Z), ca.horzcat(ca.mtimes(ca.skew(p), R), R))
    top = np.concatenate([R, np.zeros_like(R)], axis=-1)
    bottom = np.concatenate([hat(p) @ R, R], axis=-1)
    return np.concatenate([top, bottom], axis=-2)


def transform(pose: Pose, s: Any) -> Any:
    """Express in the base frame a screw given in the frame ``pose`` (``Ad_T s``)."""
    s = as_vector(s, 6, "s")
    R, p = pose.rotation, pose.position
    w = matvec(R, head(s))
    return concat(w, matvec(R, tail(s)) + cross(p, w))


def common_perpendicular(a: Any, b: Any) -> tuple[Any, Any]:
    """Offset ``a`` and twist angle ``alpha`` between the axes of two finite-pitch screws.

    ``a >= 0`` is the length of the common perpendicular leading from the axis of ``a`` to that of
    ``b``, and ``alpha`` the angle from the first axis to the second about that perpendicular
    (right-hand rule), in ``[0, pi]`` when the axes intersect (perpendicular ``d_a x d_b``).
    Parallel axes have ``alpha`` of 0 or pi and the perpendicular pointing from one to the other.
    Numeric only.
    """
    A, B = screw_axis(a), screw_axis(b)
    if np.any(np.isinf(A.pitch)) or np.any(np.isinf(B.pitch)):
        raise DegenerateGeometryError("infinite-pitch screws have no axis line; use finite pitches")
    da, db = A.direction, B.direction
    c = cross(da, db)
    cn = norm(c)
    delta = B.point - A.point
    parallel = cn < 1e-9
    n_skew = c / np.where(parallel, 1.0, cn)[..., None]
    offset_skew = dot(delta, n_skew)
    # orient the perpendicular from axis a to axis b so that the offset is non-negative
    sign = np.where(offset_skew < 0, -1.0, 1.0)
    n_skew = sign[..., None] * n_skew
    perp = delta - dot(delta, da)[..., None] * da
    pn = norm(perp)
    n_par = np.where((pn > 1e-15)[..., None], perp / np.where(pn > 1e-15, pn, 1.0)[..., None], 0.0)
    n = np.where(parallel[..., None], n_par, n_skew)
    offset = np.where(parallel, pn, np.abs(offset_skew))
    alpha = np.arctan2(dot(cross(da, db), n), dot(da, db))
    return offset, alpha


def geometric_reciprocity(a: Any, b: Any) -> Any:
    """Left side of eq. (4), ``(lambda_a + lambda_b) cos(alpha) - a sin(alpha)``.

    For unit finite-pitch screws this equals :func:`reciprocal_product` (a test checks it on random
    screws), so it vanishes exactly when the screws are reciprocal.
    """
    A, B = screw_axis(a), screw_axis(b)
    offset, alpha = common_perpendicular(a, b)
    return (A.pitch + B.pitch) * np.cos(alpha) - offset * np.sin(alpha)
