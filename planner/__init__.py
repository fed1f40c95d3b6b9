"""planner: trajectory optimisation and QP resolved-rate control on screwkin models."""

from .errors import (
    InfeasibleProblemError,
    InvalidLimitsError,
    LimitViolationError,
    PlannerError,
    ScenarioError,
)
from .limits import FootDisk, FootPolygon, MotorLimits, PlatformBounds, SingularityMargin

__all__ = [
    "FootDisk",
    "FootPolygon",
    "InfeasibleProblemError",
    "InvalidLimitsError",
    "LimitViolationError",
    "MotorLimits",
    "PlannerError",
    "PlatformBounds",
    "ScenarioError",
    "SingularityMargin",
]
