"""Kinematic pairs (R, P, H, C, U, S) as unit joint screws, and the reciprocal systems of chains.

Section 2.1 of the reference: each joint's twists form a screw system and the wrenches it cannot
resist form the reciprocal system,

=========  ==========================================  =====================================
joint      joint screws (rows of :meth:`screws`)        reciprocal system
=========  ==========================================  =====================================
R          ``[s; p x s]`` (zero pitch)                   5-system; its lines lie on planes
                                                        containing the axis
P          ``[0; s]`` (infinite pitch)                   5-system; its lines lie on planes
                                                        perpendicular to the axis
H          ``[s; p x s + h s]``                          5-system
C          R and a coaxial P                             4-system
U          two intersecting R                            4-system: lines through the centre,
                                                        lines in the plane of the axes, and
                                                        the couple normal to both axes
S          three non-coplanar R through the centre       3-system: the lines through the centre
=========  ==========================================  =====================================

Section 2.2: the reciprocal system of a serial chain is the intersection of the reciprocal
systems of its joints (:func:`chain_reciprocal`), e.g. U-S gives the line through both centres,
R-S and P-S give the planar pencils of Fig. 1.

Joint screws may be CasADi expressions (built from symbolic axes and points); screw systems are
numeric.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .backend import as_vector, is_symbolic, stack_rows
from .errors import DegenerateGeometryError, InvalidInputError
from .screw import DIRECTION_EPS, screw
from .systems import ScrewSystem, characteristic_length

__all__ = [
    "Cylindrical",
    "Helical",
    "Joint",
    "Prismatic",
    "Revolute",
    "Spherical",
    "Universal",
    "chain_reciprocal",
    "chain_screws",
    "chain_system",
    "dyad",
]


def _direction(v: Any, name: str) -> Any:
    d = as_vector(v, 3, name)
    if not is_symbolic(d) and d.ndim != 1:
        raise InvalidInputError(name, f"expected one 3-vector, got shape {d.shape}")
    if not is_symbolic(d) and np.linalg.norm(d) < DIRECTION_EPS:
        raise DegenerateGeometryError(f"{name} has zero length; a joint axis needs a direction")
    return d


def _point(v: Any, name: str) -> Any:
    p = as_vector(v, 3, name)
    if not is_symbolic(p) and p.ndim != 1:
        raise InvalidInputError(name, f"expected one 3-vector, got shape {p.shape}")
    return p


class Joint:
    """Base class of the kinematic pairs: a set of unit joint screws (one per freedom)."""

    #: Number of freedoms (rows of :meth:`screws`).
    dof: int = 0

    def screws(self) -> Any:
        """Unit joint screws as rows, ``(dof, 6)`` (a ``dof x 6`` CasADi matrix if symbolic)."""
        raise NotImplementedError

    def screw_system(self, tol: float | None = None) -> ScrewSystem:
        """The joint's screw system (its ``dof``-system of twists)."""
        return ScrewSystem(self.screws(), tol)

    def reciprocal_system(self, tol: float | None = None) -> ScrewSystem:
        """The ``(6 - dof)``-system of screws reciprocal to every twist of the joint."""
        return self.screw_system(tol).reciprocal()


@dataclass(frozen=True, eq=False)
class Revolute(Joint):
    """Revolute joint: a zero-pitch screw on the axis through ``point`` along ``axis``.

    Parameters
    ----------
    axis
        Axis direction (3,), any non-zero length.
    point
        A point of the axis, metres (3,).
    """

    axis: Any
    point: Any
    dof = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", _direction(self.axis, "axis"))
        object.__setattr__(self, "point", _point(self.point, "point"))

    def screws(self) -> Any:
        return stack_rows([screw(self.axis, self.point, 0.0)])


@dataclass(frozen=True, eq=False)
class Prismatic(Joint):
    """Prismatic joint: the infinite-pitch screw ``[0; s]`` along ``axis``.

    ``point`` is accepted for symmetry with the other joints and ignored (a translation has no
    axis location).
    """

    axis: Any
    point: Any = None
    dof = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", _direction(self.axis, "axis"))
        if self.point is not None:
            object.__setattr__(self, "point", _point(self.point, "point"))

    def screws(self) -> Any:
        return stack_rows([screw(self.axis, np.zeros(3), math.inf)])


@dataclass(frozen=True, eq=False)
class Helical(Joint):
    """Helical (screw) joint of ``pitch`` metres per radian on the axis through ``point``."""

    axis: Any
    point: Any
    pitch: float
    dof = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", _direction(self.axis, "axis"))
        object.__setattr__(self, "point", _point(self.point, "point"))
        if not is_symbolic(self.pitch):
            p = float(self.pitch)
            if not math.isfinite(p):
                raise InvalidInputError(
                    "pitch", f"a helical joint needs a finite pitch, got {p}; use Prismatic"
                )
            object.__setattr__(self, "pitch", p)

    def screws(self) -> Any:
        return stack_rows([screw(self.axis, self.point, self.pitch)])


