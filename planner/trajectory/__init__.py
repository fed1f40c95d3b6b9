"""Trajectories: the result type, paths in motor space, sampling and the between-knot check."""

from .result import KnotTrajectory, PathTrajectory, Trajectory, TrajectorySample
from .sampler import ReferenceSampler
from .verification import LimitCheck, check_trajectory

__all__ = [
    "KnotTrajectory",
    "LimitCheck",
    "PathTrajectory",
    "ReferenceSampler",
    "Trajectory",
    "TrajectorySample",
    "check_trajectory",
]
