"""Limbs (section 3): reciprocal screws per actuated joint, J_x,i and J_q,i, counting, errors."""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from screwkin import Limb, ScrewSystem, reciprocal_product, screw
from screwkin.errors import InvalidInputError, NoReciprocalScrewError, RankDeficientError
from screwkin.joints import Prismatic, Revolute, Spherical, Universal, chain_screws
from screwkin.limb import cofactor_vector
from screwkin.screw import DELTA, screw_axis

seeds = st.integers(0, 2**32 - 1)


def unit(v):
    return np.asarray(v, dtype=float) / np.linalg.norm(v)


def rand_unit(rng):
    return unit(rng.normal(size=3))


def perp(rng, a):
    v = rng.normal(size=3)
    return unit(v - (v @ a) * a)


def random_limb_screws(rng, l):
    """l independent random joint screws (mostly revolutes, some prismatic/helical)."""
    while True:
        rows = []
        for _ in range(l):
            kind = rng.uniform()
            h = 0.0 if kind < 0.6 else (math.inf if kind < 0.8 else rng.uniform(-0.2, 0.2))
            rows.append(screw(rand_unit(rng), rng.uniform(-0.5, 0.5, 3), h))
        S = np.array(rows)
        if np.linalg.svd(S, compute_uv=False)[-1] > 1e-2:
            return S


def ups_leg(a, b):
    """U-P-S leg from base point a to platform point b (actuated P, index 2)."""
    s = unit(b - a)
    u1 = perp(np.random.default_rng(0), s)
    return chain_screws(Universal(a, u1, np.cross(s, u1)), Prismatic(s), Spherical(b))


def tsai_limb(A, B, s6):
    """The Tsai-Tahmasebi limb of section 4: P(x), P(y), S at A (x, s4, s5), R at B along s6."""
    x, y = np.eye(3)[0], np.eye(3)[1]
    s5 = unit(B - A)
    s4 = unit(np.cross(s5, x))  # s4 = s5 x s3, normalised
    return np.array(
        [
            screw(x, A, math.inf),
            screw(y, A, math.inf),
            screw(x, A),
            screw(s4, A),
            screw(s5, B),
            screw(s6, B),
        ]
    )


# ---------------------------------------------------------------- hand-derived limbs


@given(seeds)
def test_ups_leg_by_hand(seed):
    """Reciprocal to U and S is the leg line through A and B; J_x,i = [a x s, s], J_q,i = 1."""
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3) + np.array([0, 0, 2])
    s = unit(b - a)
    limb = Limb(ups_leg(a, b), actuated=(2,))
    np.testing.assert_allclose(limb.reciprocal_screws(), [np.r_[s, np.cross(a, s)]], atol=1e-12)
    Jx, Jq = limb.jacobian_rows()
    np.testing.assert_allclose(Jx, [np.r_[np.cross(a, s), s]], atol=1e-12)
    np.testing.assert_allclose(Jq, [[1.0]], atol=1e-12)
    assert limb.constraint_wrenches().shape == (0, 6)


@given(seeds)
def test_tsai_tahmasebi_limb_matches_eqs_10_to_12(seed):
    """Eqs. (9)-(12), up to the sign convention (our J_q,i diagonal is positive)."""
    rng = np.random.default_rng(seed)
    B = rng.uniform(-0.2, 0.2, 3) + np.array([0, 0, 0.3])
    A = B + 0.25 * unit(rng.normal(size=3) + np.array([0, 0, -2]))
    d = B - A
    s5 = unit(d)
    s6 = perp(rng, s5)  # the limb is perpendicular to its revolute axis
    n = np.cross(s5, s6)
    nx, ny, nz = n
    limb = Limb(tsai_limb(A, B, s6), actuated=(0, 1))
    Jx, Jq = limb.jacobian_rows()
    sr1 = np.array([nz, 0, -nx]) / math.sqrt(1 - ny**2)
    sr2 = np.array([0, nz, -ny]) / math.sqrt(1 - nx**2)
    # b - d = A (screws about the origin here)
    paper_Jx = np.array([np.r_[np.cross(A, sr1), sr1], np.r_[np.cross(A, sr2), sr2]])
    paper_Jq = np.diag([nz / math.sqrt(1 - ny**2), nz / math.sqrt(1 - nx**2)])
    sign = np.sign(np.diag(paper_Jq))
    np.testing.assert_allclose(Jx, sign[:, None] * paper_Jx, atol=1e-10)
    np.testing.assert_allclose(Jq, np.abs(paper_Jq), atol=1e-10)


