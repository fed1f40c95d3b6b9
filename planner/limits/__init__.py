"""Limits: one :class:`Limit` base, one module per group, one naming scheme.

=====================  ================================================================
module                 limits
=====================  ================================================================
:mod:`.motor`          :class:`MotorLimits`: travel, velocity, acceleration, jerk per axis
:mod:`.feet`           foot speed, foot acceleration, foot travel regions (planar feet)
:mod:`.margin`         :class:`SingularityMargin`: inverse and forward margins
:mod:`.platform`       :class:`PlatformBounds`: height, tilt, spherical-joint cone, speed
:mod:`.force`          motor forces per axis and per foot (``MotorLimits(force=...)``), with
                       the platform's :class:`Dynamics`
=====================  ================================================================

:class:`LimitSet` decomposes the public constructors into limits for one model; each limit
lowers itself into the planner's NLP, the fixed-path timing and the controller's QP
(:mod:`planner.limits.base`).
"""

from .base import FORMULATIONS, Formulation, Limit, Violation, label
from .feet import (
    FootAcceleration,
    FootDisk,
    FootPolygon,
    FootRegions,
    FootSpeed,
    inscribed_polygon,
)
from .force import Dynamics, FootForce, ForceLimit, MotorForce
from .limit_set import LimitSet
from .margin import ForwardMargin, InverseMargin, SingularityMargin
from .motor import Acceleration, Jerk, MotorLimits, Travel, Velocity
from .platform import Height, PlatformBounds, PlatformSpeed, SphericalCone, Tilt

__all__ = [
    "FORMULATIONS",
    "Acceleration",
    "Dynamics",
    "FootAcceleration",
    "FootDisk",
    "FootForce",
    "FootPolygon",
    "FootRegions",
    "FootSpeed",
    "ForceLimit",
    "Formulation",
    "ForwardMargin",
    "Height",
    "InverseMargin",
    "Jerk",
    "Limit",
    "LimitSet",
    "MotorForce",
    "MotorLimits",
    "PlatformBounds",
    "PlatformSpeed",
    "SingularityMargin",
    "SphericalCone",
    "Tilt",
    "Travel",
    "Velocity",
    "Violation",
    "inscribed_polygon",
    "label",
]
