"""Bounded ticks on the step-target workload (deterministic; no timing).

Tsai-Tahmasebi at 1 kHz, travel +-8 cm, velocity 0.5 m/s, acceleration 5 m/s^2, foot speed
0.5 m/s and foot acceleration 6 m/s^2, from rest toward random step targets (offsets up to 4 cm
and 0.2 rad), retargeted twice per episode. With the default backend (the compiled
active-set solver) and with DAQP, both warm started, every tick solves within a bounded
number of active-set iterations and none falls back.
"""

from __future__ import annotations

import numpy as np
import pytest

from planner import MotorLimits, ResolvedRateController, SingularityMargin
from screwkin import Pose
from screwkin.manipulators import TsaiTahmasebi

DT = 1e-3
HOME = Pose(np.array([0.0, 0.0, 0.17]), np.eye(3))
#: Bound on the active-set iterations of one tick (measured maximum 24 over 7200 ticks).
MAX_ITERATIONS = 40


@pytest.mark.parametrize("solver", [None, "daqp"])
def test_step_targets_bounded_iterations_and_no_fallback(solver):
    model = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
    q0 = np.asarray(model.inverse_kinematics(HOME), dtype=float)
    limits = MotorLimits(
        velocity=0.5, acceleration=5.0, lower=q0 - 0.08, upper=q0 + 0.08,
        foot_speed=0.5, foot_acceleration=6.0,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    iterations, statuses = [], []
    for _ in range(2):
        kw = {} if solver is None else {"solver": solver}
        ctrl = ResolvedRateController(model, limits, SingularityMargin(0.2, 0.05), DT, **kw)
        assert ctrl.solver_name == (solver or "active-set")
        q, pose = q0.copy(), HOME
        for k in range(600):
            if k % 200 == 0:
                offset = rng.uniform(-0.04, 0.04, 3)
                target = Pose.from_rotvec(HOME.position + offset, rng.uniform(-0.2, 0.2, 3))
            u = ctrl.step(q, pose, target)
            rep = ctrl.last
            iterations.append(rep.iterations)
            statuses.append(rep.status)
            q = q + DT * u
            pose = model.forward_kinematics(q, pose)
    assert statuses.count("fallback") == 0
    assert 0 <= max(iterations) <= MAX_ITERATIONS
    assert max(iterations) > 1  # the workload does exercise the active set