def test_prs_leg_by_hand():
    """P(z) actuated, R, S at the origin (lower mobility, l = 3).

    The R-S dyad leaves the pencil of lines through the S centre c = 0 in the plane holding the R
    axis and c. With c at the origin those lines are [d; 0] and the product with the actuated
    [0; e] is d·e, so the chosen line is the projection of e on the plane, J_q = |proj|, and the
    constraint wrench is the line through c in the plane perpendicular to e.
    """
    e = unit([0.1, 0.2, 1.0])
    c = np.zeros(3)
    a_R, p_R = unit([1.0, 0.3, 0.0]), np.array([0.0, 0.0, -0.4])  # R axis through (0,0,-0.4)
    S = chain_screws(Prismatic(e), Revolute(a_R, p_R), Spherical(c))
    limb = Limb(S, actuated=(0,), length=1.0)
    n = unit(np.cross(a_R, c - p_R))
    proj = e - (e @ n) * n
    d = unit(proj)
    Jx, Jq = limb.jacobian_rows()
    np.testing.assert_allclose(limb.reciprocal_screws(), [np.r_[d, 0, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(Jx, [np.r_[0, 0, 0, d]], atol=1e-12)
    np.testing.assert_allclose(Jq, [[np.linalg.norm(proj)]], atol=1e-12)
    W = limb.constraint_wrenches()
    d_perp = unit(np.cross(n, d))
    assert W.shape == (1, 6)
    np.testing.assert_allclose(abs(W[0] @ np.r_[d_perp, 0, 0, 0]), 1.0, atol=1e-12)


def test_upu_leg_prefers_the_line_along_the_leg():
    """U-P-U (translational arrangement): the reciprocal 2-system of the four revolutes holds the
    leg line and a couple; the zero-pitch choice is the leg line (pitch 0, through both centres).
    """
    a, b = np.array([0.3, 0.0, 0.0]), np.array([0.1, 0.2, 0.5])
    s = unit(b - a)
    u1, u2 = unit([0, 0, 1.0]), unit([1.0, 1.0, 0.0])
    S = chain_screws(Universal(a, u1, u2), Prismatic(s), Universal(b, u2, u1))
    limb = Limb(S, actuated=(2,))
    r = limb.reciprocal_screws()[0]
    np.testing.assert_allclose(r, np.r_[s, np.cross(a, s)], atol=1e-12)
    plain = Limb(S, actuated=(2,), prefer_lines=False).reciprocal_screws()[0]
    assert abs(screw_axis(plain).pitch) > 1e-6  # the max-product screw is not a line here
    for lb in (limb, Limb(S, actuated=(2,), prefer_lines=False)):
        check_eq6(lb, np.random.default_rng(1))
    # the constraint wrench is the couple normal to both universal joints' axes
    W = limb.constraint_wrenches()
    assert W.shape == (1, 6)
    assert abs(W[0] @ np.r_[0, 0, 0, unit(np.cross(u1, u2))]) == pytest.approx(1.0, abs=1e-12)


# ---------------------------------------------------------------- eq. (6) on random limbs


def check_eq6(limb, rng):
    """J_x,i xdot = J_q,i qdot_act for xdot = sum_k qdot_k $_k (eq. 5), any joint rates."""
    S = limb.screws
    qdot = rng.normal(size=S.shape[0])
    xdot = qdot @ S
    Jx, Jq = limb.jacobian_rows()
    np.testing.assert_allclose(Jx @ xdot, Jq @ qdot[list(limb.actuated)], atol=1e-10)
    # J_q,i diagonal with a positive diagonal; the rows are reciprocal to all other joints
    assert np.all(np.diag(Jq) > 0)
    np.testing.assert_array_equal(Jq, np.diag(np.diag(Jq)))
    R = limb.reciprocal_screws()
    for i, j in enumerate(limb.actuated):
        for k in range(S.shape[0]):
            prod = reciprocal_product(R[i], S[k])
            if k == j:
                assert prod == pytest.approx(Jq[i, i], abs=1e-12)
            else:
                assert abs(prod) < 1e-10
        ax = screw_axis(R[i])
        assert ax.intensity == pytest.approx(1.0, abs=1e-12)


@given(seeds, st.integers(1, 6), st.data())
def test_eq6_on_random_limbs(seed, l, data):
    rng = np.random.default_rng(seed)
    S = random_limb_screws(rng, l)
    g = data.draw(st.integers(1, l))
    act = tuple(rng.choice(l, size=g, replace=False).tolist())
    check_eq6(Limb(S, act), rng)


@given(seeds, st.integers(1, 6), st.data())
def test_section3_counting(seed, l, data):
    """l joints -> (6 - l)-system reciprocal to all; k unactuated -> (6 - k)-system containing it;
    any screw of the (6 - k)-system outside the (6 - l)-system gives a valid (non-diagonal) row."""
    rng = np.random.default_rng(seed)
    S = random_limb_screws(rng, l)
    g = data.draw(st.integers(1, l))
    act = tuple(sorted(rng.choice(l, size=g, replace=False).tolist()))
    limb = Limb(S, act)
    k = l - g
    W = limb.constraint_wrenches()
    assert W.shape == (6 - l, 6)
    Rk = limb.unactuated_reciprocal()
    assert Rk.rank == 6 - k
    assert Rk.contains_system(ScrewSystem(W)) if len(W) else True
    r = Rk.basis @ rng.normal(size=Rk.rank)
    qdot = rng.normal(size=l)
    xdot = qdot @ S
    row = np.r_[r[3:], r[:3]]
    assert row @ xdot == pytest.approx(sum(r @ DELTA @ S[j] * qdot[j] for j in act), abs=1e-10)


def test_cofactor_vector_is_the_null_vector():
    rng = np.random.default_rng(4)
    S = random_limb_screws(rng, 5)
    M = S @ DELTA
    x = cofactor_vector(M)
    np.testing.assert_allclose(M @ x, 0, atol=1e-12)
    _, _, Vt = np.linalg.svd(M)
    np.testing.assert_allclose(abs(unit(x) @ Vt[-1]), 1.0, atol=1e-12)
    np.testing.assert_allclose(cofactor_vector(np.vstack([M[:4], M[0]])), 0, atol=1e-12)
    with pytest.raises(InvalidInputError):
        cofactor_vector(np.zeros((4, 6)))


# ---------------------------------------------------------------- symbolic path


def _symbolic_rows(l, act, length=None, S_num=None):
    X = ca.SX.sym("X", l, 6)
    limb = Limb(X, act, length=length)
    Jx, Jq = limb.jacobian_rows()
    return ca.Function("rows", [X], [Jx, Jq, limb.reciprocal_screws()])


@functools.cache
def _all_actuated_six():
    """One CasADi function for a six-joint limb with every joint actuated.

    The screw chosen for joint j depends only on the other five joints, not on which of them are
    actuated, so its rows serve every actuated subset (built once: symbolic 5x5 determinants).
    """
    return _symbolic_rows(6, tuple(range(6)))


@given(seeds, st.data())
def test_symbolic_cofactor_agrees_with_svd_six_joints(seed, data):
    rng = np.random.default_rng(seed)
    S = random_limb_screws(rng, 6)
    g = data.draw(st.integers(1, 6))
    act = list(rng.choice(6, size=g, replace=False))
    Jx_s, Jq_s, R_s = (m.full() for m in _all_actuated_six()(S))
    limb = Limb(S, act)
    Jx, Jq = limb.jacobian_rows()
    np.testing.assert_allclose(Jx_s[act], Jx, atol=1e-12)
    np.testing.assert_allclose(Jq_s[np.ix_(act, act)], Jq, atol=1e-12)
    np.testing.assert_allclose(R_s[act], limb.reciprocal_screws(), atol=1e-12)


@given(seeds, st.integers(1, 5), st.data())
def test_symbolic_projection_agrees_lower_mobility(seed, l, data):
    rng = np.random.default_rng(seed)
    S = random_limb_screws(rng, l)
    g = data.draw(st.integers(1, l))
    act = tuple(rng.choice(l, size=g, replace=False).tolist())
    f = _symbolic_rows(l, act, length=0.7)
    Jx_s, Jq_s, _ = f(S)
    Jx, Jq = Limb(S, act, length=0.7, prefer_lines=False).jacobian_rows()
    np.testing.assert_allclose(Jx_s.full(), Jx, atol=1e-12)
    np.testing.assert_allclose(Jq_s.full(), Jq, atol=1e-12)


def test_symbolic_tsai_limb_and_mixed_list():
    A = np.array([0.2, -0.1, 0.0])
    B = np.array([0.15, 0.05, 0.22])
    s6 = unit(np.cross(B - A, [0.3, 1.0, 0.2]))
    S = tsai_limb(A, B, s6)
    X = [ca.SX.sym(f"s{k}", 6) for k in range(4)]
    limb = Limb([*X, S[4], S[5]], (0, 1))  # four symbolic, two numeric rows
    f = ca.Function("f", X, list(limb.jacobian_rows()))
    Jx_s, Jq_s = f(*S[:4])
    Jx, Jq = Limb(S, (0, 1)).jacobian_rows()
    np.testing.assert_allclose(Jx_s.full(), Jx, atol=1e-12)
    np.testing.assert_allclose(Jq_s.full(), Jq, atol=1e-12)
    assert limb.constraint_wrenches().shape == (0, 6)


def test_symbolic_constraint_wrench_five_joints():
    rng = np.random.default_rng(7)
    S = random_limb_screws(rng, 5)
    X = ca.SX.sym("X", 5, 6)
    f = ca.Function("f", [X], [Limb(X, (0,)).constraint_wrenches()])
    w = f(S).full().ravel()
    w_num = Limb(S, (0,)).constraint_wrenches()[0]
    np.testing.assert_allclose(abs(w @ DELTA @ w_num) + abs(w @ w_num) > 0, True)
    np.testing.assert_allclose(S @ DELTA @ w, 0, atol=1e-12)
    assert ScrewSystem(w_num).contains(w)
    with pytest.raises(InvalidInputError, match="5 or 6"):
        Limb(ca.SX.sym("Y", 3, 6), (0,)).constraint_wrenches()


# ---------------------------------------------------------------- singular and bad limbs


def test_actuated_joint_in_span_of_others():
    rng = np.random.default_rng(2)
    S = random_limb_screws(rng, 5)
    S6 = np.vstack([S, S[0] + 2 * S[3]])  # joint 5 is a combination of joints 0 and 3
    with pytest.raises(NoReciprocalScrewError) as info:
        Limb(S6, (5,)).jacobian_rows()
    assert info.value.joint == 5
    assert "span" in str(info.value)


def test_tsai_limb_inverse_singularity():
    """n_z = 0 (limb plane vertical): no screw separates the x motor from the rest."""
    A, B = np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.1, 0.2])
    n = np.array([1.0, 0.0, 0.0])  # horizontal normal of the limb's plane H
    s6 = np.cross(n, unit(B - A))  # so that s5 x s6 = n
    with pytest.raises(NoReciprocalScrewError):
        Limb(tsai_limb(A, B, s6), (0, 1)).jacobian_rows()


def test_passive_dependency_is_rank_deficient():
    rng = np.random.default_rng(5)
    S = random_limb_screws(rng, 4)
    S5 = np.vstack([S, S[1] - S[2]])  # passive joint 4 depends on passive joints 1 and 2
    with pytest.raises(RankDeficientError) as info:
        Limb(S5, (0,)).reciprocal_screws()
    assert info.value.rank == 4 and info.value.expected == 5
    assert Limb(S5, (0,)).constraint_wrenches().shape == (2, 6)


@pytest.mark.parametrize(
    ("screws", "actuated", "match"),
    [
        (np.zeros((3, 5)), (0,), r"\(l, 6\)"),
        (np.full((2, 6), np.nan), (0,), "NaN"),
        (np.vstack([np.eye(6)[:2], np.zeros(6)]), (0,), "zero"),
        (np.zeros((0, 6)), (0,), "1 to 6"),
        (np.vstack([np.eye(6), np.eye(6)[:1]]), (0,), "1 to 6"),
        (np.eye(6), (), "at least one"),
        (np.eye(6), (0, 0), "repeated"),
        (np.eye(6), (6,), "out of range"),
        (np.eye(6), ("a",), "indices"),
        ("abc", (0,), "numbers"),
    ],
)
def test_bad_limb_input(screws, actuated, match):
    with pytest.raises(InvalidInputError, match=match):
        Limb(screws, actuated)


def test_numeric_only_methods_refuse_symbols():
    limb = Limb(ca.SX.sym("X", 6, 6), (0,))
    with pytest.raises(InvalidInputError, match="numeric"):
        limb.rank  # noqa: B018
    assert "symbolic" in repr(limb)


def test_infinite_pitch_reciprocal_screw_both_paths():
    """R(z) actuated, then R(x), R(y) at a, P(z), R(x), R(y) at b: the only screw reciprocal to
    the five passive joints is the couple [0; z] (by hand), so J_x,i = [0, 0, 1, 0, 0, 0] and
    J_q,i = z·z = 1; it is normalised by its moment."""
    a, b = np.array([0.2, 0.1, 0.0]), np.array([-0.1, 0.3, 0.4])
    x, y, z = np.eye(3)
    S = np.array(
        [
            screw(z, [0.5, 0.0, 0.0]),
            screw(x, a),
            screw(y, a),
            screw(z, a, math.inf),
            screw(x, b),
            screw(y, b),
        ]
    )
    limb = Limb(S, (0,))
    np.testing.assert_allclose(limb.reciprocal_screws(), [[0, 0, 0, 0, 0, 1]], atol=1e-12)
    Jx, Jq = limb.jacobian_rows()
    np.testing.assert_allclose(Jx, [[0, 0, 1, 0, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(Jq, [[1.0]], atol=1e-12)
    X = ca.SX.sym("X", 6, 6)
    f = ca.Function("f", [X], list(Limb(X, (0,)).jacobian_rows()))
    Jx_s, Jq_s = f(S)
    np.testing.assert_allclose(Jx_s.full(), Jx, atol=1e-12)
    np.testing.assert_allclose(Jq_s.full(), Jq, atol=1e-12)


# ---------------------------------------------------------------- review fixes


@pytest.mark.parametrize("tol", [-1.0, 0.0, math.nan, math.inf, "x", [1e-8, 1e-8]])
def test_bad_tol_is_rejected_at_construction(tol):
    with pytest.raises(InvalidInputError, match="tol") as info:
        Limb(np.eye(6), (0,), tol=tol)
    assert info.value.name == "tol"


def test_normalised_reciprocal_has_unit_intensity_by_the_shared_rule():
    from screwkin.limb import normalise_reciprocal
    from screwkin.screw import intensity

    s_j = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    x = ca.SX.sym("x", 6)
    f = ca.Function("n", [x], [normalise_reciprocal(x, s_j)])
    for r in ([1e-10, 0, 0, 0, 1, 0], [0, 0, 0, 0, 2, 0], [0.5, 0, 0, 0.3, 1, 0.2]):
        out = normalise_reciprocal(np.array(r, dtype=float), s_j)
        assert intensity(out) == pytest.approx(1.0, rel=1e-14)
        assert reciprocal_product(out, s_j) > 0
        np.testing.assert_allclose(f(r).full().ravel(), out, rtol=1e-14)


@given(st.integers(0, 2**32 - 1), st.integers(1, 6))
def test_constraint_wrenches_and_reciprocal_screws_have_unit_intensity(seed, l):
    from screwkin.screw import intensity

    rng = np.random.default_rng(seed)
    limb = Limb(random_limb_screws(rng, l), (0,))
    np.testing.assert_allclose(intensity(limb.reciprocal_screws()), 1.0, rtol=1e-12)
    C = limb.constraint_wrenches()
    np.testing.assert_allclose(intensity(C), np.ones(C.shape[0]), rtol=1e-12)
