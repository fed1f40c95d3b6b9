"""The Tsai-Tahmasebi manipulator: three inextensible limbs on planar two-dof motors.

``model`` is the reference (numpy and CasADi), ``_compiled`` its numba twin."""

from .model import TsaiTahmasebi

__all__ = ["TsaiTahmasebi"]
