"""Rigid poses of the platform and SO(3) helpers.

Conventions (DESIGN.md): a pose maps platform coordinates to base coordinates,
``x_base = position + rotation @ x_platform``. A platform twist is ``[omega; v_P]`` with
``omega`` in the base frame and ``v_P`` the velocity of the platform's reference point; it moves
the pose by left increments,

.. math::  R(t + dt) = \\exp(dt\\,[\\omega]_\\times)\\,R(t), \\qquad p(t + dt) = p(t) + dt\\, v_P .

Every function accepts numpy arrays (batched over leading axes) or CasADi ``SX``/``MX``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .backend import as_matrix, as_vector, is_symbolic
from .errors import InvalidInputError

__all__ = ["Pose", "exp_so3", "hat", "log_so3", "orthonormality_error"]

#: Tolerance on ``|R^T R - I|`` and ``|det R - 1|`` for a numeric rotation to be accepted.
ROTATION_TOLERANCE = 1e-8

_SMALL_ANGLE = 1e-4

#: The compiled kernels' module; :class:`Pose` uses its rotation check only once it is loaded.
_KERNELS = "screwkin._compiled"


def hat(w: Any) -> Any:
    """Skew-symmetric matrix ``[w]x`` with ``[w]x v = w x v``; shape ``(..., 3, 3)``."""
    if is_symbolic(w):
        return ca.skew(w)
    w = np.asarray(w, dtype=float)
    z = np.zeros(w.shape[:-1])
    x, y, zz = w[..., 0], w[..., 1], w[..., 2]
    return np.stack(
        [np.stack([z, -zz, y], -1), np.stack([zz, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


def exp_so3(w: Any) -> Any:
    """Rotation matrix ``exp([w]x)`` of a rotation vector (Rodrigues' formula).

    .. math:: \\exp([w]_\\times) = I + \\frac{\\sin\\theta}{\\theta}[w]_\\times
              + \\frac{1 - \\cos\\theta}{\\theta^2}[w]_\\times^2, \\quad \\theta = |w|

    Taylor series are used below ``theta = 1e-4`` so the result and its derivatives are exact to
    machine precision at ``w = 0`` (also for CasADi, where both branches are built).
    """
    if is_symbolic(w):
        t2 = ca.dot(w, w)
        t = ca.sqrt(t2 + 1e-300)
        a = ca.if_else(t2 < _SMALL_ANGLE**2, 1 - t2 / 6 + t2**2 / 120, ca.sin(t) / t)
        b = ca.if_else(t2 < _SMALL_ANGLE**2, 0.5 - t2 / 24 + t2**2 / 720, (1 - ca.cos(t)) / t2)
        K = ca.skew(w)
        return ca.DM.eye(3) + a * K + b * ca.mtimes(K, K)
    w = np.asarray(w, dtype=float)
    t2 = np.einsum("...i,...i->...", w, w)
    t = np.sqrt(t2)
    small = t2 < _SMALL_ANGLE**2
    safe_t = np.where(small, 1.0, t)
    a = np.where(small, 1 - t2 / 6 + t2**2 / 120, np.sin(safe_t) / safe_t)
    b = np.where(small, 0.5 - t2 / 24 + t2**2 / 720, (1 - np.cos(safe_t)) / safe_t**2)
    K = hat(w)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def log_so3(R: Any) -> Any:
    """Rotation vector ``w`` with ``exp([w]x) = R``, ``|w| <= pi``.

    Numeric input is handled robustly near ``theta = 0`` and ``theta = pi`` (where the axis is
    taken from the symmetric part of ``R``). The CasADi version is smooth for ``theta < pi`` and
    is meant for pose errors, which stay well below ``pi``.
    """
    if is_symbolic(R):
        c = (ca.trace(R) - 1) / 2
        c = ca.fmin(ca.fmax(c, -1 + 1e-12), 1.0)
        t = ca.acos(c)
        v = ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
        s = ca.sin(t)
        k = ca.if_else(t < _SMALL_ANGLE, 0.5 + t**2 / 12 + 7 * t**4 / 720, t / (2 * s + 1e-300))
        return k * v
    R = np.asarray(R, dtype=float)
    c = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    v = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
    )
    # |v| = 2 sin(theta): atan2 is well conditioned at every angle (arccos is not near 0 and pi)
    t = np.arctan2(np.linalg.norm(v, axis=-1) / 2, c)
    s = np.sin(t)
    small = t < _SMALL_ANGLE
    near_pi = t > np.pi - 1e-3
    k = np.where(
        small, 0.5 + t**2 / 12 + 7 * t**4 / 720, t / (2 * np.where(small | near_pi, 1.0, s))
    )
    w = k[..., None] * v
    if np.any(near_pi):
        # The symmetric part is cos(t) I + (1 - cos t) u u^T exactly, so u u^T is recovered
        # without error; take u from its largest column and fix the sign with the
        # antisymmetric part v = 2 sin(t) u.
        Rn, cn = R[near_pi], c[near_pi]
        B = ((Rn + np.swapaxes(Rn, -1, -2)) / 2 - cn[..., None, None] * np.eye(3)) / (
            1 - cn[..., None, None]
        )
        idx = np.argmax(np.einsum("...ii->...i", B), axis=-1)
        u = np.take_along_axis(B, idx[..., None, None], axis=-1)[..., 0]
        u = u / np.linalg.norm(u, axis=-1, keepdims=True)
        sign = np.where(np.einsum("...i,...i->...", u, v[near_pi]) < 0, -1.0, 1.0)
        w[near_pi] = (sign * t[near_pi])[..., None] * u
    return w


def orthonormality_error(R: np.ndarray) -> np.ndarray:
    """Largest of ``|R^T R - I|_max`` and ``|det R - 1|`` per rotation (numeric only)."""
    R = np.asarray(R, dtype=float)
    e = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-2, -1))
    return np.maximum(e, np.abs(np.linalg.det(R) - 1))


def _python_rotation_ok(p: np.ndarray, R: np.ndarray, tol: float) -> bool:
    """Plain-Python test of one pose: finite ``p`` (3,) and ``R`` (3, 3) with
    ``orthonormality_error(R) <= tol``.

    The same arithmetic, in the same order, as the compiled
    :func:`screwkin._compiled.rotation_error` (so both accept exactly the same matrices):
    the entries ``(R^T R)_ij = R_0i R_0j + R_1i R_1j + R_2i R_2j`` and ``det R`` expanded along
    the first row. A NaN or infinite entry of ``R`` makes a diagonal entry of ``R^T R`` NaN or
    infinite, so its comparison fails.
    """
    x, y, z = p.tolist()
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return False
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    return (
        abs(a * a + d * d + g * g - 1.0) <= tol
        and abs(b * b + e * e + h * h - 1.0) <= tol
        and abs(c * c + f * f + i * i - 1.0) <= tol
        and abs(a * b + d * e + g * h) <= tol
        and abs(a * c + d * f + g * i) <= tol
        and abs(b * c + e * f + h * i) <= tol
        and abs(a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) - 1.0) <= tol
    )


#: The compiled check once found (see :func:`_rotation_check`).
_compiled_check: Any = None


def _rotation_check() -> Any:
    """The single-pose test of :class:`Pose`, ``(p, R, tol) -> bool``.

    :func:`screwkin._compiled.pose_ok` (compiled, ~0.25 us) once a compiled fast path has
    imported that module, else its plain-Python twin :func:`_python_rotation_ok` (~0.9 us). Both
    accept exactly the same poses; this keeps ``import screwkin`` and the first ``Pose`` free of
    numba (a 0.2 s import and a 0.1-0.4 s kernel load) for scripts that never use a compiled
    path.
    """
    global _compiled_check
    compiled = getattr(sys.modules.get(_KERNELS), "pose_ok", None)
    if compiled is None:
        return _python_rotation_ok
    _compiled_check = compiled
    return compiled


def _single_rotation_ok(p: np.ndarray, R: np.ndarray, tol: float) -> bool:
    """Finite ``p`` (3,) and ``R`` (3, 3) with ``orthonormality_error(R) <= tol``, by the check
    :class:`Pose` uses (:func:`_rotation_check`)."""
    return (_compiled_check or _rotation_check())(p, R, tol)


def _is_valid_single(p: Any, R: Any) -> bool:
    """True when ``p``, ``R`` are one valid numeric pose already in canonical form (float64,
    C-contiguous, shapes (3,) and (3, 3)); anything else takes the general checks."""
    return (
        type(p) is np.ndarray
        and type(R) is np.ndarray
        and p.shape == (3,)
        and R.shape == (3, 3)
        and p.dtype == np.float64
        and R.dtype == np.float64
        and p.flags.c_contiguous
        and R.flags.c_contiguous
        and (_compiled_check or _rotation_check())(p, R, ROTATION_TOLERANCE)
    )


def _frozen(a: np.ndarray) -> np.ndarray:
    """``a`` as a read-only array the pose owns: a writeable array is copied first (so neither
    the caller's array nor the pose's can change the other), a read-only one is kept."""
    if a.flags.writeable:
        a = a.copy()
        a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class Pose:
    """Pose of the platform frame (u, v, w) in the base frame (x, y, z).

    Parameters
    ----------
    position
        Position of the platform's reference point P in the base frame, metres; ``(3,)`` or a
        batch ``(N, 3)``; or a CasADi ``3 x 1`` expression.
    rotation
        Rotation matrix whose columns are the platform axes u, v, w in the base frame; ``(3, 3)``
        or ``(N, 3, 3)``; or a CasADi ``3 x 3`` expression.

    Numeric rotations must be orthonormal with determinant +1 to within ``1e-8``; symbolic ones
    are taken as given. Numeric arrays are validated once and then held read-only (a writeable
    input is copied), so ``pose.position[2] = nan`` raises ``ValueError`` instead of bypassing
    the checks.

    Raises
    ------
    InvalidInputError
        On wrong shapes, NaN or infinity, a non-orthonormal rotation, or mismatched batch sizes.
    """

    position: Any
    rotation: Any

    def __post_init__(self) -> None:
        if _is_valid_single(self.position, self.rotation):
            # fast path (real-time loops): same acceptance as the checks below
            object.__setattr__(self, "position", _frozen(self.position))
            object.__setattr__(self, "rotation", _frozen(self.rotation))
            return
        p = as_vector(self.position, 3, "position")
        R = as_matrix(self.rotation, (3, 3), "rotation")
        if not is_symbolic(p, R):
            if p.shape[:-1] != R.shape[:-2]:
                raise InvalidInputError(
                    "rotation",
                    f"batch shape {R.shape[:-2]} does not match position batch {p.shape[:-1]}",
                )
            err = orthonormality_error(R)
            if np.any(err > ROTATION_TOLERANCE):
                raise InvalidInputError(
                    "rotation",
                    f"not a rotation matrix (orthonormality/determinant error {np.max(err):.2e} > "
                    f"{ROTATION_TOLERANCE:g}); build it with Pose.from_rotvec or orthonormalise it",
                )
            p, R = _frozen(p), _frozen(R)
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "rotation", R)

    @classmethod
    def from_rotvec(cls, position: Any, rotvec: Any) -> Pose:
        """Pose from a position and a rotation vector (axis times angle, radians)."""
        return cls(position, exp_so3(as_vector(rotvec, 3, "rotvec")))

    @classmethod
    def from_quaternion(cls, position: Any, quaternion: Any) -> Pose:
        """Pose from a position and a unit quaternion in scalar-last order ``[x, y, z, w]``.

        The order of ROS (``geometry_msgs/Quaternion``) and of
        :meth:`scipy.spatial.transform.Rotation.from_quat`. With ``q = [v; w]``, ``|q| = 1``,

        .. math:: R = (w^2 - v^T v) I + 2 v v^T + 2 w [v]_\\times .

        ``q`` and ``-q`` give the same rotation. The quaternion is normalised first, so a
        quaternion rounded to a few digits is accepted; ``(4,)`` or a batch ``(N, 4)``, or a
        CasADi ``4 x 1`` expression (taken as unit).

        Raises
        ------
        InvalidInputError
            On a wrong shape, NaN or infinity, or a norm below ``1e-6``.
        """
        if is_symbolic(quaternion):
            q = as_vector(quaternion, 4, "quaternion")
            v, w = q[0:3], q[3]
            R = (w * w - ca.dot(v, v)) * ca.DM.eye(3) + 2 * ca.mtimes(v, v.T) + 2 * w * ca.skew(v)
            return cls(position, R)
        q = as_vector(quaternion, 4, "quaternion")
        norm = np.linalg.norm(q, axis=-1, keepdims=True)
        if np.any(norm < 1e-6):
            raise InvalidInputError(
                "quaternion", "has (nearly) zero norm; give a unit quaternion [x, y, z, w]"
            )
        q = q / norm
        v, w = q[..., :3], q[..., 3]
        R = (
            (w * w - np.einsum("...i,...i->...", v, v))[..., None, None] * np.eye(3)
            + 2 * v[..., :, None] * v[..., None, :]
            + 2 * w[..., None, None] * hat(v)
        )
        return cls(position, R)

    def as_quaternion(self) -> np.ndarray:
        """The orientation as a unit quaternion ``[x, y, z, w]`` (scalar last), with ``w >= 0``.

        ``(4,)`` for a single pose, ``(N, 4)`` for a batch (numeric poses only). Computed by
        Shepperd's method: the largest of ``4 w^2 = 1 + tr R`` and ``4 x_i^2 = 1 + 2 R_ii - tr R``
        gives that component by a square root and the others from the off-diagonal sums and
        differences, so the result is accurate to rounding at every angle.

        Raises
        ------
        InvalidInputError
            For a symbolic pose.
        """
        if self.is_symbolic:
            raise InvalidInputError("pose", "as_quaternion needs a numeric pose")
        R = np.asarray(self.rotation, dtype=float)
        tr = np.trace(R, axis1=-2, axis2=-1)
        d = np.einsum("...ii->...i", R)
        cand = np.concatenate([(1 + 2 * d - tr[..., None]), (1 + tr)[..., None]], axis=-1)
        k = np.argmax(cand, axis=-1)
        s = 2 * np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], -1)[..., 0], 0.0))
        a = R[..., 2, 1] - R[..., 1, 2]
        b = R[..., 0, 2] - R[..., 2, 0]
        c = R[..., 1, 0] - R[..., 0, 1]
        xy = R[..., 0, 1] + R[..., 1, 0]
        xz = R[..., 0, 2] + R[..., 2, 0]
        yz = R[..., 1, 2] + R[..., 2, 1]
        by_k = np.stack(
            [
                np.stack([s * s / 4, xy, xz, a], -1),  # x largest
                np.stack([xy, s * s / 4, yz, b], -1),  # y largest
                np.stack([xz, yz, s * s / 4, c], -1),  # z largest
                np.stack([a, b, c, s * s / 4], -1),  # w largest
            ],
            -2,
        )
        q = np.take_along_axis(by_k, k[..., None, None], -2)[..., 0, :] / s[..., None]
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
        return np.where(q[..., 3:4] < 0, -q, q)

    @classmethod
    def identity(cls) -> Pose:
        """The pose that puts the platform frame on the base frame."""
        return cls(np.zeros(3), np.eye(3))

    @property
    def is_symbolic(self) -> bool:
        """True when the pose holds CasADi expressions."""
        return is_symbolic(self.position, self.rotation)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Leading batch shape of a numeric pose (``()`` for a single pose)."""
        return () if self.is_symbolic else self.position.shape[:-1]

    def __len__(self) -> int:
        if self.batch_shape == ():
            raise TypeError("a single Pose has no length")
        return self.batch_shape[0]

    def __getitem__(self, index: Any) -> Pose:
        if self.batch_shape == ():
            raise TypeError("a single Pose cannot be indexed")
        return Pose(self.position[index], self.rotation[index])

    def rotvec(self) -> Any:
        """Rotation vector of the orientation (radians)."""
        return log_so3(self.rotation)

    def apply(self, point: Any) -> Any:
        """Base-frame coordinates of a point given in platform coordinates."""
        if is_symbolic(self.rotation, point):
            return self.position + ca.mtimes(self.rotation, point)
        return self.position + np.einsum("...ij,...j->...i", self.rotation, point)

    def compose(self, other: Pose) -> Pose:
        """``self * other``: first ``other``, then ``self`` (frames chained)."""
        if self.is_symbolic or other.is_symbolic:
            return Pose(self.apply(other.position), ca.mtimes(self.rotation, other.rotation))
        return Pose(self.apply(other.position), self.rotation @ other.rotation)

    def inverse(self) -> Pose:
        """The inverse rigid transformation."""
        if self.is_symbolic:
            Rt = self.rotation.T
            return Pose(-ca.mtimes(Rt, self.position), Rt)
        Rt = np.swapaxes(self.rotation, -1, -2)
        return Pose(-np.einsum("...ij,...j->...i", Rt, self.position), Rt)

    def integrate(self, twist: Any, dt: float) -> Pose:
        """Move by the platform twist ``[omega; v_P]`` for ``dt`` seconds (left increment)."""
        tw = as_vector(twist, 6, "twist")
        if self.is_symbolic or is_symbolic(tw):
            return Pose(
                self.position + dt * tw[3:6], ca.mtimes(exp_so3(dt * tw[0:3]), self.rotation)
            )
        return Pose(self.position + dt * tw[..., 3:6], exp_so3(dt * tw[..., 0:3]) @ self.rotation)

    def error_to(self, target: Pose) -> Any:
        """Twist-like error ``[log(R_t R^T); p_t - p]`` that moves this pose onto ``target``.

        Integrating this error as a twist for one second, ``self.integrate(e, 1)``, gives
        ``target`` exactly.
        """
        if self.is_symbolic or target.is_symbolic:
            return ca.vertcat(
                log_so3(ca.mtimes(target.rotation, self.rotation.T)),
                target.position - self.position,
            )
        Rerr = target.rotation @ np.swapaxes(self.rotation, -1, -2)
        return np.concatenate([log_so3(Rerr), target.position - self.position], axis=-1)

    def __repr__(self) -> str:
        if self.is_symbolic:
            return f"Pose(position={self.position}, rotation={self.rotation})"
        if self.batch_shape:
            return f"Pose(batch of {self.batch_shape})"
        position = np.array2string(self.position, precision=4)
        rotvec = np.array2string(self.rotvec(), precision=4)
        return f"Pose(position={position}, rotvec={rotvec})"
