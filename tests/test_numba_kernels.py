"""The shared compiled kernels against numpy / the reference SO(3) helpers."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from screwkin import _compiled as nk
from screwkin.pose import exp_so3, log_so3, orthonormality_error

seeds = st.integers(min_value=0, max_value=2**32 - 1)


def buffers(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.empty((n, n)), np.empty(n, dtype=np.int64)


@given(seeds, st.integers(min_value=1, max_value=6))
def test_det_and_solve_match_numpy(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    b = rng.normal(size=n)
    work, perm = buffers(n)
    A0 = A.copy()
    d = nk.det(A, n, work, perm)
    assert np.array_equal(A, A0)  # det works on a copy
    assert abs(d - np.linalg.det(A)) <= 1e-12 * max(1.0, abs(d))
    LU = A.copy()
    d2, ratio = nk.lu(LU, n, perm)
    assert d2 == d and 0 < ratio <= 1
    x = np.empty(n)
    nk.lu_solve(LU, n, perm, b, x)
    np.testing.assert_allclose(A @ x, b, atol=1e-10 * np.abs(A).sum())


def test_lu_of_a_singular_matrix_gives_zero_without_dividing() -> None:
    A = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]])
    work, perm = buffers(3)
    d, ratio = nk.lu(A.copy(), 3, perm)
    assert d == 0.0 and ratio == 0.0
    assert nk.det(np.zeros((3, 3)), 3, work, perm) == 0.0


@given(seeds)
def test_cofactors_both_paths_match_det_times_inverse_transpose(seed: int) -> None:
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(6, 6))
    work, perm = buffers(6)
    sub = np.empty((5, 5))
    expected = np.linalg.det(M) * np.linalg.inv(M).T
    C_lu = np.empty((6, 6))
    d = nk.cofactors(M, C_lu, work, sub, perm)
    C_minors = np.empty((6, 6))
    nk.cofactors_by_minors(M, 6, C_minors, work, sub, perm)
    scale = np.abs(expected).max()
    assert abs(d - np.linalg.det(M)) <= 1e-12 * max(1.0, abs(d))
    np.testing.assert_allclose(C_lu, expected, atol=1e-10 * scale)
    np.testing.assert_allclose(C_minors, expected, atol=1e-10 * scale)


def test_cofactors_of_a_rank_five_matrix_span_its_null_space() -> None:
    rng = np.random.default_rng(4)
    M = rng.normal(size=(6, 6))
    M[5] = M[:5].T @ rng.normal(size=5)  # rank 5: adj(M) = C^T is rank 1, M adj(M) = 0
    work, perm = buffers(6)
    C = np.empty((6, 6))
    d = nk.cofactors(M, C, work, np.empty((5, 5)), perm)
    assert abs(d) < 1e-12
    assert np.abs(C).max() > 1e-3
    np.testing.assert_allclose(M @ C.T, 0.0, atol=1e-10 * np.abs(C).max())
    null = np.linalg.svd(M)[2][-1]
    k = int(np.argmax(np.abs(C.T).sum(axis=0)))
    col = C.T[:, k] / np.linalg.norm(C.T[:, k])
    assert abs(abs(col @ null) - 1) < 1e-9


@given(seeds, st.sampled_from([0.0, 1e-9, 1e-5, 1e-3, 1.0, 3.0]))
def test_exp_left_matches_exp_so3(seed: int, angle: float) -> None:
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    w = angle * axis / np.linalg.norm(axis)
    R = exp_so3(rng.normal(size=3))
    out = np.empty((3, 3))
    nk.exp_left(w, R, out)
    np.testing.assert_allclose(out, exp_so3(w) @ R, atol=1e-14)


@given(seeds, st.sampled_from([0.0, 1e-10, 1e-6, 0.1]))
def test_rotation_error_matches_orthonormality_error(seed: int, noise: float) -> None:
    rng = np.random.default_rng(seed)
    R = exp_so3(rng.normal(size=3)) + noise * rng.normal(size=(3, 3))
    assert abs(nk.rotation_error(R) - orthonormality_error(R)) < 1e-14
    R[1, 2] = np.nan
    assert nk.rotation_error(R) == np.inf


@given(
    w=st.lists(st.floats(-1, 1), min_size=3, max_size=3),
    angle=st.one_of(
        st.floats(0, 1e-5), st.floats(1e-5, 3.0), st.floats(3.1, np.pi - 1e-9), st.just(np.pi)
    ),
)
def test_log_so3_kernel_matches_log_so3(w: list[float], angle: float) -> None:
    """The compiled SO(3) log (the controller's pose error) against screwkin.pose.log_so3, over
    the three branches (series near 0, generic, axis from the symmetric part near pi)."""
    v = np.asarray(w)
    if np.linalg.norm(v) < 1e-6:
        v = np.array([0.3, -0.2, 0.9])
    v = v / np.linalg.norm(v) * angle
    R = exp_so3(v)
    out = np.empty(3)
    nk.log_so3(R, out)
    ref = log_so3(R)
    np.testing.assert_allclose(out, ref, atol=1e-12)
    if angle < np.pi - 1e-6:  # at pi the sign of the axis is a convention
        np.testing.assert_allclose(out, v, atol=1e-9)


@given(
    d=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=8),
    a=st.floats(0.1, 100.0),
    dt=st.floats(1e-4, 1e-2),
)
def test_braking_kernel_is_the_root_of_the_stopping_distance(
    d: list[float], a: float, dt: float
) -> None:
    """``braking(d)``: one tick at ``u`` then braking at ``a`` covers exactly ``|d|``."""
    dd = np.asarray(d, dtype=float)
    out = np.empty_like(dd)
    nk.braking_into(dd, np.full_like(dd, a), dt, out)
    u = np.abs(out)
    np.testing.assert_allclose(u * dt + u * u / (2 * a), np.abs(dd), rtol=1e-9, atol=1e-15)
    assert np.all(out[dd >= 0] >= 0) and np.all(out[dd < 0] <= 0)
    mirror = np.empty_like(dd)
    nk.braking_into(-dd, np.full_like(dd, a), dt, mirror)
    np.testing.assert_array_equal(mirror, -out)
    assert nk.braking(np.inf, a, dt) == np.inf and nk.braking(-np.inf, a, dt) == -np.inf
