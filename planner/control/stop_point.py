"""The stop-point rows of the margin barriers: the margin where the motors come to rest.

One row per margin barrier on the margin at the stop point ``q_stop(u) = X + dt u + u |u| /
(2 a)`` (one tick at the command, then braking at the braking decelerations ``a``), linearised
about the braking command and corrected after the solve like the one-tick rows. The
mathematics, the guarantee and its assumptions are in :mod:`planner.control.margin_guard`
("The braking distance"), whose :class:`~planner.control.margin_guard.MarginGuard` and the
fused tick (:mod:`planner.control._fused`) call these kernels on the buffers of
:mod:`planner.control.layout` (rows ``[STOP0, M)``, segments ``STOP_CURV``, ``STOP_LIN``,
``STOP_GOAL``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from screwkin._compiled.so3 import exp_left

from ._kernel import raise_row
from .layout import F, H, I, Q, S, fseg, iseg, kin_views, qseg

__all__ = [
    "STOP_EVALS",
    "STOP_FAIL_STEP",
    "STOP_FAR",
    "STOP_NEAR",
    "STOP_NEWTON_STEP",
    "STOP_SIGMAS",
    "braking_of",
    "keep_stop_seed",
    "raise_stop_rows",
    "stop_far",
    "stop_linear_min",
    "stop_rows",
    "stop_rows_off",
    "stop_seed",
    "stop_shortfalls",
    "stop_toward_braking",
    "stop_travel",
    "store_stop_curvature",
]

#: Kinematic evaluations (first-order pose, then Newton steps) of a stop-point prediction.
STOP_EVALS = 8
#: Newton-step size (twist norm) at which a stop-point prediction has converged.
STOP_NEWTON_STEP = 1e-5
#: Newton-step size above which an unconverged stop-point prediction counts as failed.
STOP_FAIL_STEP = 1e-4
#: Linear stop excess (margin units) above which a command's stop point is not predicted.
STOP_NEAR = 0.05
#: Fractions of the way to the stop point tried, in order, for the stop rows' linearisation.
STOP_SIGMAS = (1.0, 0.5, 0.25, 0.125)
#: Stop excess (margin units) above which, by twice the last gradient there, the stop point
#: is not predicted and the stop rows are off for the tick (:func:`stop_far`).
STOP_FAR = 0.1


@njit(cache=True, error_model="numpy")
def stop_travel(x, j, fb, ci):  # pragma: no cover - compiled
    """``dt x + x |x| / (2 a_j)``: axis ``j``'s travel to rest from the command ``x`` (m)."""
    a = fseg(fb, ci, F.BRAKE)[j]
    step = fseg(fb, ci, F.SCALARS)[S.DT] * x
    if a > 0.0:
        step += x * abs(x) / (2.0 * a)
    return step


@njit(cache=True, error_model="numpy")
def stop_far(q, b, fb, ci):  # pragma: no cover - compiled
    """True when the braking command ``b``'s stop point is far from every bound by the last
    stop prediction (``STOP_SCREEN = [E; G; q_p]``: its smallest stop excess, largest
    ``|G_s M|_1`` there and its stop point): ``E - 2 G |q_stop(b) - q_p|_inf > STOP_FAR``, a
    Lipschitz bound with twice the gradient met there."""
    n = ci[H.N]
    lag = fseg(fb, ci, F.SCALARS)[S.LAG]
    v, screen = fseg(fb, ci, F.V_EST), fseg(fb, ci, F.STOP_SCREEN)
    if not np.isfinite(screen[0]):
        return False
    dist = 0.0
    for j in range(n):
        qs = q[j] + stop_travel(b[j], j, fb, ci) + (lag * v[j] if lag > 0 else 0.0)
        dist = max(dist, abs(qs - screen[2 + j]))
    return screen[0] - 2.0 * screen[1] * dist > STOP_FAR


