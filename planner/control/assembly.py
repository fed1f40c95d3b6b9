"""From a :class:`~planner.limits.LimitSet` to the controller's row tables.

Every limit of the set lowers itself into row kinds (:mod:`planner.limits.qp_rows`);
:meth:`RowPlan.from_limits` gathers the rows of each kind from every limit into one table, in
the row order the compiled tick expects (:class:`planner.control.layout.H`):

* the box: per axis the tightest order-1 and order-2 :class:`~planner.limits.qp_rows.AxisBox`
  bound and the :class:`~planner.limits.qp_rows.AxisDamper` travel (``inf`` where none);
* rows ``[0, nt)``: twist rows, :class:`~planner.limits.qp_rows.MarginBarriers` (state-dependent
  ``G_s``), then :class:`~planner.limits.qp_rows.TwistRows` (constant, or
  :class:`~planner.limits.qp_rows.ForceRows` rewritten every tick), in the limits' order, then
  the :class:`~planner.limits.pose_rows.PoseBarriers` of the platform's path bounds (sent to
  the compiled tick as constant twist rows with zero coefficients and no bounds, and written
  after it by :func:`planner.control.bounds.assemble`);
* rows ``[poly0, lin0)``: :class:`~planner.limits.qp_rows.ConstantRows`, rows that are equal
  across limits merged into one row with an order-1 and an order-2 bound (a foot's speed and
  acceleration polygons share their rows);
* rows ``[lin0, disk0)``: :class:`~planner.limits.qp_rows.LinearDampers`;
* rows ``[disk0, stop0)``: :class:`~planner.limits.qp_rows.RadialDampers`;
* rows ``[stop0, m)``: one stop-point row per margin barrier (labelled as its barrier), the
  barrier on the margin where the motors come to rest when they brake from the command
  (written every tick by :class:`planner.control.margin_guard.MarginGuard`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InvalidLimitsError
from ..limits import LimitSet, SingularityMargin
from ..limits.pose_rows import TABLE_COLUMNS, PoseBarriers
from ..limits.qp_rows import (
    AxisBox,
    AxisDamper,
    ConstantRows,
    ForceRows,
    LinearDampers,
    MarginBarriers,
    QPContext,
    QPRows,
    RadialDampers,
    TwistRows,
)
from .layout import F, H, I, S, TickLayout
from .qp import DenseQP
from .settings import BARRIER_CLOSURE_CAP, ControllerGains, TaskWeights

__all__ = ["ROW_BACKOFF", "RowPlan", "tick_layout"]

#: Relative back-off of the general rows sent to the solver.
ROW_BACKOFF = 1e-6


@dataclass(frozen=True)
class RowPlan:
    """The assembled row tables of one controller (module docstring); read-only after
    :meth:`from_limits`.

    Attributes
    ----------
    velocity, acceleration_dt
        Per axis the order-1 box bound (m/s) and the order-2 bound times ``dt`` (m/s).
    lower, upper, brake_acc
        Per axis the damper travel (m) and the braking deceleration (m/s^2).
    box_names
        Family names of the order-1 box, the order-2 box and the damper (label stems).
    twist_index, twist_coef, twist_lower, twist_upper, twist_bound
        Twist rows: the margin index (``-1``: constant row), the constant coefficients ``(nt,
        6)``, the constant bounds, and the barrier's margin bound.
    poly_rows, poly_speed, poly_acc_dt, poly_sources
        Constant tier-1 rows ``(np, n)``, their order-1 and order-2 (times ``dt``) bounds and per
        row the labels of the two bounds (``""`` where absent).
    lin_rows, lin_offset, lin_decel
        Linear dampers.
    disk_axes, disk_center, disk_radius, disk_decel
        Radial dampers.
    labels
        One label per general row, in row order.
    force_rows
        The twist rows the controller rewrites every tick: per
        :class:`~planner.limits.qp_rows.ForceRows` its first row in the twist block.
    bound_table
        The :class:`~planner.limits.pose_rows.PoseBarriers` tables of the platform's path
        bounds stacked, ``(k, 9)``: the last ``k`` twist rows (:attr:`bound`).
    """

    velocity: np.ndarray
    acceleration_dt: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    brake_acc: np.ndarray
    box_names: tuple[str, str, str]
    twist_index: np.ndarray
    twist_coef: np.ndarray
    twist_lower: np.ndarray
    twist_upper: np.ndarray
    twist_bound: np.ndarray
    poly_rows: np.ndarray
    poly_speed: np.ndarray
    poly_acc_dt: np.ndarray
    poly_sources: tuple[tuple[str, str], ...]
    lin_rows: np.ndarray
    lin_offset: np.ndarray
    lin_decel: np.ndarray
    disk_axes: np.ndarray
    disk_center: np.ndarray
    disk_radius: np.ndarray
    disk_decel: np.ndarray
    labels: tuple[str, ...]
    force_rows: tuple[tuple[int, ForceRows], ...] = ()
    bound_table: np.ndarray = field(default_factory=lambda: np.zeros((0, len(TABLE_COLUMNS))))

    # -- sizes and row ranges -------------------------------------------------------------------

    @property
    def n(self) -> int:
        return len(self.velocity)

    @property
    def n_twist(self) -> int:
        return len(self.twist_index)

    @property
    def bound(self) -> slice:
        """Rows of the platform's path bounds (the end of the twist block)."""
        return slice(self.n_twist - len(self.bound_table), self.n_twist)

    @property
    def poly(self) -> slice:
        """Rows of the constant tier-1 kind."""
        return slice(self.n_twist, self.n_twist + len(self.poly_rows))

    @property
    def lin(self) -> slice:
        return slice(self.poly.stop, self.poly.stop + len(self.lin_rows))

    @property
    def disk(self) -> slice:
        return slice(self.lin.stop, self.lin.stop + len(self.disk_axes))

    @property
    def n_stop(self) -> int:
        """Stop-point rows: one per margin barrier row."""
        return int(np.count_nonzero(self.twist_index >= 0))

    @property
    def stop(self) -> slice:
        """Rows of the stop-point kind (margin barriers at the braking rest point)."""
        return slice(self.disk.stop, self.disk.stop + self.n_stop)

    @property
    def m(self) -> int:
        return self.stop.stop

    def constant_rows(self) -> np.ndarray:
        """``(m, n)`` constant part of the rows (zero on the state-dependent ones)."""
        A = np.zeros((self.m, self.n))
        A[self.poly] = self.poly_rows
        A[self.lin] = self.lin_rows
        return A

    def pattern(self) -> np.ndarray:
        """``(m, n)`` structural pattern: twist and stop-point rows dense, constant rows their
        non-zeros, a radial damper its two axes."""
        pat = self.constant_rows() != 0
        pat[: self.n_twist] = True
        pat[self.stop] = True
        for r, (i, k) in zip(range(self.disk.start, self.disk.stop), self.disk_axes, strict=True):
            pat[r, [i, k]] = True
        return pat

    # -- tier 1 and the braking fallback --------------------------------------------------------

    def project_velocity(self, u: np.ndarray) -> np.ndarray:
        """``u`` clipped into the order-1 box, then scaled into the order-1 constant rows (the
        foot-speed polygons; both are symmetric about 0, so the scaling keeps the box)."""
        u = np.clip(u, -self.velocity, self.velocity)
        if len(self.poly_rows):
            r = np.abs(self.poly_rows @ u)
            with np.errstate(divide="ignore", invalid="ignore"):
                scale = np.where(r > self.poly_speed, self.poly_speed / r, 1.0)
            u = u * float(np.min(scale, initial=1.0))
        return u

    def tier1_ok(self, u: np.ndarray, u_prev: np.ndarray, tol: float) -> bool:
        """``u`` holds every tier-1 bound (boxes and constant rows) within ``tol``."""
        if np.any(np.abs(u) > self.velocity + tol):
            return False
        if np.any(np.abs(u - u_prev) > self.acceleration_dt + tol):
            return False
        if len(self.poly_rows):
            A = self.poly_rows
            if np.any(np.abs(A @ u) > self.poly_speed + tol):
                return False
            if np.any(np.abs(A @ (u - u_prev)) > self.poly_acc_dt + tol):
                return False
        return True

    def braking_command(
        self, u_prev: np.ndarray, dt: float, lo: np.ndarray, hi: np.ndarray, tol: float = 1e-9
    ) -> np.ndarray:
        """Every axis brakes toward zero at the deceleration the dampers assume, then the box.

        ``u_j = sign(u_prev,j) max(|u_prev,j| - a_j dt, 0)`` with ``a_j`` the braking
        deceleration (:attr:`brake_acc`: both axes of a foot at once fit its acceleration
        polygon; shrinking each component keeps the velocity box and the symmetric speed
        polygon). Clipped into the box ``[lo, hi]`` (dampers) when that keeps every tier-1
        bound (:meth:`tier1_ok`).
        """
        u = np.sign(u_prev) * np.maximum(np.abs(u_prev) - self.brake_acc * dt, 0.0)
        clipped = np.clip(u, lo, hi)
        return clipped if self.tier1_ok(clipped, u_prev, tol) else u

    # -- lowering -------------------------------------------------------------------------------

    @classmethod
    def from_limits(cls, limits: LimitSet, ctx: QPContext) -> RowPlan:
        """Gather every limit's :meth:`~planner.limits.Limit.qp_rows` into the tables."""
        rows: list[QPRows] = [r for item in limits for r in item.qp_rows(ctx)]
        n, dt = ctx.n, ctx.dt
        inf = np.full(n, np.inf)
        velocity, acc_dt = inf.copy(), inf.copy()
        lower, upper = -inf, inf.copy()
        names = ["velocity", "acceleration", "travel"]
        barriers: list[MarginBarriers] = []
        twists: list[TwistRows] = []
        poly: dict[bytes, list] = {}
        lins: list[LinearDampers] = []
        disks: list[RadialDampers] = []
        poses: list[PoseBarriers] = []
        for r in rows:
            if isinstance(r, AxisBox):
                if r.order == 1:
                    velocity = np.minimum(velocity, r.bound)
                    names[0] = r.name
                elif r.order == 2:
                    acc_dt = np.minimum(acc_dt, r.bound * dt)
                    names[1] = r.name
                else:
                    raise InvalidLimitsError(r.name, f"box of order {r.order}: only 1 and 2")
            elif isinstance(r, AxisDamper):
                lower, upper = np.maximum(lower, r.lower), np.minimum(upper, r.upper)
                names[2] = r.name
            elif isinstance(r, MarginBarriers):
                barriers.append(r)
            elif isinstance(r, TwistRows):
                twists.append(r)
            elif isinstance(r, PoseBarriers):
                poses.append(r)
            elif isinstance(r, ConstantRows):
                if r.order not in (1, 2):
                    raise InvalidLimitsError(r.labels[0], f"rows of order {r.order}: only 1, 2")
                for k in range(len(r.rows)):
                    # [row, order-1 bound, order-2 bound times dt, order-1 label, order-2 label]
                    entry = poly.setdefault(
                        np.ascontiguousarray(r.rows[k]).tobytes(),
                        [r.rows[k], np.inf, np.inf, "", ""],
                    )
                    o = r.order
                    bound = r.bound[k] * (dt if o == 2 else 1.0)
                    if bound < entry[o]:
                        entry[o] = bound
                        entry[2 + o] = r.labels[k]
            elif isinstance(r, LinearDampers):
                lins.append(r)
            elif isinstance(r, RadialDampers):
                disks.append(r)
            else:
                raise InvalidLimitsError("qp_rows", f"unknown row kind {type(r).__name__}")
        p = list(poly.values())
        labels = [lab for b in barriers for lab in b.labels]
        labels += [lab for t in twists for lab in t.labels]
        labels += [lab for b in poses for lab in b.labels]
        labels += [e[3] or e[4] for e in p]
        labels += [lab for d in lins for lab in d.labels]
        labels += [lab for d in disks for lab in d.labels]
        labels += [lab for b in barriers for lab in b.labels]  # the stop-point rows
        nb, nc = sum(len(b.index) for b in barriers), sum(len(t.labels) for t in twists)
        npose = sum(len(b.labels) for b in poses)
        starts = nb + np.cumsum([0] + [len(t.labels) for t in twists])
        force_rows = tuple(
            (int(starts[i]), t) for i, t in enumerate(twists) if isinstance(t, ForceRows)
        )

        def cat(parts: list[np.ndarray], shape: tuple[int, ...], dtype: type = float) -> np.ndarray:
            return np.concatenate([np.asarray(x, dtype=dtype).reshape(-1, *shape) for x in parts])

        empty = [np.zeros(0)]
        return cls(
            velocity=velocity,
            acceleration_dt=acc_dt,
            lower=lower,
            upper=upper,
            brake_acc=ctx.brake_acc,
            box_names=(names[0], names[1], names[2]),
            twist_index=np.concatenate(
                [np.asarray(b.index, dtype=np.int64) for b in barriers] + [np.full(nc + npose, -1)]
            ).astype(np.int64),
            twist_coef=np.vstack(
                [np.zeros((nb, 6))] + [t.coefficients for t in twists] + [np.zeros((npose, 6))]
            ),
            twist_lower=np.concatenate(
                [np.full(nb, -np.inf)] + [t.lower for t in twists] + [np.full(npose, -np.inf)]
            ),
            twist_upper=np.concatenate(
                [np.full(nb, np.inf)] + [t.upper for t in twists] + [np.full(npose, np.inf)]
            ),
            twist_bound=np.concatenate([b.bound for b in barriers] + [np.zeros(nc + npose)]),
            poly_rows=np.array([e[0] for e in p], dtype=float).reshape(-1, n),
            poly_speed=np.array([e[1] for e in p], dtype=float),
            poly_acc_dt=np.array([e[2] for e in p], dtype=float),
            poly_sources=tuple((e[3], e[4]) for e in p),
            lin_rows=cat([d.rows for d in lins] or [np.zeros((0, n))], (n,)),
            lin_offset=cat([d.offset for d in lins] or empty, ()),
            lin_decel=cat([d.decel for d in lins] or empty, ()),
            disk_axes=cat([d.axes for d in disks] or [np.zeros((0, 2))], (2,), np.int64),
            disk_center=cat([d.center for d in disks] or [np.zeros((0, 2))], (2,)),
            disk_radius=cat([d.radius for d in disks] or empty, ()),
            disk_decel=cat([d.decel for d in disks] or empty, ()),
            labels=tuple(labels),
            force_rows=force_rows,
            bound_table=np.vstack([np.zeros((0, len(TABLE_COLUMNS)))] + [b.table for b in poses]),
        )


