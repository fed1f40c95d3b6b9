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
``(p, vec R, xi)``. No matrix is inverted symbolically.

Besides the model's margins (every per-limb inverse margin and the forward margin) the knot
function returns, for models that expose their limb geometry (Tsai-Tahmasebi), the argument of the
inverse kinematics' square root, ``cos^2(phi_i) = 1 - B_iz^2 / (L_i^2 |z x s6_i|^2)`` (the limb
reaches iff it is non-negative, so the optimiser keeps it above a margin), and the cosine
``s5_iz`` between each limb and the base normal (the spherical joint's cone).
"""

from __future__ import annotations

import contextlib
import weakref
from dataclasses import dataclass
from typing import Any

import casadi as ca

from screwkin.pose import Pose, exp_so3

__all__ = ["KnotFunction", "knot_function"]


@dataclass(frozen=True)
class KnotFunction:
    """A CasADi Function of the knot quantities and the sizes of its outputs.

    ``function(x 18x1, R_ref 3x3) -> (q, qdot, qddot, inverse_margins, forward_margin, reach,
    limb_cos, R_zz)`` with the knot state ``x = [p; r; xi; xi_dot]`` and the pose
    ``(p, exp([r]x) R_ref)``; ``reach`` and ``limb_cos`` are empty (0x1) for models without limb
    geometry; ``R_zz`` is the cosine of the platform's tilt.
    """

    function: ca.Function
    n_motors: int
    n_limbs: int
    n_reach: int


_CACHE: weakref.WeakKeyDictionary[Any, KnotFunction] = weakref.WeakKeyDictionary()


def _reach_and_cone(model: Any, pose: Pose) -> tuple[Any, Any]:
    """IK square-root arguments and limb/base-normal cosines, for models with limb geometry."""
    needed = ("limb_geometry", "platform_points", "revolute_axes", "limb_lengths")
    if not all(hasattr(model, name) for name in needed):
        return ca.SX(0, 1), ca.SX(0, 1)
    p, R = pose.position, pose.rotation
    reach = []
    for i in range(len(model.limb_lengths)):
        B = p + ca.mtimes(R, ca.DM(model.platform_points[i]))
        s6 = ca.mtimes(R, ca.DM(model.revolute_axes[i]))
        horizontal2 = s6[0] ** 2 + s6[1] ** 2
        L = float(model.limb_lengths[i])
        reach.append(1 - B[2] ** 2 / (L**2 * horizontal2))
    geometry = model.limb_geometry(pose)
    return ca.vertcat(*reach), geometry.s5[:, 2]


def knot_function(model: Any) -> KnotFunction:
    """The (cached, per model) :class:`KnotFunction` of ``model``."""
    try:
        return _CACHE[model]
    except (KeyError, TypeError):
        pass
    p = ca.SX.sym("p", 3)
    R = ca.SX.sym("R", 3, 3)
    xi = ca.SX.sym("xi", 6)
    xi_dot = ca.SX.sym("xi_dot", 6)
    pose = Pose(p, R)
    q = model.inverse_kinematics(pose)
    Jx, Jq = model.jacobians(pose)
    qdot = ca.solve(Jq, ca.mtimes(Jx, xi))
    state = ca.vertcat(p, ca.vec(R), xi)
    rate = ca.vertcat(xi[3:6], ca.vec(ca.mtimes(ca.skew(xi[0:3]), R)), xi_dot)
    qddot = ca.jtimes(qdot, state, rate)
    inverse = model.inverse_margins(pose)
    forward = model.forward_margin(pose)
    reach, cone = _reach_and_cone(model, pose)
    inner = ca.Function(
        "knot_inner", [p, R, xi, xi_dot], [q, qdot, qddot, inverse, forward, reach, cone]
    )
    x = ca.SX.sym("x", 18)
    R_ref = ca.SX.sym("R_ref", 3, 3)
    R_x = ca.mtimes(exp_so3(x[3:6]), R_ref)
    outs = inner(x[0:3], R_x, x[6:12], x[12:18])
    fn = ca.Function(
        "knot_kinematics",
        [x, R_ref],
        [*outs, R_x[2, 2]],
        ["x", "R_ref"],
        ["q", "qdot", "qddot", "inverse_margins", "forward_margin", "reach", "limb_cos", "Rzz"],
    )
    result = KnotFunction(fn, int(q.shape[0]), int(inverse.shape[0]), int(reach.shape[0]))
    with contextlib.suppress(TypeError):
        _CACHE[model] = result
    return result
