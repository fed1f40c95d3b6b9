"""What a force limit computes the motor forces with: :class:`Dynamics`.

The platform's mass properties, gravity, carriage masses and a constant external wrench, and the
motor forces of a motion from them: numerically on samples (:meth:`Dynamics.forces`), at rest
(:meth:`Dynamics.static`), along a path (:meth:`Dynamics.path_coefficients`), on CasADi symbols
for the free-path planner's knot function (:meth:`Dynamics.expression`) and linearised about
the last command for the controller (:meth:`Dynamics.linearised`). The limits themselves are in
:mod:`planner.limits.force`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from screwkin.dynamics import (
    GRAVITY,
    PlatformInertia,
    acceleration_force_map,
    path_force_coefficients,
)
from screwkin.errors import SingularConfigurationError
from screwkin.pose import Pose

from ..errors import InvalidArgumentError

__all__ = ["Dynamics", "dynamics_of", "twist_rates"]


def _vector(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidArgumentError(name, f"expected numbers of shape {shape}") from exc
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise InvalidArgumentError(name, f"expected finite numbers of shape {shape}, got {arr!r}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Dynamics:
    """What a force limit needs to compute the motor forces of a motion.

    Parameters
    ----------
    inertia
        The platform with its payload (:class:`screwkin.PlatformInertia`).
    gravity
        ``(3,)`` gravity in the base frame, m/s^2 (default ``(0, 0, -9.81)``).
    carriage_mass
        ``None``, one mass or one per motor axis, kg: point masses moving with the motor
        coordinates (their inertia ``m_j qddot_j`` adds to the motor forces).
    external
        ``None`` or a constant external wrench ``[f; m_P]`` on the platform (N, N m about P).

    Raises
    ------
    InvalidArgumentError
        When ``inertia`` is not a :class:`~screwkin.PlatformInertia` or a vector is malformed.
    """

    inertia: PlatformInertia
    gravity: Any = GRAVITY
    carriage_mass: Any = None
    external: Any = None

    def __post_init__(self) -> None:
        if not isinstance(self.inertia, PlatformInertia):
            raise InvalidArgumentError(
                "inertia",
                f"expected screwkin.PlatformInertia(mass, inertia_about_P, com_offset), got "
                f"{type(self.inertia).__name__}",
            )
        object.__setattr__(self, "gravity", _vector(self.gravity, "gravity", (3,)))
        if self.external is not None:
            object.__setattr__(self, "external", _vector(self.external, "external", (6,)))
        if self.carriage_mass is not None:
            m = np.asarray(self.carriage_mass, dtype=float)
            if m.ndim > 1 or not np.all(np.isfinite(m)) or np.any(m < 0):
                raise InvalidArgumentError(
                    "carriage_mass", f"expected one mass or one per axis, >= 0 kg, got {m!r}"
                )

    def _opts(self) -> dict[str, Any]:
        return dict(gravity=self.gravity, external=self.external, carriage_mass=self.carriage_mass)

    @property
    def key(self) -> tuple:
        """Hashable value of every number the forces depend on (the NLP cache key part)."""
        i = self.inertia

        def flat(x: Any) -> tuple[float, ...] | None:
            return None if x is None else tuple(np.asarray(x, dtype=float).reshape(-1).tolist())

        return (
            i.mass,
            flat(i.inertia_about_P),
            flat(i.com_offset),
            flat(self.gravity),
            flat(self.carriage_mass),
            flat(self.external),
        )

    def expression(self, model: Any, pose: Pose, twist: Any, twist_rate: Any) -> Any:
        """The motor forces as a CasADi ``n_motors x 1`` expression of a symbolic pose, twist
        and twist rate (the free-path planner's knot function, :meth:`ForceLimit.knot_rows`):
        ``model.inverse_dynamics`` on symbols, ``J_F`` solved symbolically (no singularity
        check: the forward margin keeps the knots away from it)."""
        return model.inverse_dynamics(pose, twist, twist_rate, self.inertia, **self._opts())

    def linearised(
        self,
        model: Any,
        pose: Pose,
        twist_prev: np.ndarray,
        force_map: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(tau_prev, D, K)``: the motor forces of a motion through ``pose`` with twist
        ``xi`` and twist rate ``xi_dot`` to first order about ``(twist_prev, 0)``,

        .. math:: \\tau \\approx \\tau_{prev} + D (\\xi - \\xi_{prev}) + K \\dot\\xi ,

        ``tau_prev = tau(pose, xi_prev, 0)`` (N), ``D`` the derivative of the velocity products
        (the platform wrench is quadratic in ``xi``, so the central differences of unit steps
        that give ``D`` are exact) and ``K`` the
        :func:`screwkin.dynamics.acceleration_force_map`, each ``(n_motors, 6)``. The remainder
        is the velocity products of the twist change ``xi - xi_prev`` (second order in it).

        ``force_map`` is the statics map ``T = J_q^T [J_F^{-T} Delta]`` at ``pose``
        (``(n_motors, 6)``, :func:`screwkin.statics.force_maps`) when the caller has it (the
        controller, from its own Jacobians): then only the platform's Newton-Euler terms are
        evaluated. Without it, or with carriage masses (whose ``qddot`` has velocity products
        of its own), the model's inverse dynamics is called.

        Raises
        ------
        SingularConfigurationError
            Near a forward singularity.
        """
        xi = np.asarray(twist_prev, dtype=float).reshape(6)
        steps = np.vstack([xi, xi + np.eye(6), xi - np.eye(6)])
        n = len(steps)
        rest = np.zeros((n, 6))
        carriages = self.carriage_mass is not None and bool(np.any(self.carriage_mass))
        if force_map is not None and not carriages:
            T = np.asarray(force_map, dtype=float)
            w0, Dw, MP = _wrench_linearisation(pose, xi, self.inertia, self.gravity, self.external)
            return T @ w0, T @ Dw, T @ MP
        else:
            poses = Pose(
                np.broadcast_to(pose.position, (n, 3)), np.broadcast_to(pose.rotation, (n, 3, 3))
            )
            tau = np.asarray(
                model.inverse_dynamics(poses, steps, rest, self.inertia, **self._opts()),
                dtype=float,
            ).reshape(n, -1)
            K = acceleration_force_map(model, pose, self.inertia, self.carriage_mass)
        D = (tau[1:7] - tau[7:13]).T / 2
        return tau[0], D, np.asarray(K, dtype=float).reshape(-1, 6)

    def forces(self, model: Any, poses: Pose, twists: Any, twist_rates: Any) -> np.ndarray:
        """Motor forces ``(N, n_motors)``, N, of the motions at ``poses`` (inverse dynamics).

        A pose near a forward singularity (where the limbs cannot balance the load) gets
        ``inf`` in every component instead of an error.
        """
        twists = np.asarray(twists, dtype=float).reshape(-1, 6)
        rates = np.asarray(twist_rates, dtype=float).reshape(-1, 6)
        n = len(twists)
        try:
            tau = model.inverse_dynamics(poses, twists, rates, self.inertia, **self._opts())
            return np.asarray(tau, dtype=float).reshape(n, -1)
        except SingularConfigurationError:
            pass
        out = np.full((n, int(model.n_motors)), np.inf)
        for k in range(n):
            try:
                tau = model.inverse_dynamics(
                    poses[k], twists[k], rates[k], self.inertia, **self._opts()
                )
            except SingularConfigurationError:
                continue
            out[k] = np.asarray(tau, dtype=float).reshape(-1)
        return out

    def on_sample(self, model: Any, sample: Any) -> np.ndarray:
        """The motor forces ``(N, n_motors)`` on a :class:`~planner.trajectory.TrajectorySample`
        (its poses, twists and twist rates; without twist rates, the time derivative of its
        twists), ``inf`` near a forward singularity."""
        return self.forces(model, sample.poses, sample.twists, twist_rates(sample))

    def static(self, model: Any, poses: Pose) -> np.ndarray:
        """The forces at rest, ``(N, n_motors)``: gravity and the external wrench only."""
        n = int(np.prod(poses.batch_shape)) if poses.batch_shape else 1
        zero = np.zeros((n, 6))
        return self.forces(model, poses, zero, zero)

    def path_coefficients(
        self, model: Any, poses: Pose, tangent: np.ndarray, tangent_rate: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(a, b, c)``, each ``(N, n_motors)``: ``tau = a sddot + b sdot^2 + c`` along a path
        (:func:`screwkin.dynamics.path_force_coefficients`).

        Raises
        ------
        SingularConfigurationError
            At a forward singularity (the caller names where).
        """
        co = path_force_coefficients(
            model, poses, tangent, tangent_rate, self.inertia, **self._opts()
        )
        n = len(tangent)
        a, b, c = (np.asarray(x, dtype=float).reshape(n, -1) for x in (co.a, co.b, co.c))
        return a, b, c


def _hat(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _wrench_linearisation(
    pose: Pose, xi: np.ndarray, inertia: PlatformInertia, gravity: np.ndarray, external: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(w0, D, M_P)`` of :func:`screwkin.dynamics.platform_wrench` at one numeric pose:
    ``w(xi', xi_dot) = w0 + D (xi' - xi) + M_P xi_dot + O(|xi' - xi|^2)``, closed form.

    With ``r = R c``, ``I = R I_P R^T`` and ``omega`` the angular part of ``xi``, the velocity
    products are ``f = m omega x (omega x r)`` and ``m_P = omega x I omega`` (``v_P`` enters
    none: ``a_P`` is the acceleration of ``P`` itself), so ``D = [[m (omega r^T + (omega . r)
    I_3 - 2 r omega^T), 0], [[omega]x I - [I omega]x, 0]]``; ``M_P`` is
    :func:`screwkin.dynamics.spatial_inertia`.
    """
    R = np.asarray(pose.rotation, dtype=float)
    m = inertia.mass
    r = R @ inertia.com_offset
    Ib = R @ inertia.inertia_about_P @ R.T
    w = xi[0:3]
    g = np.asarray(gravity, dtype=float)
    Iw = Ib @ w
    W, H = _hat(w), _hat(r)
    f = m * (W @ (W @ r)) - m * g
    mom = W @ Iw - m * (H @ g)
    w0 = np.concatenate([f, mom])
    if external is not None:
        w0 = w0 - np.asarray(external, dtype=float)
    D = np.zeros((6, 6))
    D[0:3, 0:3] = m * (np.outer(w, r) + float(w @ r) * np.eye(3) - 2 * np.outer(r, w))
    D[3:6, 0:3] = W @ Ib - _hat(Iw)
    MP = np.zeros((6, 6))
    MP[0:3, 0:3], MP[0:3, 3:6] = -m * H, m * np.eye(3)
    MP[3:6, 0:3], MP[3:6, 3:6] = Ib, m * H
    return w0, D, MP


def dynamics_of(
    inertia: PlatformInertia | None, gravity: Any = GRAVITY, carriage_mass: Any = None
) -> Dynamics | None:
    """The planners' ``inertia=``, ``gravity=``, ``carriage_mass=`` keywords as a
    :class:`Dynamics` (``None`` without ``inertia``).

    Raises
    ------
    InvalidArgumentError
        On ``carriage_mass`` without ``inertia``, or malformed values.
    """
    if inertia is None:
        if carriage_mass is not None:
            raise InvalidArgumentError(
                "carriage_mass", "carriage masses need the platform's inertia=PlatformInertia(...)"
            )
        return None
    return Dynamics(inertia, gravity, carriage_mass)


def twist_rates(sample: Any) -> np.ndarray:
    """The sample's twist rates, or the time derivative of its twists when it has none."""
    rates = getattr(sample, "twist_rates", None)
    if rates is not None:
        return np.asarray(rates, dtype=float)
    tw = np.asarray(sample.twists, dtype=float)
    if len(tw) < 2:
        return np.zeros_like(tw)
    return np.gradient(tw, np.asarray(sample.times, dtype=float), axis=0)
