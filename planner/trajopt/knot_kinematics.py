"""Motor coordinates, rates and margins at one knot of platform state, as CasADi expressions.

At a knot the platform is at pose ``(p, R)`` with twist ``xi = [omega; v_P]`` and twist rate
``xi_dot``. The quantities the trajectory optimiser constrains there are

.. math::

    q = \\mathrm{IK}(p, R), \\qquad
    \\dot q = J_q^{-1} J_x\\, \\xi \\quad(\\text{a linear solve, } J_q \\text{ is diagonal for
    Tsai-Tahmasebi}),

    \\ddot q = \\frac{d}{dt}\\bigl(J_q^{-1} J_x\\bigr)\\xi + J_q^{-1} J_x \\dot\\xi
             = D_{(\\dot p, \\dot R, \\dot\\xi)}\\, \\dot q ,
    \\qquad \\dot p = v_P,\\ \\dot R = [\\omega]_\\times R ,

the exact (analytic) time derivative of the motor velocity along the motion, computed as a
forward-mode directional derivative (``casadi.jtimes``) of the expression of ``qdot`` in
``(p, vec R, xi)``. No matrix is inverted symbolically: a structurally diagonal ``J_q`` (the
Tsai-Tahmasebi robot) is divided elementwise, any other one solved.

Besides the model's margins (every per-limb inverse margin and the forward margin) the knot
function returns what the model's capability protocols offer
(:mod:`screwkin.manipulators.base`): the arguments of the inverse kinematics' square roots
(``LimbReach``; for Tsai-Tahmasebi ``cos^2(phi_i) = 1 - B_iz^2 / (L_i^2 |z x s6_i|^2)``, the limb
reaches iff it is non-negative, so the optimiser keeps it above a margin), the cosine between each
limb and the base normal (``SphericalJointCones``, the spherical joint's cone) and the constraint
residuals ``c(pose)`` of a lower-mobility robot (``LowerMobility``, zero on its motion manifold).
Which of them the NLP uses is the limits' choice (:meth:`planner.limits.Limit.knot_rows`).
With the motor force limits' :class:`~planner.limits.force.Dynamics` the knot function also
returns the motor forces of the knot's motion (the inverse dynamics, with ``J_F`` solved
symbolically); it is built once per model class and payload, and the problems without forces
keep the function without them.

The outputs' common subexpressions (the limb geometry, which every model method recomputes)
are merged (``casadi.cse``), and the knot's Jacobian and the Hessian of any weighted sum of its
outputs are generated as SX Functions of one knot (see :mod:`planner.trajopt.transcription`,
which maps them over the knots).

The geometry is an input of those Functions, not a constant in them: a model with the
:class:`~screwkin.manipulators.base.GeometryParameters` capability gives its design as a flat
vector ``g`` and a twin of itself built on a symbolic ``g``, so the Functions (and the C code
compiled from them, :mod:`planner.trajopt._compiled`) are generated once per model class and
serve every design of it; each design only feeds its numeric ``g``. Any other model bakes its
geometry in (an empty ``g``) and gets its own Functions.
"""

from __future__ import annotations

import contextlib
import weakref
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from screwkin.manipulators.base import (
    GeometryParameters,
    LimbReach,
    LowerMobility,
    ParallelManipulator,
    SphericalJointCones,
)
from screwkin.pose import Pose, exp_so3

from ..limits.force import Dynamics

__all__ = ["OUTPUTS", "KnotFunction", "knot_function", "knot_outputs"]

#: The knot function's outputs, in order (:class:`KnotFunction`).
OUTPUTS = (
    "q",
    "qdot",
    "qddot",
    "inverse_margins",
    "forward_margin",
    "reach",
    "limb_cos",
    "constraint",
    "Rzz",
    "force",
)


