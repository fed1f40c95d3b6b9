"""The controller's rows for the platform's path bounds: barriers on functions of the pose.

Height, tilt and spherical-joint cone (:mod:`planner.limits.platform`) are each the height of a
platform-fixed point or vector in the base frame, or the angle such a vector makes with the
base normal ``z``:

.. math::  h(p, R) = \\alpha\\, p_z + (R\\, b)_z ,

with ``alpha`` 1 for a point ``p + R b`` and 0 for a free vector ``R b``:

* height: ``h = p_z`` (``alpha = 1``, ``b = 0``), excess ``g = z - z_min`` or ``z_max - z`` (m);
* tilt: the platform normal ``w = R e_z`` (``alpha = 0``, ``b = e_z``), ``cos(tilt) = h``;
* cone of limb ``i`` of a robot whose feet ride on the base plane ``z = 0`` (the
  Tsai-Tahmasebi robot): the limb runs from the foot ``A_i`` (``A_iz = 0``) to ``B_i = p + R
  b_i`` with length ``L_i``, so the cosine between the limb and the base normal is
  ``(B_i - A_i)_z / L_i = h / L_i`` (``alpha = 1``, ``b = b_i``).

An angle ``theta = acos(h / s)`` is bounded through the smoothed angle ``phi(theta) = sqrt(theta^2
+ eps^2)``, ``eps = SMOOTHING limit``, with the excess ``g = phi(limit) - phi(theta)`` (rad): the
same set (``phi`` grows with ``theta``), nearly the angle's own excess near the bound (``phi' =
0.97`` there) and smooth where the angle is not: at ``theta = 0`` (a level platform, a vertical
limb) the angle's rate jumps from ``-|omega|`` to ``+|omega|`` as the normal passes the vertical,
which a barrier on the angle would have to brake at once, while ``phi``'s rate passes zero. (A
barrier on the cosine, smooth too, allows a rate that falls like ``1 / theta`` away from zero and
asks the motors to brake harder than they can.)

The rate of ``h`` under the twist ``xi = [omega; v_P]`` is exact and linear in it: ``B = p + R
b`` moves at ``v_P + omega x R b`` (and a free vector at ``omega x R b``; the tilt's ``w_dot =
omega x w``), so

.. math::  \\dot h = c \\cdot \\xi, \\qquad c = [r_y, -r_x, 0, 0, 0, \\alpha], \\quad r = R b ,

an angle ``theta = acos(h / s)`` has ``theta_dot = -h_dot / (s sin theta)`` and ``phi_dot = (theta /
phi) theta_dot`` (``theta / sin theta`` tends to 1 at zero). The controller
(:mod:`planner.control.bounds`) holds every row as the discrete-time barrier
``g + dt (dg/dxi) . (M u) >= g - c_g`` (``c_g`` the closure this tick allows: a fraction of the
excess, or the braking-consistent closure of the adaptive barrier) and checks the exact excess at
the pose the command reaches, which the angle's curvature in the rotation makes differ from the
linear one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from screwkin.manipulators.tsai_tahmasebi import TsaiTahmasebi

from .qp_rows import QPRows

__all__ = ["ANGLE", "HEIGHT", "SMOOTHING", "TABLE_COLUMNS", "PoseBarriers", "cone_points"]

#: Row kinds: the excess is ``sign (h - limit)`` (m) ...
HEIGHT = 0
#: ... or ``phi(limit) - phi(acos(h / scale))`` (rad; module docstring).
ANGLE = 1
#: ``eps / limit`` of the smoothed angle ``phi``.
SMOOTHING = 0.25
#: Columns of :attr:`PoseBarriers.table`.
TABLE_COLUMNS = ("kind", "sign", "alpha", "bx", "by", "bz", "scale", "limit", "near")

#: Predicted excess (m) within which the controller Newton-corrects a height row's prediction.
NEAR_HEIGHT = 1e-3
#: Predicted excess (rad) within which the controller Newton-corrects an angle row's prediction.
NEAR_ANGLE = 1e-2


@dataclass(frozen=True)
class PoseBarriers(QPRows):
    """Tier-2 barriers on functions of the pose (module docstring), one per ``labels`` entry.

    ``table`` is ``(k, 9)``, columns :data:`TABLE_COLUMNS`: the kind (:data:`HEIGHT` or
    :data:`ANGLE`), the sign of a height row (+1 for a lower bound, -1 for an upper one), ``alpha``
    and ``b`` of ``h``, the scale ``s`` of an angle row's cosine ``h / s``, the limit (m or rad)
    and the predicted excess within which the controller Newton-corrects its one-tick
    prediction (m or rad).
    """

    labels: tuple[str, ...]
    table: np.ndarray
    tier: ClassVar[int] = 2

    @classmethod
    def height(cls, label: str, limit: float, lower: bool) -> PoseBarriers:
        """``p_z >= limit`` (``lower``) or ``p_z <= limit``, m."""
        row = [HEIGHT, 1.0 if lower else -1.0, 1.0, 0.0, 0.0, 0.0, 1.0, limit, NEAR_HEIGHT]
        return cls((label,), np.array([row], dtype=float))

    @classmethod
    def angles(
        cls, labels: tuple[str, ...], alpha: float, b: Any, scale: Any, limit: float
    ) -> PoseBarriers:
        """``acos((alpha p_z + (R b_i)_z) / scale_i) <= limit`` per row ``i`` (rad)."""
        b = np.asarray(b, dtype=float).reshape(-1, 3)
        scale = np.broadcast_to(np.asarray(scale, dtype=float), (len(b),))
        table = np.zeros((len(b), len(TABLE_COLUMNS)))
        table[:, 0] = ANGLE
        table[:, 1] = 1.0
        table[:, 2] = alpha
        table[:, 3:6] = b
        table[:, 6] = scale
        table[:, 7] = limit
        table[:, 8] = NEAR_ANGLE
        return cls(tuple(labels), table)


def cone_points(model: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """``(b (n_limbs, 3), L (n_limbs,))``: the platform points ``b_i`` and limb lengths ``L_i``
    of a robot whose limbs run from feet on the base plane ``z = 0`` to ``B_i = p + R b_i``
    (module docstring), or ``None`` for a robot this does not describe.

    The Tsai-Tahmasebi robot (:class:`screwkin.manipulators.TsaiTahmasebi`) is such a robot: its
    feet are spherical joints carried by planar motors on ``z = 0`` and its
    ``limb_base_cosines`` is ``(B_i)_z / L_i``.
    """
    if not isinstance(model, TsaiTahmasebi):
        return None
    return np.array(model.platform_points, dtype=float), np.array(model.limb_lengths, dtype=float)
