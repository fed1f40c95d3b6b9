"""The singularity margin as a hard constraint of the closed loop: predict, correct, brake.

The QP's barrier rows (:mod:`planner.control.rrc`) are linear in the command,
``m_s + dt G_s M u >= m_s - gamma (m_s - m_min,s)``, but the margin is not linear in the motor
step: near the singular set the twist ``M`` itself changes by several per cent per millimetre of
motor travel, so the realised margin after one tick falls short of the linear prediction by a
second-order term ``e(u) = O(dt^2 |u|^2)`` that, at the barrier, is larger than the decrease the
barrier allows (seen as every tick "solved" while the forward margin fell through its bound).
:class:`MarginGuard` closes the loop on the prediction itself.

Prediction (two evaluations per tick)
-------------------------------------
With ``dq`` the motor step the command produces (``dt u``, or the exact zero-order-hold step of
the first-order lag model ``dq = dt u + tau (1 - alpha) (v - u)``), the predicted pose is the
first-order one, ``R_1 = exp(dt [M dq / dt]_w) R``, ``p_1 = p + (M dq)_v``, corrected by one
Newton step of the inverse kinematics: with ``q_1 = IK(x_1)`` and ``M_1`` the twist map there,

.. math::  \\hat m_s = m_s(x_1) + G_s(x_1) M_1 (q + dq - q_1),

the margin at the pose the motors actually reach up to ``O(|dq|^4)`` (the residual
``q + dq - q_1`` is ``O(|dq|^2)`` and the Newton step leaves its square). It costs one packed
kinematic evaluation with gradients and one ``6 x 6`` LU. For a
:class:`~screwkin.manipulators.base.LowerMobility` model the first-order pose leaves the motion
manifold at second order; it is projected back first (Gauss-Newton on
``constraint_residuals`` with the reciprocal rows of ``constraint_wrenches``, or the model's
compiled :class:`~screwkin.manipulators.base.ManifoldProjection`, the same steps).
Measured on the Tsai-Tahmasebi robot
near its forward bound the error is ``5e-9`` at a 1 mm motor step and ``6e-7`` at 3 mm; where a
predicted margin is within :data:`NEAR_BOUND` of its bound and the Newton step was larger
than :data:`NEWTON_STEP`, a second Newton step from the corrected pose (one more evaluation)
takes it to ``O(|dq|^8)`` (``1e-11`` at 3 mm, ``1e-16`` at 1 mm).

Carried curvature
-----------------
The second-order part of the accepted command's predicted change, ``e_s = \\hat m_s - m_s -
dt G_s M u`` (:func:`store_curvature`), changes little from one tick to the next, so the next
tick's barrier row holds it back in advance where it closes the margin: its bound becomes
``G_s M u >= (-gamma d_s - min(e_s, 0)) / dt``. The first solve then usually passes the check
below and the correction is the exception.

Lagging motors: the rest position
---------------------------------
With the controller's first-order lag model (``motor_lag = tau > 0``) the command moves the
next motor position by only ``(dt - tau (1 - alpha)) u`` (0.19 ms of its 2 ms at ``tau = 10``
ms, ``dt = 2`` ms): the motors' velocity ``v`` decides the next tick and a one-tick-ahead
barrier on the margin at ``q`` cannot brake in time. The guard therefore holds the margins at
the rest position ``X = q + tau v`` (where the motors come to rest if the command is zero from
then on), which the command moves exactly as an ideal motor, ``X_{k+1} = X_k + dt u``: each
tick (:meth:`MarginGuard.begin`) predicts the margins at ``X_k`` (the reference ``d_s`` of the
acceptance below), rewrites the barrier rows with the gradients there, ``a_r = G_s(X) M(X)``,
and judges every command by its predicted margins at ``X_{k+1}``. The motor positions are a
low-pass filter of the rest positions (a weighted mean of the recent ones, spread over about
``tau |v|``, 6 mm at 0.6 m/s and 10 ms), so their margins stay above the bounds up to the
margins' curvature over that spread.

The last prediction's miss
--------------------------
Whatever the model leaves out (a lag it does not have, a lag it has wrong, curvature beyond
the Newton-corrected prediction) shows as the difference between the margins measured this tick
and the ones the accepted command was predicted to reach, ``miss_s = m_s - \\hat m_s`` (at the
rest position with a lag model). Where it is negative, this tick's rows and acceptance hold it
back (``hold_r = MISS_GAIN miss_s``, :func:`begin_rows`): a systematic error is corrected one
tick late, so what is left of it is its change over a tick.

Acceptance and correction
-------------------------
With ``d_s = m_s - m_min,s`` and ``c_s`` the closure the barrier row allowed this tick
(``gamma d_s`` for a fixed rate, the adaptive closure of :mod:`planner.control.rrc`, at most
``d_s / 4``), a command is accepted when every barrier's predicted excess keeps

.. math::  \\hat m_s - m_{min,s} \\ge d_s - 2 \\max(c_s, 0),

(at most twice the allowed closure: the barrier's own plus as much again for the
linearisation; below the bound the margin may not decrease). A
command that falls short by ``sigma_s`` on a barrier row ``r`` is corrected by a secant step: the
row's lower bound becomes ``G_s M u + sigma_s / dt + delta`` (``delta`` a small cushion) and the
QP is solved again, warm started; at most :attr:`MarginGuard.max_corrections` times. A command
still short after that is rejected and the tick falls back (below).

The braking distance: stop-point rows
-------------------------------------
The one-tick rows see one tick ahead, but the state ``(q, qdot)`` with acceleration limits is
second order: a platform sliding along a curved bound at speed (the margin's curvature along
the motion ``-50 .. -120 /s^2``, its row's gradient shrinking threefold in 17 ticks) can meet
every one-tick row until the motors can no longer brake before the bound, and then any
command crosses it. A set of states is only viable if the motors can still stop outside the
bound, so each barrier on margin ``s`` has a second row on its stop point (:func:`stop_rows`):
with the braking decelerations ``a_j`` of the fallback (the box's acceleration, reduced for
foot polygons) the motors come to rest at

.. math::  q_{stop}(u) = X + dt\\, u + \frac{u |u|}{2 a}

(componentwise; one tick at ``u``, then braking; ``X = q``, or the rest position with a lag
model), and the row asks for ``e_s(u) = m_s(q_{stop}(u)) - m_{min,s} >= min(e_s(b), 0)``,
linearised about the braking command ``b = sign(u_p) max(|u_p| - a dt, 0)``: ``e_s(u) ~
e_s(b) + a_r . (u - b)`` with ``a_r = G_s M (q_{stop}(b)) (dt + |b| / a)`` (the gradient at
the stop point, chained through ``q_stop``). Braking keeps the stop point (``b``'s is ``a
dt^2 / 2`` short of ``u_p``'s per axis), so the row the braking command meets is always in
the box; where braking's own stop point is past the bound the row asks for no worse. The
margins at the stop point (up to ``u^2 / 2a = 3`` cm of motor travel at 0.6 m/s and 6 m/s^2)
are predicted like the one-tick ones but by Newton steps to convergence
(:meth:`MarginGuard.predicted_stop_margins`: at most :data:`STOP_EVALS`, to a step of
:data:`STOP_NEWTON_STEP`), started from the last stop pose predicted moved to first order
(:func:`stop_seed`; 1.1 evaluations on average at the start of a tick). Where the stop point
has no assembly near the prediction (past the forward singularity: the Newton steps do not
converge), the row is linearised at the farthest of :data:`STOP_SIGMAS` of the way to it that
has one, extrapolated the rest of the way, and only steers (the acceptance cannot check it).
After the solve, a command whose linear stop excess is within :data:`STOP_NEAR` of its goal
has its stop point predicted; a shortfall is corrected by the same secant step as the
one-tick rows (:func:`raise_stop_rows`), a stop point without assembly by moving the row
back to the braking command's value (:func:`stop_toward_braking`), and the second-order part
of the accepted prediction is held back in the next tick's row (``STOP_CURV``). A row that
every command of the box meets is sent without its bound.

What the stop rows add to the guarantee, and its assumptions: an accepted command keeps the
predicted margin at its stop point at the bound or above it (or no worse than braking's when
that is already past it), so from every accepted tick braking at ``a_j`` reaches rest with the
margins at the stop point above their bounds. The margins between the pose and the stop point
are held by the one-tick rows as the motion goes (one tick at a time), not by the stop rows:
a margin that dips between the two ends (convex along the braking path; concave margins, as
measured near the forward bound, have their minimum at an end) is caught only tick by tick.
The linearisation is first order about the braking command (the secant correction takes up
the rest); at a kink of the margin, where its minimising pair swaps and the curvature jumps
by 8-300x in a tick, the gradient at the stop point is that of one side, the correction
re-solves from the prediction, and a tick whose corrections do not reach the goal falls
back. The braking decelerations are those the motors can always use (the box's acceleration;
with foot polygons both axes of a foot at once), and the braking path is componentwise, not
along a straight line in motor space.

Fallback that does not coast through the bound
----------------------------------------------
The braking fallback slows every axis at its braking deceleration, which keeps the direction of
motion and can carry a margin through its bound. With the margins evaluated, the fallback
instead scores a few tier-1-feasible candidates by the same prediction and returns the one whose
worst predicted margin excess (next tick and stop point; a candidate whose stop point cannot be
predicted ranks below those that can, then by the next tick) is largest: the plain braking
command ``b``, and for the barrier with the smallest excess the command that increases that
margin fastest inside the box, ``u*_j = ub_j if (G_s M)_j > 0 else lb_j``, taken along the
segment from ``b`` as far as the constant tier-1 rows (foot polygons) allow (both ends are in
the box, so the segment is).

Guarantee and its assumptions
-----------------------------
A tick reported ``"solved"`` or ``"relaxed"`` has a predicted margin excess of at least ``d_s -
2 c_s >= 0`` for every barrier (``c_s <= d_s / 2``: ``gamma <= 1/2``, or adaptive): no margin
is let below its bound by a tick that the controller accepted; and its stop point's predicted
excess meets the stop rows' goal where they can check it (see "The braking distance"). This
holds for the true motion when (i) the motors realise the command as modelled (exactly, or
through the controller's ``motor_lag`` model, for the rest position; see above for the motor
positions themselves),
(ii) the motor readings are those of the robot, and (iii) the Newton-corrected prediction is
exact to the tolerance (see Prediction: ``O(|dq|^8)`` near a bound) and the forward kinematics
of the robot is the branch the prediction follows (the one nearest the measured pose).

Noise on the measured pose needs no cushion while the motor readings are exact: the Newton
correction moves the prediction to the pose of the motor positions ``q + dq`` (the residual
``q + dq - IK(x_1)`` contains the pose error), so the predicted margins are those of the true
robot to second order in the pose error; only the reference ``d_s`` and the rows carry the
noise, which costs tracking near a bound (the acceptance is noisy), not the bound.

An error ``delta`` (m, per axis) in the motor readings is outside (ii): the controller
predicts the margins of the motor positions it is told, and the true ones differ by up to
``|G_s M|_1 delta``. A user whose readings are accurate to ``delta`` raises each margin bound by
that cushion (the largest ``|G_s M|_1`` near the bounds of the workspace used, times a safety
factor; ``tests/_soak.py`` takes twice the largest it samples) and shrinks the travel by
``delta``; the true robot then keeps the unraised bounds.

A lag the controller does not model at all is outside (i): at ``dt = 2`` ms a 10 ms lag makes
the realised step a fifth of the commanded one and the motors run on after the command brakes,
which the one-tick prediction cannot see; the miss hold-back corrects what changes slowly, and a
lag model that is too long (10 ms for motors of 5 ms) keeps the bounds, one that is too short
or absent does not. The one-tick guarantee is one tick ahead; that a feasible command exists at
the next tick needs the motors to brake the approach ``d_s (1 - 2 gamma)^k`` within their
acceleration limits (``barrier <~ a_max / v_max``, see :mod:`planner.control.rrc`), which the
stop-point rows above keep possible (braking meets them); when the one-tick rows still cannot
be met, the tick is a fallback, which takes the candidate with the best predicted margin and
says so in its report.

Measured (``benchmarks/soak_rrc.py --targets 100 --seeds 4``, every configuration of
``tests/_soak.py``, 480 000 ticks, DAQP and the active-set solver): no run loses forward
kinematics and no true margin crosses its bound (without the stop rows 19 of the 32 runs lost
forward kinematics with the active-set solver, 20 with DAQP); 0.1-0.5 % of the ticks fall back.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from screwkin._compiled.so3 import exp_left
from screwkin.errors import ScrewkinError
from screwkin.manipulators.base import LowerMobility, ManifoldProjection
from screwkin.pose import Pose

from ._kernel import _twist_map, raise_row
from .kinematics import WRENCH_TO_ROW, KinematicsReader
from .layout import CI_F, F, H, I, Q, S, fseg, iseg, kin_views, qseg
from .stop_point import (
    STOP_EVALS,
    STOP_FAIL_STEP,
    STOP_NEAR,
    STOP_NEWTON_STEP,
    STOP_SIGMAS,
    braking_of,
    keep_stop_seed,
    raise_stop_rows,
    stop_far,
    stop_linear_min,
    stop_rows,
    stop_rows_off,
    stop_seed,
    stop_shortfalls,
    stop_toward_braking,
    stop_travel,
    store_stop_curvature,
)

__all__ = ["MarginGuard", "tick_state_size", "tick_views"]

#: Cushion added to a corrected barrier bound, in units of the margin per second.
CORRECTION_CUSHION = 1e-7
#: Predicted excess (margin units) below which the prediction takes a second Newton step.
NEAR_BOUND = 0.05
#: Newton-step size (twist norm) above which a second Newton step is taken near a bound.
NEWTON_STEP = 1e-6
#: Weight of the last accepted prediction's miss held back in the next tick
#: (:func:`begin_rows`).
MISS_GAIN = 1.0


def tick_state_size(n: int, nb: int, nt: int) -> int:
    """Floats of the guard's state between ticks (:func:`tick_views`) for ``n`` motors,
    ``nb`` margins and ``nt`` twist rows."""
    return 2 * nb + nt + 13 + 7 * n


@njit(cache=True, error_model="numpy")
def tick_views(tick, n, nb, nt):  # pragma: no cover - compiled
    """The guard's state between ticks in its buffer ``tick`` (:func:`tick_state_size`): the
    rest margins (nb), the last accepted prediction (nb), the hold-back (nt) and the stop seed
    (``13 + 7 n``, :func:`~planner.control.stop_point.stop_seed`)."""
    return (
        tick[:nb],
        tick[nb : 2 * nb],
        tick[2 * nb : 2 * nb + nt],
        tick[2 * nb + nt : 2 * nb + nt + 13 + 7 * n],
    )


@njit(cache=True, error_model="numpy")
def predict_pose(x, q, Rm, pm, fb, ci, rest, q_next, R1, p1):  # pragma: no cover - compiled
    """The motor position after the command ``x`` (``q_next``) and the first-order pose
    ``R1 = exp([w]x) R``, ``p1 = p + v`` with ``[w; v] = M (q_next - q)``.

    Without a lag model (``LAG = 0``) ``q_next = q + dt x``. With one, ``rest`` selects the
    rest position after the command, ``q_next = X + dt x`` with ``X = q + tau v`` (where the
    motors come to rest if the command is zero from then on), else the position one tick later,
    ``q + dt x + tau (1 - alpha) (v - x)``."""
    n = ci[H.N]
    sc = fseg(fb, ci, F.SCALARS)
    dt, lag, alpha = sc[S.DT], sc[S.LAG], sc[S.LAG_ALPHA]
    v = fseg(fb, ci, F.V_EST)
    for j in range(n):
        step = dt * x[j]
        if lag > 0:
            if rest:
                step += lag * v[j]
            else:
                step += lag * (1.0 - alpha) * (v[j] - x[j])
        q_next[j] = q[j] + step
    _first_order_pose(q, q_next, Rm, pm, fb, ci, R1, p1)


@njit(cache=True, error_model="numpy")
def predict_stop_pose(x, q, Rm, pm, fb, ci, sigma, q_next, R1, p1):  # pragma: no cover
    """The stop point of the command ``x`` (``q_next``; ``sigma < 1``: that fraction of the
    way from ``X`` to it) and the first-order pose there.

    ``q_stop = X + dt x + x |x| / (2 a)`` per axis (``a`` the braking deceleration ``BRAKE``,
    ``X = q`` or, with a lag model, the rest position ``q + tau v``): one tick at ``x``, then
    braking at ``a`` to rest (the continuous stopping distance; the discrete braking of the
    fallback stops ``x dt / 2`` short of it)."""
    n = ci[H.N]
    lag = fseg(fb, ci, F.SCALARS)[S.LAG]
    v = fseg(fb, ci, F.V_EST)
    for j in range(n):
        step = sigma * stop_travel(x[j], j, fb, ci)
        if lag > 0:
            step += lag * v[j]
        q_next[j] = q[j] + step
    _first_order_pose(q, q_next, Rm, pm, fb, ci, R1, p1)


@njit(cache=True, error_model="numpy")
def _first_order_pose(q, q_next, Rm, pm, fb, ci, R1, p1):  # pragma: no cover - compiled
    """``R1 = exp([w]x) R``, ``p1 = p + v`` with ``[w; v] = M (q_next - q)``."""
    n = ci[H.N]
    M = fseg(fb, ci, F.M).reshape(6, n)
    tw = np.zeros(6)
    for i in range(6):
        s = 0.0
        for j in range(n):
            s += M[i, j] * (q_next[j] - q[j])
        tw[i] = s
    exp_left(tw[:3], Rm, R1)
    for i in range(3):
        p1[i] = pm[i] + tw[3 + i]


@njit(cache=True, error_model="numpy")
def corrected_margins(kin1, q_next, n, nb, lu_work, M1, out):  # pragma: no cover - compiled
    """``out_s = m_s(x_1) + G_s(x_1) M_1 (q_next - q_1)``; returns the size ``|M_1 (q_next -
    q_1)|`` of the Newton step, or -1 when ``J_x(x_1)`` is singular or the state is not
    finite."""
    Jx, Jq, margins, G = kin_views(kin1, n, nb)
    if not _twist_map(Jx, Jq, lu_work, M1):
        return -1.0
    tw = np.zeros(6)
    for i in range(6):
        s = 0.0
        for j in range(n):
            s += M1[i, j] * (q_next[j] - kin1[j])
        tw[i] = s
    for b in range(nb):
        s = margins[b]
        for k in range(6):
            s += G[b, k] * tw[k]
        if not np.isfinite(s):
            return -1.0
        out[b] = s
    size = 0.0
    for k in range(6):
        size += tw[k] * tw[k]
    return math.sqrt(size)


@njit(cache=True, error_model="numpy")
def near_bound(pred, fb, ci, near):  # pragma: no cover - compiled
    """True when some barrier's predicted margin is within ``near`` of its bound."""
    src = iseg(ci, I.TWIST_SRC)
    m_min = fseg(fb, ci, F.TWIST_MMIN)
    found = False
    for r in range(ci[H.NT]):
        found = found or (src[r] >= 0 and pred[src[r]] - m_min[r] < near)
    return found


