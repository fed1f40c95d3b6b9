"""The numeric core of TOPP-RA: controllable sets (backward) and the greedy forward pass.

Stage ``i`` of the discretised problem has the variables ``u = sddot`` (constant on
``[s_i, s_{i+1}]``) and ``x = sdot^2`` at ``s_i``, with ``x_{i+1} = x + 2 delta_i u``. Every
path constraint of the stage is a half-plane ``A u + B x <= C`` (rows built by
:mod:`planner.topp.toppath`); in addition ``0 <= x <= x_cap`` and ``x_{i+1}`` must lie in the
controllable set ``K_{i+1}``.

Backward pass: ``K_i`` is the projection on the ``x`` axis of the stage polygon, computed exactly
by Fourier-Motzkin elimination of ``u``: for each pair of an upper line (``A_j > 0``) and a lower
line (``A_k < 0``),

.. math:: \\big((-A_k) B_j + A_j B_k\\big)\\, x \\le (-A_k) C_j + A_j C_k ,

together with the lines that do not involve ``u``. This is closed-form vertex enumeration of the
2-D LPs ``max/min x`` (no division by small coefficients, no iteration); a stage with ``m_+``
upper and ``m_-`` lower lines costs ``O(m_+ m_-)``.

Forward pass: from ``x_0``, take the largest ``u`` the stage allows (a 1-D LP: the smallest
``(C_j - B_j x)/A_j`` over upper lines), then clip ``x_{i+1}`` into ``K_{i+1}`` against rounding.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["backward_pass", "forward_pass"]


@njit(cache=True)
def _project(A, B, C, m, d, lo_next, hi_next, x_cap):
    """``[min x, max x]`` over ``{A u + B x <= C} ∩ {lo_next <= x + 2 d u <= hi_next}``."""
    lo = 0.0
    hi = x_cap
    nrow = m + 2
    Aa = np.empty(nrow)
    Ba = np.empty(nrow)
    Ca = np.empty(nrow)
    for r in range(m):
        Aa[r] = A[r]
        Ba[r] = B[r]
        Ca[r] = C[r]
    Aa[m] = 2.0 * d
    Ba[m] = 1.0
    Ca[m] = hi_next
    Aa[m + 1] = -2.0 * d
    Ba[m + 1] = -1.0
    Ca[m + 1] = -lo_next
    for r in range(nrow):
        if Aa[r] == 0.0:
            e = Ba[r]
            f = Ca[r]
            if e > 0.0:
                hi = min(hi, f / e)
            elif e < 0.0:
                lo = max(lo, f / e)
            elif f < 0.0:
                return 1.0, 0.0
    for j in range(nrow):
        if Aa[j] <= 0.0:
            continue
        for k in range(nrow):
            if Aa[k] >= 0.0:
                continue
            e = -Aa[k] * Ba[j] + Aa[j] * Ba[k]
            f = -Aa[k] * Ca[j] + Aa[j] * Ca[k]
            if e > 0.0:
                hi = min(hi, f / e)
            elif e < 0.0:
                lo = max(lo, f / e)
            elif f < 0.0:
                return 1.0, 0.0
    return lo, hi


@njit(cache=True)
def backward_pass(A, B, C, deltas, x_cap, x_end):
    """Controllable sets ``K (N+1, 2)`` and the first stage that is empty (``-1`` if none).

    Parameters
    ----------
    A, B, C
        ``(N, m)`` stage rows ``A u + B x <= C``.
    deltas
        ``(N,)`` interval lengths ``s_{i+1} - s_i``.
    x_cap
        ``(N,)`` upper bound on ``x`` at each stage (a large number where unbounded).
    x_end
        Required ``sdot^2`` at ``s = 1``.
    """
    N, m = A.shape
    K = np.zeros((N + 1, 2))
    K[N, 0] = x_end
    K[N, 1] = x_end
    for i in range(N - 1, -1, -1):
        lo, hi = _project(A[i], B[i], C[i], m, deltas[i], K[i + 1, 0], K[i + 1, 1], x_cap[i])
        if lo > hi:
            # Tolerate rounding-level crossings; report a real gap.
            if lo - hi <= 1e-12 * max(1.0, abs(hi)):
                lo = hi
            else:
                K[i, 0] = lo
                K[i, 1] = hi
                return K, i
        K[i, 0] = lo
        K[i, 1] = hi
    return K, -1


@njit(cache=True)
def forward_pass(A, B, C, deltas, K, x_start):
    """Greedy forward pass: ``x (N+1,)`` (``sdot^2`` at the gridpoints) and ``u (N,)``."""
    N, m = A.shape
    x = np.zeros(N + 1)
    u = np.zeros(N)
    x[0] = min(max(x_start, K[0, 0]), K[0, 1])
    for i in range(N):
        xi = x[i]
        d = deltas[i]
        umax = (K[i + 1, 1] - xi) / (2.0 * d)
        for r in range(m):
            a = A[i, r]
            if a > 0.0:
                res = C[i, r] - B[i, r] * xi
                scale = abs(C[i, r]) + abs(B[i, r] * xi)
                if 0.0 > res > -1e-12 * scale:
                    res = 0.0
                umax = min(umax, res / a)
        xn = xi + 2.0 * d * umax
        xn = min(max(xn, K[i + 1, 0]), K[i + 1, 1])
        x[i + 1] = xn
        u[i] = (xn - xi) / (2.0 * d)
    return x, u
