"""Resolved-rate control: the QP controller, its solver backends, closed-loop simulation."""

from .rrc import (
    AssemblyModeLostError,
    ControllerGains,
    ResolvedRateController,
    StepReport,
    TaskWeights,
    braking_velocity,
)
from .simulate import SimulationResult, simulate

__all__ = [
    "AssemblyModeLostError",
    "ControllerGains",
    "ResolvedRateController",
    "SimulationResult",
    "StepReport",
    "TaskWeights",
    "braking_velocity",
    "simulate",
]