@dataclass(frozen=True)
class KnotFunction:
    """The knot Functions of one model and the sizes of their outputs.

    ``function(x 18x1, R_ref 3x3) -> (q, qdot, qddot, inverse_margins, forward_margin, reach,
    limb_cos, constraint, R_zz, force)`` (:data:`OUTPUTS`) with the knot state
    ``x = [p; r; xi; xi_dot]`` and the pose ``(p, exp([r]x) R_ref)``, for this model's geometry;
    ``reach``, ``limb_cos`` and ``constraint`` are empty (0x1) for models without the capability
    (:class:`~screwkin.manipulators.base.LimbReach`,
    :class:`~screwkin.manipulators.base.SphericalJointCones`,
    :class:`~screwkin.manipulators.base.LowerMobility`); ``R_zz`` is the cosine of the tilt;
    ``force`` the motor forces of the knot's motion (the inverse dynamics of
    :class:`~planner.limits.force.Dynamics`), empty for a knot function without dynamics.

    ``stacked(x, R_ref, g) -> o`` returns the same outputs stacked into one column ``o``
    (``n_out`` rows, in the order above), ``jacobian(x, R_ref, g) -> do/dx`` (``n_out x 18``,
    sparse) and ``hessian(x, R_ref, w, g) -> triu(d^2 (w . o) / dx^2)`` (``18 x 18``, upper
    triangle) its derivatives, for the geometry vector ``g`` (give :attr:`geometry`). These three
    are shared by every design of the model class.
    """

    function: ca.Function
    n_motors: int
    n_limbs: int
    n_reach: int
    sizes: tuple[int, ...]
    stacked: ca.Function
    jacobian: ca.Function
    hessian: ca.Function
    geometry: np.ndarray

    @property
    def n_out(self) -> int:
        """Rows of the stacked output ``o``."""
        return int(self.stacked.size1_out(0))

    @property
    def geometry_dm(self) -> ca.DM:
        """:attr:`geometry` as a CasADi column (``0 x 1`` when the geometry is baked in)."""
        return _column(self.geometry)


def _column(v: np.ndarray) -> ca.DM:
    """``v`` as a CasADi column, ``0 x 1`` when empty."""
    return ca.DM(v.reshape(-1, 1)) if v.size else ca.DM(0, 1)


@dataclass(frozen=True)
class _Shared:
    """The geometry-parameterised part of :class:`KnotFunction`."""

    n_motors: int
    n_limbs: int
    n_reach: int
    sizes: tuple[int, ...]
    function: ca.Function
    stacked: ca.Function
    jacobian: ca.Function
    hessian: ca.Function


#: Per model, per dynamics key (``None``: without forces) its knot function.
_CACHE: weakref.WeakKeyDictionary[ParallelManipulator, dict[tuple | None, KnotFunction]] = (
    weakref.WeakKeyDictionary()
)
#: Shared Functions per ``(model class, geometry size, dynamics key)``.
_SHARED: dict[tuple[type, int, tuple | None], _Shared] = {}


def _reach_and_cone(model: ParallelManipulator, pose: Pose) -> tuple[Any, Any]:
    """IK square-root arguments and limb/base-normal cosines, for models that expose them
    (:class:`~screwkin.manipulators.base.LimbReach`,
    :class:`~screwkin.manipulators.base.SphericalJointCones`); empty otherwise."""
    reach = model.reach_arguments(pose) if isinstance(model, LimbReach) else ca.SX(0, 1)
    cone = model.limb_base_cosines(pose) if isinstance(model, SphericalJointCones) else ca.SX(0, 1)
    return reach, cone


def _constraint(model: ParallelManipulator, pose: Pose) -> Any:
    """Constraint residuals of a lower-mobility model (m), empty otherwise."""
    if isinstance(model, LowerMobility):
        return model.constraint_residuals(pose)
    return ca.SX(0, 1)


def knot_outputs(
    model: ParallelManipulator, g: ca.SX, dynamics: Dynamics | None = None
) -> tuple[ca.SX, ca.SX, list[Any]]:
    """``(x, R_ref, outputs)``: the knot state and reference symbols and the :data:`OUTPUTS`.

    ``model`` is a numeric model (its geometry baked in, ``g`` empty) or a symbolic twin
    built on ``g`` (:meth:`~screwkin.manipulators.base.GeometryParameters.symbolic_twin`);
    ``dynamics`` adds the motor forces (:meth:`planner.limits.force.Dynamics.expression`).
    """
    p = ca.SX.sym("p", 3)
    R = ca.SX.sym("R", 3, 3)
    xi = ca.SX.sym("xi", 6)
    xi_dot = ca.SX.sym("xi_dot", 6)
    pose = Pose(p, R)
    q = model.inverse_kinematics(pose)
    Jx, Jq = model.jacobians(pose)
    if Jq.sparsity().is_diag():
        qdot = ca.mtimes(Jx, xi) / ca.diag(Jq)
    else:
        qdot = ca.solve(Jq, ca.mtimes(Jx, xi))
    state = ca.vertcat(p, ca.vec(R), xi)
    rate = ca.vertcat(xi[3:6], ca.vec(ca.mtimes(ca.skew(xi[0:3]), R)), xi_dot)
    qddot = ca.jtimes(qdot, state, rate)
    inverse = model.inverse_margins(pose)
    forward = model.forward_margin(pose)
    reach, cone = _reach_and_cone(model, pose)
    constraint = _constraint(model, pose)
    force = ca.SX(0, 1) if dynamics is None else dynamics.expression(model, pose, xi, xi_dot)
    inner = ca.Function(
        "knot_inner",
        [p, R, xi, xi_dot, g],
        [q, qdot, qddot, inverse, forward, reach, cone, constraint, force],
    )
    x = ca.SX.sym("x", 18)
    R_ref = ca.SX.sym("R_ref", 3, 3)
    R_x = ca.mtimes(exp_so3(x[3:6]), R_ref)
    *kin, tau = inner(x[0:3], R_x, x[6:12], x[12:18], g)
    return x, R_ref, [*kin, R_x[2, 2], tau]


