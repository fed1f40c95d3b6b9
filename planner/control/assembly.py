"""From a :class:`~planner.limits.LimitSet` to the controller's row tables.

Every limit of the set lowers itself into row kinds (:mod:`planner.limits.qp_rows`);
:meth:`RowPlan.from_limits` gathers the rows of each kind from every limit into one table, in
the row order the compiled tick expects (:class:`planner.control.layout.H`):

* the box: per axis the tightest order-1 and order-2 :class:`~planner.limits.qp_rows.AxisBox`
  bound and the :class:`~planner.limits.qp_rows.AxisDamper` travel (``inf`` where none);
* rows ``[0, nt)``: twist rows, :class:`~planner.limits.qp_rows.MarginBarriers` (state-dependent
  ``G_s``) then :class:`~planner.limits.qp_rows.TwistRows` (constant), in the limits' order;
* rows ``[poly0, lin0)``: :class:`~planner.limits.qp_rows.ConstantRows`, rows that are equal
  across limits merged into one row with an order-1 and an order-2 bound (a foot's speed and
  acceleration polygons share their rows);
* rows ``[lin0, disk0)``: :class:`~planner.limits.qp_rows.LinearDampers`;
* rows ``[disk0, m)``: :class:`~planner.limits.qp_rows.RadialDampers`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InvalidLimitsError
from ..limits import LimitSet
from ..limits.qp_rows import (
    AxisBox,
    AxisDamper,
    ConstantRows,
    LinearDampers,
    MarginBarriers,
    QPContext,
    QPRows,
    RadialDampers,
    TwistRows,
)

__all__ = ["RowPlan"]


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

    # -- sizes and row ranges -------------------------------------------------------------------

    @property
    def n(self) -> int:
        return len(self.velocity)

    @property
    def n_twist(self) -> int:
        return len(self.twist_index)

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
    def m(self) -> int:
        return self.disk.stop

    def constant_rows(self) -> np.ndarray:
        """``(m, n)`` constant part of the rows (zero on the state-dependent ones)."""
        A = np.zeros((self.m, self.n))
        A[self.poly] = self.poly_rows
        A[self.lin] = self.lin_rows
        return A

    def pattern(self) -> np.ndarray:
        """``(m, n)`` structural pattern: twist rows dense, constant rows their non-zeros, a
        radial damper its two axes."""
        pat = self.constant_rows() != 0
        pat[: self.n_twist] = True
        for r, (i, k) in zip(range(self.disk.start, self.disk.stop), self.disk_axes, strict=True):
            pat[r, [i, k]] = True
        return pat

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
        labels += [e[3] or e[4] for e in p]
        labels += [lab for d in lins for lab in d.labels]
        labels += [lab for d in disks for lab in d.labels]
        nb, nc = sum(len(b.index) for b in barriers), sum(len(t.labels) for t in twists)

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
                [np.asarray(b.index, dtype=np.int64) for b in barriers] + [np.full(nc, -1)]
            ).astype(np.int64),
            twist_coef=np.vstack([np.zeros((nb, 6))] + [t.coefficients for t in twists]),
            twist_lower=np.concatenate([np.full(nb, -np.inf)] + [t.lower for t in twists]),
            twist_upper=np.concatenate([np.full(nb, np.inf)] + [t.upper for t in twists]),
            twist_bound=np.concatenate([b.bound for b in barriers] + [np.zeros(nc)]),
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
        )
