"""Per-axis motor limits: travel, velocity, acceleration and jerk (and motor forces).

:class:`MotorLimits` is the public constructor of every motor limit, per axis and (for robots
with planar feet) per foot; :meth:`MotorLimits.limits` decomposes it into the :class:`Limit`
objects below and those of :mod:`planner.limits.feet` and :mod:`planner.limits.force`. Units are
the motor coordinates' (m, m/s, m/s^2, m/s^3 for both shipped six-dof robots; forces in N).
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from ..errors import InvalidLimitsError
from ._validate import length_of, per_axis, positive
from .base import Limit, Violation, label, model_name
from .feet import FootAcceleration, FootDisk, FootPolygon, FootRegions, FootSpeed
from .force import Dynamics, FootForce, MotorForce
from .nlp_rows import KnotContext, KnotRows
from .qp_rows import AxisBox, AxisDamper, QPContext
from .topp_rows import StageContext, StageRows, acceleration_rows, speed_rows

__all__ = ["Acceleration", "Jerk", "MotorLimits", "Travel", "Velocity"]

#: Length scale (m) of a one-sided travel limit's relative excess.
TRAVEL_SCALE = 1e-3


@dataclass(frozen=True)
class MotorLimits:
    """Limits of the motor axes.

    Parameters
    ----------
    velocity
        Largest speed ``|qdot_j|`` per axis, m/s (scalar or ``(n,)``), positive.
    acceleration
        Largest ``|qddot_j|`` per axis, m/s^2, positive.
    lower, upper
        Travel limits ``lower_j <= q_j <= upper_j``, m; may be infinite; ``lower < upper``.
    jerk
        Optional largest ``|dddq_j|``, m/s^3.
    foot_speed, foot_acceleration
        Optional coupled planar-motor limits: largest ``|(xdot_i, ydot_i)|`` and
        ``|(xddot_i, yddot_i)|`` of each foot ``i`` (scalar or per foot), for drivers whose
        limit is on the foot's speed in the plane rather than per axis. Only for robots with
        planar feet (:class:`~screwkin.manipulators.base.PlanarFeet`).
    foot_regions
        Optional travel region per foot (:class:`FootDisk` or :class:`FootPolygon`), one per foot.
    force
        Optional largest motor force ``|tau_j|`` per axis, N (the generalised force dual to
        ``qdot_j``; :mod:`planner.limits.force`). Needs the platform's mass properties: the
        planners take ``inertia=PlatformInertia(...)`` and ``gravity=``.
    foot_force
        Optional largest force ``|(tau_2i, tau_2i+1)|`` of each foot's planar motor, N (robots
        with planar feet).
    n_axes
        Number of motor axes. By default it follows the arrays given (every per-axis array
        must then have the same length) or, when all are scalars, the robot the limits are used
        with (:meth:`bind`).

    Raises
    ------
    InvalidLimitsError
        On non-positive velocity/acceleration/jerk, ``lower >= upper``, NaN, or lengths that
        disagree with each other or with ``n_axes``.
    """

    velocity: Any
    acceleration: Any
    lower: Any = -np.inf
    upper: Any = np.inf
    jerk: Any = None
    foot_speed: Any = None
    foot_acceleration: Any = None
    foot_regions: tuple[FootDisk | FootPolygon, ...] | None = None
    n_axes: int | None = None
    force: Any = None
    foot_force: Any = None

    _AXIS_FIELDS: ClassVar[tuple[str, ...]] = (
        "velocity",
        "acceleration",
        "lower",
        "upper",
        "jerk",
        "force",
    )
    _FOOT_FIELDS: ClassVar[tuple[str, ...]] = ("foot_speed", "foot_acceleration", "foot_force")

    def __post_init__(self) -> None:
        n = self._axes()
        set_ = object.__setattr__
        set_(self, "n_axes", n)
        width = 1 if n is None else n
        for name in ("velocity", "acceleration"):
            set_(self, name, positive(getattr(self, name), width, name))
        lower = per_axis(self.lower, width, "lower", allow_inf=True)
        upper = per_axis(self.upper, width, "upper", allow_inf=True)
        if np.any(lower >= upper):
            bad = np.flatnonzero(lower >= upper).tolist()
            raise InvalidLimitsError("lower/upper", f"need lower < upper; broken on axes {bad}")
        set_(self, "lower", lower)
        set_(self, "upper", upper)
        for name in ("jerk", "force"):
            if getattr(self, name) is not None:
                set_(self, name, positive(getattr(self, name), width, name))
        feet = self._feet(n)
        for name in self._FOOT_FIELDS:
            value = getattr(self, name)
            if value is not None:
                set_(self, name, positive(value, 1 if feet is None else feet, name, "foot"))
        if self.foot_regions is not None:
            regions = tuple(self.foot_regions)
            if not all(isinstance(r, (FootDisk, FootPolygon)) for r in regions) or (
                feet is not None and len(regions) != feet
            ):
                want = "one per foot" if feet is None else f"{feet}, one per foot"
                raise InvalidLimitsError(
                    "foot_regions", f"expected FootDisk/FootPolygon regions, {want}"
                )
            set_(self, "foot_regions", regions)

    def _axes(self) -> int | None:
        """The number of axes: ``n_axes`` or the common length of the per-axis arrays."""
        given = self.n_axes
        if given is not None and not (isinstance(given, (int, np.integer)) and given > 0):
            raise InvalidLimitsError("n_axes", f"must be a positive integer, got {given!r}")
        lengths = {
            name: n
            for name in self._AXIS_FIELDS
            if (n := length_of(getattr(self, name), name)) is not None and n != 1
        }
        if given is not None:
            bad = {k: v for k, v in lengths.items() if v != given}
            if bad:
                raise InvalidLimitsError(
                    next(iter(bad)), f"has {next(iter(bad.values()))} entries but n_axes={given}"
                )
            return int(given)
        if len(set(lengths.values())) > 1:
            raise InvalidLimitsError(
                "/".join(lengths), f"per-axis lengths disagree: {lengths}; give one per axis"
            )
        if lengths:
            return next(iter(lengths.values()))
        feet = {
            name: n
            for name in self._FOOT_FIELDS
            if (n := length_of(getattr(self, name), name)) is not None and n != 1
        }
        if self.foot_regions is not None and len(tuple(self.foot_regions)) > 1:
            feet["foot_regions"] = len(tuple(self.foot_regions))
        if len(set(feet.values())) > 1:
            raise InvalidLimitsError("/".join(feet), f"per-foot lengths disagree: {feet}")
        return 2 * next(iter(feet.values())) if feet else None

    @staticmethod
    def _feet(n: int | None) -> int | None:
        return None if n is None else n // 2

    @property
    def has_feet(self) -> bool:
        """True when any coupled planar-motor (per-foot) limit is set."""
        return any(
            x is not None
            for x in (self.foot_speed, self.foot_acceleration, self.foot_regions, self.foot_force)
        )

    @property
    def has_force(self) -> bool:
        """True when a motor force limit (per axis or per foot) is set."""
        return self.force is not None or self.foot_force is not None

    def bind(self, model: Any) -> MotorLimits:
        """These limits for ``model`` (or a number of axes): scalars repeated per axis.

        Raises
        ------
        InvalidLimitsError
            When the limits were given for another number of axes than the model's motors.
        """
        n = int(model) if isinstance(model, (int, np.integer)) else int(model.n_motors)
        if self.n_axes == n:
            return self
        if self.n_axes is not None:
            owner = f"{n}" if isinstance(model, (int, np.integer)) else model_name(model)
            raise InvalidLimitsError(
                "limits",
                f"given for {self.n_axes} motor axes but {owner} has {n} motors; give one "
                "value per motor or a scalar",
            )
        return replace(self, n_axes=n)

    def limits(self, dynamics: Dynamics | None = None) -> list[Limit]:
        """The :class:`Limit` objects of these (bound) motor limits.

        ``dynamics`` (:class:`~planner.limits.force.Dynamics`) goes to the force limits; without
        it they are built but refused by every formulation (``inertia`` missing).
        """
        if self.n_axes is None:
            raise InvalidLimitsError("limits", "not bound to a robot yet; call bind(model)")
        out: list[Limit] = [
            Travel(self.lower, self.upper),
            Velocity(self.velocity),
            Acceleration(self.acceleration),
        ]
        if self.jerk is not None:
            out.append(Jerk(self.jerk))
        if self.foot_speed is not None:
            out.append(FootSpeed(self.foot_speed))
        if self.foot_acceleration is not None:
            out.append(FootAcceleration(self.foot_acceleration))
        if self.foot_regions is not None:
            out.append(FootRegions(self.foot_regions))
        if self.force is not None:
            out.append(MotorForce(self.force, dynamics))
        if self.foot_force is not None:
            out.append(FootForce(self.foot_force, dynamics))
        return out


# -- the per-axis limits --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _AxisBound(Limit):
    """``|x_j| <= bound_j`` per motor axis for a rate ``x`` of the motor coordinates."""

    bound: np.ndarray

    def labels(self, model: Any) -> tuple[str, ...]:
        return tuple(label(self.name, j) for j in range(len(self.bound)))

    @abstractmethod
    def _values(self, sample: Any) -> np.ndarray:
        """The limited rate at every sample, ``(n_samples, n_axes)``."""

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        x = self._values(sample)
        return {label(self.name, j): np.abs(x[:, j]) / b - 1 for j, b in enumerate(self.bound)}


@dataclass(frozen=True, eq=False)
class Velocity(_AxisBound):
    """``|qdot_j| <= velocity_j`` (m/s)."""

    name: ClassVar[str] = "velocity"
    rate_order: ClassVar[int | None] = 1

    def _values(self, sample: Any) -> np.ndarray:
        return sample.qdot

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``-v_j <= qdot_j <= v_j`` at the moving knots (the ends are at rest)."""
        b = np.asarray(self.bound, float)
        return [
            KnotRows(self.name, self.labels(ctx.model), ctx.at(ctx.qdot, "moving"), "moving", -b, b)
        ]

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """``(q_j' / velocity_j)^2 x <= 1`` at every check point (exact)."""
        return speed_rows(self.name, ctx.dq[..., None], self.bound)

    def qp_rows(self, ctx: QPContext) -> tuple[AxisBox, ...]:
        """Tier-1 box ``|u_j| <= velocity_j``."""
        return (AxisBox(self.name, np.asarray(self.bound, dtype=float), 1),)


