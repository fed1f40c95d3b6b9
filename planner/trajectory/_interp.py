"""Interpolation helpers: the SO(3) left Jacobian and Hermite polynomial segments.

A rotation written in exponential coordinates about a base orientation,
``R(t) = exp([phi(t)]x) R_k``, has the spatial (base-frame) angular velocity

.. math:: \\omega = J_l(\\phi)\\,\\dot\\phi, \\qquad
          J_l(\\phi) = I + a(\\theta)[\\phi]_\\times + b(\\theta)[\\phi]_\\times^2,

with ``theta = |phi|``, ``a = (1 - cos theta) / theta^2`` and ``b = (theta - sin theta) /
theta^3``; differentiating once more,

.. math:: \\dot\\omega = J_l(\\phi)\\,\\ddot\\phi + DJ_l(\\phi)[\\dot\\phi]\\,\\dot\\phi .

These are the only SO(3) facts the trajectory interpolants need; they are kept here so that
:mod:`planner.trajectory.result` and :mod:`planner.trajectory.path` share one implementation.
"""

from __future__ import annotations

import numpy as np

from screwkin.pose import hat

__all__ = [
    "hermite_coefficients",
    "left_jacobian",
    "left_jacobian_derivative",
    "polynomial_derivatives",
]

_SERIES = 0.1


def _coefficients(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``a, b`` and ``a1 = a'(theta)/theta``, ``b1 = b'(theta)/theta`` per rotation vector."""
    t2 = np.einsum("...i,...i->...", phi, phi)
    t = np.sqrt(t2)
    small = t < _SERIES
    ts = np.where(small, 1.0, t)
    c, s = np.cos(ts), np.sin(ts)
    a = np.where(small, 0.5 - t2 / 24 + t2**2 / 720 - t2**3 / 40320, (1 - c) / ts**2)
    b = np.where(small, 1 / 6 - t2 / 120 + t2**2 / 5040 - t2**3 / 362880, (ts - s) / ts**3)
    a1 = np.where(
        small,
        -1 / 12 + t2 / 180 - t2**2 / 6720 + t2**3 / 453600,
        s / ts**3 - 2 * (1 - c) / ts**4,
    )
    b1 = np.where(
        small,
        -1 / 60 + t2 / 1260 - t2**2 / 60480 + t2**3 / 4989600,
        (1 - c) / ts**4 - 3 * (ts - s) / ts**5,
    )
    return a, b, a1, b1


def left_jacobian(phi: np.ndarray) -> np.ndarray:
    """Left Jacobian ``J_l(phi)`` of SO(3), ``(..., 3, 3)`` for ``phi`` ``(..., 3)`` (rad)."""
    phi = np.asarray(phi, dtype=float)
    a, b, _, _ = _coefficients(phi)
    K = hat(phi)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def left_jacobian_derivative(phi: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Directional derivative ``DJ_l(phi)[d] = d/dt J_l(phi + t d)`` at ``t = 0``.

    .. math:: DJ_l = a_1 (\\phi\\cdot d)[\\phi] + a[d] + b_1(\\phi\\cdot d)[\\phi]^2
              + b([d][\\phi] + [\\phi][d]),

    with ``a_1 = a'(theta)/theta``, ``b_1 = b'(theta)/theta`` (smooth series near zero).
    """
    phi = np.asarray(phi, dtype=float)
    d = np.asarray(d, dtype=float)
    a, b, a1, b1 = _coefficients(phi)
    pd = np.einsum("...i,...i->...", phi, d)[..., None, None]
    K, D = hat(phi), hat(d)
    a, b = a[..., None, None], b[..., None, None]
    a1, b1 = a1[..., None, None], b1[..., None, None]
    return a1 * pd * K + a * D + b1 * pd * (K @ K) + b * (D @ K + K @ D)


def _boundary_matrix(degree: int) -> np.ndarray:
    """Rows: value, first (and second) derivative in ``u`` of ``sum c_j u^j`` at u = 0 and 1."""
    n = degree + 1
    order = (degree + 1) // 2
    rows = []
    for u in (0.0, 1.0):
        for k in range(order):
            row = np.zeros(n)
            for j in range(k, n):
                coef = np.prod(np.arange(j - k + 1, j + 1, dtype=float)) if k else 1.0
                row[j] = coef * (u ** (j - k) if j > k else 1.0)
            rows.append(row)
    return np.array(rows)


_INVERSE = {deg: np.linalg.inv(_boundary_matrix(deg)) for deg in (3, 5)}


def hermite_coefficients(
    start: list[np.ndarray], end: list[np.ndarray], h: np.ndarray
) -> np.ndarray:
    """Polynomial coefficients in ``u = tau / h`` of Hermite segments.

    Parameters
    ----------
    start, end
        ``[value, d/dtau, d2/dtau2]`` (cubic: the first two) at the segment ends, each
        ``(K, dim)``.
    h
        Segment durations ``(K,)``.

    Returns
    -------
    numpy.ndarray
        ``(K, degree + 1, dim)`` coefficients ``c_j`` of ``x(u) = sum_j c_j u^j``.
    """
    order = len(start)
    degree = 2 * order - 1
    hh = h[:, None]
    scaled = [start[k] * hh**k for k in range(order)] + [end[k] * hh**k for k in range(order)]
    rhs = np.stack(scaled, axis=1)
    return np.einsum("ij,kjd->kid", _INVERSE[degree], rhs)


def polynomial_derivatives(coef: np.ndarray, u: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Value and first two ``tau``-derivatives of polynomial segments.

    Parameters
    ----------
    coef
        ``(N, degree + 1, dim)`` coefficients of each sample's segment (in ``u``).
    u
        ``(N,)`` normalised local times in ``[0, 1]``.
    h
        ``(N,)`` segment durations.

    Returns
    -------
    numpy.ndarray
        ``(3, N, dim)``: ``x``, ``dx/dtau``, ``d2x/dtau2``.
    """
    n = coef.shape[1]
    j = np.arange(n, dtype=float)
    up = u[:, None] ** j
    d1 = np.zeros_like(up)
    d1[:, 1:] = j[1:] * up[:, :-1]
    d2 = np.zeros_like(up)
    d2[:, 2:] = j[2:] * (j[2:] - 1) * up[:, :-2]
    x = np.einsum("nj,njd->nd", up, coef)
    dx = np.einsum("nj,njd->nd", d1, coef) / h[:, None]
    ddx = np.einsum("nj,njd->nd", d2, coef) / h[:, None] ** 2
    return np.stack([x, dx, ddx])
