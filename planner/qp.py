"""A small dense QP with a fixed sparsity pattern, and the solver backends that solve it.

The resolved-rate controller solves, every tick, one problem of the same shape,

.. math::

    \\min_x \\tfrac12 x^T P x + q^T x \\quad\\text{s.t.}\\quad
    l_{box} \\le x \\le u_{box}, \\qquad l \\le A x \\le u ,

where the first ``n`` rows of the constraint matrix are the identity (boxes on ``x``) and the
remaining rows have a pattern fixed at construction (entries that happen to be zero in one tick
stay in the pattern). :class:`DenseQP` holds the data in preallocated dense arrays that the
controller overwrites in place; the backends turn it into what each solver wants:

* :class:`OsqpBackend` keeps one ``osqp.OSQP`` workspace for the controller's lifetime: set up
  on the first solve, then only ``update(q, l, u, Px, Ax)`` and a warm start from the last
  primal/dual pair (OSQP refactors its KKT matrix but allocates nothing).
* :class:`DaqpBackend` calls ``daqp.solve`` directly, with the box rows as DAQP's simple bounds.
* :class:`QpsolversBackend` sends :meth:`DenseQP.to_problem` to any ``qpsolvers`` backend by name
  (the user-facing interface; slower, as ``qpsolvers`` validates and converts each call).

Every backend returns a :class:`QPResult`; none raises on a failed solve (the caller decides
what a failed tick does).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import qpsolvers
import scipy.sparse as sp
from numba import njit

from .errors import InvalidLimitsError

__all__ = [
    "QP_INFINITY",
    "DaqpBackend",
    "DenseQP",
    "OsqpBackend",
    "OsqpSettings",
    "QPBackend",
    "QPResult",
    "QpsolversBackend",
    "make_backend",
    "to_problem",
]

#: Bounds at or beyond this magnitude are treated as absent (OSQP's ``OSQP_INFTY``).
QP_INFINITY = 1e30


@dataclass(frozen=True, slots=True)
class QPResult:
    """Outcome of one solve.

    Attributes
    ----------
    x
        Primal solution ``(n,)`` (a fresh array), or ``None`` when the solver found none.
    status
        The solver's own status string (``"solved"``, ``"primal infeasible"``, ...).
    iterations
        Solver iterations (ADMM iterations for OSQP, active-set changes for DAQP; ``-1`` if
        the backend does not report them).
    """

    x: np.ndarray | None
    status: str
    iterations: int


class DenseQP:
    """Preallocated data of a box- and row-constrained QP with a fixed row pattern.

    Parameters
    ----------
    n
        Number of variables.
    pattern
        Boolean ``(m_rows, n)`` structural pattern of the general rows (``True`` where an entry
        may be non-zero in any tick). The full constraint matrix is ``[I_n; A_rows]``.
    labels
        One name per general row (for introspection).

    Attributes
    ----------
    P : ndarray (n, n)
        Symmetric cost matrix (only the upper triangle is sent to OSQP).
    q : ndarray (n,)
    lb, ub : ndarray (n,)
        Box bounds on ``x``.
    A : ndarray (m_rows, n)
        General rows; entries outside ``pattern`` must stay zero.
    l, u : ndarray (m_rows,)
        Row bounds (``+-inf`` allowed).
    """

    def __init__(self, n: int, pattern: np.ndarray, labels: Sequence[str]) -> None:
        pattern = np.asarray(pattern, dtype=bool).reshape(-1, n)
        if len(labels) != pattern.shape[0]:
            raise InvalidLimitsError("labels", f"need {pattern.shape[0]} row labels")
        self.n = n
        self.m_rows = pattern.shape[0]
        self.pattern = pattern
        self.labels = tuple(labels)
        self.P = np.zeros((n, n))
        self.q = np.zeros(n)
        self.lb = np.full(n, -np.inf)
        self.ub = np.full(n, np.inf)
        self.A = np.zeros((self.m_rows, n))
        self.l = np.full(self.m_rows, -np.inf)
        self.u = np.full(self.m_rows, np.inf)

    def full_constraints(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(C, lo, hi)`` with ``C = [I; A]``, the whole constraint set ``lo <= C x <= hi``."""
        C = np.vstack([np.eye(self.n), self.A])
        return C, np.concatenate([self.lb, self.l]), np.concatenate([self.ub, self.u])

    def violation(self, x: np.ndarray) -> float:
        """Largest constraint violation of ``x`` (0 when feasible), in the rows' units."""
        r = self.A @ x
        worst = max(
            float(np.max(x - self.ub, initial=0.0)),
            float(np.max(self.lb - x, initial=0.0)),
        )
        if self.m_rows:
            worst = max(worst, float(np.max(r - self.u)), float(np.max(self.l - r)))
        return max(worst, 0.0)

    def objective(self, x: np.ndarray) -> float:
        """``x^T P x / 2 + q^T x``."""
        return float(0.5 * x @ self.P @ x + self.q @ x)

    def to_problem(self) -> qpsolvers.Problem:
        """This QP as a :class:`qpsolvers.Problem` (copies; see :func:`to_problem`)."""
        return to_problem(self.P, self.q, self.lb, self.ub, self.A, self.l, self.u)


