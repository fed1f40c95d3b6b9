"""The robot's own rows in the free-path NLP, as limits: limb reach and the motion manifold.

They are not user limits but conditions for the knots to be poses of the robot at all; as
:class:`~planner.limits.Limit` objects they get labels, a between-knot check, knot rows and a
tightening rule like every user limit, and the planner adds them to its
:class:`~planner.limits.LimitSet` (``extra``):

* :class:`Reach` (``reach[i]``): the inverse kinematics' square-root argument of every limb
  (:class:`~screwkin.manipulators.base.LimbReach`) stays above ``margin``
  (:attr:`~planner.trajopt.problem.PlanOptions.reach_margin`), so the knots never ask for a pose a
  limb cannot reach and the IK stays smooth between them.
* :class:`ManifoldConstraint` (``constraint[i]``): a lower-mobility robot
  (:class:`~screwkin.manipulators.base.LowerMobility`) has its constraint residuals ``c(pose) =
  0`` at every knot; its sampled excess is ``|c_i|`` in units of :data:`CONSTRAINT_SCALE`.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from screwkin.manipulators.base import LimbReach, LowerMobility
from screwkin.pose import Pose, exp_so3

from ..limits import Limit, Violation, label
from ..limits.nlp_rows import KnotContext, KnotRows

__all__ = [
    "CONSTRAINT_SCALE",
    "REACH_SCALE",
    "ManifoldConstraint",
    "Reach",
    "model_rows",
    "project_to_manifold",
]

#: Constraint residual (m) that a relative excess of 1 stands for: a check tolerance of
#: ``1e-3`` is then 1 nm.
CONSTRAINT_SCALE = 1e-6
#: Reach-argument scale of the relative excess when the margin is zero.
REACH_SCALE = 1e-3


@dataclass(frozen=True, eq=False)
class Reach(Limit):
    """Every limb's reach argument ``>= margin`` (dimensionless; relative excess
    ``(margin - arg) / scale`` with ``scale = margin`` or :data:`REACH_SCALE` for ``0``)."""

    margin: float
    name: ClassVar[str] = "reach"
    requires: ClassVar[tuple[type, ...]] = (LimbReach,)

    @property
    def scale(self) -> float:
        """The reach argument that a relative excess of 1 stands for."""
        return self.margin if self.margin > 0 else REACH_SCALE

    def labels(self, model: Any) -> tuple[str, ...]:
        return tuple(label(self.name, i) for i in range(model.n_limbs))

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        a = np.asarray(model.reach_arguments(sample.poses), dtype=float)
        return {
            label(self.name, i): (self.margin - a[:, i]) / self.scale for i in range(a.shape[1])
        }

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``arg_i >= margin`` at the free knots, tightened like a margin."""
        expr = ctx.at(ctx.reach, "free")
        labels = self.labels(ctx.model)
        return [
            KnotRows(self.name, labels, expr, "free", self.margin, np.inf, "margin", self.scale)
        ]