@njit(cache=True, error_model="numpy")
def stop_seed(q, q_next, seed, R1, p1):  # pragma: no cover - compiled
    """Start the stop-point Newton steps from the last stop pose predicted, ``seed = [valid;
    R (9); p (3); its motor position q_s (n); its twist map M_s (6 n)]``, moved to first order,
    ``x_s (+) M_s (q_next - q_s)``, instead of the first-order pose ``(R1, p1)`` from ``q``,
    when ``q_s`` is nearer ``q_next`` (max norm) than ``q`` is; in place."""
    n = q.shape[0]
    if not seed[0] > 0.0:
        return
    d_seed, d_q = 0.0, 0.0
    for j in range(n):
        d_seed = max(d_seed, abs(q_next[j] - seed[13 + j]))
        d_q = max(d_q, abs(q_next[j] - q[j]))
    if not d_seed < d_q:
        return
    M = seed[13 + n : 13 + 7 * n].reshape(6, n)
    tw = np.zeros(6)
    for i in range(6):
        t = 0.0
        for j in range(n):
            t += M[i, j] * (q_next[j] - seed[13 + j])
        tw[i] = t
    exp_left(tw[:3], seed[1:10].reshape(3, 3), R1)
    for i in range(3):
        p1[i] = seed[10 + i] + tw[3 + i]


@njit(cache=True, error_model="numpy")
def keep_stop_seed(kin1, M1, R1, p1, n, seed):  # pragma: no cover - compiled
    """Record the pose ``(R1, p1)`` last evaluated, its motor position ``kin1[:n]`` and twist
    map ``M1`` as the next stop-point prediction's start (:func:`stop_seed`)."""
    seed[0] = 1.0
    for i in range(3):
        for k in range(3):
            seed[1 + 3 * i + k] = R1[i, k]
        seed[10 + i] = p1[i]
    for j in range(n):
        seed[13 + j] = kin1[j]
        for i in range(6):
            seed[13 + n + i * n + j] = M1[i, j]


@njit(cache=True, error_model="numpy")
def braking_of(fb, ci, out):  # pragma: no cover - compiled
    """The braking command ``out_j = sign(u_p,j) max(|u_p,j| - a_j dt, 0)`` from the last
    command ``u_p`` (``a_j`` the braking deceleration): the linearisation point of the stop
    rows."""
    dt = fseg(fb, ci, F.SCALARS)[S.DT]
    up, brake = fseg(fb, ci, F.U_PREV), fseg(fb, ci, F.BRAKE)
    for j in range(ci[H.N]):
        mag = max(abs(up[j]) - brake[j] * dt, 0.0)
        out[j] = mag if up[j] >= 0.0 else -mag


