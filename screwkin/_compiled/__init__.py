"""Small compiled (numba) kernels shared by every fast path: linear algebra, SO(3), braking.

Private to screwkin and planner. The callers are the scalar-loop fast paths of the robot models
(:mod:`screwkin.manipulators.tsai_tahmasebi._compiled`,
:mod:`screwkin.manipulators.gough_stewart._compiled`,
:mod:`screwkin.manipulators.three_rps._compiled`), the controller's tick kernel
(:mod:`planner.control._kernel`) and, once this package is loaded, the single-pose check of
:class:`screwkin.pose.Pose` (:func:`pose_ok`; before that ``Pose`` uses its plain-Python twin, so
``import screwkin`` does not import numba). Every kernel works on caller-owned buffers where
that saves an allocation in a hot loop, and none of them divides by zero.
"""

from .braking import braking, braking_into
from .checks import pose_ok, positive_finite
from .linalg import cofactors, cofactors_by_minors, det, lu, lu_solve
from .so3 import exp_left, log_so3, rotation_error

__all__ = [
    "braking",
    "braking_into",
    "cofactors",
    "cofactors_by_minors",
    "det",
    "exp_left",
    "log_so3",
    "lu",
    "lu_solve",
    "pose_ok",
    "positive_finite",
    "rotation_error",
]