def _shared(model: ParallelManipulator, g: ca.SX, dynamics: Dynamics | None) -> _Shared:
    """The Functions of :class:`KnotFunction` with the geometry input ``g``."""
    x, R_ref, outs = knot_outputs(model, g, dynamics)
    sizes = [int(o.shape[0]) for o in outs]
    raw = ca.vertcat(*outs)
    # Derivatives of the expression before merging: CSE hides structural zeros from the AD.
    o = ca.cse(raw)
    parts = ca.vertsplit(o, [int(v) for v in np.cumsum([0, *sizes])])
    ins, names = [x, R_ref, g], ["x", "R_ref", "g"]
    w = ca.SX.sym("w", o.shape[0])
    hess = ca.cse(ca.triu(ca.hessian(ca.dot(w, raw), x)[0]))
    return _Shared(
        n_motors=sizes[0],
        n_limbs=sizes[3],
        n_reach=sizes[5],
        sizes=tuple(sizes),
        function=ca.Function("knot_kinematics", ins, parts, names, list(OUTPUTS)),
        stacked=ca.Function("knot_stacked", ins, [o], names, ["o"]),
        jacobian=ca.Function("knot_jacobian", ins, [ca.cse(ca.jacobian(raw, x))], names, ["J"]),
        hessian=ca.Function(
            "knot_hessian", [x, R_ref, w, g], [hess], ["x", "R_ref", "w", "g"], ["H"]
        ),
    )


def _bound(fn: ca.Function, geometry: ca.DM) -> ca.Function:
    """``fn(x, R_ref, g)`` with ``g`` fixed: ``(x, R_ref) -> outputs``."""
    x = ca.MX.sym("x", 18)
    R_ref = ca.MX.sym("R_ref", 3, 3)
    outs = fn.call([x, R_ref, geometry])
    return ca.Function(fn.name(), [x, R_ref], outs, ["x", "R_ref"], fn.name_out())


def knot_function(model: ParallelManipulator, dynamics: Dynamics | None = None) -> KnotFunction:
    """The (cached, per model and dynamics) :class:`KnotFunction` of ``model``.

    With ``dynamics`` its ``force`` output is the inverse dynamics of the knot's motion,
    ``tau(p, R, xi, xi_dot)`` (:meth:`planner.limits.force.Dynamics.expression`), for the force
    limits' rows; without, ``force`` is empty. The derivative Functions are shared by every
    model of the class (with the same dynamics) when the model has the
    :class:`~screwkin.manipulators.base.GeometryParameters` capability.
    """
    dkey = None if dynamics is None else dynamics.key
    with contextlib.suppress(KeyError, TypeError):
        return _CACHE[model][dkey]
    if isinstance(model, GeometryParameters):
        geometry = np.asarray(model.geometry_vector(), dtype=float).reshape(-1)
        key = (type(model), int(geometry.size), dkey)
        shared = _SHARED.get(key)
        if shared is None:
            g = ca.SX.sym("g", geometry.size)
            shared = _SHARED[key] = _shared(model.symbolic_twin(g), g, dynamics)
    else:
        geometry = np.zeros(0)
        shared = _shared(model, ca.SX(0, 1), dynamics)
    result = KnotFunction(
        function=_bound(shared.function, _column(geometry)),
        n_motors=shared.n_motors,
        n_limbs=shared.n_limbs,
        n_reach=shared.n_reach,
        sizes=shared.sizes,
        stacked=shared.stacked,
        jacobian=shared.jacobian,
        hessian=shared.hessian,
        geometry=geometry,
    )
    with contextlib.suppress(TypeError):
        _CACHE.setdefault(model, {})[dkey] = result
    return result
