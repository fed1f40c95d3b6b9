"""The per-tick reference sampler matches ``pose_at`` / ``twist_at`` (to 1e-12)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import InvalidArgumentError
from planner.trajectory.result import KnotTrajectory
from planner.trajectory.sampler import ReferenceSampler
from screwkin import Pose
from screwkin.manipulators import TsaiTahmasebi


def _trajectory(quintic: bool) -> KnotTrajectory:
    rng = np.random.default_rng(3)
    K = 5
    times = np.cumsum(np.r_[0.0, rng.uniform(0.2, 0.6, K - 1)])
    poses = [
        Pose.from_rotvec(np.array([0, 0, 0.17]) + rng.uniform(-0.02, 0.02, 3), w)
        for w in rng.uniform(-0.6, 0.6, (K, 3))  # large rotations: the non-series branch too
    ]
    poses[1] = Pose.from_rotvec(poses[1].position, [1e-3, 0.0, 0.0])  # series branch
    twists = rng.uniform(-0.3, 0.3, (K, 6))
    rates = rng.uniform(-1, 1, (K, 6)) if quintic else None
    return KnotTrajectory(TsaiTahmasebi.symmetric(), times, poses, twists, rates)


@pytest.mark.parametrize("quintic", [False, True])
def test_knot_sampler_matches_pose_at_and_twist_at(quintic):
    traj = _trajectory(quintic)
    sampler = ReferenceSampler(traj)
    t = np.concatenate([np.linspace(0, traj.duration, 397), traj.knot_times])
    ref_pose, ref_tw = traj.pose_at(t), traj.twist_at(t)
    for i, ti in enumerate(t):
        R, p, tw = sampler.sample(ti)
        np.testing.assert_allclose(R, ref_pose.rotation[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(p, ref_pose.position[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(tw, ref_tw[i], rtol=0, atol=1e-12)
    R, p, tw = sampler.sample(traj.duration + 1.0)  # past the end: last pose held, at rest
    np.testing.assert_allclose(p, ref_pose.position[-1], atol=1e-12)
    assert np.all(tw == 0.0)


class _Wrapped:
    """A trajectory that is not a KnotTrajectory (the grid path)."""

    def __init__(self, traj):
        self._traj, self.duration = traj, traj.duration

    def pose_at(self, t):
        return self._traj.pose_at(t)

    def twist_at(self, t):
        return self._traj.twist_at(t)


def test_grid_sampler_matches_on_the_grid_and_needs_dt():
    traj = _trajectory(False)
    with pytest.raises(InvalidArgumentError):
        ReferenceSampler(_Wrapped(traj))
    dt = 1e-3
    sampler = ReferenceSampler(_Wrapped(traj), dt)
    k = np.arange(0, int(traj.duration / dt), 37)
    ref_pose, ref_tw = traj.pose_at(k * dt), traj.twist_at(k * dt)
    for i, ki in enumerate(k):
        R, p, tw = sampler.sample(ki * dt)
        np.testing.assert_allclose(R, ref_pose.rotation[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(p, ref_pose.position[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(tw, ref_tw[i], rtol=0, atol=1e-12)
