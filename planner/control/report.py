"""What one controller tick did: :class:`StepReport` and the copy of its QP."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from . import _kernel as _k
from .assembly import RowPlan
from .layout import F, Q, TickLayout
from .qp import DenseQP, to_problem

if TYPE_CHECKING:
    import qpsolvers

__all__ = ["ACTIVE_TOLERANCE", "ROW_ACTIVE_TOLERANCE", "QPSnapshot", "StepReport", "build_report"]

#: Tolerance for reporting a box bound as active (relative).
ACTIVE_TOLERANCE = 1e-7
#: Tolerance for reporting a row as active (relative; the rows are backed off by ~1e-6).
ROW_ACTIVE_TOLERANCE = 1e-5


@dataclass(slots=True)
class QPSnapshot:
    """A copy of one tick's QP, ``min x^T P x / 2 + q^T x`` s.t. ``lb <= x <= ub``,
    ``l <= A x <= u`` (the bounds as sent to the solver, i.e. with the row back-off).

    ``labels`` names each row by its limit (``"forward_margin"``, ``"foot_speed[0]"``); a row
    shared by two limits (a foot's speed and acceleration polygons) carries the first.
    """

    P: np.ndarray
    q: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    labels: tuple[str, ...]

    def to_problem(self) -> qpsolvers.Problem:
        """The QP as a :class:`qpsolvers.Problem`."""
        return to_problem(self.P, self.q, self.lb, self.ub, self.A, self.l, self.u)


@dataclass(slots=True)
class StepReport:
    """What one :meth:`~planner.control.rrc.ResolvedRateController.step` did.

    Attributes
    ----------
    qdot
        The command, ``(n,)`` m/s.
    status
        ``"solved"``, ``"relaxed"`` (solved after relaxing tier-2 constraints) or ``"fallback"``.
    solver_status
        The backend's status string (or why the fallback was taken).
    relaxed
        Labels of the tier-2 constraints relaxed this tick.
    desired_twist
        ``xdot_d = xdot_ff + K e``, ``(6,)``.
    twist
        Platform twist of the command, ``M qdot`` (zeros if the kinematics failed).
    task_residual
        The task slack ``M qdot - xdot_d``, ``(6,)``.
    margins
        ``[inverse_margins; forward_margin]`` at the measured pose (empty if it failed).
    iterations
        Solver iterations (``-1`` if unknown).
    qp
        The QP of this tick (``None`` for a fallback taken before a QP was built).
    box_lower, box_upper
        The box on ``qdot`` after relaxation, ``(n,)``.
    box_sources
        ``(3, 2, n)`` candidate bounds ``[order 1, order 2, damper] x [lower, upper]``.
    box_names
        Label stems of the three box sources (``("velocity", "acceleration", "travel")``).
    row_sources
        ``(2, 2, n_const)`` candidate bounds of the constant tier-1 rows, ``[order 1, order 2] x
        [lower, upper]`` (the foot speed and acceleration polygons).
    row_source_labels
        Per constant tier-1 row the labels of its order-1 and order-2 bound (``""``: none).
    const_rows
        The rows of ``qp`` that are constant tier-1 rows.
    """

    qdot: np.ndarray
    status: str
    solver_status: str
    relaxed: tuple[str, ...]
    desired_twist: np.ndarray
    twist: np.ndarray
    task_residual: np.ndarray
    margins: np.ndarray
    iterations: int
    qp: QPSnapshot | None
    box_lower: np.ndarray
    box_upper: np.ndarray
    box_sources: np.ndarray = field(repr=False)
    box_names: tuple[str, str, str] = ("velocity", "acceleration", "travel")
    row_sources: np.ndarray = field(default_factory=lambda: np.zeros((2, 2, 0)), repr=False)
    row_source_labels: tuple[tuple[str, str], ...] = ()
    const_rows: slice = field(default_factory=lambda: slice(0, 0))

    @property
    def problem(self) -> qpsolvers.Problem | None:
        """This tick's QP as a :class:`qpsolvers.Problem` (``None`` if none was built)."""
        return None if self.qp is None else self.qp.to_problem()

    @property
    def slack(self) -> float:
        """Size of the task slack, ``|M qdot - xdot_d|_2``."""
        return float(np.linalg.norm(self.task_residual))

    @property
    def n_active(self) -> int:
        """Number of binding box bounds and rows (cheap; see :attr:`active_constraints`)."""
        if self.qp is None:
            e = np.zeros((0, len(self.qdot)))
            return _k.count_active(
                self.qdot, self.box_lower, self.box_upper, e, e[:, 0], e[:, 0],
                ACTIVE_TOLERANCE, ROW_ACTIVE_TOLERANCE,
            )  # fmt: skip
        return _k.count_active(
            self.qdot, self.box_lower, self.box_upper, self.qp.A, self.qp.l, self.qp.u,
            ACTIVE_TOLERANCE, ROW_ACTIVE_TOLERANCE,
        )  # fmt: skip

    @property
    def active_constraints(self) -> tuple[str, ...]:
        """Labels of the constraints that bind at ``qdot``.

        Box bounds are named by the bound that defines them (``"velocity[j]"``,
        ``"acceleration[j]"`` or ``"travel[j]"``; ties name the first); a constant tier-1 row by
        the bound that binds (``"foot_speed[i]"`` or ``"foot_acceleration[i]"``); other rows by
        their label (``"inverse_margin[i]"``, ``"forward_margin"``, ``"foot_region[i]"``,
        ``"platform_speed"``).
        """
        names: list[str] = []
        x = self.qdot
        for j in range(len(x)):
            for side, bound in ((0, self.box_lower[j]), (1, self.box_upper[j])):
                if abs(x[j] - bound) <= ACTIVE_TOLERANCE * (1 + abs(bound)):
                    cands = self.box_sources[:, side, j]
                    k = int(np.argmin(np.abs(cands - bound)))
                    name = f"{self.box_names[k]}[{j}]"
                    if name not in names:
                        names.append(name)
        if self.qp is not None and self.qp.A.shape[0]:
            r = self.qp.A @ x
            c0 = self.const_rows.start
            for i, label in enumerate(self.qp.labels):
                lo, hi = self.qp.l[i], self.qp.u[i]
                tol = ROW_ACTIVE_TOLERANCE * (1 + abs(r[i]))
                at_hi = np.isfinite(hi) and r[i] >= hi - tol
                at_lo = np.isfinite(lo) and r[i] <= lo + tol
                if not (at_hi or at_lo):
                    continue
                if self.const_rows.start <= i < self.const_rows.stop:
                    side = 1 if at_hi else 0
                    cands = self.row_sources[:, side, i - c0]
                    k = int(np.argmin(np.abs(cands - r[i])))
                    label = self.row_source_labels[i - c0][k] or label
                if label not in names:
                    names.append(label)
        return tuple(names)


def build_report(
    layout: TickLayout,
    plan: RowPlan,
    qp: DenseQP,
    flags: np.ndarray,
    status: str,
    solver_status: str,
    iterations: int,
    rows: bool,
    margins: bool,
) -> StepReport:
    """The :class:`StepReport` of the last tick, from copies of its buffers.

    ``rows``: the tick assembled its QP rows; ``margins``: it evaluated the margins; ``flags``
    the relaxed markers ``[box (n); rows (m)]``.
    """
    n = plan.n
    work = layout.fb[layout.work_start :].copy()
    flags = flags.copy()
    d = qp.data.copy()
    o = qp.offsets

    def part(k: Q) -> np.ndarray:
        return d[o[k] : o[k + 1]]

    lo, hi = part(Q.LB), part(Q.UB)
    snapshot = None
    if rows:
        snapshot = QPSnapshot(
            part(Q.P).reshape(n, n), part(Q.QV), lo, hi, part(Q.A).reshape(plan.m, n),
            part(Q.L), part(Q.U), plan.labels,
        )  # fmt: skip
    names: tuple[str, ...] = ()
    if status != "solved":
        relaxed = [f"{plan.box_names[2]}[{j}]" for j in np.flatnonzero(flags[:n])]
        if rows:
            relaxed += [plan.labels[i] for i in np.flatnonzero(flags[n:])]
        names = tuple(dict.fromkeys(relaxed))
    return StepReport(
        qdot=layout.work_view(work, F.XS),
        status=status,
        solver_status=solver_status,
        relaxed=names,
        desired_twist=layout.work_view(work, F.XD),
        twist=layout.work_view(work, F.TWIST),
        task_residual=layout.work_view(work, F.RESIDUAL),
        margins=layout.work_view(work, F.MARGINS) if margins else np.zeros(0),
        iterations=iterations,
        qp=snapshot,
        box_lower=lo,
        box_upper=hi,
        box_sources=layout.work_view(work, F.SRC).reshape(3, 2, n),
        box_names=plan.box_names,
        row_sources=layout.work_view(work, F.POLY_SRC).reshape(2, 2, -1),
        row_source_labels=plan.poly_sources,
        const_rows=plan.poly,
    )
