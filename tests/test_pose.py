"""Pose and SO(3): exp/log round trips (incl. near 0 and pi), validation, group operations."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from screwkin import Pose
from screwkin.errors import InvalidInputError
from screwkin.pose import (
    ROTATION_TOLERANCE,
    _python_rotation_ok,
    exp_so3,
    hat,
    log_so3,
    orthonormality_error,
)

coord = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(coord, coord, coord).map(np.array)
unit3 = vec3.filter(lambda v: np.linalg.norm(v) > 0.2).map(lambda v: v / np.linalg.norm(v))


def expm_series(K, terms=60):
    """Matrix exponential by its power series (independent of Rodrigues' formula)."""
    out, term = np.eye(3), np.eye(3)
    for k in range(1, terms):
        term = term @ K / k
        out = out + term
    return out


@given(unit3, st.floats(0.0, 3.0))
def test_exp_matches_series(u, t):
    w = u * t
    np.testing.assert_allclose(exp_so3(w), expm_series(hat(w)), atol=1e-12)
    assert orthonormality_error(exp_so3(w)) < 1e-13


@given(vec3, vec3)
def test_hat_is_cross(a, b):
    np.testing.assert_allclose(hat(a) @ b, np.cross(a, b), atol=1e-14)


@given(
    unit3,
    st.one_of(
        st.floats(0.0, 1e-6),
        st.floats(1e-6, 1e-3),
        st.floats(1e-3, np.pi - 1e-3),
        st.floats(np.pi - 1e-3, np.pi - 1e-9),
    ),
)
def test_log_exp_round_trip(u, t):
    w = u * t
    np.testing.assert_allclose(log_so3(exp_so3(w)), w, atol=1e-8)
    np.testing.assert_allclose(exp_so3(log_so3(exp_so3(w))), exp_so3(w), atol=1e-12)


@given(unit3)
def test_log_at_pi(u):
    """At exactly pi the axis is defined up to sign; exp(log(R)) must give R back."""
    R = exp_so3(np.pi * u)
    w = log_so3(R)
    assert np.linalg.norm(w) == pytest.approx(np.pi, abs=1e-9)
    np.testing.assert_allclose(exp_so3(w), R, atol=1e-9)


def test_log_identity_and_batch():
    np.testing.assert_array_equal(log_so3(np.eye(3)), np.zeros(3))
    rng = np.random.default_rng(3)
    W = rng.normal(size=(20, 3))
    W *= (rng.uniform(0, np.pi - 1e-3, 20) / np.linalg.norm(W, axis=1))[:, None]
    W[0] = np.array([0, 0, np.pi])  # one exactly at pi inside a batch
    R = exp_so3(W)
    np.testing.assert_allclose(exp_so3(log_so3(R)), R, atol=1e-9)


@given(unit3, st.floats(0.0, 3.0))
def test_casadi_exp_log_agree(u, t):
    w = u * t
    W = ca.SX.sym("w", 3)
    R = ca.SX.sym("R", 3, 3)
    f = ca.Function("f", [W, R], [exp_so3(W), log_so3(R)])
    E, L = f(w, exp_so3(w))
    np.testing.assert_allclose(E.full(), exp_so3(w), atol=1e-12)
    np.testing.assert_allclose(L.full().ravel(), log_so3(exp_so3(w)), atol=1e-9)


@given(vec3, vec3, vec3, vec3)
def test_compose_inverse_apply(p1, r1, p2, r2):
    A, B = Pose.from_rotvec(p1, r1), Pose.from_rotvec(p2, r2)
    x = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(A.compose(B).apply(x), A.apply(B.apply(x)), atol=1e-12)
    I = A.compose(A.inverse())
    np.testing.assert_allclose(I.position, 0, atol=1e-12)
    np.testing.assert_allclose(I.rotation, np.eye(3), atol=1e-12)


@given(vec3, vec3, vec3, vec3)
def test_integrate_is_left_increment(p, r, w, v):
    P = Pose.from_rotvec(p, r)
    tw = np.concatenate([w, v])
    Q = P.integrate(tw, 0.1)
    np.testing.assert_allclose(Q.rotation, exp_so3(0.1 * w) @ P.rotation, atol=1e-12)
    np.testing.assert_allclose(Q.position, p + 0.1 * v, atol=1e-12)
    # small steps: dR/dt = [w]x R (finite difference)
    h = 1e-6
    dR = (P.integrate(tw, h).rotation - P.integrate(tw, -h).rotation) / (2 * h)
    np.testing.assert_allclose(dR, hat(w) @ P.rotation, atol=1e-6)


@given(vec3, vec3, vec3, vec3)
def test_error_to_round_trip(p1, r1, p2, r2):
    A = Pose.from_rotvec(p1, 0.5 * r1)
    B = Pose.from_rotvec(p2, 0.5 * r2)
    e = A.error_to(B)
    C = A.integrate(e, 1.0)
    np.testing.assert_allclose(C.rotation, B.rotation, atol=1e-9)
    np.testing.assert_allclose(C.position, B.position, atol=1e-12)


def test_pose_batch_indexing_and_repr():
    W = np.array([[0, 0, 0.1], [0.2, 0, 0]])
    P = Pose(np.zeros((2, 3)), exp_so3(W))
    assert len(P) == 2 and P.batch_shape == (2,)
    np.testing.assert_allclose(P[1].rotvec(), W[1])
    assert "batch" in repr(P) and "rotvec" in repr(P[0])
    with pytest.raises(TypeError):
        len(Pose.identity())


@pytest.mark.parametrize(
    ("position", "rotation", "match"),
    [
        ([0, 0], np.eye(3), "position"),
        ([0, 0, np.nan], np.eye(3), "NaN"),
        ([0, 0, 0], np.eye(3) * 1.01, "not a rotation"),
        ([0, 0, 0], np.diag([1.0, 1.0, -1.0]), "not a rotation"),
        ([0, 0, 0], np.eye(2), "rotation"),
        (np.zeros((2, 3)), np.eye(3), "batch"),
        ([0, 0, 0], [[np.inf, 0, 0], [0, 1, 0], [0, 0, 1]], "NaN"),
    ],
)
def test_pose_validation(position, rotation, match):
    with pytest.raises(InvalidInputError, match=match):
        Pose(position, rotation)


def test_symbolic_pose_accepts_symbols():
    p, w = ca.SX.sym("p", 3), ca.SX.sym("w", 3)
    P = Pose.from_rotvec(p, w)
    assert P.is_symbolic
    f = ca.Function("f", [p, w], [P.apply(ca.DM([1, 0, 0]))])
    np.testing.assert_allclose(
        f([1, 2, 3], [0, 0, np.pi / 2]).full().ravel(), [1, 3, 3], atol=1e-12
    )


@given(vec3, vec3, vec3, vec3, vec3, vec3)
def test_casadi_pose_operations_agree(p1, r1, p2, r2, w, v):
    P1, R1, P2, R2 = (ca.SX.sym(n, 3) for n in ("p1", "r1", "p2", "r2"))
    TW = ca.SX.sym("tw", 6)
    A, B = Pose.from_rotvec(P1, R1), Pose.from_rotvec(P2, 0.5 * R2)
    C, I, Q = A.compose(B), A.inverse(), A.integrate(TW, 0.1)
    f = ca.Function(
        "f",
        [P1, R1, P2, R2, TW],
        [C.position, C.rotation, I.position, I.rotation, Q.position, Q.rotation, A.error_to(B)],
    )
    An, Bn = Pose.from_rotvec(p1, r1), Pose.from_rotvec(p2, 0.5 * r2)
    tw = np.concatenate([w, v])
    Cn, In, Qn = An.compose(Bn), An.inverse(), An.integrate(tw, 0.1)
    expected = [Cn.position, Cn.rotation, In.position, In.rotation, Qn.position, Qn.rotation]
    out = f(p1, r1, p2, r2, tw)
    for got, exp in zip(out[:6], expected, strict=True):
        np.testing.assert_allclose(got.full().reshape(exp.shape), exp, atol=1e-12)
    e_num = An.error_to(Bn)
    if np.linalg.norm(e_num[:3]) < np.pi - 1e-3:  # the symbolic log is meant below pi
        np.testing.assert_allclose(out[6].full().ravel(), e_num, atol=1e-9)


# -- the single-pose check: plain Python until numba is loaded, compiled after -----------------


def test_import_and_first_pose_do_not_load_numba() -> None:
    import subprocess
    import sys

    code = (
        "import sys, numpy as np; import screwkin; from screwkin import Pose; "
        "Pose(np.zeros(3), np.eye(3)); "
        "R = np.eye(3); R[0, 0] = 1.01\n"
        "try:\n    Pose(np.zeros(3), R)\nexcept screwkin.errors.InvalidInputError:\n    pass\n"
        "else:\n    raise SystemExit('accepted a non-rotation')\n"
        "print(sorted(m for m in sys.modules if m == 'numba' or m.endswith('_compiled')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@given(st.floats(-12, -5), st.integers(0, 2**31 - 1), st.booleans())
def test_python_and_compiled_checks_accept_exactly_the_same_poses(
    log_eps: float, seed: int, reflect: bool
) -> None:
    """The plain-Python twin computes the compiled kernel's error bit for bit: it accepts at a
    tolerance equal to that error and rejects just below it."""
    from screwkin import _compiled as nk

    rng = np.random.default_rng(seed)
    R = exp_so3(rng.normal(size=3)) + 10**log_eps * rng.normal(size=(3, 3))
    if reflect:
        R[:, 2] *= -1
    p = rng.normal(size=3)
    err = float(nk.rotation_error(R))
    assert abs(err - float(orthonormality_error(R))) < 1e-14
    for tol in (err, np.nextafter(err, 0.0), ROTATION_TOLERANCE):
        assert _python_rotation_ok(p, R, tol) == nk.pose_ok(p, R, tol) == (err <= tol)


@pytest.mark.parametrize("entry", [np.nan, np.inf, -np.inf, 1e200])
@pytest.mark.parametrize("where", [(0, 0), (1, 2), (2, 1)])
def test_python_and_compiled_checks_reject_non_finite(entry: float, where) -> None:
    from screwkin import _compiled as nk

    R = np.eye(3)
    R[where] = entry
    p = np.zeros(3)
    assert not _python_rotation_ok(p, R, ROTATION_TOLERANCE)
    assert not nk.pose_ok(p, R, ROTATION_TOLERANCE)
    q = np.array([0.0, entry, 0.0])
    expected = bool(np.isfinite(entry))
    assert _python_rotation_ok(q, np.eye(3), ROTATION_TOLERANCE) == expected
    assert nk.pose_ok(q, np.eye(3), ROTATION_TOLERANCE) == expected
