"""The vocabulary of the free-path planner's NLP rows: what a limit sees at the knots, what it
gives back.

:meth:`planner.limits.Limit.knot_rows` receives a :class:`KnotContext` (symbolic per-knot outputs
of the robot's knot function over the whole grid, plus the decision variables the rows may use)
and returns :class:`KnotRows` records: one block of constraint rows ``lower <= g <= upper`` per
record, evaluated at a set of knots (:data:`KnotSet`), with the rule by which the planner
tightens its bounds where the between-knot check finds the limit broken (:data:`Tightening`).

Tightening
----------
The planner keeps per row a factor ``s in (0, 1]`` (``1`` nominal); each round where the check
finds the limit broken by the relative excess ``e`` on an interval divides the factor of the
interval's knots by ``1 + e + tolerance``. The record's rule turns ``s`` into bounds:

==========  ==========================================  ==================================
rule        bounds (``p`` = :attr:`KnotRows.scale`)      used by
==========  ==========================================  ==================================
``none``    unchanged                                   equalities (constraint residuals)
``scale``   ``s lower, s upper``                        ``|x| <= b`` rates
``square``  ``s^2 upper`` (rows of squared norms)       foot and platform speeds, disks
``angle``   ``lower = cos(s p)`` (rows of cosines)      tilt, spherical cone
``margin``  ``lower + p (1/s - 1)``                     margins, reach
``offset``  ``lower + (1 - s) p, upper - (1 - s) p``    travel, height, polygon edges
==========  ==========================================  ==================================

so that to first order the bound moves inwards by the excess in the limit's own normalisation
(:meth:`planner.limits.Limit.excess`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np
import numpy.typing as npt

__all__ = [
    "KNOT_SETS",
    "TIGHTENINGS",
    "KnotContext",
    "KnotRows",
    "KnotSet",
    "Tightening",
    "collect_rows",
    "pair_norms2",
    "signature",
]

#: Where a block of rows is evaluated: the knots that are not fixed poses (``free``), every
#: knot but the first and the last (``moving``, where the twist is free), every knot
#: (``every``), or every interval ``k -> k + 1`` (``interval``).
KnotSet = Literal["free", "moving", "every", "interval"]
KNOT_SETS: tuple[KnotSet, ...] = ("free", "moving", "every", "interval")

#: How the bounds of a block of rows tighten (module docstring).
Tightening = Literal["none", "scale", "square", "angle", "margin", "offset"]
TIGHTENINGS: tuple[Tightening, ...] = ("none", "scale", "square", "angle", "margin", "offset")


@dataclass(frozen=True)
class KnotContext:
    """Symbolic quantities at every knot of one grid (CasADi SX, one column per knot).

    The knot outputs are those of the model's knot function
    (:mod:`planner.trajopt.knot_kinematics`); empty (0 rows) when the model lacks the capability.

    Attributes
    ----------
    model
        The robot model.
    n_knots
        Number of knots ``N``.
    knots
        Per :data:`KnotSet` the knot indices (``interval``: the interval indices).
    q, qdot, qddot
        Motor coordinates and their rates, ``n_motors x N`` (m, m/s, m/s^2).
    inverse_margins, forward_margin
        ``n_limbs x N`` and ``1 x N`` (dimensionless).
    reach
        IK square-root arguments (:class:`~screwkin.manipulators.base.LimbReach`), ``r x N``.
    limb_cos
        Limb/base-normal cosines (:class:`~screwkin.manipulators.base.SphericalJointCones`).
    constraint
        Constraint residuals of a lower-mobility model
        (:class:`~screwkin.manipulators.base.LowerMobility`), m, ``c x N``.
    Rzz
        Cosine of the platform tilt, ``1 x N``.
    position, twist, twist_rate
        Decision variables: ``3 x N`` (m), ``6 x N`` (``[omega; v_P]``), ``6 x N``.
    h
        Interval durations, ``1 x (N - 1)``, s.
    mu
        The margin levels ``(mu_inv, mu_fwd)`` (decision variables, ``2 x 1``).
    force
        Motor forces of each knot's motion, N, ``n_motors x N``: the inverse dynamics of the
        problem's :class:`~planner.limits.force.Dynamics` at the knot's pose, twist and twist
        rate; empty (0 rows) when the problem has no force limit.
    """

    model: Any
    n_knots: int
    knots: dict[str, np.ndarray]
    q: Any
    qdot: Any
    qddot: Any
    inverse_margins: Any
    forward_margin: Any
    reach: Any
    limb_cos: Any
    constraint: Any
    Rzz: Any
    position: Any
    twist: Any
    twist_rate: Any
    h: Any
    mu: Any
    force: Any

    def at(self, expr: Any, where: KnotSet) -> Any:
        """The columns of ``expr`` (one per knot) at the knots of ``where``."""
        if where == "interval":
            raise ValueError("interval rows are built from differences, not knot columns")
        return expr[:, [int(k) for k in self.knots[where]]]


@dataclass(frozen=True, eq=False)
class KnotRows:
    """One block of NLP rows ``lower <= expr <= upper`` of one limit.

    Attributes
    ----------
    stem
        The limit's family name (the label stem).
    labels
        Per component (row of ``expr``) its label, e.g. ``"acceleration[2]"``; a label may
        repeat (the edges of one foot polygon).
    expr
        CasADi SX, ``len(labels) x len(ctx.knots[where])``: the rows' values per knot.
    where
        The :data:`KnotSet` of the columns.
    lower, upper
        Nominal bounds per component (a number or ``(len(labels),)``; stored as arrays);
        ``+-inf`` where one-sided.
    tightening
        The :data:`Tightening` rule.
    scale
        Per component the rule's parameter (angle, margin or offset length), or zeros.
    key
        Hashable structural key: everything besides the bounds that fixes ``expr`` (the NLP
        cache is shared by problems of equal keys; the bounds enter through ``lbg``/``ubg``).
    """

    stem: str
    labels: tuple[str, ...]
    expr: Any
    where: KnotSet
    lower: npt.ArrayLike
    upper: npt.ArrayLike
    tightening: Tightening = "scale"
    scale: npt.ArrayLike = 0.0
    key: tuple = ()

    def __post_init__(self) -> None:
        n = len(self.labels)
        if self.where not in KNOT_SETS:
            raise ValueError(f"where must be one of {KNOT_SETS}, got {self.where!r}")
        if self.tightening not in TIGHTENINGS:
            raise ValueError(f"tightening must be one of {TIGHTENINGS}, got {self.tightening!r}")
        set_ = object.__setattr__
        set_(self, "lower", np.broadcast_to(np.asarray(self.lower, float), (n,)).copy())
        set_(self, "upper", np.broadcast_to(np.asarray(self.upper, float), (n,)).copy())
        set_(self, "scale", np.broadcast_to(np.asarray(self.scale, float), (n,)).copy())
        if int(self.expr.shape[0]) != n:
            raise ValueError(f"{self.stem}: expr has {self.expr.shape[0]} rows, labels {n}")

    @property
    def size(self) -> int:
        """Rows per knot."""
        return len(self.labels)

    @property
    def structure(self) -> tuple:
        """The structural signature of the block (stem, knots, size, rule, key)."""
        return (self.stem, self.labels, self.where, self.tightening, self.key)

    def bounds(self, s: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Bounds ``(lo, hi)`` for the per-row factors ``s`` (``(occurrences, size)``, or
        ``None`` for nominal bounds of shape ``(size,)``), by the tightening rule."""
        lo, hi = np.array(self.lower, float), np.array(self.upper, float)
        if s is None:
            return lo, hi
        s = np.asarray(s, float)
        lo, hi = np.broadcast_to(lo, s.shape).copy(), np.broadcast_to(hi, s.shape).copy()
        rule, d = self.tightening, np.asarray(self.scale, float)
        if rule == "scale":
            return lo * s, hi * s
        if rule == "square":
            return lo, hi * s**2
        if rule == "angle":
            return np.cos(np.minimum(s * d, np.pi)), hi
        if rule == "margin":
            return lo + d * (1 / s - 1), hi
        if rule == "offset":
            return lo + (1 - s) * d, hi - (1 - s) * d
        return lo, hi


def pair_norms2(v: Any) -> Any:
    """Squared norms of consecutive row pairs ``(v_0, v_1), (v_2, v_3), ...`` (per column)."""
    return ca.vertcat(*[v[2 * i, :] ** 2 + v[2 * i + 1, :] ** 2 for i in range(v.shape[0] // 2)])


def collect_rows(limits: Iterable[Any], ctx: KnotContext) -> list[KnotRows]:
    """Every limit's :meth:`~planner.limits.Limit.knot_rows` at ``ctx``, in order."""
    return [r for item in limits for r in item.knot_rows(ctx)]


def signature(rows: Sequence[KnotRows]) -> tuple:
    """The structural signature of a list of row blocks (part of the NLP cache key)."""
    return tuple(r.structure for r in rows)