def to_problem(
    P: np.ndarray,
    q: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    A: np.ndarray,
    l: np.ndarray,
    u: np.ndarray,
) -> qpsolvers.Problem:
    """``min x^T P x / 2 + q^T x``, ``lb <= x <= ub``, ``l <= A x <= u`` as a
    :class:`qpsolvers.Problem` with one-sided rows ``G x <= h``.

    Two-sided rows become two rows of ``G``; infinite (or ``>= QP_INFINITY``) bounds are
    dropped; the box goes to ``lb``/``ub``. All arrays are copied.
    """
    up = np.isfinite(u) & (np.abs(u) < QP_INFINITY)
    lo = np.isfinite(l) & (np.abs(l) < QP_INFINITY)
    G = np.vstack([A[up], -A[lo]])
    h = np.concatenate([u[up], -l[lo]])
    P = 0.5 * (P + P.T)
    if G.shape[0] == 0:
        return qpsolvers.Problem(P, np.array(q, dtype=float), lb=lb.copy(), ub=ub.copy())
    return qpsolvers.Problem(P, np.array(q, dtype=float), G, h, lb=lb.copy(), ub=ub.copy())


@njit(cache=True)
def _gather(P, A, lb, ub, l, u, p_flat, a_flat, ax_slots, px, ax, l_out, u_out):
    """Copy ``P``'s upper triangle and ``A`` into CSC data order; bounds clipped to +-1e30."""
    Pf = P.ravel()
    Af = A.ravel()
    for k in range(p_flat.shape[0]):
        px[k] = Pf[p_flat[k]]
    for k in range(a_flat.shape[0]):
        ax[ax_slots[k]] = Af[a_flat[k]]
    n = lb.shape[0]
    for j in range(n):
        l_out[j] = min(max(lb[j], -QP_INFINITY), QP_INFINITY)
        u_out[j] = min(max(ub[j], -QP_INFINITY), QP_INFINITY)
    for r in range(l.shape[0]):
        l_out[n + r] = min(max(l[r], -QP_INFINITY), QP_INFINITY)
        u_out[n + r] = min(max(u[r], -QP_INFINITY), QP_INFINITY)


class QPBackend:
    """Base class of the solver backends: ``solve(qp) -> QPResult``."""

    name: str = ""

    def solve(self, qp: DenseQP) -> QPResult:  # pragma: no cover - interface
        """Solve ``qp``; never raise on a failed solve."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forget warm-start information."""


