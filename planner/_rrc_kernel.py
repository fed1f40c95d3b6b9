"""Compiled (numba) assembly of the resolved-rate QP: one call per tick.

Private to :mod:`planner.rrc`, which documents the mathematics. This module turns the
kinematic state of one tick into the QP data in preallocated arrays, with scalar loops that numba
compiles to straight-line code (the numpy version of the same steps costs ~150 us a tick in
interpreter overhead; this one ~2 us). ``tests/test_rrc.py`` checks it against numpy.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "KIN_SINGULAR",
    "all_finite",
    "assemble_box",
    "assemble_rows",
    "braking",
    "clip_check",
    "count_active",
    "rotation_log",
]

#: Return value of :func:`assemble_rows` when ``J_x`` is singular or an input is not finite
#: (otherwise it returns the number of relaxed rows, >= 0).
KIN_SINGULAR = -1

_INF = np.inf


@njit(cache=True)
def all_finite(x: np.ndarray) -> bool:
    """True when every entry of the 1-d array ``x`` is finite."""
    return bool(np.all(np.isfinite(x)))


@njit(cache=True)
def braking(d: float, a: float, dt: float) -> float:
    """``sign(d) (sqrt(a^2 dt^2 + 2 a |d|) - a dt)`` (see :func:`planner.rrc.braking_velocity`)."""
    if d == _INF:
        return _INF
    if d == -_INF:
        return -_INF
    adt = a * dt
    v = math.sqrt(adt * adt + 2.0 * a * abs(d)) - adt
    return v if d >= 0 else -v


@njit(cache=True)
def rotation_log(R: np.ndarray, out: np.ndarray) -> None:
    """Rotation vector of ``R`` into ``out`` (the formulas of :func:`screwkin.pose.log_so3`)."""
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
        best, idx = -_INF, 0
        for i in range(3):
            bii = (R[i, i] - c) / (1.0 - c)
            if bii > best:
                best, idx = bii, i
        u = np.empty(3)
        nrm = 0.0
        for i in range(3):
            bij = 0.5 * (R[i, idx] + R[idx, i])
            if i == idx:
                bij -= c
            u[i] = bij / (1.0 - c)
            nrm += u[i] * u[i]
        nrm = math.sqrt(nrm)
        sgn = 1.0 if (u[0] * v0 + u[1] * v1 + u[2] * v2) >= 0 else -1.0
        for i in range(3):
            out[i] = sgn * t * u[i] / nrm
    else:
        k = t / (2.0 * math.sin(t))
        out[0], out[1], out[2] = k * v0, k * v1, k * v2


@njit(cache=True)
def assemble_box(
    X: np.ndarray,
    up: np.ndarray,
    vel: np.ndarray,
    adt: np.ndarray,
    brake_acc: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    dt: float,
    lb: np.ndarray,
    ub: np.ndarray,
    src: np.ndarray,
    relaxed_box: np.ndarray,
) -> int:
    """Tier-1 box, travel dampers and their relaxation; returns the number relaxed."""
    n = X.shape[0]
    count = 0
    for j in range(n):
        t1_lo = max(-vel[j], up[j] - adt[j])
        t1_hi = min(vel[j], up[j] + adt[j])
        d_hi = braking(upper[j] - X[j], brake_acc[j], dt)
        d_lo = -braking(X[j] - lower[j], brake_acc[j], dt)
        src[0, 0, j], src[0, 1, j] = -vel[j], vel[j]
        src[1, 0, j], src[1, 1, j] = up[j] - adt[j], up[j] + adt[j]
        src[2, 0, j], src[2, 1, j] = d_lo, d_hi
        # relaxation floor: braking at the deceleration both axes of a foot can use at once
        r_lo = max(t1_lo, up[j] - brake_acc[j] * dt)
        r_hi = min(t1_hi, up[j] + brake_acc[j] * dt)
        lb[j] = max(min(d_lo, r_hi), t1_lo)
        ub[j] = min(max(d_hi, r_lo), t1_hi)
        bad = d_lo > r_hi or d_hi < r_lo
        relaxed_box[j] = bad
        if bad:
            count += 1
    return count


@njit(cache=True)
def _solve_lu(Jx: np.ndarray, Jq: np.ndarray, M: np.ndarray) -> bool:
    """``M = Jx^{-1} Jq`` by LU with partial pivoting; False if ``Jx`` is singular."""
    n = Jx.shape[0]
    m = Jq.shape[1]
    LU = Jx.copy()
    B = Jq.copy()
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale = max(scale, abs(LU[i, j]))
    if not (scale > 0.0) or not np.isfinite(scale):
        return False
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(LU[i, k]) > abs(LU[p, k]):
                p = i
        if not (abs(LU[p, k]) > 1e-13 * scale):
            return False
        if p != k:
            for j in range(n):
                LU[k, j], LU[p, j] = LU[p, j], LU[k, j]
            for j in range(m):
                B[k, j], B[p, j] = B[p, j], B[k, j]
        for i in range(k + 1, n):
            f = LU[i, k] / LU[k, k]
            for j in range(k + 1, n):
                LU[i, j] -= f * LU[k, j]
            for j in range(m):
                B[i, j] -= f * B[k, j]
    for i in range(n - 1, -1, -1):
        for j in range(m):
            s = B[i, j]
            for kk in range(i + 1, n):
                s -= LU[i, kk] * M[kk, j]
            M[i, j] = s / LU[i, i]
    return True


@njit(cache=True)
def assemble_rows(
    Rm: np.ndarray,
    pm: np.ndarray,
    Rt: np.ndarray,
    pt: np.ndarray,
    Jx: np.ndarray,
    Jq: np.ndarray,
    G: np.ndarray,
    margins: np.ndarray,
    err: np.ndarray,
    ff: np.ndarray,
    K: np.ndarray,
    W: np.ndarray,
    q: np.ndarray,
    X: np.ndarray,
    up: np.ndarray,
    q_ref: np.ndarray,
    m_min: np.ndarray,
    gamma: float,
    dt: float,
    w_post: float,
    k_post: float,
    w_damp: float,
    w_margin: float,
    A_const: np.ndarray,
    poly_start: int,
    poly_stop: int,
    poly_speed: np.ndarray,
    poly_acc: np.ndarray,
    edge_row: np.ndarray,
    edge_foot: np.ndarray,
    edge_nrm: np.ndarray,
    edge_b: np.ndarray,
    edge_a: np.ndarray,
    disk_row: np.ndarray,
    disk_foot: np.ndarray,
    disk_c: np.ndarray,
    disk_r: np.ndarray,
    disk_a: np.ndarray,
    backoff: float,
    lb: np.ndarray,
    ub: np.ndarray,
    M: np.ndarray,
    xd: np.ndarray,
    P: np.ndarray,
    qv: np.ndarray,
    A: np.ndarray,
    l: np.ndarray,
    u: np.ndarray,
    true_l: np.ndarray,
    true_u: np.ndarray,
    relaxed_row: np.ndarray,
) -> int:
    """Pose error, desired twist, cost and general rows of one tick.

    Writes ``err`` and ``xd`` first (also when it fails); returns the number of relaxed rows,
    or ``KIN_SINGULAR`` if ``Jx`` is singular or an input is not finite. The box ``lb, ub``
    must be assembled already (:func:`assemble_box`)."""
    n = q.shape[0]
    nb = margins.shape[0]
    mr = A.shape[0]
    # pose error [log(R_t R^T); p_t - p]
    Re = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += Rt[i, k] * Rm[j, k]
            Re[i, j] = s
    rotation_log(Re, err)
    for i in range(3):
        err[3 + i] = pt[i] - pm[i]
    for i in range(6):
        xd[i] = ff[i] + K[i] * err[i]
    for i in range(G.shape[0]):
        if not np.isfinite(margins[i]):
            return KIN_SINGULAR
        for j in range(6):
            if not np.isfinite(G[i, j]):
                return KIN_SINGULAR
    if not _solve_lu(Jx, Jq, M):
        return KIN_SINGULAR
    for i in range(6):
        for j in range(n):
            if not np.isfinite(M[i, j]):
                return KIN_SINGULAR
    # cost
    for a in range(n):
        for b in range(a, n):
            s = 0.0
            for k in range(6):
                s += M[k, a] * W[k] * M[k, b]
            P[a, b] = s
            P[b, a] = s
        P[a, a] += w_post + w_damp
        s = 0.0
        for k in range(6):
            s += M[k, a] * W[k] * xd[k]
        qv[a] = -s - w_post * k_post * (q_ref[a] - q[a])
    if w_margin > 0:
        c = np.zeros(6)
        for i in range(nb):
            e = max(margins[i] - m_min[i], 1e-3)
            for k in range(6):
                c[k] += G[i, k] / e
        for a in range(n):
            s = 0.0
            for k in range(6):
                s += M[k, a] * c[k]
            qv[a] -= w_margin * s
    # rows
    for r in range(mr):
        for j in range(n):
            A[r, j] = A_const[r, j]
        true_l[r] = -_INF
        true_u[r] = _INF
        relaxed_row[r] = False
    for i in range(nb):
        for j in range(n):
            s = 0.0
            for k in range(6):
                s += G[i, k] * M[k, j]
            A[i, j] = s
        true_l[i] = -gamma * (margins[i] - m_min[i]) / dt
    for r in range(poly_start, poly_stop):
        rp = 0.0
        for j in range(n):
            rp += A[r, j] * up[j]
        k = r - poly_start
        true_l[r] = max(-poly_speed[k], rp - poly_acc[k])
        true_u[r] = min(poly_speed[k], rp + poly_acc[k])
    for e in range(edge_row.shape[0]):
        r = edge_row[e]
        i = edge_foot[e]
        d = edge_b[e] - edge_nrm[e, 0] * X[2 * i] - edge_nrm[e, 1] * X[2 * i + 1]
        true_u[r] = braking(d, edge_a[e], dt)
    for e in range(disk_row.shape[0]):
        r = disk_row[e]
        i = disk_foot[e]
        rx = X[2 * i] - disk_c[e, 0]
        ry = X[2 * i + 1] - disk_c[e, 1]
        dist = math.sqrt(rx * rx + ry * ry)
        if dist > 1e-12:
            A[r, 2 * i], A[r, 2 * i + 1] = rx / dist, ry / dist
        else:
            A[r, 2 * i], A[r, 2 * i + 1] = 1.0, 0.0
        true_u[r] = braking(disk_r[e] - dist, disk_a[e], dt)
    # back-off, relaxation of tier-2 rows (all but the foot polygons) to the box
    count = 0
    for r in range(mr):
        norm1, rmin, rmax = 0.0, 0.0, 0.0
        for j in range(n):
            a = A[r, j]
            norm1 += abs(a)
            rmin += min(a * lb[j], a * ub[j])
            rmax += max(a * lb[j], a * ub[j])
        tl, tu = true_l[r], true_u[r]
        bl = backoff * (1.0 + norm1 + (abs(tl) if np.isfinite(tl) else 0.0))
        bu = backoff * (1.0 + norm1 + (abs(tu) if np.isfinite(tu) else 0.0))
        if r < poly_start or r >= poly_stop:
            bad = False
            if tl + 2.0 * bl > rmax:
                tl = rmax - 3.0 * bl
                bad = True
            if tu - 2.0 * bu < rmin:
                tu = rmin + 3.0 * bu
                bad = True
            if bad:
                relaxed_row[r] = True
                count += 1
                true_l[r], true_u[r] = tl, tu
        sl, su = tl + bl, tu - bu
        if sl > su:
            sl = su = 0.5 * (tl + tu)
        l[r], u[r] = sl, su
    return count


@njit(cache=True)
def clip_check(
    x: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    A: np.ndarray,
    true_l: np.ndarray,
    true_u: np.ndarray,
) -> float:
    """Clip ``x`` into the box in place; return the largest violation of the true row bounds."""
    n = x.shape[0]
    for j in range(n):
        x[j] = min(max(x[j], lb[j]), ub[j])
    worst = 0.0
    for r in range(A.shape[0]):
        s = 0.0
        for j in range(n):
            s += A[r, j] * x[j]
        worst = max(worst, s - true_u[r], true_l[r] - s)
    if not np.isfinite(worst):
        return _INF
    for j in range(n):
        if not np.isfinite(x[j]):
            return _INF
    return worst


@njit(cache=True)
def count_active(
    x: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    A: np.ndarray,
    l: np.ndarray,
    u: np.ndarray,
    box_tol: float,
    row_tol: float,
) -> int:
    """Number of box bounds and rows of ``lb <= x <= ub``, ``l <= A x <= u`` that bind."""
    count = 0
    for j in range(x.shape[0]):
        if abs(x[j] - lb[j]) <= box_tol * (1 + abs(lb[j])) or abs(x[j] - ub[j]) <= box_tol * (
            1 + abs(ub[j])
        ):
            count += 1
    for r in range(A.shape[0]):
        s = 0.0
        for j in range(x.shape[0]):
            s += A[r, j] * x[j]
        tol = row_tol * (1 + abs(s))
        if (np.isfinite(u[r]) and s >= u[r] - tol) or (np.isfinite(l[r]) and s <= l[r] + tol):
            count += 1
    return count
