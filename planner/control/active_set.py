"""A small dense dual active-set QP solver, compiled, for the controller's per-tick QP.

The problem is the one of :class:`planner.control.qp.DenseQP`,

.. math::

    \\min_x \\tfrac12 x^T P x + q^T x \\quad\\text{s.t.}\\quad
    lb \\le x \\le ub, \\qquad l \\le A x \\le u ,

with ``P`` symmetric positive definite, a handful of variables (the controller has ``n = 3..6``)
and tens of rows. Bounds at or beyond :data:`~planner.control.qp.QP_INFINITY` in magnitude are
absent.

Method (Goldfarb and Idnani's dual method on the least-distance form, as DAQP does)
--------------------------------------------------------------------------------
With the Cholesky factor ``P = L L^T`` and the unconstrained minimiser ``x_u = -P^{-1} q``,
the substitution ``x = L^{-T} v + x_u`` turns the problem into the least-distance problem

.. math::  \\min_v \\tfrac12 |v|^2 \\quad\\text{s.t.}\\quad
    m_k^T v \\le u_k - a_k^T x_u, \\quad m_k^T v \\ge l_k - a_k^T x_u, \\qquad m_k = L^{-1} a_k

(``a_k`` the ``k``-th row of ``[I; A]``). Each side of a row is a one-sided constraint
``n_i^T v <= b_i`` (``n_i = +-m_k``). A working set ``W`` of linearly independent constraints
with multipliers ``lambda >= 0`` defines the dual-feasible point ``v = -N lambda`` with
``N^T v = b_W`` (``N`` the normals of ``W``, factored ``N = Q R`` by Householder reflections).
An iteration takes the most violated constraint ``+`` and moves along

.. math::  v(t) = v - t z, \\quad z = (I - Q_1 Q_1^T) n_+, \\qquad
    \\lambda(t) = \\lambda + t r, \\quad r = -R^{-1} Q_1^T n_+, \\qquad \\lambda_+(t) = t ,

which keeps the working set's constraints active: the full step ``t_1 = (n_+^T v - b_+) /
|z|^2`` makes ``+`` active, and the partial step ``t_2 = min_{r_i < 0} lambda_i / (-r_i)`` is
where a multiplier reaches zero (that constraint leaves ``W`` and the step goes on from there).
If neither is finite (``z = 0`` and no multiplier decreases) the problem is primal infeasible.
Every full step strictly increases the dual objective, so no working set repeats and the
method ends after finitely many steps (counted in ``iterations``: one per add or drop).

Warm start: the previous solve's working set (the constraints with positive multipliers),
refactored on the new data; its equality-constrained multipliers ``lambda = -(N^T N)^{-1}
b_W`` are computed and the most negative one is dropped (one iteration each) until all are
non-negative, a dual-feasible start. On the controller's ticks the set rarely changes, so a
tick typically needs zero or one iteration.

The answer is feasible to ``primal_tol`` (absolute, in the rows' units) and optimal for its
working set to rounding: the QP's solution is unique (``P`` positive definite), so it agrees
with DAQP's and OSQP's to their tolerances.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .qp import QP_INFINITY

__all__ = [
    "ITERATION_LIMIT",
    "NOT_CONVEX",
    "NOT_FINITE",
    "PRIMAL_INFEASIBLE",
    "SOLVED",
    "STATUS_TEXT",
    "ActiveSetWorkspace",
    "solve_dense",
]

#: Return codes of :func:`solve_dense`.
SOLVED = 1
PRIMAL_INFEASIBLE = -1
ITERATION_LIMIT = -2
NOT_CONVEX = -3
NOT_FINITE = -4

STATUS_TEXT = {
    SOLVED: "solved",
    PRIMAL_INFEASIBLE: "primal infeasible",
    ITERATION_LIMIT: "iteration budget spent",
    NOT_CONVEX: "P not positive definite",
    NOT_FINITE: "non-finite data",
}

#: A constraint whose projected normal ``|z|^2`` is below this fraction of ``|n|^2`` counts as
#: linearly dependent on the working set.
DEPENDENCE_TOL = 1e-12
#: Smallest Cholesky pivot of ``P`` relative to its largest diagonal entry.
PIVOT_TOL = 1e-14


@njit(cache=True, error_model="numpy")
def _cholesky(P, L):  # pragma: no cover - compiled
    """``P = L L^T`` (lower ``L``); False unless ``P`` is numerically positive definite."""
    n = P.shape[0]
    scale = 0.0
    for i in range(n):
        scale = max(scale, abs(P[i, i]))
    if not (scale > 0.0) or not np.isfinite(scale):
        return False
    for j in range(n):
        s = P[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > PIVOT_TOL * scale):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = 0.5 * (P[i, j] + P[j, i])
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True, error_model="numpy")
def _forward(L, b, out):  # pragma: no cover - compiled
    """``out = L^{-1} b`` (``L`` lower triangular)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]


