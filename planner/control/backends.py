"""The QP solver backends of the controller: ``solve(DenseQP) -> QPResult``.

* :class:`OsqpBackend` keeps one ``osqp.OSQP`` workspace for the controller's lifetime: set up
  on the first solve, then only ``update(q, l, u, Px, Ax)`` and a warm start from the last
  primal/dual pair (OSQP refactors its KKT matrix but allocates nothing).
* :class:`DaqpBackend` calls ``daqp.solve`` directly, with the box rows as DAQP's simple bounds.
* :class:`ActiveSetBackend` runs the compiled dual active-set solver of
  :mod:`planner.control.active_set` on the QP data in place, warm-started from the last working
  set (the controller's fused tick, :mod:`planner.control._fused`, calls the same solver from
  compiled code);
* :class:`QpsolversBackend` sends :meth:`~planner.control.qp.DenseQP.to_problem` to any
  ``qpsolvers`` backend by name.

:func:`make_backend` picks one by name. None raises on a failed solve (the caller decides what
a failed tick does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from ..errors import InvalidLimitsError
from .active_set import SOLVED, STATUS_TEXT, ActiveSetWorkspace, solve_dense
from .qp import QP_INFINITY, DenseQP, QPResult

__all__ = [
    "ActiveSetBackend",
    "DaqpBackend",
    "OsqpBackend",
    "OsqpSettings",
    "QPBackend",
    "QpsolversBackend",
    "make_backend",
]


@njit(cache=True)
def _gather(data, index, n_copy, out):
    """``out[k] = data[index[k]]`` (skipping ``index[k] < 0``); from ``n_copy`` on (the bounds)
    clipped to ``+-QP_INFINITY``."""
    for k in range(index.shape[0]):
        i = index[k]
        if i < 0:
            continue
        v = data[i]
        if k >= n_copy:
            v = min(max(v, -QP_INFINITY), QP_INFINITY)
        out[k] = v


@njit(cache=True)
def _all_finite(x):
    """True when every entry of the 1-d array ``x`` is finite."""
    return bool(np.all(np.isfinite(x)))


@njit(cache=True)
def _sense_from_multipliers(lam, sense):
    """DAQP's working-set flags from the multipliers: 1 (upper active), 3 (lower), 0."""
    for i in range(lam.shape[0]):
        sense[i] = 1 if lam[i] > 0 else (3 if lam[i] < 0 else 0)


class QPBackend:
    """Base class of the solver backends: ``solve(qp) -> QPResult``."""

    name: str = ""

    def solve(self, qp: DenseQP) -> QPResult:  # pragma: no cover - interface
        """Solve ``qp``; never raise on a failed solve."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forget warm-start information."""

    def restart(self) -> None:
        """Start the next solve as the first one of a fresh backend would, keeping whatever
        one-time setup can be kept (by default the same as :meth:`reset`)."""
        self.reset()