@njit(cache=True, error_model="numpy")
def stop_rows(kin1, M1, pred, b, sigma, fb, qd, ci):  # pragma: no cover - compiled
    """The stop-point rows from the prediction ``pred`` at the stop point of the command
    ``b`` (``sigma < 1``: at that fraction of the way to it; ``kin1``, ``M1`` as
    :func:`corrected_margins` left them there), in place.

    Per barrier on margin ``s`` the stop excess ``e_s(u) = m_s(q_stop(u)) - m_min,s`` is
    linearised about ``b``: ``e_s(u) ~ e_s(b) + a . (u - b)`` with ``a_j = g_j (dt + |b_j| /
    a_j)``, ``g = G_s M`` at the predicted point (the chain rule through ``q_stop``); short of
    the stop point the rest of the way is extrapolated, ``e_s(b) ~ pred_s - m_min + (1 -
    sigma) g . (q_stop(b) - X)``. The row asks for ``e_s(u) >= min(e_s(b), 0)`` (the bound,
    or no worse than braking where braking's stop point is beyond it: braking always meets
    it) less the carried second-order change ``min(STOP_CURV, 0)``; a row the box cannot
    meet gets the box's best, one that every command in the box meets is sent without its
    bound (fewer rows for the solver). The acceptance checks the same goal (``STOP_GOAL``) on the
    predicted stop excess, except on an extrapolated row (``-inf``).
    """
    n, nb, nt, stop0 = ci[H.N], ci[H.NB], ci[H.NT], ci[H.STOP0]
    sc = fseg(fb, ci, F.SCALARS)
    dt, backoff = sc[S.DT], sc[S.BACKOFF]
    _, _, _, G = kin_views(kin1, n, nb)
    src = iseg(ci, I.TWIST_SRC)
    m_min = fseg(fb, ci, F.TWIST_MMIN)
    brake = fseg(fb, ci, F.BRAKE)
    lin, goal, curv = fseg(fb, ci, F.STOP_LIN), fseg(fb, ci, F.STOP_GOAL), fseg(fb, ci, F.STOP_CURV)
    A = qseg(qd, ci, Q.A).reshape(ci[H.M], n)
    lb, ub = qseg(qd, ci, Q.LB), qseg(qd, ci, Q.UB)
    l, u = qseg(qd, ci, Q.L), qseg(qd, ci, Q.U)
    true_l, true_u = fseg(fb, ci, F.TRUE_L), fseg(fb, ci, F.TRUE_U)
    # the screen of the next tick (stop_far): smallest excess, largest |g|_1, the stop point
    screen = fseg(fb, ci, F.STOP_SCREEN)
    screen[0] = np.inf if sigma >= 1.0 else -np.inf
    screen[1] = 0.0
    for j in range(n):
        screen[2 + j] = kin1[j]
    k = 0
    for r in range(nt):
        s = src[r]
        if s < 0:
            continue
        row = stop0 + k
        c = pred[s] - m_min[r]
        if sigma >= 1.0:
            screen[0] = min(screen[0], c)
        rmin, rmax, norm1 = 0.0, 0.0, 0.0
        g1 = 0.0
        for j in range(n):
            g = 0.0
            for i in range(6):
                g += G[s, i] * M1[i, j]
            g1 += abs(g)
            if sigma < 1.0:
                c += (1.0 - sigma) * g * stop_travel(b[j], j, fb, ci)
            dq = dt + (abs(b[j]) / brake[j] if brake[j] > 0.0 else 0.0)
            a = g * dq
            A[row, j] = a
            c -= a * b[j]
            rmin += min(a * lb[j], a * ub[j])
            rmax += max(a * lb[j], a * ub[j])
            norm1 += abs(a)
        e_b = c
        for j in range(n):
            e_b += A[row, j] * b[j]
        screen[1] = max(screen[1], g1)
        lin[k] = c
        # at the bound, or no worse than braking where braking's stop point is beyond it
        goal[k] = min(e_b, 0.0) if sigma >= 1.0 else -np.inf
        tl = min(e_b, 0.0) - c - min(curv[k], 0.0)
        bl = backoff * (1.0 + norm1 + abs(tl))
        if tl + 2.0 * bl > rmax:
            tl = rmax - 3.0 * bl
        true_l[row] = tl
        true_u[row] = np.inf
        # a row the whole box meets is sent without its bound (the acceptance still checks)
        l[row] = min(tl + bl, u[row]) if rmin < tl + 2.0 * bl else -np.inf
        k += 1


@njit(cache=True, error_model="numpy")
def stop_rows_off(fb, qd, ci, forget):  # pragma: no cover - compiled
    """Stop-point rows inert and unchecked for the tick (the stop point far from every bound,
    :func:`stop_far`, or, with ``forget``, not predicted: the next tick predicts again)."""
    n, mr, stop0 = ci[H.N], ci[H.M], ci[H.STOP0]
    if forget:
        fseg(fb, ci, F.STOP_SCREEN)[0] = -np.inf
    lin, goal = fseg(fb, ci, F.STOP_LIN), fseg(fb, ci, F.STOP_GOAL)
    A = qseg(qd, ci, Q.A).reshape(mr, n)
    l = qseg(qd, ci, Q.L)
    true_l = fseg(fb, ci, F.TRUE_L)
    for row in range(stop0, mr):
        for j in range(n):
            A[row, j] = 0.0
        true_l[row] = -np.inf
        l[row] = -np.inf
        lin[row - stop0] = np.nan
        goal[row - stop0] = -np.inf


@njit(cache=True, error_model="numpy")
def stop_linear_min(x, fb, qd, ci):  # pragma: no cover - compiled
    """Smallest linearised stop excess ``STOP_LIN + a . x`` over the checked stop rows
    (``inf`` when none is checked)."""
    n, mr, stop0 = ci[H.N], ci[H.M], ci[H.STOP0]
    lin, goal = fseg(fb, ci, F.STOP_LIN), fseg(fb, ci, F.STOP_GOAL)
    A = qseg(qd, ci, Q.A).reshape(mr, n)
    worst = np.inf
    for row in range(stop0, mr):
        k = row - stop0
        if not np.isfinite(goal[k]):
            continue
        e = lin[k]
        for j in range(n):
            e += A[row, j] * x[j]
        worst = min(worst, e)
    return worst


