"""The planner's dense sampler: motor values and margins at sampled states by the knot block.

The between-knot check (:func:`planner.trajopt.refine.verify`) samples every plan at
``options.check_rate`` (1 kHz). With the model's numpy methods a sample of a few hundred states
costs about four model Jacobians per state (the motor map ``M = J_q^-1 J_x`` at the pose and at
two poses moved along the twist, :func:`~planner.trajectory.result.motor_rates`), which dominates
a replan's time outside the solver. :class:`KnotSampler` evaluates the same quantities with the
NLP's own knot block (:mod:`planner.trajopt.knot_kinematics`, compiled to C with the rest of the
blocks when a compiler is found): at a platform state ``(p, R, xi, xi_dot)``

.. math::

    q = \\mathrm{IK}(p, R), \\quad \\dot q = J_q^{-1} J_x \\xi, \\quad
    \\ddot q = D_{(\\dot p, \\dot R, \\dot \\xi)} \\dot q,

with the inverse and forward margins, the time derivative exact (forward mode) instead of a
central difference. The knot block is mapped over chunks of :data:`CHUNKS` states (the largest
that fits what is left, the last one padded: a dense check of a few hundred states evaluates
at most 7 more, the replan's bound at its two ends 8 instead of 128), each state given as its
own reference rotation (``r = 0``: the block's pose is ``(p, R)`` exactly).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from screwkin.pose import Pose

from .layout import NLP_STATE_SIZE

__all__ = ["CHUNKS", "KnotSampler", "chunk_sizes"]

#: States per call of the mapped knot block, largest first.
CHUNKS = (128, 32, 8)


def chunk_sizes(n: int) -> list[int]:
    """Chunks that cover ``n`` states: the largest of :data:`CHUNKS` that fits what is left,
    the smallest for the rest (padded)."""
    sizes: list[int] = []
    left = n
    while left > 0:
        size = next((c for c in CHUNKS if c <= left), CHUNKS[-1])
        sizes.append(size)
        left -= size
    return sizes


class KnotSampler:
    """A :data:`~planner.trajectory.result.StateEvaluator` from a knot block.

    Parameters
    ----------
    block
        The knot block ``(x 18x1, R_ref 3x3, g) -> o`` (the stacked outputs of
        :data:`~planner.trajopt.knot_kinematics.OUTPUTS`).
    sizes
        Rows of each output in ``o``.
    geometry
        The geometry input ``g`` of the model.
    """

    def __init__(self, block: ca.Function, sizes: tuple[int, ...], geometry: ca.DM) -> None:
        self._maps = {c: block.map(c) for c in CHUNKS}
        self._geometry = geometry
        off = np.cumsum([0, *sizes])
        #: Row ranges of q, qdot, qddot, inverse margins, forward margin in ``o``.
        self._parts = [slice(int(off[i]), int(off[i + 1])) for i in range(5)]

    def __call__(
        self, poses: Pose, twists: np.ndarray, twist_rates: np.ndarray
    ) -> tuple[np.ndarray, ...] | None:
        """``(q, qdot, qddot, inverse_margins, forward_margin)`` at the states, or ``None``
        when one is not finite (a pose out of reach: the caller's model methods say why)."""
        n = len(twists)
        if n == 0:
            return None
        sizes = chunk_sizes(n)
        m = sum(sizes)
        X = np.zeros((NLP_STATE_SIZE, m))
        X[0:3, :n] = poses.position.T
        X[6:12, :n] = twists.T
        X[12:18, :n] = twist_rates.T
        R = np.empty((m, 3, 3))
        R[:n] = poses.rotation
        X[:, n:] = X[:, n - 1 : n]
        R[n:] = R[n - 1]
        R_ref = R.transpose(1, 0, 2).reshape(3, 3 * m)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        cols = [
            np.asarray(
                self._maps[c](X[:, i : i + c], R_ref[:, 3 * i : 3 * (i + c)], self._geometry)
            )
            for i, c in zip(starts, sizes, strict=True)
        ]
        O = np.concatenate(cols, axis=1)[: self._parts[-1].stop, :n]
        if not np.all(np.isfinite(O)):
            return None
        q, qdot, qddot, inv, fwd = (O[part].T for part in self._parts)
        return q, qdot, qddot, inv, fwd.reshape(n)
