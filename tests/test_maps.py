"""The analysis maps (planner.app.maps): their grid poses, margins and reachability against
independent computations, and which maps each robot gets."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from planner.app.grid_poses import tilt_rotations, tilts_of
from planner.app.maps import height_tilt_map, tilt_map, xy_map
from planner.app.pipeline import analyze_scenario
from planner.app.scenario import load_scenario, scenarios_dir
from screwkin import Pose
from screwkin.errors import ScrewkinError

N = 15
SCENARIOS = ("pick_and_place", "machining_circle", "gough_stewart_heave", "three_rps_tilt")


def scenario(name: str):
    return load_scenario(scenarios_dir() / f"{name}.toml")


def grid_pose(s, m, i: int, j: int) -> Pose:
    """The pose of cell ``(v_i, u_j)`` rebuilt from the map's coordinates with SciPy
    (``R = R_z(gamma) R_y(beta) R_x(alpha)`` = intrinsic ZYX), for a six-dof robot."""
    start = s.task.start
    c = dict(zip(m.axes, (m.u[j], m.v[i]), strict=True))
    yaw, beta0, alpha0 = Rotation.from_rotvec(np.array(start.rotvec)).as_euler("ZYX")
    alpha, beta = c.get("tilt_x", alpha0), c.get("tilt_y", beta0)
    if m.name == "xy":
        R = Rotation.from_rotvec(np.array(start.rotvec)).as_matrix()
    else:
        R = Rotation.from_euler("ZYX", [yaw, beta, alpha]).as_matrix()
    p = [c.get("x", start.position[0]), c.get("y", start.position[1])]
    return Pose([*p, c.get("z", start.position[2])], R)


def test_tilt_rotations_match_scipy_and_invert() -> None:
    rng = np.random.default_rng(3)
    a, b, g = rng.uniform(-1.2, 1.2, (3, 50))
    R = tilt_rotations(a, b, g)
    np.testing.assert_allclose(
        R, Rotation.from_euler("ZYX", np.column_stack([g, b, a])).as_matrix(), atol=1e-15
    )
    for got, want in zip(tilts_of(R), (a, b, g), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("name", ["pick_and_place", "gough_stewart_heave"])
def test_six_dof_maps_against_the_model_pose_by_pose(name: str) -> None:
    """Margins and reachability of every map cell equal the model's at the pose rebuilt
    independently from the cell's coordinates (IK within the travel limits)."""
    s = scenario(name)
    model = s.build_model()
    lo, hi = s.limits.lower, s.limits.upper
    a = analyze_scenario(s, model, resolution=N)
    assert a.xy is not None
    for m in a.maps:
        for i in range(0, N, 3):
            for j in range(0, N, 2):
                pose = grid_pose(s, m, i, j)
                try:
                    q = np.asarray(model.inverse_kinematics(pose))
                    rep = model.singularity(pose)
                    reach = bool(np.all((q >= lo) & (q <= hi)))
                except ScrewkinError:
                    reach = False
                assert m.reachable[i, j] == reach, (m.name, i, j)
                if reach:
                    assert m.inverse_margin[i, j] == pytest.approx(rep.inverse_margin, abs=1e-9)
                    assert m.forward_margin[i, j] == pytest.approx(rep.forward_margin, abs=1e-9)


def test_three_rps_map_poses_are_feasible_with_the_grids_task_coordinates() -> None:
    s = scenario("three_rps_tilt")
    model = s.build_model()
    for m in (tilt_map(s, model, N), height_tilt_map(s, model, N)):
        assert m.reachable.any() and np.ptp(m.forward_margin[m.reachable]) > 0.05
        for i in range(0, N, 2):
            for j in range(0, N, 2):
                if not m.reachable[i, j]:
                    continue
                c = dict(zip(m.axes, (m.u[j], m.v[i]), strict=True))
                z = c.get("z", s.task.start.position[2])
                pose = model.complete_pose(z, c["tilt_x"], c.get("tilt_y", 0.0))
                np.testing.assert_allclose(model.constraint_residuals(pose), 0, atol=1e-12)
                _, beta, alpha = Rotation.from_matrix(pose.rotation).as_euler("ZYX")
                assert (alpha, beta) == pytest.approx((c["tilt_x"], c.get("tilt_y", 0.0)))
                rep = model.singularity(pose)
                assert m.forward_margin[i, j] == pytest.approx(rep.forward_margin, abs=1e-9)
    assert xy_map(s, model, N) is None  # x and y are parasitic


def test_the_tsai_tahmasebi_xy_slice_shows_reach_only_and_only_with_travel_limits() -> None:
    s = scenario("pick_and_place")
    m = xy_map(s, resolution=N)
    assert m is not None and not m.margins_vary
    # the claim behind margins_vary=False, checked: the margins are the same on the slice
    model = s.build_model()
    start = s.task.start.to_pose()
    rep = model.singularity(start)
    assert np.allclose(m.forward_margin[m.reachable], rep.forward_margin, atol=1e-9)
    assert np.allclose(m.inverse_margin[m.reachable], rep.inverse_margin, atol=1e-9)
    assert 0 < m.reachable_fraction < 1  # the travel limits cut the slice
    free_limits = replace(s.limits, lower=np.full(6, -np.inf), upper=np.full(6, np.inf))
    assert xy_map(replace(s, limits=free_limits), resolution=N) is None


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_model_gets_maps_that_vary_through_its_start(name: str) -> None:
    s = scenario(name)
    a = analyze_scenario(s, resolution=N)
    assert {m.name for m in a.maps} >= {"tilt", "height_tilt"}
    for m in (a.tilt, a.height_tilt):
        assert m.margins_vary
        fwd = m.forward_margin[m.reachable]
        assert np.ptp(fwd) > 0.05, m.name
        assert np.all(m.inverse_margin[m.free] >= s.margin.inverse)
        assert np.all(fwd >= 0)
    # the start is on both maps: its tilts on the tilt map, its height on the height map
    a0, b0, _ = tilts_of(s.task.start.to_pose().rotation)
    assert a.tilt.task[0] == pytest.approx([a0, b0])
    assert a.height_tilt.task[0] == pytest.approx([a0, s.task.start.position[2]])
    assert a.height_tilt.v[0] <= s.task.start.position[2] <= a.height_tilt.v[-1]


def test_map_measure_sums_the_grid(tmp_path: Path) -> None:
    m = xy_map(scenario("gough_stewart_heave"), resolution=N)
    assert m is not None and m.margins_vary
    span = (m.u[-1] - m.u[0]) * (m.v[-1] - m.v[0])
    assert m.measure(np.ones_like(m.reachable)) == pytest.approx(span)
    assert m.measure(m.free) <= m.measure(m.reachable) < span
