"""Compiled (numba) fast path of the Gough-Stewart model.

Scalar-loop versions of the same formulas as the reference implementation in
:mod:`screwkin.manipulators.gough_stewart`, for the one-pose calls of a control loop:
``evaluate`` and ``forward_kinematics``. Tests check them against the reference path.
"""

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def _det_n(M):  # pragma: no cover - compiled
    """Determinant by Gaussian elimination with partial pivoting (small square M)."""
    A = M.copy()
    n = A.shape[0]
    det = 1.0
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[piv, c]):
                piv = r
        if A[piv, c] == 0.0:
            return 0.0
        if piv != c:
            for k in range(n):
                A[c, k], A[piv, k] = A[piv, k], A[c, k]
            det = -det
        det *= A[c, c]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            for k in range(c, n):
                A[r, k] -= f * A[c, k]
    return det


@njit(cache=True, error_model="numpy")
def _solve_n(M, b):  # pragma: no cover - compiled
    """Solve M x = b by Gaussian elimination with partial pivoting (M non-singular)."""
    A = M.copy()
    x = b.copy()
    n = A.shape[0]
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[piv, c]):
                piv = r
        if piv != c:
            for k in range(n):
                A[c, k], A[piv, k] = A[piv, k], A[c, k]
            x[c], x[piv] = x[piv], x[c]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            for k in range(c, n):
                A[r, k] -= f * A[c, k]
            x[r] -= f * x[c]
    for c in range(n - 1, -1, -1):
        acc = x[c]
        for k in range(c + 1, n):
            acc -= A[c, k] * x[k]
        x[c] = acc / A[c, c]
    return x


@njit(cache=True, error_model="numpy")
def _adjugate6(M):  # pragma: no cover - compiled
    """adj(M) from the 36 cofactors (exact also when M is singular)."""
    adj = np.empty((6, 6))
    minor = np.empty((5, 5))
    for i in range(6):
        for j in range(6):
            ri = 0
            for r in range(6):
                if r == i:
                    continue
                ci = 0
                for c in range(6):
                    if c == j:
                        continue
                    minor[ri, ci] = M[r, c]
                    ci += 1
                ri += 1
            adj[j, i] = (-1.0) ** (i + j) * _det_n(minor)
    return adj


@njit(cache=True, error_model="numpy")
def _fast_state(p, R, A, B, L):  # pragma: no cover - compiled
    """q (6,), Jx (6, 6), M (6, 6) (moments over L), det M, row norms of M, margin."""
    q = np.empty(6)
    Jx = np.empty((6, 6))
    M = np.empty((6, 6))
    norms = np.empty(6)
    prod = 1.0
    for i in range(6):
        b0 = R[0, 0] * B[i, 0] + R[0, 1] * B[i, 1] + R[0, 2] * B[i, 2]
        b1 = R[1, 0] * B[i, 0] + R[1, 1] * B[i, 1] + R[1, 2] * B[i, 2]
        b2 = R[2, 0] * B[i, 0] + R[2, 1] * B[i, 1] + R[2, 2] * B[i, 2]
        d0, d1, d2 = p[0] + b0 - A[i, 0], p[1] + b1 - A[i, 1], p[2] + b2 - A[i, 2]
        li = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        q[i] = li
        if li <= 1e-9:
            return q, Jx, M, 0.0, norms, -1.0 - i
        s0, s1, s2 = d0 / li, d1 / li, d2 / li
        m0, m1, m2 = b1 * s2 - b2 * s1, b2 * s0 - b0 * s2, b0 * s1 - b1 * s0
        Jx[i, 0], Jx[i, 1], Jx[i, 2], Jx[i, 3], Jx[i, 4], Jx[i, 5] = m0, m1, m2, s0, s1, s2
        M[i, 0], M[i, 1], M[i, 2] = m0 / L, m1 / L, m2 / L
        M[i, 3], M[i, 4], M[i, 5] = s0, s1, s2
        norms[i] = math.sqrt(1.0 + (m0 * m0 + m1 * m1 + m2 * m2) / (L * L))
        prod *= norms[i]
    det = _det_n(M)
    return q, Jx, M, det, norms, abs(det) / prod


