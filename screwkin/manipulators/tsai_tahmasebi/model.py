"""The Tsai-Tahmasebi six-dof parallel manipulator (section 4 of the reference paper).

Three inextensible limbs ``A_i B_i`` of length ``L_i``. Each foot ``A_i`` is a spherical joint
carried by a planar two-dof motor on the base plane ``z = 0``; each top ``B_i`` is a revolute
joint on the platform, with axis ``e_i`` in the platform plane. The limb is perpendicular to its
revolute axis. Motor coordinates are ``q = [A_1x, A_1y, A_2x, A_2y, A_3x, A_3y]``.

Geometry (platform frame ``(u, v, w)`` at the reference point ``P``, the platform frame origin)
----------------------------------------------------------------------------------------------
``b_i`` (rows of ``platform_points``) in the ``u-v`` plane, unit ``e_i`` in the ``u-v`` plane,
``L_i``, branches ``sigma_i in {+1, -1}`` and the design constants
``kappa_i = sign((z x e_i) . b_i)`` (``+1`` when the product is zero, i.e. a radial axis).

Inverse kinematics at the pose ``(p, R)``
-----------------------------------------
.. math::

    B_i = p + R b_i,\\quad s_{6,i} = R e_i,\\quad
    \\hat u_i = \\kappa_i \\frac{z \\times s_{6,i}}{|z \\times s_{6,i}|},\\quad
    \\hat w_i = s_{6,i} \\times \\hat u_i ,

    A_i = B_i + L_i(\\sigma_i \\cos\\varphi_i\\, \\hat u_i + \\sin\\varphi_i\\, \\hat w_i),\\quad
    \\sin\\varphi_i = -\\frac{B_{iz}}{L_i \\hat w_{iz}},\\quad
    \\cos\\varphi_i = +\\sqrt{1 - \\sin^2\\varphi_i} .

The foot lies on the circle of radius ``L_i`` about ``B_i`` in the plane perpendicular to
``s6_i``; it is reachable iff ``|B_iz| <= L_i |w_iz|`` (with ``|w_iz| = |z x s6_i|``). Branch
``+1`` puts the foot outwards (for the level symmetric platform ``(A_i - B_i) . o_i > 0``, with
``o_i`` the outward direction of ``B_i``). With ``d_i = B_i - A_i``, ``s5_i = d_i / L_i`` and
``n_i = s5_i x s6_i`` (unit), one has ``n_iz = sigma_i cos(phi_i) w_iz``.

Margins (dimensionless, in ``[0, 1]``)
--------------------------------------
* Inverse, per limb: ``m_inv,i = |n_iz|``, the cosine between the normal of the limb plane
  ``H_i`` and the base normal. ``J_q`` is singular iff some ``m_inv,i = 0``.
* Forward: the rows ``[(A_i - P) x s / Lc, s]`` for ``s in {s5_i, s6_i}`` (two orthonormal lines
  of limb ``i``'s reciprocal pencil, moments divided by the characteristic length ``Lc``) stacked
  into ``M``; ``m_fwd = |det M| / prod_i sqrt(det(M_i M_i^T))``
  (:func:`screwkin.singularity.pencil_margin`). Independent of the lines chosen in each pencil,
  of a rotation of the base about ``z`` and of a shift in ``x-y``.

Jacobians (eqs. 9-13)
---------------------
Rows ``[((A_i - P) x s_r)^T, s_r^T]`` of ``J_x`` with the paper's reciprocal lines through
``A_i``, ``s_r1 = (y x n)/|y x n| = [n_z, 0, -n_x] / sqrt(1 - n_y^2)`` (reciprocal to every joint
but the ``x`` motor) and ``s_r2 = (n x x)/|n x x| = [0, n_z, -n_y] / sqrt(1 - n_x^2)``, and
``J_q = diag(s_r1 . x, s_r2 . y)`` per limb. The norms are evaluated as
``|y x n| = sqrt(n_x^2 + n_z^2)`` and ``|n x x| = sqrt(n_y^2 + n_z^2)`` (equal for a unit ``n``,
accurate near zero). When ``|y x n| <= PENCIL_EPS`` (``n`` along ``y``, so ``H_i`` is the
``x-z`` plane and every line of the pencil is perpendicular to ``y``) ``s_r1 = x`` is used, which
lies in ``H_i``, is reciprocal to every joint but the ``x`` motor and gives ``J_q`` entry 1;
likewise ``s_r2 = y`` when ``n`` is along ``x``. Both cases are inverse singularities
(``n_z = 0``); the other entry of that ``J_q`` block is then 0. Note that for any vertical
``H_i`` (``n_z = 0``) the paper's two lines both become the vertical line through ``A_i``:
``J_x`` then has two parallel rows although the limb still constrains the platform in two
independent ways (see ``docs/singularities.md``).

Every kinematic method takes numeric poses (single or batched over a leading axis) or CasADi
poses (``SX``/``MX``) from one implementation through :mod:`screwkin.backend`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ... import backend as bk
from ...dynamics import GRAVITY, PlatformInertia, motion_forces
from ...errors import (
    DegenerateGeometryError,
    InvalidInputError,
    UnreachablePoseError,
)
from ...jacobian import MAX_CONDITION
from ...limb import Limb
from ...pose import Pose, hat
from ...singularity import NULLITY_TOLERANCE, pencil_normaliser
from ...singularity import report as singularity_report
from ...statics import resolve_wrench
from .._checks import MAX_STARTS, check_pose, check_solver_settings, single_numeric
from ..base import BatchKinematics, KinematicState, SingularityReport
from ..loop_closure import LoopClosure
from . import _compiled, assembly
from .geometry import (
    COS_PHI_FLOOR,
    GEOMETRY_TOL,
    PENCIL_EPS,
    REACH_ROUNDING,
    SIZE_RANGE,
    SPHERICAL_SWITCH,
    VERTICAL_AXIS_EPS,
)

__all__ = ["MAX_STARTS", "LimbGeometry", "MarginFunctions", "TsaiTahmasebi"]


@dataclass(frozen=True)
class LimbGeometry:
    """Per-limb quantities at one pose, shared by IK, Jacobians and margins.

    Numeric fields are stacked with the limb on the second-to-last axis: ``(..., 3, 3)`` for
    vectors (rows are limbs), ``(..., 3)`` for scalars. Symbolic fields are CasADi matrices
    with one row per limb (``3 x 3`` and ``3 x 1``).

    Attributes
    ----------
    A
        Foot points ``A_i`` in the base frame, metres.
    B
        Revolute joint centres ``B_i = p + R b_i``, metres.
    s5
        Unit limb directions ``(B_i - A_i) / L_i``.
    s6
        Unit revolute axes ``R e_i``.
    n
        Unit normals ``s5_i x s6_i`` of the limb planes ``H_i``.
    cos_phi
        ``cos(phi_i) >= 0`` of the inverse kinematics.
    P
        Reference point ``P`` (the pose position), ``(..., 3)`` or ``3 x 1``.
    """

    A: Any
    B: Any
    s5: Any
    s6: Any
    n: Any
    cos_phi: Any
    P: Any

    def limb(self, i: int) -> tuple[Any, Any, Any, Any, Any]:
        """``(A_i, B_i, s5_i, s6_i, n_i)`` as ``(..., 3)`` arrays or ``3 x 1`` columns."""
        if bk.is_symbolic(self.A):
            return tuple(f[i, :].T for f in (self.A, self.B, self.s5, self.s6, self.n))
        return tuple(f[..., i, :] for f in (self.A, self.B, self.s5, self.s6, self.n))


@dataclass(frozen=True)
class MarginFunctions:
    """CasADi Functions of the margins, for planners.

    Attributes
    ----------
    margins
        ``(p 3x1, R 3x3) -> m 4x1``: ``[m_inv,1, m_inv,2, m_inv,3, m_fwd]``.
    gradients
        ``(p, R) -> G 4x6``: ``dm/dt = G @ [omega; v_P]`` along left increments.
    """

    margins: ca.Function
    gradients: ca.Function


def _positive_length(value: Any, name: str) -> float:
    """``value`` as a positive finite length in metres, else :class:`InvalidInputError`."""
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(name, f"expected a length in metres, got {value!r}") from exc
    if not np.isfinite(x) or x <= 0:
        raise InvalidInputError(name, f"must be positive and finite, got {x}")
    return x


def _check_scale(b: np.ndarray, L: np.ndarray) -> None:
    """Refuse a platform triangle or a limb length outside :data:`.geometry.SIZE_RANGE` metres
    (checked first: the later checks would under- or overflow and blame the shape)."""
    lo, hi = SIZE_RANGE
    size = float(np.max(np.abs(b)))
    if not lo <= size <= hi:
        raise InvalidInputError(
            "platform_points",
            f"the platform size max |b_i| = {size:.3g} m is outside [{lo:g}, {hi:g}] m; give the "
            "joint positions in metres",
        )
    if np.any(lo > L) or np.any(hi < L):
        raise InvalidInputError(
            "limb_lengths",
            f"{L} m is outside [{lo:g}, {hi:g}] m (the range of every limb length); give "
            "them in metres",
        )


def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only float64 copy of ``a``."""
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