@dataclass(frozen=True, eq=False)
class ManifoldConstraint(Limit):
    """``c_i(pose) = 0``: the knots stay on a lower-mobility robot's motion manifold."""

    name: ClassVar[str] = "constraint"
    requires: ClassVar[tuple[type, ...]] = (LowerMobility,)

    def labels(self, model: Any) -> tuple[str, ...]:
        return tuple(label(self.name, i) for i in range(6 - int(model.n_dof)))

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        c = np.abs(np.asarray(model.constraint_residuals(sample.poses), dtype=float))
        return {label(self.name, i): c[:, i] / CONSTRAINT_SCALE for i in range(c.shape[1])}

    def pose_violations(self, model: Any, pose: Any, q: np.ndarray) -> list[Violation]:
        c = np.asarray(model.constraint_residuals(pose), dtype=float).reshape(-1)
        return [
            Violation(
                label(self.name, i),
                float(abs(v) / CONSTRAINT_SCALE),
                f"constraint {i} of {type(model).__name__} misses by {abs(v):.3g} m (the pose "
                "is off the motion manifold; build it with the model's complete_pose)",
            )
            for i, v in enumerate(c)
            if abs(v) > 1e-9
        ]

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``c_i = 0`` at the free knots (the fixed poses are checked on the manifold)."""
        expr = ctx.at(ctx.constraint, "free")
        return [KnotRows(self.name, self.labels(ctx.model), expr, "free", 0.0, 0.0, "none")]


def _manifold_function(model: LowerMobility) -> ca.Function:
    """``(c, J_c, cddot)`` of one pose, twist and twist rate (CasADi, cached per model).

    ``J_c = dc/dxi`` for the left increment ``(p, R) -> (p + v, exp([omega]x) R)`` of
    ``xi = [omega; v]``, so ``cdot = J_c xi``; ``cddot = J_c xi_dot + (dJ_c/dt) xi`` along the
    motion (a forward-mode directional derivative, as for the knot accelerations).
    """
    hit = _MANIFOLD.get(model)
    if hit is not None:
        return hit
    p = ca.SX.sym("p", 3)
    R = ca.SX.sym("R", 3, 3)
    xi = ca.SX.sym("xi", 6)
    xi_dot = ca.SX.sym("xi_dot", 6)
    d = ca.SX.sym("d", 6)
    moved = Pose(p + d[3:6], ca.mtimes(exp_so3(d[0:3]), R))
    J = ca.substitute(ca.jacobian(model.constraint_residuals(moved), d), d, ca.DM.zeros(6))
    c = model.constraint_residuals(Pose(p, R))
    cdot = ca.mtimes(J, xi)
    state = ca.vertcat(p, ca.vec(R), xi)
    rate = ca.vertcat(xi[3:6], ca.vec(ca.mtimes(ca.skew(xi[0:3]), R)), xi_dot)
    cddot = ca.jtimes(cdot, state, rate)
    fn = ca.Function("manifold", [p, R, xi, xi_dot], [c, J, cddot])
    _MANIFOLD[model] = fn
    return fn


_MANIFOLD: weakref.WeakKeyDictionary[Any, ca.Function] = weakref.WeakKeyDictionary()


def project_to_manifold(
    model: LowerMobility,
    poses: Pose,
    twists: np.ndarray,
    rates: np.ndarray,
    fixed: np.ndarray,
    iterations: int = 4,
) -> tuple[Pose, np.ndarray, np.ndarray]:
    """Knots moved onto the motion manifold to second order.

    Per knot (poses of the ``fixed`` knots are kept, they are feasible already): Gauss-Newton
    steps ``xi = -J_c^+ c`` of the pose (minimum-norm left increments, ``J_c^+`` the
    pseudo-inverse), then the twist's minimum-norm correction to ``J_c xi = 0`` and the twist
    rate's to ``cddot = 0`` (affine in the twist rate with the matrix ``J_c``). The Hermite
    segments through such knots leave the manifold only by their interpolation error
    (``c``, ``cdot`` and ``cddot`` vanish at both ends).
    """
    fn = _manifold_function(model)
    p = np.array(poses.position, dtype=float)
    R = np.array(poses.rotation, dtype=float)
    tw = np.array(twists, dtype=float)
    ra = np.array(rates, dtype=float)
    for k in range(len(p)):
        for _ in range(0 if fixed[k] else iterations):
            c, J, _ = (np.asarray(v) for v in fn(p[k], R[k], tw[k], ra[k]))
            step = -np.linalg.lstsq(J, c.reshape(-1), rcond=None)[0]
            p[k] = p[k] + step[3:6]
            R[k] = exp_so3(step[0:3]) @ R[k]
        _, J, _ = (np.asarray(v) for v in fn(p[k], R[k], tw[k], ra[k]))
        tw[k] -= np.linalg.lstsq(J, J @ tw[k], rcond=None)[0]
        _, J, cdd = (np.asarray(v) for v in fn(p[k], R[k], tw[k], ra[k]))
        ra[k] -= np.linalg.lstsq(J, cdd.reshape(-1), rcond=None)[0]
    U, _, Vt = np.linalg.svd(R)
    return Pose(p, U @ Vt), tw, ra


def model_rows(model: Any, reach_margin: float) -> tuple[Limit, ...]:
    """The model's own limits for the planner: :class:`Reach` and/or
    :class:`ManifoldConstraint`, as its capabilities say."""
    out: list[Limit] = []
    if isinstance(model, LimbReach):
        out.append(Reach(float(reach_margin)))
    if isinstance(model, LowerMobility):
        out.append(ManifoldConstraint())
    return tuple(out)