@njit(cache=True, error_model="numpy")
def newton_pose(kin1, q_next, M1, n, R1, p1):  # pragma: no cover - compiled
    """``x_1 <- x_1 (+) M_1 (q_next - q_1)``: one Newton step of the inverse kinematics, in
    place (``M_1`` as :func:`corrected_margins` left it)."""
    tw = np.zeros(6)
    for i in range(6):
        s = 0.0
        for j in range(n):
            s += M1[i, j] * (q_next[j] - kin1[j])
        tw[i] = s
    R0 = R1.copy()
    exp_left(tw[:3], R0, R1)
    for i in range(3):
        p1[i] += tw[3 + i]


@njit(cache=True, error_model="numpy")
def shortfalls(pred, ref, hold, fb, ci, out):  # pragma: no cover - compiled
    """Per twist row the shortfall of the predicted margin less the hold-back, ``pred_s +
    hold_r``, under the acceptance threshold ``m_min + d - 2 max(c, 0)`` (0 on constant twist
    rows); returns the largest.

    ``d = ref_s - m_min`` is the excess of the margins ``ref`` the prediction starts from (the
    measured ones, or those at the rest position with a lag model), ``c = close_r`` the row's
    closure and ``hold_r <= 0`` the last prediction's miss (:func:`begin_rows`)."""
    nt = ci[H.NT]
    src = iseg(ci, I.TWIST_SRC)
    m_min, close = fseg(fb, ci, F.TWIST_MMIN), fseg(fb, ci, F.CLOSE)
    worst = -np.inf
    for r in range(nt):
        s = src[r]
        if s < 0:
            out[r] = 0.0
            continue
        d = ref[s] - m_min[r]
        short = m_min[r] + d - 2.0 * max(close[r], 0.0) - pred[s] - hold[r]
        out[r] = short
        worst = max(worst, short)
    return worst


