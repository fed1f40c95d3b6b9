"""Motor force limits: per axis ``|tau_j| <= F_j``; for planar feet the disk ``|tau_i| <= F_i``.

The motor forces of a motion are the model's inverse dynamics (:mod:`screwkin.dynamics`: the
Newton-Euler equations of the platform about ``P``, resolved through the reciprocal screws,
massless limbs, optional carriage point masses), so a force limit needs the platform's mass
properties and gravity: a :class:`Dynamics` (built by the planners from their ``inertia=``,
``gravity=`` and ``carriage_mass=`` keywords). Without it a force limit is refused by name in
every formulation (:meth:`ForceLimit.unsupported`).

Time scaling. A force is not homogeneous in time: under a uniform stretch ``t -> k t``,

.. math:: \\tau = \\tau_{dyn} / k^2 + \\tau_{static},

where ``tau_static`` is the part of gravity (and of a constant external wrench), the force at
rest at the same pose, and ``tau_dyn`` the rest (accelerations and velocity products, both of
order two in time). So :attr:`ForceLimit.rate_order` is ``None``, but a force limit is *not* a
path limit: slowing down helps as long as ``|tau_static| < F``. :meth:`ForceLimit.stretch`
gives the smallest ``k`` that restores each sample (``inf`` where gravity alone breaks the
limit); a free-path refinement that stretches time must use it instead of ``k^r``.

Fixed-path timing (:meth:`ForceLimit.stage_rows`). Along a path with ``x = sdot^2`` and
``u = sddot``, ``tau(s) = a(s) u + b(s) x + c(s)``
(:func:`screwkin.dynamics.path_force_coefficients`), linear in ``(u, x)`` as TOPP-RA's
joint-torque constraint: ``-F - c <= a u + b x <= F - c`` per axis, and for a disk
``|n_k . (a u + b x + c)| <= F cos(pi / P)`` on the normals of
:func:`~planner.limits.inscribed_polygon`. ``a``, ``b`` and ``c`` go through the inverse of
``J_F`` and are no spline, so the chord-error certificate of :mod:`planner.topp.certificate`
does not cover a force limit: it is enforced at the check points and *sampled* at the midpoints
between them by the adaptive loop (:func:`planner.topp.solve.solve_timing_adaptive`), which adds
check points until the sampled excess is within the tolerance; not a certificate.

Free-path planning (:meth:`MotorForce.knot_rows`, :meth:`FootForce.knot_rows`). The knot
function returns the inverse dynamics of each knot's pose, twist and twist rate
(:meth:`Dynamics.expression`, :attr:`~planner.limits.nlp_rows.KnotContext.force`); the rows
bound it per axis (tightened by scaling) or per foot as a squared norm, at every knot, and the
final stretch of the planner uses :meth:`ForceLimit.stretch`.

Control (:meth:`MotorForce.qp_rows`, :meth:`FootForce.qp_rows`). With ``xi = M u`` and the twist
rate ``(xi - xi_prev) / dt``, ``tau`` is linear in ``u`` up to the velocity products of one
tick's twist change (:meth:`Dynamics.linearised`): tier-2 twist rows
(:class:`~planner.limits.qp_rows.ForceRows`) the controller rewrites every tick.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from screwkin.errors import ScrewkinError, SingularConfigurationError
from screwkin.manipulators.base import PlanarFeet
from screwkin.pose import Pose

from ..errors import InvalidLimitsError, LimitViolationError
from .base import Formulation, Limit, Violation, label, model_name
from .feet import inscribed_polygon
from .force_dynamics import Dynamics, dynamics_of
from .nlp_rows import KnotContext, KnotRows, pair_norms2
from .qp_rows import ForceRows, QPContext
from .topp_rows import StageContext, StageRows

__all__ = ["Dynamics", "FootForce", "ForceLimit", "MotorForce", "dynamics_of"]


_NEEDS = {
    "plan": "plan_trajectory",
    "topp": "time_optimal_along_path",
    "control": "the controller",
}


@dataclass(frozen=True, eq=False)
class ForceLimit(Limit):
    """A bound on the motor forces of the motion (module docstring).

    Attributes
    ----------
    bound
        Per component the largest force, N.
    dynamics
        The :class:`Dynamics` the forces are computed with, or ``None`` (then the limit is
        refused by every formulation and its :meth:`excess` raises).
    """

    bound: np.ndarray
    dynamics: Dynamics | None = None
    rate_order: ClassVar[int | None] = None

    def labels(self, model: Any) -> tuple[str, ...]:
        return tuple(label(self.name, i) for i in range(len(self.bound)))

    def unsupported(self, model: Any, formulation: Formulation) -> str | None:
        """The base reasons, then a missing :class:`Dynamics` (no ``inertia=``)."""
        reason = super().unsupported(model, formulation)
        if reason is None and self.dynamics is None:
            return (
                f"{self.name} limits need the platform's mass properties: pass "
                f"inertia=PlatformInertia(...) (and gravity=...) to {_NEEDS[formulation]}"
            )
        return reason

    def _dynamics(self, model: Any) -> Dynamics:
        if self.dynamics is None:
            raise InvalidLimitsError(
                self.name,
                f"the motor forces of {model_name(model)} need the platform's mass properties: "
                "build the limits with dynamics=Dynamics(PlatformInertia(...), gravity)",
            )
        return self.dynamics

    @abstractmethod
    def _ratios(self, tau: np.ndarray) -> np.ndarray:
        """``(..., k)`` the force of each component over its bound."""

    def forces(self, model: Any, sample: Any) -> np.ndarray:
        """The motor forces ``(N, n_motors)`` on the samples, N (``inf`` at a singularity)."""
        return self._dynamics(model).on_sample(model, sample)

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        """``|tau| / F - 1`` per component (``inf`` near a forward singularity)."""
        r = self._ratios(self.forces(model, sample)) - 1
        return {lab: r[:, i] for i, lab in enumerate(self.labels(model))}

    def pose_violations(self, model: Any, pose: Any, q: np.ndarray) -> list[Violation]:
        """The force needed to *hold* the pose at rest (gravity, external wrench) over its bound."""
        if self.dynamics is None:
            return []
        try:
            tau = self.dynamics.static(model, pose)
        except ScrewkinError:
            return []
        r = self._ratios(tau)[0]
        return [
            Violation(
                label(self.name, i),
                float(r[i] - 1),
                f"{label(self.name, i)}: holding the payload at rest needs "
                f"{r[i] * self.bound[i]:.4g} N, more than {self.bound[i]:.4g} N",
            )
            for i in np.flatnonzero(r > 1 + 1e-9).tolist()
        ]

    def stretch(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        """The smallest uniform time stretch ``k >= 1`` that brings each sample within the
        limit, per label (1 where it holds; ``inf`` where the static force alone breaks it).

        With ``tau = tau_dyn / k^2 + tau_static`` (module docstring), per component
        ``|tau_dyn w + tau_static| <= F`` for ``w = 1 / k^2``, whose largest ``w`` in ``(0, 1]``
        is closed form (a linear bound per axis, a quadratic in ``w`` for a disk).
        """
        d = self._dynamics(model)
        tau = self.forces(model, sample)
        static = d.static(model, sample.poses)
        w = self._largest_weight(tau - static, static)
        k = np.where(w > 0, 1 / np.sqrt(np.minimum(np.where(w > 0, w, 1.0), 1.0)), np.inf)
        return {lab: k[:, i] for i, lab in enumerate(self.labels(model))}

    @abstractmethod
    def _largest_weight(self, dyn: np.ndarray, static: np.ndarray) -> np.ndarray:
        """``(N, k)`` the largest ``w >= 0`` with ``|dyn w + static| <= F`` (``0``: none)."""

    def _force_rows(self, ctx: QPContext, faces: np.ndarray, bound: np.ndarray) -> ForceRows:
        """The tier-2 twist rows ``|faces_r . tau(u)| <= bound_r`` of the controller, with
        ``tau(u)`` linear in the twist ``M u`` (:meth:`ForceRows.at`); ``faces (m, n_motors)``."""
        d = self._dynamics(ctx.model)
        model, dt = ctx.model, ctx.dt
        labels = tuple(self._face_labels(faces))
        m = len(faces)

        def at(
            pose: Pose, twist_prev: np.ndarray, force_map: np.ndarray | None = None
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            tau0, D, K = d.linearised(model, pose, twist_prev, force_map)
            # tau(u) = tau0 + D (xi - xi_prev) + K (xi - xi_prev) / dt, xi = M u, per face
            C = faces @ (D + K / dt)
            rest = faces @ tau0 - C @ twist_prev
            return C, -bound - rest, bound - rest

        return ForceRows(labels, np.zeros((m, 6)), -bound, bound, at)

    @abstractmethod
    def _face_labels(self, faces: np.ndarray) -> list[str]:
        """The label of each face row (the component it bounds)."""

    def _coefficients(self, ctx: StageContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``a, b, c`` ``(T, N, n_motors)`` at the check points of ``ctx``."""
        d = self._dynamics(ctx.model)
        s = ctx.s.ravel()
        poses = ctx.path.pose(s)
        xi, dxi = ctx.xi.reshape(-1, 6), ctx.dxi.reshape(-1, 6)
        try:
            a, b, c = d.path_coefficients(ctx.model, poses, xi, dxi)
        except SingularConfigurationError:
            bad = next(k for k in range(len(s)) if _singular(d, ctx.model, poses[k], xi[k], dxi[k]))
            raise LimitViolationError(
                f"the path at s = {s[bad]:.4f}",
                [
                    f"{self.name}: the limbs cannot balance the platform's load there (a forward "
                    "singularity); keep a forward margin (SingularityMargin) or change the path"
                ],
            ) from None
        shape = (*ctx.s.shape, -1)
        return a.reshape(shape), b.reshape(shape), c.reshape(shape)


