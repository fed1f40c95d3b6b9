"""3-RPS: feasible poses, constraint wrenches, the full Jacobian, and the Limb machinery (d < 6)."""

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
    UnreachablePoseError,
)
from screwkin.jacobian import assemble, constraint_matrix
from screwkin.manipulators import ParallelManipulator, ThreeRPS
from screwkin.pose import exp_so3, log_so3
from screwkin.screw import reciprocal_product
from screwkin.singularity import pencil_margin

seeds = st.integers(min_value=0, max_value=2**32 - 1)


@pytest.fixture(scope="module")
def m() -> ThreeRPS:
    return ThreeRPS.symmetric()


def random_case(seed: int) -> tuple[ThreeRPS, np.ndarray, Pose]:
    rng = np.random.default_rng(seed)
    m = ThreeRPS.symmetric(rng.uniform(0.15, 0.25), rng.uniform(0.08, 0.14), 0.25)
    task = np.array([rng.uniform(0.18, 0.3), *rng.uniform(-0.3, 0.3, 2)])
    return m, task, m.complete_pose(*task)


def twist_between(a: Pose, b: Pose, dt: float) -> np.ndarray:
    """[omega; v] with b ~ exp(dt [omega]x) a, p_b ~ p_a + dt v."""
    return np.concatenate([log_so3(b.rotation @ a.rotation.T), b.position - a.position]) / dt