@dataclass(frozen=True, eq=False)
class Acceleration(_AxisBound):
    """``|qddot_j| <= acceleration_j`` (m/s^2)."""

    name: ClassVar[str] = "acceleration"
    rate_order: ClassVar[int | None] = 2

    def _values(self, sample: Any) -> np.ndarray:
        return sample.qddot

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``-a_j <= qddot_j <= a_j`` at every knot."""
        b = np.asarray(self.bound, float)
        return [
            KnotRows(self.name, self.labels(ctx.model), ctx.at(ctx.qddot, "every"), "every", -b, b)
        ]

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """``|q_j' u + q_j'' x| <= acceleration_j`` at every check point (exact)."""
        return acceleration_rows(self.name, ctx, ctx.dq[..., None], ctx.ddq[..., None], self.bound)

    def qp_rows(self, ctx: QPContext) -> tuple[AxisBox, ...]:
        """Tier-1 box ``|u_j - u_prev,j| <= acceleration_j dt``."""
        return (AxisBox(self.name, np.asarray(self.bound, dtype=float), 2),)


@dataclass(frozen=True, eq=False)
class Jerk(_AxisBound):
    """``|dddq_j| <= jerk_j`` (m/s^3); sampled as the central difference of ``qddot``."""

    name: ClassVar[str] = "jerk"
    rate_order: ClassVar[int | None] = 3

    def _values(self, sample: Any) -> np.ndarray:
        if len(sample.times) < 3:
            return np.zeros_like(sample.qddot)
        return np.gradient(sample.qddot, sample.times, axis=0)

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``|qddot_{k+1} - qddot_k| / h_k <= j`` per interval (the jerk is piecewise constant)."""
        b = np.asarray(self.bound, float)
        d = ctx.qddot[:, 1:] - ctx.qddot[:, :-1]
        expr = d / ca.repmat(ctx.h, int(ctx.qddot.shape[0]), 1)
        return [KnotRows(self.name, self.labels(ctx.model), expr, "interval", -b, b)]


@dataclass(frozen=True, eq=False)
class Travel(Limit):
    """``lower_j <= q_j <= upper_j`` (m); either side may be infinite.

    Relative excess: the overshoot divided by the travel range (or by :data:`TRAVEL_SCALE`
    when one side is infinite).
    """

    lower: np.ndarray
    upper: np.ndarray
    name: ClassVar[str] = "travel"

    def labels(self, model: Any) -> tuple[str, ...]:
        return tuple(label(self.name, j) for j in self.axes)

    @property
    def axes(self) -> np.ndarray:
        """Axes with at least one finite side."""
        return np.flatnonzero(np.isfinite(self.lower) | np.isfinite(self.upper))

    @property
    def scale(self) -> np.ndarray:
        """Per axis the length that a relative excess of 1 stands for, m."""
        span = self.upper - self.lower
        return np.where(np.isfinite(span), span, TRAVEL_SCALE)

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        q = sample.q
        out = {}
        for j in self.axes:
            over = np.maximum(q[:, j] - self.upper[j], self.lower[j] - q[:, j])
            out[label(self.name, j)] = over / self.scale[j]
        return out

    def pose_violations(self, model: Any, pose: Any, q: np.ndarray) -> list[Violation]:
        out = []
        for j in self.axes:
            lo, hi = self.lower[j], self.upper[j]
            if q[j] > hi + 1e-9 or q[j] < lo - 1e-9:
                over = max(q[j] - hi, lo - q[j])
                out.append(
                    Violation(
                        label(self.name, j),
                        float(over / self.scale[j]),
                        f"{label(self.name, j)}: q = {q[j]:.6g} m outside [{lo:.6g}, {hi:.6g}] m "
                        f"(by {over:.3g} m)",
                    )
                )
        return out

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``lower_j <= q_j <= upper_j`` at the free knots, for the axes with a finite side;
        tightened by offsets of the travel range (:attr:`scale`)."""
        axes = [int(j) for j in self.axes]
        if not axes:
            return []
        expr = ctx.at(ctx.q, "free")[axes, :]
        return [
            KnotRows(
                self.name,
                self.labels(ctx.model),
                expr,
                "free",
                self.lower[axes],
                self.upper[axes],
                "offset",
                self.scale[axes],
            )
        ]

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """None: travel is a path limit, checked along the path."""
        return StageRows.along_path()

    def qp_rows(self, ctx: QPContext) -> tuple[AxisDamper, ...]:
        """Tier-2 braking dampers on the rest position ``X_j`` at the deceleration every axis
        can always use (:attr:`QPContext.brake_acc`)."""
        return (
            AxisDamper(
                self.name,
                np.asarray(self.lower, dtype=float),
                np.asarray(self.upper, dtype=float),
                ctx.brake_acc,
            ),
        )
