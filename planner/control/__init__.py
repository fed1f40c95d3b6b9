"""Resolved-rate control: the QP controller, its solver backends, closed-loop simulation."""

from .rrc import ControllerGains, ResolvedRateController, StepReport, TaskWeights
from .simulate import SimulationResult, simulate

__all__ = [
    "ControllerGains",
    "ResolvedRateController",
    "SimulationResult",
    "StepReport",
    "TaskWeights",
    "simulate",
]