@dataclass(frozen=True, eq=False)
class Cylindrical(Joint):
    """Cylindrical joint, replaced by a revolute and a coaxial prismatic joint (rows R, P)."""

    axis: Any
    point: Any
    dof = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", _direction(self.axis, "axis"))
        object.__setattr__(self, "point", _point(self.point, "point"))

    def screws(self) -> Any:
        return stack_rows(
            [screw(self.axis, self.point, 0.0), screw(self.axis, np.zeros(3), math.inf)]
        )


@dataclass(frozen=True, eq=False)
class Universal(Joint):
    """Universal (Hooke) joint: two revolutes through ``center`` along ``axis1`` and ``axis2``.

    Raises
    ------
    DegenerateGeometryError
        If the two axes are parallel (they must span a plane).
    """

    center: Any
    axis1: Any
    axis2: Any
    dof = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _point(self.center, "center"))
        a1 = _direction(self.axis1, "axis1")
        a2 = _direction(self.axis2, "axis2")
        if not is_symbolic(a1, a2):
            sin = np.linalg.norm(np.cross(a1, a2)) / (np.linalg.norm(a1) * np.linalg.norm(a2))
            if sin < 1e-9:
                raise DegenerateGeometryError(
                    "axis1 and axis2 of a universal joint are parallel; give two axes that span "
                    "a plane"
                )
        object.__setattr__(self, "axis1", a1)
        object.__setattr__(self, "axis2", a2)

    def screws(self) -> Any:
        return stack_rows(
            [screw(self.axis1, self.center, 0.0), screw(self.axis2, self.center, 0.0)]
        )


@dataclass(frozen=True, eq=False)
class Spherical(Joint):
    """Spherical joint, replaced by three non-coplanar revolutes through ``center``.

    Parameters
    ----------
    center
        Centre of the joint, metres (3,).
    axes
        ``(3, 3)`` rows are the three revolute axes; default the base x, y and z axes.

    Raises
    ------
    DegenerateGeometryError
        If the axes are coplanar (the three revolutes would not give every rotation).
    """

    center: Any
    axes: Any = None
    dof = 3

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _point(self.center, "center"))
        if self.axes is None:
            axes = [np.eye(3)[i] for i in range(3)]
        else:
            if is_symbolic(self.axes):
                if self.axes.shape != (3, 3):
                    raise InvalidInputError("axes", f"expected 3 x 3, got {self.axes.shape}")
                axes = [self.axes[i, :].T for i in range(3)]
            else:
                A = as_vector(self.axes, 3, "axes")
                if A.shape != (3, 3):
                    raise InvalidInputError("axes", f"expected three axes (3, 3), got {A.shape}")
                axes = list(A)
            axes = [_direction(a, f"axes[{i}]") for i, a in enumerate(axes)]
        if not is_symbolic(*axes):
            U = np.array([a / np.linalg.norm(a) for a in axes])
            if abs(np.linalg.det(U)) < 1e-9:
                raise DegenerateGeometryError(
                    "the three axes of a spherical joint are coplanar; give non-coplanar axes"
                )
        object.__setattr__(self, "axes", tuple(axes))

    def screws(self) -> Any:
        return stack_rows([screw(a, self.center, 0.0) for a in self.axes])


def chain_screws(*joints: Joint) -> Any:
    """The joint screws of a serial chain, base to tip, as rows ``(l, 6)``."""
    if not joints:
        raise InvalidInputError("joints", "give at least one joint")
    for j in joints:
        if not isinstance(j, Joint):
            raise InvalidInputError("joints", f"expected Joint objects, got {type(j).__name__}")
    rows = [j.screws() for j in joints]
    if is_symbolic(*rows):
        import casadi as ca

        return ca.vertcat(*rows)
    return np.vstack(rows)


def chain_system(*joints: Joint, tol: float | None = None) -> ScrewSystem:
    """The screw system spanned by all joint screws of a chain."""
    return ScrewSystem(chain_screws(*joints), tol)


def chain_reciprocal(*joints: Joint, tol: float | None = None) -> ScrewSystem:
    """Reciprocal system of a serial chain: the intersection of its joints' reciprocal systems.

    This is section 2.2 of the reference. All systems share the characteristic length of the
    whole chain, so the result equals ``chain_system(*joints).reciprocal()`` (a test checks it).
    """
    S = chain_screws(*joints)
    L = characteristic_length(S)
    systems = [ScrewSystem(j.screws(), tol, length=L).reciprocal() for j in joints]
    result = systems[0]
    for R in systems[1:]:
        result = result.intersection(R)
    return result


def dyad(joint_a: Joint, joint_b: Joint, tol: float | None = None) -> ScrewSystem:
    """Reciprocal system of the two-joint chain ``joint_a``-``joint_b`` (e.g. U-S, R-S, P-S)."""
    return chain_reciprocal(joint_a, joint_b, tol=tol)
