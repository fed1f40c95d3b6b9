"""Platform dynamics: the motor forces for a motion (Newton-Euler of the platform about ``P``).

Model and conventions
---------------------
The platform is one rigid body of mass ``m`` with centre of mass at ``c`` (platform frame, from
the reference point ``P``) and inertia ``I_P`` about ``P`` (platform frame):
:class:`PlatformInertia`. The limbs are massless; optionally each motor axis ``j`` moves a point
mass ``m_j`` (a carriage) with the motor coordinate, ``carriage_mass``. Gravity ``g`` (m/s^2,
base frame) defaults to :data:`GRAVITY`.

The twist is ``xi = [omega; v_P]`` and the twist rate is its time derivative
``xi_dot = [alpha; a_P]``, ``alpha = d omega / dt`` and ``a_P = d v_P / dt`` the acceleration of
the material point ``P`` (``P`` is fixed in the platform, so this is its true acceleration).
With ``r = R c`` and ``I = R I_P R^T`` in the base frame, Newton-Euler about ``P`` gives the
wrench the limbs must exert on the platform,

.. math::

    a_c = a_P + \\alpha \\times r + \\omega \\times (\\omega \\times r),

    f = m\\,a_c - m\\,g - f_e, \\qquad
    m_P = I\\alpha + \\omega \\times I\\omega + m\\,r \\times a_P - r \\times m g - m_{e},

``[f_e; m_e]`` an external wrench on the platform (moment about ``P``). The motor forces are then
(:mod:`screwkin.statics`)

.. math:: \\tau = J_q^T J_F^{-T} \\Delta [f; m_P] + \\mathrm{diag}(m_j)\\,\\ddot q .

``qddot`` is the second time derivative of the inverse kinematics along the motion,
``d^2/dt^2 q(p + t v_P + t^2 a_P / 2, (I + t[\\omega] + t^2([\\alpha] + [\\omega]^2)/2) R)`` at
``t = 0``, by CasADi's automatic differentiation of the model's own inverse kinematics (the path
agrees with the motion to second order, so this is exact). Gravity on the carriages is taken by
their guides and not modelled (for the Tsai-Tahmasebi motors it is normal to their plane).

For a time-optimal path parametrisation, :func:`path_force_coefficients` splits the motor forces
along a path into ``tau = a(s) sddot + b(s) sdot^2 + c(s)``.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from . import backend as bk
from .errors import InvalidInputError
from .jacobian import MAX_CONDITION
from .pose import Pose, hat
from .statics import WrenchResolution, force_maps, resolve_wrench

if TYPE_CHECKING:
    from .manipulators.base import ParallelManipulator

__all__ = [
    "GRAVITY",
    "PathForceCoefficients",
    "PlatformInertia",
    "acceleration_force_map",
    "motion_forces",
    "motor_accelerations",
    "path_force_coefficients",
    "platform_wrench",
    "spatial_inertia",
]

#: Default gravity, m/s^2, base frame (``z`` up).
GRAVITY = (0.0, 0.0, -9.81)

#: Relative tolerance (of the trace) of the symmetry, semi-definiteness and triangle checks.
INERTIA_TOL = 1e-9


def _parallel_axis(mass: float, c: np.ndarray) -> np.ndarray:
    """``m (|c|^2 I - c c^T)``: inertia of a point mass at ``c`` about the origin."""
    return mass * (float(c @ c) * np.eye(3) - np.outer(c, c))


def _check_inertia(J: np.ndarray, name: str, what: str) -> None:
    scale = max(float(np.trace(J)), 1e-300)
    if np.abs(J - J.T).max() > INERTIA_TOL * scale:
        raise InvalidInputError(name, f"{what} must be symmetric, got {J.tolist()}")
    k = np.linalg.eigvalsh(0.5 * (J + J.T))
    if k[0] < -INERTIA_TOL * scale:
        raise InvalidInputError(
            name, f"{what} must be positive semi-definite, principal moments {k.tolist()} kg m^2"
        )
    if k[2] > k[0] + k[1] + INERTIA_TOL * scale:
        raise InvalidInputError(
            name,
            f"{what} breaks the triangle inequality of principal moments ({k[2]:.6g} > "
            f"{k[0]:.6g} + {k[1]:.6g} kg m^2): no mass distribution has it",
        )


@dataclass(frozen=True, eq=False)
class PlatformInertia:
    """Mass properties of the platform and its payload (one rigid body).

    Parameters
    ----------
    mass
        ``m > 0``, kg.
    inertia_about_P
        ``(3, 3)`` inertia tensor about the reference point ``P``, platform frame, kg m^2.
    com_offset
        ``c``, the centre of mass from ``P`` in the platform frame, m; default ``0``.

    Raises
    ------
    InvalidInputError
        On a non-positive or non-finite mass, wrong shapes, or an inertia that no mass
        distribution has: ``inertia_about_P`` and the inertia about the centre of mass
        ``I_P - m (|c|^2 I - c c^T)`` must both be symmetric, positive semi-definite and obey
        the triangle inequality ``k_3 <= k_1 + k_2`` of their principal moments.
    """

    mass: float
    inertia_about_P: np.ndarray  # noqa: N815 - the P of the maths
    com_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        try:
            m = float(self.mass)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError("mass", f"expected kilograms, got {self.mass!r}") from exc
        if not np.isfinite(m) or m <= 0:
            raise InvalidInputError("mass", f"must be positive and finite, got {m} kg")
        J = _array(self.inertia_about_P, (3, 3), "inertia_about_P")
        c = _array(self.com_offset, (3,), "com_offset")
        _check_inertia(J, "inertia_about_P", "the inertia about P")
        _check_inertia(
            J - _parallel_axis(m, c),
            "inertia_about_P",
            "the inertia about the centre of mass (inertia_about_P - m (|c|^2 I - c c^T))",
        )
        J = 0.5 * (J + J.T)
        for a in (J, c):
            a.setflags(write=False)
        object.__setattr__(self, "mass", m)
        object.__setattr__(self, "inertia_about_P", J)
        object.__setattr__(self, "com_offset", c)

    @classmethod
    def from_com(cls, mass: float, inertia_about_com: Any, com_offset: Any) -> PlatformInertia:
        """From the inertia about the centre of mass (platform frame) and ``c``, by the
        parallel-axis theorem ``I_P = I_c + m (|c|^2 I - c c^T)``."""
        Ic = _array(inertia_about_com, (3, 3), "inertia_about_com")
        c = _array(com_offset, (3,), "com_offset")
        try:
            m = float(mass)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError("mass", f"expected kilograms, got {mass!r}") from exc
        return cls(m, Ic + _parallel_axis(m, c), c)

    @classmethod
    def point_mass(cls, mass: float, com_offset: Any = (0.0, 0.0, 0.0)) -> PlatformInertia:
        """A point payload of ``mass`` kg at ``com_offset`` (platform frame, m)."""
        return cls.from_com(mass, np.zeros((3, 3)), com_offset)

    @property
    def inertia_about_com(self) -> np.ndarray:
        """``I_c = I_P - m (|c|^2 I - c c^T)``, platform frame, kg m^2."""
        return self.inertia_about_P - _parallel_axis(self.mass, self.com_offset)


def _array(x: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    try:
        arr = np.array(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(name, f"expected a {shape} array of numbers") from exc
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise InvalidInputError(name, f"expected a finite {shape} array, got shape {arr.shape}")
    return arr


def _check_inertia_type(inertia: Any) -> PlatformInertia:
    if not isinstance(inertia, PlatformInertia):
        raise InvalidInputError(
            "inertia", f"expected a screwkin.PlatformInertia, got {type(inertia).__name__}"
        )
    return inertia


def platform_wrench(
    pose: Pose,
    twist: Any,
    twist_rate: Any,
    inertia: PlatformInertia,
    gravity: Any = GRAVITY,
    external: Any = None,
) -> Any:
    """The wrench ``[f; m_P]`` the limbs must exert on the platform for the motion (module doc).

    Parameters
    ----------
    pose
        Platform pose, numeric (single or batched) or CasADi.
    twist, twist_rate
        ``[omega; v_P]`` (rad/s, m/s) and ``[alpha; a_P]`` (rad/s^2, m/s^2), ``(..., 6)`` or
        CasADi ``6 x 1``.
    inertia
        Mass properties of the platform.
    gravity
        ``(3,)`` m/s^2, base frame.
    external
        Optional external wrench on the platform ``[f_e; m_e]`` (N, N m about ``P``).

    Returns
    -------
    ``(..., 6)`` array or a CasADi ``6 x 1``, N and N m about ``P``.
    """
    inertia = _check_inertia_type(inertia)
    if not isinstance(pose, Pose):
        raise InvalidInputError("pose", f"expected a screwkin.Pose, got {type(pose).__name__}")
    xi = bk.as_vector(twist, 6, "twist")
    rate = bk.as_vector(twist_rate, 6, "twist_rate")
    g = bk.as_vector(gravity, 3, "gravity")
    w, al, a = bk.head(xi), bk.head(rate), bk.tail(rate)
    R, m = pose.rotation, inertia.mass
    r = bk.matvec(R, inertia.com_offset)
    if bk.is_symbolic(R, xi, rate, g):
        Ib = ca.mtimes(ca.mtimes(R, ca.DM(inertia.inertia_about_P)), R.T)
        cross = bk.cross
    else:
        Ib = np.einsum("...ij,jk,...lk->...il", R, inertia.inertia_about_P, R)
        cross = bk.cross3
    ac = a + cross(al, r) + cross(w, cross(w, r))
    f = m * ac - m * g
    mom = bk.matvec(Ib, al) + cross(w, bk.matvec(Ib, w)) + m * cross(r, a - g)
    wrench = bk.concat(f, mom)
    if external is not None:
        wrench = wrench - bk.as_vector(external, 6, "external")
    return wrench


def spatial_inertia(pose: Pose, inertia: PlatformInertia) -> Any:
    """The platform's ``6 x 6`` inertia about ``P`` in the base frame, acting on twist rates.

    The part of :func:`platform_wrench` that is linear in ``[alpha; a_P]``:

    .. math:: \\begin{bmatrix} f \\\\ m_P \\end{bmatrix} = \\begin{bmatrix}
              -m [r]_\\times & m I_3 \\\\ R I_P R^T & m [r]_\\times \\end{bmatrix}
              \\begin{bmatrix} \\alpha \\\\ a_P \\end{bmatrix}, \\qquad r = R c .

    ``(..., 6, 6)`` for numeric poses, a CasADi ``6 x 6`` for symbolic ones.
    """
    inertia = _check_inertia_type(inertia)
    if not isinstance(pose, Pose):
        raise InvalidInputError("pose", f"expected a screwkin.Pose, got {type(pose).__name__}")
    R, m = pose.rotation, inertia.mass
    r = bk.matvec(R, inertia.com_offset)
    if pose.is_symbolic:
        Ib = ca.mtimes(ca.mtimes(R, ca.DM(inertia.inertia_about_P)), R.T)
        H = ca.skew(r)
        return ca.vertcat(ca.horzcat(-m * H, m * ca.DM.eye(3)), ca.horzcat(Ib, m * H))
    Ib = np.einsum("...ij,jk,...lk->...il", R, inertia.inertia_about_P, R)
    H = hat(r)
    top = np.concatenate([-m * H, np.broadcast_to(m * np.eye(3), H.shape)], axis=-1)
    return np.concatenate([top, np.concatenate([Ib, m * H], axis=-1)], axis=-2)


def acceleration_force_map(
    model: ParallelManipulator,
    pose: Pose,
    inertia: PlatformInertia,
    carriage_mass: Any = None,
    max_condition: float = MAX_CONDITION,
) -> Any:
    """``K`` with ``tau(xi, xi_dot) = tau(xi, 0) + K xi_dot``: the motor forces per twist rate.

    The inverse dynamics is affine in the twist rate; its slope is

    .. math:: K = J_q^T [J_F^{-T} \\Delta]_\\rho\\, M_P + \\mathrm{diag}(m_j) J_q^{-1} J_x ,

    ``M_P`` the :func:`spatial_inertia` and ``J_q^{-1} J_x`` the part of ``qddot`` linear in the
    twist rate. ``(..., n_motors, 6)`` numeric, or CasADi. For the resolved-rate controller, with
    the twist rate ``(u - u_prev) / dt`` the force rows are ``tau(u_prev, 0) + K (u - u_prev) /
    dt``, linear in the command ``u`` (the velocity products taken at ``u_prev``). Errors as
    :func:`motion_forces`.
    """
    M = spatial_inertia(pose, inertia)
    T = force_maps(model, pose, max_condition).motor
    masses = _carriages(model, carriage_mass)
    if bk.is_symbolic(T, M):
        K = ca.mtimes(T, M)
        if masses is not None and np.any(masses):
            Jx, Jq = model.jacobians(pose)
            K = K + ca.mtimes(ca.diag(ca.DM(masses)), ca.solve(Jq, Jx))
        return K
    K = np.einsum("...ij,...jk->...ik", T, M)
    if masses is not None and np.any(masses):
        Jx, Jq = model.jacobians(pose)
        K = K + masses[:, None] * np.linalg.solve(np.asarray(Jq), np.asarray(Jx))
    return K


# -- motor accelerations --------------------------------------------------------------------------

_MOTION_FUNCTIONS: weakref.WeakKeyDictionary[Any, ca.Function] = weakref.WeakKeyDictionary()


def _motion_expressions(model: ParallelManipulator, p: Any, R: Any, xi: Any, rate: Any) -> Any:
    """``(qdot, qddot)`` expressions: derivatives of the IK along the second-order motion."""
    kind = next(type(x) for x in (p, R, xi, rate) if bk.is_symbolic(x))
    t = kind.sym("t")
    W = ca.skew(xi[0:3])
    Rt = R + t * ca.mtimes(W, R) + 0.5 * t * t * ca.mtimes(ca.skew(rate[0:3]) + ca.mtimes(W, W), R)
    pt = p + t * xi[3:6] + 0.5 * t * t * rate[3:6]
    q = model.inverse_kinematics(Pose(pt, Rt))
    qd = ca.jacobian(q, t)
    qdd = ca.jacobian(qd, t)
    zero = kind.zeros(1)
    return ca.substitute(qd, t, zero), ca.substitute(qdd, t, zero)


def _motion_function(model: ParallelManipulator) -> ca.Function:
    fn = _MOTION_FUNCTIONS.get(model)
    if fn is None:
        p, xi, rate = ca.SX.sym("p", 3), ca.SX.sym("xi", 6), ca.SX.sym("xi_dot", 6)
        R = ca.SX.sym("R", 3, 3)
        qd, qdd = _motion_expressions(model, p, R, xi, rate)
        fn = ca.Function("motor_motion", [p, R, xi, rate], [qd, qdd])
        _MOTION_FUNCTIONS[model] = fn
    return fn


def motor_accelerations(
    model: ParallelManipulator, pose: Pose, twist: Any, twist_rate: Any
) -> tuple[Any, Any]:
    """Motor rates and accelerations ``(qdot, qddot)`` of a platform motion.

    The first and second time derivatives of ``model.inverse_kinematics`` along the motion with
    twist ``[omega; v_P]`` and twist rate ``[alpha; a_P]`` (module docstring), by automatic
    differentiation; ``qdot`` equals ``J_q^-1 J_x xi``. Numeric (single pose, or a batch
    ``(N,)`` with twists ``(N, 6)``) or CasADi. The pose itself is not checked for
    reachability here (the inverse kinematics' numeric checks are skipped).
    """
    if not isinstance(pose, Pose):
        raise InvalidInputError("pose", f"expected a screwkin.Pose, got {type(pose).__name__}")
    xi = bk.as_vector(twist, 6, "twist")
    rate = bk.as_vector(twist_rate, 6, "twist_rate")
    p, R = pose.position, pose.rotation
    if bk.is_symbolic(p, R, xi, rate):
        return _motion_expressions(model, p, R, xi, rate)
    fn = _motion_function(model)
    batch = np.broadcast_shapes(pose.batch_shape, xi.shape[:-1], rate.shape[:-1])
    if batch == ():
        qd, qdd = fn(p, R, xi, rate)
        return np.asarray(qd).reshape(-1), np.asarray(qdd).reshape(-1)
    N = int(np.prod(batch))
    P = np.broadcast_to(p, (*batch, 3)).reshape(N, 3)
    Rb = np.broadcast_to(R, (*batch, 3, 3)).reshape(N, 3, 3)
    X = np.broadcast_to(xi, (*batch, 6)).reshape(N, 6)
    A = np.broadcast_to(rate, (*batch, 6)).reshape(N, 6)
    qd, qdd = fn.map(N)(P.T, np.concatenate(list(Rb), axis=1), X.T, A.T)
    n = int(qd.shape[0])
    return np.asarray(qd).T.reshape(*batch, n), np.asarray(qdd).T.reshape(*batch, n)


def _carriages(model: ParallelManipulator, carriage_mass: Any) -> np.ndarray | None:
    if carriage_mass is None:
        return None
    n = int(model.n_motors)
    try:
        m = np.broadcast_to(np.asarray(carriage_mass, dtype=float), (n,)).copy()
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(
            "carriage_mass",
            f"expected one mass (kg) or one per motor axis ({n}), got {carriage_mass!r}",
        ) from exc
    if not np.all(np.isfinite(m)) or np.any(m < 0):
        raise InvalidInputError("carriage_mass", f"must be finite and >= 0 kg, got {m.tolist()}")
    return m


def motion_forces(
    model: ParallelManipulator,
    pose: Pose,
    twist: Any,
    twist_rate: Any,
    inertia: PlatformInertia,
    gravity: Any = GRAVITY,
    external: Any = None,
    carriage_mass: Any = None,
    max_condition: float = MAX_CONDITION,
) -> WrenchResolution:
    """Motor forces, limb forces and constraint reactions for a motion (module docstring).

    ``motor`` includes the carriages' ``m_j qddot_j``; ``limb`` and ``constraint`` are those of
    the platform wrench (:func:`platform_wrench`, :func:`screwkin.statics.resolve_wrench`).
    ``carriage_mass`` is one mass or one per motor axis, kg (``None``: massless carriages). For
    a lower-mobility robot the twist and its rate must be feasible (tangent to the motion
    manifold, to second order) for the result to describe a real motion.

    Raises
    ------
    SingularConfigurationError
        Near a forward singularity.
    InvalidInputError
        On malformed arguments.
    """
    w = platform_wrench(pose, twist, twist_rate, inertia, gravity, external)
    res = resolve_wrench(model, pose, w, max_condition)
    masses = _carriages(model, carriage_mass)
    if masses is None or not np.any(masses):
        return res
    _, qdd = motor_accelerations(model, pose, twist, twist_rate)
    extra = ca.mtimes(ca.diag(ca.DM(masses)), qdd) if bk.is_symbolic(qdd) else masses * qdd
    return WrenchResolution(res.motor + extra, res.limb, res.constraint)


@dataclass(frozen=True, eq=False)
class PathForceCoefficients:
    """Motor forces along a path ``s``: ``tau = sddot * a + sdot^2 * b + c``.

    Attributes
    ----------
    a, b, c
        ``(..., n_motors)``: the forces per unit ``sddot`` (N s^2), per unit ``sdot^2`` (N s^2)
        and at rest (gravity, the external wrench), N.
    """

    a: Any
    b: Any
    c: Any


def path_force_coefficients(
    model: ParallelManipulator,
    pose: Pose,
    tangent: Any,
    tangent_rate: Any,
    inertia: PlatformInertia,
    gravity: Any = GRAVITY,
    external: Any = None,
    carriage_mass: Any = None,
    max_condition: float = MAX_CONDITION,
) -> PathForceCoefficients:
    """Split the inverse dynamics along a path into the terms of TOPP's force constraint.

    Along a path ``pose(s)`` with ``xi = xi_s sdot`` (``tangent = xi_s``, the twist per unit
    path rate) and ``xi_dot = xi_s sddot + xi_s' sdot^2`` (``tangent_rate = xi_s' = d xi_s / ds``),
    the inverse dynamics is linear in ``xi_dot`` and quadratic in ``xi``, so

    .. math:: \\tau = a\\,\\ddot s + b\\,\\dot s^2 + c, \\quad
              a = \\tau_0(0, \\xi_s), \\ b = \\tau_0(\\xi_s, \\xi_s'), \\ c = \\tau(0, 0),

    with ``tau_0`` the inverse dynamics without gravity and external wrench. The external wrench
    is taken as constant along the path. Arguments and errors as :func:`motion_forces`.
    """
    xs = bk.as_vector(tangent, 6, "tangent")
    xs2 = bk.as_vector(tangent_rate, 6, "tangent_rate")
    zero = 0.0 * xs
    opts = dict(carriage_mass=carriage_mass, max_condition=max_condition)
    no_g = (0.0, 0.0, 0.0)
    a = motion_forces(model, pose, zero, xs, inertia, no_g, **opts).motor
    b = motion_forces(model, pose, xs, xs2, inertia, no_g, **opts).motor
    c = motion_forces(model, pose, zero, zero, inertia, gravity, external, **opts).motor
    return PathForceCoefficients(a, b, c)
