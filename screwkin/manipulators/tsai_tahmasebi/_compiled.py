"""Compiled (numba) fast path of the Tsai-Tahmasebi model.

This module is private: :class:`~screwkin.manipulators.tsai_tahmasebi.model.TsaiTahmasebi` calls it
from ``evaluate``, ``evaluate_batch`` and ``forward_kinematics``. It implements the same
mathematics as the reference (numpy/CasADi) model, written as scalar loops so that numba compiles
it to straight-line code; the tests check the two agree to ``1e-12`` (and, at the reach limit
where ``cos phi = sqrt(1 - sin^2 phi)`` amplifies rounding, to ``4 L eps / max(cos phi, sqrt(eps))``
in the feet: see ``TsaiTahmasebi.evaluate``). The dense LU, the cofactors
and the SO(3) increment are the shared kernels of :mod:`screwkin._compiled`.

Geometry is passed as one packed float64 vector (see :func:`pack_geometry`), so a call unboxes
few arguments. Per limb ``i`` (platform frame: ``b_i`` attachment point, ``e_i`` unit revolute
axis, ``L_i`` length, ``sigma_i`` branch, ``kappa_i = sign((z x e_i) . b_i)``), at pose
``(p, R)``:

.. math::

    B_i = p + R b_i,\\quad s_{6,i} = R e_i,\\quad h_i = |z \\times s_{6,i}|,\\quad
    \\hat u_i = \\kappa_i (z \\times s_{6,i}) / h_i,\\quad \\hat w_i = s_{6,i} \\times \\hat u_i,

    \\sin\\phi_i = -B_{iz} / (L_i \\hat w_{iz}),\\quad \\cos\\phi_i = \\sqrt{1 - \\sin^2\\phi_i},

    A_i = B_i + L_i(\\sigma_i \\cos\\phi_i\\, \\hat u_i + \\sin\\phi_i\\, \\hat w_i),

reachable iff ``|B_iz| <= L_i h_i`` (``hat w_iz = kappa_i h_i``). Then ``s_5 = (B - A)/L``,
``n = s_5 x s_6``, inverse margin ``|n_z|`` and forward margin
``|det M| / prod_i sqrt(det G_i)`` with rows ``[(A_i - P) x s / L_c, s]``, ``s in {s_5, s_6}``.

Margin gradients are analytic. For a unit twist direction ``[omega; v]`` the foot velocity
``dA = (a_x, a_y, 0)`` follows from differentiating the loop closure ``|B - A|^2 = L^2``,
``(B - A) . s_6 = 0`` with ``dB = v + omega x (B - P)``, ``ds_6 = omega x s_6``:

.. math::

    \\begin{bmatrix} d_x & d_y \\\\ s_{6x} & s_{6y} \\end{bmatrix}
    \\begin{bmatrix} a_x \\\\ a_y \\end{bmatrix} =
    \\begin{bmatrix} d \\cdot dB \\\\ s_6 \\cdot dB + d \\cdot ds_6 \\end{bmatrix},
    \\qquad d = B - A,

whose determinant is ``(d x s_6)_z = L n_z`` (zero exactly at an inverse singularity, where it is
floored at ``L * NZ_FLOOR`` so that the gradient stays finite). Then
``d|n_z| = sign(n_z) (ds_5 x s_6 + s_5 x ds_6)_z`` and, with ``C`` the cofactor matrix of ``M``,
``d f = sign(det M) <C, dM> / prod sqrt(det G_i) - f/2 sum_i d(det G_i) / det G_i``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from ..._compiled import cofactors, det, exp_left, lu, lu_solve, rotation_error
from ...errors import InvalidInputError, UnreachablePoseError
from ...pose import ROTATION_TOLERANCE, Pose
from .._trust_region import ACCEPT, CONVERGED, EXHAUSTED, EXPAND, SHRINK, STALLED, dogleg
from ..base import BatchKinematics, KinematicState
from .geometry import (
    NZ_FLOOR,
    PENCIL_EPS,
    REACH_ROUNDING,
    REASON_MISS,
    REASON_VERTICAL_AXIS,
    VERTICAL_AXIS_EPS,
    branch_gap_tolerance,
)

__all__ = [
    "GEOMETRY_SIZE",
    "STATE_SIZE",
    "batch",
    "evaluate_many",
    "evaluate_pose",
    "forward_kinematics",
    "geometry",
    "pack_geometry",
    "solve_forward",
    "state",
    "state_vector",
]

#: Length of the packed geometry vector: b (9), e (9), L (3), sigma (3), kappa (3), Lc (1).
GEOMETRY_SIZE = 28
_B, _E, _L, _S, _K, _LC = 0, 9, 18, 21, 24, 27

#: Length of the packed state vector returned by :func:`evaluate_pose`:
#: q (6), Jx (36), Jq (36), inverse margins (3), forward margin (1), gradients (24).
STATE_SIZE = 106
_Q, _JX, _JQ, _MI, _MF, _G = 0, 6, 42, 78, 81, 82

# Per-limb work row layout (W has shape (3, _NW)).
_WB, _WS6, _WU, _WW, _WA, _WS5, _WN = 0, 3, 6, 9, 12, 15, 18
_WC, _WSN, _WH = 21, 22, 23
_NW = 24

# Columns of the per-limb Gram buffer (shape (3, 4)) filled by _gram_dets: the entries of
# G_i = M_i M_i^T and its determinant.
_G11, _G22, _G12, _GDET = 0, 1, 2, 3


def pack_geometry(
    points: np.ndarray,
    axes: np.ndarray,
    lengths: np.ndarray,
    branches: np.ndarray,
    kappa: np.ndarray,
    characteristic_length: float,
) -> np.ndarray:
    """Pack the model's parameters into the float64 vector the kernels take.

    Parameters
    ----------
    points
        Attachment points ``b_i`` in the platform frame, ``(3, 3)`` rows, metres.
    axes
        Unit revolute axis directions ``e_i`` in the platform frame, ``(3, 3)`` rows.
    lengths
        Limb lengths ``L_i``, ``(3,)``, metres.
    branches
        IK branches ``sigma_i`` in ``{+1, -1}``, ``(3,)``.
    kappa
        Design constants ``kappa_i = sign((z x e_i) . b_i)``, ``(3,)``.
    characteristic_length
        ``L_c`` of the forward margin, metres.

    Returns
    -------
    numpy.ndarray
        ``(GEOMETRY_SIZE,)`` packed vector, read-only (a new array, sharing no memory with the
        arguments).
    """
    g = np.concatenate(
        [
            np.asarray(points, dtype=float).reshape(9),
            np.asarray(axes, dtype=float).reshape(9),
            np.asarray(lengths, dtype=float).reshape(3),
            np.asarray(branches, dtype=float).reshape(3),
            np.asarray(kappa, dtype=float).reshape(3),
            [float(characteristic_length)],
        ]
    )
    g.setflags(write=False)
    return g


# ----------------------------------------------------------------------------------------------
# inverse kinematics and margins of one pose


@njit(cache=True)
def _put3(W, i, col, x, y, z):
    """``W[i, col:col + 3] = (x, y, z)`` (one 3-vector of a limb's work row)."""
    W[i, col] = x
    W[i, col + 1] = y
    W[i, col + 2] = z


@njit(cache=True)
def _ik(p, R, g, W):
    """Closed-form IK of the three limbs into ``W``.

    Returns ``(limb, reason, |B_z|, L h)`` of the first limb that cannot reach (``limb = -1``
    when all reach). A limb misses when ``|B_z| - L h > REACH_ROUNDING * L`` (smaller overshoots
    are rounding: ``sin(phi)`` is clipped to ``[-1, 1]``), as in the reference model.
    """
    for i in range(3):
        bx, by, bz = g[_B + 3 * i], g[_B + 3 * i + 1], g[_B + 3 * i + 2]
        ex, ey, ez = g[_E + 3 * i], g[_E + 3 * i + 1], g[_E + 3 * i + 2]
        L = g[_L + i]
        sig = g[_S + i]
        kap = g[_K + i]
        Bx = p[0] + R[0, 0] * bx + R[0, 1] * by + R[0, 2] * bz
        By = p[1] + R[1, 0] * bx + R[1, 1] * by + R[1, 2] * bz
        Bz = p[2] + R[2, 0] * bx + R[2, 1] * by + R[2, 2] * bz
        sx = R[0, 0] * ex + R[0, 1] * ey + R[0, 2] * ez
        sy = R[1, 0] * ex + R[1, 1] * ey + R[1, 2] * ez
        sz = R[2, 0] * ex + R[2, 1] * ey + R[2, 2] * ez
        h = math.sqrt(sx * sx + sy * sy)
        if h <= VERTICAL_AXIS_EPS:
            return i, REASON_VERTICAL_AXIS, abs(Bz), L * h
        if abs(Bz) - L * h > REACH_ROUNDING * L:
            return i, REASON_MISS, abs(Bz), L * h
        ux = -kap * sy / h
        uy = kap * sx / h
        # w = s6 x u with u_z = 0
        wx = -sz * uy
        wy = sz * ux
        wz = sx * uy - sy * ux
        sn = min(max(-Bz / (L * wz), -1.0), 1.0)
        c2 = 1.0 - sn * sn
        c = math.sqrt(c2) if c2 > 0.0 else 0.0
        ax = Bx + L * (sig * c * ux + sn * wx)
        ay = By + L * (sig * c * uy + sn * wy)
        az = Bz + L * (sn * wz)
        s5x = (Bx - ax) / L
        s5y = (By - ay) / L
        s5z = (Bz - az) / L
        _put3(W, i, _WB, Bx, By, Bz)
        _put3(W, i, _WS6, sx, sy, sz)
        _put3(W, i, _WU, ux, uy, 0.0)
        _put3(W, i, _WW, wx, wy, wz)
        _put3(W, i, _WA, ax, ay, az)
        _put3(W, i, _WS5, s5x, s5y, s5z)
        _put3(W, i, _WN, s5y * sz - s5z * sy, s5z * sx - s5x * sz, s5x * sy - s5y * sx)
        W[i, _WC] = c
        W[i, _WSN] = sn
        W[i, _WH] = h
    return -1, 0, 0.0, 0.0


@njit(cache=True)
def _line_row(M, row, ax, ay, az, px, py, pz, sx, sy, sz, inv_lc):
    """Row ``[(A - P) x s / Lc, s]`` of the forward-margin matrix."""
    rx, ry, rz = ax - px, ay - py, az - pz
    M[row, 0] = (ry * sz - rz * sy) * inv_lc
    M[row, 1] = (rz * sx - rx * sz) * inv_lc
    M[row, 2] = (rx * sy - ry * sx) * inv_lc
    M[row, 3] = sx
    M[row, 4] = sy
    M[row, 5] = sz


@njit(cache=True)
def _margin_matrix(p, g, W, M):
    """Fill the 6x6 forward-margin matrix ``M`` from the IK work rows."""
    inv_lc = 1.0 / g[_LC]
    for i in range(3):
        ax, ay, az = W[i, _WA], W[i, _WA + 1], W[i, _WA + 2]
        px, py, pz = p[0], p[1], p[2]
        s5x, s5y, s5z = W[i, _WS5], W[i, _WS5 + 1], W[i, _WS5 + 2]
        s6x, s6y, s6z = W[i, _WS6], W[i, _WS6 + 1], W[i, _WS6 + 2]
        _line_row(M, 2 * i, ax, ay, az, px, py, pz, s5x, s5y, s5z, inv_lc)
        _line_row(M, 2 * i + 1, ax, ay, az, px, py, pz, s6x, s6y, s6z, inv_lc)


@njit(cache=True)
def _gram_dets(M, gd):
    """Gram entries ``g11, g22, g12`` and ``det(M_i M_i^T)`` of each limb's 2x6 block into the
    ``(3, 4)`` buffer ``gd`` (columns ``_G11, _G22, _G12, _GDET``); returns the product of the
    three determinants."""
    prod = 1.0
    for i in range(3):
        g11 = 0.0
        g22 = 0.0
        g12 = 0.0
        for k in range(6):
            a = M[2 * i, k]
            b = M[2 * i + 1, k]
            g11 += a * a
            g22 += b * b
            g12 += a * b
        gd[i, _G11] = g11
        gd[i, _G22] = g22
        gd[i, _G12] = g12
        gd[i, _GDET] = g11 * g22 - g12 * g12
        prod *= gd[i, _GDET]
    return prod


@njit(cache=True)
def _margins(p, g, W, M, work, perm, gd):
    """Forward margin from the IK work rows (``M`` is left filled)."""
    _margin_matrix(p, g, W, M)
    prod = _gram_dets(M, gd)
    d = det(M, 6, work, perm)
    return abs(d) / math.sqrt(prod)


@njit(cache=True)
def _jacobians(p, W, Jx, Jq):
    """Closed-form ``J_x`` and diagonal ``J_q`` of eqs. (9)-(13).

    ``s_r1 = [n_z, 0, -n_x] / |y x n|``, ``s_r2 = [0, n_z, -n_y] / |n x x|`` with the norms
    evaluated as ``sqrt(n_x^2 + n_z^2)`` and ``sqrt(n_y^2 + n_z^2)``. When ``|y x n| <=
    PENCIL_EPS`` (``n`` along ``y``: an inverse singularity) the line ``s_r1 = x`` of the pencil is
    used, with ``J_q`` entry 1; likewise ``s_r2 = y`` when ``n`` is along ``x`` (the reference
    model's convention).
    """
    for r in range(6):
        for c in range(6):
            Jq[r, c] = 0.0
    for i in range(3):
        nx, ny, nz = W[i, _WN], W[i, _WN + 1], W[i, _WN + 2]
        rx = W[i, _WA] - p[0]
        ry = W[i, _WA + 1] - p[1]
        rz = W[i, _WA + 2] - p[2]
        d1 = math.sqrt(nx * nx + nz * nz)
        if d1 > PENCIL_EPS:
            s1x, s1y, s1z = nz / d1, 0.0, -nx / d1
            j1 = nz / d1
        else:
            s1x, s1y, s1z = 1.0, 0.0, 0.0
            j1 = 1.0
        d2 = math.sqrt(ny * ny + nz * nz)
        if d2 > PENCIL_EPS:
            s2x, s2y, s2z = 0.0, nz / d2, -ny / d2
            j2 = nz / d2
        else:
            s2x, s2y, s2z = 0.0, 1.0, 0.0
            j2 = 1.0
        _line_row(Jx, 2 * i, rx, ry, rz, 0.0, 0.0, 0.0, s1x, s1y, s1z, 1.0)
        _line_row(Jx, 2 * i + 1, rx, ry, rz, 0.0, 0.0, 0.0, s2x, s2y, s2z, 1.0)
        Jq[2 * i, 2 * i] = j1
        Jq[2 * i + 1, 2 * i + 1] = j2


@njit(cache=True)
def _gradients(p, g, W, M, gd, fwd, G, work, sub, perm):
    """Analytic ``(4, 6)`` margin gradients w.r.t. the platform twist ``[omega; v_P]``."""
    inv_lc = 1.0 / g[_LC]
    C = np.empty((6, 6))
    det_m = cofactors(M, C, work, sub, perm)
    sgn = 1.0 if det_m > 0.0 else (-1.0 if det_m < 0.0 else 0.0)
    prod = gd[0, _GDET] * gd[1, _GDET] * gd[2, _GDET]
    inv_sqrt = 1.0 / math.sqrt(prod)
    # per limb: foot velocity map K_i (2 x 6)
    K = np.empty((3, 2, 6))
    for i in range(3):
        L = g[_L + i]
        Bx, By, Bz = W[i, _WB], W[i, _WB + 1], W[i, _WB + 2]
        sx, sy, sz = W[i, _WS6], W[i, _WS6 + 1], W[i, _WS6 + 2]
        dx = Bx - W[i, _WA]
        dy = By - W[i, _WA + 1]
        dz = Bz - W[i, _WA + 2]
        rx, ry, rz = Bx - p[0], By - p[1], Bz - p[2]
        # row1 = [r x d, d], row2 = [r x s6 + s6 x d, s6]
        r1 = np.empty(6)
        r2 = np.empty(6)
        r1[0] = ry * dz - rz * dy
        r1[1] = rz * dx - rx * dz
        r1[2] = rx * dy - ry * dx
        r1[3] = dx
        r1[4] = dy
        r1[5] = dz
        r2[0] = (ry * sz - rz * sy) + (sy * dz - sz * dy)
        r2[1] = (rz * sx - rx * sz) + (sz * dx - sx * dz)
        r2[2] = (rx * sy - ry * sx) + (sx * dy - sy * dx)
        r2[3] = sx
        r2[4] = sy
        r2[5] = sz
        D = dx * sy - dy * sx
        floor = L * NZ_FLOOR
        if abs(D) < floor:
            D = floor if D >= 0.0 else -floor
        for k in range(6):
            K[i, 0, k] = (sy * r1[k] - dy * r2[k]) / D
            K[i, 1, k] = (-sx * r1[k] + dx * r2[k]) / D
    dM = np.empty((6, 6))
    for j in range(6):
        om = np.zeros(3)
        v = np.zeros(3)
        if j < 3:
            om[j] = 1.0
        else:
            v[j - 3] = 1.0
        for i in range(3):
            L = g[_L + i]
            Bx, By, Bz = W[i, _WB], W[i, _WB + 1], W[i, _WB + 2]
            sx, sy, sz = W[i, _WS6], W[i, _WS6 + 1], W[i, _WS6 + 2]
            s5x, s5y, s5z = W[i, _WS5], W[i, _WS5 + 1], W[i, _WS5 + 2]
            ax, ay, az = W[i, _WA], W[i, _WA + 1], W[i, _WA + 2]
            rx, ry, rz = Bx - p[0], By - p[1], Bz - p[2]
            dBx = v[0] + om[1] * rz - om[2] * ry
            dBy = v[1] + om[2] * rx - om[0] * rz
            dBz = v[2] + om[0] * ry - om[1] * rx
            ds6x = om[1] * sz - om[2] * sy
            ds6y = om[2] * sx - om[0] * sz
            ds6z = om[0] * sy - om[1] * sx
            dax = K[i, 0, j]
            day = K[i, 1, j]
            ds5x = (dBx - dax) / L
            ds5y = (dBy - day) / L
            ds5z = dBz / L
            dnz = (ds5x * sy - ds5y * sx) + (s5x * ds6y - s5y * ds6x)
            nz = W[i, _WN + 2]
            G[i, j] = dnz if nz >= 0.0 else -dnz
            # d rows of M: [((dA - v) x s + (A - P) x ds) / Lc, ds]
            qx, qy, qz = dax - v[0], day - v[1], -v[2]
            px_, py_, pz_ = ax - p[0], ay - p[1], az - p[2]
            for t in range(2):
                if t == 0:
                    s_x, s_y, s_z = s5x, s5y, s5z
                    d_x, d_y, d_z = ds5x, ds5y, ds5z
                else:
                    s_x, s_y, s_z = sx, sy, sz
                    d_x, d_y, d_z = ds6x, ds6y, ds6z
                row = 2 * i + t
                dM[row, 0] = ((qy * s_z - qz * s_y) + (py_ * d_z - pz_ * d_y)) * inv_lc
                dM[row, 1] = ((qz * s_x - qx * s_z) + (pz_ * d_x - px_ * d_z)) * inv_lc
                dM[row, 2] = ((qx * s_y - qy * s_x) + (px_ * d_y - py_ * d_x)) * inv_lc
                dM[row, 3] = d_x
                dM[row, 4] = d_y
                dM[row, 5] = d_z
        ddet = 0.0
        for r in range(6):
            for c in range(6):
                ddet += C[r, c] * dM[r, c]
        slog = 0.0
        for i in range(3):
            g11, g22, g12 = gd[i, _G11], gd[i, _G22], gd[i, _G12]
            dg11 = 0.0
            dg22 = 0.0
            dg12 = 0.0
            for k in range(6):
                a = M[2 * i, k]
                b = M[2 * i + 1, k]
                da = dM[2 * i, k]
                db = dM[2 * i + 1, k]
                dg11 += 2.0 * a * da
                dg22 += 2.0 * b * db
                dg12 += da * b + a * db
            slog += (dg11 * g22 + g11 * dg22 - 2.0 * g12 * dg12) / gd[i, _GDET]
        G[3, j] = sgn * ddet * inv_sqrt - 0.5 * fwd * slog


@njit(cache=True)
def evaluate_pose(p, R, g, gradients):
    """IK, Jacobians, margins (and margin gradients) at one pose.

    Parameters
    ----------
    p, R
        Position ``(3,)`` and rotation ``(3, 3)`` (validated by the caller).
    g
        Packed geometry (:func:`pack_geometry`).
    gradients
        Also compute the ``(4, 6)`` margin gradients.

    Returns
    -------
    limb : int
        ``-1`` when reachable, else the first limb that cannot reach.
    reason : int
        ``REASON_MISS`` or ``REASON_VERTICAL_AXIS`` (0 when reachable).
    bz, reach : float
        ``|B_z|`` and ``L h`` of that limb, metres (the miss is their difference).
    out : numpy.ndarray
        ``(STATE_SIZE,)``: q, Jx, Jq, inverse margins, forward margin, gradients (zeros unless
        requested); zeros when unreachable.
    """
    out = np.zeros(STATE_SIZE)
    W = np.empty((3, _NW))
    limb, reason, bz, reach = _ik(p, R, g, W)
    if limb >= 0:
        return limb, reason, bz, reach, out
    M = np.empty((6, 6))
    work = np.empty((6, 6))
    perm = np.empty(6, dtype=np.int64)
    gd = np.empty((3, 4))
    fwd = _margins(p, g, W, M, work, perm, gd)
    Jx = np.empty((6, 6))
    Jq = np.empty((6, 6))
    _jacobians(p, W, Jx, Jq)
    for r in range(6):
        for c in range(6):
            out[_JX + 6 * r + c] = Jx[r, c]
            out[_JQ + 6 * r + c] = Jq[r, c]
    for i in range(3):
        out[_Q + 2 * i] = W[i, _WA]
        out[_Q + 2 * i + 1] = W[i, _WA + 1]
        out[_MI + i] = abs(W[i, _WN + 2])
    out[_MF] = fwd
    if gradients:
        G = np.empty((4, 6))
        sub = np.empty((5, 5))
        _gradients(p, g, W, M, gd, fwd, G, work, sub, perm)
        for r in range(4):
            for c in range(6):
                out[_G + 6 * r + c] = G[r, c]
    return limb, reason, bz, reach, out


@njit(cache=True)
def evaluate_many(P, R, g, rotation_tol, q, inverse, forward, reachable):
    """IK and both margins for ``N`` poses (one core), with input validation.

    Parameters
    ----------
    P, R
        Positions ``(N, 3)`` and rotations ``(N, 3, 3)``.
    g
        Packed geometry.
    rotation_tol
        Tolerance on :func:`~screwkin._compiled.rotation_error` (as
        :data:`screwkin.pose.ROTATION_TOLERANCE`).
    q, inverse, forward, reachable
        Outputs ``(N, 6)``, ``(N, 3)``, ``(N,)``, ``(N,)`` bool; for an unreachable pose ``q``
        and the margins are set to 0 and ``reachable`` to False.

    Returns
    -------
    count : int
        Number of reachable poses.
    bad : int
        Index of the first invalid pose (``-1`` if none; the outputs are then incomplete).
    kind : int
        1: non-finite position, 2: non-finite rotation, 3: not a rotation.
    error : float
        Rotation error of that pose.
    """
    n = P.shape[0]
    W = np.empty((3, _NW))
    M = np.empty((6, 6))
    work = np.empty((6, 6))
    perm = np.empty(6, dtype=np.int64)
    gd = np.empty((3, 4))
    count = 0
    for k in range(n):
        p = P[k]
        Rk = R[k]
        if not (math.isfinite(p[0]) and math.isfinite(p[1]) and math.isfinite(p[2])):
            return count, k, 1, 0.0
        err = rotation_error(Rk)
        if err > rotation_tol:
            return count, k, 2 if err == math.inf else 3, err
        limb, _, _, _ = _ik(p, Rk, g, W)
        if limb >= 0:
            reachable[k] = False
            for j in range(6):
                q[k, j] = 0.0
            for i in range(3):
                inverse[k, i] = 0.0
            forward[k] = 0.0
            continue
        reachable[k] = True
        count += 1
        forward[k] = _margins(p, g, W, M, work, perm, gd)
        for i in range(3):
            q[k, 2 * i] = W[i, _WA]
            q[k, 2 * i + 1] = W[i, _WA + 1]
            inverse[k, i] = abs(W[i, _WN + 2])
    return count, -1, 0, 0.0


# ----------------------------------------------------------------------------------------------
# forward kinematics


@njit(cache=True)
def _closure(q, p, R, g, F, J):
    """Loop-closure residual ``F`` (6,) in metres and its Jacobian ``J`` (6, 6).

    Per limb, with ``d = B - A`` and ``r = B - P``: ``(|d|^2 - L^2) / (2 L)`` and ``d . s_6``,
    with rows ``[(r x d) / (L Lc), d / L]`` and ``[(r - d) x s_6 / Lc, s_6]`` w.r.t. the scaled
    twist ``[Lc omega; v_P]`` (as :class:`~screwkin.manipulators.loop_closure.LoopClosure`).
    Returns the max-norm of ``F``.
    """
    res = 0.0
    inv_lc = 1.0 / g[_LC]
    for i in range(3):
        bx, by, bz = g[_B + 3 * i], g[_B + 3 * i + 1], g[_B + 3 * i + 2]
        ex, ey, ez = g[_E + 3 * i], g[_E + 3 * i + 1], g[_E + 3 * i + 2]
        L = g[_L + i]
        rx = R[0, 0] * bx + R[0, 1] * by + R[0, 2] * bz
        ry = R[1, 0] * bx + R[1, 1] * by + R[1, 2] * bz
        rz = R[2, 0] * bx + R[2, 1] * by + R[2, 2] * bz
        sx = R[0, 0] * ex + R[0, 1] * ey + R[0, 2] * ez
        sy = R[1, 0] * ex + R[1, 1] * ey + R[1, 2] * ez
        sz = R[2, 0] * ex + R[2, 1] * ey + R[2, 2] * ez
        dx = p[0] + rx - q[2 * i]
        dy = p[1] + ry - q[2 * i + 1]
        dz = p[2] + rz
        F[2 * i] = (dx * dx + dy * dy + dz * dz - L * L) / (2.0 * L)
        F[2 * i + 1] = dx * sx + dy * sy + dz * sz
        res = max(res, abs(F[2 * i]), abs(F[2 * i + 1]))
        a = 2 * i
        k = inv_lc / L
        J[a, 0] = (ry * dz - rz * dy) * k
        J[a, 1] = (rz * dx - rx * dz) * k
        J[a, 2] = (rx * dy - ry * dx) * k
        J[a, 3] = dx / L
        J[a, 4] = dy / L
        J[a, 5] = dz / L
        _line_row(J, a + 1, rx - dx, ry - dy, rz - dz, 0.0, 0.0, 0.0, sx, sy, sz, inv_lc)
    return res


@njit(cache=True, error_model="numpy")
def forward_kinematics(q, p0, R0, g, tol, max_iter):  # pragma: no cover - compiled
    """Trust-region Newton (Powell dogleg) on the loop closure from the guess ``(p0, R0)``.

    The iteration of :func:`screwkin.manipulators._trust_region.solve_batch` (the reference
    path's), compiled for one problem: the unknown is the scaled twist ``x = [Lc omega; v_P]``
    (``R <- exp([omega]x) R``, ``p <- p + v_P``); the first trust radius is ``Lc``, at most
    ``4 scale`` with ``scale = max(Lc, max L_i, max |q_j|)`` (as ``LoopClosure.scale``). Each
    iteration tries one dogleg step towards the Newton step ``-J^-1 phi`` (LU of the square
    ``J``) and keeps it when ``rho = ared / pred > ACCEPT`` on ``|phi|^2``. The loop stops at
    ``max |phi| <= tol``, after ``max_iter`` trials or when the radius falls below
    ``1e-15 scale`` (stalled).

    Returns
    -------
    status : int
        ``CONVERGED``, ``EXHAUSTED`` or ``STALLED`` (:mod:`.._trust_region`).
    p, R
        Final iterate.
    residual : float
        Max-norm of the loop-closure residual there, metres.
    iterations : int
        Trial steps used.
    gap : float
        ``max |IK(p, R) - q|`` with this model's branches (``inf`` if not converged or if the
        IK fails there): a large gap means the assembly found needs other branches.
    """
    p = np.empty(3)
    R = np.empty((3, 3))
    for k in range(3):
        p[k] = p0[k]
        for c in range(3):
            R[k, c] = R0[k, c]
    pn = np.empty(3)
    Rn = np.empty((3, 3))
    F = np.empty(6)
    Fn = np.empty(6)
    J = np.empty((6, 6))
    Jn = np.empty((6, 6))
    W6 = np.empty((6, 6))
    perm = np.empty(6, dtype=np.int64)
    rhs = np.empty(6)
    xn = np.empty(6)
    grad = np.empty(6)
    Jg = np.empty(6)
    step = np.empty(6)
    w = np.empty(3)
    lc = g[_LC]
    scale = max(lc, g[_L], g[_L + 1], g[_L + 2])
    for k in range(6):
        scale = max(scale, abs(q[k]))
    delta = lc
    delta_max = 4.0 * scale
    delta_min = 1e-15 * scale
    err = _closure(q, p, R, g, F, J)
    cost = np.sum(F * F)
    it = 0
    status = CONVERGED if err <= tol else EXHAUSTED
    while status == EXHAUSTED and it < max_iter:
        for a in range(6):
            s = 0.0
            for k in range(6):
                s += J[k, a] * F[k]
            grad[a] = s
        for k in range(6):
            s = 0.0
            for a in range(6):
                s += J[k, a] * grad[a]
            Jg[k] = s
        gg = np.sum(grad * grad)
        if gg == 0.0:
            status = STALLED
            break
        for k in range(6):
            rhs[k] = -F[k]
            for a in range(6):
                W6[k, a] = J[k, a]
        _, ratio = lu(W6, 6, perm)
        newton_ok = ratio > 0.0
        if newton_ok:
            lu_solve(W6, 6, perm, rhs, xn)
            newton_ok = np.all(np.isfinite(xn))
        length = dogleg(xn, newton_ok, grad, gg, np.sum(Jg * Jg), delta, step)
        pred = 0.0
        for k in range(6):
            s = F[k]
            for a in range(6):
                s += J[k, a] * step[a]
            pred += s * s
        pred = cost - pred
        for k in range(3):
            w[k] = step[k] / lc
            pn[k] = p[k] + step[3 + k]
        exp_left(w, R, Rn)
        err_new = _closure(q, pn, Rn, g, Fn, Jn)
        cost_new = np.sum(Fn * Fn)
        it += 1
        rho = (cost - cost_new) / pred if pred > 0.0 else 0.0
        ok = math.isfinite(cost_new) and pred > 0.0 and cost_new < cost and rho > ACCEPT
        if ok:
            p, pn = pn, p
            R, Rn = Rn, R
            F, Fn = Fn, F
            J, Jn = Jn, J
            err = err_new
            cost = cost_new
        if ok and rho > EXPAND:
            delta = min(max(delta, 2.0 * length), delta_max)
        elif not ok or rho < SHRINK:
            delta = 0.25 * length
        if ok and err <= tol:
            status = CONVERGED
        elif not ok and delta < delta_min:
            status = STALLED
    gap = math.inf
    if status == CONVERGED:
        W = np.empty((3, _NW))
        limb, _, _, _ = _ik(p, R, g, W)
        if limb < 0:
            gap = 0.0
            for i in range(3):
                gap = max(gap, abs(W[i, _WA] - q[2 * i]), abs(W[i, _WA + 1] - q[2 * i + 1]))
    return status, p, R, err, it, gap


# ----------------------------------------------------------------------------------------------
# Python entry points (argument checks, typed results, errors)


def geometry(model: Any) -> np.ndarray:
    """Packed geometry of a :class:`TsaiTahmasebi` model: the read-only vector its constructor
    built with :func:`pack_geometry` from its (read-only) parameters."""
    return model._fast_geometry


def _contiguous(x: np.ndarray) -> np.ndarray:
    """Float64 C-contiguous array (the kernels are compiled for that layout only)."""
    if x.dtype != np.float64 or not x.flags.c_contiguous:
        return np.ascontiguousarray(x, dtype=np.float64)
    return x


def _single(pose: Any) -> bool:
    """True for one numeric :class:`Pose` (the only input the fast paths take)."""
    return (
        isinstance(pose, Pose)
        and type(pose.position) is np.ndarray
        and pose.position.shape == (3,)
        and pose.rotation.shape == (3, 3)
    )


def state_vector(model: Any, pose: Any, gradients: bool = False) -> np.ndarray | None:
    """The packed ``(STATE_SIZE,)`` state of :func:`evaluate_pose` at one numeric pose.

    ``[q (6); J_x (36); J_q (36); inverse margins (3); forward margin; gradients (24)]``, the
    matrices row-major, the gradients zeros unless requested. For callers that want no
    :class:`KinematicState` (a real-time loop); ``None`` for anything but one numeric
    :class:`Pose`, and the errors of :func:`state`.
    """
    if not _single(pose):
        return None
    limb, _, bz, reach, out = evaluate_pose(
        _contiguous(pose.position), _contiguous(pose.rotation), geometry(model), bool(gradients)
    )
    if limb >= 0:
        model.limb_geometry(pose)  # raises the reference's UnreachablePoseError
        raise UnreachablePoseError(
            limb,
            f"B_{limb} is {bz:.4g} m from the motor plane but the limb reaches at most {reach:.4g} "
            f"m in its plane: it misses by {bz - reach:.4g} m",
            bz - reach,
        )
    return out


def state(model: Any, pose: Any, gradients: bool = False) -> KinematicState | None:
    """:class:`KinematicState` at one numeric pose: the model's fast ``evaluate``.

    Parameters
    ----------
    model
        A :class:`~screwkin.manipulators.tsai_tahmasebi.model.TsaiTahmasebi`.
    pose
        The pose. Anything but one numeric :class:`Pose` returns ``None`` (the caller then takes
        the reference path, which raises the appropriate error).
    gradients
        Also return the ``(4, 6)`` gradients of ``[inverse margins; forward margin]`` w.r.t. the
        platform twist ``[omega; v_P]``.

    Raises
    ------
    UnreachablePoseError
        The reference model's error (its ``limb_geometry`` is asked to raise it), naming the
        first limb that cannot reach and by how much it misses.
    """
    out = state_vector(model, pose, gradients)
    if out is None:
        return None
    return KinematicState(
        out[_Q:_JX],
        out[_JX:_JQ].reshape(6, 6),
        out[_JQ:_MI].reshape(6, 6),
        out[_MI:_MF],
        float(out[_MF]),
        out[_G:STATE_SIZE].reshape(4, 6) if gradients else None,
    )


def batch(model: Any, positions: Any, rotations: Any) -> BatchKinematics:
    """IK and margins of many poses: the model's ``evaluate_batch``.

    Parameters
    ----------
    model
        A :class:`~screwkin.manipulators.tsai_tahmasebi.model.TsaiTahmasebi`.
    positions
        ``(N, 3)`` platform positions, metres.
    rotations
        ``(N, 3, 3)`` rotations, or one ``(3, 3)`` rotation shared by every pose.

    Returns
    -------
    BatchKinematics
        ``q``, per-limb inverse margins, forward margin and the ``reachable`` mask; unreachable
        poses get ``q`` and margins 0.

    Raises
    ------
    InvalidInputError
        On wrong shapes, NaN or infinity, or a matrix that is not a rotation (naming its index).
    """
    try:
        P = np.asarray(positions, dtype=np.float64)
        R = np.asarray(rotations, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError("positions", "expected float arrays (N, 3) and (N, 3, 3)") from exc
    if P.ndim != 2 or P.shape[1] != 3:
        raise InvalidInputError("positions", f"expected shape (N, 3), got {P.shape}")
    n = P.shape[0]
    if R.shape == (3, 3):
        R = np.broadcast_to(R, (n, 3, 3))
    if R.shape != (n, 3, 3):
        raise InvalidInputError(
            "rotations", f"expected shape ({n}, 3, 3) or (3, 3) to match positions, got {R.shape}"
        )
    P = _contiguous(P)
    R = _contiguous(R)
    q = np.empty((n, 6))
    inverse = np.empty((n, 3))
    forward = np.empty(n)
    reachable = np.empty(n, dtype=np.bool_)
    _, bad, kind, err = evaluate_many(
        P, R, geometry(model), ROTATION_TOLERANCE, q, inverse, forward, reachable
    )
    if bad >= 0:
        if kind == 1:
            raise InvalidInputError(f"positions[{bad}]", "contains NaN or infinite entries")
        if kind == 2:
            raise InvalidInputError(f"rotations[{bad}]", "contains NaN or infinite entries")
        raise InvalidInputError(
            f"rotations[{bad}]",
            f"not a rotation matrix (orthonormality/determinant error {err:.2e} > "
            f"{ROTATION_TOLERANCE:g}); build it with Pose.from_rotvec or orthonormalise it",
        )
    return BatchKinematics(q, inverse, forward, reachable)


def solve_forward(
    model: Any, q: Any, guess: Any, tolerance: float, max_iterations: int
) -> Pose | None:
    """Forward kinematics of one pose from a nearby guess: the model's fast path.

    Runs the reference's trust-region Newton iteration (compiled) and accepts the result when it
    converged and the model's own IK gives back ``q`` (the reference's branch test,
    :func:`branch_gap_tolerance`). ``tolerance`` and ``max_iterations`` are the caller's,
    already checked.

    Returns
    -------
    Pose or None
        The assembly, or ``None`` for any input or outcome this path does not handle (a batch,
        bad input, no convergence, other branches): the caller then runs the reference path,
        which raises its error (or handles the batch).
    """
    if not (_single(guess) and type(q) is np.ndarray and q.shape == (6,)):
        return None
    if q.dtype != np.float64 or not np.isfinite(q).all():
        return None
    status, p, R, res, _, gap = forward_kinematics(
        _contiguous(q),
        _contiguous(guess.position),
        _contiguous(guess.rotation),
        geometry(model),
        float(tolerance),
        int(max_iterations),
    )
    if status != CONVERGED or gap > branch_gap_tolerance(model.characteristic_length, res):
        return None
    return Pose(p, R)