@dataclass(frozen=True)
class OsqpSettings:
    """OSQP settings used by :class:`OsqpBackend`.

    The tolerances are much tighter than OSQP's defaults (``1e-3``): ``eps = 1e-7``. Hard
    limits do not rest on the tolerance: the controller backs its general rows off by
    ``1e-6 (1 + |bound| + |row|_1)``, more than the primal residual, clips the solution to the
    boxes, and checks every true bound to ``1e-9`` (see :mod:`planner.control.rrc`).

    Polishing is off by default: it costs ~4 us a tick, the back-off makes it unnecessary for
    feasibility, and OSQP 1.1 prints "Polishing not needed" to stdout on every tick without an
    active constraint even with ``verbose=False``. Scaling is off (``scaling=0``): the QP is
    already in consistent units, and on closed-loop ticks it needed fewer iterations
    (median 25 against 35 with ``scaling=10``).

    ``rho`` adapts every ``adaptive_rho_interval = 25`` iterations and the adapted value carries
    over to the next tick. Adaptation must stay on (without it 6 % of the soak test's QPs hit
    ``max_iter``). An interval of 20 takes the benchmark's tracking ticks from 15 to 10
    iterations (~2 us), but then the cold first tick of ``test_foot_speed_and_acceleration_
    polygons_hold`` (tiny acceleration box, near-redundant polygon rows) runs into
    ``max_iter`` (25: 2645 iterations), so 25 stays. ``check_termination = 1`` costs more in
    residual checks than it saves in iterations; ``check_dualgap``, ``sigma`` and ``alpha``
    made no difference here.

    Failed ticks. Ticks whose acceleration box ``a dt`` is tiny against the cost
    gradient are LP-like (the quadratic term barely curves the feasible set, the solution is a
    vertex), which ADMM converges to slowly: the cold first tick of a start from rest with foot
    polygons needs ~7000 iterations, the ramp ticks after it ~1000. A tick that reaches
    ``max_iter`` therefore keeps its workspace (iterate and adapted ``rho``): a second
    ``solve`` continues where the first stopped (``max_iter_retries`` times in the same tick),
    the iterate is returned with its "maximum iterations reached" status (the controller
    accepts it only if it passes its hard-limit check), and the next tick warm starts from it.
    Dropping the workspace after such a tick made every tick start cold, and fail, again.
    Only statuses whose iterates are no warm start (infeasibility certificates, non-finite
    values) drop the workspace. Scaling does not help here: ``scaling=10`` took a closed loop
    with foot polygons from 1 to 63 ``max_iter`` ticks.
    """

    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    polishing: bool = False
    max_iter: int = 4000
    check_termination: int = 5
    rho: float = 0.1
    adaptive_rho_interval: int = 25
    scaling: int = 0
    max_iter_retries: int = 1

    def __post_init__(self) -> None:
        for name in ("eps_abs", "eps_rel", "rho"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidLimitsError(f"osqp.{name}", f"must be positive, got {v!r}")
        if self.max_iter < 1:
            raise InvalidLimitsError("osqp.max_iter", "must be at least 1")
        if not (isinstance(self.max_iter_retries, int) and self.max_iter_retries >= 0):
            raise InvalidLimitsError(
                "osqp.max_iter_retries", f"must be an integer >= 0, got {self.max_iter_retries!r}"
            )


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
        is_a = np.ones(nnz, dtype=bool)
        is_a[self._a_indptr[:-1]] = False
        self._ax_slots = np.flatnonzero(is_a)
        a_index_flat = np.concatenate(a_flat).astype(np.int64)
        # One gather map from ``qp.data`` to OSQP's vectors, which are consecutive views of
        # ``self._buf``: P's upper triangle (CSC order), A's data (identity entries fixed at 1),
        # then the bounds [lb; l] and [ub; u].
        o = qp.offsets
        m = n + qp.m_rows
        n_p = len(self._p_flat)
        a_index = np.full(nnz, -1, dtype=np.int64)
        a_index[self._ax_slots] = o[4] + a_index_flat
        index = np.concatenate(
            [
                o[0] + self._p_flat,
                a_index,
                np.arange(o[2], o[3]),
                np.arange(o[5], o[6]),
                np.arange(o[3], o[4]),
                np.arange(o[6], o[7]),
            ]
        ).astype(np.int64)
        self._index = index
        self._n_copy = n_p + nnz
        self._buf = np.ones(len(index))
        self._px = self._buf[:n_p]
        self._ax = self._buf[n_p : n_p + nnz]
        self._l = self._buf[n_p + nnz : n_p + nnz + m]
        self._u = self._buf[n_p + nnz + m :]
        self._solver = None
        self._n = n
        status = getattr(osqp, "SolverStatus", None)
        #: OSQP's ``status_val`` for "maximum iterations reached" (7 in OSQP 1.x, -2 before).
        self._max_iter_val = int(status.OSQP_MAX_ITER_REACHED) if status is not None else -2

    def _fill(self, qp: DenseQP) -> None:
        _gather(qp.data, self._index, self._n_copy, self._buf)

    def _setup(self, qp: DenseQP) -> None:
        import scipy.sparse as sp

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
            core = self._core
        else:
            core = self._core
            core.update_data_vec(qp.q, self._l, self._u)
            core.update_data_mat(self._px, None, self._ax, None)
        core.solve()
        info = core.info
        iterations = info.iter
        for _ in range(self.settings.max_iter_retries):
            if info.status_val != self._max_iter_val:
                break
            core.solve()  # continues from the iterate (and rho) where max_iter stopped
            info = core.info
            iterations += info.iter
        status_val = info.status_val
        if status_val not in (1, 2, self._max_iter_val):  # solved, inaccurate, max_iter
            # Infeasibility certificates and the like leave iterates that are no warm start.
            self.reset()
            return QPResult(None, info.status, iterations)
        x = np.array(core.solution.x)
        if not _all_finite(x):
            self.reset()
            return QPResult(None, info.status, iterations)
        # At max_iter the iterate is an approximate solution: returned with its status; the
        # caller accepts it only if it passes its own check of the hard limits.
        return QPResult(x, info.status, iterations)

    def reset(self) -> None:
        """Drop the workspace (the next solve sets it up again, cold)."""
        self._solver = None

    def restart(self) -> None:
        """Keep the workspace (its setup and factorisation) but start the next solve as a
        fresh setup would: iterate and multipliers zero, ``rho`` back to its setting."""
        if self._solver is None:
            return
        n, m = self._n, len(self._l)
        self._core.warm_start(np.zeros(n), np.zeros(m))
        self._core.update_rho(self.settings.rho)


class DaqpBackend(QPBackend):
    """DAQP (dual active set) called directly, the boxes as DAQP's simple bounds.

    Warm started from the previous tick's active set (``sense`` flags: 1 active, 3 active at
    the lower bound, from the sign of the multipliers), DAQP's initial working set.
    """

    name = "daqp"

    def __init__(self, qp: DenseQP, primal_tol: float = 1e-10, iter_limit: int = 200) -> None:
        import daqp

        self._daqp = daqp
        self.primal_tol = primal_tol
        #: Active-set iterations a tick may use; past it the tick fails (the controller then
        #: returns its hard-limit-feasible fallback and says so). The step-target workload
        #: (``benchmarks/bench_rrc.py``) needs at most 24 (``tests/test_rrc_budget.py`` bounds
        #: it at 40).
        self.iter_limit = iter_limit
        m = qp.n + qp.m_rows
        o = qp.offsets
        # Gather map from ``qp.data``: [ub; u] then [lb; l], clipped to +-QP_INFINITY.
        self._index = np.concatenate(
            [
                np.arange(o[3], o[4]),
                np.arange(o[6], o[7]),
                np.arange(o[2], o[3]),
                np.arange(o[5], o[6]),
            ]
        ).astype(np.int64)
        self._b = np.zeros(2 * m)
        self._bu = self._b[:m]
        self._bl = self._b[m:]
        self._sense = np.zeros(m, dtype=np.int32)

    def solve(self, qp: DenseQP) -> QPResult:
        _gather(qp.data, self._index, 0, self._b)
        try:
            x, _, flag, info = self._daqp.solve(
                qp.P,
                qp.q,
                qp.A,
                self._bu,
                self._bl,
                self._sense,
                primal_tol=self.primal_tol,
                iter_limit=self.iter_limit,
            )
        except Exception as exc:  # DAQP raises on malformed data; report, never propagate
            return QPResult(None, f"daqp error: {exc}", -1)
        if flag < 1:
            self._sense[:] = 0
            its = int(info.get("iterations", -1))
            budget = " (iteration budget spent)" if its >= self.iter_limit else ""
            return QPResult(None, f"daqp exitflag {flag}{budget}", its)
        x = np.array(x, dtype=float)  # a copy: DAQP's array is a view of its own memory
        if not _all_finite(x):
            self._sense[:] = 0
            return QPResult(None, "daqp returned non-finite values", -1)
        # Next tick's working set: active (1), at its lower bound (3) where the multiplier < 0.
        _sense_from_multipliers(info["lam"], self._sense)
        return QPResult(x, "solved", int(info["iterations"]))

    def reset(self) -> None:
        self._sense[:] = 0


class ActiveSetBackend(QPBackend):
    """The compiled dense dual active-set solver (:mod:`planner.control.active_set`).

    Warm started from the previous solve's working set (the constraints with positive
    multipliers); solves to the primal tolerance ``primal_tol`` (absolute, the rows' units)
    within ``iter_limit`` working-set changes, else the tick fails with "iteration budget
    spent" (the controller then returns its hard-limit-feasible fallback and says so).
    """

    name = "active-set"

    def __init__(self, qp: DenseQP, primal_tol: float = 1e-10, iter_limit: int = 200) -> None:
        self.primal_tol = primal_tol
        self.iter_limit = iter_limit
        #: The solver's preallocated work and warm start (shared with the fused tick).
        self.workspace = ActiveSetWorkspace(qp.n, qp.m_rows)

    def solve(self, qp: DenseQP) -> QPResult:
        ws = self.workspace
        status, its = solve_dense(
            qp.P, qp.q, qp.lb, qp.ub, qp.A, qp.l, qp.u, ws.x, ws.wsf, ws.ws_k, ws.ws_s,
            self.primal_tol, self.iter_limit,
        )  # fmt: skip
        if status != SOLVED:
            return QPResult(None, STATUS_TEXT[status], its)
        return QPResult(ws.x.copy(), "solved", its)

    def reset(self) -> None:
        self.workspace.reset()


class QpsolversBackend(QPBackend):
    """Any ``qpsolvers`` backend by name, through :func:`qpsolvers.solve_problem`.

    Warm started from the previous solution where the backend supports ``initvals``.
    """

    def __init__(self, name: str, **solver_options: Any) -> None:
        import qpsolvers

        self._qpsolvers = qpsolvers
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
            sol = self._qpsolvers.solve_problem(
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
    :class:`DaqpBackend`, ``"active-set"`` the compiled :class:`ActiveSetBackend`;
    ``"qpsolvers:<name>"`` or any other installed ``qpsolvers`` name goes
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
    if name == ActiveSetBackend.name:
        return ActiveSetBackend(qp)
    if name == "daqp":
        try:
            return DaqpBackend(qp)
        except ImportError as exc:
            raise InvalidLimitsError("solver", "daqp is not installed: pip install daqp") from exc
    return QpsolversBackend(name)
