"""Screw systems: rank, basis, span, intersection, reciprocal, lower-dimensional motion spaces."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from screwkin import ScrewSystem, screw
from screwkin.errors import InvalidInputError
from screwkin.screw import DELTA
from screwkin.systems import MotionSpace, characteristic_length

seeds = st.integers(0, 2**32 - 1)


def random_screws(rng, k, scale=1.0):
    """k independent random unit screws, axes within ``scale`` metres of the origin.

    Pitches are mixed (zero, infinite, finite); draws are repeated until the rows are
    independent (at most three infinite-pitch screws can be).
    """
    while True:
        out = []
        for _ in range(k):
            d = rng.normal(size=3)
            p = scale * rng.uniform(-1, 1, size=3)
            h = rng.choice([0.0, math.inf, scale * rng.uniform(-1, 1)])
            out.append(screw(d, p, h))
        S = np.array(out).reshape(-1, 6)
        if k == 0 or np.linalg.svd(S, compute_uv=False)[-1] > 1e-3:
            return S


def dependent_system(rng, rank, k, scale=1.0):
    """k screws of exact rank ``rank`` (random combinations of ``rank`` random screws)."""
    base = random_screws(rng, rank, scale)
    if rank == 0:
        return np.zeros((k, 6))
    return rng.normal(size=(k, rank)) @ base


def scaled(B, L):
    return B * np.concatenate([np.ones(3), np.full(3, 1 / L)])[:, None]


@given(seeds, st.integers(0, 6), st.integers(0, 3))
def test_rank_basis_and_reciprocal(seed, rank, extra):
    rng = np.random.default_rng(seed)
    S = dependent_system(rng, rank, rank + extra)
    sys = ScrewSystem(S)
    assert sys.rank == rank
    assert sys.basis.shape == (6, rank)
    Q = scaled(sys.basis, sys.length)
    np.testing.assert_allclose(Q.T @ Q, np.eye(rank), atol=1e-12)
    R = sys.reciprocal()
    assert R.rank == 6 - rank
    # every screw of the reciprocal system is reciprocal to every given screw
    prod = R.basis.T @ DELTA @ S.T
    assert np.all(np.abs(prod) <= 1e-10 * (1 + np.abs(S).max(initial=0.0)))
    assert R.reciprocal() == sys
    assert R.reciprocal().same_as(sys)
    # the given screws are contained; every combination too
    assert sys.contains(S) if rank else True
    if rank:
        assert sys.contains(rng.normal(size=rank + extra) @ S)


@given(seeds, st.integers(1, 5))
def test_contains_converse(seed, rank):
    rng = np.random.default_rng(seed)
    sys = ScrewSystem(random_screws(rng, rank))
    # a screw with a component out of the span is not contained
    R = sys.reciprocal()
    Q = scaled(sys.basis, sys.length)
    n = scaled(R.basis, R.length)[:, 0]
    n_perp = n - Q @ (Q.T @ n)  # orthogonal (scaled) complement direction
    out = n_perp * np.concatenate([np.ones(3), np.full(3, sys.length)])
    assert not sys.contains(out)
    assert not sys.contains(sys.basis[:, 0] + 1e-3 * out / np.linalg.norm(out))
    assert sys.contains(sys.basis[:, 0] + 1e-13 * out / np.linalg.norm(out))


@given(seeds, st.integers(0, 4), st.integers(0, 3), st.integers(0, 3))
def test_span_and_intersection(seed, common, a_only, b_only):
    rng = np.random.default_rng(seed)
    C = random_screws(rng, common)
    A_extra = random_screws(rng, a_only)
    B_extra = random_screws(rng, b_only)
    A = ScrewSystem(np.vstack([C, A_extra]))
    B = ScrewSystem(np.vstack([C, B_extra]))
    stacked = np.vstack([C, A_extra, B_extra])
    expected_span = np.linalg.matrix_rank(stacked, tol=1e-9)
    U = A.span(B)
    assert U.rank == expected_span
    I = A.intersection(B)
    assert I.rank == A.rank + B.rank - U.rank  # Grassmann's formula
    assert A.contains_system(I) and B.contains_system(I)
    if common:
        assert I.contains(C)
    assert U.contains_system(A) and U.contains_system(B)
    # duality: (A ∩ B)^r = A^r + B^r
    assert I.reciprocal() == A.reciprocal().span(B.reciprocal())


@given(seeds, st.integers(1, 5), st.sampled_from([1e-3, 1.0, 1e3]))
def test_units_do_not_change_the_answer(seed, rank, k):
    """Metres vs millimetres: moments scale by k; rank and reciprocity are unchanged."""
    rng = np.random.default_rng(seed)
    S = random_screws(rng, rank, scale=2.0)
    D = np.concatenate([np.ones(3), np.full(3, k)])
    sys1, sysk = ScrewSystem(S), ScrewSystem(S * D)
    assert sysk.rank == sys1.rank
    if sys1.length != 1.0:  # 1.0 is the fallback when no axis carries a length
        assert sysk.length == pytest.approx(k * sys1.length)
    Rk = sysk.reciprocal()
    # the reciprocal of the rescaled system is the rescaled reciprocal
    assert Rk == ScrewSystem((sys1.reciprocal().basis.T) * D)


def test_intensities_do_not_matter():
    S = np.array([screw([1, 0, 0], [0, 1, 0]), screw([0, 1, 0], [0, 0, 1])])
    sys = ScrewSystem(np.vstack([1e-7 * S[0], 1e7 * S[1], 1e-7 * S[0] + 1e7 * S[1]]))
    assert sys.rank == 2


def test_rank_tolerance_is_relative():
    a, b = screw([1, 0, 0], [0, 0, 0]), screw([0, 1, 0], [0, 0, 0])
    assert ScrewSystem([a, b, a + 1e-12 * b]).rank == 2
    assert ScrewSystem([a, b, a + 1e-12 * b], tol=1e-14).rank == 2
    near = a + 1e-6 * screw([0, 0, 1], [0, 1, 0])
    assert ScrewSystem([a, near]).rank == 2


def test_characteristic_length():
    assert characteristic_length([screw([1, 0, 0], [0, 3, 0])]) == pytest.approx(3.0)
    assert characteristic_length([[0, 0, 0, 1, 0, 0]]) == 1.0
    assert characteristic_length([screw([1, 0, 0], [0, 0, 0])]) == 1.0
    assert characteristic_length([screw([0, 0, 1], [0, 0, 0], 0.5)]) == pytest.approx(0.5)


def test_empty_and_full_systems():
    E = ScrewSystem(np.zeros((0, 6)))
    assert E.rank == 0 and E.reciprocal().rank == 6
    F = ScrewSystem(np.eye(6))
    assert F.rank == 6 and F.reciprocal().rank == 0
    assert E.reciprocal() == F and F.reciprocal() == E
    assert ScrewSystem([]).rank == 0
    assert ScrewSystem(np.zeros(6)).rank == 0  # the zero screw spans nothing


# ---------------------------------------------------------------- motion spaces (section 3)


def test_planar_space_revolute_and_prismatic():
    P = MotionSpace.planar()
    assert P.dimension == 3
    p = np.array([0.4, -0.2, 0.0])
    R = ScrewSystem([screw([0, 0, 1], p)], space=P)
    rec = R.reciprocal()
    assert rec.rank == 2 and rec.dimension == 3
    # planar forces through p: [f; p x f] with f in the plane
    for f in ([1, 0, 0], [0, 1, 0], [1, 2, 0]):
        assert rec.contains(screw(f, p))
    assert not rec.contains(screw([1, 0, 0], p + np.array([0, 0.1, 0])))
    assert rec.reciprocal() == R
    # planar prismatic along x: forces perpendicular to x anywhere, and the normal couple
    T = ScrewSystem([screw([1, 0, 0], [0, 0, 0], math.inf)], space=P).reciprocal()
    assert T.rank == 2
    assert T.contains(screw([0, 1, 0], [3, 0, 0])) and T.contains([0, 0, 0, 0, 0, 1])
    assert not T.contains(screw([1, 0, 0], [0, 0, 0]))


@given(seeds, st.integers(0, 3))
def test_planar_counting(seed, l):
    """l independent planar twists -> a (3 - l)-system of planar wrenches, and back."""
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(l):
        p = np.append(rng.uniform(-1, 1, 2), 0.0)
        rows.append(
            screw([0, 0, 1], p)
            if rng.uniform() < 0.7
            else screw(np.append(rng.normal(size=2), 0), p, math.inf)
        )
    sys = ScrewSystem(np.array(rows).reshape(-1, 6), space=MotionSpace.planar())
    assert sys.rank == l
    rec = sys.reciprocal()
    assert rec.rank == 3 - l
    # reciprocal wrenches are planar wrenches [fx, fy, 0, 0, 0, mz]
    if rec.rank:
        np.testing.assert_allclose(rec.basis[[2, 3, 4]], 0, atol=1e-12)
        assert np.all(np.abs(rec.basis.T @ DELTA @ np.array(rows).reshape(-1, 6).T) < 1e-10)
    assert rec.reciprocal() == sys


def test_spherical_space():
    c = np.array([0.1, 0.2, 0.3])
    S = MotionSpace.spherical(c)
    R = ScrewSystem([screw([0, 0, 1], c)], space=S)
    rec = R.reciprocal()
    assert rec.rank == 2
    # couples perpendicular to the axis
    assert rec.contains([0, 0, 0, 1, 0, 0]) and rec.contains([0, 0, 0, 0, 1, 0])
    assert not rec.contains([0, 0, 0, 0, 0, 1])
    assert rec.reciprocal() == R
    three = ScrewSystem([screw(e, c) for e in np.eye(3)], space=S)
    assert three.rank == 3 and three.reciprocal().rank == 0


def test_screws_outside_the_space_are_rejected():
    with pytest.raises(InvalidInputError, match="planar"):
        ScrewSystem([screw([1, 0, 0], [0, 0, 0])], space=MotionSpace.planar())
    with pytest.raises(InvalidInputError, match="spherical"):
        ScrewSystem([screw([0, 0, 1], [1, 0, 0])], space=MotionSpace.spherical())


def test_mixing_spaces_is_rejected():
    a = ScrewSystem([screw([0, 0, 1], [0, 0, 0])], space=MotionSpace.planar())
    b = ScrewSystem([screw([0, 0, 1], [0, 0, 0])])
    with pytest.raises(InvalidInputError, match="motion spaces"):
        a.intersection(b)


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("screws", "kwargs", "match"),
    [
        (np.zeros((2, 5)), {}, "shape"),
        (np.full((1, 6), np.nan), {}, "NaN"),
        ([[1, 2, 3]], {}, "shape"),
        ("abc", {}, "numbers"),
        (np.eye(6), {"tol": 0.0}, "tol"),
        (np.eye(6), {"length": -1.0}, "length"),
    ],
)
def test_bad_input(screws, kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        ScrewSystem(screws, **kwargs)


def test_symbolic_input_is_refused_with_a_pointer():
    with pytest.raises(InvalidInputError, match="Limb"):
        ScrewSystem(ca.SX.sym("s", 2, 6))
    with pytest.raises(InvalidInputError, match="Limb"):
        ScrewSystem([ca.SX.sym("s", 6)])


@pytest.mark.parametrize("s", [[1, 2, 3], np.zeros((2, 5)), [np.nan] * 6, "abc"])
def test_reciprocity_and_residual_checks_validate_the_screw(s):
    system = ScrewSystem([[0, 0, 1, 0, 0, 0]])
    with pytest.raises(InvalidInputError, match=r"^s: ") as info:
        system.is_reciprocal_to(s)
    assert info.value.name == "s"
    with pytest.raises(InvalidInputError, match=r"^s: "):
        system.residual(s)


def test_is_reciprocal_to_rows():
    system = ScrewSystem([[0, 0, 1, 0, 0, 0]])  # revolute on z through the origin
    assert system.is_reciprocal_to([[1, 0, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0]])
    assert not system.is_reciprocal_to([[1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 1]])
