"""SO(3) kernels on caller-owned buffers (numba): the left increment, the logarithm and the
orthonormality error.

The compiled twins of :func:`screwkin.pose.exp_so3` (applied on the left),
:func:`screwkin.pose.log_so3` and :func:`screwkin.pose.orthonormality_error`.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["exp_left", "log_so3", "rotation_error"]


@njit(cache=True)
def exp_left(w, R, out):  # pragma: no cover - compiled
    """``out = exp([w]x) R``: a left increment of the rotation ``R`` by the rotation vector
    ``w`` (rad), with ``exp([w]x) = I + a [w]x + b [w]x^2``, ``a = sin t / t``,
    ``b = (1 - cos t) / t^2``, ``t = |w|`` (Taylor series below ``t = 1e-4``).

    ``out`` must not alias ``R``.
    """
    t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    if t2 < 1e-8:
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    else:
        t = math.sqrt(t2)
        a = math.sin(t) / t
        b = (1.0 - math.cos(t)) / t2
    x, y, z = w[0], w[1], w[2]
    E00 = 1.0 - b * (y * y + z * z)
    E11 = 1.0 - b * (x * x + z * z)
    E22 = 1.0 - b * (x * x + y * y)
    E01 = -a * z + b * x * y
    E10 = a * z + b * x * y
    E02 = a * y + b * x * z
    E20 = -a * y + b * x * z
    E12 = -a * x + b * y * z
    E21 = a * x + b * y * z
    for c in range(3):
        r0, r1, r2 = R[0, c], R[1, c], R[2, c]
        out[0, c] = E00 * r0 + E01 * r1 + E02 * r2
        out[1, c] = E10 * r0 + E11 * r1 + E12 * r2
        out[2, c] = E20 * r0 + E21 * r1 + E22 * r2


@njit(cache=True)
def log_so3(R, out):  # pragma: no cover - compiled
    """Rotation vector ``w`` of the rotation ``R`` into ``out`` (3,), ``|w| <= pi`` (rad): the
    compiled twin of :func:`screwkin.pose.log_so3`, with the same formulas.

    With ``c = (tr R - 1) / 2`` and ``v = vee(R - R^T) = 2 sin(t) u``, ``t = atan2(|v| / 2, c)``
    (well conditioned at every angle) and ``w = t v / (2 sin t)``; below ``t = 1e-4`` the factor is
    its series ``1/2 + t^2/12 + 7 t^4/720``; within ``1e-3`` of ``pi`` the axis ``u`` comes from
    the largest column of the symmetric part ``(R + R^T)/2 - c I = (1 - c) u u^T`` and its sign
    from ``v``.
    """
    c = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0
    c = min(max(c, -1.0), 1.0)
    v0 = R[2, 1] - R[1, 2]
    v1 = R[0, 2] - R[2, 0]
    v2 = R[1, 0] - R[0, 1]
    t = math.atan2(math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) / 2.0, c)
    if t < 1e-4:
        k = 0.5 + t * t / 12.0 + 7.0 * t**4 / 720.0
        out[0], out[1], out[2] = k * v0, k * v1, k * v2
    elif t > math.pi - 1e-3:
        best, idx = -math.inf, 0
        for i in range(3):
            bii = (R[i, i] - c) / (1.0 - c)
            if bii > best:
                best, idx = bii, i
        u0 = 0.5 * (R[0, idx] + R[idx, 0]) - (c if idx == 0 else 0.0)
        u1 = 0.5 * (R[1, idx] + R[idx, 1]) - (c if idx == 1 else 0.0)
        u2 = 0.5 * (R[2, idx] + R[idx, 2]) - (c if idx == 2 else 0.0)
        nrm = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        sgn = 1.0 if (u0 * v0 + u1 * v1 + u2 * v2) >= 0 else -1.0
        f = sgn * t / nrm
        out[0], out[1], out[2] = f * u0, f * u1, f * u2
    else:
        k = t / (2.0 * math.sin(t))
        out[0], out[1], out[2] = k * v0, k * v1, k * v2


@njit(cache=True)
def rotation_error(R):  # pragma: no cover - compiled
    """``max(|R^T R - I|_max, |det R - 1|)`` of one 3x3 (``inf`` if an entry is not finite);
    the compiled twin of :func:`screwkin.pose.orthonormality_error`."""
    e = 0.0
    for i in range(3):
        for j in range(3):
            if not math.isfinite(R[i, j]):
                return math.inf
            s = R[0, i] * R[0, j] + R[1, i] * R[1, j] + R[2, i] * R[2, j]
            e = max(e, abs(s - 1.0) if i == j else abs(s))
    d = (
        R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1])
        - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
        + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0])
    )
    return max(e, abs(d - 1.0))