def feasible_twists(m: ThreeRPS, task: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Platform twists of the constrained motion along each task coordinate (central FD)."""
    out = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        out.append(twist_between(m.complete_pose(*(task - e)), m.complete_pose(*(task + e)), 2 * h))
    return np.array(out)


def test_follows_the_protocol(m: ThreeRPS) -> None:
    assert isinstance(m, ParallelManipulator)
    assert (m.n_motors, m.n_limbs) == (3, 3)


def test_rejects_bad_geometry_and_poses(m: ThreeRPS) -> None:
    with pytest.raises(InvalidInputError):
        ThreeRPS(np.zeros((2, 3)), m.base_axes, m.platform_points)
    with pytest.raises(InvalidInputError):
        ThreeRPS(m.base_points, m.base_axes * np.nan, m.platform_points)
    with pytest.raises(DegenerateGeometryError, match="zero"):
        ThreeRPS(m.base_points, np.zeros((3, 3)), m.platform_points)
    with pytest.raises(DegenerateGeometryError, match="coincide"):
        ThreeRPS(m.base_points[[0, 0, 1]], m.base_axes, m.platform_points)
    with pytest.raises(DegenerateGeometryError, match="collinear"):
        ThreeRPS(m.base_points, m.base_axes, np.outer([0.0, 1.0, 2.0], [0.05, 0.0, 0.0]))
    with pytest.raises(InvalidInputError, match="rotation"):
        m.inverse_kinematics(Pose([0, 0, 0.2], np.eye(3) * 1.1))
    with pytest.raises(InvalidInputError, match="pose"):
        m.full_jacobian(np.eye(4))


def test_infeasible_pose_is_rejected_with_the_miss(m: ThreeRPS) -> None:
    pose = Pose([0.01, 0.0, 0.25], np.eye(3))  # x is a parasitic coordinate: not free
    with pytest.raises(UnreachablePoseError, match="complete_pose") as info:
        m.inverse_kinematics(pose)
    assert info.value.miss == pytest.approx(0.01)
    with pytest.raises(UnreachablePoseError, match="no feasible pose"):
        m.complete_pose(0.25, 0.4, -0.3, max_iterations=1)


@given(seeds)
def test_complete_pose_satisfies_the_constraints(seed: int) -> None:
    m, task, pose = random_case(seed)
    assert np.abs(m.constraint_residuals(pose)).max() < 1e-13
    assert pose.position[2] == pytest.approx(task[0], abs=1e-15)
    # R = Rz(gamma) Ry(beta) Rx(alpha): recover the tilts from the rotation matrix
    R = pose.rotation
    assert math.atan2(R[2, 1], R[2, 2]) == pytest.approx(task[1], abs=1e-12)
    assert -math.asin(R[2, 0]) == pytest.approx(task[2], abs=1e-12)
    q = m.inverse_kinematics(pose)
    direct = np.linalg.norm(pose.position + m.platform_points @ R.T - m.base_points, axis=1)
    assert np.allclose(q, direct, atol=1e-15)


def test_symmetric_home_has_no_parasitic_motion(m: ThreeRPS) -> None:
    pose = m.complete_pose(0.25, 0.0, 0.0)
    assert np.abs(pose.position[:2]).max() < 1e-15
    assert np.abs(pose.rotation - np.eye(3)).max() < 1e-15
    assert np.allclose(m.inverse_kinematics(pose), math.hypot(0.1, 0.25))


@given(seeds)
def test_constraint_wrenches_are_reciprocal_to_the_leg_and_to_feasible_twists(seed: int) -> None:
    m, task, pose = random_case(seed)
    W = m.constraint_wrenches(pose)
    for i, limb in enumerate(m.limbs(pose)):
        assert np.abs(reciprocal_product(W[i], limb.screws)).max() < 1e-12
    T = feasible_twists(m, task)
    assert np.abs(reciprocal_product(W[:, None, :], T[None, :, :])).max() < 1e-8
    # ... and not to an infeasible one (a pure x translation of the level platform)
    assert np.abs(reciprocal_product(W, [0, 0, 0, 1.0, 0, 0])).max() > 0.1


@given(seeds)
def test_full_jacobian_maps_feasible_twists_to_leg_rates(seed: int) -> None:
    m, task, pose = random_case(seed)
    J = m.full_jacobian(pose)
    Jx, Jq = m.jacobians(pose)
    assert np.array_equal(J[:3], Jx) and np.array_equal(Jq, np.eye(3))
    h = 1e-6
    for k, xi in enumerate(feasible_twists(m, task, h)):
        e = np.zeros(3)
        e[k] = h
        dq = m.inverse_kinematics(m.complete_pose(*(task + e))) - m.inverse_kinematics(
            m.complete_pose(*(task - e))
        )
        assert np.abs(J @ xi - np.concatenate([dq / (2 * h), np.zeros(3)])).max() < 1e-8
    # the actuation wrenches are the leg lines: reciprocal product 1 with the prismatic screw
    A = m.actuation_wrenches(pose)
    for i, limb in enumerate(m.limbs(pose)):
        rp = reciprocal_product(A[i], limb.screws)
        assert np.abs(rp - [0, 1, 0, 0, 0]).max() < 1e-14


@given(seeds)
def test_limb_machinery_agrees_with_the_closed_form(seed: int) -> None:
    m, _, pose = random_case(seed)
    limbs = m.limbs(pose)
    W = m.constraint_wrenches(pose)
    Jx, _ = m.jacobians(pose)
    for i, limb in enumerate(limbs):
        assert (limb.n_joints, limb.rank, limb.actuated) == (5, 5, (1,))
        c = limb.constraint_wrenches()
        assert c.shape == (1, 6)
        sign = np.sign(c[0, :3] @ W[i, :3])
        assert np.abs(sign * c[0] - W[i]).max() < 1e-11  # the same unit line, up to sign
        Jx_i, Jq_i = limb.jacobian_rows()
        # the actuation row is unique only modulo the constraint wrench (the R-S pencil)
        diff = Jx_i[0] / Jq_i[0, 0] - Jx[i]
        con = W[i, [3, 4, 5, 0, 1, 2]]
        assert np.abs(diff - (diff @ con) / (con @ con) * con).max() < 1e-12
    pj = assemble(limbs)
    assert pj.Jx.shape == (3, 6) and pj.Jq.shape == (3, 3) and pj.constraints.shape == (3, 6)
    # the margin of the stacked limb rows is basis-free: it matches the model's
    L = m.characteristic_length
    scale = np.array([1 / L] * 3 + [1.0] * 3)
    Jl = np.linalg.solve(pj.Jq, pj.Jx) * scale
    C = constraint_matrix(limbs) * scale
    margin = pencil_margin([(Jl[i], C[i]) for i in range(3)])
    assert abs(margin - m.forward_margin(pose)) < 1e-12


@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
def test_symbolic_and_numeric_paths_agree(m: ThreeRPS, sym: type) -> None:
    p, w = sym.sym("p", 3), sym.sym("w", 3)
    sp = Pose(p, exp_so3(w))
    f = ca.Function(
        "rps",
        [p, w],
        [
            m.inverse_kinematics(sp),
            m.full_jacobian(sp),
            m.forward_margin(sp),
            m.constraint_residuals(sp),
            m.constraint_wrenches(sp),
        ],
    )
    rng = np.random.default_rng(8)
    for _ in range(4):
        pose = m.complete_pose(rng.uniform(0.18, 0.3), *rng.uniform(-0.3, 0.3, 2))
        q, J, fm, c, W = (np.asarray(x.full()) for x in f(pose.position, log_so3(pose.rotation)))
        assert np.abs(q.ravel() - m.inverse_kinematics(pose)).max() < 1e-12
        assert np.abs(J - m.full_jacobian(pose)).max() < 1e-12
        assert abs(fm.item() - m.forward_margin(pose)) < 1e-12
        assert np.abs(c.ravel()).max() < 1e-12
        assert np.abs(W - m.constraint_wrenches(pose)).max() < 1e-12


def singular_pose(m: ThreeRPS) -> Pose:
    """A forward singularity found along tilts about x at z = 0.1 m (det of J_full changes sign)."""

    def det(tilt: float) -> float:
        return float(np.linalg.det(m.full_jacobian(m.complete_pose(0.1, tilt, 0.0))))

    tilt = brentq(det, 0.6, 0.9, xtol=1e-15)
    return m.complete_pose(0.1, tilt, 0.0)


def test_regular_and_singular_reports(m: ThreeRPS) -> None:
    r = m.singularity(m.complete_pose(0.25, 0.1, -0.1))
    assert (r.kind, r.jx_nullity, r.jq_nullity) == ("regular", 0, 0)
    assert 0 < r.forward_margin <= 1 and r.inverse_margin == 1.0
    pose = singular_pose(m)
    r = m.singularity(pose)
    assert r.kind == "forward"
    assert r.forward_margin < 1e-10
    assert (r.jx_nullity, r.jq_nullity) == (1, 0)
    # the singular twist is basis-free: it is feasible and keeps the legs stationary
    Fx, _ = m.loop_closure_derivatives(pose)
    xi = np.linalg.svd(Fx)[2][-1]
    assert np.abs(m.full_jacobian(pose) @ xi).max() < 1e-9


@given(seeds)
def test_loop_closure_derivatives_match_finite_differences(seed: int) -> None:
    m, _, pose = random_case(seed)
    rng = np.random.default_rng(seed)
    twist = rng.normal(size=6)
    h = 1e-6

    def f(p: Pose) -> np.ndarray:
        d = p.position + m.platform_points @ p.rotation.T - m.base_points
        return np.concatenate([np.sum(d**2, axis=1), np.sum(d * m.base_axes, axis=1)])

    def at(t: float) -> Pose:
        return Pose(pose.position + t * twist[3:], exp_so3(t * twist[:3]) @ pose.rotation)

    Fx, Fq = m.loop_closure_derivatives(pose)
    assert np.abs(Fx @ twist - (f(at(h)) - f(at(-h))) / (2 * h)).max() < 1e-9
    assert Fq.shape == (6, 3)


def test_evaluate_and_margin_gradient() -> None:
    rng = np.random.default_rng(7)
    for _ in range(3):
        m, _, pose = random_case(int(rng.integers(1 << 30)))
        s = m.evaluate(pose, gradients=True)
        assert np.allclose(s.q, m.inverse_kinematics(pose))
        assert s.Jx.shape == (3, 6) and s.margin_gradients.shape == (4, 6)
        twist = rng.normal(size=6)
        h = 1e-6
        fd = (
            m.forward_margin(
                Pose(pose.position + h * twist[3:], exp_so3(h * twist[:3]) @ pose.rotation)
            )
            - m.forward_margin(
                Pose(pose.position - h * twist[3:], exp_so3(-h * twist[:3]) @ pose.rotation)
            )
        ) / (2 * h)
        assert abs(s.margin_gradients[3] @ twist - fd) < 1e-7


@given(seeds)
def test_forward_kinematics_recovers_the_feasible_pose(seed: int) -> None:
    m, _, pose = random_case(seed)
    q = m.inverse_kinematics(pose)
    guess = Pose.from_rotvec(pose.position + 0.01, log_so3(pose.rotation) + 0.02)
    sol = m.forward_kinematics(q, guess)
    assert np.abs(sol.position - pose.position).max() < 1e-10
    assert np.abs(sol.rotation - pose.rotation).max() < 1e-10
    assert np.abs(m.constraint_residuals(sol)).max() < 1e-12


def test_forward_kinematics_rejects_bad_lengths(m: ThreeRPS) -> None:
    for bad in ([0.3, 0.3], [0.3, np.nan, 0.3], [0.3, -0.3, 0.3]):
        with pytest.raises(InvalidInputError, match="lengths"):
            m.forward_kinematics(bad, m.home)
    with pytest.raises(ForwardKinematicsError):
        m.forward_kinematics([0.01, 0.01, 0.01], m.home)


# ---------------------------------------------------------------- review fixes


def _zero_leg_pose(m: ThreeRPS, leg: int) -> Pose:
    """Level platform with B_leg on A_leg (feasible: the leg vector is zero)."""
    return Pose(m.base_points[leg] - m.platform_points[leg], np.eye(3))


@pytest.mark.parametrize("leg", range(3))
def test_zero_length_leg_is_named_by_every_call(m: ThreeRPS, leg: int) -> None:
    pose = _zero_leg_pose(m, leg)  # the other legs are off their planes: loosen that check
    calls = [
        lambda pose: m.inverse_kinematics(pose, tolerance=1.0),
        m.jacobians,
        m.full_jacobian,
        m.limbs,
        m.actuation_wrenches,
        m.forward_margin,
    ]
    for call in calls:
        with pytest.raises(UnreachablePoseError, match="positive length") as info:
            call(pose)
        assert info.value.limb == leg
        assert 0.0 <= info.value.miss <= 1e-12


# ---------------------------------------------------------------- the shared pencil margin


def _block_margin(M: np.ndarray, sizes: list[int]) -> float:
    """|det M| / prod sqrt(det(M_i M_i^T)), written out with numpy for the given block sizes."""
    out, i = abs(np.linalg.det(M)), 0
    for k in sizes:
        B = M[i : i + k]
        out /= math.sqrt(np.linalg.det(B @ B.T))
        i += k
    return out


@pytest.mark.parametrize("sizes", [[1] * 6, [2, 2, 2], [3, 1, 2], [6], [2, 1, 1, 2]])
def test_pencil_margin_of_blocks_of_any_size(sizes: list[int]) -> None:
    rng = np.random.default_rng(len(sizes))
    M = rng.normal(size=(6, 6))
    blocks, i = [], 0
    for k in sizes:
        blocks.append(tuple(M[i + j] for j in range(k)))
        i += k
    expected = _block_margin(M, sizes)
    assert pencil_margin(blocks) == pytest.approx(expected, rel=1e-12)
    assert 0.0 <= pencil_margin(blocks) <= 1.0 + 1e-12
    # basis-free: mixing the rows inside each block changes nothing
    mixed, i = [], 0
    for k in sizes:
        T = rng.normal(size=(k, k)) + 2 * np.eye(k)
        mixed.append(tuple(T @ M[i : i + k]))
        i += k
    assert pencil_margin(mixed) == pytest.approx(expected, rel=1e-10)
    # CasADi agrees
    X = ca.SX.sym("X", 6, 6)
    sym_blocks, i = [], 0
    for k in sizes:
        sym_blocks.append(tuple(X[i + j, :].T for j in range(k)))
        i += k
    f = ca.Function("pm", [X], [pencil_margin(sym_blocks)])
    assert float(f(M)) == pytest.approx(expected, rel=1e-12)


def test_pencil_margin_of_a_degenerate_block_is_zero_not_nan() -> None:
    import warnings

    r = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    E = np.eye(6)
    blocks = [(r, r), (E[2], E[3]), (E[4], E[5])]
    parallel = [(r, 2.5 * r), (E[2], E[3]), (E[4], E[5])]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert pencil_margin(blocks) == 0.0
        assert pencil_margin(parallel) == 0.0
        assert pencil_margin([(r,), (0 * r,), *[(E[k],) for k in range(2, 6)]]) == 0.0
        # batched: one degenerate and one regular pose
        batch = [(np.stack([r, E[0]]), np.stack([r, E[1]])), (E[2], E[3]), (E[4], E[5])]
        np.testing.assert_array_equal(pencil_margin(batch), [0.0, 1.0])
    X = ca.SX.sym("x", 6)
    f = ca.Function("pm", [X], [pencil_margin([(X, X), (E[2], E[3]), (E[4], E[5])])])
    assert float(f(r)) == 0.0


def test_pencil_margin_rejects_bad_blocks() -> None:
    E = np.eye(6)
    with pytest.raises(InvalidInputError, match="square"):
        pencil_margin([(E[0], E[1]), (E[2], E[3])])
    with pytest.raises(InvalidInputError, match="non-empty"):
        pencil_margin([(E[0], E[1]), ()])
