"""Gains and cost weights of the resolved-rate controller (:mod:`planner.control.rrc`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import InvalidLimitsError

__all__ = ["ControllerGains", "TaskWeights"]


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
        Barrier rate ``gamma / dt`` (1/s): a margin may close at most this fraction of its
        excess per second (``gamma = barrier * dt``, capped at 1).
    """

    position: float = 20.0
    orientation: float = 20.0
    posture: float = 1.0
    barrier: float = 5.0

    def __post_init__(self) -> None:
        for name in ("position", "orientation", "posture"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidLimitsError(f"gains.{name}", f"must be >= 0, got {v!r}")
        b = self.barrier
        if not (isinstance(b, (int, float)) and math.isfinite(b) and b > 0):
            raise InvalidLimitsError("gains.barrier", f"must be a positive rate (1/s), got {b!r}")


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