@njit(cache=True, error_model="numpy")
def _fast_gradient(p, R, B, Jx, q, M, det, norms, fwd, L):  # pragma: no cover - compiled
    """Gradient of the forward margin w.r.t. the twist [omega; v_P] (see ``evaluate``)."""
    adj = _adjugate6(M)
    prod = 1.0
    for i in range(6):
        prod *= norms[i]
    sign = 1.0 if det >= 0 else -1.0
    grad = np.zeros(6)
    b = np.empty(3)
    bd = np.empty(3)
    dd = np.empty(3)
    sd = np.empty(3)
    md = np.empty(3)
    for k in range(6):
        ddet = 0.0
        dlog = 0.0
        for i in range(6):
            for c in range(3):
                b[c] = R[c, 0] * B[i, 0] + R[c, 1] * B[i, 1] + R[c, 2] * B[i, 2]
            s = Jx[i, 3:]
            bd[:] = 0.0
            dd[:] = 0.0
            if k < 3:  # omega = e_k: bdot = e_k x b
                bd[(k + 1) % 3] = -b[(k + 2) % 3]
                bd[(k + 2) % 3] = b[(k + 1) % 3]
                dd[:] = bd
            else:
                dd[k - 3] = 1.0
            sdd = s[0] * dd[0] + s[1] * dd[1] + s[2] * dd[2]
            for c in range(3):
                sd[c] = (dd[c] - s[c] * sdd) / q[i]
            md[0] = bd[1] * s[2] - bd[2] * s[1] + b[1] * sd[2] - b[2] * sd[1]
            md[1] = bd[2] * s[0] - bd[0] * s[2] + b[2] * sd[0] - b[0] * sd[2]
            md[2] = bd[0] * s[1] - bd[1] * s[0] + b[0] * sd[1] - b[1] * sd[0]
            dn = 0.0
            for c in range(3):
                ddet += adj[c, i] * md[c] / L + adj[c + 3, i] * sd[c]
                dn += M[i, c] * md[c] / L + M[i, c + 3] * sd[c]
            dlog += dn / (norms[i] * norms[i])
        grad[k] = sign * ddet / prod - fwd * dlog
    return grad


@njit(cache=True, error_model="numpy")
def _fast_residual(target, p, R, A, B, L, r, J):  # pragma: no cover - compiled
    """Fill r = l(p, R) - target and the scaled Jacobian J; return False at a zero leg."""
    for i in range(6):
        b0 = R[0, 0] * B[i, 0] + R[0, 1] * B[i, 1] + R[0, 2] * B[i, 2]
        b1 = R[1, 0] * B[i, 0] + R[1, 1] * B[i, 1] + R[1, 2] * B[i, 2]
        b2 = R[2, 0] * B[i, 0] + R[2, 1] * B[i, 1] + R[2, 2] * B[i, 2]
        d0, d1, d2 = p[0] + b0 - A[i, 0], p[1] + b1 - A[i, 1], p[2] + b2 - A[i, 2]
        li = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        r[i] = li - target[i]
        if li <= 1e-9:
            return False
        s0, s1, s2 = d0 / li, d1 / li, d2 / li
        J[i, 0] = (b1 * s2 - b2 * s1) / L
        J[i, 1] = (b2 * s0 - b0 * s2) / L
        J[i, 2] = (b0 * s1 - b1 * s0) / L
        J[i, 3], J[i, 4], J[i, 5] = s0, s1, s2
    return True


@njit(cache=True, error_model="numpy")
def _fast_exp_left(w, R):  # pragma: no cover - compiled
    """exp([w]x) @ R (Rodrigues, Taylor below 1e-4 rad)."""
    t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    if t2 < 1e-8:
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        c = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    else:
        t = math.sqrt(t2)
        a = math.sin(t) / t
        c = (1.0 - math.cos(t)) / t2
    K = np.zeros((3, 3))
    K[0, 1], K[0, 2], K[1, 2] = -w[2], w[1], -w[0]
    K[1, 0], K[2, 0], K[2, 1] = w[2], -w[1], w[0]
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            e = (1.0 if i == j else 0.0) + a * K[i, j]
            for k in range(3):
                e += c * K[i, k] * K[k, j]
            out[i, j] = e
    res = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                res[i, j] += out[i, k] * R[k, j]
    return res


@njit(cache=True, error_model="numpy")
def _fast_fk(target, p, R, A, B, L, tol, max_iterations):  # pragma: no cover - compiled
    """Levenberg-Marquardt of ``forward_kinematics``: (p, R, err, iterations, status).

    status 0 converged, 1 too many iterations, 2 stalled (no decreasing step), 3 zero leg.
    """
    r = np.empty(6)
    J = np.empty((6, 6))
    r_new = np.empty(6)
    J_new = np.empty((6, 6))
    if not _fast_residual(target, p, R, A, B, L, r, J):
        return p, R, np.abs(r).max(), 0, 3
    mu = 1e-12
    for it in range(max_iterations):
        err = np.abs(r).max()
        if err <= tol:
            return p, R, err, it, 0
        H = np.zeros((6, 6))
        g = np.zeros(6)
        for a in range(6):
            for i in range(6):
                g[a] += J[i, a] * r[i]
                for c in range(6):
                    H[a, c] += J[i, a] * J[i, c]
        cost = np.sum(r * r)
        while True:
            Hd = H.copy()
            for a in range(6):
                Hd[a, a] += mu
            step = -_solve_n(Hd, g)
            R_new = _fast_exp_left(step[:3] / L, R)
            p_new = p + step[3:]
            ok = _fast_residual(target, p_new, R_new, A, B, L, r_new, J_new)
            if ok and np.sum(r_new * r_new) < cost:
                mu = max(mu * 0.1, 1e-15)
                break
            mu *= 10.0
            if mu > 1e6:
                return p, R, err, it + 1, 2
        p, R = p_new, R_new
        r[:] = r_new
        J[:, :] = J_new
    err = np.abs(r).max()
    return p, R, err, max_iterations, 0 if err <= tol else 1