@dataclass(frozen=True)
class OsqpSettings:
    """OSQP settings used by :class:`OsqpBackend`.

    The tolerances are much tighter than OSQP's defaults (``1e-3``): ``eps = 1e-7``. Hard
    limits do not rest on the tolerance: the controller backs its general rows off by
    ``1e-6 (1 + |bound| + |row|_1)``, more than the primal residual, clips the solution to the
    boxes, and checks every true bound to ``1e-9`` (see :mod:`planner.rrc`).

    Polishing is off by default: it costs ~4 us a tick, the back-off makes it unnecessary for
    feasibility, and OSQP 1.1 prints "Polishing not needed" to stdout on every tick without an
    active constraint even with ``verbose=False``. Scaling is off (``scaling=0``): the QP is
    already in consistent units, and on closed-loop ticks it needed fewer iterations
    (median 25 against 35 with ``scaling=10``).
    """

    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    polishing: bool = False
    max_iter: int = 4000
    check_termination: int = 5
    rho: float = 0.1
    adaptive_rho_interval: int = 25
    scaling: int = 0

    def __post_init__(self) -> None:
        for name in ("eps_abs", "eps_rel", "rho"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidLimitsError(f"osqp.{name}", f"must be positive, got {v!r}")
        if self.max_iter < 1:
            raise InvalidLimitsError("osqp.max_iter", "must be at least 1")


class OsqpBackend(QPBackend):
    """OSQP with one persistent workspace (fixed sparsity, warm start between solves).

    The upper triangle of ``P`` is stored dense (all ``n(n+1)/2`` entries) and the constraint
    matrix ``[I; A]`` with its full structural pattern, so every tick only changes the numeric
    values (``Px``, ``Ax``) and vectors (``q``, ``l``, ``u``).
    """

    name = "osqp"

    def __init__(self, qp: DenseQP, settings: OsqpSettings | None = None) -> None:
        import osqp

        self._osqp = osqp
        self.settings = settings or OsqpSettings()
        n = qp.n
        rows, cols = np.triu_indices(n)
        order = np.lexsort((rows, cols))  # CSC: by column, then row
        self._p_flat = (rows[order] * n + cols[order]).astype(np.intp)
        self._p_indices = rows[order].astype(np.int64)
        self._p_indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))]).astype(np.int64)
        # Full constraint matrix C = [I; A]: column j holds row j then the pattern rows.
        a_rows, a_flat, indptr = [], [], [0]
        for j in range(n):
            pr = np.flatnonzero(qp.pattern[:, j])
            a_rows.append(np.concatenate([[j], n + pr]))
            a_flat.append(pr * n + j)
            indptr.append(indptr[-1] + 1 + len(pr))
        self._a_indices = np.concatenate(a_rows).astype(np.int64)
        self._a_indptr = np.asarray(indptr, dtype=np.int64)
        # Position of each A entry in the CSC data vector (the identity entries stay 1).
        nnz = int(self._a_indptr[-1])
        self._ax = np.ones(nnz)
        is_a = np.ones(nnz, dtype=bool)
        is_a[self._a_indptr[:-1]] = False
        self._ax_slots = np.flatnonzero(is_a)
        self._a_flat = np.concatenate(a_flat).astype(np.intp)
        self._px = np.zeros(len(self._p_flat))
        m = n + qp.m_rows
        self._l = np.zeros(m)
        self._u = np.zeros(m)
        self._solver = None
        self._n = n

    def _fill(self, qp: DenseQP) -> None:
        _gather(
            qp.P, qp.A, qp.lb, qp.ub, qp.l, qp.u, self._p_flat, self._a_flat, self._ax_slots,
            self._px, self._ax, self._l, self._u,
        )  # fmt: skip

    def _setup(self, qp: DenseQP) -> None:
        n, m = self._n, self._n + qp.m_rows
        P = sp.csc_matrix((self._px.copy(), self._p_indices, self._p_indptr), shape=(n, n))
        A = sp.csc_matrix((self._ax.copy(), self._a_indices, self._a_indptr), shape=(m, n))
        s = self.settings
        solver = self._osqp.OSQP()
        solver.setup(
            P,
            qp.q.copy(),
            A,
            self._l.copy(),
            self._u.copy(),
            verbose=False,
            eps_abs=s.eps_abs,
            eps_rel=s.eps_rel,
            polishing=s.polishing,
            max_iter=s.max_iter,
            check_termination=s.check_termination,
            rho=s.rho,
            adaptive_rho_interval=s.adaptive_rho_interval,
            scaling=s.scaling,
            warm_starting=True,
        )
        self._solver = solver
        # The compiled solver object: calling it directly skips the Python wrapper's per-call
        # bookkeeping (a derivative cache and an info namespace), about 10 us a tick.
        self._core = solver._solver

    def solve(self, qp: DenseQP) -> QPResult:
        """Update the workspace with ``qp``'s numbers, warm start, solve."""
        self._fill(qp)
        if self._solver is None:
            self._setup(qp)
        else:
            core = self._core
            core.update_data_vec(q=qp.q, l=self._l, u=self._u)
            core.update_data_mat(P_x=self._px, P_i=None, A_x=self._ax, A_i=None)
        core = self._core
        core.solve()
        info = core.info
        status = info.status
        if info.status_val not in (1, 2):  # solved, solved inaccurate
            return QPResult(None, status, int(info.iter))
        x = np.array(core.solution.x)
        if not np.all(np.isfinite(x)):
            return QPResult(None, status, int(info.iter))
        return QPResult(x, status, int(info.iter))

    def reset(self) -> None:
        """Drop the workspace (the next solve sets it up again, cold)."""
        self._solver = None


