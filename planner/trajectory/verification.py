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

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..limits import Dynamics, Limit, LimitSet, MotorLimits, PlatformBounds, SingularityMargin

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
        Per limit component (its label, :func:`planner.limits.label`: ``"acceleration[2]"``,
        ``"inverse_margin[0]"``, ...) its largest relative excess over the samples.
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
    extra: Sequence[Limit] = (),
    dynamics: Dynamics | None = None,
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
    extra
        Further :class:`~planner.limits.Limit` objects to check (e.g. the planner's model rows,
        :mod:`planner.trajopt.model_rows`).
    dynamics
        The platform's mass properties and gravity (:class:`~planner.limits.Dynamics`), needed
        when ``limits`` hold motor forces.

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
    cols = LimitSet.build(
        trajectory.model, limits, margin, bounds, extra=extra, dynamics=dynamics
    ).excess(smp)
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