@njit(cache=True, error_model="numpy")
def rest_gradients(kin1, M1, n, nb, qd, ci):  # pragma: no cover - compiled
    """The barrier rows' coefficients at the rest position, ``a_r = G_s(X) M(X)`` (``kin1``
    and ``M1`` as :func:`corrected_margins` left them there), in place: the rest margin's
    change over a tick is ``dt a_r . u`` to first order, as ``X`` moves by ``dt u``."""
    _, _, _, G = kin_views(kin1, n, nb)
    src = iseg(ci, I.TWIST_SRC)
    A = qseg(qd, ci, Q.A).reshape(ci[H.M], n)
    for r in range(ci[H.NT]):
        s = src[r]
        if s < 0:
            continue
        for j in range(n):
            a = 0.0
            for k in range(6):
                a += G[s, k] * M1[k, j]
            A[r, j] = a


@njit(cache=True, error_model="numpy")
def begin_rows(ref, prev, gain, rest, hold, fb, qd, ci):  # pragma: no cover - compiled
    """This tick's hold-back and barrier rows for the margins ``ref`` the prediction starts
    from, in place.

    ``hold_r = gain min(ref_s - prev_s, 0)`` is the part of last tick's accepted prediction
    ``prev`` (``NaN``: none) that the margin fell short of (``gain = 0``: none). Where the
    rest excess ``d = ref_s - m_min`` is below the measured one ``d_m`` the closure becomes
    ``close_r d / d_m`` (the same rate of the rest excess). The row's bound becomes
    ``(-close_r - min(e_r, 0) - hold_r) / dt`` with its back-off when that is tighter (always
    with ``rest``: the rows are then those of :func:`rest_gradients`) and the box can still
    meet it; a rest row out of reach gets the box's best, a measured one stays as assembled
    (the acceptance decides)."""
    n, nt = ci[H.N], ci[H.NT]
    sc = fseg(fb, ci, F.SCALARS)
    dt, backoff = sc[S.DT], sc[S.BACKOFF]
    src = iseg(ci, I.TWIST_SRC)
    m_min, margins = fseg(fb, ci, F.TWIST_MMIN), fseg(fb, ci, F.MARGINS)
    close, curv = fseg(fb, ci, F.CLOSE), fseg(fb, ci, F.CURV)
    A = qseg(qd, ci, Q.A).reshape(ci[H.M], n)
    lb, ub = qseg(qd, ci, Q.LB), qseg(qd, ci, Q.UB)
    l, u = qseg(qd, ci, Q.L), qseg(qd, ci, Q.U)
    true_l = fseg(fb, ci, F.TRUE_L)
    for r in range(nt):
        s = src[r]
        hold[r] = 0.0
        if s < 0:
            continue
        if np.isfinite(prev[s]):
            hold[r] = gain * min(ref[s] - prev[s], 0.0)
        d, dm = ref[s] - m_min[r], margins[s] - m_min[r]
        c = close[r] * d / dm if d < dm and dm != 0.0 else close[r]
        tl = (-c - min(curv[r], 0.0) - hold[r]) / dt
        if not (rest or tl > true_l[r]):
            continue
        rmax, norm1 = 0.0, 0.0
        for j in range(n):
            a = A[r, j]
            rmax += max(a * lb[j], a * ub[j])
            norm1 += abs(a)
        bl = backoff * (1.0 + norm1 + abs(tl))
        if tl + 2.0 * bl > rmax:
            if not rest:
                continue
            tl = rmax - 3.0 * bl
        close[r] = c
        true_l[r] = tl
        l[r] = min(tl + bl, u[r])


