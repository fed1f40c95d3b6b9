"""Time-optimal timing along a fixed path (TOPP-RA)."""

from .toppath import time_optimal_along_path

__all__ = ["time_optimal_along_path"]
