"""Robot models. Each follows :class:`~screwkin.manipulators.base.ParallelManipulator`."""

from .base import BatchKinematics, KinematicState, ParallelManipulator, SingularityReport
from .gough_stewart.model import GoughStewart
from .three_rps.model import ThreeRPS
from .tsai_tahmasebi.model import TsaiTahmasebi

__all__ = [
    "BatchKinematics",
    "GoughStewart",
    "KinematicState",
    "ParallelManipulator",
    "SingularityReport",
    "ThreeRPS",
    "TsaiTahmasebi",
]
