"""The protocol every robot model follows, and the typed results it returns.

A model maps platform poses to motor coordinates (inverse kinematics) and back (forward
kinematics, from a guess that fixes the assembly mode), gives the reciprocal-screw Jacobians
``J_x xdot = J_q qdot`` (eq. 7) and measures the distance to both kinds of singularity. The
planner and the controller rely on nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from ..pose import Pose

__all__ = ["KinematicState", "ParallelManipulator", "SingularityKind", "SingularityReport"]

SingularityKind = Literal["regular", "inverse", "forward", "combined"]


@dataclass(frozen=True)
class SingularityReport:
    """Distance to singularity of one pose.

    Attributes
    ----------
    inverse_margin
        Dimensionless distance to an inverse (actuator, ``J_q`` singular) singularity, in
        ``[0, 1]``: the smallest of ``inverse_margins``.
    forward_margin
        Dimensionless distance to a forward (direct, ``J_x`` singular) singularity, in ``[0, 1]``.
    kind
        ``"regular"``, ``"inverse"``, ``"forward"`` or ``"combined"`` (both at once), judged with
        ``tolerance`` on the margins and confirmed by the nullities.
    jq_nullity
        Number of independent motor velocities that leave the platform still.
    jx_nullity
        Number of independent platform twists the limbs allow with every motor locked.
    inverse_margins
        Per-limb inverse margins, ``(n_limbs,)``; each is smooth where positive.
    tolerance
        Threshold used for ``kind`` and the nullities.
    """

    inverse_margin: float
    forward_margin: float
    kind: SingularityKind
    jq_nullity: int
    jx_nullity: int
    inverse_margins: np.ndarray
    tolerance: float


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


@runtime_checkable
class ParallelManipulator(Protocol):
    """What a robot model provides. Poses may be numeric (single or batched) or CasADi."""

    n_motors: int
    n_limbs: int

    def inverse_kinematics(self, pose: Pose) -> Any:
        """Motor coordinates ``(..., n_motors)`` (or an ``n_motors x 1`` CasADi expression)."""
        ...

    def forward_kinematics(self, q: Any, guess: Pose) -> Pose:
        """The assembly with motor coordinates ``q`` nearest to (in the mode of) ``guess``."""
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
