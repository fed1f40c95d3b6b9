"""Gough-Stewart platform: IK, Jacobians (closed form and Limb), margins, nullities, FK."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import brentq

from screwkin import Pose
from screwkin.errors import (
    DegenerateGeometryError,
    ForwardKinematicsError,
    InvalidInputError,
    ScrewkinError,
    UnreachablePoseError,
)
from screwkin.jacobian import parallel_jacobians
from screwkin.manipulators import GoughStewart, ParallelManipulator
from screwkin.pose import exp_so3, log_so3

HOME = np.array([0.0, 0.0, 0.25])


def moved(pose: Pose, twist: np.ndarray, t: float) -> Pose:
    """Left increment: R <- exp(t [w]x) R, p <- p + t v."""
    return Pose(pose.position + t * twist[3:], exp_so3(t * twist[:3]) @ pose.rotation)


def random_robot(rng: np.random.Generator) -> GoughStewart:
    g = GoughStewart.symmetric(
        base_radius=rng.uniform(0.2, 0.3),
        platform_radius=rng.uniform(0.1, 0.18),
        base_half_angle=rng.uniform(0.1, 0.4),
        platform_half_angle=rng.uniform(0.1, 0.4),
    )
    return GoughStewart(
        g.base_points + rng.normal(scale=0.01, size=(6, 3)),
        g.platform_points + rng.normal(scale=0.01, size=(6, 3)),
    )


def random_pose(rng: np.random.Generator) -> Pose:
    return Pose.from_rotvec(HOME + rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.3, 0.3, 3))


seeds = st.integers(min_value=0, max_value=2**32 - 1)


@pytest.fixture(scope="module")
def g() -> GoughStewart:
    return GoughStewart.symmetric()


# ---------------------------------------------------------------- construction and bad input


def test_follows_the_protocol(g: GoughStewart) -> None:
    assert isinstance(g, ParallelManipulator)
    assert (g.n_motors, g.n_limbs) == (6, 6)


def test_symmetric_geometry(g: GoughStewart) -> None:
    assert np.allclose(np.linalg.norm(g.base_points, axis=1), 0.25)
    assert np.allclose(np.linalg.norm(g.platform_points, axis=1), 0.15)
    assert g.characteristic_length == pytest.approx(0.15)
    # all legs equal at home by the three-fold symmetry and the mirror symmetry of each pair
    q = g.inverse_kinematics(g.home)
    assert np.ptp(q) < 1e-14
    # leg 0 joins the base joint at -10 deg to the platform joint at -60 + 10 deg
    a = 0.25 * np.array([math.cos(-math.radians(10)), math.sin(-math.radians(10)), 0.0])
    b = 0.15 * np.array([math.cos(-math.radians(50)), math.sin(-math.radians(50)), 0.0])
    assert q[0] == pytest.approx(np.linalg.norm(HOME + b - a), abs=1e-15)


@pytest.mark.parametrize(
    ("base", "platform", "error"),
    [
        (np.zeros((5, 3)), np.ones((6, 3)), InvalidInputError),
        (np.full((6, 3), np.nan), np.ones((6, 3)), InvalidInputError),
        ("abc", np.ones((6, 3)), InvalidInputError),
    ],
)
def test_rejects_bad_arrays(base: object, platform: object, error: type) -> None:
    with pytest.raises(error):
        GoughStewart(base, platform)


def test_rejects_coincident_and_collinear_points(g: GoughStewart) -> None:
    base = g.base_points.copy()
    base[3] = base[2]
    with pytest.raises(DegenerateGeometryError, match="points 2 and 3 coincide"):
        GoughStewart(base, g.platform_points)
    line = np.outer(np.arange(6.0), [1.0, 2.0, 0.0]) * 0.05
    with pytest.raises(DegenerateGeometryError, match="collinear"):
        GoughStewart(g.base_points, line)
    with pytest.raises(InvalidInputError, match="characteristic_length"):
        GoughStewart(g.base_points, g.platform_points, characteristic_length=-1.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"base_radius": -0.1},
        {"height": 0.0},
        {"base_half_angle": 0.0},
        {"platform_half_angle": math.pi / 3},
        {"platform_radius": math.nan},
    ],
)
def test_symmetric_rejects_bad_parameters(kwargs: dict) -> None:
    with pytest.raises(InvalidInputError):
        GoughStewart.symmetric(**kwargs)


def test_rejects_bad_poses(g: GoughStewart) -> None:
    with pytest.raises(InvalidInputError, match="rotation"):
        g.inverse_kinematics(Pose(HOME, np.diag([1.0, 1.0, 1.01])))
    with pytest.raises(InvalidInputError, match="position"):
        g.inverse_kinematics(Pose([0.0, np.nan, 0.2], np.eye(3)))
    with pytest.raises(InvalidInputError, match="pose"):
        g.jacobians((HOME, np.eye(3)))
    with pytest.raises(InvalidInputError, match="one numeric pose"):
        g.evaluate(Pose(np.tile(HOME, (2, 1)), np.tile(np.eye(3), (2, 1, 1))))


def test_zero_length_leg_is_unreachable(g: GoughStewart) -> None:
    # put B_0 on A_0: p = a_0 - b_0 with R = I
    pose = Pose(g.base_points[0] - g.platform_points[0], np.eye(3))
    with pytest.raises(UnreachablePoseError) as info:
        g.inverse_kinematics(pose)
    assert info.value.limb == 0
    with pytest.raises(UnreachablePoseError):
        g.jacobians(pose)


# ---------------------------------------------------------------- IK and the two backends


def test_batched_ik_matches_single_poses(g: GoughStewart) -> None:
    rng = np.random.default_rng(1)
    poses = [random_pose(rng) for _ in range(7)]
    batch = Pose(np.stack([p.position for p in poses]), np.stack([p.rotation for p in poses]))
    q = g.inverse_kinematics(batch)
    assert q.shape == (7, 6)
    for k, pose in enumerate(poses):
        direct = [
            np.linalg.norm(pose.position + pose.rotation @ b - a)
            for a, b in zip(g.base_points, g.platform_points, strict=True)
        ]
        assert np.allclose(q[k], direct, atol=1e-15)
    Jx, Jq = g.jacobians(batch)
    assert Jx.shape == Jq.shape == (7, 6, 6)
    assert np.allclose(Jx[3], g.jacobians(poses[3])[0], atol=1e-15)
    assert np.allclose(g.forward_margin(batch)[5], g.forward_margin(poses[5]), atol=1e-15)


@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
def test_symbolic_and_numeric_paths_agree(g: GoughStewart, sym: type) -> None:
    p, w = sym.sym("p", 3), sym.sym("w", 3)
    spose = Pose(p, exp_so3(w))
    Jx_s, Jq_s = g.jacobians(spose)
    f = ca.Function(
        "gs",
        [p, w],
        [
            g.inverse_kinematics(spose),
            Jx_s,
            Jq_s,
            g.forward_margin(spose),
            g.inverse_margins(spose),
        ],
    )
    rng = np.random.default_rng(2)
    for _ in range(5):
        pose = random_pose(rng)
        q, Jx, Jq, fm, im = (np.asarray(x.full()) for x in f(pose.position, log_so3(pose.rotation)))
        assert np.abs(q.ravel() - g.inverse_kinematics(pose)).max() < 1e-12
        assert np.abs(Jx - g.jacobians(pose)[0]).max() < 1e-12
        assert np.array_equal(Jq, np.eye(6))
        assert abs(fm.item() - g.forward_margin(pose)) < 1e-12
        assert np.array_equal(im.ravel(), np.ones(6))


# ---------------------------------------------------------------- Jacobians


@given(seeds)
def test_jacobian_matches_finite_differences_of_ik(seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = random_robot(rng)
    pose = random_pose(rng)
    twist = rng.normal(size=6)
    h = 1e-6
    fd = g.inverse_kinematics(moved(pose, twist, h)) - g.inverse_kinematics(moved(pose, twist, -h))
    fd /= 2 * h
    Jx, Jq = g.jacobians(pose)
    assert np.abs(Jx @ twist - Jq @ fd).max() < 1e-8


@given(seeds)
def test_limb_machinery_agrees_with_closed_form(seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = random_robot(rng)
    pose = random_pose(rng)
    Jx, _ = g.jacobians(pose)
    for i, limb in enumerate(g.limbs(pose)):
        assert limb.n_joints == 6
        assert limb.actuated == (2,)
        assert limb.rank == 6
        assert limb.constraint_wrenches().shape == (0, 6)
        Jx_i, Jq_i = limb.jacobian_rows()
        # Jq^-1 Jx is unique: the U-S dyad has a single reciprocal line
        assert np.abs(np.linalg.solve(Jq_i, Jx_i) - Jx[i]).max() < 1e-10


def test_parallel_jacobians_assemble_the_limbs(g: GoughStewart) -> None:
    pose = random_pose(np.random.default_rng(3))
    Jx_l, Jq_l = parallel_jacobians(g.limbs(pose))
    Jx, Jq = g.jacobians(pose)
    assert np.abs(np.linalg.solve(Jq_l, Jx_l) - np.linalg.solve(Jq, Jx)).max() < 1e-10


# ---------------------------------------------------------------- margins and singularities


def base_change(g: GoughStewart, pose: Pose, Q: np.ndarray, t: np.ndarray):
    """The same robot and pose described in a base frame moved by (Q, t)."""
    g2 = GoughStewart(g.base_points @ Q.T + t, g.platform_points)
    return g2, Pose(Q @ pose.position + t, Q @ pose.rotation)


@given(seeds)
def test_forward_margin_is_invariant_under_base_frame_changes(seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = random_robot(rng)
    pose = random_pose(rng)
    Q = exp_so3(rng.uniform(-math.pi, math.pi, 3))
    g2, pose2 = base_change(g, pose, Q, rng.uniform(-1, 1, 3))
    assert np.allclose(g2.inverse_kinematics(pose2), g.inverse_kinematics(pose), atol=1e-13)
    m = g.forward_margin(pose)
    assert 0 < m <= 1
    assert abs(g2.forward_margin(pose2) - m) < 1e-12
    r1, r2 = g.singularity(pose), g2.singularity(pose2)
    assert (r1.kind, r1.jx_nullity, r1.jq_nullity) == (r2.kind, r2.jx_nullity, r2.jq_nullity)
    # the raw determinant also changes sign under an improper base change: the margin does not
    g3, pose3 = (
        GoughStewart(g.base_points * [1, 1, -1], g.platform_points * [1, 1, -1]),
        Pose(
            pose.position * [1, 1, -1],
            np.diag([1, 1, -1.0]) @ pose.rotation @ np.diag([1, 1, -1.0]),
        ),
    )
    assert abs(g3.forward_margin(pose3) - m) < 1e-12


def singular_yaw_pose(g: GoughStewart) -> Pose:
    """The classic singularity of the symmetric hexapod: level platform turned about z."""

    def det(yaw: float) -> float:
        return float(np.linalg.det(g.jacobians(Pose(HOME, exp_so3([0.0, 0.0, yaw])))[0]))

    yaw = brentq(det, math.radians(60), math.radians(120), xtol=1e-15)
    return Pose(HOME, exp_so3([0.0, 0.0, yaw]))


def test_regular_pose_report(g: GoughStewart) -> None:
    r = g.singularity(g.home)
    assert r.kind == "regular"
    assert (r.jx_nullity, r.jq_nullity) == (0, 0)
    assert r.inverse_margin == 1.0
    assert np.array_equal(r.inverse_margins, np.ones(6))
    assert r.forward_margin == pytest.approx(g.forward_margin(g.home))


def test_singular_yaw_is_a_forward_singularity_of_nullity_one(g: GoughStewart) -> None:
    pose = singular_yaw_pose(g)
    assert abs(log_so3(pose.rotation)[2] - math.pi / 2) < 1e-9  # the known 90 degrees
    r = g.singularity(pose)
    assert r.kind == "forward"
    assert r.forward_margin < 1e-12
    assert (r.jx_nullity, r.jq_nullity) == (1, 0)
    # the null twist of the loop closure keeps every leg length stationary (to first order)
    Fx, _ = g.loop_closure_derivatives(pose)
    twist = np.linalg.svd(Fx)[2][-1]
    h = 1e-4
    dq = g.inverse_kinematics(moved(pose, twist, h)) - g.inverse_kinematics(moved(pose, twist, -h))
    assert np.abs(dq).max() / (2 * h) < 1e-7
    # near it the margin is small but positive and the report is regular
    near = Pose(HOME, exp_so3([0.0, 0.0, log_so3(pose.rotation)[2] + 1e-3]))
    assert 0 < g.forward_margin(near) < 1e-2
    assert g.singularity(near).kind == "regular"


@given(seeds)
def test_loop_closure_derivatives_match_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = random_robot(rng)
    pose = random_pose(rng)
    twist = rng.normal(size=6)
    h = 1e-6

    def f(p: Pose) -> np.ndarray:
        return np.sum((p.position + g.platform_points @ p.rotation.T - g.base_points) ** 2, 1)

    Fx, Fq = g.loop_closure_derivatives(pose)
    fd = (f(moved(pose, twist, h)) - f(moved(pose, twist, -h))) / (2 * h)
    assert np.abs(Fx @ twist - fd).max() < 1e-9
    q = g.inverse_kinematics(pose)
    assert np.allclose(Fq, -2 * np.diag(q))


# ---------------------------------------------------------------- evaluate and margin gradients


@given(seeds)
def test_evaluate_structure_and_gradient_against_finite_differences(seed: int) -> None:
    """Parity of ``evaluate`` with the separate calls and with automatic differentiation is the
    shared harness (tests/test_model_parity.py); here the exact structure and an independent
    central difference of the reference forward margin."""
    rng = np.random.default_rng(seed)
    g = random_robot(rng)
    pose = random_pose(rng)
    s = g.evaluate(pose, gradients=True)
    _, Jq = g.jacobians(pose)
    assert np.array_equal(s.Jq, Jq)
    assert s.margin_gradients.shape == (7, 6)
    assert np.array_equal(s.margin_gradients[:6], np.zeros((6, 6)))
    twist = rng.normal(size=6)
    h = 1e-6
    fd = (g.forward_margin(moved(pose, twist, h)) - g.forward_margin(moved(pose, twist, -h))) / (
        2 * h
    )
    assert abs(s.margin_gradients[6] @ twist - fd) < 1e-7
    assert g.evaluate(pose).margin_gradients is None


def test_margin_gradient_is_finite_at_a_singularity(g: GoughStewart) -> None:
    G = g.evaluate(singular_yaw_pose(g), gradients=True).margin_gradients
    assert np.all(np.isfinite(G))
    assert np.abs(G[6]).max() > 0.1  # the margin rises away from the singularity


# ---------------------------------------------------------------- forward kinematics


@given(seeds)
def test_forward_kinematics_recovers_the_pose_from_a_nearby_guess(seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = random_robot(rng)
    pose = random_pose(rng)
    q = g.inverse_kinematics(pose)
    guess = moved(pose, rng.normal(size=6), 0.02)
    sol = g.forward_kinematics(q, guess)
    assert np.abs(sol.position - pose.position).max() < 1e-10
    assert np.abs(sol.rotation - pose.rotation).max() < 1e-10
    assert np.abs(g.inverse_kinematics(sol) - q).max() <= 1e-12


def test_forward_kinematics_keeps_the_assembly_mode(g: GoughStewart) -> None:
    pose = random_pose(np.random.default_rng(5))
    q = g.inverse_kinematics(pose)
    # the mirror image in the base plane has the same leg lengths (all joints are coplanar)
    F = np.diag([1.0, 1.0, -1.0])
    mirror = Pose(F @ pose.position, F @ pose.rotation @ F)
    assert np.allclose(g.inverse_kinematics(mirror), q, atol=1e-14)
    below = g.forward_kinematics(q, moved(mirror, np.ones(6), 0.01))
    assert np.allclose(below.position, mirror.position, atol=1e-10)


def test_forward_kinematics_all_finds_distinct_assemblies(g: GoughStewart) -> None:
    pose = random_pose(np.random.default_rng(6))
    q = g.inverse_kinematics(pose)
    sols = g.forward_kinematics_all(q, n_starts=60, seed=0)
    assert len(sols) >= 2
    for s in sols:
        assert np.abs(g.inverse_kinematics(s) - q).max() <= 1e-12
    for i, a in enumerate(sols):
        for b in sols[i + 1 :]:
            d = max(np.abs(a.position - b.position).max(), np.abs(a.rotation - b.rotation).max())
            assert d > 1e-7
    assert any(
        np.abs(s.position - pose.position).max() < 1e-9
        and np.abs(s.rotation - pose.rotation).max() < 1e-9
        for s in sols
    )
    assert [s.position[2] for s in sols] == sorted((s.position[2] for s in sols), reverse=True)


@pytest.mark.parametrize(
    "lengths",
    [np.full(5, 0.3), [0.3, 0.3, 0.3, 0.3, 0.3, np.nan], [0.3, 0.3, 0.3, 0.3, 0.3, 0.0], "x"],
)
def test_forward_kinematics_rejects_bad_lengths(g: GoughStewart, lengths: object) -> None:
    with pytest.raises(InvalidInputError, match="lengths"):
        g.forward_kinematics(lengths, g.home)
    with pytest.raises(InvalidInputError, match="lengths"):
        g.forward_kinematics_all(lengths)


def test_forward_kinematics_fails_cleanly_without_an_assembly(g: GoughStewart) -> None:
    # every leg far shorter than the gap between the joint circles: nothing assembles
    q = np.full(6, 0.01)
    with pytest.raises(ForwardKinematicsError) as info:
        g.forward_kinematics(q, g.home)
    assert info.value.residual > 0.01
    with pytest.raises(ForwardKinematicsError, match="no"):
        g.forward_kinematics_all(q, n_starts=5)
    assert issubclass(ForwardKinematicsError, ScrewkinError)


# ---------------------------------------------------------------- review fixes


@pytest.mark.parametrize("leg", range(6))
def test_evaluate_names_the_zero_leg_like_the_reference(g: GoughStewart, leg: int) -> None:
    pose = Pose(g.base_points[leg] - g.platform_points[leg], np.eye(3))
    with pytest.raises(UnreachablePoseError) as ref:
        g.inverse_kinematics(pose)
    with pytest.raises(UnreachablePoseError) as fast:
        g.evaluate(pose, gradients=True)
    assert fast.value.limb == ref.value.limb == leg
    assert fast.value.miss == ref.value.miss
    assert 0.0 <= fast.value.miss <= 1e-12
    assert str(fast.value) == str(ref.value)


def test_fast_state_fills_q_deterministically_at_a_zero_leg(g: GoughStewart) -> None:
    from screwkin.manipulators.gough_stewart._compiled import fast_state

    pose = Pose(g.base_points[2] - g.platform_points[2], np.eye(3))
    for _ in range(3):  # fresh buffers each call: no leftover memory may leak into q
        q, *_, fwd = fast_state(
            pose.position, pose.rotation, g.base_points, g.platform_points, 0.15
        )
        assert fwd == -3.0
        np.testing.assert_allclose(
            q[:3],
            np.linalg.norm(pose.position + g.platform_points[:3] - g.base_points[:3], axis=1),
            atol=1e-15,
        )
        assert np.all(q[3:] == 0.0)


def test_leg_model_tolerances_are_defined_once() -> None:
    """COINCIDENCE_TOL and SINGULARITY_TOL have one home, _checks, which every user imports."""
    from screwkin.manipulators import _checks
    from screwkin.manipulators.gough_stewart import _compiled as _gs_fast
    from screwkin.manipulators.gough_stewart import geometry as gs_geometry
    from screwkin.manipulators.gough_stewart import model as gough_stewart
    from screwkin.manipulators.three_rps import geometry as rps_geometry
    from screwkin.manipulators.three_rps import model as three_rps

    for module in (_gs_fast, gs_geometry, rps_geometry):
        assert module.COINCIDENCE_TOL is _checks.COINCIDENCE_TOL
    for module in (gough_stewart, three_rps):
        assert module.SINGULARITY_TOL is _checks.SINGULARITY_TOL
    assert "COINCIDENCE_TOL" not in vars(gough_stewart)
    assert three_rps.CONSTRAINT_TOL is rps_geometry.CONSTRAINT_TOL


@given(seeds)
def test_forward_margin_is_the_explicit_ratio(seed: int) -> None:
    """The shared pencil margin of one-row blocks is |det M| / prod |M_i| (written out here)."""
    rng = np.random.default_rng(seed)
    m, pose = random_robot(rng), random_pose(rng)
    Jx, _ = m.jacobians(pose)
    M = Jx * np.array([1 / m.characteristic_length] * 3 + [1.0] * 3)
    expected = abs(np.linalg.det(M)) / np.prod(np.linalg.norm(M, axis=1))
    assert abs(m.forward_margin(pose) - expected) <= 1e-15


@pytest.mark.parametrize(
    "kwargs",
    [
        {"base_radius": "a"},
        {"height": None},
        {"platform_radius": [0.1, 0.2]},
        {"base_half_angle": "0.1"},
        {"platform_half_angle": object()},
    ],
)
def test_symmetric_rejects_non_numbers(kwargs: dict) -> None:
    name = next(iter(kwargs))
    with pytest.raises(InvalidInputError, match=name) as info:
        GoughStewart.symmetric(**kwargs)
    assert info.value.name == name