class TsaiTahmasebi:
    """The Tsai-Tahmasebi manipulator: three R-S limbs driven by planar motors at the feet.

    Parameters
    ----------
    platform_points
        ``b_i``, the revolute joint centres in the platform frame, metres, ``(3, 3)`` rows; in the
        ``u-v`` plane (third component 0) and not collinear.
    revolute_axes
        ``e_i``, the revolute axis directions in the platform frame, ``(3, 3)`` rows; non-zero, in
        the ``u-v`` plane; normalised here.
    limb_lengths
        ``L_i``, metres, ``(3,)``; positive and finite.
    branches
        ``sigma_i in {+1, -1}``: ``+1`` puts foot ``i`` on the side of ``kappa_i (z x s6_i)``
        (outwards for the symmetric design), ``-1`` on the other side.
    characteristic_length
        ``Lc`` in metres, dividing the moment columns of the forward margin; default the
        circumradius of ``B_1 B_2 B_3``.

    Raises
    ------
    InvalidInputError
        On wrong shapes, NaN, non-positive lengths, points or axes out of the platform plane,
        zero axes, or branches other than +-1.
    DegenerateGeometryError
        If the three platform points are collinear.
    """

    n_motors = 6
    n_limbs = 3
    #: Names of the motor axes, in the order of ``q`` (the x and y motor of each foot).
    motor_names: tuple[str, ...] = tuple(f"foot{i}_{c}" for i in (1, 2, 3) for c in "xy")
    #: Feet on the base plane, driven by the axis pairs ``(2 i, 2 i + 1)`` (:class:`PlanarFeet`).
    n_feet = 3

    def __init__(
        self,
        platform_points: Any,
        revolute_axes: Any,
        limb_lengths: Any,
        branches: Sequence[int] = (1, 1, 1),
        characteristic_length: float | None = None,
    ) -> None:
        b = bk.as_matrix(platform_points, (3, 3), "platform_points")
        e = bk.as_matrix(revolute_axes, (3, 3), "revolute_axes")
        if bk.is_symbolic(b, e) or b.ndim != 2 or e.ndim != 2:
            raise InvalidInputError("platform_points", "expected numeric (3, 3) arrays")
        L = bk.as_vector(limb_lengths, 3, "limb_lengths")
        if bk.is_symbolic(L) or L.ndim != 1:
            raise InvalidInputError("limb_lengths", f"expected 3 numbers, got {limb_lengths!r}")
        if np.any(L <= 0):
            raise InvalidInputError("limb_lengths", f"must be positive, got {L}")
        _check_scale(b, L)
        size = float(np.max(np.linalg.norm(b, axis=-1)))
        if size == 0 or np.any(np.abs(b[:, 2]) > GEOMETRY_TOL * size):
            raise InvalidInputError(
                "platform_points",
                f"must lie in the platform's u-v plane (third components {b[:, 2]} must be 0)",
            )
        area2 = np.linalg.norm(np.cross(b[1] - b[0], b[2] - b[0]))
        if area2 <= GEOMETRY_TOL * size**2:
            raise DegenerateGeometryError(
                "platform_points are collinear: the three revolute joints must span a triangle"
            )
        e_norm = np.linalg.norm(e, axis=-1)
        if np.any(e_norm <= GEOMETRY_TOL):
            raise InvalidInputError("revolute_axes", f"has a zero axis (norms {e_norm})")
        e = e / e_norm[:, None]
        if np.any(np.abs(e[:, 2]) > GEOMETRY_TOL):
            raise InvalidInputError(
                "revolute_axes",
                f"must lie in the platform's u-v plane (third components {e[:, 2]} must be 0)",
            )
        try:
            sigma = np.asarray(branches, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                "branches", f"expected three of +1/-1, got {branches!r}"
            ) from exc
        if sigma.shape != (3,) or not np.all(np.isin(sigma, (1.0, -1.0))):
            raise InvalidInputError("branches", f"expected three of +1/-1, got {branches!r}")
        sides = np.linalg.norm(b - np.roll(b, -1, axis=0), axis=-1)
        circumradius = float(np.prod(sides) / (2 * area2))
        if characteristic_length is None:
            Lc = circumradius
        else:
            Lc = float(characteristic_length)
            if not np.isfinite(Lc) or Lc <= 0:
                raise InvalidInputError(
                    "characteristic_length", f"must be positive and finite, got {Lc}"
                )
        z_cross_e = np.stack([-e[:, 1], e[:, 0], np.zeros(3)], axis=-1)
        kappa = np.sign(np.einsum("ij,ij->i", z_cross_e, b))
        kappa = np.where(kappa == 0, 1.0, kappa)
        # Read-only copies: the reference path, LoopClosure and the packed vector of the compiled
        # path all read these, so none of them may change after construction.
        b, e, L, sigma, kappa = (_frozen(a) for a in (b, e, L, sigma, kappa))
        self.platform_points = b
        self.revolute_axes = e
        self.limb_lengths = L
        self.branches = tuple(int(s) for s in sigma)
        self.sigma = sigma
        self.kappa = kappa
        self.characteristic_length = Lc
        self._explicit_lc = characteristic_length
        self._loop = LoopClosure(b, e, L, Lc)
        self._fast_geometry = _compiled.pack_geometry(b, e, L, sigma, kappa, Lc)
        self._margin_functions: MarginFunctions | None = None

    # -- construction ----------------------------------------------------------------------------

    @classmethod
    def symmetric(
        cls,
        platform_radius: float = 0.1,
        limb_length: float = 0.25,
        branches: Sequence[int] = (1, 1, 1),
        axis_angle: float = 0.0,
    ) -> TsaiTahmasebi:
        """The equilateral design with equal limbs.

        ``b_i`` lie at 90, 210, 330 deg from ``u`` at ``platform_radius`` (m). The revolute axes
        are ``e_i = cos(a) t_i + sin(a) o_i`` with ``t_i = (-sin th_i, cos th_i, 0)`` tangential
        (counter-clockwise), ``o_i = b_i / |b_i|`` outward and ``a = axis_angle`` (rad); the
        default ``a = 0`` is the tangential design of the paper.
        """
        r = _positive_length(platform_radius, "platform_radius")
        length = _positive_length(limb_length, "limb_length")
        for name, value in (("platform_radius", r), ("limb_length", length)):
            if not SIZE_RANGE[0] <= value <= SIZE_RANGE[1]:
                raise InvalidInputError(
                    name,
                    f"{value:.3g} m is outside [{SIZE_RANGE[0]:g}, {SIZE_RANGE[1]:g}] m; give it "
                    "in metres",
                )
        try:
            a = float(axis_angle)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError("axis_angle", f"expected radians, got {axis_angle!r}") from exc
        if not np.isfinite(a):
            raise InvalidInputError("axis_angle", f"must be finite, got {a}")
        th = np.deg2rad([90.0, 210.0, 330.0])
        o = np.stack([np.cos(th), np.sin(th), np.zeros(3)], axis=-1)
        t = np.stack([-np.sin(th), np.cos(th), np.zeros(3)], axis=-1)
        e = t if a == 0.0 else np.cos(a) * t + np.sin(a) * o
        return cls(r * o, e, np.full(3, length), branches)

    def with_branches(self, branches: Sequence[int]) -> TsaiTahmasebi:
        """The same design with other IK branches (same characteristic length)."""
        return TsaiTahmasebi(
            self.platform_points,
            self.revolute_axes,
            self.limb_lengths,
            branches,
            self._explicit_lc,
        )

    @property
    def loop_closure(self) -> LoopClosure:
        """The loop-closure equations of this design (:class:`..loop_closure.LoopClosure`):
        residuals, their Jacobians and the Newton iteration of the forward kinematics."""
        return self._loop

    def geometry_vector(self) -> np.ndarray:
        """``[b_ix, b_iy (6); e_ix, e_iy (6); L_i (3); sigma_i (3); kappa_i (3); Lc]`` (22,).

        Lengths in metres; the third components of ``b_i`` and ``e_i`` are zero by construction
        and not part of the vector (:class:`~screwkin.manipulators.base.GeometryParameters`).
        """
        return np.concatenate(
            [
                self.platform_points[:, :2].reshape(-1),
                self.revolute_axes[:, :2].reshape(-1),
                self.limb_lengths,
                self.sigma,
                self.kappa,
                [self.characteristic_length],
            ]
        )

    def symbolic_twin(self, geometry: Any) -> TsaiTahmasebi:
        """A twin for symbolic poses whose geometry is the 22-vector ``geometry`` (SX).

        The layout is that of :meth:`geometry_vector`; the twin's numeric paths (forward
        kinematics, batch evaluation) are not available.
        """
        g = geometry
        twin = object.__new__(type(self))
        # Per-limb CasADi columns and scalars where the model holds arrays (indexed alike).
        vars(twin).update(
            platform_points=[ca.vertcat(g[2 * i], g[2 * i + 1], 0) for i in range(3)],
            revolute_axes=[ca.vertcat(g[6 + 2 * i], g[7 + 2 * i], 0) for i in range(3)],
            limb_lengths=[g[12 + i] for i in range(3)],
            sigma=[g[15 + i] for i in range(3)],
            kappa=[g[18 + i] for i in range(3)],
            characteristic_length=g[21],
            branches=self.branches,
            _explicit_lc=None,
            _margin_functions=None,
        )
        return twin

    def __repr__(self) -> str:
        return (
            f"TsaiTahmasebi(limb_lengths={self.limb_lengths.tolist()}, branches={self.branches}, "
            f"characteristic_length={self.characteristic_length:.4g})"
        )

    # -- inverse kinematics -----------------------------------------------------------------------

    def limb_geometry(self, pose: Pose, *, _gradient_safe: bool = False) -> LimbGeometry:
        """Foot points and the per-limb quantities of the inverse kinematics (module docstring).

        Raises
        ------
        UnreachablePoseError
            Numeric poses only: naming the first limb that cannot reach (and the batch index),
            with the miss ``|B_iz| - L_i |w_iz|`` in metres.
        """
        pose = check_pose(pose)
        p, R = pose.position, pose.rotation
        symbolic = pose.is_symbolic
        A, B, s5, s6, n, cphi = [], [], [], [], [], []
        for i in range(3):
            L, sigma, kappa = self.limb_lengths[i], self.sigma[i], self.kappa[i]
            Bi = p + bk.matvec(R, self.platform_points[i])
            s6i = bk.matvec(R, self.revolute_axes[i])
            cx, cy = -bk.component(s6i, 1), bk.component(s6i, 0)
            cn = bk.sqrt(cx * cx + cy * cy)
            Bz = bk.component(Bi, 2)
            if not symbolic:
                self._check_reach(i, Bz, cn, pose.batch_shape)
                cn_safe = np.where(cn > VERTICAL_AXIS_EPS, cn, 1.0)
            else:
                cn_safe = cn
            u = bk.vector(kappa * cx / cn_safe, kappa * cy / cn_safe, 0.0 * cx)
            w = bk.cross(s6i, u)
            sphi = -Bz / (L * bk.component(w, 2))
            if not symbolic:
                sphi = np.clip(sphi, -1.0, 1.0)
            if _gradient_safe:
                x = 1 - sphi * sphi
                cos_phi = x / bk.sqrt(bk.fmax(x, COS_PHI_FLOOR**2))
            else:
                cos_phi = bk.sqrt(1 - sphi * sphi)
            Ai = Bi + bk.scale(L * sigma * cos_phi, u) + bk.scale(L * sphi, w)
            s5i = (Bi - Ai) / L
            A.append(Ai)
            B.append(Bi)
            s5.append(s5i)
            s6.append(s6i)
            n.append(bk.cross(s5i, s6i))
            cphi.append(cos_phi)
        rows = bk.stack_rows
        return LimbGeometry(rows(A), rows(B), rows(s5), rows(s6), rows(n), bk.vector(*cphi), p)

    def _check_reach(self, i: int, Bz: np.ndarray, cn: np.ndarray, batch: tuple) -> None:
        L = self.limb_lengths[i]
        vertical = cn <= VERTICAL_AXIS_EPS
        miss = np.abs(Bz) - L * cn
        bad = vertical | (miss > REACH_ROUNDING * L)
        if not np.any(bad):
            return
        where = np.unravel_index(int(np.argmax(bad)), batch) if batch else ()
        at = f" (pose {where[0] if len(where) == 1 else where} of the batch)" if batch else ""
        m = float(miss[where]) if batch else float(miss)
        if bool(vertical[where] if batch else vertical):
            reason = (
                f"its revolute axis is vertical{at}, so the limb plane is undefined; tilt the "
                f"platform away from having axis {i} along z"
            )
        else:
            reach = float((L * cn)[where] if batch else L * cn)
            bz = float(Bz[where] if batch else Bz)
            reason = (
                f"B_{i} is {abs(bz):.4g} m from the motor plane but the limb reaches at most "
                f"{reach:.4g} m in its plane{at}: it misses by {m:.4g} m; lower the platform or "
                f"tilt it so the revolute axis is more horizontal"
            )
        raise UnreachablePoseError(i, reason, m)

    def inverse_kinematics(self, pose: Pose) -> Any:
        """Motor coordinates ``q = [A_1x, A_1y, A_2x, A_2y, A_3x, A_3y]``, metres.

        Returns ``(..., 6)`` for numeric poses, a ``6 x 1`` expression for CasADi poses.

        Raises
        ------
        UnreachablePoseError
            If a limb cannot reach (numeric poses), naming the limb and the miss in metres.
        InvalidInputError
            If ``pose`` is not a :class:`~screwkin.pose.Pose`.
        """
        g = self.limb_geometry(pose)
        if bk.is_symbolic(g.A):
            return ca.vertcat(*[g.A[i, k] for i in range(3) for k in range(2)])
        return g.A[..., :2].reshape((*g.A.shape[:-2], 6))

    def reach_arguments(self, pose: Pose) -> Any:
        """Per limb ``cos^2(phi_i) = 1 - B_iz^2 / (L_i^2 |z x s6_i|^2)``, the IK's square root.

        Non-negative exactly where limb ``i`` reaches the pose (:class:`LimbReach`);
        ``(..., 3)`` numeric (``-inf`` where the revolute axis is vertical, never NaN) or a
        ``3 x 1`` expression. Never raises for an unreachable pose.
        """
        pose = check_pose(pose)
        p, R = pose.position, pose.rotation
        out = []
        for i in range(3):
            Bz = bk.component(p + bk.matvec(R, self.platform_points[i]), 2)
            s6 = bk.matvec(R, self.revolute_axes[i])
            h2 = bk.component(s6, 0) ** 2 + bk.component(s6, 1) ** 2
            L2 = self.limb_lengths[i] ** 2
            if pose.is_symbolic:
                out.append(1 - Bz**2 / (L2 * h2))
            else:
                ratio = np.divide(Bz**2, L2 * h2, out=np.full(np.shape(h2), np.inf), where=h2 > 0)
                out.append(1 - ratio)
        return ca.vertcat(*out) if pose.is_symbolic else np.stack(out, axis=-1)

    def limb_base_cosines(self, pose: Pose) -> Any:
        """Per limb ``s5_iz``, the cosine between limb ``i`` and the base normal at ``A_i``.

        The spherical joint's cone angle is its arccosine (:class:`SphericalJointCones`);
        ``(..., 3)`` or ``3 x 1``. Raises :class:`UnreachablePoseError` like the IK.
        """
        s5 = self.limb_geometry(pose).s5
        return s5[:, 2] if bk.is_symbolic(s5) else s5[..., 2]

    # -- Jacobians --------------------------------------------------------------------------------

    def jacobians(self, pose: Pose, geometry: LimbGeometry | None = None) -> tuple[Any, Any]:
        """Closed-form ``(J_x, J_q)`` of eqs. (9)-(13), ``J_x xdot = J_q qdot``.

        ``J_x`` is ``(..., 6, 6)`` acting on ``xdot = [omega; v_P]``; ``J_q`` is ``(..., 6, 6)``
        diagonal. See the module docstring for the lines used and the 0/0 fallbacks.
        ``geometry`` may be passed to reuse :meth:`limb_geometry`.
        """
        g = self.limb_geometry(pose) if geometry is None else geometry
        rows, entries = [], []
        for i in range(3):
            A, _, _, _, n = g.limb(i)
            nx, ny, nz = (bk.component(n, k) for k in range(3))
            a = A - g.P
            d1 = bk.sqrt(nx * nx + nz * nz)
            d2 = bk.sqrt(ny * ny + nz * nz)
            ok1, ok2 = d1 > PENCIL_EPS, d2 > PENCIL_EPS
            d1s, d2s = bk.where(ok1, d1, 1.0), bk.where(ok2, d2, 1.0)
            j1 = bk.where(ok1, nz / d1s, 1.0)
            j2 = bk.where(ok2, nz / d2s, 1.0)
            zero = 0.0 * nx
            sr1 = bk.vector(j1, zero, bk.where(ok1, -nx / d1s, 0.0))
            sr2 = bk.vector(zero, j2, bk.where(ok2, -ny / d2s, 0.0))
            rows += [bk.concat(bk.cross(a, sr1), sr1), bk.concat(bk.cross(a, sr2), sr2)]
            entries += [j1, j2]
        return bk.stack_rows(rows), bk.diag(entries)

    # -- general assembly --------------------------------------------------------------------------

    def joint_screws(self, pose: Pose, geometry: LimbGeometry | None = None) -> list[list[Any]]:
        """The six unit joint screws of each limb (list above eq. 8), about ``P``.

        ``S1 = [0; x]``, ``S2 = [0; y]`` (the motors, prismatic), ``S3, S4, S5`` the spherical
        joint at ``A_i`` as three revolutes with ``s3 = x``, ``s5 = s5_i`` (the limb axis) and
        ``s4 = (s5 x s3) / |s5 x s3|`` (the paper forgets to normalise), ``S6`` the revolute at
        ``B_i``; revolute screws are ``[s; (a - P) x s]`` with ``a`` a point on the axis. When the
        limb is nearly along ``x`` (``|s5 x x| < SPHERICAL_SWITCH``) the triple would be close to
        coplanar, so ``s3 = y`` is used instead (any non-coplanar triple through ``A_i`` spans
        the same three-system).
        """
        g = self.limb_geometry(pose) if geometry is None else geometry
        limbs = []
        for i in range(3):
            A, B, s5, s6, _ = g.limb(i)
            zero = 0.0 * bk.component(s5, 0)
            one = zero + 1.0
            x = bk.vector(one, zero, zero)
            y = bk.vector(zero, one, zero)
            s5x = bk.cross(s5, x)
            use_x = bk.norm(s5x) >= SPHERICAL_SWITCH
            s3 = bk.vector(
                *(bk.where(use_x, bk.component(x, k), bk.component(y, k)) for k in (0, 1, 2))
            )
            s4 = bk.cross(s5, s3)
            s4 = bk.scale(1.0 / bk.norm(s4), s4)
            a, b = A - g.P, B - g.P
            zeros = bk.scale(zero, x)
            limbs.append(
                [
                    bk.concat(zeros, x),
                    bk.concat(zeros, y),
                    bk.concat(s3, bk.cross(a, s3)),
                    bk.concat(s4, bk.cross(a, s4)),
                    bk.concat(s5, bk.cross(b, s5)),
                    bk.concat(s6, bk.cross(b, s6)),
                ]
            )
        return limbs

    def limbs(self, pose: Pose) -> list[Limb]:
        """One :class:`~screwkin.limb.Limb` per leg: the six screws of :meth:`joint_screws`,
        actuated joints ``(0, 1)`` (the two motor axes), reference point ``P`` so that
        ``parallel_jacobians(m.limbs(pose))`` acts on ``xdot = [omega; v_P]``. One pose."""
        pose = check_pose(pose)
        if pose.batch_shape != ():
            raise InvalidInputError("pose", "limbs() takes one pose, not a batch")
        return [Limb(s, (0, 1)) for s in self.joint_screws(pose)]

    # -- margins ----------------------------------------------------------------------------------

    def inverse_margins(self, pose: Pose, geometry: LimbGeometry | None = None) -> Any:
        """Per-limb inverse margins ``|n_iz|``, ``(..., 3)`` or ``3 x 1``; each in ``[0, 1]``."""
        g = self.limb_geometry(pose) if geometry is None else geometry
        if bk.is_symbolic(g.n):
            return bk.fabs(g.n[:, 2])
        return np.abs(g.n[..., 2])

    def forward_rows(self, pose: Pose, geometry: LimbGeometry | None = None) -> list[tuple]:
        """The rows ``[(A_i - P) x s / Lc, s]``, ``s in (s5_i, s6_i)``, one pair per limb."""
        g = self.limb_geometry(pose) if geometry is None else geometry
        blocks = []
        for i in range(3):
            A, _, s5, s6, _ = g.limb(i)
            a = (A - g.P) / self.characteristic_length
            blocks.append((bk.concat(bk.cross(a, s5), s5), bk.concat(bk.cross(a, s6), s6)))
        return blocks

    def forward_margin(self, pose: Pose, geometry: LimbGeometry | None = None) -> Any:
        r"""Forward margin ``|det M| / prod_i sqrt(det G_i)`` in ``[0, 1]``; ``(...)`` or scalar.

        Equal to :func:`~screwkin.singularity.pencil_margin` of :meth:`forward_rows`, but the
        6x6 determinant is reduced to a 4x4 one. ``det M`` does not change when the moments are
        taken about ``A_1`` instead of ``P`` (a unimodular change of columns); then limb 1's rows
        are ``[0; s5_1]`` and ``[0; s6_1]``. Writing the direction columns in the right-handed
        orthonormal frame ``(s5_1, s6_1, n_1)`` (a rotation) and expanding along those two rows
        leaves

        .. math:: \det M = \det N, \qquad N = \begin{bmatrix}
                  ((A_j - A_1) \times s)^T / L_c & s \cdot n_1 \end{bmatrix}_{
                  s \in \{s_{5,j},\, s_{6,j}\},\ j = 2, 3} \quad (4 \times 4),

        about 80 operations instead of some 2000 for CasADi's symbolic 6x6 determinant, which
        keeps the trajectory optimiser's Hessians small. The Gram determinants ``G_i`` keep the
        moments about ``P``, as the definition says.
        """
        g = self.limb_geometry(pose) if geometry is None else geometry
        A1, _, _, _, n1 = g.limb(0)
        rows = []
        for j in (1, 2):
            A, _, s5, s6, _ = g.limb(j)
            a = (A - A1) / self.characteristic_length
            for s in (s5, s6):
                rows.append(bk.concat(bk.cross(a, s), bk.vector(bk.dot(s, n1))))
        normaliser = pencil_normaliser(self.forward_rows(pose, g))
        return bk.fabs(bk.det(bk.stack_rows(rows))) / normaliser

    def margin_functions(self) -> MarginFunctions:
        """Cached CasADi Functions of ``[m_inv,1..3, m_fwd]`` and their twist gradients (4x6).

        The gradient is ``d m(exp(t[omega]x) R, p + t v) / dt`` at ``t = 0``, built by
        differentiating the margins at ``(p + v, (I + [omega]x) R)`` at ``(omega, v) = 0`` (the
        first-order term of the left increment). At an inverse singularity on the reach limit
        (``cos(phi_i) = 0``) the true gradient is unbounded; the gradient Function then returns
        large finite values (see :data:`COS_PHI_FLOOR`), never NaN.
        """
        if self._margin_functions is None:
            p = ca.SX.sym("p", 3)
            R = ca.SX.sym("R", 3, 3)
            xi = ca.SX.sym("xi", 6)
            moved = Pose(p + xi[3:6], R + ca.mtimes(hat(xi[0:3]), R))
            g = self.limb_geometry(moved)
            m = ca.vertcat(self.inverse_margins(moved, g), self.forward_margin(moved, g))
            m0 = ca.substitute(m, xi, ca.DM.zeros(6))
            gs = self.limb_geometry(moved, _gradient_safe=True)
            ms = ca.vertcat(self.inverse_margins(moved, gs), self.forward_margin(moved, gs))
            G = ca.substitute(ca.jacobian(ms, xi), xi, ca.DM.zeros(6))
            self._margin_functions = MarginFunctions(
                ca.Function("tt_margins", [p, R], [m0], ["p", "R"], ["m"]),
                ca.Function("tt_margin_gradients", [p, R], [G], ["p", "R"], ["G"]),
            )
        return self._margin_functions

    def margin_gradients(self, pose: Pose) -> np.ndarray:
        """``G`` with ``dm/dt = G @ [omega; v_P]`` for ``m = [m_inv,1..3, m_fwd]``: ``(..., 4, 6)``.

        Raises
        ------
        UnreachablePoseError
            If the pose is unreachable (so the margins are undefined there).
        """
        pose = check_pose(pose)
        if pose.is_symbolic:
            raise InvalidInputError("pose", "margin_gradients is numeric; use margin_functions()")
        self.limb_geometry(pose)
        fn = self.margin_functions().gradients
        if pose.batch_shape == ():
            return np.asarray(fn(pose.position, pose.rotation))
        p = pose.position.reshape(-1, 3)
        R = pose.rotation.reshape(-1, 3, 3)
        out = fn.map(p.shape[0])(p.T, np.concatenate(list(R), axis=1))
        G = np.asarray(out).reshape(4, p.shape[0], 6).transpose(1, 0, 2)
        return G.reshape((*pose.batch_shape, 4, 6))

    # -- singularity ------------------------------------------------------------------------------

    def loop_closure_jacobians(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Basis-free ``(Phi_x, Phi_q)`` of the closure equations at the IK of ``pose``.

        ``Phi_x`` acts on ``[Lc omega; v_P]``; see :mod:`.loop_closure`. Numeric only.
        """
        pose = check_pose(pose)
        if pose.is_symbolic:
            raise InvalidInputError(
                "pose", "loop_closure_jacobians is numeric; pass a Pose of float arrays"
            )
        return self._closure_jacobians(pose, self.limb_geometry(pose))

    def _closure_jacobians(
        self, pose: Pose, geometry: LimbGeometry
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(Phi_x, Phi_q)`` at the feet ``(A_ix, A_iy, 0)`` of an already built geometry."""
        A = geometry.A
        q = A[..., :2].reshape((*A.shape[:-2], 6))
        return self._loop.jacobians(pose.position, pose.rotation, self._loop.feet(q))

    def singularity(self, pose: Pose, tolerance: float = NULLITY_TOLERANCE) -> SingularityReport:
        """Margins, kind and nullities at one numeric pose.

        The nullities come from the singular values (threshold ``tolerance``) of the
        row-normalised loop-closure Jacobians ``Phi_q`` (motor velocities that leave the platform
        still) and ``Phi_x`` (platform twists allowed with the motors locked); no screw basis is
        involved. ``kind`` follows them: ``"inverse"`` when ``jq_nullity > 0``, ``"forward"``
        when ``jx_nullity > 0``, ``"combined"`` when both, else ``"regular"``, so ``kind`` and
        the nullities never disagree (the margins are smooth distances on another scale; see
        :class:`~screwkin.singularity.SingularityReport`).
        """
        pose = single_numeric(pose, "singularity()")
        g = self.limb_geometry(pose)
        m_inv = self.inverse_margins(pose, g)
        m_fwd = float(self.forward_margin(pose, g))
        Phi_x, Phi_q = self._closure_jacobians(pose, g)
        return singularity_report(m_inv, m_fwd, Phi_x, Phi_q, tolerance)

    # -- one call for the planner -----------------------------------------------------------------

    def evaluate(self, pose: Pose, gradients: bool = False, *, fast: bool = True) -> KinematicState:
        """IK, Jacobians and margins (and optionally margin gradients) at one numeric pose.

        ``fast=True`` (default) runs the compiled kernel of :mod:`._compiled` (analytic
        gradients); ``fast=False`` this reference implementation. The two agree to ``~1e-15``
        relative where every limb is well inside its reach, and to
        ``|dq_i| <= 1e-14 + 4 L_i eps / max(cos phi_i, sqrt(eps))`` metres in general: at the
        reach limit (``cos phi_i = 0``, the limb fully stretched in its plane) the square root
        ``cos phi = sqrt(1 - sin^2 phi)`` turns a few ulps of rounding in ``sin phi`` into
        ``~L sqrt(eps) ~ 4e-9 L`` in the foot position (``tests/test_tt_fast.py``).
        """
        if fast and (state := _compiled.state(self, pose, gradients)) is not None:
            return state
        pose = single_numeric(pose, "evaluate()")
        g = self.limb_geometry(pose)
        Jx, Jq = self.jacobians(pose, g)
        return KinematicState(
            q=g.A[:, :2].reshape(6),
            Jx=Jx,
            Jq=Jq,
            inverse_margins=self.inverse_margins(pose, g),
            forward_margin=float(self.forward_margin(pose, g)),
            margin_gradients=self.margin_gradients(pose) if gradients else None,
        )

    def state_vector(self, pose: Pose, gradients: bool = False) -> np.ndarray:
        """:meth:`evaluate` packed into one fresh float64 array, for real-time callers.

        ``[q (6); J_x (36); J_q (36); inverse_margins (3); forward_margin (1);
        margin_gradients (24)]``, matrices row-major, the gradients zeros unless requested
        (the layout :class:`planner.control.rrc.ResolvedRateController` reads). Same values and
        errors
        as :meth:`evaluate`, without building a :class:`KinematicState` (~3 us less a call).
        """
        out = _compiled.state_vector(self, pose, gradients)
        if out is not None:
            return out
        s = self.evaluate(pose, gradients, fast=False)
        G = s.margin_gradients if gradients else np.zeros((4, 6))
        parts = [s.q, s.Jx, s.Jq, s.inverse_margins, [s.forward_margin], G]
        return np.concatenate([np.ravel(np.asarray(a, dtype=float)) for a in parts])

    def evaluate_batch(self, positions: Any, rotations: Any) -> BatchKinematics:
        """IK and both margins of ``N`` poses (compiled, one core): singularity/workspace maps.

        ``positions`` ``(N, 3)``, ``rotations`` ``(N, 3, 3)`` or one ``(3, 3)`` for all. Never
        raises for unreachable poses: they get ``reachable = False`` and ``q``, margins 0.
        """
        return _compiled.batch(self, positions, rotations)

    # -- forward kinematics -----------------------------------------------------------------------

    def forward_kinematics(
        self,
        q: Any,
        guess: Pose,
        *,
        tolerance: float = 1e-12,
        max_iterations: int = 50,
        fast: bool = True,
    ) -> Pose:
        """The assembly with motor coordinates ``q`` reached by trust-region Newton from ``guess``.

        Solves the loop-closure equations (:class:`.loop_closure.LoopClosure`) for the pose with
        left-increment twist updates and Powell's dogleg trust region
        (:mod:`.._trust_region`): near a regular assembly the full Newton step
        ``-Phi_x^-1 phi`` is taken, so the convergence is quadratic even when ``Phi_x`` is
        ill-conditioned (near a forward singularity), and the trust region (first radius ``Lc``)
        keeps the iterate in the basin of the guess (its assembly mode). ``q`` is ``(6,)`` with a
        single guess, or ``(N, 6)`` with a batch of ``N`` guesses. With ``fast=True`` (default) a
        single solve runs the same iteration compiled (:func:`._compiled.solve_forward`);
        failures and batches take this reference path.

        Parameters
        ----------
        q
            Motor coordinates (foot positions), metres.
        guess
            Numeric pose(s), batch shape ``q.shape[:-1]``.
        tolerance
            Convergence threshold on the max-norm of the closure residual, metres; positive and
            finite (a tolerance below the rounding level, about ``1e-14`` times the largest of
            ``Lc``, the limb lengths and ``|q|``, cannot be met and says so).
        max_iterations
            Trial steps allowed (a rejected step counts), in ``[1, 100000]``.

        Raises
        ------
        ForwardKinematicsError
            If the iteration does not reach ``tolerance`` in ``max_iterations`` or stalls, if
            the feet are too far apart for any assembly, or if the assembly found needs other IK
            branches than this model's (``with_branches`` gives the matching model).
        InvalidInputError
            On a malformed ``q`` or guess, or bad solver settings.
        """
        check_solver_settings(tolerance, max_iterations)
        if fast:  # compiled single-pose path; anything it does not settle falls through
            sol = _compiled.solve_forward(self, q, guess, tolerance, max_iterations)
            if sol is not None:
                return sol
        return assembly.solve_assembly(self, q, guess, tolerance, max_iterations)

    def forward_kinematics_all(
        self,
        q: Any,
        n_starts: int = 64,
        seed: int = 0,
        *,
        any_branch: bool = False,
        tolerance: float = 1e-12,
        max_iterations: int = 200,
    ) -> list[Pose]:
        """All distinct assemblies found by trust-region Newton from ``n_starts`` random poses.

        Starts are uniformly random rotations and positions in a box around the feet's centroid
        (``+-max L_i`` in x, y and z); each runs the compiled iteration of
        :meth:`forward_kinematics`. Every assembly found also gives its mirror image in the base
        plane, ``(S p, S R S)`` with ``S = diag(1, 1, -1)``: the platform joints and axes lie in
        the platform's ``u-v`` plane and the feet in ``z = 0``, so the mirror closes every loop
        with the same ``q`` and the same IK branches. Converged solutions are deduplicated
        (``|dp| / Lc + |log(R_1^T R_2)| < 1e-6``) and sorted by decreasing height. By default
        only assemblies whose IK under this model's branches returns ``q`` are kept
        (``any_branch=True`` keeps every solution of the closure equations).

        What it guarantees: every pose returned closes the loops to ``tolerance`` (and, by
        default, has this model's branches), and the list comes in mirror pairs (an assembly in
        the base plane is its own mirror). It is a multi-start search, not a
        polynomial-continuation solver, so it cannot prove that none is missing; with the
        defaults it finds every assembly that a dense independent multi-start (SciPy least
        squares on a quaternion parametrisation, 600 starts) finds for the designs of
        ``tests/test_fk_robust.py``.

        Raises
        ------
        InvalidInputError
            On a malformed ``q``, ``n_starts`` outside ``[1, MAX_STARTS]`` or bad solver
            settings.
        ForwardKinematicsError
            If the feet are too far apart for any assembly.
        """
        return assembly.all_assemblies(
            self, q, n_starts, seed, any_branch, tolerance, max_iterations
        )

    # -- forces (screwkin.statics, screwkin.dynamics) ----------------------------------------------

    def motor_forces(self, pose: Pose, wrench: Any, max_condition: float = MAX_CONDITION) -> Any:
        """Motor forces whose action on the platform is ``wrench``: ``tau = J_q^T J_F^-T Delta w``.

        ``wrench = [f; m_P]`` (N; N m about P; base frame), ``(6,)``, ``(..., 6)`` or CasADi
        ``6 x 1``; ``tau`` is dual to ``qdot``: ``tau . qdot = f . v_P + m_P . omega``.
        Returns ``(..., 6)`` N, the planar motors' ``x`` and ``y`` forces on the feet (numeric,
        single or batched pose), or a CasADi ``6 x 1`` (:func:`screwkin.statics.resolve_wrench`).
        With a limb's force ``f_i`` on the platform (a line through ``A_i``), ``tau`` of foot
        ``i`` is ``(f_ix, f_iy)``; the base plane carries ``f_iz``.

        Raises
        ------
        SingularConfigurationError
            If ``J_x`` is singular or its scaled condition number exceeds
            ``max_condition`` (a forward singularity: the forces are unbounded).
        """
        return resolve_wrench(self, pose, wrench, max_condition).motor

    def limb_forces(self, pose: Pose, wrench: Any, max_condition: float = MAX_CONDITION) -> Any:
        """Limb forces ``rho = [J_F^-T Delta w]_rho`` along the rows of ``J_x``, N.

        Row ``2 i + k`` is the paper's line ``s_r(k+1),i`` through ``A_i`` (eqs. 10-11), so limb
        ``i`` puts the force ``rho_2i s_r1,i + rho_2i+1 s_r2,i`` on the platform along a line
        through ``A_i``. At limb ``i``'s inverse singularity (``n_z,i = 0``) the two lines
        coincide and ``J_x`` is singular. ``(..., 6)`` or a CasADi ``6 x 1``; errors as
        :meth:`motor_forces`.
        """
        return resolve_wrench(self, pose, wrench, max_condition).limb

    def inverse_dynamics(
        self,
        pose: Pose,
        twist: Any,
        twist_rate: Any,
        inertia: PlatformInertia,
        gravity: Any = GRAVITY,
        external: Any = None,
        carriage_mass: Any = None,
        max_condition: float = MAX_CONDITION,
    ) -> Any:
        """Motor forces for a platform motion: Newton-Euler about P, massless limbs.

        ``twist = [omega; v_P]``, ``twist_rate = [alpha; a_P]`` (its time derivative, ``a_P``
        the acceleration of P), ``inertia`` the platform's :class:`~screwkin.PlatformInertia`,
        ``gravity`` m/s^2 (base frame), ``external`` an optional wrench on the platform
        ``[f_e; m_e]`` (moment about P), ``carriage_mass`` optional point masses (kg, one or one
        per motor axis) moving with the motor coordinates, adding ``m_j qddot_j``.
        Returns ``(..., 6)`` N (the planar motors' forces) or a CasADi ``6 x 1``
        (:func:`screwkin.dynamics.motion_forces`); errors as :meth:`motor_forces`.
        """
        return motion_forces(
            self, pose, twist, twist_rate, inertia, gravity, external, carriage_mass, max_condition
        ).motor
