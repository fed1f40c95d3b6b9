"""Every statement of sections 2.1 and 2.2: joint screw systems, reciprocal systems, dyads.

Each statement is checked both ways on random geometry: the screws it names are in the
reciprocal system, and lines that it excludes are not. Whether a line is "in a plane containing
the axis" etc. is decided here from elementary geometry, independently of the reciprocal product.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from screwkin import ScrewSystem, reciprocal_product, screw
from screwkin.errors import DegenerateGeometryError, InvalidInputError
from screwkin.joints import (
    Cylindrical,
    Helical,
    Prismatic,
    Revolute,
    Spherical,
    Universal,
    chain_reciprocal,
    chain_screws,
    chain_system,
    dyad,
)
from screwkin.screw import screw_axis

seeds = st.integers(0, 2**32 - 1)


def unit(v):
    return v / np.linalg.norm(v)


def rand_unit(rng):
    return unit(rng.normal(size=3))


def perp(rng, a):
    """A random unit vector perpendicular to a."""
    v = rng.normal(size=3)
    return unit(v - (v @ a) * a)


def point_line_distance(x, p, d):
    r = x - p
    return np.linalg.norm(r - (r @ d) * d)


def lines_coplanar(p, a, q, d):
    """Two lines (point, unit direction) are coplanar iff they meet or are parallel."""
    c = np.cross(a, d)
    if np.linalg.norm(c) < 1e-12:
        return True
    return abs((q - p) @ unit(c)) < 1e-9


def is_line(s):
    ax = screw_axis(s)
    return np.isfinite(ax.pitch) and abs(ax.pitch) < 1e-9


def random_combination(rng, system):
    return system.basis @ rng.normal(size=system.rank)


# ---------------------------------------------------------------- section 2.1: joints


@given(seeds)
def test_revolute(seed):
    rng = np.random.default_rng(seed)
    a, p = rand_unit(rng), rng.uniform(-1, 1, 3)
    J = Revolute(a, p)
    np.testing.assert_allclose(J.screws()[0], screw(a, p), atol=1e-15)
    rec = J.reciprocal_system()
    assert J.screw_system().rank == 1 and rec.rank == 5
    # lines on a plane containing the axis: through any point of the plane, any in-plane direction
    w = perp(rng, a)
    for _ in range(3):
        q = p + rng.normal() * a + rng.normal() * w
        d = unit(rng.normal() * a + rng.normal() * w)
        assert rec.contains(screw(d, q))
        assert reciprocal_product(screw(d, q), J.screws()[0]) == pytest.approx(0, abs=1e-12)
    # converse: a random line is reciprocal exactly when it is coplanar with the axis
    for _ in range(5):
        q, d = rng.uniform(-1, 1, 3), rand_unit(rng)
        assert rec.contains(screw(d, q)) == lines_coplanar(p, a, q, d)


@given(seeds)
def test_prismatic(seed):
    rng = np.random.default_rng(seed)
    a = rand_unit(rng)
    J = Prismatic(a, point=rng.normal(size=3))
    np.testing.assert_allclose(J.screws()[0], np.concatenate([np.zeros(3), a]), atol=1e-15)
    rec = J.reciprocal_system()
    assert rec.rank == 5
    # lines on planes perpendicular to the axis, anywhere
    q, d = rng.uniform(-1, 1, 3), perp(rng, a)
    assert rec.contains(screw(d, q))
    # converse: a line is reciprocal exactly when perpendicular to the axis
    d2 = rand_unit(rng)
    assert rec.contains(screw(d2, q)) == (abs(d2 @ a) < 1e-9)
    assert not rec.contains(screw(unit(d + 0.1 * a), q))


@given(seeds)
def test_spherical(seed):
    rng = np.random.default_rng(seed)
    c = rng.uniform(-1, 1, 3)
    axes = rng.normal(size=(3, 3))
    for J in (Spherical(c), Spherical(c, axes=axes)):
        assert J.screw_system().rank == 3
        rec = J.reciprocal_system()
        assert rec.rank == 3
        # a three-system of zero pitch through the centre: every screw of it is such a line
        for _ in range(3):
            s = random_combination(rng, rec)
            assert is_line(s)
            ax = screw_axis(s)
            assert point_line_distance(c, ax.point, ax.direction) < 1e-9
        assert rec.contains(screw(rand_unit(rng), c))
        # converse: lines missing the centre are not reciprocal
        d = rand_unit(rng)
        assert not rec.contains(screw(d, c + 0.05 * perp(rng, d)))
        # the reciprocal system is the joint's own system (lines through c are self-reciprocal)
        assert rec == ScrewSystem(J.screws())


@given(seeds)
def test_universal(seed):
    rng = np.random.default_rng(seed)
    c, a1 = rng.uniform(-1, 1, 3), rand_unit(rng)
    a2 = unit(perp(rng, a1) + 0.5 * rng.normal() * a1)  # not necessarily perpendicular
    J = Universal(c, a1, a2)
    S = J.screw_system()
    assert S.rank == 2
    # the joint's screws: a planar pencil through c in the plane of the axes
    n = unit(np.cross(a1, a2))
    s = random_combination(rng, S)
    ax = screw_axis(s)
    assert is_line(s) and abs(ax.direction @ n) < 1e-9
    assert point_line_distance(c, ax.point, ax.direction) < 1e-9
    rec = J.reciprocal_system()
    assert rec.rank == 4
    # lines through the centre
    assert rec.contains(screw(rand_unit(rng), c))
    # lines in the plane of the two axes
    q = c + rng.normal() * a1 + rng.normal() * a2
    assert rec.contains(screw(unit(rng.normal() * a1 + rng.normal() * a2), q))
    # the infinite-pitch screw normal to both axes
    assert rec.contains(screw(n, c, math.inf))
    # converse: a line neither through the centre nor in the plane is not reciprocal
    d = unit(rand_unit(rng) + n)  # leaves the plane
    q_off = c + 0.3 * perp(rng, d) + 0.2 * n
    assert point_line_distance(c, q_off, d) > 1e-3
    assert not rec.contains(screw(d, q_off))
    # and a couple not normal to both axes is not reciprocal
    assert not rec.contains(screw(unit(n + 0.2 * a1), c, math.inf))


@given(seeds)
def test_cylindrical_is_revolute_plus_coaxial_prismatic(seed):
    rng = np.random.default_rng(seed)
    a, p = rand_unit(rng), rng.uniform(-1, 1, 3)
    J = Cylindrical(a, p)
    np.testing.assert_allclose(J.screws(), chain_screws(Revolute(a, p), Prismatic(a)))
    rec = J.reciprocal_system()
    assert rec.rank == 4
    assert rec == Revolute(a, p).reciprocal_system().intersection(Prismatic(a).reciprocal_system())
    # lines meeting the axis at a right angle are reciprocal; oblique ones are not
    q = p + rng.normal() * a
    assert rec.contains(screw(perp(rng, a), q))
    assert not rec.contains(screw(unit(perp(rng, a) + 0.3 * a), q))


@given(seeds, st.floats(-0.5, 0.5))
def test_helical(seed, h):
    rng = np.random.default_rng(seed)
    a, p = rand_unit(rng), rng.uniform(-1, 1, 3)
    J = Helical(a, p, h)
    np.testing.assert_allclose(J.screws()[0], screw(a, p, h))
    rec = J.reciprocal_system()
    assert rec.rank == 5
    # eq. (4) with a = 0, alpha = 0: the coaxial screw of pitch -h is reciprocal
    assert rec.contains(screw(a, p, -h))
    if abs(h) > 1e-3:
        assert not rec.contains(screw(a, p, h))  # (h + h) cos 0 != 0


def test_joint_screws_are_symbolic_when_inputs_are():
    a, p = ca.SX.sym("a", 3), ca.SX.sym("p", 3)
    joints = [Revolute(a, p), Prismatic(a), Helical(a, p, 0.1), Cylindrical(a, p)]
    f = ca.Function("f", [a, p], [j.screws() for j in joints])
    an, pn = np.array([1.0, 2.0, -1.0]), np.array([0.3, -0.1, 0.2])
    numeric = [Revolute(an, pn), Prismatic(an), Helical(an, pn, 0.1), Cylindrical(an, pn)]
    for got, j in zip(f(an, pn), numeric, strict=True):
        np.testing.assert_allclose(got.full(), j.screws(), atol=1e-14)


# ---------------------------------------------------------------- section 2.2: dyads


@given(seeds)
def test_universal_spherical_dyad(seed):
    rng = np.random.default_rng(seed)
    cu, cs = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3) + np.array([0, 0, 3])
    a1 = rand_unit(rng)
    U, S = Universal(cu, a1, perp(rng, a1)), Spherical(cs)
    assert chain_system(U, S).rank == 5
    rec = dyad(U, S)
    assert rec.rank == 1
    # the zero-pitch screw through both centres
    assert rec.contains(screw(cs - cu, cu))
    assert not rec.contains(screw(unit(cs - cu + 0.1 * perp(rng, unit(cs - cu))), cu))


@given(seeds)
def test_revolute_spherical_dyad_fig1a(seed):
    rng = np.random.default_rng(seed)
    a, p = rand_unit(rng), rng.uniform(-1, 1, 3)
    c = p + rng.normal() * a + (0.2 + rng.uniform()) * perp(rng, a)  # centre off the axis
    rec = dyad(Revolute(a, p), Spherical(c))
    assert chain_system(Revolute(a, p), Spherical(c)).rank == 4
    assert rec.rank == 2
    n = unit(np.cross(a, c - p))  # normal of the plane holding the axis and the centre
    # a planar pencil: every screw is a line through c in that plane
    for _ in range(3):
        s = random_combination(rng, rec)
        ax = screw_axis(s)
        assert is_line(s) and abs(ax.direction @ n) < 1e-9
        assert point_line_distance(c, ax.point, ax.direction) < 1e-9
    d_in = unit(np.cross(n, rand_unit(rng)))
    assert rec.contains(screw(d_in, c))
    # converse: through c but out of the plane; in the plane but not through c
    assert not rec.contains(screw(unit(d_in + 0.2 * n), c))
    assert not rec.contains(screw(d_in, c + 0.1 * unit(np.cross(n, d_in))))


@given(seeds)
def test_prismatic_spherical_dyad_fig1b(seed):
    rng = np.random.default_rng(seed)
    a, c = rand_unit(rng), rng.uniform(-1, 1, 3)
    rec = dyad(Prismatic(a), Spherical(c))
    assert rec.rank == 2
    for _ in range(3):
        s = random_combination(rng, rec)
        ax = screw_axis(s)
        assert is_line(s) and abs(ax.direction @ a) < 1e-9  # in a plane perpendicular to P
        assert point_line_distance(c, ax.point, ax.direction) < 1e-9
    d = perp(rng, a)
    assert rec.contains(screw(d, c))
    assert not rec.contains(screw(unit(d + 0.2 * a), c))
    assert not rec.contains(screw(d, c + 0.1 * unit(np.cross(a, d))))


@given(seeds, st.integers(1, 4))
def test_chain_reciprocal_is_intersection(seed, n_joints):
    """Section 2.2: the chain's reciprocal system = intersection of its joints' systems."""
    rng = np.random.default_rng(seed)
    kinds = [
        lambda: Revolute(rand_unit(rng), rng.uniform(-1, 1, 3)),
        lambda: Prismatic(rand_unit(rng)),
        lambda: Spherical(rng.uniform(-1, 1, 3)),
        lambda: Universal(rng.uniform(-1, 1, 3), [1, 0, 0], rand_unit(rng) + np.array([0, 1, 0])),
        lambda: Helical(rand_unit(rng), rng.uniform(-1, 1, 3), rng.uniform(-0.3, 0.3)),
    ]
    joints = [kinds[rng.integers(len(kinds))]() for _ in range(n_joints)]
    via_intersection = chain_reciprocal(*joints)
    direct = chain_system(*joints).reciprocal()
    assert via_intersection == direct
    assert via_intersection.rank == 6 - chain_system(*joints).rank


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("make", "error", "match"),
    [
        (lambda: Revolute([0, 0, 0], [0, 0, 0]), DegenerateGeometryError, "zero length"),
        (lambda: Revolute([0, 0, 1], [np.nan, 0, 0]), InvalidInputError, "NaN"),
        (lambda: Revolute([0, 0, 1], [0, 0]), InvalidInputError, "point"),
        (lambda: Revolute(np.ones((2, 3)), [0, 0, 0]), InvalidInputError, "one 3-vector"),
        (lambda: Prismatic([0, 0, 0]), DegenerateGeometryError, "zero length"),
        (lambda: Helical([0, 0, 1], [0, 0, 0], math.inf), InvalidInputError, "Prismatic"),
        (lambda: Universal([0, 0, 0], [1, 0, 0], [2, 0, 0]), DegenerateGeometryError, "parallel"),
        (lambda: Spherical([0, 0, 0], np.eye(3)[[0, 1, 1]]), DegenerateGeometryError, "coplanar"),
        (lambda: Spherical([0, 0, 0], np.eye(2)), InvalidInputError, "axes"),
        (lambda: chain_screws(), InvalidInputError, "at least one"),
        (lambda: chain_screws("R"), InvalidInputError, "Joint"),
    ],
)
def test_bad_joint_input(make, error, match):
    with pytest.raises(error, match=match):
        make()
