"""The compiled fast path of the 3-RPS model against its reference, and the controller on it.

``evaluate``, ``state_vector``, ``project_to_manifold`` and ``forward_kinematics`` run a numba
twin (``screwkin/manipulators/three_rps/_compiled.py``); ``evaluate(fast=False)`` and
``forward_kinematics(fast=False)`` are the reference (numpy, the gradient by CasADi automatic
differentiation). Checked here: the two agree to 1e-12 on random feasible poses of random
designs, the analytic margin gradient against central finite differences, the packed layout
against the square system ``full_jacobian``, the projection against numpy least squares, the
errors, and the controller's commands on the packed path against its generic path. The leg
models have no reach limit (a leg length is ``|d_i|``, no square root of a difference), so no
pose needs the reach-limit tolerance of the Tsai-Tahmasebi tests. No timings here (see
``benchmarks/bench_rrc_models.py``).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner import MotorLimits, SingularityMargin
from planner.control.rrc import ResolvedRateController
from planner.control.simulate import simulate
from screwkin import Pose
from screwkin.errors import ForwardKinematicsError, InvalidInputError, UnreachablePoseError
from screwkin.manipulators import ThreeRPS
from screwkin.manipulators.base import LowerMobility, ManifoldProjection, PackedState
from screwkin.pose import exp_so3

TOL = 1e-12
seeds = st.integers(min_value=0, max_value=2**32 - 1)


def random_design(rng: np.random.Generator) -> ThreeRPS:
    """A perturbed symmetric 3-RPS: random radii, joints moved by ~1 cm, axes tilted."""
    m = ThreeRPS.symmetric(rng.uniform(0.15, 0.25), rng.uniform(0.08, 0.14), 0.25)
    return ThreeRPS(
        m.base_points + rng.normal(scale=0.01, size=(3, 3)),
        m.base_axes + rng.normal(scale=0.1, size=(3, 3)),
        m.platform_points + rng.normal(scale=0.01, size=(3, 3)),
    )


def random_case(seed: int) -> tuple[ThreeRPS, Pose]:
    """A random design and a feasible pose of it (complete_pose of a random task; a task the
    design cannot complete is skipped: none in 400 seeds)."""
    rng = np.random.default_rng(seed)
    m = random_design(rng)
    task = (rng.uniform(0.18, 0.3), *rng.uniform(-0.3, 0.3, 2))
    try:
        return m, m.complete_pose(*task)
    except UnreachablePoseError:
        assume(False)
        raise


def moved(pose: Pose, twist: np.ndarray, t: float) -> Pose:
    """Left increment: ``R <- exp(t [w]x) R``, ``p <- p + t v``."""
    return Pose(pose.position + t * twist[3:], exp_so3(t * twist[:3]) @ pose.rotation)


@pytest.fixture(scope="module")
def m() -> ThreeRPS:
    return ThreeRPS.symmetric()


def test_capabilities(m: ThreeRPS) -> None:
    assert isinstance(m, PackedState) and isinstance(m, ManifoldProjection)
    assert isinstance(m, LowerMobility)


# ---------------------------------------------------------------- evaluate and the packed state


@settings(max_examples=25, deadline=None)
@given(seeds)
def test_evaluate_matches_the_reference(seed: int) -> None:
    m, pose = random_case(seed)
    fast = m.evaluate(pose, gradients=True)
    ref = m.evaluate(pose, gradients=True, fast=False)
    for name in ("q", "Jx", "Jq", "inverse_margins", "margin_gradients"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert a.shape == b.shape, name
        np.testing.assert_allclose(a, b, rtol=0, atol=TOL, err_msg=name)
    assert abs(fast.forward_margin - ref.forward_margin) <= TOL
    assert m.evaluate(pose).margin_gradients is None


@settings(max_examples=20, deadline=None)
@given(seeds)
def test_state_vector_is_the_square_system(seed: int) -> None:
    """``[q; J_x; J_q; margins; G]`` with ``J_x = full_jacobian`` (actuation then constraint
    rows) and ``J_q = [I; 0]``; the gradients zeros unless requested."""
    m, pose = random_case(seed)
    ref = m.evaluate(pose, gradients=True, fast=False)
    for gradients in (False, True):
        v = m.state_vector(pose, gradients)
        assert v.shape == (85,) and v.dtype == np.float64
        np.testing.assert_allclose(v[:3], m.inverse_kinematics(pose), rtol=0, atol=TOL)
        np.testing.assert_allclose(v[3:39].reshape(6, 6), m.full_jacobian(pose), rtol=0, atol=TOL)
        np.testing.assert_array_equal(v[39:57].reshape(6, 3), np.vstack([np.eye(3), 0 * np.eye(3)]))
        np.testing.assert_array_equal(v[57:60], 1.0)
        assert abs(v[60] - float(m.forward_margin(pose))) <= TOL
        G = v[61:].reshape(4, 6)
        if gradients:
            np.testing.assert_allclose(G, ref.margin_gradients, rtol=0, atol=TOL)
        else:
            assert np.all(G == 0.0)


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_margin_gradient_matches_central_differences(seed: int) -> None:
    """Along random twists (feasible or not: the margin is defined at any pose), the analytic
    gradient against central differences of the reference ``forward_margin``."""
    m, pose = random_case(seed)
    rng = np.random.default_rng(seed)
    G = m.evaluate(pose, gradients=True).margin_gradients
    assert np.all(G[:3] == 0.0)
    h = 1e-6
    for _ in range(3):
        twist = rng.normal(size=6)
        fd = (
            float(m.forward_margin(moved(pose, twist, h)))
            - float(m.forward_margin(moved(pose, twist, -h)))
        ) / (2 * h)
        assert abs(G[3] @ twist - fd) < 1e-8


@pytest.mark.parametrize("offset", [1e-2, 1e-4, 1e-7, 0.0])
def test_near_a_forward_singularity(m: ThreeRPS, offset: float) -> None:
    """Near (and at) a forward singularity the cofactors switch from one LU to explicit minors;
    the margin and its gradient still match the reference."""
    from scipy.optimize import brentq

    def det(tilt: float) -> float:
        return float(np.linalg.det(m.full_jacobian(m.complete_pose(0.1, tilt, 0.0))))

    tilt = brentq(det, 0.6, 0.9, xtol=1e-15)
    pose = m.complete_pose(0.1, tilt - offset, 0.0)
    fast = m.evaluate(pose, gradients=True)
    ref = m.evaluate(pose, gradients=True, fast=False)
    assert abs(fast.forward_margin - ref.forward_margin) <= TOL
    assert np.isfinite(fast.margin_gradients).all()
    scale = max(1.0, float(np.abs(ref.margin_gradients).max()))
    np.testing.assert_allclose(fast.margin_gradients, ref.margin_gradients, atol=1e-9 * scale)
    if offset == 0.0:
        assert fast.forward_margin < 1e-10


def test_infeasible_and_zero_leg_poses_raise_the_reference_error(m: ThreeRPS) -> None:
    pose = m.complete_pose(0.25, 0.1, -0.05)
    off = Pose(pose.position + np.array([1e-6, 0.0, 0.0]), pose.rotation)
    zero_leg = Pose(m.base_points[1] - m.platform_points[1], np.eye(3))
    for bad in (off, zero_leg):
        with pytest.raises(UnreachablePoseError) as ref:
            m.evaluate(bad, gradients=True, fast=False)
        for call in (m.evaluate, m.state_vector):
            with pytest.raises(UnreachablePoseError) as fast:
                call(bad, True)
            assert (fast.value.limb, str(fast.value)) == (ref.value.limb, str(ref.value))
            assert fast.value.miss == ref.value.miss


def test_non_single_poses_are_refused(m: ThreeRPS) -> None:
    batch = Pose(np.tile(m.home.position, (2, 1)), np.tile(np.eye(3), (2, 1, 1)))
    for call in (m.evaluate, m.state_vector):
        with pytest.raises(InvalidInputError, match="one numeric pose"):
            call(batch)
        with pytest.raises(InvalidInputError, match="Pose"):
            call("home")
    # non-contiguous float arrays take the checked path and give the same values
    pose = m.complete_pose(0.26, 0.05, -0.04)
    strided = Pose(np.repeat(pose.position, 2)[::2], np.asfortranarray(pose.rotation))
    np.testing.assert_array_equal(m.state_vector(strided, True), m.state_vector(pose, True))


# ---------------------------------------------------------------- projection onto the manifold


def _lstsq_projection(m: ThreeRPS, p: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two minimum-norm Gauss-Newton steps by numpy least squares (the guard's generic path)."""
    for _ in range(2):
        pose = Pose(p, R)
        c = m.constraint_residuals(pose)
        Jc = m.constraint_wrenches(pose)[:, [3, 4, 5, 0, 1, 2]]
        delta = -np.linalg.lstsq(Jc, c, rcond=None)[0]
        p, R = p + delta[3:], exp_so3(delta[:3]) @ R
    return p, R


