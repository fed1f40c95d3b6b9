"""Resolved-rate control: the QP controller, its solver backends, closed-loop simulation."""

from .rrc import ControllerGains, ResolvedRateController, StepReport, TaskWeights, braking_velocity
from .simulate import SimulationResult, simulate

__all__ = [
    "ControllerGains",
    "ResolvedRateController",
    "SimulationResult",
    "StepReport",
    "TaskWeights",
    "braking_velocity",
    "simulate",
]