class DaqpBackend(QPBackend):
    """DAQP (dual active set) called directly, the boxes as DAQP's simple bounds.

    Warm started from the previous tick's active set (``sense`` flags: 1 active, 3 active at
    the lower bound, from the sign of the multipliers), DAQP's initial working set.
    """

    name = "daqp"

    def __init__(self, qp: DenseQP, primal_tol: float = 1e-10) -> None:
        import daqp

        self._daqp = daqp
        self.primal_tol = primal_tol
        m = qp.n + qp.m_rows
        self._bu = np.zeros(m)
        self._bl = np.zeros(m)
        self._sense = np.zeros(m, dtype=np.int32)

    def solve(self, qp: DenseQP) -> QPResult:
        n = qp.n
        bu, bl = self._bu, self._bl
        bu[:n] = qp.ub
        bu[n:] = qp.u
        bl[:n] = qp.lb
        bl[n:] = qp.l
        np.clip(bu, -QP_INFINITY, QP_INFINITY, out=bu)
        np.clip(bl, -QP_INFINITY, QP_INFINITY, out=bl)
        try:
            x, _, flag, info = self._daqp.solve(
                qp.P,
                qp.q,
                qp.A,
                bu,
                bl,
                self._sense,
                primal_tol=self.primal_tol,
            )
        except Exception as exc:  # DAQP raises on malformed data; report, never propagate
            return QPResult(None, f"daqp error: {exc}", -1)
        if flag < 1:
            self._sense[:] = 0
            return QPResult(None, f"daqp exitflag {flag}", int(info.get("iterations", -1)))
        x = np.asarray(x, dtype=float)
        if not np.all(np.isfinite(x)):
            self._sense[:] = 0
            return QPResult(None, "daqp returned non-finite values", -1)
        lam = info["lam"]
        # Next tick's working set: active (1), at its lower bound (2) where the multiplier < 0.
        self._sense[:] = np.where(lam > 0, 1, np.where(lam < 0, 3, 0))
        return QPResult(x, "solved", int(info.get("iterations", -1)))

    def reset(self) -> None:
        self._sense[:] = 0


class QpsolversBackend(QPBackend):
    """Any ``qpsolvers`` backend by name, through :func:`qpsolvers.solve_problem`.

    Warm started from the previous solution where the backend supports ``initvals``.
    """

    def __init__(self, name: str, **solver_options: object) -> None:
        if name not in qpsolvers.available_solvers:
            raise InvalidLimitsError(
                "solver",
                f"{name!r} is not an installed qpsolvers backend; installed: "
                f"{sorted(qpsolvers.available_solvers)}",
            )
        self.name = name
        self.options = solver_options
        self._x: np.ndarray | None = None

    def solve(self, qp: DenseQP) -> QPResult:
        try:
            sol = qpsolvers.solve_problem(
                qp.to_problem(), solver=self.name, initvals=self._x, **self.options
            )
        except Exception as exc:  # a backend's own error: report it as a failed solve
            return QPResult(None, f"{self.name} error: {exc}", -1)
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            return QPResult(None, f"{self.name}: no solution", -1)
        self._x = np.asarray(sol.x, dtype=float)
        return QPResult(self._x.copy(), "solved", -1)

    def reset(self) -> None:
        self._x = None


def make_backend(name: str, qp: DenseQP, osqp_settings: OsqpSettings | None = None) -> QPBackend:
    """The backend for solver ``name``.

    ``"osqp"`` gives the persistent-workspace :class:`OsqpBackend`, ``"daqp"`` the direct
    :class:`DaqpBackend`; ``"qpsolvers:<name>"`` or any other installed ``qpsolvers`` name goes
    through :class:`QpsolversBackend`.

    Raises
    ------
    InvalidLimitsError
        If the solver is not installed.
    """
    if not isinstance(name, str):
        raise InvalidLimitsError("solver", f"expected a solver name, got {name!r}")
    if name.startswith("qpsolvers:"):
        return QpsolversBackend(name.split(":", 1)[1])
    if name == "osqp":
        return OsqpBackend(qp, osqp_settings)
    if name == "daqp":
        try:
            return DaqpBackend(qp)
        except ImportError as exc:
            raise InvalidLimitsError("solver", "daqp is not installed: pip install daqp") from exc
    return QpsolversBackend(name)
