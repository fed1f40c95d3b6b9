"""Compiled (numba) fast path of the 3-RPS model.

This module is private: :class:`~screwkin.manipulators.three_rps.model.ThreeRPS` calls it from
``evaluate``, ``state_vector``, ``project_to_manifold`` and ``forward_kinematics``. It implements
the same mathematics as the reference (numpy/CasADi) model, written as scalar loops; the tests
check the two agree to ``1e-12``. The dense LU, the cofactors and the SO(3) increment are the
shared kernels of :mod:`screwkin._compiled`.

Geometry is one packed float64 vector, the model's ``geometry_vector()``:
``[a_i (9); t_i (9); b^P_i (9); L]``. Per leg ``i`` at the pose ``(p, R)``:

.. math::

    b_i = R b^P_i,\\quad d_i = p + b_i - a_i,\\quad l_i = |d_i|,\\quad s_i = d_i / l_i,
    \\quad c_i = t_i \\cdot d_i,

with actuation row ``[(b_i x s_i)^T, s_i^T]`` and constraint row ``[(b_i x t_i)^T, t_i^T]``
(the reciprocal rows of the leg line and of the constraint wrench, moments about P). The forward
margin is the pencil margin of the three blocks (actuation row, constraint row) with the moment
columns over ``L``: ``f = |det M| / prod_i sqrt(g_i)``, ``g_i = |a_i|^2 |c_i|^2 - (a_i . c_i)^2``
for the scaled rows ``a_i``, ``c_i`` of block ``i``.

Its gradient per unit twist ``[omega; v_P]`` (left increments) is analytic, with
``db_i = omega x b_i``, ``dd_i = v_P + omega x b_i``, ``ds_i = (I - s_i s_i^T) dd_i / l_i`` and
``dt_i = 0``:

.. math::

    df = \\mathrm{sign}(\\det M) \\frac{\\langle C, dM \\rangle}{\\prod_i \\sqrt{g_i}}
         - \\frac{f}{2} \\sum_i \\frac{dg_i}{g_i},

``C`` the cofactor matrix of ``M``. The packed state (:func:`evaluate_pose`) is the controller's
square system: ``J_x`` the three actuation rows then the three constraint rows, ``J_q`` the
identity on the actuation rows and zero on the constraint rows, so ``J_x xdot = J_q u`` holds for
every feasible twist.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from ..._compiled import cofactors, det, exp_left, lu, lu_solve
from ...errors import InvalidInputError, UnreachablePoseError
from ...pose import Pose
from .._checks import (
    COINCIDENCE_TOL,
    check_leg_lengths,
    plain_forward_arguments,
    plain_pose,
    single_numeric,
)
from .._trust_region import ACCEPT, CONVERGED, EXHAUSTED, EXPAND, SHRINK, STALLED, dogleg
from ..base import KinematicState

__all__ = [
    "GEOMETRY_SIZE",
    "STATE_SIZE",
    "evaluate_pose",
    "forward_kinematics",
    "project",
    "projection",
    "quick_forward",
    "solve_forward",
    "state",
    "state_vector",
]

#: Length of the packed geometry vector: a (9), t (9), b (9), L (1).
GEOMETRY_SIZE = 28
_A, _T, _B, _L = 0, 9, 18, 27

#: Length of the packed state of :func:`evaluate_pose`: q (3), J_x (36), J_q (18), inverse
#: margins (3), forward margin (1), margin gradients (4 x 6).
STATE_SIZE = 85
_Q, _JX, _JQ, _MI, _MF, _G = 0, 3, 39, 57, 60, 61

#: Outcomes of :func:`evaluate_pose` (besides 0, feasible).
INFEASIBLE, ZERO_LEG = 1, 2
#: Extra outcome of :func:`forward_kinematics`: the guess has a zero-length leg.
ZERO_LEG_GUESS = 3

# Per-leg work row layout (W has shape (3, _NW)): b, d, s, b x s, b x t, length, residual.
_WB, _WD, _WS, _WBS, _WBT, _WL, _WC = 0, 3, 6, 9, 12, 15, 16
_NW = 17


@njit(cache=True)
def _legs(p, R, g, W):  # pragma: no cover - compiled
    """Fill the work rows of the three legs at ``(p, R)``; return the first leg of length at
    most ``COINCIDENCE_TOL`` (its ``s`` and ``b x s`` left unset) or ``-1``."""
    short = -1
    for i in range(3):
        for r in range(3):
            W[i, _WB + r] = (
                R[r, 0] * g[_B + 3 * i] + R[r, 1] * g[_B + 3 * i + 1] + R[r, 2] * g[_B + 3 * i + 2]
            )
        b0, b1, b2 = W[i, _WB], W[i, _WB + 1], W[i, _WB + 2]
        d0 = p[0] + b0 - g[_A + 3 * i]
        d1 = p[1] + b1 - g[_A + 3 * i + 1]
        d2 = p[2] + b2 - g[_A + 3 * i + 2]
        W[i, _WD], W[i, _WD + 1], W[i, _WD + 2] = d0, d1, d2
        t0, t1, t2 = g[_T + 3 * i], g[_T + 3 * i + 1], g[_T + 3 * i + 2]
        W[i, _WC] = t0 * d0 + t1 * d1 + t2 * d2
        W[i, _WBT] = b1 * t2 - b2 * t1
        W[i, _WBT + 1] = b2 * t0 - b0 * t2
        W[i, _WBT + 2] = b0 * t1 - b1 * t0
        li = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        W[i, _WL] = li
        if li <= COINCIDENCE_TOL:
            if short < 0:
                short = i
            continue
        s0, s1, s2 = d0 / li, d1 / li, d2 / li
        W[i, _WS], W[i, _WS + 1], W[i, _WS + 2] = s0, s1, s2
        W[i, _WBS] = b1 * s2 - b2 * s1
        W[i, _WBS + 1] = b2 * s0 - b0 * s2
        W[i, _WBS + 2] = b0 * s1 - b1 * s0
    return short


@njit(cache=True)
def _margin(g, W, M, work, perm, gram):  # pragma: no cover - compiled
    """The scaled pencil matrix ``M`` (rows: actuation 0, constraint 0, actuation 1, ...), the
    Gram determinants ``gram[i]`` of its blocks and ``(det M, forward margin)``."""
    L = g[_L]
    for i in range(3):
        for c in range(3):
            M[2 * i, c] = W[i, _WBS + c] / L
            M[2 * i, 3 + c] = W[i, _WS + c]
            M[2 * i + 1, c] = W[i, _WBT + c] / L
            M[2 * i + 1, 3 + c] = g[_T + 3 * i + c]
    denominator = 1.0
    for i in range(3):
        gaa, gcc, gac = 0.0, 0.0, 0.0
        for c in range(6):
            a, b = M[2 * i, c], M[2 * i + 1, c]
            gaa += a * a
            gcc += b * b
            gac += a * b
        gram[i] = gaa * gcc - gac * gac
        denominator *= math.sqrt(max(gram[i], 0.0))
    det_m = det(M, 6, work, perm)
    if denominator > 0.0:
        return det_m, abs(det_m) / denominator
    return det_m, 0.0


@njit(cache=True)
def _gradient(g, W, M, gram, det_m, fwd, grad, work, sub, perm):  # pragma: no cover - compiled
    """``grad`` (6,): the forward margin's rate per unit twist ``[omega; v_P]`` (module
    docstring); zero where a block is degenerate (the margin is the constant 0 there)."""
    for k in range(6):
        grad[k] = 0.0
    denominator = 1.0
    for i in range(3):
        if gram[i] <= 0.0:
            return
        denominator *= math.sqrt(gram[i])
    L = g[_L]
    C = np.empty((6, 6))
    cofactors(M, C, work, sub, perm)
    sign = 1.0 if det_m >= 0 else -1.0
    db = np.empty(3)
    dd = np.empty(3)
    ds = np.empty(3)
    da = np.empty(6)
    dc = np.empty(6)
    for k in range(6):
        ddet = 0.0
        dlog = 0.0
        for i in range(3):
            b0, b1, b2 = W[i, _WB], W[i, _WB + 1], W[i, _WB + 2]
            for c in range(3):
                db[c] = 0.0
                dd[c] = 0.0
            if k < 3:  # omega = e_k: db = e_k x b, dd = db
                db[(k + 1) % 3] = -W[i, _WB + (k + 2) % 3]
                db[(k + 2) % 3] = W[i, _WB + (k + 1) % 3]
                for c in range(3):
                    dd[c] = db[c]
            else:  # v_P = e_(k-3)
                dd[k - 3] = 1.0
            s0, s1, s2 = W[i, _WS], W[i, _WS + 1], W[i, _WS + 2]
            sdd = s0 * dd[0] + s1 * dd[1] + s2 * dd[2]
            li = W[i, _WL]
            ds[0] = (dd[0] - s0 * sdd) / li
            ds[1] = (dd[1] - s1 * sdd) / li
            ds[2] = (dd[2] - s2 * sdd) / li
            t0, t1, t2 = g[_T + 3 * i], g[_T + 3 * i + 1], g[_T + 3 * i + 2]
            # d(b x s) = db x s + b x ds; d(b x t) = db x t
            da[0] = (db[1] * s2 - db[2] * s1 + b1 * ds[2] - b2 * ds[1]) / L
            da[1] = (db[2] * s0 - db[0] * s2 + b2 * ds[0] - b0 * ds[2]) / L
            da[2] = (db[0] * s1 - db[1] * s0 + b0 * ds[1] - b1 * ds[0]) / L
            da[3], da[4], da[5] = ds[0], ds[1], ds[2]
            dc[0] = (db[1] * t2 - db[2] * t1) / L
            dc[1] = (db[2] * t0 - db[0] * t2) / L
            dc[2] = (db[0] * t1 - db[1] * t0) / L
            dc[3], dc[4], dc[5] = 0.0, 0.0, 0.0
            gaa, gcc, gac = 0.0, 0.0, 0.0
            dgaa, dgcc, dgac = 0.0, 0.0, 0.0
            for c in range(6):
                a, b = M[2 * i, c], M[2 * i + 1, c]
                ddet += C[2 * i, c] * da[c] + C[2 * i + 1, c] * dc[c]
                gaa += a * a
                gcc += b * b
                gac += a * b
                dgaa += 2.0 * a * da[c]
                dgcc += 2.0 * b * dc[c]
                dgac += da[c] * b + a * dc[c]
            dlog += (dgaa * gcc + gaa * dgcc - 2.0 * gac * dgac) / gram[i]
        grad[k] = sign * ddet / denominator - 0.5 * fwd * dlog


@njit(cache=True)
def evaluate_pose(p, R, g, gradients, tol):  # pragma: no cover - compiled
    """IK, the square Jacobians, margins (and margin gradients) at one pose, packed.

    Parameters
    ----------
    p, R
        Position ``(3,)`` and rotation ``(3, 3)`` (validated by the caller).
    g
        Packed geometry (module docstring).
    gradients
        Also compute the forward margin's gradient.
    tol
        Largest ``|c_i|`` (m) of a feasible pose.

    Returns
    -------
    status : int
        0 feasible, ``INFEASIBLE`` (a constraint misses by more than ``tol``) or ``ZERO_LEG``.
    leg : int
        The leg at fault (the largest ``|c_i|``, first of equals; the first zero leg), or -1.
    miss : float
        Its ``|c_i|`` or length, metres.
    out : numpy.ndarray
        ``(STATE_SIZE,)``: ``[q (3); J_x (6 x 6); J_q (6 x 3); inverse margins (3); forward
        margin; G (4 x 6)]`` (module docstring), the gradients zeros unless requested; zeros
        unless feasible.
    """
    out = np.zeros(STATE_SIZE)
    W = np.empty((3, _NW))
    short = _legs(p, R, g, W)
    worst, leg = -1.0, -1
    for i in range(3):
        c = abs(W[i, _WC])
        if c > worst:
            worst, leg = c, i
    if not worst <= tol:
        return INFEASIBLE, leg, worst, out
    if short >= 0:
        return ZERO_LEG, short, W[short, _WL], out
    M = np.empty((6, 6))
    work = np.empty((6, 6))
    perm = np.empty(6, dtype=np.int64)
    gram = np.empty(3)
    det_m, fwd = _margin(g, W, M, work, perm, gram)
    for i in range(3):
        out[_Q + i] = W[i, _WL]
        for c in range(3):
            out[_JX + 6 * i + c] = W[i, _WBS + c]
            out[_JX + 6 * i + 3 + c] = W[i, _WS + c]
            out[_JX + 6 * (3 + i) + c] = W[i, _WBT + c]
            out[_JX + 6 * (3 + i) + 3 + c] = g[_T + 3 * i + c]
        out[_JQ + 4 * i] = 1.0
        out[_MI + i] = 1.0
    out[_MF] = fwd
    if gradients:
        grad = np.empty(6)
        _gradient(g, W, M, gram, det_m, fwd, grad, work, np.empty((5, 5)), perm)
        for c in range(6):
            out[_G + 18 + c] = grad[c]
    return 0, -1, 0.0, out


@njit(cache=True)
def project(p, R, g, steps):  # pragma: no cover - compiled
    """``steps`` Gauss-Newton steps onto the motion manifold, in place on ``p`` (3,), ``R``
    (3, 3): the minimum-norm twist ``delta = -J_c^T (J_c J_c^T)^-1 c`` with ``J_c`` the
    constraint rows ``[(b_i x t_i)^T, t_i^T]`` (the derivatives of the residuals ``c`` per unit
    twist), applied as ``R <- exp([delta_w]x) R``, ``p <- p + delta_v``.

    Returns False when ``J_c J_c^T`` is singular at a step (a constraint singularity: the caller
    takes its least-squares path); the steps before it are kept.
    """
    W = np.empty((3, _NW))
    Jc = np.empty((3, 6))
    N = np.empty((3, 3))
    perm = np.empty(3, dtype=np.int64)
    c = np.empty(3)
    y = np.empty(3)
    w = np.empty(3)
    R0 = np.empty((3, 3))
    for _ in range(steps):
        _legs(p, R, g, W)
        for i in range(3):
            c[i] = W[i, _WC]
            for k in range(3):
                Jc[i, k] = W[i, _WBT + k]
                Jc[i, 3 + k] = g[_T + 3 * i + k]
        for i in range(3):
            for j in range(3):
                s = 0.0
                for k in range(6):
                    s += Jc[i, k] * Jc[j, k]
                N[i, j] = s
        _, ratio = lu(N, 3, perm)
        if not ratio > 0.0:
            return False
        lu_solve(N, 3, perm, c, y)
        for k in range(3):
            w[k] = -(Jc[0, k] * y[0] + Jc[1, k] * y[1] + Jc[2, k] * y[2])
        for k in range(3):
            p[k] -= Jc[0, 3 + k] * y[0] + Jc[1, 3 + k] * y[1] + Jc[2, 3 + k] * y[2]
        R0[:, :] = R
        exp_left(w, R0, R)
    return True


@njit(cache=True)
def _closure(target, p, R, g, r, J):  # pragma: no cover - compiled
    """Residuals ``r = [l - target; c]`` (m) and their Jacobian ``J`` w.r.t. the scaled twist
    ``[L dw; dv]`` at ``(p, R)``; False at a zero-length leg (``r``, ``J`` then unset)."""
    W = np.empty((3, _NW))
    if _legs(p, R, g, W) >= 0:
        return False
    L = g[_L]
    for i in range(3):
        r[i] = W[i, _WL] - target[i]
        r[3 + i] = W[i, _WC]
        for k in range(3):
            J[i, k] = W[i, _WBS + k] / L
            J[i, 3 + k] = W[i, _WS + k]
            J[3 + i, k] = W[i, _WBT + k] / L
            J[3 + i, 3 + k] = g[_T + 3 * i + k]
    return True


@njit(cache=True, error_model="numpy")
def forward_kinematics(target, p, R, g, tol, max_iterations, scale):  # pragma: no cover
    """The reference's trust-region Newton (:func:`screwkin.manipulators._trust_region.
    solve_batch`) for one problem, one trial step an iteration: ``(p, R, err, iterations,
    status)`` with ``status`` ``CONVERGED``, ``EXHAUSTED``, ``STALLED`` or ``ZERO_LEG_GUESS``.

    ``p``, ``R`` are the guess (copied); ``scale`` the problem's length scale (``delta <= 4
    scale``; stalled when ``delta < 1e-15 scale``); the first trust radius is ``L``.
    """
    L = g[_L]
    p = p.copy()
    R = R.copy()
    r = np.empty(6)
    J = np.empty((6, 6))
    r_new = np.empty(6)
    J_new = np.empty((6, 6))
    LU = np.empty((6, 6))
    perm = np.empty(6, dtype=np.int64)
    xn = np.empty(6)
    neg_r = np.empty(6)
    grad = np.empty(6)
    Jg = np.empty(6)
    step = np.empty(6)
    w = np.empty(3)
    R_new = np.empty((3, 3))
    p_new = np.empty(3)
    if not _closure(target, p, R, g, r, J):
        return p, R, math.nan, 0, ZERO_LEG_GUESS
    err = np.abs(r).max()
    cost = np.sum(r * r)
    delta = L
    delta_max = 4.0 * scale
    delta_min = 1e-15 * scale
    if err <= tol:
        return p, R, err, 0, CONVERGED
    for it in range(max_iterations):
        for a in range(6):
            s = 0.0
            for i in range(6):
                s += J[i, a] * r[i]
            grad[a] = s
        for i in range(6):
            s = 0.0
            for a in range(6):
                s += J[i, a] * grad[a]
            Jg[i] = s
        gg = np.sum(grad * grad)
        jgjg = np.sum(Jg * Jg)
        LU[:, :] = J
        _, ratio = lu(LU, 6, perm)
        newton_ok = ratio > 0.0
        if newton_ok:
            for i in range(6):
                neg_r[i] = -r[i]
            lu_solve(LU, 6, perm, neg_r, xn)
            newton_ok = np.all(np.isfinite(xn))
        length = dogleg(xn, newton_ok, grad, gg, jgjg, delta, step)
        pred = 0.0
        for i in range(6):
            s = r[i]
            for a in range(6):
                s += J[i, a] * step[a]
            pred += s * s
        pred = cost - pred
        for c in range(3):
            w[c] = step[c] / L
            p_new[c] = p[c] + step[3 + c]
        exp_left(w, R, R_new)
        cost_new = math.nan
        if _closure(target, p_new, R_new, g, r_new, J_new):
            cost_new = np.sum(r_new * r_new)
        rho = (cost - cost_new) / pred if pred != 0.0 else math.nan
        ok = math.isfinite(cost_new) and pred > 0.0 and cost_new < cost and rho > ACCEPT
        if ok:
            p, p_new = p_new, p
            R, R_new = R_new, R
            r, r_new = r_new, r
            J, J_new = J_new, J
            cost = cost_new
            err = np.abs(r).max()
        # the trust radius of _trust_region.next_radius
        if ok and rho > EXPAND:
            delta = min(max(delta, 2.0 * length), delta_max)
        elif not ok or rho < SHRINK:
            delta = 0.25 * length
        if ok and err <= tol:
            return p, R, err, it + 1, CONVERGED
        if gg == 0.0 or (delta < delta_min and not ok):
            return p, R, err, it + 1, STALLED
    return p, R, err, max_iterations, EXHAUSTED


# ----------------------------------------------------------------------------------------------
# Python entry points (argument checks, typed results, errors)


def _contiguous(pose: Any, what: str) -> Pose:
    """``pose`` (one numeric pose, else the reference's error) with float64 C-contiguous
    arrays."""
    if plain_pose(pose):
        return pose
    pose = single_numeric(pose, what)
    return Pose(
        np.ascontiguousarray(pose.position, dtype=np.float64),
        np.ascontiguousarray(pose.rotation, dtype=np.float64),
    )


def state_vector(model: Any, pose: Any, gradients: bool, tolerance: float) -> np.ndarray:
    """The packed ``(STATE_SIZE,)`` state of :func:`evaluate_pose`: the model's
    ``state_vector``.

    Raises
    ------
    InvalidInputError
        When ``pose`` is not one numeric :class:`Pose`.
    UnreachablePoseError
        The reference model's error (its ``inverse_kinematics`` is asked to raise it) for a pose
        off the motion manifold or with a zero-length leg.
    """
    pose = _contiguous(pose, "state_vector")
    status, leg, miss, out = evaluate_pose(
        pose.position, pose.rotation, model._fast_geometry, bool(gradients), float(tolerance)
    )
    if status:
        model.inverse_kinematics(pose, tolerance=tolerance)  # raises the reference's error
        if status == ZERO_LEG:
            check_leg_lengths(np.array([1.0] * leg + [miss]))
        raise UnreachablePoseError(
            leg, f"B_{leg} is {miss:.3g} m off the plane its revolute joint allows", miss=miss
        )
    return out


def state(model: Any, pose: Any, gradients: bool, tolerance: float) -> KinematicState:
    """:class:`KinematicState` at one numeric pose (the actuation rows of :func:`state_vector`):
    the model's ``evaluate``; its errors."""
    out = state_vector(model, pose, gradients, tolerance)
    return KinematicState(
        out[_Q:_JX],
        out[_JX : _JX + 18].reshape(3, 6),
        out[_JQ : _JQ + 9].reshape(3, 3),
        out[_MI:_MF],
        float(out[_MF]),
        out[_G:STATE_SIZE].reshape(4, 6) if gradients else None,
    )


def _work_array(x: Any, shape: tuple[int, ...], name: str) -> None:
    """Refuse anything but a writeable float64 C-contiguous array of ``shape`` and finite
    entries (the in-place arguments of :func:`projection`)."""
    if not (
        type(x) is np.ndarray
        and x.shape == shape
        and x.dtype == np.float64
        and x.flags.c_contiguous
        and x.flags.writeable
    ):
        raise InvalidInputError(
            name,
            f"expected a writeable float64 C-contiguous array of shape {shape} (it is changed in "
            f"place), got {type(x).__name__} {getattr(x, 'shape', '')}; pass np.array(..., "
            "dtype=float)",
        )
    if not np.isfinite(x).all():
        raise InvalidInputError(name, "contains NaN or infinite entries")


def projection(model: Any, position: Any, rotation: Any, steps: Any) -> bool:
    """:func:`project` on the caller's arrays, changed in place: the model's
    ``project_to_manifold``.

    Raises
    ------
    InvalidInputError
        When ``position`` / ``rotation`` are not writeable float64 C-contiguous ``(3,)`` /
        ``(3, 3)`` arrays of finite numbers, or ``steps`` is not a positive integer.
    """
    _work_array(position, (3,), "position")
    _work_array(rotation, (3, 3), "rotation")
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
        raise InvalidInputError("steps", f"expected a positive integer, got {steps!r}")
    return bool(project(position, rotation, model._fast_geometry, int(steps)))


def quick_forward(
    model: Any, lengths: Any, guess: Any, tolerance: Any, max_iterations: Any
) -> Pose | None:
    """The converged assembly for plain, valid arguments (a float64 ``(3,)`` array of positive
    lengths, one numeric pose, a float tolerance and an int count in range), else ``None``: the
    caller's checked path then validates the arguments and reports the failure (a real-time
    loop pays for neither)."""
    if not plain_forward_arguments(lengths, 3, guess, tolerance, max_iterations):
        return None
    scale = max(float(model.characteristic_length), float(lengths.max()))
    p, R, _, _, status = forward_kinematics(
        lengths,
        guess.position,
        guess.rotation,
        model._fast_geometry,
        tolerance,
        max_iterations,
        scale,
    )
    return Pose(p, R) if status == CONVERGED else None


def solve_forward(
    model: Any, lengths: np.ndarray, guess: Pose, tolerance: float, max_iterations: int
) -> tuple[np.ndarray, np.ndarray, float, int, int]:
    """:func:`forward_kinematics` from one numeric pose ``guess`` to the checked ``lengths``:
    ``(p, R, err, iterations, status)``."""
    guess = _contiguous(guess, "forward_kinematics")
    scale = max(float(model.characteristic_length), float(lengths.max()))
    return forward_kinematics(
        np.ascontiguousarray(lengths, dtype=np.float64),
        guess.position,
        guess.rotation,
        model._fast_geometry,
        float(tolerance),
        int(max_iterations),
        scale,
    )