@njit(cache=True, error_model="numpy")
def store_curvature(x, pred, ref, fb, qd, ci):  # pragma: no cover - compiled
    """Per barrier row the second-order part of the accepted command's predicted margin
    change, ``e_r = m_hat_s - ref_s - dt a_r . x`` (margin units; ``ref`` the margins the
    prediction starts from, as in :func:`shortfalls`), for the next tick's row."""
    n, nt = ci[H.N], ci[H.NT]
    dt = fseg(fb, ci, F.SCALARS)[S.DT]
    src = iseg(ci, I.TWIST_SRC)
    curv = fseg(fb, ci, F.CURV)
    A = qseg(qd, ci, Q.A).reshape(ci[H.M], n)
    for r in range(nt):
        s = src[r]
        if s < 0:
            curv[r] = 0.0
            continue
        ax = 0.0
        for j in range(n):
            ax += A[r, j] * x[j]
        curv[r] = pred[s] - ref[s] - dt * ax


@njit(cache=True, error_model="numpy")
def raise_barriers(x, short, fb, qd, ci, cushion):  # pragma: no cover - compiled
    """Secant correction: every barrier row ``r`` short by ``short_r > 0`` gets the true lower
    bound ``a_r . x + short_r / dt + cushion`` (and its back-off); False when some corrected
    bound is out of reach of the box."""
    dt = fseg(fb, ci, F.SCALARS)[S.DT]
    for r in range(ci[H.NT]):
        if short[r] > 0.0 and not raise_row(r, x, short[r] / dt, cushion, fb, qd, ci):
            return False
    return True