@njit(cache=True, error_model="numpy")
def _backward_t(L, b, out):  # pragma: no cover - compiled
    """``out = L^{-T} b``."""
    n = L.shape[0]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


@njit(cache=True, error_model="numpy")
def _qr_add(Nw, c, Qm, R, Hr, hh):  # pragma: no cover - compiled
    """Extend the Householder QR of the first ``c`` columns of ``Nw`` (``n x p``) by column
    ``c``: ``Qm`` (``n x n``, orthogonal), the upper triangle ``R[:c + 1, :c + 1]`` and the
    reflector ``h_c`` (column ``c`` of ``Hr``, ``hh[c] = |h_c|^2``); False, with ``Qm`` and the
    first ``c`` columns untouched, when the column is (numerically) in the span of the previous
    ones.

    The column is reflected by ``h_0 .. h_{c-1}`` in order and then ``h_c`` is formed from it:
    the operations, in the order, that a factorisation of all the columns at once does for
    this column, so a factorisation built column by column equals it to the last bit (and the
    solver refactors its working set only when a column leaves it)."""
    n = Nw.shape[0]
    for i in range(n):
        R[i, c] = Nw[i, c]
    for k in range(c):
        if hh[k] > 0.0:  # R[:, c] <- (I - 2 h_k h_k^T / h_k^T h_k) R[:, c]
            t = 0.0
            for i in range(k, n):
                t += Hr[i, k] * R[i, c]
            t *= 2.0 / hh[k]
            for i in range(k, n):
                R[i, c] -= t * Hr[i, k]
    norm_c = 0.0
    for i in range(n):
        norm_c += Nw[i, c] * Nw[i, c]
    s = 0.0
    for i in range(c, n):
        s += R[i, c] * R[i, c]
    if not (s > DEPENDENCE_TOL * norm_c):
        return False
    alpha = -math.sqrt(s) if R[c, c] >= 0.0 else math.sqrt(s)
    for i in range(n):
        Hr[i, c] = 0.0
    for i in range(c, n):
        Hr[i, c] = R[i, c]
    Hr[c, c] -= alpha
    h2 = 0.0
    for i in range(c, n):
        h2 += Hr[i, c] * Hr[i, c]
    hh[c] = h2
    if h2 > 0.0:
        t = 0.0
        for i in range(c, n):
            t += Hr[i, c] * R[i, c]
        t *= 2.0 / h2
        for i in range(c, n):
            R[i, c] -= t * Hr[i, c]
        for i in range(n):  # Q <- Q (I - 2 h h^T / h^T h)
            t = 0.0
            for k in range(c, n):
                t += Qm[i, k] * Hr[k, c]
            t *= 2.0 / h2
            for k in range(c, n):
                Qm[i, k] -= t * Hr[k, c]
    for i in range(c + 1, n):
        R[i, c] = 0.0
    return True


@njit(cache=True, error_model="numpy")
def _qr(Nw, p, Qm, R, Hr, hh):  # pragma: no cover - compiled
    """Householder QR of the first ``p`` columns of ``Nw`` (``n x p``) from scratch, column by
    column (:func:`_qr_add`); False when a column is (numerically) in the span of the previous
    ones (the columns before it stay factored)."""
    n = Nw.shape[0]
    for i in range(n):
        for j in range(n):
            Qm[i, j] = 1.0 if i == j else 0.0
    c = 0
    while c < p and _qr_add(Nw, c, Qm, R, Hr, hh):
        c += 1
    return c == p


@njit(cache=True, error_model="numpy")
def _direction(Qm, R, p, nplus, w, z, r):  # pragma: no cover - compiled
    """``z = (I - Q_1 Q_1^T) n_+`` and ``r = -R^{-1} Q_1^T n_+`` for the working set of size
    ``p``; returns ``|z|^2``."""
    n = Qm.shape[0]
    for k in range(n):
        s = 0.0
        for i in range(n):
            s += Qm[i, k] * nplus[i]
        w[k] = s
    zz = 0.0
    for i in range(n):
        s = 0.0
        for k in range(p, n):
            s += Qm[i, k] * w[k]
        z[i] = s
        zz += s * s
    for i in range(p - 1, -1, -1):
        s = w[i]
        for k in range(i + 1, p):
            s -= R[i, k] * (-r[k])
        r[i] = -s / R[i, i]
    return zz


