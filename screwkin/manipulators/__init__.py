"""Robot models. Each follows :class:`~screwkin.manipulators.base.ParallelManipulator`."""

from .base import KinematicState, ParallelManipulator, SingularityReport

__all__ = ["KinematicState", "ParallelManipulator", "SingularityReport"]
