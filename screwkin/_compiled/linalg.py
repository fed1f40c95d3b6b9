"""Dense LU, determinants and cofactors of small matrices, on caller-owned buffers (numba).

Numba's on-disk cache (``cache=True``) keys a compiled function on its own source file only:
after editing a kernel here, delete the ``__pycache__/*.nbi``/``*.nbc`` files of the modules that
call it (or touch those modules), or they keep running the copy they were compiled with.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["cofactors", "cofactors_by_minors", "det", "lu", "lu_solve"]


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
