"""The protocol every robot model follows, its optional capabilities, and its typed results.

A model maps platform poses to motor coordinates (inverse kinematics) and back (forward
kinematics, from a guess that fixes the assembly mode), gives the reciprocal-screw Jacobians
``J_x xdot = J_q qdot`` (eq. 7) and measures the distance to both kinds of singularity: that is
:class:`ParallelManipulator`, the one required protocol. The planner and the controller rely on
nothing else, except where a limit or a fast path needs more; each such need is a small optional
*capability* protocol, checked with ``isinstance`` (they are runtime-checkable):

==========================  ======================================================================
capability                  what it adds
==========================  ======================================================================
:class:`BatchEvaluation`    IK and margins of many poses in one call (maps, sweeps, checks)
:class:`PackedState`        one flat ``[q; J_x; J_q; margins; gradients]`` vector per pose (the
                            controller's tick)
:class:`PlanarFeet`         motors in ``(x, y)`` pairs, one pair per foot on the base plane (foot
                            speed, acceleration and travel-region limits)
:class:`LimbReach`          the inverse kinematics' reach arguments, ``>= 0`` iff a limb reaches
                            (kept above a margin by the planner)
:class:`SphericalJointCones`  the cosine between each limb and the base normal at its spherical
                            joint (the spherical-joint cone limit)
:class:`LowerMobility`      fewer than six dof: constraint residuals ``c(pose) = 0`` and
                            constraint wrenches ``J_c xdot = 0`` (the motion manifold)
:class:`ManifoldProjection`  a lower-mobility model's compiled Gauss-Newton projection of a
                            nearby pose onto its motion manifold (the controller's prediction)
:class:`GeometryParameters`  the design as one flat vector and a twin of the model whose
                            geometry is symbolic (compiled planner blocks shared by every design)
==========================  ======================================================================

A limit names the capabilities it needs (:attr:`planner.limits.Limit.requires`); a model without
them is refused by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..pose import Pose
from ..singularity import SingularityKind, SingularityReport

__all__ = [
    "BatchEvaluation",
    "BatchKinematics",
    "GeometryParameters",
    "KinematicState",
    "LimbReach",
    "LowerMobility",
    "ManifoldProjection",
    "PackedState",
    "ParallelManipulator",
    "PlanarFeet",
    "SingularityKind",
    "SingularityReport",
    "SphericalJointCones",
]


@dataclass(frozen=True)
class KinematicState:
    """Everything the planner and controller need at one pose, from one fast call.

    Attributes
    ----------
    q
        Motor coordinates, ``(n_motors,)``.
    Jx, Jq
        Jacobians of ``J_x xdot = J_q qdot``, ``(n, 6)`` and ``(n, n_motors)``.
    inverse_margins
        Per-limb inverse margins, ``(n_limbs,)``.
    forward_margin
        Forward margin (scalar).
    margin_gradients
        ``(n_limbs + 1, 6)`` rates of change of ``[inverse_margins; forward_margin]`` per unit
        platform twist ``[omega; v_P]`` (so ``dm/dt = G @ xdot``), or ``None`` if not requested.
    """

    q: np.ndarray
    Jx: np.ndarray
    Jq: np.ndarray
    inverse_margins: np.ndarray
    forward_margin: float
    margin_gradients: np.ndarray | None = None


@dataclass(frozen=True)
class BatchKinematics:
    """Inverse kinematics and margins of many poses at once (singularity and workspace maps).

    Unreachable poses do not raise: they are flagged in ``reachable`` and their ``q`` and margins
    are set to 0 (never NaN), so the arrays can be mapped or thresholded directly.

    Attributes
    ----------
    q
        Motor coordinates, ``(N, n_motors)``; 0 where unreachable.
    inverse_margins
        Per-limb inverse margins, ``(N, n_limbs)``; 0 where unreachable.
    forward_margin
        Forward margin, ``(N,)``; 0 where unreachable.
    reachable
        ``(N,)`` bool: every limb reaches the pose.
    """

    q: np.ndarray
    inverse_margins: np.ndarray
    forward_margin: np.ndarray
    reachable: np.ndarray

    @property
    def inverse_margin(self) -> np.ndarray:
        """Smallest per-limb inverse margin of each pose, ``(N,)``."""
        return self.inverse_margins.min(axis=-1)


@runtime_checkable
class ParallelManipulator(Protocol):
    """What a robot model provides. Poses may be numeric (single or batched) or CasADi."""

    n_motors: int
    n_limbs: int

    def inverse_kinematics(self, pose: Pose) -> Any:
        """Motor coordinates ``(..., n_motors)`` (or an ``n_motors x 1`` CasADi expression)."""
        ...

    def forward_kinematics(self, q: Any, guess: Pose, /) -> Pose:
        """The assembly with motor coordinates ``q`` nearest to (in the mode of) ``guess``.

        Positional: a model may name them as it likes (leg ``lengths``, ``feet``)."""
        ...

    def jacobians(self, pose: Pose) -> tuple[Any, Any]:
        """``(J_x, J_q)`` at ``pose``."""
        ...

    def inverse_margins(self, pose: Pose) -> Any:
        """Per-limb inverse margins, ``(..., n_limbs)`` or ``n_limbs x 1``."""
        ...

    def forward_margin(self, pose: Pose) -> Any:
        """Forward margin, ``(...)`` or a scalar expression."""
        ...

    def singularity(self, pose: Pose) -> SingularityReport:
        """Margins, kind and nullities at one numeric pose."""
        ...

    def evaluate(self, pose: Pose, gradients: bool = False) -> KinematicState:
        """Fast numeric path: IK, Jacobians and margins (and margin gradients) at one pose."""
        ...


@runtime_checkable
class BatchEvaluation(Protocol):
    """Inverse kinematics and margins of many numeric poses in one call."""

    def evaluate_batch(self, positions: Any, rotations: Any) -> BatchKinematics:
        """``positions (N, 3)``, ``rotations (N, 3, 3)`` -> :class:`BatchKinematics`."""
        ...


@runtime_checkable
class PackedState(Protocol):
    """The controller's packed kinematic state at one pose (no allocation of result objects).

    ``J_x`` is always the square ``6 x 6`` velocity matrix and ``J_q`` its ``6 x n_motors``
    right side: for a :class:`LowerMobility` model the ``n_motors`` actuation rows of
    :meth:`ParallelManipulator.jacobians` followed by the ``6 - n_dof`` constraint rows (the
    reciprocal rows ``[m; f]`` of the constraint wrenches ``[f; m]``) with zero right side, so
    ``J_x xdot = J_q qdot`` holds for every feasible twist.
    """

    def state_vector(self, pose: Pose, gradients: bool = False) -> np.ndarray:
        """``[q; J_x; J_q; inverse_margins; forward_margin; G]``, matrices row-major."""
        ...


@runtime_checkable
class PlanarFeet(Protocol):
    """Motors in ``(x, y)`` pairs: foot ``i`` is driven by axes ``2 i`` and ``2 i + 1``, m.

    Attributes
    ----------
    n_feet
        Number of feet (``n_motors == 2 * n_feet``).
    """

    n_feet: int


@runtime_checkable
class LimbReach(Protocol):
    """Reach arguments of the closed-form inverse kinematics."""

    def reach_arguments(self, pose: Pose) -> Any:
        """Per limb the argument of the IK's square root, ``(..., n_limbs)`` or ``n_limbs x 1``.

        Dimensionless; non-negative exactly where the limb reaches the pose.
        """
        ...


@runtime_checkable
class SphericalJointCones(Protocol):
    """The angle each limb makes with the base normal at its spherical joint."""

    def limb_base_cosines(self, pose: Pose) -> Any:
        """``cos`` of that angle per limb, ``(..., n_limbs)`` or ``n_limbs x 1``."""
        ...


@runtime_checkable
class LowerMobility(Protocol):
    """A robot with fewer than six degrees of freedom.

    Feasible poses satisfy ``constraint_residuals(pose) = 0``; a feasible twist
    ``xdot = [omega; v_P]`` is reciprocal to every constraint wrench ``w = [f; m_P]`` (a wrench
    the limbs exert with every motor free): ``f . v_P + m_P . omega = 0``
    (:func:`screwkin.screw.reciprocal_product`).

    Attributes
    ----------
    n_dof
        Degrees of freedom (``6 - number of constraint wrenches``).
    """

    n_dof: int

    def constraint_residuals(self, pose: Pose) -> Any:
        """Residuals ``c(pose)``, zero on the motion manifold, ``(..., 6 - n_dof)``."""
        ...

    def constraint_wrenches(self, pose: Pose) -> Any:
        """Constraint wrenches ``(..., 6 - n_dof, 6)``, moments about P."""
        ...


@runtime_checkable
class ManifoldProjection(Protocol):
    """A compiled projection of a nearby pose onto a lower-mobility model's motion manifold."""

    def project_to_manifold(
        self, position: np.ndarray, rotation: np.ndarray, steps: int = 2
    ) -> bool:
        """``steps`` Gauss-Newton steps ``delta = -J_c^+ c`` (the minimum-norm twist, ``c`` the
        constraint residuals, ``J_c`` their derivative per unit twist) applied as left
        increments to the float64 ``(3,)`` ``position`` and ``(3, 3)`` ``rotation``, in place.
        False when ``J_c J_c^T`` is singular at a step (the steps before it are kept)."""
        ...


@runtime_checkable
class GeometryParameters(Protocol):
    """The model's numeric geometry as one flat vector, and a twin built on a symbolic one.

    Every CasADi expression of the model (inverse kinematics, Jacobians, margins, reach, cones,
    constraints) reads its geometry only through the attributes the twin replaces, so the
    expressions of ``symbolic_twin(g)`` at a pose are those of the model with ``g`` in place of
    ``geometry_vector()``. The twin depends on ``self`` only through the vector's layout, which
    is the same for every design of the class: planners build (and compile) their derivative
    blocks once per class and feed each design's vector as a parameter.
    """

    def geometry_vector(self) -> np.ndarray:
        """The geometry (lengths in metres, unit directions, signs), ``(n_geometry,)``."""
        ...

    def symbolic_twin(self, geometry: Any) -> Any:
        """A model of the same class for symbolic poses only, with ``geometry`` (CasADi SX,
        ``n_geometry x 1``) in place of the numeric geometry; no validation is done."""
        ...
