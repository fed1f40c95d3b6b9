"""Assembly of J_x, J_q (eq. 7) and the velocity maps, against finite differences of loop closures.

Two mechanisms are built inline from screws (no robot model is used):

* a Gough-Stewart-like 6-UPS: leg lengths ``|p + R b_i - a_i|``;
* a Tsai-Tahmasebi-like 3-(PP)SR: each foot A_i slides on the plane z = 0, a limb of length
  ``L`` joins A_i to B_i with the limb perpendicular to the revolute axis s6_i at B_i. The foot is
  found from the loop closure (intersection of the plane z = 0, the plane through B_i normal to
  s6_i, and the sphere |A - B_i| = L) with a fixed branch.

In both, ``qdot = J_q^-1 J_x xdot`` must equal the central difference of the motor coordinates
along ``pose.integrate(xdot, +-h)``.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from screwkin import Limb, Pose, motor_rates, parallel_jacobians, platform_twist, screw
from screwkin.errors import InvalidInputError, SingularConfigurationError
from screwkin.jacobian import (
    MAX_CONDITION,
    ParallelJacobians,
    assemble,
    constraint_matrix,
    jacobian_condition,
)
from screwkin.joints import Prismatic, Revolute, Spherical, Universal, chain_screws

seeds = st.integers(0, 2**32 - 1)
H = 1e-6


def unit(v):
    return np.asarray(v, dtype=float) / np.linalg.norm(v)


def random_pose(rng, height=0.5, tilt=0.3):
    return Pose.from_rotvec(
        rng.uniform(-0.05, 0.05, 3) + np.array([0, 0, height]), rng.uniform(-tilt, tilt, 3)
    )


# ---------------------------------------------------------------- 6-UPS


ANG_A = np.deg2rad([0, 60, 120, 180, 240, 300]) + np.deg2rad([-10, 10] * 3)
ANG_B = np.deg2rad([0, 60, 120, 180, 240, 300]) + np.deg2rad([-50, 50] * 3)
BASE = np.c_[0.3 * np.cos(ANG_A), 0.3 * np.sin(ANG_A), np.zeros(6)]
PLAT = np.c_[0.15 * np.cos(ANG_B), 0.15 * np.sin(ANG_B), np.zeros(6)]
PLAT = np.roll(PLAT, 1, axis=0)


def ups_lengths(pose):
    return np.linalg.norm(pose.apply(PLAT) - BASE, axis=1)


def ups_limbs(pose):
    """Joint screws of the six U-P-S legs about the platform's reference point P."""
    limbs = []
    for a, b_local in zip(BASE, PLAT, strict=True):
        b = pose.apply(b_local)
        s = unit(b - a)
        u1 = unit(np.cross(s, [0, 0, 1.0]))
        a_P, b_P = a - pose.position, b - pose.position
        S = chain_screws(Universal(a_P, u1, np.cross(s, u1)), Prismatic(s), Spherical(b_P))
        limbs.append(Limb(S, (2,)))
    return limbs


@given(seeds)
def test_6ups_motor_rates_match_finite_differences(seed):
    rng = np.random.default_rng(seed)
    pose = random_pose(rng)
    xdot = rng.normal(size=6)
    Jx, Jq = parallel_jacobians(ups_limbs(pose))
    assert Jx.shape == (6, 6) and Jq.shape == (6, 6)
    fd = (ups_lengths(pose.integrate(xdot, H)) - ups_lengths(pose.integrate(xdot, -H))) / (2 * H)
    np.testing.assert_allclose(motor_rates(Jx, Jq, xdot), fd, atol=1e-7)
    # and back: the forward map recovers the twist
    np.testing.assert_allclose(platform_twist(Jx, Jq, fd), xdot, atol=1e-6)


# ---------------------------------------------------------------- 3-(PP)SR, section 4


