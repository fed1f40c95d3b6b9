"""The Gough-Stewart platform: six U-P-S legs with actuated prismatic joints.

Geometry
--------
Leg ``i`` joins the universal-joint centre ``A_i`` (``base_points[i]``, base frame) to the
spherical-joint centre ``B_i`` (``platform_points[i]``, platform frame, whose origin is the
platform's reference point P). At the pose ``(p, R)`` the leg vector and length are

.. math:: \\mathbf{b}_i = R\\,\\mathbf{b}^{P}_i, \\qquad
          \\mathbf{d}_i = \\mathbf{p} + \\mathbf{b}_i - \\mathbf{a}_i, \\qquad
          l_i = |\\mathbf{d}_i|, \\qquad \\mathbf{s}_i = \\mathbf{d}_i / l_i .

Jacobian
--------
The U-S dyad of a leg has a one-system of reciprocal screws (section 2.2 of the reference): the
zero-pitch line through both joint centres. It is reciprocal to the five passive joints and its
reciprocal product with the prismatic screw ``[0; s_i]`` is 1, so ``J_q = I`` and, with moments
about P,

.. math:: \\dot l_i = \\mathbf{s}_i\\cdot(\\mathbf{v}_P + \\boldsymbol\\omega\\times\\mathbf{b}_i)
          = [(\\mathbf{b}_i\\times\\mathbf{s}_i)^T\\ \\ \\mathbf{s}_i^T]
          \\begin{bmatrix}\\boldsymbol\\omega\\\\ \\mathbf{v}_P\\end{bmatrix} .

Singularities
-------------
The prismatic screw lies in the span of the other five joints of its leg only when ``l_i = 0``,
so a Gough-Stewart platform has no inverse singularity at any assembled pose:
:meth:`GoughStewart.inverse_margins` returns ones. The forward margin is

.. math:: \\mu_F = \\frac{|\\det M|}{\\prod_i |M_i|}, \\qquad
          M_i = [(\\mathbf{b}_i\\times\\mathbf{s}_i)^T / L\\ \\ \\mathbf{s}_i^T],

with ``L`` the characteristic length (the platform circumradius about P by default). By
Hadamard's inequality ``0 <= mu_F <= 1``; a rigid change of the base frame multiplies ``M`` on the
right by ``diag(Q^T, Q^T)`` and leaves it unchanged.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from ...backend import concat, cross, cross3, is_symbolic, matvec, norm, stack_rows
from ...dynamics import GRAVITY, PlatformInertia, motion_forces
from ...errors import ForwardKinematicsError, InvalidInputError
from ...jacobian import MAX_CONDITION
from ...pose import Pose, exp_so3
from ...singularity import pencil_margin
from ...singularity import report as singularity_report
from ...statics import resolve_wrench
from .._checks import (
    SINGULARITY_TOL,
    characteristic_length_of,
    check_leg_lengths,
    check_pose,
    check_solver_settings,
    check_starts,
    finite_array,
    positive_lengths,
    single_numeric,
    unit_margins,
)
from .._trust_region import ROUNDING
from ..base import KinematicState, SingularityReport
from . import _compiled
from ._compiled import fast_fk
from .geometry import joint_points, symmetric_joints

__all__ = ["GoughStewart"]


def _each(fn: Any, *legs: Any) -> Any:
    """Apply ``fn`` per leg: to the whole ``(..., 6, k)`` arrays, or to each list entry."""
    if isinstance(legs[0], list):
        return [fn(*xs) for xs in zip(*legs, strict=True)]
    return fn(*legs)


def _divide(v: Any, s: Any) -> Any:
    """Vector(s) ``v`` divided by scalar(s) ``s`` (broadcast over the batch)."""
    return v / s if is_symbolic(v, s) else v / s[..., None]


#: Most isolated assemblies a 6-6 Gough-Stewart platform can have (complex count of the general
#: case: Raghavan 1993, Ronga-Vust 1995, Lazard); :meth:`GoughStewart.forward_kinematics_all`
#: stops once it has found this many.
MAX_ASSEMBLIES = 40


def _validated_lengths(lengths: Any) -> np.ndarray:
    arr = finite_array(lengths, (6,), "lengths", "6 leg lengths in metres")
    if np.any(arr <= 0):
        i = int(np.argmin(arr))
        raise InvalidInputError(
            "lengths", f"leg {i} has non-positive length {arr[i]:.6g} m; legs must be positive"
        )
    return arr


class GoughStewart:
    """Six-leg U-P-S parallel manipulator (Gough-Stewart platform).

    Parameters
    ----------
    base_points
        ``(6, 3)`` universal-joint centres ``A_i`` in the base frame, metres.
    platform_points
        ``(6, 3)`` spherical-joint centres ``B_i`` in the platform frame (origin at P), metres.
    characteristic_length
        Length ``L`` (m) dividing the moment columns in the forward margin; default the platform
        circumradius ``max_i |b_i|``.
    home
        Optional nominal pose (a good guess for forward kinematics).

    Raises
    ------
    InvalidInputError
        On wrong shapes, NaN or a non-positive characteristic length.
    DegenerateGeometryError
        If two joint centres of the base (or of the platform) coincide, or all six are collinear.

    Notes
    -----
    Motor coordinates are the leg lengths ``q = l`` (m). Their limits are motor limits and belong
    to the planner, not to this model.
    """

    n_motors: int = 6
    n_limbs: int = 6
    #: Names of the motor axes (the leg lengths), in the order of ``q``.
    motor_names: tuple[str, ...] = tuple(f"leg{i}" for i in range(1, 7))

    def __init__(
        self,
        base_points: Any,
        platform_points: Any,
        *,
        characteristic_length: float | None = None,
        home: Pose | None = None,
    ) -> None:
        self.base_points = joint_points(base_points, "base_points")
        self.platform_points = joint_points(platform_points, "platform_points")
        self.characteristic_length = characteristic_length_of(
            characteristic_length, self.platform_points
        )
        self.home = None if home is None else single_numeric(home, "home")

    @classmethod
    def symmetric(
        cls,
        base_radius: float = 0.25,
        platform_radius: float = 0.15,
        base_half_angle: float = math.radians(10.0),
        platform_half_angle: float = math.radians(10.0),
        height: float = 0.25,
    ) -> GoughStewart:
        """The usual 6-6 hexapod with three pairs of joints on each of two circles.

        Base pair ``k`` (``k = 0, 1, 2``) is centred at ``120 k`` degrees from the base x axis,
        its joints at ``+-base_half_angle`` about that centre; platform pairs are centred at
        ``60 + 120 k`` degrees from the platform u axis, in the plane ``w = 0``. Leg ``2k`` joins
        the base joint at ``120 k - base_half_angle`` to the platform joint at
        ``120 k - 60 + platform_half_angle``, leg ``2k + 1`` the base joint at
        ``120 k + base_half_angle`` to the platform joint at ``120 k + 60 - platform_half_angle``
        (the familiar zig-zag). ``home`` is the platform parallel to the base at ``z = height``.

        Parameters
        ----------
        base_radius, platform_radius
            Radii of the joint circles, metres (> 0).
        base_half_angle, platform_half_angle
            Half the angle between the two joints of a pair, radians, in ``(0, pi/3)``.
        height
            Height of P above the base at the home pose, metres (> 0).
        """
        positive_lengths(height=height)
        base, plat = symmetric_joints(
            base_radius, platform_radius, base_half_angle, platform_half_angle
        )
        return cls(base, plat, home=Pose(np.array([0.0, 0.0, height]), np.eye(3)))

    # ------------------------------------------------------------------ geometry

    def geometry_vector(self) -> np.ndarray:
        """``[a_i (18, rows); b^P_i (18, rows); L]``, metres (37,).

        See :class:`~screwkin.manipulators.base.GeometryParameters`.
        """
        return np.concatenate(
            [
                self.base_points.reshape(-1),
                self.platform_points.reshape(-1),
                [self.characteristic_length],
            ]
        )

    def symbolic_twin(self, geometry: Any) -> GoughStewart:
        """A twin for symbolic poses whose geometry is the 37-vector ``geometry`` (SX),
        laid out as :meth:`geometry_vector`; its numeric paths are not available."""
        g = geometry
        twin = object.__new__(type(self))
        # Per-leg CasADi columns where the model holds (6, 3) arrays (iterated alike).
        vars(twin).update(
            base_points=[g[3 * i : 3 * i + 3] for i in range(6)],
            platform_points=[g[18 + 3 * i : 18 + 3 * i + 3] for i in range(6)],
            characteristic_length=g[36],
            home=None,
        )
        return twin

    def _legs(self, pose: Pose) -> tuple[Any, Any]:
        """``b_i = R b^P_i`` and ``d_i = p + b_i - a_i`` for the six legs.

        Numeric poses give ``(..., 6, 3)`` arrays: the leg index is one more leading batch axis,
        so the backend operations below apply to all legs at once. Symbolic poses give lists of
        six ``3 x 1`` columns. :func:`_each` hides the difference.
        """
        p, R = pose.position, pose.rotation
        if pose.is_symbolic:
            bs = [matvec(R, bp) for bp in self.platform_points]
            return bs, [p + b - a for b, a in zip(bs, self.base_points, strict=True)]
        b = np.swapaxes(R @ self.platform_points.T, -1, -2)
        return b, p[..., None, :] + b - self.base_points

    def inverse_kinematics(self, pose: Pose) -> Any:
        """Leg lengths ``l_i = |p + R b_i - a_i|``, metres.

        Parameters
        ----------
        pose
            A numeric pose (single or batched ``(...)``) or a CasADi pose.

        Returns
        -------
        numpy.ndarray or casadi.SX
            ``(..., 6)`` leg lengths, or a ``6 x 1`` expression.

        Raises
        ------
        UnreachablePoseError
            If a leg would have zero length (its joint centres coincide).
        """
        pose = check_pose(pose)
        _, d = self._legs(pose)
        lengths = _each(norm, d)
        if not isinstance(lengths, list):
            check_leg_lengths(lengths)
        return ca.vertcat(*lengths) if isinstance(lengths, list) else lengths

    def _rows(self, pose: Pose, scale: float = 1.0) -> Any:
        """Rows ``[(b_i x s_i)^T / scale, s_i^T]``: ``(..., 6, 6)`` or a list of six columns."""
        b, d = self._legs(pose)
        lengths = _each(norm, d)
        if not isinstance(lengths, list):
            check_leg_lengths(lengths)

        def row(b: Any, d: Any, li: Any) -> Any:
            s = _divide(d, li)
            return concat(cross(b, s) / scale, s)

        return _each(row, b, d, lengths)

    def jacobians(self, pose: Pose) -> tuple[Any, Any]:
        """Closed-form ``(J_x, J_q)`` with ``J_x xdot = J_q ldot``.

        ``J_x`` row ``i`` is the leg line with moment about P, halves swapped:
        ``[(b_i x s_i)^T, s_i^T]``; ``J_q = I``.

        Returns
        -------
        tuple
            ``(..., 6, 6)`` arrays (the batch of the pose), or ``6 x 6`` CasADi matrices.
        """
        pose = check_pose(pose)
        rows = self._rows(pose)
        Jx = stack_rows(rows) if isinstance(rows, list) else rows
        if is_symbolic(Jx):
            return Jx, type(Jx).eye(6)
        return Jx, np.broadcast_to(np.eye(6), Jx.shape).copy()

    def limbs(self, pose: Pose) -> list[Any]:
        """The six legs as :class:`~screwkin.limb.Limb` objects (numeric single pose).

        Joint screws, base to platform, with moments about P (base orientation): the universal
        joint as two revolutes through ``A_i`` (axes ``u_i, w_i`` orthonormal and perpendicular
        to the leg), the prismatic joint ``[0; s_i]`` (actuated, index 2), and the spherical
        joint as three revolutes through ``B_i`` along ``u_i, w_i, s_i``.
        """
        from ...limb import Limb

        pose = single_numeric(pose, "limbs")
        out = []
        bs, ds = self._legs(pose)
        lengths = np.linalg.norm(ds, axis=1)
        check_leg_lengths(lengths)
        for b, d, li in zip(bs, ds, lengths, strict=True):  # rows of (6, 3) arrays
            s = d / li
            u = cross3(s, np.eye(3)[int(np.argmin(np.abs(s)))])
            u /= np.linalg.norm(u)
            w = cross3(s, u)
            a_rel = b - d  # A_i - P
            screws = [
                np.concatenate([u, cross3(a_rel, u)]),
                np.concatenate([w, cross3(a_rel, w)]),
                np.concatenate([np.zeros(3), s]),
                np.concatenate([u, cross3(b, u)]),
                np.concatenate([w, cross3(b, w)]),
                np.concatenate([s, cross3(b, s)]),
            ]
            out.append(Limb(np.array(screws), (2,)))
        return out

    # ------------------------------------------------------------------ margins

    def inverse_margins(self, pose: Pose) -> Any:
        """Per-leg inverse margins: ones.

        A U-P-S leg with an actuated prismatic joint reaches an inverse singularity only when
        its length is zero (then ``[0; s_i]`` is undefined), which :meth:`inverse_kinematics`
        already rejects; so every assembled pose has margin 1 for every leg.

        Returns
        -------
        ``(..., 6)`` ones, or a ``6 x 1`` CasADi constant.
        """
        pose = check_pose(pose)
        if not pose.is_symbolic:
            self.inverse_kinematics(pose)
        return unit_margins(pose, 6)

    def forward_margin(self, pose: Pose) -> Any:
        """``|det M| / prod_i |M_i|`` with ``M`` = ``J_x`` with its first three columns over L.

        Dimensionless, in ``[0, 1]``, zero exactly at forward (direct) singularities, unchanged
        by any rigid change of the base frame: the pencil margin
        (:func:`screwkin.singularity.pencil_margin`) of six one-row blocks.

        Returns
        -------
        ``(...)`` array, or a scalar CasADi expression.
        """
        pose = check_pose(pose)
        rows = self._rows(pose, self.characteristic_length)
        if not isinstance(rows, list):
            rows = [rows[..., i, :] for i in range(6)]
        return pencil_margin([(r,) for r in rows])

    # ------------------------------------------------------------------ numeric fast path

    def loop_closure_derivatives(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Derivatives of the loop closures ``f_i = |p + R b_i - a_i|^2 - l_i^2`` (no screws).

        Along a platform twist ``[omega; v_P]`` (left increments) and leg rates ``ldot``,

        .. math:: \\dot f_i = 2\\,(\\mathbf{b}_i\\times\\mathbf{d}_i)\\cdot\\boldsymbol\\omega
                  + 2\\,\\mathbf{d}_i\\cdot\\mathbf{v}_P - 2\\,l_i\\,\\dot l_i .

        Returns
        -------
        (F_x, F_q)
            ``(6, 6)`` each: ``fdot = F_x xdot + F_q ldot``.
        """
        pose = single_numeric(pose, "loop_closure_derivatives")
        b, d = self._legs(pose)
        Fx = 2.0 * np.concatenate([cross3(b, d), d], axis=1)
        Fq = -2.0 * np.diag(np.linalg.norm(d, axis=1))
        return Fx, Fq

    def singularity(self, pose: Pose, tolerance: float = SINGULARITY_TOL) -> SingularityReport:
        """Margins, kind and basis-free nullities at one numeric pose.

        The nullities come from :meth:`loop_closure_derivatives`, not from any screw: with the
        legs locked the platform twists satisfy ``F_x xdot = 0``, with the platform held the leg
        rates satisfy ``F_q ldot = 0``. Their ranks are counted on the matrices with angular
        columns multiplied by ``1/L``, by :func:`screwkin.singularity.nullity` (singular values
        of the row-normalised matrix at most ``tolerance``). ``kind`` follows the nullities
        (forward when ``jx_nullity > 0``, inverse when ``jq_nullity > 0``), so the two never
        disagree; see :class:`~screwkin.singularity.SingularityReport`.
        """
        pose = single_numeric(pose, "singularity")
        inv = self.inverse_margins(pose)
        fwd = float(self.forward_margin(pose))
        Fx, Fq = self.loop_closure_derivatives(pose)
        Fx = Fx.copy()
        Fx[:, :3] /= self.characteristic_length
        return singularity_report(inv, fwd, Fx, Fq, tolerance)

    def evaluate(self, pose: Pose, gradients: bool = False) -> KinematicState:
        """IK, Jacobians and margins at one numeric pose, optionally with margin gradients.

        ``margin_gradients`` is ``(7, 6)``: six zero rows (the inverse margins are constant) and
        the gradient of the forward margin w.r.t. the platform twist, from
        ``d|det M| = sign(det M) tr(adj(M) dM)`` and ``d|M_i| = M_i . dM_i / |M_i|`` with

        .. math:: \\dot{\\mathbf{b}}_i = \\boldsymbol\\omega\\times\\mathbf{b}_i,\\quad
                  \\dot{\\mathbf{d}}_i = \\mathbf{v}_P + \\boldsymbol\\omega\\times\\mathbf{b}_i,
                  \\quad \\dot{\\mathbf{s}}_i = (I - \\mathbf{s}_i\\mathbf{s}_i^T)
                  \\dot{\\mathbf{d}}_i / l_i .
        """
        return _compiled.state(self, pose, gradients)

    def state_vector(self, pose: Pose, gradients: bool = False) -> np.ndarray:
        """:meth:`evaluate` packed into one fresh float64 array, for real-time callers.

        ``[q (6); J_x (36); J_q (36); inverse_margins (6); forward_margin (1);
        margin_gradients (42)]``, matrices row-major, the gradients zeros unless requested (the
        layout :class:`planner.control.layout.KinLayout` the controller reads). One compiled
        call (:func:`._compiled.packed_state`); same values and errors as :meth:`evaluate`.
        """
        return _compiled.state_vector(self, pose, gradients)

    # ------------------------------------------------------------------ forward kinematics

    def forward_kinematics(
        self,
        lengths: Any,
        guess: Pose,
        *,
        tolerance: float = 1e-12,
        max_iterations: int = 50,
    ) -> Pose:
        """The assembly with leg lengths ``lengths`` reached by trust-region Newton from ``guess``.

        Newton on ``l(pose) - lengths`` with the step a platform twist applied as a left increment
        (``R <- exp([dw]x) R``, ``p <- p + dv``; the angular part scaled by ``L`` for
        conditioning), globalised by Powell's dogleg trust region (see
        :func:`._compiled.fast_fk`). Near a regular assembly the full Newton step is taken, so the
        convergence is quadratic however ill-conditioned the Jacobian (a condition number of
        ``1e5`` costs nothing but the ``cond * residual`` accuracy of the pose); the trust region
        keeps far guesses from jumping to another assembly mode.

        Parameters
        ----------
        lengths
            ``(6,)`` positive leg lengths, metres.
        guess
            One numeric pose.
        tolerance
            Convergence threshold on ``max_i |l_i(pose) - lengths_i|``, metres; positive (a
            tolerance below the rounding level, about ``1e-16 max(lengths)``, cannot be met).
        max_iterations
            Newton iterations allowed (at least 1).

        Raises
        ------
        InvalidInputError
            On bad lengths (shape, NaN, non-positive), a bad guess, a tolerance that is not
            positive and finite, or ``max_iterations < 1``.
        ForwardKinematicsError
            If the iteration does not converge (no assembly nearby, or a singular path).
        """
        sol = _compiled.quick_forward(self, lengths, guess, tolerance, max_iterations)
        if sol is not None:  # plain valid arguments and a converged solve: no further checks
            return sol
        target = _validated_lengths(lengths)
        check_solver_settings(tolerance, max_iterations)
        guess = single_numeric(guess, "forward_kinematics")
        p, R = self._solve(
            target, guess.position.copy(), guess.rotation.copy(), tolerance, max_iterations
        )
        return Pose(p, R)

    def _solve(
        self,
        target: np.ndarray,
        p: np.ndarray,
        R: np.ndarray,
        tolerance: float,
        max_iterations: int,
    ) -> tuple[np.ndarray, np.ndarray]:
        p, R, err, iterations, status = fast_fk(
            target,
            np.ascontiguousarray(p),
            np.ascontiguousarray(R),
            self.base_points,
            self.platform_points,
            self.characteristic_length,
            float(tolerance),
            int(max_iterations),
        )
        if status == 0:
            return p, R
        reason = {
            1: "forward kinematics did not converge; the lengths may have no assembly near the "
            "guess: try a closer guess or forward_kinematics_all",
            2: "forward kinematics stalled: no step from here reduces the leg-length error (no "
            "assembly near the guess, or a singular one); try another guess or "
            "forward_kinematics_all",
            3: "forward kinematics reached a pose with a zero-length leg; try another guess",
        }[int(status)]
        if status == 2 and err <= ROUNDING * float(target.max()):
            reason = (
                f"forward kinematics reached the rounding level (residual {err:.3g} m) without "
                f"meeting tolerance {tolerance:g} m; use a tolerance above "
                f"{ROUNDING * float(target.max()):.1g} m"
            )
        raise ForwardKinematicsError(reason, float(err), int(iterations))

    def forward_kinematics_all(
        self,
        lengths: Any,
        n_starts: int = 1000,
        seed: int = 0,
        *,
        tolerance: float = 1e-12,
        max_iterations: int = 1000,
        distinct: float = 1e-7,
    ) -> list[Pose]:
        """All distinct assemblies found by trust-region Newton from ``n_starts`` random guesses.

        Starting orientations are uniform rotation vectors in the ball of radius pi; starting
        positions are uniform in a box centred on the base centroid, ``+-max(lengths)`` wide
        in every direction (so assemblies below the base are found too). Two solutions are the
        same when positions differ by less than ``distinct`` metres and rotations by less than
        ``distinct`` (max entry). Returned highest ``z`` first.

        The search stops early once :data:`MAX_ASSEMBLIES` (40) distinct assemblies are found: a
        6-6 Gough-Stewart platform has at most 40 isolated assemblies, real or complex (the
        generic root count bounds every instance), so none can be missing then. This is a
        multi-start search, not a polynomial-continuation solver: with fewer than 40 found it
        cannot prove that none is missing. The defaults find all 40 real assemblies of
        Dietmaier's (1998) 40-real-solution geometry (``tests/test_fk_robust.py``, five seeds).

        Raises
        ------
        InvalidInputError
            On bad lengths, ``n_starts < 1`` or bad solver settings.
        ForwardKinematicsError
            If no start converges (the lengths probably have no assembly).
        """
        target = _validated_lengths(lengths)
        check_solver_settings(tolerance, max_iterations)
        n_starts = check_starts(n_starts)
        rng = np.random.default_rng(seed)
        centre = self.base_points.mean(axis=0)
        reach = float(target.max())
        found: list[tuple[np.ndarray, np.ndarray]] = []
        for _ in range(int(n_starts)):
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            angle = math.pi * rng.random() ** (1 / 3)
            R0 = exp_so3(angle * axis)
            p0 = centre + rng.uniform(-reach, reach, size=3)
            try:
                p, R = self._solve(target, p0, R0, tolerance, max_iterations)
            except ForwardKinematicsError:
                continue
            if not any(
                np.abs(p - pf).max() < distinct and np.abs(R - Rf).max() < distinct
                for pf, Rf in found
            ):
                found.append((p, R))
                if len(found) == MAX_ASSEMBLIES:
                    break
        if not found:
            raise ForwardKinematicsError(
                f"none of {n_starts} random starts converged: the leg lengths probably have no "
                "assembly; check them against the geometry",
                float("nan"),
                int(n_starts) * max_iterations,
            )
        found.sort(key=lambda pr: -pr[0][2])
        return [Pose(p, R) for p, R in found]

    # -- forces (screwkin.statics, screwkin.dynamics) ----------------------------------------------

    def motor_forces(self, pose: Pose, wrench: Any, max_condition: float = MAX_CONDITION) -> Any:
        """Motor forces whose action on the platform is ``wrench``: ``tau = J_q^T J_F^-T Delta w``.

        ``wrench = [f; m_P]`` (N; N m about P; base frame), ``(6,)``, ``(..., 6)`` or CasADi
        ``6 x 1``; ``tau`` is dual to ``qdot``: ``tau . qdot = f . v_P + m_P . omega``.
        Returns ``(..., 6)`` leg forces, N, positive in compression (pushing ``B_i`` away from
        ``A_i``), numeric (single or batched pose) or a CasADi ``6 x 1``
        (:func:`screwkin.statics.resolve_wrench`).

        Raises
        ------
        SingularConfigurationError
            If ``J_x`` is singular or its scaled condition number exceeds
            ``max_condition`` (a forward singularity: the forces are unbounded).
        """
        return resolve_wrench(self, pose, wrench, max_condition).motor

    def limb_forces(self, pose: Pose, wrench: Any, max_condition: float = MAX_CONDITION) -> Any:
        """Limb forces ``rho = [J_F^-T Delta w]_rho`` along the rows of ``J_x``, N.

        The leg lines ``[s_i; b_i x s_i]``: with ``J_q = I`` these equal the motor forces
        (positive in compression). ``(..., 6)`` or a CasADi ``6 x 1``; errors as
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
        Returns ``(..., 6)`` leg forces, N (positive in compression), or a CasADi ``6 x 1``
        (:func:`screwkin.dynamics.motion_forces`); errors as :meth:`motor_forces`.
        """
        return motion_forces(
            self, pose, twist, twist_rate, inertia, gravity, external, carriage_mass, max_condition
        ).motor
