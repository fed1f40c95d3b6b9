"""The sweep's force-transmission score ``holding_force`` against a per-pose statics reference."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from planner.app.sweep import build_model, evaluate_design, load_sweep, sample_designs
from planner.errors import ScenarioError
from screwkin.errors import SingularConfigurationError, UnreachablePoseError
from screwkin.pose import Pose

SWEEP = """
[sweep]
name = "force"
seed = 1
batch_size = 1

[sampling]
method = "grid"

[design]
motor_travel_m = 0.45

[parameters.platform_radius_m]
values = [0.08, 0.12]

[regions.work]
x_m = [-0.06, 0.06]
y_m = [-0.06, 0.06]
z_m = [0.10, 0.20]
points = [3, 3, 3]
rotvec_deg = [5.0, 0.0, 0.0]

[[scores]]
name = "hold_n"
kind = "holding_force"
region = "work"
payload = { mass_kg = 25.0, com_offset_m = [0.0, 0.0, 0.03] }

[[constraints]]
score = "hold_n"
max = 400.0
"""


def write(tmp_path: Path, text: str = SWEEP) -> Path:
    path = tmp_path / "force.toml"
    path.write_text(text)
    return path


def reference_holding_force(model, region, travel: float, mass: float, com) -> float:
    """``max |tau|`` over the reachable grid, each pose by ``model.motor_forces`` of the
    gravity wrench written out here: ``f = -m g``, ``m_P = -(R c) x m g`` (the limbs hold the
    weight), ``g = (0, 0, -9.81)``."""
    g = np.array([0.0, 0.0, -9.81])
    grids = np.meshgrid(*region.axes, indexing="ij")
    worst = 0.0
    for idx in np.ndindex(grids[0].shape):
        pose = Pose(np.array([grid[idx] for grid in grids]), region.rotation)
        try:
            q = model.inverse_kinematics(pose)
        except UnreachablePoseError:
            continue
        if np.any(np.abs(q) > travel):
            continue
        r = region.rotation @ np.asarray(com)
        wrench = np.concatenate([-mass * g, -np.cross(r, mass * g)])
        try:
            tau = model.motor_forces(pose, wrench)
        except SingularConfigurationError:
            return np.inf
        worst = max(worst, float(np.abs(tau).max()))
    return worst


def test_holding_force_matches_the_per_pose_statics_and_ranks_designs(tmp_path: Path) -> None:
    spec = load_sweep(write(tmp_path))
    designs = sample_designs(spec)
    region = spec.scores[0].region
    values = []
    for d in designs:
        res = evaluate_design(spec, d)
        assert res.status == "ok", res.error
        ref = reference_holding_force(build_model(d.values), region, 0.45, 25.0, (0, 0, 0.03))
        assert 0 < ref < np.inf
        assert res.scores["hold_n"] == pytest.approx(ref, rel=1e-9)
        assert res.feasible == (ref <= 400.0)
        values.append(ref)
    assert values[0] != pytest.approx(values[1], rel=1e-3)  # the design changes the score


def test_holding_force_needs_its_payload_table(tmp_path: Path) -> None:
    bad = SWEEP.replace("payload = { mass_kg = 25.0, com_offset_m = [0.0, 0.0, 0.03] }\n", "")
    with pytest.raises(ScenarioError, match="payload"):
        load_sweep(write(tmp_path, bad))
    worse = SWEEP.replace("mass_kg = 25.0", "mass_kg = -1.0")
    with pytest.raises(ScenarioError, match="mass_kg"):
        load_sweep(write(tmp_path, worse))
