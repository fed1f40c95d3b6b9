"""Gains and cost weights of the resolved-rate controller (:mod:`planner.control.rrc`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import InvalidLimitsError

__all__ = ["BARRIER_CLOSURE_CAP", "BARRIER_FLOOR_RATE", "ControllerGains", "TaskWeights"]

#: Largest fraction of a margin's excess the adaptive barrier lets close in one tick (the
#: margin guard accepts up to twice that, so an accepted tick keeps half the excess).
BARRIER_CLOSURE_CAP = 0.25
#: Rate (1/s) below which the adaptive barrier never holds a margin back: where the margin's
#: own curvature takes the whole deceleration the motors have, the margin may still close at
#: ``BARRIER_FLOOR_RATE (m - m_min)`` (the fixed barrier's former default).
BARRIER_FLOOR_RATE = 5.0


@dataclass(frozen=True)
class ControllerGains:
    """Feedback gains.

    Parameters
    ----------
    position, orientation
        Pose-error gains ``k_p`` (1/s) and ``k_R`` (1/s): ``xdot_d = xdot_ff + K e``.
    posture
        Gain ``k_q`` (1/s) of the posture task ``u -> k_q (q_ref - q)``.
    barrier
        ``None``: the adaptive barrier (the default of the scenario files' closed loop). A
        margin with excess ``d = m - m_min`` may close at the braking-consistent rate
        ``beta(d) = sqrt(a^2 dt^2 + 2 a d) - a dt`` (about ``sqrt(2 a d)``), with
        ``a = barrier_braking * sum_j |(G M)_j| a_j`` the margin deceleration the motors'
        braking decelerations ``a_j`` give through the margin's gradient per unit command, and
        at most the fraction :data:`BARRIER_CLOSURE_CAP` of ``d`` per tick (see
        :mod:`planner.control.rrc`). A number (default 5.0) is the fixed rate ``gamma / dt``
        (1/s): a margin may close at most this fraction of its excess per second
        (``gamma = barrier * dt``, capped at 1). The fixed rate stays the library default
        because, with travel dampers pinning axes and motor lag, the adaptive rule brakes later
        than the motors can and falls back on about 2 % of the ticks of a 100 000-tick random
        soak (the fixed rate: under 0.2 %); the adaptive one tracks every shipped scenario to
        under 0.5 mm where 5/s lags by 15 mm on the bend.
        The platform bounds' rows (:mod:`planner.control.bounds`) always take the
        braking-consistent closure, with this rate (or 5/s) as its floor.
    barrier_braking
        Fraction (in ``(0, 1]``) of the margin deceleration the adaptive barrier plans to
        brake with; the rest is left to the tracking task and to the change of ``G M`` along
        the motion.
    """

    position: float = 20.0
    orientation: float = 20.0
    posture: float = 1.0
    barrier: float | None = 5.0
    barrier_braking: float = 0.5

    def __post_init__(self) -> None:
        for name in ("position", "orientation", "posture"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidLimitsError(f"gains.{name}", f"must be >= 0, got {v!r}")
        b = self.barrier
        if b is not None and not (isinstance(b, (int, float)) and math.isfinite(b) and b > 0):
            raise InvalidLimitsError(
                "gains.barrier", f"must be a positive rate (1/s) or None (adaptive), got {b!r}"
            )
        f = self.barrier_braking
        if not (isinstance(f, (int, float)) and math.isfinite(f) and 0 < f <= 1):
            raise InvalidLimitsError("gains.barrier_braking", f"must be in (0, 1], got {f!r}")


@dataclass(frozen=True)
class TaskWeights:
    """Cost weights.

    Parameters
    ----------
    position
        Weight on the linear-velocity residual, per (m/s)^2.
    orientation
        Weight on the angular-velocity residual, per (rad/s)^2 (default ``0.01``: a 0.1 m
        lever arm, so 1 rad/s counts like 0.1 m/s).
    posture
        ``w_p``, weight of the posture task, per (m/s)^2 of motor velocity (0 disables it).
    margin
        ``w_m``, reward on the rate of ``sum_i log(m_i - m_min,i)`` (0 disables it).
    damping
        ``lambda``, Tikhonov term on ``u`` that keeps the Hessian positive definite at an
        inverse singularity (where ``M`` loses rank).
    """

    position: float = 1.0
    orientation: float = 0.01
    posture: float = 0.0
    margin: float = 0.0
    damping: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("position", "orientation", "posture", "margin", "damping"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidLimitsError(f"weights.{name}", f"must be >= 0, got {v!r}")
        if self.damping <= 0 and self.posture <= 0:
            raise InvalidLimitsError(
                "weights.damping", "must be positive unless the posture weight is (convexity)"
            )
