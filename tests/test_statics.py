"""Statics through the reciprocal screws: power identity, equilibrium, hand derivations, CasADi,
singularities (screwkin.statics and the models' motor_forces / limb_forces /
constraint_reactions)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from screwkin import PlatformInertia, Pose
from screwkin.errors import InvalidInputError, SingularConfigurationError
from screwkin.jacobian import jacobian_condition, motor_rates
from screwkin.manipulators import GoughStewart, ThreeRPS, TsaiTahmasebi
from screwkin.pose import exp_so3
from screwkin.statics import MotorForces, force_maps, resolve_wrench, statics_condition

seeds = st.integers(min_value=0, max_value=2**32 - 1)

TT = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
GS = GoughStewart.symmetric()
RPS = ThreeRPS.symmetric()


def power(wrench: np.ndarray, twist: np.ndarray) -> float:
    """``f . v_P + m_P . omega`` written out."""
    return float(wrench[:3] @ twist[3:] + wrench[3:] @ twist[:3])


def tt_pose(rng: np.random.Generator) -> Pose:
    """A regular, reachable pose of TT near its home (0, 0, 0.17), level."""
    p = np.array([*rng.uniform(-0.02, 0.02, 2), rng.uniform(0.15, 0.19)])
    return Pose(p, exp_so3(rng.uniform(-0.15, 0.15, 3)))


def gs_pose(rng: np.random.Generator) -> Pose:
    p = np.array([*rng.uniform(-0.03, 0.03, 2), rng.uniform(0.22, 0.28)])
    return Pose(p, exp_so3(rng.uniform(-0.2, 0.2, 3)))


def rps_pose(rng: np.random.Generator) -> Pose:
    return RPS.complete_pose(rng.uniform(0.2, 0.3), *rng.uniform(-0.25, 0.25, 2))


def feasible_twist(model: ThreeRPS, pose: Pose, rng: np.random.Generator) -> np.ndarray:
    """A random twist reciprocal to every constraint wrench (null space of ``W_c Delta``)."""
    W = np.asarray(model.constraint_wrenches(pose))
    rows = np.concatenate([W[:, 3:], W[:, :3]], axis=1)
    basis = np.linalg.svd(rows)[2][3:]
    return rng.normal(size=3) @ basis


@pytest.mark.parametrize("model", [TT, GS, RPS], ids=["tt", "gs", "rps"])
def test_models_provide_the_force_protocol(model):
    assert isinstance(model, MotorForces)


# -- the power identity tau . qdot = f . v_P + m_P . omega -----------------------------------------


@given(seeds)
def test_power_identity_tsai_tahmasebi(seed):
    rng = np.random.default_rng(seed)
    pose = tt_pose(rng)
    w = rng.normal(size=6) * [10, 10, 10, 1, 1, 1]
    xi = rng.normal(size=6)
    Jx, Jq = TT.jacobians(pose)
    qdot = motor_rates(Jx, Jq, xi)
    tau = TT.motor_forces(pose, w)
    scale = np.linalg.norm(tau) * np.linalg.norm(qdot)
    assert abs(tau @ qdot - power(w, xi)) <= 1e-11 * scale


@given(seeds)
def test_power_identity_gough_stewart(seed):
    rng = np.random.default_rng(seed)
    pose = gs_pose(rng)
    w = rng.normal(size=6) * [10, 10, 10, 1, 1, 1]
    xi = rng.normal(size=6)
    Jx, Jq = GS.jacobians(pose)
    qdot = motor_rates(Jx, Jq, xi)
    tau = GS.motor_forces(pose, w)
    assert abs(tau @ qdot - power(w, xi)) <= 1e-11 * np.linalg.norm(tau) * np.linalg.norm(qdot)


@given(seeds)
def test_power_identity_three_rps_on_feasible_twists(seed):
    rng = np.random.default_rng(seed)
    pose = rps_pose(rng)
    w = rng.normal(size=6) * [10, 10, 10, 1, 1, 1]
    xi = feasible_twist(RPS, pose, rng)
    Jx, Jq = RPS.jacobians(pose)
    qdot = motor_rates(Jx, Jq, xi)
    tau = RPS.motor_forces(pose, w)
    assert abs(tau @ qdot - power(w, xi)) <= 1e-11 * np.linalg.norm(tau) * np.linalg.norm(qdot)
    # on any twist the constraint reactions take up the rest of the power
    anything = rng.normal(size=6)
    W = np.asarray(RPS.constraint_wrenches(pose))
    lam = RPS.constraint_reactions(pose, w)
    rest = sum(lam[k] * power(W[k], anything) for k in range(3))
    total = tau @ (Jx @ anything) + rest
    assert abs(total - power(w, anything)) <= 1e-10 * np.abs(w).max() * np.linalg.norm(anything)


# -- equilibrium written with forces on lines, independently of J_x --------------------------------


@given(seeds)
def test_tsai_tahmasebi_limb_forces_are_forces_through_the_feet(seed):
    """Limb i's force f_i (from the intensities along its two rows) lies in the plane H_i of
    the limb and its revolute axis, passes through A_i, sums with the others to the wrench, and
    the planar motor of foot i supplies exactly its horizontal part."""
    rng = np.random.default_rng(seed)
    pose = tt_pose(rng)
    w = rng.normal(size=6) * [10, 10, 10, 1, 1, 1]
    Jx, _ = TT.jacobians(pose)
    rho = TT.limb_forces(pose, w)
    tau = TT.motor_forces(pose, w)
    q = TT.inverse_kinematics(pose)
    f_total, m_total = np.zeros(3), np.zeros(3)
    for i in range(3):
        f = rho[2 * i] * Jx[2 * i, 3:] + rho[2 * i + 1] * Jx[2 * i + 1, 3:]
        A = np.array([q[2 * i], q[2 * i + 1], 0.0])
        B = pose.apply(TT.platform_points[i])
        s6 = pose.rotation @ TT.revolute_axes[i]
        n = np.cross(B - A, s6)
        assert abs(f @ n) <= 1e-10 * np.linalg.norm(f) * np.linalg.norm(n)
        np.testing.assert_allclose(tau[2 * i : 2 * i + 2], f[:2], atol=1e-10 * np.abs(w).max())
        f_total += f
        m_total += np.cross(A - pose.position, f)
    np.testing.assert_allclose(np.concatenate([f_total, m_total]), w, atol=1e-9)


@given(seeds)
def test_gough_stewart_leg_forces_balance_the_wrench(seed):
    rng = np.random.default_rng(seed)
    pose = gs_pose(rng)
    w = rng.normal(size=6) * [10, 10, 10, 1, 1, 1]
    tau = GS.motor_forces(pose, w)
    np.testing.assert_allclose(GS.limb_forces(pose, w), tau, rtol=0, atol=1e-12 * np.abs(tau).max())
    b = GS.platform_points @ pose.rotation.T
    d = pose.position + b - GS.base_points
    s = d / np.linalg.norm(d, axis=1, keepdims=True)
    f = (tau[:, None] * s).sum(axis=0)
    m = (tau[:, None] * np.cross(b, s)).sum(axis=0)
    np.testing.assert_allclose(np.concatenate([f, m]), w, atol=1e-9)


@given(seeds)
def test_three_rps_leg_forces_and_constraint_reactions_balance_the_wrench(seed):
    rng = np.random.default_rng(seed)
    pose = rps_pose(rng)
    w = rng.normal(size=6) * [10, 10, 10, 1, 1, 1]
    tau = RPS.motor_forces(pose, w)
    lam = RPS.constraint_reactions(pose, w)
    b = RPS.platform_points @ pose.rotation.T
    d = pose.position + b - RPS.base_points
    s = d / np.linalg.norm(d, axis=1, keepdims=True)
    forces = tau[:, None] * s + lam[:, None] * RPS.base_axes
    wrench = np.concatenate([forces.sum(axis=0), np.cross(b, forces).sum(axis=0)])
    np.testing.assert_allclose(wrench, w, atol=1e-9)
    res = resolve_wrench(RPS, pose, w)
    np.testing.assert_array_equal(res.constraint, lam)
    np.testing.assert_array_equal(res.limb, tau)


# -- hand derivations ------------------------------------------------------------------------------


def test_static_payload_on_tsai_tahmasebi_at_home_matches_the_hand_derivation():
    """A payload of mass m at P, level home pose at height h, symmetric design (r, L).

    The limbs must exert ``w = [0, 0, m g; 0, 0, 0]``. Design and load are invariant under the
    rotation by 120 deg about z, so the limb forces are rotated copies of each other: their
    horizontal parts cancel, so ``f_iz = m g / 3``, and their moments about z are equal, so each
    is 0. ``f_i`` is a line through ``A_i`` in ``H_i = span(s5_i, s6_i)`` with ``s6_i = t_i``
    tangential; ``s5_i`` lies in the plane of ``o_i`` (outward) and z, so its moment about z
    through ``A_i`` vanishes while that of ``t_i`` is ``|A_i|_xy != 0``: ``f_i`` is along the
    limb, ``f_i = (m g / (3 h)) (B_i - A_i)`` (compression ``m g L / (3 h)``). The foot carriage
    is pushed with ``-f_i``; the base plane takes the vertical part, the planar motor the
    horizontal one: ``tau_i = (f_ix, f_iy) = -(m g / (3 h)) sqrt(L^2 - h^2) o_i``, inwards.
    """
    m, g, h, r, L = 3.0, 9.81, 0.17, 0.1, 0.25
    pose = Pose(np.array([0.0, 0.0, h]), np.eye(3))
    th = np.radians([90.0, 210.0, 330.0])
    o = np.stack([np.cos(th), np.sin(th), np.zeros(3)], axis=1)
    B = r * o + [0.0, 0.0, h]
    A = (r + math.sqrt(L**2 - h**2)) * o
    np.testing.assert_allclose(TT.inverse_kinematics(pose), A[:, :2].reshape(6), atol=1e-12)
    tau_hand = (-(m * g / (3 * h)) * math.sqrt(L**2 - h**2) * o[:, :2]).reshape(6)
    assert np.linalg.norm(tau_hand[:2]) == pytest.approx(10.5777, abs=1e-4)

    np.testing.assert_allclose(TT.motor_forces(pose, [0, 0, m * g, 0, 0, 0]), tau_hand, atol=1e-10)
    payload = PlatformInertia.point_mass(m)
    at_rest = TT.inverse_dynamics(pose, np.zeros(6), np.zeros(6), payload, gravity=(0, 0, -g))
    np.testing.assert_allclose(at_rest, tau_hand, atol=1e-10)
    # the limb forces along the paper's lines add up to the compression along each limb
    Jx, _ = TT.jacobians(pose)
    rho = TT.limb_forces(pose, [0, 0, m * g, 0, 0, 0])
    for i in range(3):
        f = rho[2 * i] * Jx[2 * i, 3:] + rho[2 * i + 1] * Jx[2 * i + 1, 3:]
        np.testing.assert_allclose(f, m * g / (3 * h) * (B[i] - A[i]), atol=1e-10)


def test_gough_stewart_vertical_load_at_home_is_shared_equally():
    """Level home pose of the symmetric hexapod, vertical load m g at P. The design is invariant
    under the 120 deg rotation about z and under the mirror that swaps legs 2k and 2k+1, so all
    six leg forces are equal, and the vertical balance gives ``tau_i = m g l / (6 h)`` with ``l``
    the leg length and ``h`` the height of P."""
    m, g = 5.0, 9.81
    h = float(GS.home.position[2])
    d = GS.home.position + GS.platform_points - GS.base_points
    lengths = np.linalg.norm(d, axis=1)
    np.testing.assert_allclose(lengths, lengths[0])
    expected = m * g * lengths[0] / (6 * h)
    np.testing.assert_allclose(GS.motor_forces(GS.home, [0, 0, m * g, 0, 0, 0]), expected)


# -- numeric == CasADi, batches --------------------------------------------------------------------


def _symbolic_functions(model, with_constraint: bool) -> ca.Function:
    p, R, w = ca.SX.sym("p", 3), ca.SX.sym("R", 3, 3), ca.SX.sym("w", 6)
    res = resolve_wrench(model, Pose(p, R), w)
    outs = [res.motor, res.limb, res.constraint if with_constraint else ca.SX.zeros(1)]
    return ca.Function("forces", [p, R, w], outs)


@pytest.mark.parametrize(
    ("model", "make", "with_constraint"),
    [(TT, tt_pose, False), (GS, gs_pose, False), (RPS, rps_pose, True)],
    ids=["tt", "gs", "rps"],
)
def test_numeric_equals_casadi(model, make, with_constraint):
    fn = _symbolic_functions(model, with_constraint)
    rng = np.random.default_rng(7)
    for _ in range(5):
        pose = make(rng)
        w = rng.normal(size=6) * [10, 10, 10, 1, 1, 1]
        motor, limb, con = (np.asarray(x).reshape(-1) for x in fn(pose.position, pose.rotation, w))
        num = resolve_wrench(model, pose, w)
        for a, b in [(motor, num.motor), (limb, num.limb)] + (
            [(con, num.constraint)] if with_constraint else []
        ):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.abs(b).max()))
        sym_tau = model.motor_forces(pose, ca.SX(w))
        assert isinstance(sym_tau, ca.SX)
        np.testing.assert_allclose(np.asarray(ca.DM(sym_tau)).reshape(-1), num.motor, atol=1e-11)


@pytest.mark.parametrize(
    ("model", "make"), [(TT, tt_pose), (GS, gs_pose), (RPS, rps_pose)], ids=["tt", "gs", "rps"]
)
def test_batched_equals_one_by_one(model, make):
    rng = np.random.default_rng(3)
    poses = [make(rng) for _ in range(4)]
    batch = Pose(np.stack([p.position for p in poses]), np.stack([p.rotation for p in poses]))
    W = rng.normal(size=(4, 6))
    tau = model.motor_forces(batch, W)
    limb = model.limb_forces(batch, W)
    for k, pose in enumerate(poses):
        np.testing.assert_allclose(tau[k], model.motor_forces(pose, W[k]), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(limb[k], model.limb_forces(pose, W[k]), rtol=1e-12, atol=1e-12)
    # many wrenches at one pose broadcast too
    many = model.motor_forces(poses[0], W)
    np.testing.assert_allclose(many[2], model.motor_forces(poses[0], W[2]), rtol=1e-12, atol=1e-12)
    maps = force_maps(model, batch)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", maps.motor, W), tau, atol=1e-12)


# -- singularities and bad input -------------------------------------------------------------------


def _tt_forward_singular_pose() -> tuple[TsaiTahmasebi, Pose]:
    """The paper's second forward singularity: equal limbs, equilateral platform, all feet
    under the centroid (inward branches at height sqrt(L^2 - r^2)): every limb wrench is a force
    through the one point A_1 = A_2 = A_3, so no wrench with a moment about it is balanced."""
    model = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25, branches=(-1, -1, -1))
    pose = Pose(np.array([0.0, 0.0, math.sqrt(0.25**2 - 0.1**2)]), np.eye(3))
    np.testing.assert_allclose(model.inverse_kinematics(pose), 0.0, atol=1e-12)
    return model, pose


def test_forward_singularity_raises_the_typed_error():
    model, pose = _tt_forward_singular_pose()
    with pytest.raises(SingularConfigurationError) as err:
        model.motor_forces(pose, [0, 0, 10, 0, 0, 0])
    assert err.value.which == "Jx" and err.value.condition > 1e8
    assert "forward singularity" in str(err.value)
    with pytest.raises(SingularConfigurationError):
        model.inverse_dynamics(pose, np.zeros(6), np.zeros(6), PlatformInertia.point_mass(1.0))
    # a batch names the singular pose
    home = Pose(np.array([0.0, 0.0, 0.17]), np.eye(3))
    batch = Pose(np.stack([home.position, pose.position]), np.stack([home.rotation, pose.rotation]))
    with pytest.raises(SingularConfigurationError, match="pose 1 of the batch"):
        model.limb_forces(batch, np.zeros(6))


def test_gough_stewart_with_parallel_legs_is_refused():
    """Equal radii and half angles of 30 deg put each platform joint above its base joint: six
    vertical legs, which cannot balance any horizontal force."""
    model = GoughStewart.symmetric(0.2, 0.2, math.radians(30), math.radians(30), 0.25)
    with pytest.raises(SingularConfigurationError):
        model.motor_forces(model.home, [1.0, 0, 0, 0, 0, 0])


def test_condition_matches_the_velocity_maps():
    rng = np.random.default_rng(0)
    Jx, _ = TT.jacobians(tt_pose(rng))
    assert statics_condition(Jx) == pytest.approx(jacobian_condition(Jx, "Jx"), rel=1e-12)
    M = np.stack([Jx, GS.jacobians(GS.home)[0]])
    np.testing.assert_allclose(
        statics_condition(M), [jacobian_condition(m, "Jx") for m in M], rtol=1e-12
    )


def test_bad_wrenches_are_named():
    home = Pose(np.array([0.0, 0.0, 0.17]), np.eye(3))
    with pytest.raises(InvalidInputError, match="wrench"):
        TT.motor_forces(home, [1.0, 2.0, 3.0])
    with pytest.raises(InvalidInputError, match="wrench"):
        TT.motor_forces(home, [np.nan] * 6)
    batch = Pose(np.stack([home.position] * 2), np.stack([home.rotation] * 2))
    with pytest.raises(InvalidInputError, match="batch"):
        TT.motor_forces(batch, np.zeros((3, 6)))