@njit(cache=True, error_model="numpy")
def ascent_candidate(b, fb, qd, ci, out):  # pragma: no cover - compiled
    """The box vertex that raises the barrier with the smallest excess fastest, taken from the
    braking command ``b`` toward it as far as the constant tier-1 rows allow; False when there
    is no barrier row."""
    n, nt, poly0, lin0 = ci[H.N], ci[H.NT], ci[H.POLY0], ci[H.LIN0]
    src = iseg(ci, I.TWIST_SRC)
    m_min, margins = fseg(fb, ci, F.TWIST_MMIN), fseg(fb, ci, F.MARGINS)
    A = qseg(qd, ci, Q.A).reshape(ci[H.M], n)
    lb, ub = qseg(qd, ci, Q.LB), qseg(qd, ci, Q.UB)
    true_l, true_u = fseg(fb, ci, F.TRUE_L), fseg(fb, ci, F.TRUE_U)
    best, row = np.inf, -1
    for r in range(nt):
        if src[r] >= 0 and margins[src[r]] - m_min[r] < best:
            best, row = margins[src[r]] - m_min[r], r
    if row < 0:
        return False
    for j in range(n):
        out[j] = ub[j] if A[row, j] > 0 else lb[j]
    # largest s in [0, 1] with the constant tier-1 rows held along b + s (out - b)
    s = 1.0
    for r in range(poly0, lin0):
        a0, a1 = 0.0, 0.0
        for j in range(n):
            a0 += A[r, j] * b[j]
            a1 += A[r, j] * (out[j] - b[j])
        if a1 > 1e-300 and a0 + a1 > true_u[r]:
            s = min(s, max(0.0, (true_u[r] - a0) / a1))
        elif a1 < -1e-300 and a0 + a1 < true_l[r]:
            s = min(s, max(0.0, (true_l[r] - a0) / a1))
    for j in range(n):
        out[j] = b[j] + s * (out[j] - b[j])
    return True


