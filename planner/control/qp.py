"""A small dense QP with a fixed sparsity pattern, and the solver backends that solve it.

The resolved-rate controller solves, every tick, one problem of the same shape,

.. math::

    \\min_x \\tfrac12 x^T P x + q^T x \\quad\\text{s.t.}\\quad
    l_{box} \\le x \\le u_{box}, \\qquad l \\le A x \\le u ,

where the first ``n`` rows of the constraint matrix are the identity (boxes on ``x``) and the
remaining rows have a pattern fixed at construction (entries that happen to be zero in one tick
stay in the pattern). :class:`DenseQP` holds the data in preallocated dense arrays that the
controller overwrites in place; the backends of :mod:`planner.control.backends` turn it into
what each solver wants:

* :class:`~planner.control.backends.OsqpBackend` keeps one ``osqp.OSQP`` workspace for the
  controller's lifetime and only updates its data each tick;
* :class:`~planner.control.backends.DaqpBackend` calls ``daqp.solve`` directly, with the box
  rows as DAQP's simple bounds;
* :class:`~planner.control.backends.QpsolversBackend` sends :meth:`DenseQP.to_problem` to any
  ``qpsolvers`` backend by name (slower, as ``qpsolvers`` validates and converts each call).
  ``qpsolvers`` is imported only by that backend and :func:`to_problem`, so importing
  :mod:`planner` does not pay for it.

Every backend returns a :class:`QPResult`; none raises on a failed solve (the caller decides
what a failed tick does).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InvalidLimitsError

if TYPE_CHECKING:
    import qpsolvers

__all__ = ["QP_INFINITY", "DenseQP", "QPResult", "to_problem"]

#: Bounds at or beyond this magnitude are treated as absent (OSQP's ``OSQP_INFTY``).
QP_INFINITY = 1e30


@dataclass(frozen=True, slots=True)
class QPResult:
    """Outcome of one solve.

    Attributes
    ----------
    x
        Primal solution ``(n,)`` (a fresh array), or ``None`` when the solver found none.
        OSQP also returns its last iterate when it reached ``max_iter`` (``status`` says so):
        an approximate solution, for a caller that checks the constraints itself.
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
        m = self.m_rows
        sizes = (n * n, n, n, n, m * n, m, m)  # P, q, lb, ub, A, l, u
        #: Start of each of ``P, q, lb, ub, A, l, u`` in :attr:`data`, then the total size.
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        #: All the numbers of the QP in one flat array; the attributes are views into it.
        self.data = np.zeros(int(self.offsets[-1]))
        o = self.offsets
        self._P = self.data[o[0] : o[1]].reshape(n, n)
        self._q = self.data[o[1] : o[2]]
        self._lb = self.data[o[2] : o[3]]
        self._ub = self.data[o[3] : o[4]]
        self._A = self.data[o[4] : o[5]].reshape(m, n)
        self._l = self.data[o[5] : o[6]]
        self._u = self.data[o[6] : o[7]]
        self._lb[:] = -np.inf
        self._ub[:] = np.inf
        self._l[:] = -np.inf
        self._u[:] = np.inf

    # Views into ``data``: assigning copies the values in (the storage never moves, so a
    # backend's gather map and the controller's compiled assembly stay valid).
    @property
    def P(self) -> np.ndarray:
        return self._P

    @P.setter
    def P(self, value: np.ndarray) -> None:
        self._P[...] = value

    @property
    def q(self) -> np.ndarray:
        return self._q

    @q.setter
    def q(self, value: np.ndarray) -> None:
        self._q[...] = value

    @property
    def lb(self) -> np.ndarray:
        return self._lb

    @lb.setter
    def lb(self, value: np.ndarray) -> None:
        self._lb[...] = value

    @property
    def ub(self) -> np.ndarray:
        return self._ub

    @ub.setter
    def ub(self, value: np.ndarray) -> None:
        self._ub[...] = value

    @property
    def A(self) -> np.ndarray:
        return self._A

    @A.setter
    def A(self, value: np.ndarray) -> None:
        self._A[...] = value

    @property
    def l(self) -> np.ndarray:  # noqa: E743 - the standard name of the lower row bound
        return self._l

    @l.setter
    def l(self, value: np.ndarray) -> None:  # noqa: E743
        self._l[...] = value

    @property
    def u(self) -> np.ndarray:
        return self._u

    @u.setter
    def u(self, value: np.ndarray) -> None:
        self._u[...] = value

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
    import qpsolvers  # here, not at module level: it costs ~0.2 s of import time

    up = np.isfinite(u) & (np.abs(u) < QP_INFINITY)
    lo = np.isfinite(l) & (np.abs(l) < QP_INFINITY)
    G = np.vstack([A[up], -A[lo]])
    h = np.concatenate([u[up], -l[lo]])
    P = 0.5 * (P + P.T)
    if G.shape[0] == 0:
        return qpsolvers.Problem(P, np.array(q, dtype=float), lb=lb.copy(), ub=ub.copy())
    return qpsolvers.Problem(P, np.array(q, dtype=float), G, h, lb=lb.copy(), ub=ub.copy())
