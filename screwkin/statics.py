"""Statics through the reciprocal screws: the motor forces that put a given wrench on the platform.

Conventions
-----------
A platform twist is ``xi = [omega; v_P]`` (rad/s, m/s, base frame, ``P`` the platform's reference
point, i.e. the pose position). A wrench on the platform is ``w = [f; m_P]`` (N, base frame;
N m, moment about ``P``). Its power on a twist is ``f . v_P + m_P . omega = (Delta w) . xi`` with
``Delta`` the half swap (:func:`screwkin.screw.swap_halves`). The motor forces ``tau`` are the
generalised forces dual to the motor rates: ``tau . qdot`` is the power the motors deliver (N for
prismatic and planar-motor axes, N m for revolute ones).

Derivation
----------
Row ``k`` of ``J_x`` is ``Delta $_k`` for a unit wrench ``$_k`` (a line) reciprocal to every
passive joint of its limb (eq. 6 of the reference paper). A massless limb whose passive joints do
no work can only push on the platform with a wrench reciprocal to its passive joints; with the
rows chosen as in the paper these lines span that system, so limb ``i`` puts
``sum_k rho_k $_k`` on the platform, ``rho_k`` (N) the *limb force* along line ``k``. Stacking,

.. math:: w = \\sum_k \\rho_k \\$_k = \\Delta J_x^T \\rho
          \\quad\\Longrightarrow\\quad \\rho = J_x^{-T} \\Delta w .

Along the limb's joint twists ``S_j`` the power of that wrench is delivered only through the
actuated joints: ``tau_j = sum_k rho_k ($_k . Delta S_j) = (J_q^T rho)_j``, hence

.. math:: \\tau = J_q^T J_x^{-T} \\Delta w, \\qquad
          \\tau \\cdot \\dot q = \\rho^T J_q \\dot q = \\rho^T J_x \\xi = w \\cdot \\Delta\\xi .

A robot with constraint wrenches ``W_c`` (:class:`~screwkin.manipulators.base.LowerMobility`)
adds them with intensities ``lambda`` (the constraint *reactions*, N), which the passive joints
carry without any motor force:

.. math:: w = \\Delta J_x^T \\rho + W_c^T \\lambda
          = \\Delta J_F^T \\begin{bmatrix}\\rho\\\\ \\lambda\\end{bmatrix}, \\qquad
          J_F = \\begin{bmatrix} J_x \\\\ W_c \\Delta \\end{bmatrix} \\ (6 \\times 6),

and ``tau = J_q^T rho`` again. The power identity then holds on feasible twists
(``W_c Delta xi = 0``), which are the only ones such a robot can make.

Singularities
-------------
``J_x`` (or ``J_F``) is inverted, so at a forward singularity the limbs cannot balance every
wrench and the motor forces are unbounded. The functions refuse, like the velocity maps of
:mod:`screwkin.jacobian`, with :class:`~screwkin.errors.SingularConfigurationError`
(``which="Jx"``) when its condition number, moment columns divided by the same characteristic
length as :func:`screwkin.jacobian.jacobian_condition`, exceeds ``max_condition``. For the
Tsai-Tahmasebi robot the paper's two lines of a limb become parallel at that limb's inverse
singularity (``n_z = 0``), so ``J_x`` is singular there as well and the same error is raised.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import casadi as ca
import numpy as np

from . import backend as bk
from .errors import InvalidInputError, SingularConfigurationError
from .jacobian import MAX_CONDITION
from .pose import Pose
from .screw import DELTA

if TYPE_CHECKING:
    from .manipulators.base import ParallelManipulator

__all__ = [
    "ForceMaps",
    "MotorForces",
    "WrenchResolution",
    "force_maps",
    "resolve_wrench",
    "statics_condition",
]


@dataclass(frozen=True, eq=False)
class ForceMaps:
    """Linear maps from a platform wrench ``w = [f; m_P]`` to the forces that produce it.

    Numeric maps are ``(..., r, 6)`` (the batch of the pose), symbolic ones CasADi matrices.

    Attributes
    ----------
    motor
        ``T = J_q^T [J_x^{-T} Delta]_rho``: ``tau = T w``, ``(..., n_motors, 6)``.
    limb
        ``rho = L w``: intensities along the rows of ``J_x``, ``(..., n, 6)``.
    constraint
        ``lambda = C w``: intensities of the constraint wrenches, ``(..., c, 6)``; ``None`` for a
        six-dof robot.
    """

    motor: Any
    limb: Any
    constraint: Any | None


@dataclass(frozen=True, eq=False)
class WrenchResolution:
    """The forces that put one wrench on the platform (:func:`resolve_wrench`).

    Attributes
    ----------
    motor
        Motor forces ``tau``, ``(..., n_motors)`` (N for prismatic and planar axes).
    limb
        Limb forces ``rho`` along the rows (reciprocal screws) of ``J_x``, ``(..., n)``, N;
        positive when the limb pushes the platform along the row's line direction.
    constraint
        Constraint reactions ``lambda``, ``(..., c)``, N, or ``None`` for a six-dof robot.
    """

    motor: Any
    limb: Any
    constraint: Any | None


@runtime_checkable
class MotorForces(Protocol):
    """A model that gives motor forces for platform wrenches and motions (all three robots)."""

    def motor_forces(self, pose: Pose, wrench: Any) -> Any:
        """``tau`` whose action on the platform is ``wrench``, ``(..., n_motors)``."""
        ...

    def limb_forces(self, pose: Pose, wrench: Any) -> Any:
        """Intensities along the rows of ``J_x``, ``(..., n)``."""
        ...

    def inverse_dynamics(
        self, pose: Pose, twist: Any, twist_rate: Any, inertia: Any, **options: Any
    ) -> Any:
        """Motor forces for a motion of the platform, ``(..., n_motors)``."""
        ...


def _full_jacobian(model: ParallelManipulator, pose: Pose) -> tuple[Any, Any, int, int]:
    """``(J_F, J_q, n, c)``: ``J_F = [J_x; W_c Delta]`` (``J_x`` alone for a six-dof robot)."""
    from .manipulators.base import LowerMobility

    lower = isinstance(model, LowerMobility)
    if not lower and isinstance(pose, Pose) and not pose.is_symbolic and pose.batch_shape == ():
        state = model.evaluate(pose)  # the models' fast path: same Jacobians, same errors
        Jx, Jq = state.Jx, state.Jq
    else:
        Jx, Jq = model.jacobians(pose)
    n = int(Jx.shape[-2])
    if isinstance(model, LowerMobility):
        W = model.constraint_wrenches(pose)
        c = int(W.shape[-2])
        if bk.is_symbolic(Jx, W):
            return ca.vertcat(Jx, ca.horzcat(W[:, 3:6], W[:, 0:3])), Jq, n, c
        rows = np.concatenate([W[..., 3:6], W[..., 0:3]], axis=-1)
        return np.concatenate([Jx, rows], axis=-2), Jq, n, c
    return Jx, Jq, n, 0


def statics_condition(M: np.ndarray) -> np.ndarray:
    """Condition numbers of ``(..., 6, 6)`` matrices acting on twists, moment columns scaled.

    The first three columns are divided by ``max_k |M_k[:3]| / max_k |M_k[3:]|`` per matrix, the
    rule of :func:`screwkin.jacobian.jacobian_condition` (which this equals for one matrix),
    vectorised over the batch. ``inf`` where a matrix is singular.
    """
    M = np.asarray(M, dtype=float)
    top = np.linalg.norm(M[..., :3], axis=-1).max(axis=-1)
    bottom = np.linalg.norm(M[..., 3:], axis=-1).max(axis=-1)
    ok = (top > 0) & (bottom > 0)
    length = np.where(ok, top / np.where(ok, bottom, 1.0), 1.0)
    scaled = np.concatenate([M[..., :3] / length[..., None, None], M[..., 3:]], axis=-1)
    sv = np.linalg.svd(scaled, compute_uv=False)
    with np.errstate(divide="ignore"):
        return np.where(sv[..., -1] > 0, sv[..., 0] / sv[..., -1], np.inf)


def _refuse_singular(J: np.ndarray, max_condition: float, full: bool) -> None:
    cond = statics_condition(J)
    bad = ~(cond <= max_condition)
    if not np.any(bad):
        return
    k = np.unravel_index(int(np.argmax(np.where(bad, cond, -1.0))), cond.shape) if cond.ndim else ()
    worst = float(cond[k])
    at = f" at pose {k[0] if len(k) == 1 else k} of the batch" if k else ""
    matrix = "the full Jacobian [J_x; W_c Delta]" if full else "J_x"
    raise SingularConfigurationError(
        "Jx",
        worst,
        f"{matrix} is singular{at} (condition number {worst:.3g} > {max_condition:.3g}): the "
        "limbs cannot balance every wrench on the platform here (a forward singularity), so the "
        "motor forces are unbounded; move the platform away from the singularity",
    )


def force_maps(
    model: ParallelManipulator, pose: Pose, max_condition: float = MAX_CONDITION
) -> ForceMaps:
    """The linear maps ``w -> (tau, rho, lambda)`` at ``pose`` (module docstring).

    Parameters
    ----------
    model
        A robot model; its ``jacobians`` (and ``constraint_wrenches`` for a lower-mobility robot)
        are used, numeric (single or batched pose) or CasADi.
    pose
        The platform pose.
    max_condition
        Largest accepted condition number of ``J_x`` (``J_F``) with its moment columns scaled.

    Raises
    ------
    SingularConfigurationError
        Numeric poses only, if ``J_x`` (``J_F``) is singular or worse conditioned than
        ``max_condition`` (the first offending pose of a batch is named).
    InvalidInputError
        If ``J_x`` (``J_F``) is not square.
    """
    J, Jq, n, c = _full_jacobian(model, pose)
    if J.shape[-2:] != (6, 6):
        raise InvalidInputError(
            "model",
            f"J_x with its constraint rows is {tuple(J.shape[-2:])}, not (6, 6): statics needs "
            "one reciprocal screw or constraint wrench per platform degree of freedom",
        )
    if bk.is_symbolic(J, Jq):
        G = ca.solve(J.T, ca.DM(DELTA))
        rho = G[0:n, :]
        return ForceMaps(ca.mtimes(Jq.T, rho), rho, G[n:6, :] if c else None)
    J = np.asarray(J, dtype=float)
    _refuse_singular(J, max_condition, c > 0)
    G = np.linalg.solve(np.swapaxes(J, -1, -2), np.broadcast_to(DELTA, J.shape))
    rho = G[..., 0:n, :]
    motor = np.einsum("...ji,...jk->...ik", np.asarray(Jq, dtype=float), rho)
    return ForceMaps(motor, rho, G[..., n:6, :] if c else None)


def _apply(M: Any, w: Any) -> Any:
    if bk.is_symbolic(M, w):
        M = ca.DM(M) if isinstance(M, np.ndarray) else M
        return ca.mtimes(M, w)
    try:
        np.broadcast_shapes(M.shape[:-2], w.shape[:-1])
    except ValueError as exc:
        raise InvalidInputError(
            "wrench",
            f"batch shape {w.shape[:-1]} does not match the pose's batch {M.shape[:-2]}",
        ) from exc
    return np.einsum("...ij,...j->...i", M, w)


def resolve_wrench(
    model: ParallelManipulator, pose: Pose, wrench: Any, max_condition: float = MAX_CONDITION
) -> WrenchResolution:
    """Motor forces, limb forces and constraint reactions that put ``wrench`` on the platform.

    .. math:: \\begin{bmatrix}\\rho\\\\ \\lambda\\end{bmatrix} = J_F^{-T}\\,\\Delta w, \\qquad
              \\tau = J_q^T \\rho .

    Parameters
    ----------
    model, pose, max_condition
        As for :func:`force_maps`.
    wrench
        ``[f; m_P]`` the limbs are to exert on the platform (N, N m about ``P``, base frame):
        ``(6,)``, a batch ``(..., 6)`` broadcast against the pose's batch, or a CasADi ``6 x 1``.
        To hold a load ``w_load`` acting on the platform, pass ``-w_load``.

    Raises
    ------
    SingularConfigurationError
        Near a forward singularity (see :func:`force_maps`).
    InvalidInputError
        On a malformed wrench or batch shapes that do not broadcast.
    """
    w = bk.as_vector(wrench, 6, "wrench")
    maps = force_maps(model, pose, max_condition)
    return WrenchResolution(
        _apply(maps.motor, w),
        _apply(maps.limb, w),
        None if maps.constraint is None else _apply(maps.constraint, w),
    )
