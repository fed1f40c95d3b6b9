"""Screws: eq. (1), the reciprocal product (eq. 3), axis/pitch, frame changes and eq. (4)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from screwkin import Pose, reciprocal_product, screw
from screwkin.errors import DegenerateGeometryError, InvalidInputError, ScrewkinError
from screwkin.pose import exp_so3
from screwkin.screw import (
    DELTA,
    adjoint,
    common_perpendicular,
    geometric_reciprocity,
    intensity,
    is_reciprocal,
    plucker_line,
    reciprocity_matrix,
    screw_axis,
    shift_reference,
    swap_halves,
    transform,
)

coord = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(coord, coord, coord).map(np.array)
unit3 = vec3.filter(lambda v: np.linalg.norm(v) > 0.2).map(lambda v: v / np.linalg.norm(v))
pitches = st.floats(-1.0, 1.0, allow_nan=False)
rotvecs = st.tuples(coord, coord, coord).map(lambda v: np.array(v) * 1.5)


def brute_line_distance(p1, d1, p2, d2):
    """Distance between two lines by least squares on their parameters (independent of eq. 4)."""
    A = np.column_stack([d1, -d2])
    t, *_ = np.linalg.lstsq(A, p2 - p1, rcond=None)
    return np.linalg.norm(p1 + t[0] * d1 - (p2 + t[1] * d2))


# ---------------------------------------------------------------- construction (eq. 1)


@given(unit3, vec3, pitches)
def test_screw_is_eq1(d, p, h):
    s = screw(3.0 * d, p, h)
    np.testing.assert_allclose(s[:3], d, atol=1e-15)
    np.testing.assert_allclose(s[3:], np.cross(p, d) + h * d, atol=1e-14)


@given(unit3, vec3, pitches, coord)
def test_screw_independent_of_point_on_axis(d, p, h, t):
    np.testing.assert_allclose(screw(d, p, h), screw(d, p + t * d, h), atol=1e-13)


def test_infinite_pitch_is_free_vector():
    np.testing.assert_array_equal(screw([0, 0, 2.0], [5, 5, 5], math.inf), [0, 0, 0, 0, 0, 1])


@given(unit3, vec3, pitches, vec3)
def test_twist_velocity_field(d, p, h, x):
    """[w; v_O] shifted to x gives the velocity of x for a screw motion (w x (x - p) + h w)."""
    s = screw(d, p, h)
    v_x = shift_reference(s, x)[3:]
    np.testing.assert_allclose(v_x, np.cross(d, x - p) + h * d, atol=1e-13)


# ---------------------------------------------------------------- reciprocal product (eq. 3)


@given(unit3, vec3, pitches, unit3, vec3, pitches)
def test_reciprocal_product_symmetric_and_delta(d1, p1, h1, d2, p2, h2):
    a, b = screw(d1, p1, h1), screw(d2, p2, h2)
    ab = reciprocal_product(a, b)
    assert ab == pytest.approx(reciprocal_product(b, a), abs=1e-14)
    assert ab == pytest.approx(a @ DELTA @ b, abs=1e-13)
    assert ab == pytest.approx(swap_halves(a) @ b, abs=1e-13)
    # by hand, eq. (3): S_r4 S_1 + ... + S_r3 S_6
    assert ab == pytest.approx(sum(a[i + 3] * b[i] + a[i] * b[i + 3] for i in range(3)), abs=1e-13)


@given(unit3, vec3, pitches, unit3, vec3, pitches, rotvecs, vec3)
def test_reciprocal_product_frame_invariant(d1, p1, h1, d2, p2, h2, rv, t):
    a, b = screw(d1, p1, h1), screw(d2, p2, h2)
    T = Pose.from_rotvec(t, rv)
    ta, tb = transform(T, a), transform(T, b)
    assert reciprocal_product(ta, tb) == pytest.approx(reciprocal_product(a, b), abs=1e-12)
    np.testing.assert_allclose(adjoint(T) @ a, ta, atol=1e-13)
    # transforming the geometry gives the same screw as transforming the screw
    np.testing.assert_allclose(screw(T.rotation @ d1, T.apply(p1), h1), ta, atol=1e-12)
    # the adjoint preserves Delta: Ad^T Delta Ad = Delta
    Ad = adjoint(T)
    np.testing.assert_allclose(Ad.T @ DELTA @ Ad, DELTA, atol=1e-12)


@given(unit3, vec3, pitches, vec3)
def test_shift_reference_keeps_product(d, p, h, q):
    a = screw(d, p, h)
    b = screw(np.roll(d, 1), q, -h)
    got = reciprocal_product(shift_reference(a, q), shift_reference(b, q))
    assert got == pytest.approx(reciprocal_product(a, b), abs=1e-12)


def test_reciprocal_product_broadcasts():
    rng = np.random.default_rng(1)
    A, B = rng.normal(size=(7, 6)), rng.normal(size=(7, 6))
    np.testing.assert_allclose(
        reciprocal_product(A, B), [a @ DELTA @ b for a, b in zip(A, B, strict=True)], atol=1e-13
    )
    np.testing.assert_allclose(reciprocity_matrix(A, B), A @ DELTA @ B.T, atol=1e-13)
    np.testing.assert_allclose(reciprocal_product(A, B[0]), A @ DELTA @ B[0], atol=1e-13)


def test_is_reciprocal_is_scale_free():
    a = screw([1, 0, 0], [0, 0, 0])
    b = screw([0, 1, 0], [0, 0, 3])  # intersects? no: offset 3 along z, perpendicular axes
    assert not is_reciprocal(a, b)
    c = screw([0, 1, 0], [0, 0, 0])
    assert is_reciprocal(1e6 * a, 1e-6 * c)
    assert is_reciprocal(a, c)


# ---------------------------------------------------------------- geometry (eq. 4)


def _check_eq4(a, b):
    assert geometric_reciprocity(a, b) == pytest.approx(reciprocal_product(a, b), abs=1e-9)


@given(unit3, vec3, pitches, unit3, vec3, pitches)
def test_eq4_matches_eq3_random(d1, p1, h1, d2, p2, h2):
    _check_eq4(screw(d1, p1, h1), screw(d2, p2, h2))


@given(unit3, vec3, pitches, vec3, pitches, st.sampled_from([1.0, -1.0]))
def test_eq4_parallel_axes(d, p1, h1, p2, h2, sign):
    _check_eq4(screw(d, p1, h1), screw(sign * d, p2, h2))


@given(unit3, unit3, vec3, pitches, pitches)
def test_eq4_intersecting_axes(d1, d2, p, h1, h2):
    _check_eq4(screw(d1, p, h1), screw(d2, p, h2))


@given(unit3, vec3, unit3, vec3)
def test_common_perpendicular_offset_is_line_distance(d1, p1, d2, p2):
    offset, alpha = common_perpendicular(screw(d1, p1), screw(d2, p2))
    assert offset == pytest.approx(brute_line_distance(p1, d1, p2, d2), abs=1e-9)
    assert math.cos(alpha) == pytest.approx(d1 @ d2, abs=1e-9)


def test_eq4_hand_example():
    """Two lines, perpendicular, offset 1 along z: reciprocal product = -a sin(alpha) = -+1."""
    a = screw([1, 0, 0], [0, 0, 0])
    b = screw([0, 1, 0], [0, 0, 1])
    # by hand: a·m_b + m_a·b with m_b = (0,0,1) x (0,1,0) = (-1, 0, 0)
    assert reciprocal_product(a, b) == pytest.approx(-1.0)
    offset, alpha = common_perpendicular(a, b)
    assert offset == pytest.approx(1.0)
    assert alpha == pytest.approx(math.pi / 2)
    assert geometric_reciprocity(a, b) == pytest.approx(-1.0)


def test_common_perpendicular_rejects_infinite_pitch():
    with pytest.raises(DegenerateGeometryError):
        common_perpendicular(screw([1, 0, 0], [0, 0, 0], math.inf), screw([0, 1, 0], [0, 0, 0]))


# ---------------------------------------------------------------- axis and pitch


@given(unit3, vec3, pitches, st.floats(0.1, 10.0))
def test_screw_axis_inverts_screw(d, p, h, rho):
    ax = screw_axis(rho * screw(d, p, h))
    np.testing.assert_allclose(ax.direction, d, atol=1e-12)
    assert ax.pitch == pytest.approx(h, abs=1e-12)
    assert ax.intensity == pytest.approx(rho, rel=1e-12)
    # the point is on the axis and is the one nearest the origin
    nearest = p - (p @ d) * d
    np.testing.assert_allclose(ax.point, nearest, atol=1e-12)
    np.testing.assert_allclose(screw(ax.direction, ax.point, ax.pitch), screw(d, p, h), atol=1e-12)
    np.testing.assert_allclose(plucker_line(rho * screw(d, p, h)), screw(d, p), atol=1e-12)
    assert intensity(rho * screw(d, p, h)) == pytest.approx(rho, rel=1e-12)


def test_screw_axis_infinite_pitch_and_zero():
    ax = screw_axis([0, 0, 0, 0, 3.0, 0])
    assert math.isinf(ax.pitch)
    np.testing.assert_allclose(ax.direction, [0, 1, 0])
    assert ax.intensity == pytest.approx(3.0)
    with pytest.raises(DegenerateGeometryError):
        screw_axis(np.zeros(6))


# ---------------------------------------------------------------- numpy vs CasADi


def _fn(inputs, outputs):
    return ca.Function("f", inputs, outputs)


@given(unit3, vec3, pitches, unit3, vec3, rotvecs, vec3)
def test_casadi_agrees_with_numpy(d1, p1, h, d2, p2, rv, t):
    D, P, H = ca.SX.sym("d", 3), ca.SX.sym("p", 3), ca.SX.sym("h")
    A, B = ca.SX.sym("a", 6), ca.SX.sym("b", 6)
    RV, T = ca.SX.sym("rv", 3), ca.SX.sym("t", 3)
    pose = Pose(T, exp_so3(RV))
    f = _fn(
        [D, P, H, A, B, RV, T],
        [
            screw(D, P, H),
            reciprocal_product(A, B),
            shift_reference(A, P),
            transform(pose, A),
            adjoint(pose),
            swap_halves(A),
            intensity(A),
            screw_axis(A).pitch,
            screw_axis(A).point,
        ],
    )
    a, b = screw(d1, p1, h), screw(d2, p2, -h)
    out = f(d1, p1, h, a, b, rv, t)
    Tn = Pose.from_rotvec(t, rv)
    expected = [
        screw(d1, p1, h),
        reciprocal_product(a, b),
        shift_reference(a, p1),
        transform(Tn, a),
        adjoint(Tn),
        swap_halves(a),
        intensity(a),
        screw_axis(a).pitch,
        screw_axis(a).point,
    ]
    for got, exp in zip(out, expected, strict=True):
        np.testing.assert_allclose(np.asarray(got.full()).reshape(np.shape(exp)), exp, atol=1e-12)


def test_casadi_infinite_pitch():
    D = ca.SX.sym("d", 3)
    f = _fn([D], [screw(D, np.zeros(3), math.inf)])
    np.testing.assert_allclose(f([0, 2.0, 0]).full().ravel(), [0, 0, 0, 0, 1, 0])


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("direction", "point", "pitch", "error"),
    [
        ([0, 0, 0], [0, 0, 0], 0.0, DegenerateGeometryError),
        ([1e-14, 0, 0], [0, 0, 0], 0.0, DegenerateGeometryError),
        ([np.nan, 0, 1], [0, 0, 0], 0.0, InvalidInputError),
        ([0, 0, 1], [np.inf, 0, 0], 0.0, InvalidInputError),
        ([0, 1], [0, 0, 0], 0.0, InvalidInputError),
        ([0, 0, 1], [0, 0], 0.0, InvalidInputError),
        ([0, 0, 1], [0, 0, 0], float("nan"), DegenerateGeometryError),
        ("abc", [0, 0, 0], 0.0, InvalidInputError),
    ],
)
def test_bad_screw_input(direction, point, pitch, error):
    with pytest.raises(error) as info:
        screw(direction, point, pitch)
    assert isinstance(info.value, ScrewkinError)
    assert str(info.value)


def test_bad_product_input():
    with pytest.raises(InvalidInputError, match="shape"):
        reciprocal_product(np.zeros(5), np.zeros(6))
    with pytest.raises(InvalidInputError, match="NaN"):
        reciprocal_product([np.nan] * 6, np.zeros(6))


def test_casadi_swap_halves_keeps_rows_rows():
    r = ca.SX.sym("r", 1, 6)
    assert swap_halves(r).shape == (1, 6)
    assert swap_halves(r.T).shape == (6, 1)
    f = ca.Function("f", [r], [swap_halves(r)])
    np.testing.assert_array_equal(f(np.arange(6.0)).full().ravel(), [3, 4, 5, 0, 1, 2])


def test_intensity_threshold_is_the_same_on_both_paths():
    x = ca.SX.sym("x", 6)
    f = ca.Function("i", [x], [intensity(x)])
    for s in (
        [1e-10, 0, 0, 0, 1, 0],
        [1e-13, 0, 0, 0, 1, 0],
        [0, 0, 0, 0, 3, 4],
        [2, 0, 0, 0, 0, 5],
    ):
        assert float(f(s)) == pytest.approx(float(intensity(np.array(s, dtype=float))), rel=1e-15)
    assert float(intensity(np.array([1e-13, 0, 0, 0, 1, 0]))) == 1.0  # infinite pitch
    assert float(intensity(np.array([1e-10, 0, 0, 0, 1, 0]))) == 1e-10  # finite pitch


_COMPONENT = st.floats(-1e3, 1e3, allow_nan=False)


@given(
    st.lists(_COMPONENT, min_size=3, max_size=3),
    st.lists(st.lists(_COMPONENT, min_size=3, max_size=3), min_size=1, max_size=4),
)
def test_cross3_is_numpys_cross_bit_for_bit(a, rows):
    """The written-out cross product of the numeric kinematics equals ``np.cross`` exactly,
    for one pair, broadcast against a stack and stack against stack."""
    from screwkin.backend import cross, cross3

    va, B = np.array(a), np.array(rows)
    for x, y in ((va, B[0]), (va, B), (B, va), (B, B[::-1])):
        assert np.array_equal(cross3(x, y), np.cross(x, y))
        assert np.array_equal(cross(x, y), np.cross(x, y))


def test_cross3_rejects_other_than_three_vectors():
    from screwkin.backend import cross3

    with pytest.raises(InvalidInputError, match="3-vectors"):
        cross3(np.ones(2), np.ones(3))
