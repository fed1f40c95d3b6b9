"""The reference (numpy) forward kinematics of the 3-RPS model.

``ThreeRPS.forward_kinematics(..., fast=False)`` (:mod:`.model`): the shared trust-region
Newton iteration (:func:`screwkin.manipulators._trust_region.solve_batch`) on the six loop
closures ``r = [l(pose) - lengths; c(pose)]`` (metres), whose Jacobian w.r.t. the scaled twist
``[L dw; dv]`` has the actuation rows ``[(b_i x s_i)^T / L, s_i^T]`` and the constraint rows
``[(b_i x t_i)^T / L, t_i^T]``. The compiled twin (:func:`._compiled.forward_kinematics`) takes
the same steps.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...backend import cross3
from ...pose import Pose
from .._checks import COINCIDENCE_TOL
from .._trust_region import solve_batch

__all__ = ["reference_forward"]


def reference_forward(
    model: Any, target: np.ndarray, pose: Pose, tolerance: float, max_iterations: int
) -> tuple[np.ndarray, np.ndarray, float, int, int]:
    """``(p, R, err, iterations, status)`` of the iteration from ``pose`` to the leg lengths
    ``target`` (checked by the caller); ``err`` is NaN when the guess has a zero-length leg."""
    Lc = model.characteristic_length
    scale = max(Lc, float(target.max()))

    def evaluate(p: np.ndarray, R: np.ndarray, rows: np.ndarray) -> tuple:
        b = np.einsum("nij,kj->nki", R, model.platform_points)
        d = p[:, None, :] + b - model.base_points
        q = np.linalg.norm(d, axis=-1)
        q = np.where(q > COINCIDENCE_TOL, q, np.nan)  # a zero leg: the step is refused
        r = np.concatenate([q - target, np.einsum("kj,nkj->nk", model.base_axes, d)], axis=-1)
        s = d / q[..., None]
        t = np.broadcast_to(model.base_axes, s.shape)
        J = np.concatenate(
            [
                np.concatenate([cross3(b, s) / Lc, s], axis=-1),
                np.concatenate([cross3(b, t) / Lc, t], axis=-1),
            ],
            axis=-2,
        )
        return r, J

    p, R, err, iterations, status = solve_batch(
        evaluate,
        pose.position[None],
        pose.rotation[None],
        Lc,
        tolerance,
        max_iterations,
        np.array([scale]),
    )
    return p[0], R[0], float(err[0]), int(iterations[0]), int(status[0])
