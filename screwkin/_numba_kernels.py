"""Small compiled (numba) kernels shared by the fast paths: dense LU, cofactors, SO(3).

Private to screwkin. The callers are the scalar-loop fast paths of the robot models
(:mod:`screwkin.manipulators.tsai_tahmasebi._compiled`,
:mod:`screwkin.manipulators.gough_stewart._compiled`) and, once this
module is loaded, the single-pose check of :class:`screwkin.pose.Pose` (:func:`pose_ok`; before
that ``Pose`` uses its plain-Python twin, so ``import screwkin`` does not import numba). Every
kernel works on caller-owned buffers where that saves an allocation in a hot loop, and none of
them divides by zero.

Numba's on-disk cache (``cache=True``) keys a compiled function on its own source file only:
after editing a kernel here, delete the ``__pycache__/*.nbi``/``*.nbc`` files of the modules that
call it (or touch those modules), or they keep running the copy they were compiled with.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "cofactors",
    "cofactors_by_minors",
    "det",
    "exp_left",
    "lu",
    "lu_solve",
    "pose_ok",
    "rotation_error",
]


@njit(cache=True)
def lu(A, n, perm):  # pragma: no cover - compiled
    """In-place LU with partial pivoting of ``A[:n, :n]``.

    On return the strict lower triangle of ``A`` holds the multipliers (unit diagonal implied),
    the upper triangle ``U``, and ``perm`` (int64, ``(n,)``) the row order: ``P A = L U`` with
    row ``i`` of ``P A`` equal to row ``perm[i]`` of ``A``. A zero pivot is skipped (no
    division), so the factorisation of a singular matrix still gives its determinant, 0.

    Returns
    -------
    det : float
        ``det(A) = sign(P) prod_k U_kk``.
    ratio : float
        ``min_k |U_kk| / max_k |U_kk|`` (0 when a pivot is zero): a cheap conditioning test.
    """
    det = 1.0
    pmax = 0.0
    pmin = np.inf
    for k in range(n):
        perm[k] = k
    for k in range(n):
        piv = k
        big = abs(A[k, k])
        for r in range(k + 1, n):
            v = abs(A[r, k])
            if v > big:
                big = v
                piv = r
        if piv != k:
            for c in range(n):
                t = A[k, c]
                A[k, c] = A[piv, c]
                A[piv, c] = t
            t2 = perm[k]
            perm[k] = perm[piv]
            perm[piv] = t2
            det = -det
        d = A[k, k]
        det *= d
        pmax = max(pmax, abs(d))
        pmin = min(pmin, abs(d))
        if d == 0.0:
            continue
        for r in range(k + 1, n):
            f = A[r, k] / d
            A[r, k] = f
            if f != 0.0:
                for c in range(k + 1, n):
                    A[r, c] -= f * A[k, c]
    ratio = pmin / pmax if pmax > 0.0 else 0.0
    return det, ratio


@njit(cache=True)
def lu_solve(LU, n, perm, b, x):  # pragma: no cover - compiled
    """Solve ``A x = b`` from the factors of :func:`lu` (all pivots non-zero; ``x`` may not
    alias ``b``): forward substitution on ``b[perm]``, then back substitution."""
    for i in range(n):
        s = b[perm[i]]
        for j in range(i):
            s -= LU[i, j] * x[j]
        x[i] = s
    for i in range(n - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, n):
            s -= LU[i, j] * x[j]
        x[i] = s / LU[i, i]


@njit(cache=True)
def det(A, n, work, perm):  # pragma: no cover - compiled
    """Determinant of ``A[:n, :n]`` by :func:`lu` on a copy in ``work`` (``A`` is unchanged)."""
    for i in range(n):
        for j in range(n):
            work[i, j] = A[i, j]
    d, _ = lu(work, n, perm)
    return d


@njit(cache=True)
def cofactors_by_minors(M, n, C, work, sub, perm):  # pragma: no cover - compiled
    """Cofactor matrix ``C[i, j] = (-1)^(i+j) det(M without row i and column j)`` of the
    ``n x n`` ``M`` from explicit minors (exact also at a singular ``M``; ``adj(M) = C^T``).

    ``sub`` is an ``(n-1, n-1)`` buffer, ``work`` at least that large.
    """
    for i in range(n):
        for j in range(n):
            ri = 0
            for r in range(n):
                if r == i:
                    continue
                ci = 0
                for c in range(n):
                    if c == j:
                        continue
                    sub[ri, ci] = M[r, c]
                    ci += 1
                ri += 1
            m = det(sub, n - 1, work, perm)
            C[i, j] = m if (i + j) % 2 == 0 else -m


@njit(cache=True)
def cofactors(M, C, work, sub, perm):  # pragma: no cover - compiled
    """Cofactor matrix ``C`` of the 6x6 ``M`` (``C = det(M) M^-T`` when regular); returns
    ``det(M)``.

    Uses ``det(M) M^-T`` from one LU when ``M`` is well conditioned (pivot ratio above
    ``1e-6``) and :func:`cofactors_by_minors` otherwise (exact also at a singular ``M``).
    """
    for i in range(6):
        for j in range(6):
            work[i, j] = M[i, j]
    d, ratio = lu(work, 6, perm)
    if ratio > 1e-6:
        e = np.zeros(6)
        x = np.empty(6)
        for j in range(6):
            for i in range(6):
                e[i] = 0.0
            e[j] = 1.0
            lu_solve(work, 6, perm, e, x)
            for i in range(6):
                # (M^-1)[i, j] -> C[j, i] = det * (M^-1)[i, j]
                C[j, i] = d * x[i]
        return d
    cofactors_by_minors(M, 6, C, work, sub, perm)
    return det(M, 6, work, perm)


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


@njit(cache=True)
def pose_ok(p, R, tol):  # pragma: no cover - compiled
    """True when the position ``p`` (3,) is finite and ``rotation_error(R) <= tol``: the compiled
    single-pose check of :class:`screwkin.pose.Pose` (twin of
    ``screwkin.pose._python_rotation_ok``, which accepts exactly the same poses)."""
    for i in range(3):
        if not math.isfinite(p[i]):
            return False
    return rotation_error(R) <= tol
