"""The motor-profile figure of a scenario with a payload shows the plan's motor forces (the
inverse dynamics of its sample) against the force limit."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np

from planner.app.outputs import _force_panel
from planner.app.plots import motor_profiles
from planner.app.scenario import load_scenario, shipped_scenarios
from planner.trajectory.result import TrajectorySample


def _scenario(stem: str):
    return load_scenario(next(p for p in shipped_scenarios() if p.stem == stem))


class _Plan:
    """The two attributes of a plan outcome that the force panel reads."""

    def __init__(self, trajectory, sample: TrajectorySample) -> None:
        self.trajectory, self.sample = trajectory, sample


def test_payload_scenario_gets_a_force_panel_at_its_limit() -> None:
    from planner.app.pipeline import plan_scenario

    scenario = _scenario("payload_lift").quick()
    plan = plan_scenario(scenario)
    panel = _force_panel(scenario, plan)
    model = plan.trajectory.model
    smp = plan.sample
    # the wiring: the model's inverse dynamics at one sample, with the twist rate by finite
    # differences of the sample's twists (not the sample's own rates)
    rates = np.gradient(np.asarray(smp.twists), np.asarray(smp.times), axis=0)
    k = len(smp.times) // 2
    d = scenario.payload
    ref = model.inverse_dynamics(
        smp.poses[k], smp.twists[k], rates[k], d.inertia, gravity=d.gravity
    )
    np.testing.assert_allclose(panel["forces"][k], np.asarray(ref).reshape(-1), rtol=2e-2, atol=1.0)
    limit = float(np.max(scenario.limits.force))
    assert np.max(np.abs(panel["forces"])) > 0.9 * limit  # the force decides this scenario
    fig = motor_profiles(smp.times, smp.q, smp.qdot, smp.qddot, title="t", **panel)
    axes = fig.axes
    assert len(axes) == 4 and axes[-1].get_ylabel() == "force (N)"
    dashed = sorted(line.get_ydata()[0] for line in axes[-1].lines if line.get_linestyle() == "--")
    assert dashed == [-limit, limit]


def test_scenario_without_payload_has_no_force_panel() -> None:
    scenario = _scenario("pick_and_place")
    assert _force_panel(scenario, None) == {}