def tick_layout(
    rows: RowPlan,
    qp: DenseQP,
    gains: ControllerGains,
    weights: TaskWeights,
    margin: SingularityMargin | None,
    n_limbs: int,
    dt: float,
    motor_lag: float,
    gamma: float,
    tolerance: float,
) -> TickLayout:
    """Preallocate everything a tick touches (:mod:`planner.control.layout`) and write the
    constants: the row tables, the gains and weights, and the scalars."""
    n, nb, m = rows.n, n_limbs + 1, rows.m
    nt, n_poly = rows.n_twist, len(rows.poly_rows)
    ne, nd, ns = len(rows.lin_rows), len(rows.disk_axes), rows.n_stop
    sizes = {
        F.VELOCITY: n, F.ADT: n, F.BRAKE: n, F.LOWER: n, F.UPPER: n, F.K: 6, F.W: 6,
        F.M_MIN: nb, F.TWIST_C: 6 * nt, F.TWIST_LO: nt, F.TWIST_HI: nt, F.TWIST_MMIN: nt,
        F.A_CONST: m * n, F.POLY_SPEED: n_poly, F.POLY_ACC: n_poly, F.LIN_B: ne, F.LIN_A: ne,
        F.DISK_C: 2 * nd, F.DISK_R: nd, F.DISK_A: nd, F.SCALARS: len(S), F.U_PREV: n,
        F.V_EST: n, F.Q_REF: n, F.X: n, F.SRC: 6 * n, F.POLY_SRC: 4 * n_poly, F.ERR: 6,
        F.XD: 6, F.MARGINS: nb, F.M: 6 * n, F.TRUE_L: m, F.TRUE_U: m, F.XS: n, F.TWIST: 6,
        F.RESIDUAL: 6, F.LU: 48, F.CURV: nt, F.CLOSE: nt, F.STOP_CURV: ns, F.STOP_LIN: ns,
        F.STOP_GOAL: ns, F.STOP_SCREEN: n + 2,
    }  # fmt: skip
    header = {
        H.N: n, H.NB: nb, H.M: m, H.NT: nt, H.POLY0: rows.poly.start, H.LIN0: rows.lin.start,
        H.DISK0: rows.disk.start, H.STOP0: rows.stop.start,
    }  # fmt: skip
    tables = {I.TWIST_SRC: rows.twist_index, I.DISK_AXES: rows.disk_axes}
    lay = TickLayout.build(sizes, header, qp.offsets, tables)
    w, g = weights, gains
    inv = 0.0 if margin is None else margin.inverse
    fwd = 0.0 if margin is None else margin.forward
    constants = {
        F.VELOCITY: rows.velocity, F.ADT: rows.acceleration_dt, F.BRAKE: rows.brake_acc,
        F.LOWER: rows.lower, F.UPPER: rows.upper,
        F.K: [g.orientation] * 3 + [g.position] * 3,
        F.W: [w.orientation] * 3 + [w.position] * 3,
        F.M_MIN: [inv] * n_limbs + [fwd],
        F.TWIST_C: rows.twist_coef, F.TWIST_LO: rows.twist_lower,
        F.TWIST_HI: rows.twist_upper, F.TWIST_MMIN: rows.twist_bound,
        F.A_CONST: rows.constant_rows(), F.POLY_SPEED: rows.poly_speed,
        F.POLY_ACC: rows.poly_acc_dt, F.LIN_B: rows.lin_offset, F.LIN_A: rows.lin_decel,
        F.DISK_C: rows.disk_center, F.DISK_R: rows.disk_radius, F.DISK_A: rows.disk_decel,
    }  # fmt: skip
    for seg, value in constants.items():
        lay.view(seg)[:] = np.asarray(value, dtype=float).reshape(-1)
    scalars = {
        S.GAMMA: gamma, S.DT: dt, S.W_POST: w.posture, S.K_POST: g.posture,
        S.W_DAMP: w.damping, S.W_MARGIN: w.margin, S.BACKOFF: ROW_BACKOFF, S.LAG: motor_lag,
        S.LAG_ALPHA: math.exp(-dt / motor_lag) if motor_lag > 0 else 0.0, S.TOLERANCE: tolerance,
        S.ADAPTIVE: 1.0 if g.barrier is None else 0.0, S.BARRIER_BRAKE: g.barrier_braking,
        S.CLOSURE_CAP: BARRIER_CLOSURE_CAP,
    }  # fmt: skip
    lay.view(F.SCALARS)[:] = [scalars[s] for s in S]
    lay.view(F.STOP_SCREEN)[0] = -np.inf  # no stop point predicted yet
    return lay
