"""The protocol every robot model follows, and the typed results it returns.

A model maps platform poses to motor coordinates (inverse kinematics) and back (forward
kinematics, from a guess that fixes the assembly mode), gives the reciprocal-screw Jacobians
``J_x xdot = J_q qdot`` (eq. 7) and measures the distance to both kinds of singularity. The
planner and the controller rely on nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..pose import Pose
from ..singularity import SingularityKind, SingularityReport

__all__ = [
    "BatchKinematics",
    "KinematicState",
    "ParallelManipulator",
    "SingularityKind",
    "SingularityReport",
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
