"""Every shipped scenario tracks to 1 mm in closed loop at the controller's default gains.

The pipeline's own closed loop (:func:`planner.app.pipeline.track_scenario`: the scenario's
controller, motor lag and noise, forward kinematics between ticks) follows the plan of the
scenario at ``--quick`` settings (fewer knots; the tracking error is set by how fast the plan
moves near the margin bounds, which the quick plan does as the full one). The error is measured
by the simulation against the plan's pose at every tick, independently of the controller.

The barrier is the adaptive one (``barrier_gain_per_s`` unset): with the old fixed rate of 5/s
the bend scenario lagged by 15 mm where its plan approaches the forward bound at full speed,
which :func:`test_a_fixed_slow_barrier_lags_on_the_bend` keeps as the counter-example.
"""

from __future__ import annotations

from dataclasses import replace
from functools import cache
from typing import Any

import numpy as np
import pytest

from planner.app.pipeline import plan_scenario, track_scenario
from planner.app.scenario import Scenario, load_scenario, shipped_scenarios

SHIPPED = shipped_scenarios()
#: The tracking requirement, m.
TRACK_TOLERANCE = 1e-3


@cache
def _quick(stem: str) -> tuple[Scenario, Any]:
    """The quick scenario and its plan (planned once per session), with up to 40 knots: at
    12 the bend's margins make the plan itself take minutes (about 2900 IPOPT iterations), at
    its own 40 a few seconds."""
    path = next(p for p in SHIPPED if p.stem == stem)
    scenario = load_scenario(path).quick(knots=40)
    return scenario, plan_scenario(scenario)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_scenario_tracks_to_a_millimetre_at_default_gains(path) -> None:
    scenario = load_scenario(path)
    assert scenario.controller.barrier_gain is None  # no shipped scenario needs the override
    quick, plan = _quick(path.stem)
    out = track_scenario(quick, plan)
    assert out.violations == []
    assert "fallback" not in out.raw.statuses
    assert out.position_error.max() <= TRACK_TOLERANCE
    # the error is measured against the plan: it starts at the plan's start and covers it
    assert out.times[-1] >= float(plan.trajectory.duration)
    assert np.all(np.isfinite(out.position_error))


def test_a_fixed_slow_barrier_lags_on_the_bend() -> None:
    """The counter-example the adaptive barrier removes: at the old fixed rate of 5/s the bend
    scenario's platform is held back by more than a centimetre near the forward bound."""
    quick, plan = _quick("bend_around_singularity")
    slow = replace(quick, controller=replace(quick.controller, barrier_gain=5.0))
    out = track_scenario(slow, plan)
    assert out.violations == []
    assert out.position_error.max() > 10 * TRACK_TOLERANCE