@njit(cache=True, error_model="numpy")
def stop_shortfalls(pred, fb, ci, out):  # pragma: no cover - compiled
    """Per stop row the shortfall of the predicted stop excess ``pred_s - m_min`` under its
    goal (0 on unchecked rows); returns the largest (``-inf`` when there is no stop row)."""
    nt, stop0, mr = ci[H.NT], ci[H.STOP0], ci[H.M]
    src = iseg(ci, I.TWIST_SRC)
    m_min, goal = fseg(fb, ci, F.TWIST_MMIN), fseg(fb, ci, F.STOP_GOAL)
    worst = -np.inf
    k = 0
    for r in range(nt):
        s = src[r]
        if s < 0 or k >= mr - stop0:
            continue
        short = goal[k] - (pred[s] - m_min[r]) if np.isfinite(goal[k]) else 0.0
        out[k] = short
        worst = max(worst, short)
        k += 1
    return worst


@njit(cache=True, error_model="numpy")
def stop_toward_braking(x, b, fb, qd, ci, out):  # pragma: no cover - compiled
    """Shortfalls that bring the checked stop rows near the bound (linear excess at ``x``
    under :data:`STOP_NEAR`) back to their linear value at the braking command ``b``, ``out_k
    = a . (b - x)`` where positive (0 elsewhere); False when none is."""
    n, mr, stop0 = ci[H.N], ci[H.M], ci[H.STOP0]
    lin, goal = fseg(fb, ci, F.STOP_LIN), fseg(fb, ci, F.STOP_GOAL)
    A = qseg(qd, ci, Q.A).reshape(mr, n)
    found = False
    for row in range(stop0, mr):
        k = row - stop0
        out[k] = 0.0
        if not np.isfinite(goal[k]):
            continue
        ex, back = lin[k], 0.0
        for j in range(n):
            ex += A[row, j] * x[j]
            back += A[row, j] * (b[j] - x[j])
        if ex < STOP_NEAR and back > 0.0:
            out[k] = back
            found = True
    return found


@njit(cache=True, error_model="numpy")
def raise_stop_rows(x, short, fb, qd, ci, cushion):  # pragma: no cover - compiled
    """Secant correction of the stop rows: a row short by ``short_k > 0`` (margin units) gets
    the true lower bound ``a . x + short_k + cushion``; False when one is out of reach."""
    stop0 = ci[H.STOP0]
    for row in range(stop0, ci[H.M]):
        k = row - stop0
        if short[k] > 0.0 and not raise_row(row, x, short[k], cushion, fb, qd, ci):
            return False
    return True


@njit(cache=True, error_model="numpy")
def store_stop_curvature(x, pred, predicted, fb, qd, ci):  # pragma: no cover - compiled
    """Per stop row the second-order part of the accepted command's predicted stop excess,
    ``pred_s - m_min - (STOP_LIN + a . x)`` (0 where the stop point was not predicted or the
    rows were off), for the next tick's rows."""
    n, nt, mr, stop0 = ci[H.N], ci[H.NT], ci[H.M], ci[H.STOP0]
    src = iseg(ci, I.TWIST_SRC)
    m_min = fseg(fb, ci, F.TWIST_MMIN)
    lin, curv = fseg(fb, ci, F.STOP_LIN), fseg(fb, ci, F.STOP_CURV)
    A = qseg(qd, ci, Q.A).reshape(mr, n)
    k = 0
    for r in range(nt):
        s = src[r]
        if s < 0 or k >= mr - stop0:
            continue
        if predicted and np.isfinite(lin[k]):
            e = lin[k]
            for j in range(n):
                e += A[stop0 + k, j] * x[j]
            curv[k] = pred[s] - m_min[r] - e
        else:
            curv[k] = 0.0
        k += 1