@settings(max_examples=40, deadline=None)
@given(seeds)
def test_projection_matches_least_squares_and_lands_on_the_manifold(seed: int) -> None:
    m, pose = random_case(seed)
    rng = np.random.default_rng(seed)
    twist = rng.normal(size=6) * np.array([0.01, 0.01, 0.01, 1e-3, 1e-3, 1e-3])
    start = moved(pose, twist, 1.0)
    assert np.abs(m.constraint_residuals(start)).max() > 1e-7
    p, R = start.position.copy(), start.rotation.copy()
    assert m.project_to_manifold(p, R) is True
    p_ref, R_ref = _lstsq_projection(m, start.position, start.rotation)
    np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(R, R_ref, rtol=0, atol=1e-15)
    # quadratic convergence: from ~1e-3 m off, two steps leave ~1e-12 m
    assert np.abs(m.constraint_residuals(Pose(p, R))).max() < 1e-10


def test_projection_refuses_a_constraint_singularity() -> None:
    """Parallel revolute axes in the platform plane: the three constraint lines are parallel
    and coplanar at the level pose, ``J_c`` has rank 2, and no step is taken."""
    base = ThreeRPS.symmetric()
    m = ThreeRPS(base.base_points, np.tile([1.0, 0.0, 0.0], (3, 1)), base.platform_points)
    p, R = np.array([0.0, 0.0, 0.25]), np.eye(3)
    assert m.project_to_manifold(p, R) is False
    np.testing.assert_array_equal(p, [0.0, 0.0, 0.25])
    np.testing.assert_array_equal(R, np.eye(3))