def _singular(d: Dynamics, model: Any, pose: Pose, xi: np.ndarray, dxi: np.ndarray) -> bool:
    try:
        d.path_coefficients(model, pose, xi[None], dxi[None])
    except SingularConfigurationError:
        return True
    return False


@dataclass(frozen=True, eq=False)
class MotorForce(ForceLimit):
    """``|tau_j| <= force_j`` per motor axis (N)."""

    name: ClassVar[str] = "force"

    def _ratios(self, tau: np.ndarray) -> np.ndarray:
        return np.abs(tau) / self.bound

    def _largest_weight(self, dyn: np.ndarray, static: np.ndarray) -> np.ndarray:
        F = self.bound
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(dyn > 0, (F - static) / dyn, (-F - static) / dyn)
        w = np.where(dyn == 0, np.inf, room)
        return np.where(np.abs(static) > F, 0.0, np.maximum(w, 0.0))

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``-F_j <= tau_j <= F_j`` at every knot, ``tau`` the knot's inverse dynamics
        (:attr:`KnotContext.force`); tightened by scaling (the relative excess ``|tau_j| / F_j
        - 1`` of :meth:`excess`)."""
        b = np.asarray(self.bound, float)
        expr = ctx.at(ctx.force, "every")
        key = (self._dynamics(ctx.model).key,)
        return [KnotRows(self.name, self.labels(ctx.model), expr, "every", -b, b, key=key)]

    def qp_rows(self, ctx: QPContext) -> tuple[ForceRows, ...]:
        """Tier 2: ``|tau_j(u)| <= F_j`` with the forces linear in the command
        (:meth:`Dynamics.linearised`: the twist rate ``(M u - xi_prev) / dt``)."""
        n = len(self.bound)
        return (self._force_rows(ctx, np.eye(n), np.asarray(self.bound, dtype=float)),)

    def _face_labels(self, faces: np.ndarray) -> list[str]:
        return [label(self.name, j) for j in range(len(faces))]

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """``+-(a_j + l b_j) u + b_j x <= F_j -+ c_j`` at every check point (lever ``l``),
        divided by ``F_j``; held at the check points only (module docstring)."""
        a, b, c = self._coefficients(ctx)
        F = self.bound
        Au = (a + ctx.lever[..., None] * b) / F
        B = b / F
        off = c / F
        return StageRows(
            A=np.concatenate([Au, -Au], axis=-1),
            B=np.concatenate([B, -B], axis=-1),
            C=np.concatenate([1 - off, 1 + off], axis=-1),
        )


@dataclass(frozen=True, eq=False)
class FootForce(ForceLimit):
    """``|(tau_2i, tau_2i+1)| <= foot_force_i`` (N): the force of foot ``i``'s planar motor."""

    name: ClassVar[str] = "foot_force"
    requires: ClassVar[tuple[type, ...]] = (PlanarFeet,)

    def _ratios(self, tau: np.ndarray) -> np.ndarray:
        return np.linalg.norm(tau.reshape(*tau.shape[:-1], -1, 2), axis=-1) / self.bound

    def _largest_weight(self, dyn: np.ndarray, static: np.ndarray) -> np.ndarray:
        d = dyn.reshape(len(dyn), -1, 2)
        s0 = static.reshape(len(static), -1, 2)
        F = self.bound
        dd = (d**2).sum(-1)
        ds = (d * s0).sum(-1)
        ss = (s0**2).sum(-1)
        # |d w + s0|^2 <= F^2: dd w^2 + 2 ds w + ss - F^2 <= 0, largest root.
        disc = np.maximum(ds**2 - dd * (ss - F**2), 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(dd > 0, (-ds + np.sqrt(disc)) / dd, np.inf)
        return np.where(ss > F**2, 0.0, np.maximum(w, 0.0))

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``|tau_i|^2 <= foot_force_i^2`` at every knot for each foot's force vector
        (squared, exact: no polygon)."""
        b2 = np.asarray(self.bound, float) ** 2
        expr = pair_norms2(ctx.at(ctx.force, "every"))
        key = (self._dynamics(ctx.model).key,)
        labels = self.labels(ctx.model)
        return [KnotRows(self.name, labels, expr, "every", -np.inf, b2, "square", key=key)]

    def qp_rows(self, ctx: QPContext) -> tuple[ForceRows, ...]:
        """Tier 2: each foot's force disk replaced by its inscribed ``K``-gon
        (:func:`~planner.limits.inscribed_polygon`), ``|n_k . tau_i(u)| <= F_i cos(pi/K)``."""
        normals, cos = ctx.polygon
        k, feet = len(normals), len(self.bound)
        faces = np.zeros((feet * k, 2 * feet))
        for i in range(feet):
            faces[i * k : (i + 1) * k, 2 * i : 2 * i + 2] = normals
        bound = np.repeat(np.asarray(self.bound, dtype=float) * cos, k)
        return (self._force_rows(ctx, faces, bound),)

    def _face_labels(self, faces: np.ndarray) -> list[str]:
        k = len(faces) // len(self.bound)
        return [label(self.name, r // k) for r in range(len(faces))]

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """The disk ``|a_i u + b_i x + c_i| <= foot_force_i`` replaced by its inscribed polygon
        (:func:`~planner.limits.inscribed_polygon` with ``ctx.polygon_sides``): conservative by
        at most ``1 - cos(pi / P)``; held at the check points only (module docstring)."""
        a, b, c = self._coefficients(ctx)
        normals, shrink = inscribed_polygon(ctx.polygon_sides)
        eff = (self.bound * shrink)[:, None]  # (F, 1)
        pair = ctx.pairs
        Au = pair(a + ctx.lever[..., None] * b)
        T, N = ctx.s.shape

        def faces(v: np.ndarray) -> np.ndarray:
            return (np.einsum("tnfi,ki->tnfk", v, normals) / eff).reshape(T, N, -1)

        A, B, off = faces(Au), faces(pair(b)), faces(pair(c))
        return StageRows(
            A=np.concatenate([A, -A], axis=-1),
            B=np.concatenate([B, -B], axis=-1),
            C=np.concatenate([1 - off, 1 + off], axis=-1),
        )
