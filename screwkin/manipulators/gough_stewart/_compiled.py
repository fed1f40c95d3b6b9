"""Compiled (numba) fast path of the Gough-Stewart model.

Scalar-loop versions of the same formulas as the reference implementation in
:mod:`screwkin.manipulators.gough_stewart.model`, for the one-pose calls of a control loop:
``evaluate``, ``state_vector`` (the controller's packed state, :func:`packed_state`) and
``forward_kinematics``. Tests check them against the reference path. The dense linear algebra
and the SO(3) increment are the shared kernels of :mod:`screwkin._compiled`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from ..._compiled import cofactors, det, exp_left, lu, lu_solve
from ...pose import Pose
from .._checks import (
    COINCIDENCE_TOL,
    check_leg_lengths,
    plain_forward_arguments,
    plain_pose,
    single_numeric,
)
from .._trust_region import ACCEPT, EXPAND, SHRINK, dogleg
from ..base import KinematicState

__all__ = [
    "STATE_SIZE",
    "fast_fk",
    "fast_gradient",
    "fast_state",
    "packed_state",
    "quick_forward",
    "state",
    "state_vector",
]

#: Length of the packed state of :func:`packed_state`: q (6), J_x (36), J_q (36), inverse
#: margins (6), forward margin (1), margin gradients (7 x 6).
STATE_SIZE = 127
_Q, _JX, _JQ, _MI, _MF, _G = 0, 6, 42, 78, 84, 85


@njit(cache=True, error_model="numpy")
def _leg(p, R, A, B, i):  # pragma: no cover - compiled
    """Leg ``i`` at ``(p, R)``: ``b = R B_i`` (3), ``d = p + b - A_i`` (3) and ``|d|``."""
    b0 = R[0, 0] * B[i, 0] + R[0, 1] * B[i, 1] + R[0, 2] * B[i, 2]
    b1 = R[1, 0] * B[i, 0] + R[1, 1] * B[i, 1] + R[1, 2] * B[i, 2]
    b2 = R[2, 0] * B[i, 0] + R[2, 1] * B[i, 1] + R[2, 2] * B[i, 2]
    d0, d1, d2 = p[0] + b0 - A[i, 0], p[1] + b1 - A[i, 1], p[2] + b2 - A[i, 2]
    return b0, b1, b2, d0, d1, d2, math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@njit(cache=True, error_model="numpy")
def fast_state(p, R, A, B, L):  # pragma: no cover - compiled
    """q (6,), Jx (6, 6), M (6, 6) (moments over L), det M, row norms of M, margin.

    At a leg ``i`` of length at most ``COINCIDENCE_TOL`` it stops and returns the margin
    ``-1 - i``; ``q`` then holds the lengths of legs ``0..i`` and zeros after.
    """
    q = np.zeros(6)
    Jx = np.empty((6, 6))
    M = np.empty((6, 6))
    norms = np.empty(6)
    prod = 1.0
    for i in range(6):
        b0, b1, b2, d0, d1, d2, li = _leg(p, R, A, B, i)
        q[i] = li
        if li <= COINCIDENCE_TOL:
            return q, Jx, M, 0.0, norms, -1.0 - i
        s0, s1, s2 = d0 / li, d1 / li, d2 / li
        m0, m1, m2 = b1 * s2 - b2 * s1, b2 * s0 - b0 * s2, b0 * s1 - b1 * s0
        Jx[i, 0], Jx[i, 1], Jx[i, 2], Jx[i, 3], Jx[i, 4], Jx[i, 5] = m0, m1, m2, s0, s1, s2
        M[i, 0], M[i, 1], M[i, 2] = m0 / L, m1 / L, m2 / L
        M[i, 3], M[i, 4], M[i, 5] = s0, s1, s2
        norms[i] = math.sqrt(1.0 + (m0 * m0 + m1 * m1 + m2 * m2) / (L * L))
        prod *= norms[i]
    det_m = det(M, 6, np.empty((6, 6)), np.empty(6, dtype=np.int64))
    return q, Jx, M, det_m, norms, abs(det_m) / prod


@njit(cache=True, error_model="numpy")
def fast_gradient(p, R, B, Jx, q, M, det_m, norms, fwd, L):  # pragma: no cover - compiled
    """Gradient of the forward margin w.r.t. the twist [omega; v_P] (see ``evaluate``).

    The cofactors of ``M`` (``adj(M) = C^T``) come from one LU where ``M`` is well conditioned
    and from explicit minors otherwise (:func:`screwkin._compiled.cofactors`), so the gradient
    is exact also at a forward singularity.
    """
    C = np.empty((6, 6))
    cofactors(M, C, np.empty((6, 6)), np.empty((5, 5)), np.empty(6, dtype=np.int64))
    prod = 1.0
    for i in range(6):
        prod *= norms[i]
    sign = 1.0 if det_m >= 0 else -1.0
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
                ddet += C[i, c] * md[c] / L + C[i, c + 3] * sd[c]
                dn += M[i, c] * md[c] / L + M[i, c + 3] * sd[c]
            dlog += dn / (norms[i] * norms[i])
        grad[k] = sign * ddet / prod - fwd * dlog
    return grad


@njit(cache=True, error_model="numpy")
def packed_state(p, R, A, B, L, gradients):  # pragma: no cover - compiled
    """IK, Jacobians, margins (and the margin gradients) at one pose, packed: ``(leg, out)``.

    ``out`` is ``(STATE_SIZE,)``: ``[q (6); J_x (36); J_q = I (36); inverse margins = 1 (6);
    forward margin (1); G (7 x 6)]``, matrices row-major, ``G``'s six inverse rows zero and its
    last row :func:`fast_gradient` when ``gradients`` (else zeros). ``leg`` is ``-1``, or the
    first leg of length at most ``COINCIDENCE_TOL`` (then ``out`` is zeros).
    """
    out = np.zeros(STATE_SIZE)
    q, Jx, M, det_m, norms, fwd = fast_state(p, R, A, B, L)
    if fwd < 0:
        return int(-1.0 - fwd), out
    for i in range(6):
        out[_Q + i] = q[i]
        for c in range(6):
            out[_JX + 6 * i + c] = Jx[i, c]
        out[_JQ + 7 * i] = 1.0
        out[_MI + i] = 1.0
    out[_MF] = fwd
    if gradients:
        grad = fast_gradient(p, R, B, Jx, q, M, det_m, norms, fwd, L)
        for c in range(6):
            out[_G + 36 + c] = grad[c]
    return -1, out


@njit(cache=True, error_model="numpy")
def _fast_residual(target, p, R, A, B, L, r, J):  # pragma: no cover - compiled
    """Fill r = l(p, R) - target and the scaled Jacobian J; return False at a zero leg."""
    for i in range(6):
        b0, b1, b2, d0, d1, d2, li = _leg(p, R, A, B, i)
        r[i] = li - target[i]
        if li <= COINCIDENCE_TOL:
            return False
        s0, s1, s2 = d0 / li, d1 / li, d2 / li
        J[i, 0] = (b1 * s2 - b2 * s1) / L
        J[i, 1] = (b2 * s0 - b0 * s2) / L
        J[i, 2] = (b0 * s1 - b1 * s0) / L
        J[i, 3], J[i, 4], J[i, 5] = s0, s1, s2
    return True


@njit(cache=True, error_model="numpy")
def fast_fk(target, p, R, A, B, L, tol, max_iterations):  # pragma: no cover - compiled
    """Trust-region Newton (Powell dogleg) of ``forward_kinematics``: (p, R, err, iterations,
    status).

    The unknown is the scaled twist ``x = [L dw; dv]`` (``R <- exp([dw]x) R``, ``p <- p + dv``);
    the model of the residual is ``r + J x``. Each iteration takes the dogleg step inside the
    trust radius ``delta`` (starting at ``L``), and keeps it when the actual decrease of
    ``|r|^2`` is a positive fraction of the predicted one, ``rho = ared / pred > 1e-4``; ``delta``
    doubles after a very good step (``rho > 0.75``) and shrinks to a quarter of the step after a
    poor or rejected one. Near a regular assembly the full Newton step ``x = -J^-1 r`` (one LU of
    the square ``J``, not of ``J^T J``, so an ill-conditioned ``J`` is not squared) is inside the
    region and accepted, so the convergence is quadratic; far away the steps are cut to the region
    and bent towards steepest descent, so the iteration does not diverge.

    status 0 converged, 1 too many iterations, 2 stalled (the trust region shrank to nothing: no
    assembly near the guess, a singular one, or a tolerance below the rounding level), 3 zero leg.
    """
    r = np.empty(6)
    J = np.empty((6, 6))
    r_new = np.empty(6)
    J_new = np.empty((6, 6))
    W = np.empty((6, 6))
    perm = np.empty(6, dtype=np.int64)
    xn = np.empty(6)
    neg_r = np.empty(6)
    g = np.empty(6)
    Jg = np.empty(6)
    step = np.empty(6)
    R_new = np.empty((3, 3))
    p_new = np.empty(3)
    if not _fast_residual(target, p, R, A, B, L, r, J):
        return p, R, np.abs(r).max(), 0, 3
    scale = L
    for a in range(6):
        scale = max(scale, target[a])
    delta = L
    delta_max = 4.0 * scale
    delta_min = 1e-15 * scale
    cost = np.sum(r * r)
    for it in range(max_iterations):
        err = np.abs(r).max()
        if err <= tol:
            return p, R, err, it, 0
        for a in range(6):
            s = 0.0
            for i in range(6):
                s += J[i, a] * r[i]
            g[a] = s
        for i in range(6):
            s = 0.0
            for a in range(6):
                s += J[i, a] * g[a]
            Jg[i] = s
        gg = np.sum(g * g)
        jgjg = np.sum(Jg * Jg)
        if gg == 0.0:
            return p, R, err, it, 2
        W[:, :] = J
        _, ratio = lu(W, 6, perm)
        newton_ok = ratio > 0.0
        if newton_ok:
            for i in range(6):
                neg_r[i] = -r[i]
            lu_solve(W, 6, perm, neg_r, xn)
            newton_ok = np.all(np.isfinite(xn))
        while True:
            length = dogleg(xn, newton_ok, g, gg, jgjg, delta, step)
            pred = 0.0
            for i in range(6):
                s = r[i]
                for a in range(6):
                    s += J[i, a] * step[a]
                pred += s * s
            pred = cost - pred
            exp_left(step[:3] / L, R, R_new)
            for c in range(3):
                p_new[c] = p[c] + step[3 + c]
            ok = _fast_residual(target, p_new, R_new, A, B, L, r_new, J_new)
            cost_new = np.sum(r_new * r_new)
            if ok and math.isfinite(cost_new) and pred > 0.0 and cost_new < cost:
                rho = (cost - cost_new) / pred
                if rho > ACCEPT:
                    if rho > EXPAND:
                        delta = min(max(delta, 2.0 * length), delta_max)
                    elif rho < SHRINK:
                        delta = 0.25 * length
                    break
            delta = 0.25 * length
            if delta < delta_min:
                return p, R, err, it + 1, 2
        p, p_new = p_new, p
        R, R_new = R_new, R
        r, r_new = r_new, r
        J, J_new = J_new, J
        cost = cost_new
    err = np.abs(r).max()
    return p, R, err, max_iterations, 0 if err <= tol else 1


# ----------------------------------------------------------------------------------------------
# Python entry points (argument checks, typed results, errors)


def quick_forward(
    model: Any, lengths: Any, guess: Any, tolerance: Any, max_iterations: Any
) -> Pose | None:
    """The converged assembly for plain, valid arguments
    (:func:`~screwkin.manipulators._checks.plain_forward_arguments`), else ``None``: the
    caller's checked path then validates the arguments and reports the failure (a real-time
    loop pays for neither)."""
    if not plain_forward_arguments(lengths, 6, guess, tolerance, max_iterations):
        return None
    p, R, _, _, status = fast_fk(
        lengths,
        guess.position.copy(),
        guess.rotation.copy(),
        model.base_points,
        model.platform_points,
        model.characteristic_length,
        tolerance,
        max_iterations,
    )
    return Pose(p, R) if status == 0 else None


def state_vector(model: Any, pose: Any, gradients: bool = False) -> np.ndarray:
    """The packed ``(STATE_SIZE,)`` state of :func:`packed_state` at one numeric pose: the
    model's ``state_vector``.

    Raises
    ------
    InvalidInputError
        When ``pose`` is not one numeric :class:`Pose`.
    UnreachablePoseError
        The reference model's error for a zero-length leg.
    """
    if not plain_pose(pose):
        pose = single_numeric(pose, "state_vector")
        pose = Pose(
            np.ascontiguousarray(pose.position, dtype=np.float64),
            np.ascontiguousarray(pose.rotation, dtype=np.float64),
        )
    leg, out = packed_state(
        pose.position,
        pose.rotation,
        model.base_points,
        model.platform_points,
        model.characteristic_length,
        bool(gradients),
    )
    if leg >= 0:
        model.inverse_kinematics(pose)  # raises the reference's UnreachablePoseError
        check_leg_lengths(out[_Q:_JX])  # lengths up to the zero leg, zeros after: raises too
    return out


def state(model: Any, pose: Any, gradients: bool = False) -> KinematicState:
    """:class:`KinematicState` at one numeric pose (views of :func:`state_vector`): the model's
    ``evaluate``; its errors."""
    out = state_vector(model, pose, gradients)
    return KinematicState(
        out[_Q:_JX],
        out[_JX:_JQ].reshape(6, 6),
        out[_JQ:_MI].reshape(6, 6),
        out[_MI:_MF],
        float(out[_MF]),
        out[_G:STATE_SIZE].reshape(7, 6) if gradients else None,
    )
