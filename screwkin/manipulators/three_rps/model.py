"""The 3-RPS parallel manipulator: a three-dof robot with constraint wrenches.

Geometry
--------
Leg ``i`` has a revolute joint at the base point ``A_i`` with a fixed axis ``t_i`` (tangential
to the base circle in :meth:`ThreeRPS.symmetric`), an actuated prismatic joint along the leg,
and a spherical joint at the platform point ``B_i = p + R b_i``. The revolute joint keeps the leg
in the plane through ``A_i`` normal to ``t_i``, so a pose is feasible when

.. math:: c_i = \\mathbf{t}_i\\cdot(\\mathbf{p} + R\\mathbf{b}^P_i - \\mathbf{a}_i) = 0,
          \\qquad i = 1, 2, 3,

which leaves three dof: the task ``(z, alpha, beta)`` (height, tilt about x, tilt about y) fixes
the parasitic ``(x, y, gamma)`` (:meth:`ThreeRPS.complete_pose`, with
``R = R_z(gamma) R_y(beta) R_x(alpha)``).

Wrenches
--------
The leg's five joints (R, P, S as three revolutes) leave a one-system of reciprocal screws, the
*constraint wrench*: the line through ``B_i`` parallel to ``t_i`` (it lies in the R-S pencil of
section 2.2 -- lines through ``B_i`` in the plane of ``t_i`` and the leg -- and is perpendicular
to the prismatic axis). The actuation wrench of the prismatic joint is the leg line itself,
reciprocal to R and S and with reciprocal product 1 with ``[0; s_i]``. With moments about P,

.. math:: \\begin{bmatrix} (\\mathbf{b}_i\\times\\mathbf{s}_i)^T & \\mathbf{s}_i^T \\\\
          (\\mathbf{b}_i\\times\\mathbf{t}_i)^T & \\mathbf{t}_i^T \\end{bmatrix}
          \\begin{bmatrix}\\boldsymbol\\omega\\\\ \\mathbf{v}_P\\end{bmatrix}
          = \\begin{bmatrix} \\dot l_i \\\\ 0 \\end{bmatrix} ,

and the six rows together are the full Jacobian. The forward margin is the basis-free pencil
margin (:func:`screwkin.singularity.pencil_margin`) of the three two-row blocks, with the moment
columns divided by the characteristic length; like the Gough-Stewart platform, the legs have no
inverse singularity at a positive length, so the inverse margins are ones.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ...backend import concat, cross, cross3, dot, is_symbolic, matvec, norm, stack_rows
from ...dynamics import GRAVITY, PlatformInertia, motion_forces
from ...errors import (
    ForwardKinematicsError,
    InvalidInputError,
    UnreachablePoseError,
)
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
    finite_array,
    positive_lengths,
    single_numeric,
    unit_margins,
)
from .._trust_region import CONVERGED, failure_reason
from ..base import KinematicState, SingularityReport
from . import _compiled
from .forward import reference_forward
from .geometry import CONSTRAINT_TOL, euler_zyx, joint_triangle, unit_axes

__all__ = ["ThreeRPS"]


class ThreeRPS:
    """Three-leg R-P-S manipulator with actuated prismatic joints (3 dof).

    Parameters
    ----------
    base_points
        ``(3, 3)`` revolute-joint positions ``A_i`` in the base frame, metres.
    base_axes
        ``(3, 3)`` revolute axis directions ``t_i`` (normalised here).
    platform_points
        ``(3, 3)`` spherical-joint centres ``b_i`` in the platform frame (origin at P), metres.
    characteristic_length
        ``L`` (m) dividing the moment columns in the forward margin; default the platform
        circumradius ``max_i |b_i|``.
    home
        Optional nominal (feasible) pose.

    Raises
    ------
    InvalidInputError, DegenerateGeometryError
        On bad shapes or values, zero axes, coincident or collinear points.
    """

    n_motors: int = 3
    n_limbs: int = 3
    #: Names of the motor axes (the leg lengths), in the order of ``q``.
    motor_names: tuple[str, ...] = ("leg1", "leg2", "leg3")
    #: Degrees of freedom (:class:`~screwkin.manipulators.base.LowerMobility`).
    n_dof: int = 3

    def __init__(
        self,
        base_points: Any,
        base_axes: Any,
        platform_points: Any,
        *,
        characteristic_length: float | None = None,
        home: Pose | None = None,
    ) -> None:
        self.base_points = joint_triangle(base_points, "base_points")
        self.platform_points = joint_triangle(platform_points, "platform_points")
        self.base_axes = unit_axes(base_axes, "base_axes")
        self.characteristic_length = characteristic_length_of(
            characteristic_length, self.platform_points
        )
        self.home = None if home is None else single_numeric(home, "home")
        self._gradient_function: ca.Function | None = None
        self._fast_geometry = self.geometry_vector()  # read by the compiled twin
        self._fast_geometry.setflags(write=False)

    @classmethod
    def symmetric(
        cls, base_radius: float = 0.2, platform_radius: float = 0.1, height: float = 0.25
    ) -> ThreeRPS:
        """Equilateral design: joints at 90, 210, 330 degrees, revolute axes tangential.

        ``A_i = r_b [cos th_i, sin th_i, 0]``, ``t_i = [-sin th_i, cos th_i, 0]``,
        ``b_i = r_p [cos th_i, sin th_i, 0]``; ``home`` is the level platform at ``height``.
        """
        positive_lengths(base_radius=base_radius, platform_radius=platform_radius, height=height)
        th = np.radians([90.0, 210.0, 330.0])
        radial = np.stack([np.cos(th), np.sin(th), np.zeros(3)], axis=1)
        tangential = np.stack([-np.sin(th), np.cos(th), np.zeros(3)], axis=1)
        return cls(
            base_radius * radial,
            tangential,
            platform_radius * radial,
            home=Pose(np.array([0.0, 0.0, height]), np.eye(3)),
        )

    # ------------------------------------------------------------------ geometry

    def geometry_vector(self) -> np.ndarray:
        """``[a_i (9, rows); t_i (9, rows); b^P_i (9, rows); L]`` (28,), lengths in metres.

        See :class:`~screwkin.manipulators.base.GeometryParameters`.
        """
        return np.concatenate(
            [
                self.base_points.reshape(-1),
                self.base_axes.reshape(-1),
                self.platform_points.reshape(-1),
                [self.characteristic_length],
            ]
        )

    def symbolic_twin(self, geometry: Any) -> ThreeRPS:
        """A twin for symbolic poses whose geometry is the 28-vector ``geometry`` (SX),
        laid out as :meth:`geometry_vector`; its numeric paths are not available."""
        g = geometry
        twin = object.__new__(type(self))
        # Per-leg CasADi columns where the model holds (3, 3) arrays (iterated alike).
        vars(twin).update(
            base_points=[g[3 * i : 3 * i + 3] for i in range(3)],
            base_axes=[g[9 + 3 * i : 9 + 3 * i + 3] for i in range(3)],
            platform_points=[g[18 + 3 * i : 18 + 3 * i + 3] for i in range(3)],
            characteristic_length=g[27],
            home=None,
            _gradient_function=None,
        )
        return twin

    def _legs(self, pose: Pose) -> tuple[list[Any], list[Any]]:
        p, R = pose.position, pose.rotation
        bs, ds = [], []
        for bp, a in zip(self.platform_points, self.base_points, strict=True):
            b = matvec(R, bp)
            bs.append(b)
            ds.append(p + b - a)
        return bs, ds

    def constraint_residuals(self, pose: Pose) -> Any:
        """``c_i = t_i . (p + R b_i - a_i)``, metres: ``(..., 3)`` or ``3 x 1``."""
        pose = check_pose(pose)
        _, ds = self._legs(pose)
        cs = [dot(t, d) for t, d in zip(self.base_axes, ds, strict=True)]
        return ca.vertcat(*cs) if is_symbolic(*cs) else np.stack(cs, axis=-1)

    def _check_feasible(self, pose: Pose, tol: float) -> None:
        if pose.is_symbolic:
            return
        c = np.abs(self.constraint_residuals(pose))
        if np.any(c > tol):
            i = int(np.argmax(c.reshape(-1, 3).max(axis=0)))
            miss = float(c[..., i].max())
            raise UnreachablePoseError(
                i,
                f"B_{i} is {miss:.3g} m off the plane its revolute joint allows; a 3-RPS pose "
                "has only three free coordinates: build it with ThreeRPS.complete_pose",
                miss=miss,
            )

    def inverse_kinematics(self, pose: Pose, *, tolerance: float = CONSTRAINT_TOL) -> Any:
        """Leg lengths ``|p + R b_i - a_i|`` of a feasible pose, metres.

        Returns ``(..., 3)`` (numeric, batched) or a ``3 x 1`` CasADi expression (symbolic poses
        are not checked for feasibility: add :meth:`constraint_residuals` as constraints).

        Raises
        ------
        UnreachablePoseError
            If a numeric pose violates a revolute constraint by more than ``tolerance`` metres,
            or a leg would have zero length.
        """
        pose = check_pose(pose)
        self._check_feasible(pose, tolerance)
        lengths = self._lengths(self._legs(pose)[1])
        return ca.vertcat(*lengths) if is_symbolic(*lengths) else np.stack(lengths, axis=-1)

    @staticmethod
    def _lengths(ds: list[Any]) -> list[Any]:
        """``|d_i|`` of the three legs, checked to be positive when numeric."""
        lengths = [norm(d) for d in ds]
        if not is_symbolic(*lengths):
            check_leg_lengths(np.stack(lengths, axis=-1))
        return lengths

    def complete_pose(
        self,
        z: float,
        tilt_x: float,
        tilt_y: float,
        *,
        guess: tuple[float, float, float] = (0.0, 0.0, 0.0),
        tolerance: float = 1e-13,
        max_iterations: int = 30,
    ) -> Pose:
        """The feasible pose with height ``z`` and tilts ``alpha = tilt_x``, ``beta = tilt_y``.

        Solves ``c(x, y, gamma) = 0`` by Newton from ``guess = (x, y, gamma)`` with
        ``p = [x, y, z]``, ``R = R_z(gamma) R_y(beta) R_x(alpha)``;
        ``dc_i/dgamma = t_i . (e_z x R b_i)``.

        Raises
        ------
        UnreachablePoseError
            If Newton does not converge (the tilts are too large for the geometry).
        """
        task = finite_array([z, tilt_x, tilt_y], (3,), "task")
        x = finite_array(guess, (3,), "guess").copy()
        ez = np.array([0.0, 0.0, 1.0])
        T = self.base_axes
        c = np.full(3, np.inf)
        for _ in range(max_iterations):
            R = euler_zyx(x[2], task[2], task[1])
            p = np.array([x[0], x[1], task[0]])
            b = self.platform_points @ R.T
            c = np.einsum("ij,ij->i", T, p + b - self.base_points)
            if np.abs(c).max() <= tolerance:
                return Pose(p, R)
            J = np.column_stack([T[:, 0], T[:, 1], np.einsum("ij,ij->i", T, cross3(ez, b))])
            try:
                x = x - np.linalg.solve(J, c)
            except np.linalg.LinAlgError:
                break
        i = int(np.argmax(np.abs(c)))
        raise UnreachablePoseError(
            i,
            f"no feasible pose found for z={task[0]:.4g} m, tilts ({task[1]:.4g}, {task[2]:.4g}) "
            f"rad: constraint {i} still misses by {abs(c[i]):.3g} m; use smaller tilts or a "
            "better guess",
            miss=float(abs(c[i])),
        )

    def forward_kinematics(
        self,
        lengths: Any,
        guess: Pose,
        *,
        tolerance: float = 1e-12,
        max_iterations: int = 50,
        fast: bool = True,
    ) -> Pose:
        """The feasible pose with leg lengths ``lengths``, by trust-region Newton from ``guess``.

        The six loop closures ``r = [l(pose) - lengths; c(pose)]`` (metres) have the
        platform-twist Jacobian :meth:`full_jacobian` (its constraint rows are ``dc/dxi``); the
        unknown is the scaled twist ``[Lc omega; v_P]`` applied as a left increment, and each
        iteration tries one Powell dogleg step between the Newton step ``-J^-1 r`` and steepest
        descent inside a trust radius that starts at ``Lc`` (:mod:`.._trust_region`). Near a
        regular assembly the full Newton step is taken, so the convergence is quadratic even when
        ``J`` is ill-conditioned (near a forward singularity), and the trust region keeps the
        iterate in the assembly mode of the guess.

        Parameters
        ----------
        lengths
            ``(3,)`` positive leg lengths, metres.
        guess
            One numeric pose.
        tolerance
            Convergence threshold on ``max |r|``, metres; positive and finite (a tolerance below
            the rounding level, about ``1e-14 max(Lc, lengths)``, cannot be met and says so).
        max_iterations
            Trial steps allowed (a rejected step counts), in ``[1, 100000]``.

        Raises
        ------
        InvalidInputError
            On bad lengths (shape, NaN, non-positive) or bad solver settings.
        ForwardKinematicsError
            If the iteration does not converge, stalls, or the guess has a zero-length leg.
        """
        if fast:  # plain valid arguments and a converged solve: no further checks
            sol = _compiled.quick_forward(self, lengths, guess, tolerance, max_iterations)
            if sol is not None:
                return sol
        target = finite_array(lengths, (3,), "lengths")
        if np.any(target <= 0):
            raise InvalidInputError("lengths", f"leg lengths must be positive, got {target}")
        check_solver_settings(tolerance, max_iterations)
        pose = single_numeric(guess, "forward_kinematics")
        scale = max(self.characteristic_length, float(target.max()))
        solve = _compiled.solve_forward if fast else reference_forward
        p, R, err, iterations, status = solve(self, target, pose, tolerance, max_iterations)
        if status == CONVERGED:
            return Pose(p, R)
        if not np.isfinite(err):
            raise ForwardKinematicsError(
                "forward kinematics cannot start: the guess has a zero-length leg; start from "
                "another guess",
                float("nan"),
                0,
            )
        raise ForwardKinematicsError(
            failure_reason(int(status), float(err), scale, tolerance, "", "try a closer guess"),
            float(err),
            int(iterations),
        )

    # ------------------------------------------------------------------ wrenches and Jacobians

    def _lines(self, pose: Pose) -> list[tuple[Any, Any, Any]]:
        """Per leg ``(b_i, s_i, t_i)``: P->B_i, the unit leg direction and the revolute axis."""
        bs, ds = self._legs(pose)
        lengths = self._lengths(ds)
        out = []
        for b, d, li, t in zip(bs, ds, lengths, self.base_axes, strict=True):
            s = d / li if is_symbolic(d) else d / li[..., None]
            out.append((b, s, t))
        return out

    def _rows(self, pose: Pose, scale: float = 1.0) -> tuple[list[Any], list[Any]]:
        """Actuation and constraint rows ``[(b x u)^T / scale, u^T]`` for ``u = s_i, t_i``."""
        lines = self._lines(pose)
        act = [concat(cross(b, s) / scale, s) for b, s, _ in lines]
        con = [concat(cross(b, t) / scale, t) for b, _, t in lines]
        return act, con

    def actuation_wrenches(self, pose: Pose) -> Any:
        """Leg lines ``[s_i; b_i x s_i]`` (moments about P), ``(..., 3, 6)`` or ``3 x 6``."""
        lines = self._lines(check_pose(pose))
        return stack_rows([concat(s, cross(b, s)) for b, s, _ in lines])

    def constraint_wrenches(self, pose: Pose) -> Any:
        """Constraint wrenches: lines through ``B_i`` along ``t_i``, ``[t_i; b_i x t_i]``.

        Shape ``(..., 3, 6)`` or ``3 x 6``; moments about P.
        """
        lines = self._lines(check_pose(pose))
        return stack_rows([concat(t, cross(b, t)) for b, _, t in lines])

    def jacobians(self, pose: Pose) -> tuple[Any, Any]:
        """``(J_x, J_q)`` of the actuated rows: ``(3, 6)`` leg-line rows and ``J_q = I_3``.

        ``J_x xdot = qdot`` holds for feasible twists (those with ``J_c xdot = 0``); see
        :meth:`full_jacobian` for the square system with the constraint rows.
        """
        act, _ = self._rows(check_pose(pose))
        Jx = stack_rows(act)
        if is_symbolic(Jx):
            return Jx, type(Jx).eye(3)
        return Jx, np.broadcast_to(np.eye(3), (*Jx.shape[:-2], 3, 3)).copy()

    def full_jacobian(self, pose: Pose) -> Any:
        """``(6, 6)`` rows: three actuation rows then three constraint rows (halves swapped).

        ``J_full xdot = [ldot; 0]``; it is singular exactly at forward or constraint
        singularities.
        """
        act, con = self._rows(check_pose(pose))
        return stack_rows(act + con)

    def limbs(self, pose: Pose) -> list[Any]:
        """The legs as :class:`~screwkin.limb.Limb` objects: R, P (actuated, index 1), S = 3 R.

        Moments about P; the spherical joint's axes are ``t_i``, ``s_i`` and ``t_i x s_i``.
        """
        from ...limb import Limb

        pose = single_numeric(pose, "limbs")
        out = []
        for (b, s, t), a in zip(self._lines(pose), self.base_points, strict=True):
            n = cross3(t, s)
            n /= np.linalg.norm(n)
            a_rel = a - pose.position
            screws = [
                np.concatenate([t, cross3(a_rel, t)]),
                np.concatenate([np.zeros(3), s]),
                np.concatenate([t, cross3(b, t)]),
                np.concatenate([s, cross3(b, s)]),
                np.concatenate([n, cross3(b, n)]),
            ]
            out.append(Limb(np.array(screws), (1,)))
        return out

    # ------------------------------------------------------------------ singularity

    def inverse_margins(self, pose: Pose) -> Any:
        """Ones: a leg with an actuated prismatic joint is never inverse singular at ``l > 0``."""
        return unit_margins(check_pose(pose), 3)

    def forward_margin(self, pose: Pose) -> Any:
        """Pencil margin of the blocks ``(actuation row, constraint row)`` with moments over L."""
        act, con = self._rows(check_pose(pose), self.characteristic_length)
        return pencil_margin(list(zip(act, con, strict=True)))

    def loop_closure_derivatives(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Derivatives of the six loop closures ``c_i`` and ``|d_i|^2 - l_i^2`` (no screws).

        ``cdot_i = (b_i x t_i) . omega + t_i . v_P`` and
        ``fdot_i = 2 (b_i x d_i) . omega + 2 d_i . v_P - 2 l_i ldot_i``.

        Returns
        -------
        (F_x, F_q)
            ``(6, 6)`` and ``(6, 3)``: rows ``f`` first, then ``c``.
        """
        pose = single_numeric(pose, "loop_closure_derivatives")
        b = self.platform_points @ pose.rotation.T
        d = pose.position + b - self.base_points
        T = self.base_axes
        Fx = np.block([[2 * cross3(b, d), 2 * d], [cross3(b, T), T]])
        Fq = np.vstack([-2 * np.diag(np.linalg.norm(d, axis=1)), np.zeros((3, 3))])
        return Fx, Fq

    def singularity(self, pose: Pose, tolerance: float = SINGULARITY_TOL) -> SingularityReport:
        """Margins, kind and basis-free nullities (from :meth:`loop_closure_derivatives`).

        ``jx_nullity`` counts the platform twists allowed with the motors locked (six loop
        closures, angular columns over L); ``jq_nullity`` the leg rates that leave the platform
        still. ``kind`` follows the nullities (forward when ``jx_nullity > 0``, inverse when
        ``jq_nullity > 0``), so the two never disagree.
        """
        pose = single_numeric(pose, "singularity")
        inv = self.inverse_margins(pose)
        fwd = float(self.forward_margin(pose))
        Fx, Fq = self.loop_closure_derivatives(pose)
        Fx[:, :3] /= self.characteristic_length
        return singularity_report(inv, fwd, Fx, Fq, tolerance)

    def _margin_gradient(self, pose: Pose) -> np.ndarray:
        if self._gradient_function is None:
            # d/dxi of the margin at the left increment xi = [omega; v_P] about xi = 0
            p = ca.SX.sym("p", 3)
            R = ca.SX.sym("R", 3, 3)
            xi = ca.SX.sym("xi", 6)
            moved = Pose(p + xi[3:6], ca.mtimes(exp_so3(xi[0:3]), R))
            g = ca.jacobian(self.forward_margin(moved), xi)
            self._gradient_function = ca.Function(
                "rps_margin_gradient", [p, R], [ca.substitute(g, xi, ca.DM.zeros(6))]
            )
        out = self._gradient_function(pose.position, pose.rotation)
        return np.asarray(out.full()).reshape(6)

    def evaluate(self, pose: Pose, gradients: bool = False, *, fast: bool = True) -> KinematicState:
        """IK, actuation Jacobians and margins at one feasible numeric pose.

        ``margin_gradients`` (``(4, 6)``): zero rows for the constant inverse margins, then the
        forward margin's gradient w.r.t. ``[omega; v_P]``. ``fast=True`` (default) runs the
        compiled kernel (analytic gradient, :mod:`._compiled`), ``fast=False`` this reference
        (the separate calls, the gradient by CasADi automatic differentiation).

        Raises
        ------
        UnreachablePoseError
            As :meth:`inverse_kinematics`.
        """
        if fast:
            return _compiled.state(self, pose, gradients, CONSTRAINT_TOL)
        pose = single_numeric(pose, "evaluate")
        q = self.inverse_kinematics(pose)
        Jx, Jq = self.jacobians(pose)
        G = None
        if gradients:
            G = np.zeros((4, 6))
            G[3] = self._margin_gradient(pose)
        return KinematicState(
            q=q,
            Jx=Jx,
            Jq=Jq,
            inverse_margins=np.ones(3),
            forward_margin=float(self.forward_margin(pose)),
            margin_gradients=G,
        )

    def state_vector(self, pose: Pose, gradients: bool = False) -> np.ndarray:
        """The controller's packed state at one feasible pose, one compiled call.

        ``[q (3); J_x (6 x 6); J_q (6 x 3); inverse_margins (3); forward_margin (1);
        margin_gradients (4 x 6)]`` (85 floats, matrices row-major; the gradients zeros unless
        requested): the square system of :meth:`full_jacobian`, ``J_x`` the actuation rows of
        :meth:`jacobians` then the constraint rows (:meth:`constraint_wrenches`, halves swapped)
        and ``J_q`` the identity over three zero rows, so ``J_x xdot = J_q ldot`` for every
        feasible twist (the layout :class:`planner.control.layout.KinLayout`); the margins as
        :meth:`evaluate`. Errors as :meth:`evaluate`.
        """
        return _compiled.state_vector(self, pose, gradients, CONSTRAINT_TOL)

    def project_to_manifold(
        self, position: np.ndarray, rotation: np.ndarray, steps: int = 2
    ) -> bool:
        """``steps`` Gauss-Newton steps of a nearby pose onto the motion manifold, in place.

        Each step applies the minimum-norm twist ``delta = -J_c^+ c`` (``c`` =
        :meth:`constraint_residuals`, ``J_c`` the constraint rows ``[(b_i x t_i)^T, t_i^T]``, its
        derivative per unit twist) as ``R <- exp([delta_w]x) R``, ``p <- p + delta_v``; near the
        manifold the residual is squared by each step. Compiled (:func:`._compiled.project`).

        Parameters
        ----------
        position, rotation
            Float64 C-contiguous ``(3,)`` and ``(3, 3)`` arrays, overwritten.

        steps
            Gauss-Newton steps (a positive integer).

        Returns
        -------
        bool
            False when ``J_c J_c^T`` is singular at a step (a constraint singularity; the steps
            before it are kept): the caller then needs a least-squares step.

        Raises
        ------
        InvalidInputError
            On arrays of another type, shape, dtype or layout, read-only or not finite, or a
            bad ``steps``.
        """
        return _compiled.projection(self, position, rotation, steps)

    # -- forces (screwkin.statics, screwkin.dynamics) ----------------------------------------------

    def motor_forces(self, pose: Pose, wrench: Any, max_condition: float = MAX_CONDITION) -> Any:
        """Motor forces whose action on the platform is ``wrench``: ``tau = J_q^T J_F^-T Delta w``.

        ``wrench = [f; m_P]`` (N; N m about P; base frame), ``(6,)``, ``(..., 6)`` or CasADi
        ``6 x 1``; ``tau`` is dual to ``qdot`` on feasible twists (reciprocal to every constraint
        wrench): ``tau . qdot = f . v_P + m_P . omega``. The constraint wrenches take the rest
        (:meth:`constraint_reactions`). Returns ``(..., 3)`` leg forces, N, positive in
        compression (numeric, single or batched pose), or a CasADi ``3 x 1``
        (:func:`screwkin.statics.resolve_wrench`).

        Raises
        ------
        SingularConfigurationError
            If ``[J_x; W_c Delta]`` is singular or its scaled condition number exceeds
            ``max_condition`` (a forward singularity: the forces are unbounded).
        """
        return resolve_wrench(self, pose, wrench, max_condition).motor

    def limb_forces(self, pose: Pose, wrench: Any, max_condition: float = MAX_CONDITION) -> Any:
        """Limb forces ``rho = [J_F^-T Delta w]_rho`` along the rows of ``J_x``, N.

        The leg lines ``[s_i; b_i x s_i]``; equal to the motor forces (``J_q = I``).
        ``(..., 3)`` or a CasADi ``3 x 1``; errors as :meth:`motor_forces`.
        """
        return resolve_wrench(self, pose, wrench, max_condition).limb

    def constraint_reactions(
        self, pose: Pose, wrench: Any, max_condition: float = MAX_CONDITION
    ) -> Any:
        """Intensities ``lambda`` (N) of the constraint wrenches when the limbs exert ``wrench``.

        ``wrench = Delta J_x^T rho + W_c^T lambda`` with ``W_c`` = :meth:`constraint_wrenches`
        (lines through ``B_i`` along ``t_i``): the force along ``t_i`` that leg ``i`` passes
        from its spherical joint to its revolute joint, which resists it with no motor force.
        ``(..., 3)`` or a CasADi ``3 x 1``; errors as :meth:`motor_forces`.
        """
        return resolve_wrench(self, pose, wrench, max_condition).constraint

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
        per motor axis) moving with the motor coordinates, adding ``m_j qddot_j``. The twist and
        its rate must be feasible (tangent to the motion manifold to second order).
        Returns ``(..., 3)`` leg forces, N, or a CasADi ``3 x 1``
        (:func:`screwkin.dynamics.motion_forces`); errors as :meth:`motor_forces`.
        """
        return motion_forces(
            self, pose, twist, twist_rate, inertia, gravity, external, carriage_mass, max_condition
        ).motor
