"""screwkin: screw algebra, screw systems and reciprocal-screw Jacobians of parallel robots."""

from .codegen import export_c
from .dynamics import GRAVITY, PlatformInertia
from .errors import ScrewkinError
from .jacobian import motor_rates, parallel_jacobians, platform_twist
from .limb import Limb
from .pose import Pose
from .screw import is_reciprocal, line, reciprocal_product, screw
from .statics import resolve_wrench
from .systems import MotionSpace, ScrewSystem

__all__ = [
    "GRAVITY",
    "Limb",
    "MotionSpace",
    "PlatformInertia",
    "Pose",
    "ScrewSystem",
    "ScrewkinError",
    "export_c",
    "is_reciprocal",
    "line",
    "motor_rates",
    "parallel_jacobians",
    "platform_twist",
    "reciprocal_product",
    "resolve_wrench",
    "screw",
]