TT_B = np.array([[0.1 * math.cos(t), 0.1 * math.sin(t), 0.0] for t in np.deg2rad([90, 210, 330])])
TT_S6 = np.array([unit([-math.sin(t), math.cos(t), 0.0]) for t in np.deg2rad([90, 210, 330])])
TT_L = 0.25


def tt_feet(pose, branch=1.0):
    """Loop closure: the foot A_i of each limb on z = 0 (fixed branch)."""
    feet = []
    for b_local, s_local in zip(TT_B, TT_S6, strict=True):
        B = pose.apply(b_local)
        s6 = pose.rotation @ s_local
        # line = {z = 0} ∩ {(A - B)·s6 = 0}; point on it closest to B, then along it
        u = unit(np.cross([0, 0, 1.0], s6))
        A0 = np.linalg.lstsq(np.array([[0, 0, 1.0], s6]), np.array([0.0, s6 @ B]), rcond=None)[0]
        A0 = A0 + ((B - A0) @ u) * u
        half = math.sqrt(TT_L**2 - np.linalg.norm(B - A0) ** 2)
        outward = pose.rotation @ unit(b_local)
        sgn = branch * (1.0 if u @ outward >= 0 else -1.0)
        feet.append(A0 + sgn * half * u)
    return np.array(feet)


def tt_limbs(pose):
    limbs = []
    for A, b_local, s_local in zip(tt_feet(pose), TT_B, TT_S6, strict=True):
        B = pose.apply(b_local) - pose.position
        A = A - pose.position
        s6 = pose.rotation @ s_local
        S = chain_screws(
            Prismatic([1, 0, 0]),
            Prismatic([0, 1, 0]),
            Spherical(A),
            Revolute(s6, B),
        )
        limbs.append(Limb(S, (0, 1)))
    return limbs


@given(seeds)
def test_tsai_like_motor_rates_match_finite_differences(seed):
    rng = np.random.default_rng(seed)
    pose = random_pose(rng, height=0.18, tilt=0.15)  # reachable with limbs of 0.25 m
    xdot = rng.normal(size=6)
    Jx, Jq = parallel_jacobians(tt_limbs(pose))
    q = lambda P: tt_feet(P)[:, :2].ravel()  # noqa: E731
    fd = (q(pose.integrate(xdot, H)) - q(pose.integrate(xdot, -H))) / (2 * H)
    np.testing.assert_allclose(motor_rates(Jx, Jq, xdot), fd, atol=1e-6)
    # J_q is diagonal (each reciprocal screw misses the other motor of its limb)
    np.testing.assert_array_equal(Jq, np.diag(np.diag(Jq)))


# ---------------------------------------------------------------- assembly


