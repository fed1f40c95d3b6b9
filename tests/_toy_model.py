"""A small, independent test model: six prismatic legs between base and platform points.

``q_i = |p + R b_i - a_i|`` (leg lengths, m). Its Jacobians follow from ``qdot_i = u_i . v_B``:
``J_x`` rows ``[(R b_i) x u_i, u_i]``, ``J_q = I``. Margins: ``|u_z,i|`` per leg (inverse) and
``|det Jx~| / prod |rows|`` with moment columns divided by the platform radius (forward).
Used by the planner tests before (and independently of) the real robot models.
"""

from __future__ import annotations

import numpy as np

from screwkin.errors import UnreachablePoseError
from screwkin.pose import Pose


class ToyLegs:
    n_motors = 6
    n_limbs = 6

    def __init__(self, radius_base=0.2, radius_platform=0.1, max_length=0.6):
        ang_b = np.deg2rad([0, 60, 120, 180, 240, 300]) + np.deg2rad([-10, 10] * 3)
        ang_p = np.deg2rad([0, 60, 120, 180, 240, 300]) + np.deg2rad([-40, 40] * 3)
        self.a = radius_base * np.stack([np.cos(ang_b), np.sin(ang_b), 0 * ang_b], 1)
        self.b = radius_platform * np.stack([np.cos(ang_p), np.sin(ang_p), 0 * ang_p], 1)
        self.Lc = radius_platform
        self.max_length = max_length

    def _legs(self, pose: Pose):
        Rb = np.einsum("...ij,kj->...ki", pose.rotation, self.b)
        d = pose.position[..., None, :] + Rb - self.a
        return Rb, d

    def inverse_kinematics(self, pose: Pose):
        _, d = self._legs(pose)
        q = np.linalg.norm(d, axis=-1)
        if np.any(q > self.max_length):
            i = int(np.argwhere(q > self.max_length)[0][-1])
            raise UnreachablePoseError(i, f"leg {i} longer than {self.max_length} m")
        return q

    def jacobians(self, pose: Pose):
        Rb, d = self._legs(pose)
        u = d / np.linalg.norm(d, axis=-1, keepdims=True)
        Jx = np.concatenate([np.cross(Rb, u), u], axis=-1)
        Jq = np.broadcast_to(np.eye(6), Jx.shape).copy()
        return Jx, Jq

    def inverse_margins(self, pose: Pose):
        _, d = self._legs(pose)
        return np.abs(d[..., 2]) / np.linalg.norm(d, axis=-1)

    def forward_margin(self, pose: Pose):
        Jx, _ = self.jacobians(pose)
        S = np.concatenate([Jx[..., :3] / self.Lc, Jx[..., 3:]], axis=-1)
        return np.abs(np.linalg.det(S)) / np.prod(np.linalg.norm(S, axis=-1), axis=-1)


def home_pose(z=0.35):
    return Pose(np.array([0.0, 0.0, z]), np.eye(3))


class LinearToy:
    """``q = W p`` (W ``(6, 3)``): straight platform translations give straight motor lines."""

    n_motors = 6
    n_limbs = 1

    def __init__(self, W=None):
        self.W = (
            np.array(
                [[1.0, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, 0.5, 0], [0, -0.3, 0.6], [0.2, 0, -0.4]]
            )
            if W is None
            else np.asarray(W, dtype=float)
        )

    def inverse_kinematics(self, pose: Pose):
        return np.einsum("ij,...j->...i", self.W, pose.position)

    def jacobians(self, pose: Pose):
        shape = pose.position.shape[:-1]
        Jx = np.concatenate([np.zeros((6, 3)), self.W], axis=1)
        return np.broadcast_to(Jx, (*shape, 6, 6)).copy(), np.broadcast_to(
            np.eye(6), (*shape, 6, 6)
        ).copy()

    def inverse_margins(self, pose: Pose):
        return np.ones((*pose.position.shape[:-1], 1))

    def forward_margin(self, pose: Pose):
        return np.ones(pose.position.shape[:-1])
