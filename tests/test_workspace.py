"""Workspace maps against per-pose reference calls and independent area/volume estimates."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from screwkin.errors import InvalidInputError, UnreachablePoseError
from screwkin.manipulators.base import BatchKinematics
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi
from screwkin.pose import Pose, exp_so3
from screwkin.workspace import (
    BatchKinematicModel,
    WorkspaceMap,
    cell_widths,
    workspace_slice,
    workspace_volume,
)

MODEL = TsaiTahmasebi.symmetric(0.1, 0.25, (1, 1, 1))


@dataclass
class _Margin:
    inverse: float
    forward: float


class _Disk:
    """A toy batch model: reachable inside the disk x^2 + y^2 <= r^2, margins 1 - rho/r."""

    def __init__(self, radius: float) -> None:
        self.radius = radius

    def evaluate_batch(self, positions: np.ndarray, rotations: np.ndarray) -> BatchKinematics:
        rho = np.hypot(positions[:, 0], positions[:, 1])
        ok = rho <= self.radius
        m = np.where(ok, 1 - rho / self.radius, 0.0)
        return BatchKinematics(np.zeros((len(rho), 2)), np.stack([m, m], -1), m, ok)


def test_volume_mask_and_margins_agree_with_per_pose_reference_calls() -> None:
    R = exp_so3(np.array([0.25, -0.1, 0.3]))
    bounds = (-0.3, 0.3)
    x, y, z = np.linspace(-0.1, 0.1, 4), np.linspace(-0.05, 0.12, 3), np.linspace(0.1, 0.27, 6)
    wmap = workspace_volume(MODEL, x, y, z, R, motor_bounds=bounds, chunk=7)
    assert isinstance(wmap, WorkspaceMap) and wmap.shape == (4, 3, 6) and wmap.unit == "m^3"
    assert 0 < wmap.reachable.sum() < wmap.reachable.size
    for idx in np.ndindex(wmap.shape):
        pose = Pose(np.array([x[idx[0]], y[idx[1]], z[idx[2]]]), R)
        try:
            q = MODEL.inverse_kinematics(pose)
        except UnreachablePoseError:
            assert not wmap.reachable[idx]
            assert wmap.forward_margin[idx] == 0 and np.all(wmap.inverse_margins[idx] == 0)
            continue
        inside = bool(np.all((q >= bounds[0]) & (q <= bounds[1])))
        assert wmap.reachable[idx] == inside
        if inside:
            np.testing.assert_allclose(
                wmap.inverse_margins[idx], MODEL.inverse_margins(pose), rtol=0, atol=1e-12
            )
            assert wmap.forward_margin[idx] == pytest.approx(
                float(MODEL.forward_margin(pose)), abs=1e-12
            )


def test_slice_area_with_motor_bounds_equals_the_rectangle_of_the_feet() -> None:
    """At fixed orientation and height the feet translate with P, so the set where every foot
    stays in the box [lo, hi]^2 is the rectangle prod_k [max(lo - c_k), min(hi - c_k)] with c the
    feet offsets from P (one reference IK call)."""
    R = exp_so3(np.array([0.1, 0.05, 0.4]))
    height, lo, hi = 0.2, -0.25, 0.3
    c = MODEL.inverse_kinematics(Pose(np.array([0.0, 0.0, height]), R)).reshape(3, 2)
    widths = (hi - c).min(axis=0) - (lo - c).max(axis=0)
    exact = float(np.prod(widths))
    x = np.linspace(-0.4, 0.4, 161)
    y = np.linspace(-0.4, 0.45, 171)
    wmap = workspace_slice(MODEL, x, y, height, R, motor_bounds=(lo, hi))
    step = x[1] - x[0]
    assert wmap.unit == "m^2" and wmap.height == height
    assert abs(wmap.measure() - exact) <= 2 * step * widths.sum() + 4 * step**2


def test_volume_and_free_set_at_level_orientation_match_the_closed_form() -> None:
    """Level platform: every limb reaches iff z <= L, and m_inv,i = sqrt(1 - (z/L)^2), so the
    free set for inverse >= 0.6 is z <= 0.8 L."""
    x, y, z = np.linspace(-0.1, 0.1, 5), np.linspace(-0.1, 0.1, 5), np.linspace(0.05, 0.35, 121)
    wmap = workspace_volume(MODEL, x, y, z)
    area = 0.2 * 0.2
    dz = z[1] - z[0]
    assert wmap.measure() == pytest.approx(area * (0.25 - 0.05), abs=area * dz)
    np.testing.assert_allclose(
        wmap.inverse_margin[wmap.reachable],
        np.sqrt(1 - (np.broadcast_to(z, wmap.shape)[wmap.reachable] / 0.25) ** 2),
        atol=1e-12,
    )
    free = wmap.free(_Margin(inverse=0.6, forward=0.0))
    assert wmap.measure(free) == pytest.approx(area * (0.2 - 0.05), abs=area * dz)
    assert wmap.free_measure((0.6, 0.0)) == wmap.measure(free)
    assert wmap.free_measure((0.0, 1.0)) == 0.0


def test_any_batch_model_works_disk_area() -> None:
    toy = _Disk(0.3)
    assert isinstance(toy, BatchKinematicModel)
    x = np.linspace(-0.4, 0.4, 201)
    wmap = workspace_slice(toy, x, x, height=0.0)
    step = x[1] - x[0]
    assert wmap.measure() == pytest.approx(np.pi * 0.09, abs=2 * np.pi * 0.3 * step)
    # free set with inverse >= 0.5: the disk of radius 0.15
    assert wmap.free_measure(_Margin(0.5, 0.0)) == pytest.approx(
        np.pi * 0.15**2, abs=2 * np.pi * 0.15 * step
    )


def test_cell_widths_sum_to_the_span() -> None:
    a = np.array([0.0, 0.1, 0.4, 1.0])
    np.testing.assert_allclose(cell_widths(a), [0.05, 0.2, 0.45, 0.3])
    assert cell_widths(a).sum() == pytest.approx(1.0)


def test_bad_input() -> None:
    x = np.linspace(0, 0.1, 3)
    with pytest.raises(InvalidInputError, match="x"):
        workspace_slice(MODEL, [0.0], x, 0.2)
    with pytest.raises(InvalidInputError, match="increasing"):
        workspace_slice(MODEL, x[::-1], x, 0.2)
    with pytest.raises(InvalidInputError, match="y"):
        workspace_slice(MODEL, x, [0.0, np.nan], 0.2)
    with pytest.raises(InvalidInputError, match="height"):
        workspace_slice(MODEL, x, x, np.inf)
    with pytest.raises(InvalidInputError, match="rotation"):
        workspace_slice(MODEL, x, x, 0.2, 2 * np.eye(3))
    with pytest.raises(InvalidInputError, match="motor_bounds"):
        workspace_slice(MODEL, x, x, 0.2, motor_bounds=(1.0, -1.0))
    with pytest.raises(InvalidInputError, match="model"):
        workspace_slice(object(), x, x, 0.2)
    wmap = workspace_slice(MODEL, x, x, 0.2)
    with pytest.raises(InvalidInputError, match="margin"):
        wmap.free((0.5, 2.0))
    with pytest.raises(InvalidInputError, match="margin"):
        wmap.free("loose")
    with pytest.raises(InvalidInputError, match="mask"):
        wmap.measure(np.ones((2, 2), dtype=bool))


class _Counting:
    """Wraps a batch model and counts the poses it was asked to evaluate."""

    def __init__(self, model, n_motors: bool = True) -> None:
        self.model = model
        self.poses = 0
        if n_motors:
            self.n_motors = model.n_motors

    def evaluate_batch(self, positions: np.ndarray, rotations: np.ndarray) -> BatchKinematics:
        self.poses += positions.shape[0]
        return self.model.evaluate_batch(positions, rotations)


@pytest.mark.parametrize(
    "bounds",
    [
        (1.0, -1.0),
        (np.zeros(6), np.full(6, np.nan)),
        (np.zeros(5), np.ones(5)),
        ("low", "high"),
        (0.0,),
        np.zeros((2, 6, 2)),
    ],
)
def test_motor_bounds_are_validated_before_any_pose_is_evaluated(bounds) -> None:
    x = np.linspace(-0.05, 0.05, 5)
    spy = _Counting(MODEL)
    with pytest.raises(InvalidInputError, match="motor_bounds"):
        workspace_slice(spy, x, x, 0.2, motor_bounds=bounds, chunk=4)
    assert spy.poses == 0


def test_motor_bounds_of_a_model_without_n_motors_are_sized_from_its_output() -> None:
    x = np.linspace(-0.05, 0.05, 5)
    spy = _Counting(MODEL, n_motors=False)
    with pytest.raises(InvalidInputError, match="motor_bounds"):
        workspace_slice(spy, x, x, 0.2, motor_bounds=(1.0, -1.0))
    assert spy.poses == 0  # values are checked before evaluating, the count after the first chunk
    with pytest.raises(InvalidInputError, match=r"motor_bounds.*\(6,\)"):
        workspace_slice(spy, x, x, 0.2, motor_bounds=(np.zeros(5), np.ones(5)))
    bounded = workspace_slice(spy, x, x, 0.2, motor_bounds=(-0.3, 0.3), chunk=4)
    reference = workspace_slice(MODEL, x, x, 0.2, motor_bounds=(-0.3, 0.3))
    np.testing.assert_array_equal(bounded.reachable, reference.reachable)


@pytest.mark.parametrize("chunk", ["a", None, 0, -3, 2.5, float("inf"), True])
def test_chunk_must_be_a_positive_integer(chunk) -> None:
    x = np.linspace(0, 0.1, 3)
    spy = _Counting(MODEL)
    with pytest.raises(InvalidInputError, match="chunk"):
        workspace_slice(spy, x, x, 0.2, chunk=chunk)
    assert spy.poses == 0
