"""Loop-closure equations of limbs that join a foot on the base plane to a platform revolute.

Each limb ``i`` is a rigid rod of length ``L_i`` from a spherical joint at the foot
``A_i = (q_x, q_y, 0)`` on the motor plane to a revolute joint at ``B_i = p + R b_i`` on the
platform, whose axis ``s6_i = R e_i`` is perpendicular to the rod. With ``d_i = B_i - A_i`` the
two closure equations of a limb are

.. math::

    \\phi_{1,i} = \\frac{|d_i|^2 - L_i^2}{2 L_i} = 0, \\qquad
    \\phi_{2,i} = d_i \\cdot s_{6,i} = 0 ,

both in metres. They use no screw basis, which makes them the reference for the nullities of the
Jacobians and the equations that forward kinematics solves.

Differentiating along the platform twist ``xdot = [omega; v_P]`` (left increments, so
``dB_i/dt = v_P + omega x r_i`` with ``r_i = B_i - P`` and ``ds6_i/dt = omega x s6_i``) and the
motor velocities gives ``Phi_x xdot + Phi_q qdot = 0`` with the rows

.. math::

    \\partial\\phi_{1,i}: \\ [\\,(r_i \\times d_i)/L_i,\\ d_i/L_i\\,], \\qquad
    \\partial\\phi_{2,i}: \\ [\\,(r_i - d_i) \\times s_{6,i},\\ s_{6,i}\\,]

in ``Phi_x`` and ``-[d_{ix}, d_{iy}]/L_i``, ``-[s_{6,ix}, s_{6,iy}]`` in the 2x2 diagonal block
``i`` of ``Phi_q``. The angular columns of ``Phi_x`` are divided by the characteristic length
``Lc`` so that every entry is dimensionless (the unknown is ``[Lc omega; v_P]``). At a closed
loop, ``d_i = L_i s5_i`` and ``r_i - d_i = A_i - P``: the rows of ``Phi_x`` are the two lines
``s5_i``, ``s6_i`` through ``A_i`` of the limb's reciprocal pencil, as they must be.

Everything here is numeric and batched over leading axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..backend import cross3
from ..errors import ForwardKinematicsError, InvalidInputError
from ._trust_region import CONVERGED, solve_batch

__all__ = ["LoopClosure", "NewtonResult"]


@dataclass(frozen=True, eq=False)
class NewtonResult:
    """Outcome of a batch of trust-region Newton solves.

    Attributes
    ----------
    position, rotation
        Final iterates, ``(N, 3)`` and ``(N, 3, 3)``.
    residual
        Max-norm of the closure residual at the final iterate, metres, ``(N,)``.
    iterations
        Trial steps used per problem, ``(N,)``.
    converged
        ``residual <= tolerance`` per problem, ``(N,)``.
    status
        Per problem :data:`~screwkin.manipulators._trust_region.CONVERGED`, ``EXHAUSTED`` (out of
        iterations) or ``STALLED`` (the trust region shrank to nothing), ``(N,)``.
    scale
        The length scale of each problem, metres, ``(N,)`` (:meth:`LoopClosure.scale`).
    """

    position: np.ndarray
    rotation: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    status: np.ndarray
    scale: np.ndarray


class LoopClosure:
    """Closure equations, their Jacobians and a damped Newton solver for three-rod platforms.

    Parameters
    ----------
    platform_points
        ``b_i`` in the platform frame, metres, ``(k, 3)``.
    revolute_axes
        Unit ``e_i`` in the platform frame, ``(k, 3)``.
    limb_lengths
        ``L_i``, metres, ``(k,)``.
    characteristic_length
        ``Lc``, metres: scales the angular columns of ``Phi_x`` and the Newton step.
    """

    def __init__(
        self,
        platform_points: np.ndarray,
        revolute_axes: np.ndarray,
        limb_lengths: np.ndarray,
        characteristic_length: float,
    ) -> None:
        self.b = np.asarray(platform_points, dtype=float)
        self.e = np.asarray(revolute_axes, dtype=float)
        self.L = np.asarray(limb_lengths, dtype=float)
        self.Lc = float(characteristic_length)
        self.k = self.b.shape[0]

    # -- equations -----------------------------------------------------------------------------

    def feet(self, q: np.ndarray) -> np.ndarray:
        """Foot points ``A_i = (q_{2i}, q_{2i+1}, 0)``, ``(..., k, 3)`` from ``q`` ``(..., 2k)``."""
        q = np.asarray(q, dtype=float)
        xy = q.reshape((*q.shape[:-1], self.k, 2))
        return np.concatenate([xy, np.zeros((*xy.shape[:-1], 1))], axis=-1)

    def _platform(self, p: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = np.einsum("...jk,ik->...ij", R, self.b)
        s6 = np.einsum("...jk,ik->...ij", R, self.e)
        return p[..., None, :] + r, s6

    def residual(self, p: np.ndarray, R: np.ndarray, A: np.ndarray) -> np.ndarray:
        """``[phi_1,1, phi_2,1, ..., phi_1,k, phi_2,k]``, metres, ``(..., 2k)``."""
        B, s6 = self._platform(p, R)
        d = B - A
        phi1 = (np.einsum("...i,...i->...", d, d) - self.L**2) / (2 * self.L)
        phi2 = np.einsum("...i,...i->...", d, s6)
        return np.stack([phi1, phi2], axis=-1).reshape((*phi1.shape[:-1], 2 * self.k))

    def jacobians(
        self, p: np.ndarray, R: np.ndarray, A: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(Phi_x, Phi_q)``: ``(..., 2k, 6)`` w.r.t. ``[Lc omega; v_P]`` and ``(..., 2k, 2k)``.

        Exact derivatives of :meth:`residual` at any pose (closed or not).
        """
        B, s6 = self._platform(p, R)
        r = B - p[..., None, :]
        d = B - A
        L = self.L[:, None]
        row1 = np.concatenate([cross3(r, d) / (L * self.Lc), d / L], axis=-1)
        row2 = np.concatenate([cross3(r - d, s6) / self.Lc, s6], axis=-1)
        Phi_x = np.stack([row1, row2], axis=-2).reshape((*p.shape[:-1], 2 * self.k, 6))
        blocks = -np.stack([d[..., :2] / L, s6[..., :2]], axis=-2)  # (..., k, 2, 2)
        Phi_q = np.zeros((*p.shape[:-1], 2 * self.k, 2 * self.k))
        for i in range(self.k):
            Phi_q[..., 2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = blocks[..., i, :, :]
        return Phi_x, Phi_q

    # -- solver --------------------------------------------------------------------------------

    def scale(self, q: np.ndarray) -> np.ndarray:
        """Length scale of the problems ``q`` ``(..., 2k)``, metres: the largest of ``Lc``, the
        limb lengths and the foot coordinates (sets the rounding level of the residual)."""
        q = np.asarray(q, dtype=float)
        return np.maximum(max(self.Lc, float(self.L.max())), np.abs(q).max(axis=-1))

    def solve(
        self,
        q: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray,
        *,
        tolerance: float = 1e-12,
        max_iterations: int = 50,
    ) -> NewtonResult:
        """Trust-region Newton (Powell's dogleg) on the closure equations, batched.

        The unknown is a platform twist applied by left increments, scaled as
        ``xi = [Lc omega; v_P]`` (``R <- exp([omega]x) R``, ``p <- p + v_P``); each iteration
        tries one dogleg step between the Newton step ``-Phi_x^-1 phi`` and steepest descent,
        inside a trust radius that starts at ``Lc`` (:func:`.._trust_region.solve_batch`). Near
        a regular assembly the full Newton step is taken, so the convergence is quadratic even
        when ``Phi_x`` is ill-conditioned; the trust region keeps each solve in the basin of its
        start (its assembly mode).

        Parameters
        ----------
        q
            Motor coordinates, ``(N, 2k)``.
        position, rotation
            Starting poses, ``(N, 3)`` and ``(N, 3, 3)``.
        tolerance
            Convergence threshold on the max-norm of the residual, metres.
        max_iterations
            Trial steps allowed per problem.
        """
        A = self.feet(q)

        def evaluate(p: np.ndarray, R: np.ndarray, rows: np.ndarray) -> tuple:
            return self.residual(p, R, A[rows]), self.jacobians(p, R, A[rows])[0]

        scale = self.scale(q)
        p, R, err, iterations, status = solve_batch(
            evaluate, position, rotation, self.Lc, tolerance, max_iterations, scale
        )
        return NewtonResult(p, R, err, iterations, status == CONVERGED, status, scale)

    def check_assembly_possible(self, q: np.ndarray) -> None:
        """Raise when the feet are provably too far apart for any assembly.

        Feet ``i`` and ``j`` must satisfy ``|A_i - A_j| <= L_i + L_j + |b_i - b_j|`` (triangle
        inequality through ``B_i`` and ``B_j``).

        Raises
        ------
        ForwardKinematicsError
            Naming the pair of feet and by how much they are too far apart.
        InvalidInputError
            If ``q`` is not ``(2k,)`` or ``(N, 2k)``.
        """
        q = np.asarray(q, dtype=float)
        if q.ndim not in (1, 2):
            raise InvalidInputError("q", f"expected shape (6,) or (N, 6), got {q.shape}")
        A = self.feet(q)
        for i in range(self.k):
            for j in range(i + 1, self.k):
                gap = np.linalg.norm(A[..., i, :] - A[..., j, :], axis=-1)
                reach = self.L[i] + self.L[j] + np.linalg.norm(self.b[i] - self.b[j])
                excess = np.max(gap - reach)
                if excess > 0:
                    raise ForwardKinematicsError(
                        f"no assembly exists: feet {i} and {j} are {excess:.4g} m farther apart "
                        f"than the limbs and the platform can span; move the motors closer",
                        residual=float("nan"),
                        iterations=0,
                    )