class MarginGuard:
    """Prediction, correction and margin-aware fallback of one controller (module docstring).

    Parameters
    ----------
    kinematics
        The controller's :class:`~planner.control.kinematics.KinematicsReader`.
    fb, ci, qd
        The controller's float buffer, integer layout and QP data
        (:mod:`planner.control.layout`).
    max_corrections
        Re-solves per tick after a prediction falls short.
    """

    def __init__(
        self,
        kinematics: KinematicsReader,
        fb: np.ndarray,
        ci: np.ndarray,
        qd: np.ndarray,
        max_corrections: int = 3,
    ) -> None:
        self._kinematics = kinematics
        model = kinematics.model
        self._lower = model if isinstance(model, LowerMobility) else None
        self._projection = model if isinstance(model, ManifoldProjection) else None
        self._fb, self._ci, self._qd = fb, ci, qd
        self.n = int(ci[H.N])
        self.nb = int(ci[H.NB])
        self.max_corrections = max_corrections
        self.dt = float(fb[ci[CI_F + F.SCALARS] + S.DT])
        self._q_next = np.zeros(self.n)
        self._R1 = np.zeros((3, 3))
        self._p1 = np.zeros(3)
        self._lu = np.zeros(48)
        self._M1 = np.zeros((6, self.n))
        self._pred = np.zeros(self.nb)
        self._short = np.zeros(int(ci[H.NT]))
        self._cand = np.zeros(self.n)
        self._zero = np.zeros(self.n)
        scalars = fb[ci[CI_F + F.SCALARS] : ci[CI_F + F.SCALARS + 1]]
        #: With a lag model the guard holds the margins at the rest position (module docstring).
        self.rest = bool(scalars[S.LAG] > 0)
        nb, nt = self.nb, int(ci[H.NT])
        #: The arrays a tick keeps for the next (:attr:`tick_state`), views of one buffer.
        self._tick = np.zeros(tick_state_size(self.n, nb, nt))
        self._rest, self._prev, self._hold, self._seed = tick_views(self._tick, self.n, nb, nt)
        self._prev[:] = np.nan
        self._kin1 = kinematics.buffer
        #: Weight of the last prediction's miss held back in this tick's rows and acceptance.
        self.miss_gain = MISS_GAIN
        self._ref = self._rest if self.rest else fb[ci[CI_F + F.MARGINS] : ci[CI_F + F.MARGINS + 1]]
        #: Stop-point rows (one per barrier row; module docstring).
        self.ns = int(ci[H.M] - ci[H.STOP0])
        self._pred_stop = np.zeros(self.nb)
        self._short_stop = np.zeros(self.ns)
        self._stop_predicted = False
        self._b = np.zeros(self.n)
        # the last stop pose predicted, the Newton start of the next (:func:`stop_seed`)
        self._seed[:] = np.nan
        #: Corrections (re-solves) of the last tick.
        self.corrections = 0

    def begin(self, q: np.ndarray, pose: Pose) -> None:
        """Start a tick at the measured ``(q, pose)``, after the tick's assembly and before
        the first solve: with a lag model the margins at the rest position ``X = q + tau v``
        (the reference of this tick's acceptance; the measured margins if they cannot be
        predicted), then the hold-back of the last prediction's miss and the barrier rows
        (:func:`begin_rows`)."""
        rest = False
        if self.rest:
            pred = self.predicted_margins(q, pose, self._zero)
            self._rest[:] = self._fb[self._ci[CI_F + F.MARGINS] : self._ci[CI_F + F.MARGINS + 1]]
            if pred is not None:
                self._rest[:] = pred
                rest_gradients(self._kin1, self._M1, self.n, self.nb, self._qd, self._ci)
                rest = True
        begin_rows(
            self._ref, self._prev, self.miss_gain, rest, self._hold, self._fb, self._qd,
            self._ci,
        )  # fmt: skip
        self._prev[:] = np.nan
        if self.ns:
            self._begin_stop(q, pose)

    def _begin_stop(self, q: np.ndarray, pose: Pose) -> None:
        """The stop-point rows, linearised at the stop point of the braking command (or, where
        that cannot be predicted, at the farthest of :data:`STOP_SIGMAS` of the way to it that
        can), or off (:func:`stop_rows`): also, without a prediction, where the last one shows
        the stop point far from every bound (:func:`stop_far`)."""
        fb, qd, ci = self._fb, self._qd, self._ci
        braking_of(fb, ci, self._b)
        if stop_far(q, self._b, fb, ci):
            stop_rows_off(fb, qd, ci, False)
            return
        for sigma in STOP_SIGMAS:
            pred = self.predicted_stop_margins(q, pose, self._b, sigma)
            if pred is not None:
                stop_rows(self._kin1, self._M1, pred, self._b, sigma, fb, qd, ci)
                return
        stop_rows_off(fb, qd, ci, True)

    def predicted_margins(self, q: np.ndarray, pose: Pose, x: np.ndarray) -> np.ndarray | None:
        """``[inverse margins; forward margin]`` after the command ``x`` from ``(q, pose)``
        (module docstring; at the rest position after it with a lag model), or ``None`` when
        the predicted pose cannot be evaluated."""
        predict_pose(
            x, q, pose.rotation, pose.position, self._fb, self._ci, self.rest, self._q_next,
            self._R1, self._p1,
        )  # fmt: skip
        for step in range(2):
            size = self._evaluate(self._pred)
            if size < 0:
                return None
            if (
                step
                or size <= NEWTON_STEP
                or not near_bound(self._pred, self._fb, self._ci, NEAR_BOUND)
            ):
                break
            # near a bound after a large step: a second Newton step from the corrected pose
            newton_pose(self._kin1, self._q_next, self._M1, self.n, self._R1, self._p1)
        return self._pred

    def predicted_stop_margins(
        self, q: np.ndarray, pose: Pose, x: np.ndarray, sigma: float = 1.0
    ) -> np.ndarray | None:
        """The margins at the stop point of the command ``x`` (one tick at ``x``, then braking
        to rest, :func:`predict_stop_pose`), by Newton steps of the inverse kinematics from the
        first-order pose or the last stop pose predicted, whichever is nearer in the motors
        (:func:`stop_seed`), until the step is below :data:`STOP_NEWTON_STEP` (at most
        :data:`STOP_EVALS` evaluations); ``None`` when a pose cannot be evaluated or the steps
        do not converge (``> STOP_FAIL_STEP``)."""
        predict_stop_pose(
            x, q, pose.rotation, pose.position, self._fb, self._ci, sigma, self._q_next,
            self._R1, self._p1,
        )  # fmt: skip
        stop_seed(q, self._q_next, self._seed, self._R1, self._p1)
        size = -1.0
        for step in range(STOP_EVALS):
            if step:
                newton_pose(self._kin1, self._q_next, self._M1, self.n, self._R1, self._p1)
            size = self._evaluate(self._pred_stop)
            if size < 0:
                return None
            if size <= STOP_NEWTON_STEP:
                break
        if size > STOP_FAIL_STEP:
            return None
        keep_stop_seed(self._kin1, self._M1, self._R1, self._p1, self.n, self._seed)
        return self._pred_stop

    def _evaluate(self, out: np.ndarray) -> float:
        """The Newton-corrected margins at the pose ``(p1, R1)`` for the motor position
        ``q_next`` into ``out``; the Newton step's size, or -1 when the pose cannot be
        evaluated."""
        try:
            if self._lower is not None:
                self._project(self._lower)
            kin1 = self._kinematics(Pose(self._p1, self._R1))
        except (ScrewkinError, ValueError, FloatingPointError):
            return -1.0
        self._kin1 = kin1
        return float(
            corrected_margins(kin1, self._q_next, self.n, self.nb, self._lu, self._M1, out)
        )

    def _project(self, model: LowerMobility) -> None:
        """Gauss-Newton onto the constraint manifold of a lower-mobility model, in place:
        ``delta = -J_c^+ c`` (``J_c`` the reciprocal rows of the constraint wrenches, which are
        the derivatives of the residuals per unit twist), twice: by the model's compiled
        projection when it has one."""
        if self._projection is not None and self._projection.project_to_manifold(
            self._p1, self._R1, 2
        ):
            return
        self._project_lstsq(model)

    def _project_lstsq(self, model: LowerMobility) -> None:
        """:meth:`_project` by numpy least squares (models without a compiled projection,
        and where the compiled one meets a singular ``J_c J_c^T``)."""
        for _ in range(2):
            pose = Pose(self._p1, self._R1)
            c = np.asarray(model.constraint_residuals(pose), dtype=float).reshape(-1)
            Jc = np.asarray(model.constraint_wrenches(pose), dtype=float)[:, WRENCH_TO_ROW]
            delta = -np.linalg.lstsq(Jc, c, rcond=None)[0]
            R0 = self._R1.copy()
            exp_left(delta[:3], R0, self._R1)
            self._p1 += delta[3:]

    def shortfall(self, q: np.ndarray, pose: Pose, x: np.ndarray) -> float:
        """Largest shortfall of ``x``'s predicted margins under the acceptance threshold
        (``<= 0``: accepted; ``inf`` when the prediction fails); per row in ``self._short``."""
        pred = self.predicted_margins(q, pose, x)
        self._stop_predicted = False
        self._short_stop[:] = 0.0
        if pred is None:
            self._short[:] = np.inf
            return np.inf
        fb, qd, ci = self._fb, self._qd, self._ci
        worst = float(shortfalls(pred, self._ref, self._hold, fb, ci, self._short))
        if self.ns and stop_linear_min(x, fb, qd, ci) < STOP_NEAR:
            stop = self.predicted_stop_margins(q, pose, x)
            if stop is None:
                # no assembly near the stop point: back toward the braking command's, to first
                # order, where that is nearer the bound
                if stop_toward_braking(x, self._b, fb, qd, ci, self._short_stop):
                    return max(worst, float(np.max(self._short_stop)))
                self._short_stop[:] = np.inf
                return np.inf
            self._stop_predicted = True
            worst = max(worst, float(stop_shortfalls(stop, self._fb, self._ci, self._short_stop)))
        return worst

    def correct(self, x: np.ndarray) -> bool:
        """Raise the short barrier and stop rows for a re-solve (False: out of reach of the
        box)."""
        if not (np.all(np.isfinite(self._short)) and np.all(np.isfinite(self._short_stop))):
            return False
        fb, qd, ci = self._fb, self._qd, self._ci
        return bool(
            raise_barriers(x, self._short, fb, qd, ci, CORRECTION_CUSHION)
            and raise_stop_rows(x, self._short_stop, fb, qd, ci, CORRECTION_CUSHION * self.dt)
        )

    def accept(self, x: np.ndarray) -> None:
        """Record the accepted command's second-order margin changes, at the next tick and at
        its stop point (its predictions must be the last ones made), for the next tick's
        rows."""
        store_curvature(x, self._pred, self._ref, self._fb, self._qd, self._ci)
        store_stop_curvature(x, self._pred_stop, self._stop_predicted, self._fb, self._qd, self._ci)
        self._prev[:] = self._pred

    @property
    def tick_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(rest margins, last accepted prediction, hold-back, stop seed)``: the arrays
        :meth:`begin`, :meth:`shortfall` and :meth:`accept` keep, for a compiled tick that does
        what they do on the same state (:mod:`planner.control._fused`)."""
        return self._rest, self._prev, self._hold, self._seed

    @property
    def tick_buffer(self) -> np.ndarray:
        """The one array whose views are :attr:`tick_state` (:func:`tick_views`), the form a
        compiled tick takes it in."""
        return self._tick

    def reset(self) -> None:
        """Forget the carried second-order terms."""
        ci = self._ci
        self._fb[ci[CI_F + F.CURV] : ci[CI_F + F.CURV + 1]] = 0.0
        self._fb[ci[CI_F + F.STOP_CURV] : ci[CI_F + F.STOP_CURV + 1]] = 0.0
        self._fb[ci[CI_F + F.STOP_SCREEN]] = -np.inf
        self._prev[:] = np.nan
        self._hold[:] = 0.0
        self._seed[:] = np.nan

    def warmup(self, q: np.ndarray, pose: Pose, x: np.ndarray) -> None:
        """Call every compiled kernel of the guard once at ``(q, pose)`` with the command ``x``
        (their compilation, or the load from numba's cache, happens here and not on the first
        tick that needs it), on a scratch guard over copies of the buffers: this guard and the
        controller's buffers are left as they were. The kernels that a tick calls only under a
        condition (the second Newton step near a bound, the secant correction, the carried
        curvature) are called directly, whatever the condition says at ``(q, pose)``.

        Raises
        ------
        screwkin.errors.ScrewkinError
            When the kinematics cannot be evaluated at ``pose``.
        """
        g = MarginGuard(
            self._kinematics, self._fb.copy(), self._ci, self._qd.copy(), self.max_corrections
        )
        g.safest(q, pose, x)  # prediction (both kernels and the shortfalls) and the ascent
        g.begin(q, pose)
        predict_pose(
            x, q, pose.rotation, pose.position, g._fb, g._ci, g.rest, g._q_next, g._R1, g._p1
        )
        if g._lower is not None:
            p1, R1 = g._p1.copy(), g._R1.copy()
            g._project(g._lower)
            g._p1[:], g._R1[:] = p1, R1
            g._project_lstsq(g._lower)  # the path a singular compiled projection takes
        kin1 = self._kinematics(Pose(g._p1, g._R1))
        corrected_margins(kin1, g._q_next, g.n, g.nb, g._lu, g._M1, g._pred)
        near_bound(g._pred, g._fb, g._ci, NEAR_BOUND)
        newton_pose(kin1, g._q_next, g._M1, g.n, g._R1, g._p1)
        shortfalls(g._pred, g._ref, g._hold, g._fb, g._ci, g._short)
        rest_gradients(kin1, g._M1, g.n, g.nb, g._qd, g._ci)
        begin_rows(g._ref, g._prev, g.miss_gain, g.rest, g._hold, g._fb, g._qd, g._ci)
        raise_barriers(x, np.zeros_like(g._short), g._fb, g._qd, g._ci, CORRECTION_CUSHION)
        store_curvature(x, g._pred, g._ref, g._fb, g._qd, g._ci)
        predict_stop_pose(
            x, q, pose.rotation, pose.position, g._fb, g._ci, 1.0, g._q_next, g._R1, g._p1
        )
        braking_of(g._fb, g._ci, g._b)
        keep_stop_seed(kin1, g._M1, g._R1, g._p1, g.n, g._seed)
        stop_seed(q, g._q_next, g._seed, g._R1, g._p1)
        stop_rows(kin1, g._M1, g._pred, g._b, 0.5, g._fb, g._qd, g._ci)
        stop_linear_min(x, g._fb, g._qd, g._ci)
        stop_shortfalls(g._pred, g._fb, g._ci, g._short_stop)
        stop_toward_braking(x, g._b, g._fb, g._qd, g._ci, g._short_stop)
        raise_stop_rows(x, np.ones_like(g._short_stop), g._fb, g._qd, g._ci, 0.0)
        store_stop_curvature(x, g._pred, True, g._fb, g._qd, g._ci)
        stop_far(q, g._b, g._fb, g._ci)
        stop_rows_off(g._fb, g._qd, g._ci, True)

    def safest(self, q: np.ndarray, pose: Pose, braking: np.ndarray) -> np.ndarray:
        """Of the braking command and the margin-ascent candidate, the one whose worst
        predicted shortfall is smallest (the braking command when no prediction works)."""
        best, best_short = braking, self._score(q, pose, braking)
        if ascent_candidate(braking, self._fb, self._qd, self._ci, self._cand):
            short = self._score(q, pose, self._cand)
            if short < best_short:
                best = self._cand.copy()
        return best

    def _score(self, q: np.ndarray, pose: Pose, x: np.ndarray) -> tuple[float, float]:
        """``(-worst excess, -worst one-tick excess)`` of ``x`` over the margin bounds, the
        worst excess over the next tick's margins and those at the stop point (``-inf`` where
        a prediction fails): candidates whose stop point cannot be predicted still compare by
        the one tick."""
        m_min = self._fb[self._ci[CI_F + F.M_MIN] : self._ci[CI_F + F.M_MIN + 1]]
        pred = self.predicted_margins(q, pose, x)
        if pred is None:
            return np.inf, np.inf
        tick = float(np.min(pred - m_min))
        worst = tick
        if self.ns:
            stop = self.predicted_stop_margins(q, pose, x)
            worst = min(worst, -np.inf if stop is None else float(np.min(stop - m_min)))
        return -worst, -tick