@njit(cache=True, error_model="numpy")
def _equality_multipliers(Qm, R, p, b, w, lam):  # pragma: no cover - compiled
    """``lambda = -(N^T N)^{-1} b_W`` from ``N = Q_1 R``: ``R^T y = -b``, ``lambda = R^{-1} y``."""
    for i in range(p):
        s = -b[i]
        for k in range(i):
            s -= R[k, i] * w[k]
        w[i] = s / R[i, i]
    for i in range(p - 1, -1, -1):
        s = w[i]
        for k in range(i + 1, p):
            s -= R[i, k] * lam[k]
        lam[i] = s / R[i, i]


@njit(cache=True, error_model="numpy")
def _row_dot(A, k, y):  # pragma: no cover - compiled
    """``a_k^T y`` for the row ``k`` of ``[I; A]``."""
    n = y.shape[0]
    if k < n:
        return y[k]
    s = 0.0
    for i in range(n):
        s += A[k - n, i] * y[i]
    return s


@njit(cache=True, error_model="numpy")
def _bound(lb, ub, l, u, k, side):  # pragma: no cover - compiled
    """The bound of side ``side`` of constraint ``k`` (``inf`` where absent, so the
    one-sided form ``side * a_k^T x <= side * bound`` never binds)."""
    n = lb.shape[0]
    if side > 0:
        b = ub[k] if k < n else u[k - n]
        return b if b < QP_INFINITY else np.inf
    b = lb[k] if k < n else l[k - n]
    return b if b > -QP_INFINITY else -np.inf


@njit(cache=True, error_model="numpy")
def _set_normal(L, A, k, side, Nw, col, tmp):  # pragma: no cover - compiled
    """Column ``col`` of ``Nw``: the signed normal ``side * L^{-1} a_k``."""
    n = L.shape[0]
    for i in range(n):
        tmp[i] = 0.0 if k < n else A[k - n, i]
    if k < n:
        tmp[k] = 1.0
    for i in range(n):  # forward substitution, in place into the column
        t = tmp[i]
        for j in range(i):
            t -= L[i, j] * Nw[j, col]
        Nw[i, col] = t / L[i, i]
    for i in range(n):
        Nw[i, col] *= side


@njit(cache=True, error_model="numpy")
def _remove(ws_k, ws_s, lam, Nw, p, j):  # pragma: no cover - compiled
    """Drop entry ``j`` of the working set of size ``p`` (order kept)."""
    n = Nw.shape[0]
    for i in range(j, p - 1):
        ws_k[i] = ws_k[i + 1]
        ws_s[i] = ws_s[i + 1]
        lam[i] = lam[i + 1]
        for a in range(n):
            Nw[a, i] = Nw[a, i + 1]


@njit(cache=True, error_model="numpy")
def _primal(L, v, xu, x):  # pragma: no cover - compiled
    """``x = L^{-T} v + x_u``."""
    _backward_t(L, v, x)
    for i in range(x.shape[0]):
        x[i] += xu[i]