def test_block_structure_and_assemble():
    rng = np.random.default_rng(0)
    pose = random_pose(rng, 0.18, 0.15)
    limbs = tt_limbs(pose)
    Jx, Jq = parallel_jacobians(limbs)
    for i, lb in enumerate(limbs):
        Jx_i, Jq_i = lb.jacobian_rows()
        np.testing.assert_array_equal(Jx[2 * i : 2 * i + 2], Jx_i)
        np.testing.assert_array_equal(Jq[2 * i : 2 * i + 2, 2 * i : 2 * i + 2], Jq_i)
    off = Jq.copy()
    for i in range(3):
        off[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = 0
    np.testing.assert_array_equal(off, 0)
    pj = assemble(limbs)
    assert isinstance(pj, ParallelJacobians)
    assert pj.constraints.shape == (0, 6)
    assert pj.rows_of_limb == (slice(0, 2), slice(2, 4), slice(4, 6))


def test_symbolic_parallel_jacobians_agree():
    rng = np.random.default_rng(1)
    pose = random_pose(rng, 0.18, 0.15)
    limbs = tt_limbs(pose)
    X = [ca.SX.sym(f"X{i}", 6, 6) for i in range(3)]
    Jx_s, Jq_s = parallel_jacobians([Limb(x, (0, 1)) for x in X])
    tw = ca.SX.sym("tw", 6)
    f = ca.Function("f", [*X, tw], [Jx_s, Jq_s, motor_rates(Jx_s, Jq_s, tw)])
    xdot = rng.normal(size=6)
    Jx_n, Jq_n, qd = f(*[lb.screws for lb in limbs], xdot)
    Jx, Jq = parallel_jacobians(limbs)
    np.testing.assert_allclose(Jx_n.full(), Jx, atol=1e-12)
    np.testing.assert_allclose(Jq_n.full(), Jq, atol=1e-12)
    np.testing.assert_allclose(qd.full().ravel(), motor_rates(Jx, Jq, xdot), atol=1e-12)
    g = ca.Function("g", [*X, tw], [platform_twist(Jx_s, Jq_s, tw)])
    np.testing.assert_allclose(g(*[lb.screws for lb in limbs], qd).full().ravel(), xdot, atol=1e-10)


def test_lower_mobility_constraints_annihilate_feasible_twists():
    """3-PRS-like: each limb P(z)-R-S; every twist the limbs allow satisfies W xdot = 0."""
    rng = np.random.default_rng(3)
    limbs, S_all = [], []
    for t in np.deg2rad([90, 210, 330]):
        a = np.array([0.3 * math.cos(t), 0.3 * math.sin(t), 0.0])
        tangent = np.array([-math.sin(t), math.cos(t), 0.0])
        c = np.array([0.1 * math.cos(t), 0.1 * math.sin(t), 0.3])
        S = chain_screws(
            Prismatic([0, 0, 1]), Revolute(tangent, a + np.array([0, 0, 0.1])), Spherical(c)
        )
        limbs.append(Limb(S, (0,)))
        S_all.append(S)
    W = constraint_matrix(limbs)
    assert W.shape == (3, 6)
    for i, S in enumerate(S_all):  # any joint rates of limb i give a twist its constraint allows
        xdot = rng.normal(size=5) @ S
        assert abs(W[i] @ xdot) < 1e-12
    pj = assemble(limbs)
    np.testing.assert_allclose(pj.constraints[:, [3, 4, 5, 0, 1, 2]], W)


# ---------------------------------------------------------------- refusing to invert


def test_singular_matrices_are_refused():
    Jx, Jq = np.eye(6), np.diag([1, 1, 1, 1, 1, 0.0])
    with pytest.raises(SingularConfigurationError) as info:
        motor_rates(Jx, Jq, np.ones(6))
    assert info.value.which == "Jq" and math.isinf(info.value.condition)
    Jx_bad = np.eye(6)
    Jx_bad[5] = Jx_bad[4]
    with pytest.raises(SingularConfigurationError, match="Jx"):
        platform_twist(Jx_bad, np.eye(6), np.ones(6))
    # a threshold the caller sets
    Jq_ill = np.diag([1, 1, 1, 1, 1, 1e-5])
    motor_rates(Jx, Jq_ill, np.ones(6))
    with pytest.raises(SingularConfigurationError):
        motor_rates(Jx, Jq_ill, np.ones(6), max_condition=1e4)
    assert MAX_CONDITION == 1e8


def test_jx_condition_is_unit_free():
    """Scaling lengths (m -> mm) multiplies J_x's moment columns; the condition is unchanged."""
    rng = np.random.default_rng(2)
    Jx, _ = parallel_jacobians(ups_limbs(random_pose(rng)))
    Jmm = Jx.copy()
    Jmm[:, :3] *= 1000
    assert jacobian_condition(Jmm, "Jx") == pytest.approx(jacobian_condition(Jx, "Jx"), rel=1e-9)
    assert math.isinf(jacobian_condition(np.zeros((2, 3))))


def test_velocity_map_bad_input():
    with pytest.raises(InvalidInputError):
        motor_rates(np.eye(6), np.eye(6), np.ones(5))
    with pytest.raises(InvalidInputError):
        motor_rates(np.eye(6), np.ones((6, 5)), np.ones(6))
    with pytest.raises(InvalidInputError):
        platform_twist(np.eye(6), np.eye(6), [np.nan] * 6)
    with pytest.raises(InvalidInputError, match="Limb"):
        parallel_jacobians([np.eye(6)])
    with pytest.raises(InvalidInputError, match="at least one"):
        parallel_jacobians([])


def test_batched_motor_rates():
    rng = np.random.default_rng(5)
    Jx, Jq = parallel_jacobians(ups_limbs(random_pose(rng)))
    X = rng.normal(size=(4, 6))
    np.testing.assert_allclose(
        motor_rates(Jx, Jq, X), [motor_rates(Jx, Jq, x) for x in X], atol=1e-12
    )
    _ = screw  # screws are built through the joints above


# ---------------------------------------------------------------- review fixes


def test_velocity_maps_validate_jx_and_name_it():
    rng = np.random.default_rng(9)
    Jx, Jq = parallel_jacobians(ups_limbs(random_pose(rng)))
    bad_nan = Jx.copy()
    bad_nan[2, 4] = np.nan
    for bad, match in [(Jx[:, :5], "Jx: expected"), (bad_nan, "Jx: contains NaN"), ("x", "Jx")]:
        with pytest.raises(InvalidInputError, match=match) as info:
            motor_rates(bad, Jq, np.ones(6))
        assert info.value.name == "Jx"
    with pytest.raises(InvalidInputError, match="Jq") as info:
        motor_rates(Jx[:5], Jq, np.ones(6))  # 5 rows of Jx but a 6 x 6 Jq
    assert info.value.name == "Jq"
    bad_jq = Jq.copy()
    bad_jq[0, 0] = np.inf
    with pytest.raises(InvalidInputError, match="Jq: contains NaN"):
        motor_rates(Jx, bad_jq, np.ones(6))
    for bad, match in [(np.eye(3), "Jx: expected a \\(6, 6\\)"), (bad_nan, "Jx: contains NaN")]:
        with pytest.raises(InvalidInputError, match=match):
            platform_twist(bad, np.eye(bad.shape[0]), np.ones(bad.shape[0]))
    with pytest.raises(InvalidInputError, match="Jq"):
        platform_twist(Jx, np.eye(3), np.ones(3))
    # a (6, m) Jq with zero constraint rows is the documented lower-mobility use
    tw = platform_twist(Jx, np.vstack([np.eye(3), np.zeros((3, 3))]), np.ones(3))
    np.testing.assert_allclose(Jx @ tw, [1, 1, 1, 0, 0, 0], atol=1e-12)


def test_jacobian_condition_rejects_nan_instead_of_raising_linalg_errors():
    for which in ("Jq", "Jx"):
        with pytest.raises(InvalidInputError, match=f"{which}: contains NaN"):
            jacobian_condition(np.full((6, 6), np.nan), which)


def test_swap_halves_has_one_public_home():
    import screwkin.jacobian as jac
    from screwkin.screw import swap_halves

    assert "swap_halves" not in jac.__all__
    W = np.arange(12.0).reshape(2, 6)
    np.testing.assert_array_equal(swap_halves(W), W[:, [3, 4, 5, 0, 1, 2]])


def test_symbolic_constraint_matrix_of_one_wrench_is_a_row():
    """One five-joint limb has one constraint wrench: 1 x 6 rows, as in the numeric path."""
    rng = np.random.default_rng(4)
    S = np.array([screw(rng.normal(size=3), rng.normal(size=3), 0.1 * k) for k in range(5)])
    X = ca.SX.sym("X", 5, 6)
    sym = constraint_matrix([Limb(X, (0,))])
    assert sym.shape == (1, 6)
    got = ca.Function("W", [X], [sym])(S).full()
    num = constraint_matrix([Limb(S, (0,))])
    assert num.shape == (1, 6)
    np.testing.assert_allclose(np.abs(got @ num.T), num @ num.T, rtol=1e-10)  # same row, +-
