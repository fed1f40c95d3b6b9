"""Motor limits, the singularity margin, and platform bounds.

All limits are validated when constructed and stored as float64 arrays, one entry per motor axis
(``q = [x1, y1, x2, y2, x3, y3]`` for the Tsai-Tahmasebi robot, leg lengths for Gough-Stewart).
Travel limits may be infinite; velocity and acceleration limits must be finite and positive.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InvalidLimitsError

__all__ = [
    "FootDisk",
    "FootPolygon",
    "MotorLimits",
    "PlatformBounds",
    "SingularityMargin",
    "pose_violations",
]


def _per_axis(value: Any, n: int, name: str, *, allow_inf: bool = False) -> np.ndarray:
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    except (TypeError, ValueError) as exc:
        raise InvalidLimitsError(name, f"expected a number or {n} numbers, got {value!r}") from exc
    if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
        raise InvalidLimitsError(name, f"must be finite numbers, got {arr}")
    return arr


@dataclass(frozen=True)
class FootDisk:
    """Travel region of one planar-motor foot: a disk of ``radius`` (m) about ``center`` (m)."""

    center: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=float)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise InvalidLimitsError("foot disk center", f"expected two finite numbers, got {c}")
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise InvalidLimitsError("foot disk radius", f"must be positive, got {self.radius}")

    def contains(self, xy: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """True where the points ``(..., 2)`` lie inside the disk (within ``tol`` m)."""
        d = np.linalg.norm(np.asarray(xy, dtype=float) - np.asarray(self.center), axis=-1)
        return d <= self.radius + tol


@dataclass(frozen=True)
class FootPolygon:
    """Travel region of one foot: a convex polygon, vertices ``(k, 2)`` counter-clockwise (m).

    Stored as half-planes ``A xy <= b`` (one row per edge), the form the optimisers use.
    """

    vertices: Any
    A: np.ndarray = field(init=False, repr=False)
    b: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
            raise InvalidLimitsError(
                "foot polygon", f"expected (k>=3, 2) finite vertices, got {v.shape}"
            )
        edges = np.roll(v, -1, axis=0) - v
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        lengths = np.linalg.norm(normals, axis=1)
        if np.any(lengths <= 0):
            raise InvalidLimitsError("foot polygon", "has repeated vertices")
        normals = normals / lengths[:, None]
        b = np.einsum("ij,ij->i", normals, v)
        if np.any(normals @ v.T - b[:, None] > 1e-12 * max(1.0, np.abs(v).max())):
            raise InvalidLimitsError(
                "foot polygon", "must be convex with vertices in counter-clockwise order"
            )
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "A", normals)
        object.__setattr__(self, "b", b)

    def contains(self, xy: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """True where the points ``(..., 2)`` lie inside the polygon (within ``tol`` m)."""
        return np.all(np.asarray(xy, dtype=float) @ self.A.T <= self.b + tol, axis=-1)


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
        limit is on the foot's speed in the plane rather than per axis.
    foot_regions
        Optional travel region per foot (:class:`FootDisk` or :class:`FootPolygon`), one per foot.
    n_axes
        Number of motor axes (6 for both shipped six-dof robots).

    Raises
    ------
    InvalidLimitsError
        On non-positive velocity/acceleration/jerk, ``lower >= upper``, NaN, or wrong lengths.
    """

    velocity: Any
    acceleration: Any
    lower: Any = -np.inf
    upper: Any = np.inf
    jerk: Any = None
    foot_speed: Any = None
    foot_acceleration: Any = None
    foot_regions: tuple[FootDisk | FootPolygon, ...] | None = None
    n_axes: int = 6

    def __post_init__(self) -> None:
        n = self.n_axes
        if not isinstance(n, int) or n <= 0:
            raise InvalidLimitsError("n_axes", f"must be a positive integer, got {n!r}")
        set_ = object.__setattr__
        for name in ("velocity", "acceleration"):
            arr = _per_axis(getattr(self, name), n, name)
            if np.any(arr <= 0):
                raise InvalidLimitsError(name, f"must be positive on every axis, got {arr}")
            set_(self, name, arr)
        lower = _per_axis(self.lower, n, "lower", allow_inf=True)
        upper = _per_axis(self.upper, n, "upper", allow_inf=True)
        if np.any(lower >= upper):
            bad = np.flatnonzero(lower >= upper).tolist()
            raise InvalidLimitsError("lower/upper", f"need lower < upper; broken on axes {bad}")
        set_(self, "lower", lower)
        set_(self, "upper", upper)
        if self.jerk is not None:
            jerk = _per_axis(self.jerk, n, "jerk")
            if np.any(jerk <= 0):
                raise InvalidLimitsError("jerk", f"must be positive on every axis, got {jerk}")
            set_(self, "jerk", jerk)
        n_feet = n // 2
        for name in ("foot_speed", "foot_acceleration"):
            value = getattr(self, name)
            if value is not None:
                arr = _per_axis(value, n_feet, name)
                if np.any(arr <= 0):
                    raise InvalidLimitsError(name, f"must be positive for every foot, got {arr}")
                set_(self, name, arr)
        if self.foot_regions is not None:
            regions = tuple(self.foot_regions)
            if len(regions) != n_feet or not all(
                isinstance(r, (FootDisk, FootPolygon)) for r in regions
            ):
                raise InvalidLimitsError(
                    "foot_regions", f"expected {n_feet} FootDisk/FootPolygon regions, one per foot"
                )
            set_(self, "foot_regions", regions)

    @property
    def has_feet(self) -> bool:
        """True when any coupled planar-motor (per-foot) limit is set."""
        return any(
            x is not None for x in (self.foot_speed, self.foot_acceleration, self.foot_regions)
        )

    def violations(
        self,
        q: Any = None,
        qdot: Any = None,
        qddot: Any = None,
        tol: float = 1e-9,
    ) -> list[str]:
        """Describe every limit that ``q``, ``qdot`` or ``qddot`` (each ``(..., n)``) breaks.

        ``tol`` is an absolute slack in the limit's units. Returns an empty list when all hold.
        """
        out: list[str] = []

        def axis_check(name: str, x: Any, lo: np.ndarray, hi: np.ndarray) -> None:
            if x is None:
                return
            x = np.asarray(x, dtype=float).reshape(-1, self.n_axes)
            worst_hi = (x - hi).max(axis=0)
            worst_lo = (lo - x).max(axis=0)
            for j in range(self.n_axes):
                if worst_hi[j] > tol:
                    out.append(f"{name}[{j}] exceeds {hi[j]:.6g} by {worst_hi[j]:.3g}")
                if worst_lo[j] > tol:
                    out.append(f"{name}[{j}] is below {lo[j]:.6g} by {worst_lo[j]:.3g}")

        axis_check("q", q, self.lower, self.upper)
        axis_check("qdot", qdot, -self.velocity, self.velocity)
        axis_check("qddot", qddot, -self.acceleration, self.acceleration)

        def foot_norm_check(name: str, x: Any, bound: Any) -> None:
            if x is None or bound is None:
                return
            xy = np.asarray(x, dtype=float).reshape(-1, self.n_axes // 2, 2)
            worst = np.linalg.norm(xy, axis=-1).max(axis=0) - bound
            for i, w in enumerate(worst):
                if w > tol:
                    out.append(f"{name} of foot {i} exceeds {bound[i]:.6g} by {w:.3g}")

        foot_norm_check("speed", qdot, self.foot_speed)
        foot_norm_check("acceleration", qddot, self.foot_acceleration)
        if self.foot_regions is not None and q is not None:
            xy = np.asarray(q, dtype=float).reshape(-1, self.n_axes // 2, 2)
            for i, region in enumerate(self.foot_regions):
                if not np.all(region.contains(xy[:, i], tol)):
                    out.append(f"foot {i} leaves its travel region")
        return out


@dataclass(frozen=True)
class SingularityMargin:
    """Smallest allowed distances to singularity (dimensionless, as the model's margins).

    Parameters
    ----------
    inverse
        Lower bound on every limb's inverse margin (``|n_z,i|`` for Tsai-Tahmasebi), in
        ``[0, 1)``.
    forward
        Lower bound on the forward margin, in ``[0, 1)``.
    """

    inverse: float = 0.2
    forward: float = 0.05

    def __post_init__(self) -> None:
        for name in ("inverse", "forward"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or not 0 <= v < 1:
                raise InvalidLimitsError(f"margin.{name}", f"must be in [0, 1), got {v!r}")
            object.__setattr__(self, name, float(v))

    def violations(self, inverse_margins: Any, forward_margin: Any, tol: float = 1e-9) -> list[str]:
        """Describe where the margins fall below their bounds."""
        out = []
        inv = np.asarray(inverse_margins, dtype=float)
        if inv.size and inv.min() < self.inverse - tol:
            out.append(f"inverse margin {inv.min():.4g} below {self.inverse:.4g}")
        fwd = np.asarray(forward_margin, dtype=float)
        if fwd.size and fwd.min() < self.forward - tol:
            out.append(f"forward margin {fwd.min():.4g} below {self.forward:.4g}")
        return out


@dataclass(frozen=True)
class PlatformBounds:
    """Optional bounds on the platform pose and the passive joints.

    Parameters
    ----------
    z_min, z_max
        Height range of the platform's reference point, m.
    tilt_max
        Largest angle between the platform normal ``w`` and the base ``z`` axis, rad.
    spherical_cone
        Largest angle between a limb and the base normal at its spherical joint, rad (the
        joint's cone), or ``None``.
    """

    z_min: float = -np.inf
    z_max: float = np.inf
    tilt_max: float = np.pi
    spherical_cone: float | None = None

    def __post_init__(self) -> None:
        if not self.z_min < self.z_max:
            raise InvalidLimitsError(
                "z_min/z_max", f"need z_min < z_max, got {self.z_min}, {self.z_max}"
            )
        if not 0 < self.tilt_max <= np.pi:
            raise InvalidLimitsError("tilt_max", f"must be in (0, pi], got {self.tilt_max}")
        if self.spherical_cone is not None and not 0 < self.spherical_cone <= np.pi:
            raise InvalidLimitsError(
                "spherical_cone", f"must be in (0, pi], got {self.spherical_cone}"
            )


def pose_violations(
    model: Any,
    limits: MotorLimits,
    margin: SingularityMargin | None,
    bounds: PlatformBounds | None,
    pose: Any,
) -> list[str]:
    """Describe every limit one platform pose breaks; empty when the pose holds them all.

    The one check of a fixed pose (a scenario's start, goal, waypoint or path pose, the
    planner's given poses): the travel limits and foot regions of ``q = IK(pose)``
    (:meth:`MotorLimits.violations`), the singularity ``margin`` on the model's inverse and
    forward margins, and the platform ``bounds``: height ``z_min <= p_z <= z_max`` (m), tilt
    ``acos(R_zz) <= tilt_max`` and, for a model with limb geometry (Tsai-Tahmasebi), every
    limb's angle ``acos(s5_iz)`` to the base normal within ``spherical_cone``.

    Parameters
    ----------
    model
        The robot model (``inverse_kinematics``, ``inverse_margins``, ``forward_margin``).
    limits, margin, bounds
        What the pose must hold (``margin`` and ``bounds`` may be ``None``).
    pose
        One numeric :class:`~screwkin.Pose`.

    Raises
    ------
    screwkin.errors.ScrewkinError
        When the robot cannot reach the pose (from the model's inverse kinematics); the callers
        wrap it in their own error.
    """
    q = np.asarray(model.inverse_kinematics(pose), dtype=float)
    out = limits.violations(q=q)
    if margin is not None:
        out += margin.violations(model.inverse_margins(pose), model.forward_margin(pose))
    if bounds is None:
        return out
    z = float(pose.position[2])
    if not bounds.z_min <= z <= bounds.z_max:
        out.append(f"height {z:.4g} m outside bounds [{bounds.z_min:.4g}, {bounds.z_max:.4g}] m")
    tilt = float(np.arccos(np.clip(pose.rotation[2, 2], -1.0, 1.0)))
    if tilt > bounds.tilt_max:
        out.append(f"tilt {np.degrees(tilt):.3g} deg above {np.degrees(bounds.tilt_max):.3g} deg")
    if bounds.spherical_cone is not None and hasattr(model, "limb_geometry"):
        s5z = np.asarray(model.limb_geometry(pose).s5, dtype=float)[:, 2]
        cone = np.arccos(np.clip(s5z, -1.0, 1.0))
        if np.any(cone > bounds.spherical_cone):
            out.append(
                f"limb angle {np.degrees(cone.max()):.3g} deg at its spherical joint outside the "
                f"cone of {np.degrees(bounds.spherical_cone):.3g} deg"
            )
    return out
