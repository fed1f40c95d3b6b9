"""Check a trajectory against motor limits, the singularity margin and platform bounds everywhere.

The trajectory is sampled at a fine rate (default 1 kHz); motor coordinates come from the model's
inverse kinematics of the sampled poses and their rates from the trajectory
(:meth:`~planner.trajectory.result.Trajectory.sample`). Each limit is compared as a ratio: a sample
breaks a limit when ``|value| > (1 + tolerance) * limit`` (travel: by more than ``tolerance``
times the travel range, or 1 mm times ``tolerance`` for a one-sided limit), a margin when
``m < (1 - tolerance) * margin``. The jerk is the central difference of the sampled
accelerations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..limits import FootDisk, MotorLimits, PlatformBounds, SingularityMargin

__all__ = ["LimitCheck", "check_trajectory"]


@dataclass(frozen=True)
class LimitCheck:
    """Result of :func:`check_trajectory`.

    Attributes
    ----------
    times
        The sample times, s.
    worst
        Per sample the largest relative excess over any limit (``<= 0`` where all hold with
        no slack; compare with ``tolerance``), ``(n_samples,)``.
    families
        Per limit family (``"qddot[2]"``, ``"inverse_margin[0]"``, ...) its largest relative
        excess over the samples.
    tolerance
        The relative tolerance used.
    excess
        Per family the relative excess at every sample, ``(n_samples,)``.
    rate
        The sampling rate of :func:`check_trajectory`, Hz (``None`` when the check was made
        on a sample given to it, whose rate it does not know).
    """

    times: np.ndarray
    worst: np.ndarray
    families: dict[str, float]
    tolerance: float
    excess: dict[str, np.ndarray]
    rate: float | None = None

    @property
    def ok(self) -> bool:
        """True when no sample breaks a limit by more than the tolerance."""
        return bool(np.all(self.worst <= self.tolerance))

    @property
    def broken(self) -> list[str]:
        """Families broken by more than the tolerance, worst first, with their excess."""
        bad = [(v, k) for k, v in self.families.items() if v > self.tolerance]
        return [f"{k} (by {100 * v:.3g}%)" for v, k in sorted(bad, reverse=True)]


def check_trajectory(
    trajectory: Any,
    limits: MotorLimits,
    margin: SingularityMargin | None = None,
    bounds: PlatformBounds | None = None,
    rate: float = 1000.0,
    tolerance: float = 1e-3,
    *,
    sample: Any = None,
) -> LimitCheck:
    """Sample ``trajectory`` at ``rate`` Hz and measure every limit's relative excess.

    Parameters
    ----------
    trajectory
        A :class:`~planner.trajectory.result.Trajectory`.
    limits, margin, bounds
        What to check (``margin``/``bounds`` optional).
    rate
        Sampling rate, Hz.
    tolerance
        Relative slack (see the module docstring).
    sample
        ``trajectory.sample_at_rate(rate)`` when the caller already has it
        (:class:`~planner.trajectory.result.TrajectorySample`); it is used as given, not resampled.

    Returns
    -------
    LimitCheck
        The check. A planned trajectory carries the planner's own final check
        (``trajectory.stats.check``, :class:`~planner.trajopt.plan.PlanStats`); when that one was
        made at the same ``rate`` and ``tolerance`` against the very ``limits``, ``margin``
        and ``bounds`` objects of its problem (``trajectory.problem``), it is returned instead
        of being computed again (same trajectory, same samples: the same numbers).
    """
    done = _planner_check(trajectory, limits, margin, bounds, rate, tolerance)
    if done is not None:
        return done
    smp = trajectory.sample_at_rate(rate) if sample is None else sample
    t = smp.times
    cols: dict[str, np.ndarray] = {}

    def ratio(name: str, value: np.ndarray, bound: np.ndarray) -> None:
        for j in range(value.shape[1]):
            cols[f"{name}[{j}]"] = np.abs(value[:, j]) / bound[j] - 1

    ratio("qdot", smp.qdot, limits.velocity)
    ratio("qddot", smp.qddot, limits.acceleration)
    if limits.jerk is not None and len(t) > 2:
        ratio("jerk", np.gradient(smp.qddot, t, axis=0), limits.jerk)
    span = limits.upper - limits.lower
    scale = np.where(np.isfinite(span), span, 1e-3)
    for j in range(smp.q.shape[1]):
        over = np.maximum(smp.q[:, j] - limits.upper[j], limits.lower[j] - smp.q[:, j])
        if np.isfinite(over).any():
            cols[f"q[{j}]"] = np.where(np.isfinite(over), over, -1.0) / scale[j]
    n_feet = smp.q.shape[1] // 2
    for name, value, bound in (
        ("foot_speed", smp.qdot, limits.foot_speed),
        ("foot_acceleration", smp.qddot, limits.foot_acceleration),
    ):
        if bound is not None:
            norms = np.linalg.norm(value.reshape(len(t), n_feet, 2), axis=-1)
            for i in range(n_feet):
                cols[f"{name}[{i}]"] = norms[:, i] / bound[i] - 1
    if limits.foot_regions is not None:
        xy = smp.q.reshape(len(t), n_feet, 2)
        for i, region in enumerate(limits.foot_regions):
            if isinstance(region, FootDisk):
                d = np.linalg.norm(xy[:, i] - np.asarray(region.center), axis=-1)
                cols[f"foot_region[{i}]"] = d / region.radius - 1
            else:
                excess = (xy[:, i] @ region.A.T - region.b).max(axis=-1)
                cols[f"foot_region[{i}]"] = excess / 1e-3
    if margin is not None:
        for i in range(smp.inverse_margins.shape[1]):
            if margin.inverse > 0:
                cols[f"inverse_margin[{i}]"] = 1 - smp.inverse_margins[:, i] / margin.inverse
        if margin.forward > 0:
            cols["forward_margin"] = 1 - smp.forward_margin / margin.forward
    if bounds is not None:
        z = smp.poses.position[:, 2]
        if np.isfinite(bounds.z_max):
            cols["z_max"] = (z - bounds.z_max) / 1e-3
        if np.isfinite(bounds.z_min):
            cols["z_min"] = (bounds.z_min - z) / 1e-3
        if bounds.tilt_max < np.pi:
            tilt = np.arccos(np.clip(smp.poses.rotation[:, 2, 2], -1, 1))
            cols["tilt"] = tilt / bounds.tilt_max - 1
        if bounds.spherical_cone is not None and hasattr(trajectory.model, "limb_geometry"):
            s5z = np.asarray(trajectory.model.limb_geometry(smp.poses).s5)[..., 2]
            cone = np.arccos(np.clip(s5z, -1, 1))
            for i in range(cone.shape[1]):
                cols[f"cone[{i}]"] = cone[:, i] / bounds.spherical_cone - 1
    stacked = np.stack(list(cols.values()), axis=1) if cols else np.zeros((len(t), 0))
    worst = stacked.max(axis=1) if cols else np.full(len(t), -np.inf)
    families = {k: float(v.max()) for k, v in cols.items()}
    return LimitCheck(
        t, worst, families, float(tolerance), cols, None if sample is not None else float(rate)
    )


def _planner_check(
    trajectory: Any,
    limits: MotorLimits,
    margin: SingularityMargin | None,
    bounds: PlatformBounds | None,
    rate: float,
    tolerance: float,
) -> LimitCheck | None:
    """The check the planner already made of ``trajectory`` with these settings, or ``None``.

    Reused only when it is a :class:`LimitCheck` made by :func:`check_trajectory` at the same
    rate and tolerance, and the trajectory's problem holds the same limit objects (identity,
    so a changed or rebuilt limit set is always checked afresh)."""
    check = getattr(getattr(trajectory, "stats", None), "check", None)
    problem = getattr(trajectory, "problem", None)
    if not isinstance(check, LimitCheck) or problem is None or check.rate is None:
        return None
    same = (
        check.rate == float(rate)
        and check.tolerance == float(tolerance)
        and getattr(problem, "limits", None) is limits
        and getattr(problem, "margin", None) is margin
        and getattr(problem, "bounds", None) is bounds
    )
    return check if same else None