@njit(cache=True, error_model="numpy")
def solve_dense(  # pragma: no cover - compiled
    P, q, lb, ub, A, l, u, x, wsf, ws_k, ws_s, primal_tol, iter_limit
):
    """Solve the QP of the module docstring in place; returns ``(status, iterations)``.

    Parameters
    ----------
    P, q, lb, ub, A, l, u
        The problem (``(n, n)``, ``(n,)``, ``(n,)``, ``(n,)``, ``(m, n)``, ``(m,)``, ``(m,)``).
    x
        ``(n,)`` output: the solution when the status is :data:`SOLVED`.
    wsf
        Float work of :class:`ActiveSetWorkspace` (:func:`workspace_size`).
    ws_k, ws_s
        ``(n + 1,)`` int64: the working set (constraint index: ``j < n`` box ``j``, ``n + r``
        row ``r``; side ``+1`` upper, ``-1`` lower); ``ws_k[n]`` holds its size. On entry the
        warm start, on exit the constraints with positive multipliers (emptied on failure).
    primal_tol
        Largest accepted violation of a bound, in its own units.
    iter_limit
        Largest number of working-set changes.

    Notes
    -----
    The violations are evaluated on ``x = L^{-T} v + x_u`` against the rows themselves
    (``a_k^T x - u_k`` is ``m_k^T v - (u_k - a_k^T x_u)``), so a constraint's normal
    ``m_k = L^{-1} a_k`` is formed only when it enters the working set.
    """
    n, m = P.shape[0], A.shape[0]
    nc = n + m
    L, Qm, R, Nw, Hr = _views(wsf, n)
    o = 3 * n * n + (n + 1) * (n + 1) + n * (n + 1)
    xu, v, w = wsf[o : o + n], wsf[o + n : o + 2 * n], wsf[o + 2 * n : o + 3 * n]
    z, nplus = wsf[o + 3 * n : o + 4 * n], wsf[o + 4 * n : o + 5 * n]
    tmp = wsf[o + 5 * n : o + 6 * n]
    o += 6 * n
    lam, r = wsf[o : o + n + 1], wsf[o + n + 1 : o + 2 * n + 2]
    bw, hh = wsf[o + 2 * n + 2 : o + 3 * n + 3], wsf[o + 3 * n + 3 :]
    p_warm = ws_k[n]
    ws_k[n] = 0
    if not _finite_data(P, q, A, lb, ub, l, u):
        return NOT_FINITE, 0
    if not _cholesky(P, L):
        return NOT_CONVEX, 0
    for i in range(n):  # x_u = -P^{-1} q
        tmp[i] = -q[i]
    _forward(L, tmp, w)
    _backward_t(L, w, xu)
    # warm start: refactor the previous working set, keep a dual-feasible subset (the QR of
    # the working set's normals is kept current: ``qr_ok`` while it factors all p columns)
    its = 0
    p = 0
    qr_ok = _qr(Nw, 0, Qm, R, Hr, hh)
    for i in range(p_warm):
        k, side = ws_k[i], ws_s[i]
        if k < 0 or k >= nc or not np.isfinite(_bound(lb, ub, l, u, k, side)):
            continue
        ws_k[p], ws_s[p] = k, side
        _set_normal(L, A, k, side, Nw, p, tmp)
        if _qr_add(Nw, p, Qm, R, Hr, hh):
            p += 1
    while p > 0:
        for i in range(p):
            k, side = ws_k[i], ws_s[i]
            bw[i] = side * (_bound(lb, ub, l, u, k, side) - _row_dot(A, k, xu))
        _equality_multipliers(Qm, R, p, bw, w, lam)
        worst, j = 0.0, -1
        for i in range(p):
            if lam[i] < worst:
                worst, j = lam[i], i
        if j < 0:
            break
        _remove(ws_k, ws_s, lam, Nw, p, j)
        p -= 1
        its += 1
        qr_ok = _qr(Nw, p, Qm, R, Hr, hh)
    for a in range(n):
        s = 0.0
        for i in range(p):
            s -= Nw[a, i] * lam[i]
        v[a] = s
    while True:
        # the most violated constraint at x = L^{-T} v + x_u
        _primal(L, v, xu, x)
        best, kb, sb = primal_tol, -1, 0
        for k in range(nc):
            val = _row_dot(A, k, x)
            hi = ub[k] if k < n else u[k - n]
            lo = lb[k] if k < n else l[k - n]
            if hi < QP_INFINITY and val - hi > best:
                best, kb, sb = val - hi, k, 1
            if lo > -QP_INFINITY and lo - val > best:
                best, kb, sb = lo - val, k, -1
        if kb < 0:
            break
        if its >= iter_limit:
            ws_k[n] = 0
            return ITERATION_LIMIT, its
        _set_normal(L, A, kb, sb, Nw, p, tmp)
        for i in range(n):
            nplus[i] = Nw[i, p]
        bplus = sb * (_bound(lb, ub, l, u, kb, sb) - _row_dot(A, kb, xu))
        nn = 0.0
        for i in range(n):
            nn += nplus[i] * nplus[i]
        lam_plus = 0.0
        while True:
            zz = _direction(Qm, R, p, nplus, w, z, r)
            viol = -bplus
            for i in range(n):
                viol += nplus[i] * v[i]
            t1 = max(viol, 0.0) / zz if zz > DEPENDENCE_TOL * nn else np.inf
            t2, jd = np.inf, -1
            for i in range(p):
                if r[i] < 0.0:
                    t = lam[i] / (-r[i])
                    if t < t2:
                        t2, jd = t, i
            if t1 == np.inf and t2 == np.inf:
                ws_k[n] = 0
                return PRIMAL_INFEASIBLE, its
            t = min(t1, t2)
            for i in range(p):
                lam[i] += t * r[i]
            lam_plus += t
            if t1 < np.inf:
                for i in range(n):
                    v[i] -= t * z[i]
            its += 1
            if t2 < t1:
                lam[jd] = 0.0
                _remove(ws_k, ws_s, lam, Nw, p, jd)
                p -= 1
                qr_ok = _qr(Nw, p, Qm, R, Hr, hh)
                if its >= iter_limit:
                    ws_k[n] = 0
                    return ITERATION_LIMIT, its
                continue
            ws_k[p], ws_s[p] = kb, sb
            lam[p] = lam_plus
            for i in range(n):
                Nw[i, p] = nplus[i]
            # (from scratch after a column it could not factor, as a full refactorisation would)
            qr_ok = _qr_add(Nw, p, Qm, R, Hr, hh) if qr_ok else _qr(Nw, p + 1, Qm, R, Hr, hh)
            p += 1
            break
    # the next warm start keeps the constraints with lambda > 0
    for i in range(n):
        if not np.isfinite(x[i]):
            ws_k[n] = 0
            return NOT_FINITE, its
    keep = 0
    for i in range(p):
        if lam[i] > 0.0:
            ws_k[keep], ws_s[keep] = ws_k[i], ws_s[i]
            keep += 1
    ws_k[n] = keep
    return SOLVED, its


