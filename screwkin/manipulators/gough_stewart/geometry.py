"""Geometry of the Gough-Stewart platform: validated joint points and the symmetric layout.

Shared by the reference model (:mod:`.model`) and read by its compiled twin (:mod:`._compiled`)
only through the arrays it validates; the coincidence tolerance both use is
:data:`screwkin.manipulators._checks.COINCIDENCE_TOL` (shared with the 3-RPS model).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...errors import DegenerateGeometryError, InvalidInputError
from .._checks import COINCIDENCE_TOL, finite_array, positive_lengths, real_number

__all__ = ["joint_points", "symmetric_joints"]


def joint_points(x: Any, name: str) -> np.ndarray:
    """The six joint centres ``x`` as a read-only ``(6, 3)`` array, metres.

    Raises
    ------
    InvalidInputError
        On a wrong shape or non-finite entries.
    DegenerateGeometryError
        When two points coincide (within ``COINCIDENCE_TOL`` times ``max(1, max |x|)``) or all
        six are collinear (second singular value of the centred points at most
        ``COINCIDENCE_TOL`` times the first).
    """
    arr = finite_array(x, (6, 3), name, "a 6 x 3 array of numbers")
    scale = max(1.0, float(np.abs(arr).max()))
    gaps = np.linalg.norm(arr[:, None, :] - arr[None, :, :], axis=-1)
    gaps[np.diag_indices(6)] = np.inf
    if gaps.min() <= COINCIDENCE_TOL * scale:
        i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
        raise DegenerateGeometryError(
            f"{name}: points {i} and {j} coincide; every leg needs its own joint centre"
        )
    sv = np.linalg.svd(arr - arr.mean(axis=0), compute_uv=False)
    if sv[1] <= COINCIDENCE_TOL * sv[0]:
        raise DegenerateGeometryError(
            f"{name}: the six points are collinear, so the platform could always turn about "
            "their line; spread them out in a plane or in space"
        )
    arr.setflags(write=False)
    return arr


def symmetric_joints(
    base_radius: float,
    platform_radius: float,
    base_half_angle: float,
    platform_half_angle: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Base and platform joint centres ``(6, 3)`` of the 6-6 hexapod, metres.

    Base pair ``k`` (``k = 0, 1, 2``) is centred at ``120 k`` degrees from the base x axis, its
    joints at ``+-base_half_angle`` about that centre; platform pairs are centred at
    ``60 + 120 k`` degrees, in the plane ``w = 0``. Leg ``2k`` joins the base joint at
    ``120 k - base_half_angle`` to the platform joint at ``120 k - 60 + platform_half_angle``,
    leg ``2k + 1`` the base joint at ``120 k + base_half_angle`` to the platform joint at
    ``120 k + 60 - platform_half_angle``.

    Raises
    ------
    InvalidInputError
        On non-positive radii, or half angles (rad) outside ``(0, pi/3)``.
    """
    positive_lengths(base_radius=base_radius, platform_radius=platform_radius)
    for name, value in (
        ("base_half_angle", base_half_angle),
        ("platform_half_angle", platform_half_angle),
    ):
        angle = real_number(value, name, "an angle in radians (a number)")
        if not (math.isfinite(angle) and 0 < angle < math.pi / 3):
            raise InvalidInputError(
                name, f"must be in (0, pi/3) radians so the joints stay distinct, got {value!r}"
            )
    k = np.repeat(np.arange(3), 2) * (2 * math.pi / 3)
    sign = np.tile([-1.0, 1.0], 3)
    theta_b = k + sign * base_half_angle
    theta_p = k + sign * (math.pi / 3 - platform_half_angle)
    base = base_radius * np.stack([np.cos(theta_b), np.sin(theta_b), np.zeros(6)], axis=1)
    plat = platform_radius * np.stack([np.cos(theta_p), np.sin(theta_p), np.zeros(6)], axis=1)
    return base, plat
