"""The 3-RPS parallel manipulator: three R-P-S legs, three degrees of freedom."""

from .model import ThreeRPS

__all__ = ["ThreeRPS"]