@njit(cache=True, error_model="numpy")
def _finite_data(P, q, A, lb, ub, l, u):  # pragma: no cover - compiled
    """Finite ``P``, ``q``, ``A``; bounds not NaN (infinite bounds are absent ones)."""
    for i in range(P.shape[0]):
        if not np.isfinite(q[i]) or np.isnan(lb[i]) or np.isnan(ub[i]):
            return False
        for j in range(P.shape[1]):
            if not np.isfinite(P[i, j]):
                return False
    for i in range(A.shape[0]):
        if np.isnan(l[i]) or np.isnan(u[i]):
            return False
        for j in range(A.shape[1]):
            if not np.isfinite(A[i, j]):
                return False
    return True


@njit(cache=True, error_model="numpy")
def _views(wsf, n):  # pragma: no cover - compiled
    """``L (n, n)``, ``Q (n, n)``, ``R (n + 1, n + 1)``, ``N (n, n + 1)`` (the working set's
    normals, one per column) and the Householder reflectors of its QR, ``H (n, n)``."""
    o = 0
    L = wsf[o : o + n * n].reshape(n, n)
    o += n * n
    Qm = wsf[o : o + n * n].reshape(n, n)
    o += n * n
    R = wsf[o : o + (n + 1) * (n + 1)].reshape(n + 1, n + 1)
    o += (n + 1) * (n + 1)
    Nw = wsf[o : o + n * (n + 1)].reshape(n, n + 1)
    o += n * (n + 1)
    Hr = wsf[o : o + n * n].reshape(n, n)
    return L, Qm, R, Nw, Hr


def workspace_size(n: int, m: int) -> int:
    """Length of the float work of :func:`solve_dense` for ``n`` variables and ``m`` rows (it
    does not depend on ``m``: the rows are read in place)."""
    return 3 * n * n + (n + 1) * (n + 1) + n * (n + 1) + 6 * n + 3 * (n + 1) + n


class ActiveSetWorkspace:
    """Preallocated work of :func:`solve_dense` for one problem size.

    Parameters
    ----------
    n, m
        Variables and general rows.
    floats, ints
        Optional storage to place the work in (``n + workspace_size(n, m)`` floats and
        ``2 (n + 1)`` int64), e.g. segments of a caller's buffers; default fresh arrays.

    Attributes
    ----------
    x : ndarray (n,)
        The last solution.
    wsf : ndarray
        Float work (:func:`workspace_size`).
    ws_k, ws_s : ndarray (n + 1,) int64
        The working set carried between solves (the warm start; ``ws_k[n]`` its size).
    """

    def __init__(
        self, n: int, m: int, floats: np.ndarray | None = None, ints: np.ndarray | None = None
    ) -> None:
        self.n, self.m = n, m
        nf = n + workspace_size(n, m)
        self.floats = np.zeros(nf) if floats is None else floats
        self.ints = np.zeros(2 * (n + 1), dtype=np.int64) if ints is None else ints
        if self.floats.shape != (nf,) or self.ints.shape != (2 * (n + 1),):
            raise ValueError(f"active-set work needs {nf} floats and {2 * (n + 1)} ints")
        self.x = self.floats[:n]
        self.wsf = self.floats[n:]
        self.ws_k = self.ints[: n + 1]
        self.ws_s = self.ints[n + 1 :]

    def reset(self) -> None:
        """Forget the warm start."""
        self.ws_k[self.n] = 0
