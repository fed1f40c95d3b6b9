"""Compiled (numba) assembly of the resolved-rate QP: two calls per tick.

Private to :mod:`planner.control.rrc`, which documents the mathematics. :func:`tick` turns the
measured state and the packed kinematic state of one tick into the QP data, and :func:`finish`
checks and commits the solver's answer. Both read and write the preallocated flat buffers of
:mod:`planner.control.layout` (``fb``, the QP data, ``ci``). There is one loop per row kind of
:mod:`planner.limits.qp_rows`, whichever limits produced the rows: the box (velocity,
acceleration, travel dampers), the twist rows (margin barriers, constant twist rows), the
constant tier-1 rows (foot polygons), the linear and the radial dampers (foot regions); the
stop-point rows are left inert for the margin guard to write.
``tests/test_rrc.py`` checks the assembly against numpy.

The kernels of the controller's compiled tick (here and in :mod:`~planner.control.active_set`,
:mod:`~planner.control.margin_guard`, :mod:`~planner.control.stop_point`,
:mod:`~planner.control.bounds`, :mod:`~planner.control._fused`) are compiled with numba's
``error_model="numpy"``: a float division is the IEEE one without a test for a zero divisor,
so a division by zero gives ``inf``/``nan``, which the finite checks catch, instead of raising
out of compiled code; every other result is the same to the last bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from screwkin._compiled.braking import braking
from screwkin._compiled.linalg import lu
from screwkin._compiled.so3 import log_so3

from .layout import F, H, I, Q, S, fseg, iseg, kin_views, qseg

__all__ = [
    "BAD_FEEDFORWARD",
    "BAD_Q",
    "KIN_SINGULAR",
    "all_finite",
    "count_active",
    "finish",
    "pose_error",
    "raise_row",
    "tick",
]

#: Return value of :func:`tick` when ``J_x`` is singular or the kinematic state is not finite.
KIN_SINGULAR = -1
#: Returns of :func:`tick` when the measured ``q`` / the feedforward is not finite.
BAD_Q = -2
BAD_FEEDFORWARD = -3

_INF = np.inf
#: Smallest pivot of ``J_x``'s LU, relative to its largest entry, for ``J_x`` to count as regular.
_PIVOT_TOL = 1e-13


@njit(cache=True, error_model="numpy")
def all_finite(x: np.ndarray) -> bool:
    """True when every entry of the 1-d array ``x`` is finite."""
    return bool(np.all(np.isfinite(x)))


@njit(cache=True, error_model="numpy")
def pose_error(Rm, pm, Rt, pt, ff, K, err, xd):  # pragma: no cover - compiled
    """``err = [log(R_t R_m^T); p_t - p_m]`` (rad, m; :meth:`screwkin.pose.Pose.error_to`) and
    ``xd = ff + K err`` (``K`` the ``(6,)`` diagonal gain, 1/s), written in place."""
    Re = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += Rt[i, k] * Rm[j, k]
            Re[i, j] = s
    log_so3(Re, err)
    for i in range(3):
        err[3 + i] = pt[i] - pm[i]
    for i in range(6):
        xd[i] = ff[i] + K[i] * err[i]


@njit(cache=True, error_model="numpy")
def _box(fb, qd, ci, relaxed_box):  # pragma: no cover - compiled
    """Tier-1 box, travel dampers and their relaxation; returns the number relaxed."""
    n = ci[H.N]
    dt = fseg(fb, ci, F.SCALARS)[S.DT]
    X, up = fseg(fb, ci, F.X), fseg(fb, ci, F.U_PREV)
    vel, adt, brake = fseg(fb, ci, F.VELOCITY), fseg(fb, ci, F.ADT), fseg(fb, ci, F.BRAKE)
    lower, upper = fseg(fb, ci, F.LOWER), fseg(fb, ci, F.UPPER)
    src = fseg(fb, ci, F.SRC).reshape(3, 2, n)
    lb, ub = qseg(qd, ci, Q.LB), qseg(qd, ci, Q.UB)
    count = 0
    for j in range(n):
        t1_lo = max(-vel[j], up[j] - adt[j])
        t1_hi = min(vel[j], up[j] + adt[j])
        d_hi = braking(upper[j] - X[j], brake[j], dt)
        d_lo = -braking(X[j] - lower[j], brake[j], dt)
        src[0, 0, j], src[0, 1, j] = -vel[j], vel[j]
        src[1, 0, j], src[1, 1, j] = up[j] - adt[j], up[j] + adt[j]
        src[2, 0, j], src[2, 1, j] = d_lo, d_hi
        # relaxation floor: braking at the deceleration both axes of a foot can use at once
        r_lo = max(t1_lo, up[j] - brake[j] * dt)
        r_hi = min(t1_hi, up[j] + brake[j] * dt)
        lb[j] = max(min(d_lo, r_hi), t1_lo)
        ub[j] = min(max(d_hi, r_lo), t1_hi)
        bad = d_lo > r_hi or d_hi < r_lo
        relaxed_box[j] = bad
        if bad:
            count += 1
    return count


@njit(cache=True, error_model="numpy")
def _twist_map(Jx, Jq, lu_work, M):  # pragma: no cover - compiled
    """``M = J_x^{-1} J_q`` by one LU of ``J_x`` (:func:`screwkin._compiled.linalg.lu`); False
    if ``J_x`` is singular (a pivot below ``1e-13`` times its largest entry) or not finite."""
    n = Jq.shape[1]
    LU = lu_work[:36].reshape(6, 6)
    scale = 0.0
    for i in range(6):
        for j in range(6):
            LU[i, j] = Jx[i, j]
            scale = max(scale, abs(Jx[i, j]))
    if not (scale > 0.0) or not np.isfinite(scale):
        return False
    perm = np.empty(6, dtype=np.int64)
    lu(LU, 6, perm)
    for k in range(6):
        if not (abs(LU[k, k]) > _PIVOT_TOL * scale):
            return False
    # the substitutions of :func:`screwkin._compiled.linalg.lu_solve` on all n columns at once
    # (each column's operations in its order, so the same numbers; the independent columns
    # interleave instead of one chain of dependent steps after another)
    for i in range(6):
        pi = perm[i]
        for j in range(n):
            M[i, j] = Jq[pi, j]
        for k in range(i):
            f = LU[i, k]
            for j in range(n):
                M[i, j] -= f * M[k, j]
    for i in range(5, -1, -1):
        for k in range(i + 1, 6):
            f = LU[i, k]
            for j in range(n):
                M[i, j] -= f * M[k, j]
        d = LU[i, i]
        for j in range(n):
            M[i, j] = M[i, j] / d
    for i in range(6):
        for j in range(n):
            if not np.isfinite(M[i, j]):
                return False
    return True


@njit(cache=True, error_model="numpy")
def _cost(q, fb, qd, ci, M, margins, G):  # pragma: no cover - compiled
    """``P = M^T W M + (w_p + lambda) I`` and ``q = -M^T W xd - w_p k_p (q_ref - q) - w_m M^T c``
    with ``c = sum_i G_i / max(m_i - m_min,i, 1e-3)``."""
    n, nb = ci[H.N], ci[H.NB]
    sc = fseg(fb, ci, F.SCALARS)
    w_post, k_post, w_damp, w_margin = sc[S.W_POST], sc[S.K_POST], sc[S.W_DAMP], sc[S.W_MARGIN]
    W, xd, q_ref, m_min = (
        fseg(fb, ci, F.W),
        fseg(fb, ci, F.XD),
        fseg(fb, ci, F.Q_REF),
        fseg(fb, ci, F.M_MIN),
    )
    P, qv = qseg(qd, ci, Q.P).reshape(n, n), qseg(qd, ci, Q.QV)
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


@njit(cache=True, error_model="numpy")
def barrier_closure(d, a_mu, dt, cap):  # pragma: no cover - compiled
    """Margin closure the adaptive barrier allows in one tick (margin units; negative: the
    margin must grow by that much).

    ``dt beta(|d|)`` with ``beta`` the braking-consistent rate at the margin deceleration
    ``a_mu`` (:func:`screwkin._compiled.braking.braking`; one tick at the rate, then braking to
    zero rate at ``a_mu`` before the bound), at most ``cap |d|``, with the sign of the excess
    ``d``."""
    mag = min(dt * braking(abs(d), a_mu, dt), cap * abs(d))
    return mag if d >= 0.0 else -mag


@njit(cache=True, error_model="numpy")
def _rows(fb, qd, ci, M, margins, G):  # pragma: no cover - compiled
    """The general rows ``A`` and their true bounds, one loop per row kind."""
    n, mr, nt = ci[H.N], ci[H.M], ci[H.NT]
    poly0, lin0, disk0 = ci[H.POLY0], ci[H.LIN0], ci[H.DISK0]
    sc = fseg(fb, ci, F.SCALARS)
    gamma, dt = sc[S.GAMMA], sc[S.DT]
    X, up = fseg(fb, ci, F.X), fseg(fb, ci, F.U_PREV)
    A_const = fseg(fb, ci, F.A_CONST).reshape(mr, n)
    true_l, true_u = fseg(fb, ci, F.TRUE_L), fseg(fb, ci, F.TRUE_U)
    A = qseg(qd, ci, Q.A).reshape(mr, n)
    # twist rows: c_r . (M u), c_r = G_s (barrier on margin s) or a constant row
    src_idx = iseg(ci, I.TWIST_SRC)
    C, t_lo, t_hi = (
        fseg(fb, ci, F.TWIST_C).reshape(nt, 6),
        fseg(fb, ci, F.TWIST_LO),
        fseg(fb, ci, F.TWIST_HI),
    )
    t_mmin, curv = fseg(fb, ci, F.TWIST_MMIN), fseg(fb, ci, F.CURV)
    close = fseg(fb, ci, F.CLOSE)
    lb, ub = qseg(qd, ci, Q.LB), qseg(qd, ci, Q.UB)
    adaptive = sc[S.ADAPTIVE] > 0.5
    brake = fseg(fb, ci, F.BRAKE)
    t_stop = 0.0  # time the motors need to stop from the last command, s
    for j in range(n):
        if brake[j] > 0.0:
            t_stop = max(t_stop, abs(up[j]) / brake[j])
    for r in range(nt):
        s_ = src_idx[r]
        a_mu, rate = 0.0, 0.0
        for j in range(n):
            s = 0.0
            if s_ >= 0:
                for k in range(6):
                    s += G[s_, k] * M[k, j]
            else:
                for k in range(6):
                    s += C[r, k] * M[k, j]
            A[r, j] = s
            if ub[j] - lb[j] > 1.5 * brake[j] * dt:
                # an axis its travel damper pins (box narrower than its braking) brakes nothing
                a_mu += abs(s) * brake[j]
            rate += s * up[j]
        if s_ >= 0:
            d = margins[s_] - t_mmin[r]
            if adaptive and a_mu > 0.0:
                # the margin's own acceleration along the last command (its second-order
                # change over a tick, 2 e / dt^2), where it closes, costs the margin
                # drift T^2 / 4 while the motors stop (T = stop time, the drift falling with
                # the square of the speed), and lagging motors run on for tau at the last
                # command's rate: that much less excess to brake in; never slower than the
                # floor rate GAMMA
                drift = -2.0 * min(curv[r], 0.0) / (dt * dt)
                d_eff = d - 0.25 * drift * t_stop * t_stop + sc[S.LAG] * min(rate, 0.0)
                c = barrier_closure(d_eff, sc[S.BARRIER_BRAKE] * a_mu, dt, sc[S.CLOSURE_CAP])
                c = min(c, sc[S.CLOSURE_CAP] * d) if d_eff >= 0.0 else 0.0
                close[r] = max(c, gamma * d) if d >= 0.0 else min(c, gamma * d)
            elif adaptive:
                # the command does not move this margin: the row holds nothing back
                close[r] = sc[S.CLOSURE_CAP] * d
            else:
                close[r] = gamma * d
            # the last tick's second-order change, where it closed the margin, is held back
            true_l[r] = (-close[r] - min(curv[r], 0.0)) / dt
            true_u[r] = _INF
        else:
            true_l[r] = t_lo[r]
            true_u[r] = t_hi[r]
    # constant tier-1 rows: |a . u| <= speed, |a . (u - u_prev)| <= acc dt
    p_speed, p_acc = fseg(fb, ci, F.POLY_SPEED), fseg(fb, ci, F.POLY_ACC)
    n_poly = lin0 - poly0
    p_src = fseg(fb, ci, F.POLY_SRC).reshape(2, 2, n_poly)
    for r in range(poly0, lin0):
        rp = 0.0
        for j in range(n):
            A[r, j] = A_const[r, j]
            rp += A_const[r, j] * up[j]
        k = r - poly0
        p_src[0, 0, k], p_src[0, 1, k] = -p_speed[k], p_speed[k]
        p_src[1, 0, k], p_src[1, 1, k] = rp - p_acc[k], rp + p_acc[k]
        true_l[r] = max(-p_speed[k], rp - p_acc[k])
        true_u[r] = min(p_speed[k], rp + p_acc[k])
    # linear dampers: a . u <= beta(b - a . X)
    lin_b, lin_a = fseg(fb, ci, F.LIN_B), fseg(fb, ci, F.LIN_A)
    for r in range(lin0, disk0):
        ax = 0.0
        for j in range(n):
            A[r, j] = A_const[r, j]
            ax += A_const[r, j] * X[j]
        e = r - lin0
        true_l[r] = -_INF
        true_u[r] = braking(lin_b[e] - ax, lin_a[e], dt)
    # radial dampers: n(X) . (u_i, u_k) <= beta(r - |X_(i,k) - c|)
    stop0 = ci[H.STOP0]
    axes = iseg(ci, I.DISK_AXES).reshape(stop0 - disk0, 2)
    dc = fseg(fb, ci, F.DISK_C).reshape(stop0 - disk0, 2)
    dr, da = fseg(fb, ci, F.DISK_R), fseg(fb, ci, F.DISK_A)
    for r in range(disk0, stop0):
        e = r - disk0
        i, k = axes[e, 0], axes[e, 1]
        for j in range(n):
            A[r, j] = 0.0
        rx = X[i] - dc[e, 0]
        ry = X[k] - dc[e, 1]
        dist = math.sqrt(rx * rx + ry * ry)
        if dist > 1e-12:
            A[r, i], A[r, k] = rx / dist, ry / dist
        else:
            A[r, i], A[r, k] = 1.0, 0.0
        true_l[r] = -_INF
        true_u[r] = braking(dr[e] - dist, da[e], dt)
    # stop-point rows: inert here; the margin guard writes them from its prediction at the
    # braking rest point (planner.control.margin_guard.stop_rows)
    for r in range(stop0, mr):
        for j in range(n):
            A[r, j] = 0.0
        true_l[r] = -_INF
        true_u[r] = _INF


@njit(cache=True, error_model="numpy")
def _backoff(fb, qd, ci, relaxed_row):  # pragma: no cover - compiled
    """Send the rows backed off by ``backoff (1 + |row|_1 + |bound|)``; relax every tier-2 row
    (all but the constant tier-1 rows) that the box cannot meet to the best it can reach.
    Returns the number of relaxed rows."""
    n, mr, poly0, lin0 = ci[H.N], ci[H.M], ci[H.POLY0], ci[H.LIN0]
    backoff = fseg(fb, ci, F.SCALARS)[S.BACKOFF]
    true_l, true_u = fseg(fb, ci, F.TRUE_L), fseg(fb, ci, F.TRUE_U)
    lb, ub = qseg(qd, ci, Q.LB), qseg(qd, ci, Q.UB)
    A = qseg(qd, ci, Q.A).reshape(mr, n)
    l, u = qseg(qd, ci, Q.L), qseg(qd, ci, Q.U)
    count = 0
    for r in range(mr):
        relaxed_row[r] = False
        norm1, rmin, rmax = 0.0, 0.0, 0.0
        for j in range(n):
            a = A[r, j]
            norm1 += abs(a)
            rmin += min(a * lb[j], a * ub[j])
            rmax += max(a * lb[j], a * ub[j])
        tl, tu = true_l[r], true_u[r]
        bl = backoff * (1.0 + norm1 + (abs(tl) if np.isfinite(tl) else 0.0))
        bu = backoff * (1.0 + norm1 + (abs(tu) if np.isfinite(tu) else 0.0))
        if r < poly0 or r >= lin0:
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


@njit(cache=True, error_model="numpy")
def _clip_check(x, fb, qd, ci):  # pragma: no cover - compiled
    """Clip ``x`` into the box in place; return the largest violation of the true row bounds."""
    n, mr = ci[H.N], ci[H.M]
    lb, ub = qseg(qd, ci, Q.LB), qseg(qd, ci, Q.UB)
    A = qseg(qd, ci, Q.A).reshape(mr, n)
    true_l, true_u = fseg(fb, ci, F.TRUE_L), fseg(fb, ci, F.TRUE_U)
    for j in range(n):
        x[j] = min(max(x[j], lb[j]), ub[j])
    worst = 0.0
    for r in range(mr):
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


@njit(cache=True, error_model="numpy")
def count_active(x, lb, ub, A, l, u, box_tol, row_tol):  # pragma: no cover - compiled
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


@njit(cache=True, error_model="numpy")
def tick(Rm, pm, Rt, pt, q, ff, kin, kin_ok, fb, qd, ci, flags):  # pragma: no cover - compiled
    """One tick's assembly, from the measured state to the QP data, in one compiled call.

    Checks that ``q`` and ``ff`` are finite before writing anything (``BAD_Q``,
    ``BAD_FEEDFORWARD``); then the rest position ``X``, the box, the pose error and the desired
    twist and, when ``kin_ok``, the twist map ``M``, the cost and the rows from the packed
    kinematic state ``kin`` (:class:`planner.control.layout.KinLayout`). Returns the number of
    relaxed box bounds and rows, or ``KIN_SINGULAR``. ``flags`` holds the relaxed markers
    ``[box (n); rows (m)]``.
    """
    n, nb, mr = ci[H.N], ci[H.NB], ci[H.M]
    for j in range(n):
        if not np.isfinite(q[j]):
            return BAD_Q
    for j in range(6):
        if not np.isfinite(ff[j]):
            return BAD_FEEDFORWARD
    sc = fseg(fb, ci, F.SCALARS)
    X = fseg(fb, ci, F.X)
    lag = sc[S.LAG]
    if lag > 0:
        v = fseg(fb, ci, F.V_EST)
        for j in range(n):
            X[j] = q[j] + lag * v[j]
    else:
        for j in range(n):
            X[j] = q[j]
    relaxed_row = flags[n : n + mr]
    count = _box(fb, qd, ci, flags[:n])
    pose_error(Rm, pm, Rt, pt, ff, fseg(fb, ci, F.K), fseg(fb, ci, F.ERR), fseg(fb, ci, F.XD))
    if not kin_ok:
        for r in range(mr):
            relaxed_row[r] = False
        return count
    Jx, Jq, kin_margins, G = kin_views(kin, n, nb)
    margins = fseg(fb, ci, F.MARGINS)
    for i in range(nb):
        margins[i] = kin_margins[i]
        if not np.isfinite(margins[i]):
            return KIN_SINGULAR
        for k in range(6):
            if not np.isfinite(G[i, k]):
                return KIN_SINGULAR
    M = fseg(fb, ci, F.M).reshape(6, n)
    if not _twist_map(Jx, Jq, fseg(fb, ci, F.LU), M):
        return KIN_SINGULAR
    _cost(q, fb, qd, ci, M, margins, G)
    _rows(fb, qd, ci, M, margins, G)
    return count + _backoff(fb, qd, ci, relaxed_row)


@njit(cache=True, error_model="numpy")
def finish(x, fb, qd, ci):  # pragma: no cover - compiled
    """Accept or reject the solver's ``x`` (clipped into the box in place).

    Returns the largest violation of the true row bounds. When it is within the ``TOLERANCE``
    scalar, also records the command (``XS``, the twist ``M x`` and the residual ``M x - xd``)
    and commits it: ``u_prev = x`` and, with a motor lag ``tau``,
    ``v_est <- x + (v_est - x) exp(-dt / tau)``.
    """
    n = ci[H.N]
    viol = _clip_check(x, fb, qd, ci)
    sc = fseg(fb, ci, F.SCALARS)
    if not viol <= sc[S.TOLERANCE]:
        return viol
    M = fseg(fb, ci, F.M).reshape(6, n)
    xd, tw, res = fseg(fb, ci, F.XD), fseg(fb, ci, F.TWIST), fseg(fb, ci, F.RESIDUAL)
    xs, up = fseg(fb, ci, F.XS), fseg(fb, ci, F.U_PREV)
    for i in range(6):
        s = 0.0
        for j in range(n):
            s += M[i, j] * x[j]
        tw[i] = s
        res[i] = s - xd[i]
    for j in range(n):
        xs[j] = x[j]
        up[j] = x[j]
    if sc[S.LAG] > 0:
        v = fseg(fb, ci, F.V_EST)
        a = sc[S.LAG_ALPHA]
        for j in range(n):
            v[j] = x[j] + (v[j] - x[j]) * a
    return viol


@njit(cache=True, error_model="numpy")
def raise_row(r, x, rate, cushion, fb, qd, ci):  # pragma: no cover - compiled
    """Secant correction of general row ``r``: its true lower bound becomes at least
    ``A_r . x + rate + cushion`` and its bound that plus the back-off
    ``backoff (1 + |A_r|_1 + |l_r|)``; False (the row unchanged) when the corrected bound is out
    of reach of the box. The margin guard's, the bound rows' and the stop rows' corrections."""
    n = ci[H.N]
    backoff = fseg(fb, ci, F.SCALARS)[S.BACKOFF]
    A = qseg(qd, ci, Q.A).reshape(ci[H.M], n)
    lb, ub = qseg(qd, ci, Q.LB), qseg(qd, ci, Q.UB)
    l, u = qseg(qd, ci, Q.L), qseg(qd, ci, Q.U)
    true_l = fseg(fb, ci, F.TRUE_L)
    ax, rmax, norm1 = 0.0, 0.0, 0.0
    for j in range(n):
        a = A[r, j]
        ax += a * x[j]
        rmax += max(a * lb[j], a * ub[j])
        norm1 += abs(a)
    tl = max(true_l[r], ax + rate + cushion)
    bl = backoff * (1.0 + norm1 + abs(tl))
    if tl + 2.0 * bl > rmax:
        return False
    true_l[r] = tl
    l[r] = min(tl + bl, u[r])
    return True
