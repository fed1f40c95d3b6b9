"""The singularity margin is a hard constraint in closed loop (issue 11).

The start/goal pair of the issue made the linearised barrier let the forward margin fall
0.069 -> 0.0023 and lose forward kinematics; the soak (``tests/_soak.py``) drives the robot
toward random reachable targets (a new one every 0.3 s) from that start, in several
configurations. The true margins are evaluated by the model at
the true poses of :func:`planner.control.simulate.simulate` (forward kinematics of the motors).
"""

from __future__ import annotations

import _soak
import numpy as np
import pytest

from planner import ControllerGains, MotorLimits, ResolvedRateController, SingularityMargin
from planner.control.simulate import simulate
from screwkin import Pose
from screwkin.manipulators import TsaiTahmasebi

START = Pose.from_rotvec([-0.0405, -0.0882, 0.0456], np.radians([24.98, 50.13, 33.72]))
GOAL = Pose.from_rotvec([-0.1264, -0.0683, 0.2027], np.radians([13.23, -7.75, -1.74]))
MARGIN = SingularityMargin(0.2, 0.05)
DT = 0.002


@pytest.fixture(scope="module")
def robot():
    return TsaiTahmasebi.symmetric()


def _limits():
    return MotorLimits(velocity=0.6, acceleration=6.0, lower=-0.4, upper=0.4)


def _bounds_held(run):
    inv, fwd = run.margins[:, :-1], run.margins[:, -1]
    return float(np.min(inv)) >= MARGIN.inverse, float(np.min(fwd)) >= MARGIN.forward


@pytest.mark.parametrize("solver", ["osqp", "daqp"])
def test_issue_pose_pair_never_crosses_the_forward_bound(robot, solver):
    start = robot.evaluate(START)
    assert start.forward_margin > MARGIN.forward  # the case is legal at the start
    ctrl = ResolvedRateController(robot, _limits(), MARGIN, DT, solver=solver)
    run = simulate(robot, ctrl, GOAL, duration=1.0, pose0=START)
    assert run.failure is None
    assert run.violations == []
    assert _bounds_held(run) == (True, True)
    assert run.statuses.get("fallback", 0) == 0


@pytest.mark.parametrize("seed", [0, 1, 2, 4])
@pytest.mark.parametrize("config", _soak.CONFIGS, ids=lambda c: c.name)
def test_soak_random_targets_never_cross_a_margin_bound(robot, config, seed):
    """Six random reachable targets, 0.3 s each, from the issue's start (even seeds; seed 0
    toward its goal first) or a random reachable pose, in every configuration of
    ``tests/_soak.py`` (travel, foot polygons, modelled lag, pose and reading noise): the
    true robot keeps every margin bound, travel and motor limit, and forward kinematics
    follows. ``benchmarks/soak_rrc.py`` runs the long version."""
    run = _soak.soak(config, seed, 6, model=robot)
    assert not run.fk_lost, run.result.failure
    assert run.ticks == _soak.ticks_of(6)
    assert run.violations == []
    assert run.min_excess >= 0.0


# ---------------------------------------------------------------- the adaptive barrier


def test_adaptive_barrier_rows_match_the_braking_formula(robot):
    """``G M u >= -c / dt`` with ``c = max(min(dt beta(d; kappa sum_j |(G M)_j| a_j), d / 4),
    5/s dt d)`` at a first tick from rest (no carried curvature, no lag, nothing pinned),
    against a numpy transcription; the fixed rate gives ``c = gamma d``."""
    from planner.control.rrc import ControllerGains, braking_velocity
    from planner.control.settings import BARRIER_CLOSURE_CAP, BARRIER_FLOOR_RATE

    gains = ControllerGains(barrier=None, barrier_braking=0.5)
    ctrl = ResolvedRateController(robot, _limits(), MARGIN, DT, gains=gains)
    fixed = ResolvedRateController(robot, _limits(), MARGIN, DT)
    q = np.asarray(robot.inverse_kinematics(START))
    for c in (ctrl, fixed):
        c.step(q, START, GOAL)
    s = robot.evaluate(START, gradients=True)
    A = s.margin_gradients @ np.linalg.solve(s.Jx, s.Jq)
    d = np.concatenate([s.inverse_margins, [s.forward_margin]]) - [0.2, 0.2, 0.2, 0.05]
    a_mu = 0.5 * np.abs(A) @ ctrl.rows.brake_acc
    close = np.minimum(DT * braking_velocity(d, a_mu, DT), BARRIER_CLOSURE_CAP * d)
    close = np.maximum(close, BARRIER_FLOOR_RATE * DT * d)
    assert np.any(close > 1.5 * BARRIER_FLOOR_RATE * DT * d)  # the adaptive part acts here
    np.testing.assert_allclose(ctrl.last.qp.A[:4], A, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(ctrl.last.qp.l[:4], -close / DT, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(fixed.last.qp.l[:4], -5.0 * d, rtol=1e-5, atol=1e-5)


def test_adaptive_barrier_holds_the_issue_pair(robot):
    """The issue's pose pair with the adaptive barrier: no margin crossed, FK never lost."""
    ctrl = ResolvedRateController(robot, _limits(), MARGIN, DT, gains=ControllerGains(barrier=None))
    run = simulate(robot, ctrl, GOAL, duration=1.0, pose0=START)
    assert run.failure is None
    assert run.violations == []
    assert _bounds_held(run) == (True, True)