def test_projection_refuses_bad_arrays(m: ThreeRPS) -> None:
    p, R = m.home.position.copy(), m.home.rotation.copy()
    frozen = m.home.position  # a Pose's arrays are read-only
    for bad, name in (
        ((frozen, R), "position"),
        ((p[:2], R), "position"),
        ((p.astype(np.float32), R), "position"),
        ((p, np.asfortranarray(R + 0 * R.T)), "rotation"),
        ((p, np.full((3, 3), np.nan)), "rotation"),
        ((list(p), R), "position"),
    ):
        with pytest.raises(InvalidInputError, match=name):
            m.project_to_manifold(*bad)
    with pytest.raises(InvalidInputError, match="steps"):
        m.project_to_manifold(p, R, 0)


# ---------------------------------------------------------------- forward kinematics


@settings(max_examples=40, deadline=None)
@given(seeds)
def test_forward_kinematics_matches_the_reference(seed: int) -> None:
    m, pose = random_case(seed)
    rng = np.random.default_rng(seed)
    q = m.inverse_kinematics(pose)
    guess = Pose(
        pose.position + 0.02 * rng.uniform(-1, 1, 3),
        exp_so3(0.1 * rng.uniform(-1, 1, 3)) @ pose.rotation,
    )
    try:
        ref = m.forward_kinematics(q, guess, fast=False)
    except ForwardKinematicsError as err:
        with pytest.raises(ForwardKinematicsError) as fast_err:
            m.forward_kinematics(q, guess)
        assert str(fast_err.value) == str(err)
        return
    sol = m.forward_kinematics(q, guess)
    np.testing.assert_allclose(sol.position, ref.position, rtol=0, atol=TOL)
    np.testing.assert_allclose(sol.rotation, ref.rotation, rtol=0, atol=TOL)
    np.testing.assert_allclose(m.inverse_kinematics(sol), q, rtol=0, atol=1e-12)


