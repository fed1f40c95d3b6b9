"""planner: trajectory optimisation and QP resolved-rate control on screwkin models."""

from .control.rrc import (
    AssemblyModeLostError,
    ControllerGains,
    ResolvedRateController,
    StepReport,
    TaskWeights,
)
from .control.simulate import SimulationResult, simulate
from .errors import (
    InfeasibleProblemError,
    InvalidLimitsError,
    InvalidStateError,
    LimitViolationError,
    PlannerError,
    ScenarioError,
)
from .limits import FootDisk, FootPolygon, MotorLimits, PlatformBounds, SingularityMargin
from .topp.toppath import time_optimal_along_path
from .trajectory.result import Trajectory, TrajectorySample
from .trajectory.sampler import ReferenceSampler
from .trajopt.plan import PlannedTrajectory, PlanOptions, PlanStats, plan_trajectory
from .trajopt.replan import replan, splice

__all__ = [
    "AssemblyModeLostError",
    "ControllerGains",
    "FootDisk",
    "FootPolygon",
    "InfeasibleProblemError",
    "InvalidLimitsError",
    "InvalidStateError",
    "LimitViolationError",
    "MotorLimits",
    "PlanOptions",
    "PlanStats",
    "PlannedTrajectory",
    "PlannerError",
    "PlatformBounds",
    "ReferenceSampler",
    "ResolvedRateController",
    "ScenarioError",
    "SimulationResult",
    "SingularityMargin",
    "StepReport",
    "TaskWeights",
    "Trajectory",
    "TrajectorySample",
    "plan_trajectory",
    "replan",
    "simulate",
    "splice",
    "time_optimal_along_path",
]
