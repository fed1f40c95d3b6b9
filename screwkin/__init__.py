"""screwkin: screw algebra, screw systems and reciprocal-screw Jacobians of parallel robots."""

from .errors import ScrewkinError
from .pose import Pose
from .screw import is_reciprocal, line, reciprocal_product, screw

__all__ = ["Pose", "ScrewkinError", "is_reciprocal", "line", "reciprocal_product", "screw"]