def test_forward_kinematics_failures_are_the_references(m: ThreeRPS) -> None:
    q = m.inverse_kinematics(m.complete_pose(0.26, 0.05, -0.04))
    zero_leg = Pose(m.base_points[0] - m.platform_points[0], np.eye(3))
    cases = [
        ([0.01, 0.01, 0.01], m.home, {}),  # no assembly: stalls
        (q, m.home, {"max_iterations": 1}),  # out of iterations
        (q, m.home, {"tolerance": 1e-18}),  # below the rounding level
        (q, zero_leg, {}),  # cannot start
    ]
    for lengths, guess, kw in cases:
        with pytest.raises(ForwardKinematicsError) as ref:
            m.forward_kinematics(lengths, guess, fast=False, **kw)
        with pytest.raises(ForwardKinematicsError) as fast:
            m.forward_kinematics(lengths, guess, **kw)
        assert str(fast.value) == str(ref.value)
        assert fast.value.iterations == ref.value.iterations
    for bad in ([0.3, 0.3], [0.3, np.nan, 0.3], np.array([0.3, -0.3, 0.3])):
        with pytest.raises(InvalidInputError, match="lengths"):
            m.forward_kinematics(bad, m.home)
    with pytest.raises(InvalidInputError, match="tolerance"):
        m.forward_kinematics(q, m.home, tolerance=0.0)


# ---------------------------------------------------------------- the controller on both paths


class _ReferenceOnly:
    """The 3-RPS model seen through its reference paths only: no packed state (the controller
    packs ``evaluate(fast=False)`` and the constraint wrenches), no compiled projection (the
    margin guard's numpy least squares), the numpy forward kinematics."""

    n_motors, n_limbs, n_dof = 3, 3, 3

    def __init__(self, model: ThreeRPS) -> None:
        self._m = model
        for name in (
            "inverse_kinematics", "jacobians", "singularity", "inverse_margins",
            "forward_margin", "constraint_residuals", "constraint_wrenches",
        ):  # fmt: skip
            setattr(self, name, getattr(model, name))

    def evaluate(self, pose: Pose, gradients: bool = False):
        return self._m.evaluate(pose, gradients, fast=False)

    def forward_kinematics(self, q, guess):
        return self._m.forward_kinematics(q, guess, fast=False)


def test_controller_commands_on_the_packed_path_equal_the_generic_paths(m: ThreeRPS) -> None:
    """A closed-loop run toward a target next to a forward singularity (at z = 0.1 m the full
    Jacobian is singular near tilt 0.666 rad; the target's margin is ~0.01): the forward-margin
    barrier becomes active and holds the bound 0.05, with the same statuses and commands on the
    compiled packed state and projection as on the reference paths."""
    ref_model = _ReferenceOnly(m)
    assert not isinstance(ref_model, PackedState) and not isinstance(ref_model, ManifoldProjection)
    start, target = m.complete_pose(0.1, 0.45, 0.0), m.complete_pose(0.1, 0.655, 0.0)
    q0 = np.asarray(m.inverse_kinematics(start))
    lim = MotorLimits(velocity=0.2, acceleration=2.0, lower=q0 - 0.2, upper=q0 + 0.2)
    margin = SingularityMargin(inverse=0.2, forward=0.05)
    runs, ctrls = [], []
    for model in (m, ref_model):
        ctrl = ResolvedRateController(model, lim, margin, 2e-3)
        runs.append(simulate(model, ctrl, target, duration=0.2, pose0=start))
        ctrls.append(ctrl)
    assert ctrls[0]._kinematics.packed is not None and ctrls[1]._kinematics.packed is None
    a, b = runs
    assert a.completed and b.completed
    assert a.statuses == b.statuses == {"solved": 100}
    for ctrl in ctrls:
        assert "forward_margin" in ctrl.last.active_constraints
    assert 0.05 <= a.margins[:, -1].min() < 0.12  # from 0.21 at the start
    np.testing.assert_allclose(a.qdot, b.qdot, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.margins, b.margins, rtol=0, atol=1e-12)
