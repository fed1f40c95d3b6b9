"""Robot models. Each follows :class:`~screwkin.manipulators.base.ParallelManipulator`."""

from .base import BatchKinematics, KinematicState, ParallelManipulator, SingularityReport
from .gough_stewart import GoughStewart
from .three_rps import ThreeRPS
from .tsai_tahmasebi import TsaiTahmasebi

__all__ = [
    "BatchKinematics",
    "GoughStewart",
    "KinematicState",
    "ParallelManipulator",
    "SingularityReport",
    "ThreeRPS",
    "TsaiTahmasebi",
]
