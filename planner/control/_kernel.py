"""Compiled (numba) assembly of the resolved-rate QP: two calls per tick.

Private to :mod:`planner.control.rrc`, which documents the mathematics. :func:`tick` turns the
measured
state and the packed kinematic state of one tick into the QP data, and :func:`finish` checks and
commits the solver's answer. Both read and write preallocated flat buffers (the controller's
``fb`` with the segments :data:`F_SEGMENTS`, the QP's ``DenseQP.data``) through one integer
layout ``ci``, so a call unboxes a dozen arguments instead of ~50 (each array argument of a
compiled call costs ~70 ns to unbox; the numpy version of the same steps costs ~150 us a tick in
interpreter overhead). The scalar loops compile to straight-line code. ``tests/test_rrc.py``
checks the assembly against numpy.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "BAD_FEEDFORWARD",
    "BAD_Q",
    "CI_HEADER",
    "F_SCALARS",
    "F_SEGMENTS",
    "KIN_SINGULAR",
    "all_finite",
    "assemble_box",
    "assemble_rows",
    "braking",
    "clip_check",
    "count_active",
    "finish",
    "pose_error",
    "rotation_log",
    "tick",
]

#: Return value of :func:`assemble_rows` when ``J_x`` is singular or an input is not finite
#: (otherwise it returns the number of relaxed rows, >= 0).
KIN_SINGULAR = -1
#: Returns of :func:`tick` when the measured ``q`` / the feedforward is not finite.
BAD_Q = -2
BAD_FEEDFORWARD = -3

#: Segments of the controller's one flat float buffer ``fb``, in order: constants, state, work.
#: ``ci[CI_HEADER + k]`` is where segment ``k`` starts (and ``ci[CI_HEADER + k + 1]`` its end).
F_SEGMENTS = (
    # constants (set at construction)
    "velocity", "adt", "brake_acc", "lower", "upper", "K", "W", "m_min", "A_const",
    "poly_speed", "poly_acc", "edge_nrm", "edge_b", "edge_a", "disk_c", "disk_r", "disk_a",
    "scalars",
    # state carried between ticks
    "u_prev", "v_est", "q_ref",
    # work of one tick (what the step report exposes)
    "X", "src", "err", "xd", "margins", "M", "true_l", "true_u", "x", "twist", "residual",
)  # fmt: skip
#: Entries of the ``scalars`` segment.
F_SCALARS = (
    "gamma", "dt", "w_post", "k_post", "w_damp", "w_margin", "backoff", "lag", "lag_alpha",
    "tolerance",
)  # fmt: skip
#: ``ci[:CI_HEADER]``: n, n_barriers, m_rows, poly_start, poly_stop, n_edges, n_disks; then the
#: segment starts of ``fb`` (``len(F_SEGMENTS) + 1``), of the QP data (8, :attr:`DenseQP.offsets`),
#: and the edge rows, edge feet, disk rows, disk feet.
CI_HEADER = 7

(
    _VEL, _ADT, _BRAKE, _LOWER, _UPPER, _K, _W, _MMIN, _ACONST, _PSPEED, _PACC, _ENRM, _EB, _EA,
    _DC, _DR, _DA, _SCAL, _UPREV, _VEST, _QREF, _X, _SRC, _ERR, _XD, _MARG, _M, _TL, _TU, _XS,
    _TW, _RES,
) = range(len(F_SEGMENTS))  # fmt: skip
(_GAMMA, _DT, _WPOST, _KPOST, _WDAMP, _WMARGIN, _BACKOFF, _LAG, _LAGA, _TOL) = range(len(F_SCALARS))

_INF = np.inf


@njit(cache=True)
def all_finite(x: np.ndarray) -> bool:
    """True when every entry of the 1-d array ``x`` is finite."""
    return bool(np.all(np.isfinite(x)))


@njit(cache=True)
def braking(d: float, a: float, dt: float) -> float:
    """``sign(d) (sqrt(a^2 dt^2 + 2 a |d|) - a dt)`` (see
    :func:`planner.control.rrc.braking_velocity`)."""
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
def pose_error(
    Rm: np.ndarray,
    pm: np.ndarray,
    Rt: np.ndarray,
    pt: np.ndarray,
    ff: np.ndarray,
    K: np.ndarray,
    err: np.ndarray,
    xd: np.ndarray,
) -> None:
    """Pose error and desired twist of one tick, written into ``err`` and ``xd`` (``(6,)``).

    ``err = [log(R_t R_m^T); p_t - p_m]`` (rad, m; :meth:`screwkin.pose.Pose.error_to`) and
    ``xd = ff + K err`` (``K`` the ``(6,)`` diagonal gain, 1/s)."""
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


@njit(cache=True)
def _seg(fb: np.ndarray, ci: np.ndarray, k: int) -> np.ndarray:
    """Segment ``k`` of ``F_SEGMENTS`` in the flat buffer ``fb`` (a view)."""
    return fb[ci[CI_HEADER + k] : ci[CI_HEADER + k + 1]]


@njit(cache=True)
def _qseg(qd: np.ndarray, ci: np.ndarray, k: int) -> np.ndarray:
    """Part ``k`` of ``P, q, lb, ub, A, l, u`` in the QP data ``qd`` (a view)."""
    o = CI_HEADER + len(F_SEGMENTS) + 1
    return qd[ci[o + k] : ci[o + k + 1]]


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
    q: np.ndarray,
    ff: np.ndarray,
    kin: np.ndarray,
    fb: np.ndarray,
    qd: np.ndarray,
    ci: np.ndarray,
    relaxed_row: np.ndarray,
) -> int:
    """Pose error, desired twist, cost and general rows of one tick.

    Reads the packed kinematic state ``kin`` (see :func:`tick`) and the constants and state of
    the flat buffer ``fb`` (layout ``ci``); writes ``err``, ``xd``, ``margins``, ``M``,
    ``true_l``, ``true_u`` of ``fb`` and ``P, q, A, l, u`` of the QP data ``qd``. Writes
    ``err`` and ``xd`` first (also when it fails); returns the number of relaxed rows, or
    ``KIN_SINGULAR`` if ``Jx`` is singular or an input is not finite. The box ``lb, ub`` and
    the rest position ``X`` must be assembled already (:func:`assemble_box`).

    (Everything is unpacked here, inside one compiled function: passing the ~50 views as
    arguments of a compiled call costs ~1 us in reference counting alone.)"""
    n, nb, mr = ci[0], ci[1], ci[2]
    poly_start, poly_stop, ne, nd = ci[3], ci[4], ci[5], ci[6]
    sc = _seg(fb, ci, _SCAL)
    gamma, dt, backoff = sc[_GAMMA], sc[_DT], sc[_BACKOFF]
    w_post, k_post, w_damp, w_margin = sc[_WPOST], sc[_KPOST], sc[_WDAMP], sc[_WMARGIN]
    K, W = _seg(fb, ci, _K), _seg(fb, ci, _W)
    X, up, q_ref, m_min = (
        _seg(fb, ci, _X),
        _seg(fb, ci, _UPREV),
        _seg(fb, ci, _QREF),
        _seg(fb, ci, _MMIN),
    )
    A_const = _seg(fb, ci, _ACONST).reshape(mr, n)
    poly_speed, poly_acc = _seg(fb, ci, _PSPEED), _seg(fb, ci, _PACC)
    e0 = CI_HEADER + len(F_SEGMENTS) + 1 + 8
    edge_row, edge_foot = ci[e0 : e0 + ne], ci[e0 + ne : e0 + 2 * ne]
    disk_row = ci[e0 + 2 * ne : e0 + 2 * ne + nd]
    disk_foot = ci[e0 + 2 * ne + nd : e0 + 2 * ne + 2 * nd]
    edge_nrm, edge_b, edge_a = (
        _seg(fb, ci, _ENRM).reshape(ne, 2),
        _seg(fb, ci, _EB),
        _seg(fb, ci, _EA),
    )
    disk_c, disk_r, disk_a = _seg(fb, ci, _DC).reshape(nd, 2), _seg(fb, ci, _DR), _seg(fb, ci, _DA)
    err, xd, margins = _seg(fb, ci, _ERR), _seg(fb, ci, _XD), _seg(fb, ci, _MARG)
    M = _seg(fb, ci, _M).reshape(6, n)
    true_l, true_u = _seg(fb, ci, _TL), _seg(fb, ci, _TU)
    lb, ub = _qseg(qd, ci, 2), _qseg(qd, ci, 3)
    P, qv = _qseg(qd, ci, 0).reshape(n, n), _qseg(qd, ci, 1)
    A, l, u = _qseg(qd, ci, 4).reshape(mr, n), _qseg(qd, ci, 5), _qseg(qd, ci, 6)
    o = n
    Jx = kin[o : o + 36].reshape(6, 6)
    o += 36
    Jq = kin[o : o + 6 * n].reshape(6, n)
    o += 6 * n
    for i in range(nb):
        margins[i] = kin[o + i]
    o += nb
    G = kin[o : o + 6 * nb].reshape(nb, 6)
    pose_error(Rm, pm, Rt, pt, ff, K, err, xd)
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


@njit(cache=True)
def tick(
    Rm: np.ndarray,
    pm: np.ndarray,
    Rt: np.ndarray,
    pt: np.ndarray,
    q: np.ndarray,
    ff: np.ndarray,
    kin: np.ndarray,
    kin_ok: bool,
    fb: np.ndarray,
    qd: np.ndarray,
    ci: np.ndarray,
    flags: np.ndarray,
) -> int:
    """One tick's assembly, from the measured state to the QP data, in one compiled call.

    Checks that ``q`` and ``ff`` are finite before writing anything (``BAD_Q``,
    ``BAD_FEEDFORWARD``); then the rest position ``X``, the box (:func:`assemble_box`) and,
    when ``kin_ok``, the pose error, cost and rows (:func:`assemble_rows`) from the packed
    kinematic state ``kin = [q (n), J_x (36), J_q (6 n), inverse margins, forward margin,
    G (6 n_barriers)]``. Without ``kin_ok`` only the box, the pose error and the desired twist
    are written. Returns the number of relaxed box bounds and rows, or ``KIN_SINGULAR``.
    ``flags`` holds the relaxed markers ``[box (n); rows (m_rows)]``.
    """
    n, mr = ci[0], ci[2]
    for j in range(n):
        if not np.isfinite(q[j]):
            return BAD_Q
    for j in range(6):
        if not np.isfinite(ff[j]):
            return BAD_FEEDFORWARD
    sc = _seg(fb, ci, _SCAL)
    dt = sc[_DT]
    up = _seg(fb, ci, _UPREV)
    X = _seg(fb, ci, _X)
    lag = sc[_LAG]
    if lag > 0:
        v = _seg(fb, ci, _VEST)
        for j in range(n):
            X[j] = q[j] + lag * v[j]
    else:
        for j in range(n):
            X[j] = q[j]
    lb = _qseg(qd, ci, 2)
    ub = _qseg(qd, ci, 3)
    relaxed_box = flags[:n]
    relaxed_row = flags[n : n + mr]
    count = assemble_box(
        X, up, _seg(fb, ci, _VEL), _seg(fb, ci, _ADT), _seg(fb, ci, _BRAKE),
        _seg(fb, ci, _LOWER), _seg(fb, ci, _UPPER), dt, lb, ub,
        _seg(fb, ci, _SRC).reshape(3, 2, n), relaxed_box,
    )  # fmt: skip
    err = _seg(fb, ci, _ERR)
    xd = _seg(fb, ci, _XD)
    K = _seg(fb, ci, _K)
    if not kin_ok:
        for i in range(mr):
            relaxed_row[i] = False
        pose_error(Rm, pm, Rt, pt, ff, K, err, xd)
        return count
    status = assemble_rows(Rm, pm, Rt, pt, q, ff, kin, fb, qd, ci, relaxed_row)
    if status == KIN_SINGULAR:
        return KIN_SINGULAR
    return count + status


@njit(cache=True)
def finish(x: np.ndarray, fb: np.ndarray, qd: np.ndarray, ci: np.ndarray) -> float:
    """Accept or reject the solver's ``x`` (clipped into the box in place).

    Returns the largest violation of the true row bounds (:func:`clip_check`). When it is
    within the ``tolerance`` scalar, also records the command (``x``, the twist ``M x`` and
    the residual ``M x - xd`` in the work segments) and commits it: ``u_prev = x`` and, with a
    motor lag ``tau``, ``v_est <- x + (v_est - x) exp(-dt / tau)``.
    """
    n, mr = ci[0], ci[2]
    viol = clip_check(
        x, _qseg(qd, ci, 2), _qseg(qd, ci, 3), _qseg(qd, ci, 4).reshape(mr, n),
        _seg(fb, ci, _TL), _seg(fb, ci, _TU),
    )  # fmt: skip
    sc = _seg(fb, ci, _SCAL)
    if not viol <= sc[_TOL]:
        return viol
    M = _seg(fb, ci, _M).reshape(6, n)
    xd = _seg(fb, ci, _XD)
    tw = _seg(fb, ci, _TW)
    res = _seg(fb, ci, _RES)
    xs = _seg(fb, ci, _XS)
    for i in range(6):
        s = 0.0
        for j in range(n):
            s += M[i, j] * x[j]
        tw[i] = s
        res[i] = s - xd[i]
    up = _seg(fb, ci, _UPREV)
    for j in range(n):
        xs[j] = x[j]
        up[j] = x[j]
    if sc[_LAG] > 0:
        v = _seg(fb, ci, _VEST)
        a = sc[_LAGA]
        for j in range(n):
            v[j] = x[j] + (v[j] - x[j]) * a
    return viol
