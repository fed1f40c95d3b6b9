"""Constants and tolerances of the Tsai-Tahmasebi model, shared by its two implementations.

The reference model (:mod:`.model`, numpy and CasADi) and its numba twin (:mod:`._compiled`) both
import these names from here, so that they take the same branches at the same thresholds (numba
reads module-level constants of an imported module as compile-time constants). Nothing here
depends on either implementation.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "COS_PHI_FLOOR",
    "GEOMETRY_TOL",
    "NZ_FLOOR",
    "PENCIL_EPS",
    "REACH_ROUNDING",
    "REASON_MISS",
    "REASON_VERTICAL_AXIS",
    "SPHERICAL_SWITCH",
    "VERTICAL_AXIS_EPS",
    "branch_gap_tolerance",
]

#: ``|z x s_6|`` at or below this means the revolute axis is vertical: the limb plane (and the
#: foot circle) is undefined.
VERTICAL_AXIS_EPS = 1e-12

#: Reach overshoot (relative to ``L``) treated as rounding and clamped to the boundary.
REACH_ROUNDING = 1e-12

#: Floor on ``|n_z|`` in the gradient's 2x2 solve, so that gradients are finite (huge) exactly at
#: an inverse singularity.
NZ_FLOOR = 1e-12

#: Below this ``|y x n|`` (resp. ``|n x x|``) the paper's ``s_r1`` (``s_r2``) of eqs. (10)-(11) is
#: 0/0 and the fallback line ``x`` (``y``) is used.
PENCIL_EPS = 1e-9

#: Reason codes of an unreachable limb (returned by the compiled kernels).
REASON_MISS = 1
REASON_VERTICAL_AXIS = 2

#: In the margin *gradient* Function only, ``cos(phi) = x / sqrt(max(x, floor^2))`` with
#: ``x = 1 - sin^2(phi)``: equal to ``sqrt(x)`` for ``cos(phi) >= floor``, and with derivative
#: ``1 / floor`` instead of infinity (then NaN) at the reach limit, where the true gradient of
#: the margins is unbounded.
COS_PHI_FLOOR = 1e-12

#: ``|s5 x x|`` below which ``limbs`` replaces ``s3 = x`` by ``s3 = y`` (spherical triple).
SPHERICAL_SWITCH = 1e-2

#: Range of design lengths (metres) the model accepts: the size of the platform triangle
#: (``max |b_i|``) and each limb length. Far outside it the squares and cross products of the
#: geometry checks and kinematics under- or overflow (``1e-300 ** 2 == 0``), so the constructor
#: refuses such a design by its scale before any other check.
SIZE_RANGE = (1e-6, 1e6)

#: Tolerance of the constructor's geometry checks: attachment points in the plane ``w = 0`` and
#: horizontal revolute axes (relative to the design's size), a non-degenerate triangle, non-zero
#: axes.
GEOMETRY_TOL = 1e-9


def branch_gap_tolerance(characteristic_length: float, residual: Any) -> Any:
    """Largest ``max |IK(pose) - q|`` (metres) for which a forward-kinematics solution with
    loop-closure residual ``residual`` (metres) counts as being on the model's IK branches:
    ``1e-8 Lc + 1e3 residual`` (used by the fast and the reference forward kinematics)."""
    return 1e-8 * characteristic_length + 1e3 * residual
