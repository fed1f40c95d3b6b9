"""The compiled fast path of the Tsai-Tahmasebi model: special poses, errors, gradients.

The comparison on random poses of ``evaluate``, ``evaluate_batch``, the fast
``forward_kinematics`` and ``state_vector`` with the reference (numpy / CasADi) methods is the
shared parity harness, ``tests/test_model_parity.py``; this module checks the same agreement
(through the harness's :class:`Twin` check) at near-singular and unreachable poses, the analytic
margin gradients against central finite differences along left-increment twists, the error
paths and the argument handling. No timings here (see ``benchmarks/bench_tsai_tahmasebi.py``).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from test_model_parity import TT_MODELS, TT_TWIN, tt_pose

from screwkin.errors import ForwardKinematicsError, InvalidInputError, UnreachablePoseError
from screwkin.manipulators.tsai_tahmasebi import _compiled as _tt_fast
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi
from screwkin.pose import (
    ROTATION_TOLERANCE,
    Pose,
    _single_rotation_ok,
    exp_so3,
    orthonormality_error,
)

TOL = 1e-12
MODELS = TT_MODELS
_pose = tt_pose

vec3 = st.tuples(*[st.floats(-1.0, 1.0)] * 3).map(np.array)


def _margins(model: TsaiTahmasebi, pose: Pose) -> np.ndarray:
    s = model.evaluate(pose)
    return np.append(s.inverse_margins, s.forward_margin)


def _central_differences(model: TsaiTahmasebi, pose: Pose, h: float = 1e-6) -> np.ndarray:
    """``(4, 6)``: d[m_inv; m_fwd]/dt along each unit twist [omega; v_P] (left increments)."""
    cols = []
    for j in range(6):
        t = np.zeros(6)
        t[j] = 1.0
        cols.append(
            (_margins(model, pose.integrate(t, h)) - _margins(model, pose.integrate(t, -h)))
            / (2 * h)
        )
    return np.stack(cols, axis=1)


def _assert_matches_reference(model: TsaiTahmasebi, pose: Pose, grad_tol: float = 1e-9) -> None:
    TT_TWIN.check(model, pose, grad_tol)


# -- evaluate: values ------------------------------------------------------------------------


@given(st.sampled_from(range(len(MODELS))), vec3, vec3)
def test_unreachable_raises_the_reference_error(k: int, offset, rotvec) -> None:
    model = MODELS[k]
    pose = _pose(offset, rotvec, height=0.24)
    try:
        model.inverse_kinematics(pose)
    except UnreachablePoseError as ref:
        with pytest.raises(UnreachablePoseError) as fast:
            model.evaluate(pose)
        assert (fast.value.limb, str(fast.value)) == (ref.limb, str(ref))
        assert fast.value.miss == pytest.approx(ref.miss, abs=1e-15)
    else:
        _assert_matches_reference(model, pose)


def test_vertical_revolute_axis_raises() -> None:
    model = MODELS[0]
    # limb 0's axis e_0 = -u; a quarter turn about v makes it vertical
    pose = Pose(np.array([0.0, 0.0, 0.1]), exp_so3(np.array([0.0, np.pi / 2, 0.0])))
    with pytest.raises(UnreachablePoseError, match="vertical") as info:
        model.evaluate(pose)
    assert info.value.limb == 0


# -- near-singular poses ---------------------------------------------------------------------


@pytest.mark.parametrize("eps", [1e-3, 1e-6, 1e-9])
@pytest.mark.parametrize("k", [0, 1, 3])
def test_near_inverse_singularity(k: int, eps: float) -> None:
    """Limbs almost vertical (|B_z| -> L |w_z|): inverse margins -> 0."""
    model = MODELS[k]
    L = float(model.limb_lengths.min())
    pose = Pose(np.array([0.01, -0.01, L * (1 - eps)]), np.eye(3))
    s = model.evaluate(pose, gradients=True)
    assert np.isfinite(s.margin_gradients).all()
    assert s.inverse_margins.min() < 2 * np.sqrt(2 * eps)
    np.testing.assert_allclose(s.Jx, model.jacobians(pose)[0], rtol=0, atol=TOL)
    np.testing.assert_allclose(s.Jq, model.jacobians(pose)[1], rtol=0, atol=TOL)
    np.testing.assert_allclose(s.inverse_margins, model.inverse_margins(pose), rtol=0, atol=1e-11)
    assert abs(s.forward_margin - float(model.forward_margin(pose))) <= TOL


@pytest.mark.parametrize("yaw", [0.0, np.pi / 2])
def test_exact_inverse_singularity_uses_the_reference_pencil_fallback(yaw: float) -> None:
    """At |B_z| = L every limb is vertical; limb 0's n lies along y (yaw 0) or x (yaw 90 deg),
    where eqs. (10)-(11) are 0/0: both implementations take the same fallback line."""
    model = MODELS[0]
    pose = Pose(np.array([0.0, 0.0, 0.25]), exp_so3(np.array([0.0, 0.0, yaw])))
    s = model.evaluate(pose, gradients=True)
    Jx, Jq = model.jacobians(pose)
    np.testing.assert_allclose(s.Jx, Jx, rtol=0, atol=TOL)
    np.testing.assert_allclose(s.Jq, Jq, rtol=0, atol=TOL)
    np.testing.assert_allclose(s.inverse_margins, 0.0, atol=1e-12)
    assert np.isfinite(s.margin_gradients).all() and np.isfinite(s.Jx).all()


@pytest.mark.parametrize("delta", [0.0, 1e-7, 1e-4, 1e-2])
def test_near_forward_singularity_feet_under_the_centroid(delta: float) -> None:
    """The paper's second forward singularity (feet under the centroid, branches -1): the
    forward margin -> 0; at delta = 0 the gradient uses the explicit cofactors."""
    model = MODELS[2]
    z = np.sqrt(0.25**2 - 0.1**2)
    pose = Pose(np.array([0.0, 0.0, z]), exp_so3(np.array([delta, 0.5 * delta, 0.0])))
    s = model.evaluate(pose, gradients=True)
    assert s.forward_margin == pytest.approx(float(model.forward_margin(pose)), abs=TOL)
    assert np.isfinite(s.margin_gradients).all()
    if delta == 0.0:
        assert s.forward_margin < 1e-12
        # the fast gradient exists where the CasADi one is 0 * inf; |det M| is not smooth at 0,
        # so only the one-sided slopes are comparable: d m / dt >= 0 in every direction
        G = _central_differences(model, pose, h=1e-7)
        np.testing.assert_allclose(np.abs(s.margin_gradients[3]), np.abs(G[3]), atol=1e-6)
    else:
        _assert_matches_reference(model, pose, grad_tol=1e-8)


# -- gradients -------------------------------------------------------------------------------


@given(st.sampled_from(range(len(MODELS))), vec3, vec3)
def test_gradients_match_finite_differences(k: int, offset, rotvec) -> None:
    model = MODELS[k]
    pose = _pose(offset, rotvec)
    try:
        s = model.evaluate(pose, gradients=True)
    except UnreachablePoseError:
        assume(False)
    assume(s.inverse_margins.min() > 0.05 and s.forward_margin > 0.01)
    G = _central_differences(model, pose)
    np.testing.assert_allclose(s.margin_gradients, G, rtol=0, atol=1e-6 * max(1, np.abs(G).max()))


# -- batch ------------------------------------------------------------------------------------


def test_batch_with_one_shared_rotation_and_bad_input() -> None:
    model = MODELS[0]
    P = np.array([[0.0, 0.0, 0.2], [0.1, 0.0, 0.19], [0.0, 0.0, 0.3]])
    R = exp_so3(np.array([0.1, 0.0, 0.0]))
    out = model.evaluate_batch(P, R)
    np.testing.assert_array_equal(out.reachable, [True, True, False])
    ref = model.evaluate_batch(P, np.broadcast_to(R, (3, 3, 3)))
    np.testing.assert_array_equal(out.q, ref.q)
    bad = P.copy()
    bad[1, 2] = np.nan
    with pytest.raises(InvalidInputError, match=r"positions\[1\]"):
        model.evaluate_batch(bad, R)
    Rs = np.stack([R, 1.01 * R, R])
    with pytest.raises(InvalidInputError, match=r"rotations\[1\].*not a rotation"):
        model.evaluate_batch(P, Rs)
    Rs[2, 0, 0] = np.inf
    Rs[1] = R
    with pytest.raises(InvalidInputError, match=r"rotations\[2\]"):
        model.evaluate_batch(P, Rs)
    with pytest.raises(InvalidInputError, match="positions"):
        model.evaluate_batch(P[:, :2], R)
    with pytest.raises(InvalidInputError, match="rotations"):
        model.evaluate_batch(P, np.eye(3)[None].repeat(2, 0))
    empty = model.evaluate_batch(np.zeros((0, 3)), R)
    assert empty.q.shape == (0, 6) and empty.reachable.shape == (0,)


# -- forward kinematics ----------------------------------------------------------------------


def test_forward_kinematics_errors_are_the_reference_errors() -> None:
    model = MODELS[0]
    pose = Pose(np.array([0.01, 0.0, 0.18]), np.eye(3))
    q = model.inverse_kinematics(pose)
    far = q.copy()
    far[0] += 2.0  # feet too far apart: no assembly
    cases = [(far, pose, 50), (q, Pose(np.array([0.05, 0.0, 0.1]), exp_so3([0.5, 0, 0])), 1)]
    for qq, guess, iters in cases:
        with pytest.raises(ForwardKinematicsError) as ref:
            model.forward_kinematics(qq, guess, max_iterations=iters, fast=False)
        with pytest.raises(ForwardKinematicsError) as fast:
            model.forward_kinematics(qq, guess, max_iterations=iters)
        assert str(fast.value) == str(ref.value)
        assert _tt_fast.solve_forward(model, qq, guess, 1e-12, iters) is None
    # an assembly in other branches: the model with the matching branches solves it
    other = model.with_branches((-1, 1, 1))
    q_other = other.inverse_kinematics(pose)
    with pytest.raises(ForwardKinematicsError, match="branches"):
        model.forward_kinematics(q_other, pose)
    sol = other.forward_kinematics(q_other, pose)
    np.testing.assert_allclose(sol.position, pose.position, atol=1e-12)
    with pytest.raises(InvalidInputError):
        model.forward_kinematics(np.full(6, np.nan), pose)


# -- argument handling -----------------------------------------------------------------------


def test_evaluate_rejects_batches_and_non_poses_like_the_reference() -> None:
    model = MODELS[0]
    batch = Pose(np.tile([0.0, 0.0, 0.2], (2, 1)), np.stack([np.eye(3)] * 2))
    with pytest.raises(InvalidInputError):
        model.evaluate(batch)
    with pytest.raises(InvalidInputError):
        model.evaluate((np.zeros(3), np.eye(3)))
    # a non-contiguous rotation is accepted (copied for the kernel)
    R = exp_so3(np.array([0.1, 0.2, 0.3]))
    pose = Pose(np.array([0.0, 0.0, 0.2]), np.asfortranarray(R))
    np.testing.assert_allclose(model.evaluate(pose).Jx, model.jacobians(pose)[0], atol=TOL)


def test_geometry_is_packed_once_read_only_and_follows_with_branches() -> None:
    model = TsaiTahmasebi.symmetric()
    g = _tt_fast.geometry(model)
    assert _tt_fast.geometry(model) is g and g.shape == (_tt_fast.GEOMETRY_SIZE,)
    assert not g.flags.writeable
    expected = _tt_fast.pack_geometry(
        model.platform_points,
        model.revolute_axes,
        model.limb_lengths,
        model.sigma,
        model.kappa,
        model.characteristic_length,
    )
    np.testing.assert_array_equal(g, expected)
    flipped = model.with_branches((-1, -1, -1))
    pose = Pose(np.array([0.0, 0.0, 0.2]), np.eye(3))
    assert not np.allclose(model.evaluate(pose).q, flipped.evaluate(pose).q)


def test_fast_paths_do_not_write_onto_the_model() -> None:
    model = TsaiTahmasebi.symmetric()
    attributes = dict(vars(model))
    pose = Pose(np.array([0.01, 0.0, 0.2]), exp_so3(np.array([0.1, 0.0, 0.05])))
    model.evaluate(pose, gradients=True)
    model.state_vector(pose)
    model.evaluate_batch(pose.position[None], pose.rotation)
    model.forward_kinematics(model.inverse_kinematics(pose), pose)
    assert vars(model).keys() == attributes.keys()
    assert all(vars(model)[k] is v for k, v in attributes.items())


def test_thresholds_are_defined_once_for_both_paths() -> None:
    """The reference and the compiled twin import their shared thresholds from geometry."""
    from screwkin.manipulators.tsai_tahmasebi import assembly, geometry
    from screwkin.manipulators.tsai_tahmasebi import model as tsai_tahmasebi

    for name in ("PENCIL_EPS", "REACH_ROUNDING", "VERTICAL_AXIS_EPS"):
        assert getattr(tsai_tahmasebi, name) is getattr(geometry, name)
        assert getattr(_tt_fast, name) is getattr(geometry, name)
    # the reference forward kinematics (assembly) and the compiled one share the branch check
    assert assembly.branch_gap_tolerance is _tt_fast.branch_gap_tolerance
    assert _tt_fast.branch_gap_tolerance is geometry.branch_gap_tolerance
    for name in ("NZ_FLOOR", "REASON_MISS", "REASON_VERTICAL_AXIS"):
        assert getattr(_tt_fast, name) is getattr(geometry, name)
    Lc, res = 0.1, 1e-13
    assert geometry.branch_gap_tolerance(Lc, res) == 1e-8 * Lc + 1e3 * res


# -- the compiled single-pose check in Pose --------------------------------------------------


@given(st.floats(-12, -4), st.integers(0, 2**31 - 1))
def test_fast_rotation_check_agrees_with_orthonormality_error(log_eps: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    R = exp_so3(rng.normal(size=3)) + 10**log_eps * rng.normal(size=(3, 3))
    p = rng.normal(size=3)
    expected = float(orthonormality_error(R)) <= ROTATION_TOLERANCE
    assert _single_rotation_ok(p, R, ROTATION_TOLERANCE) == expected
    if expected:
        held = Pose(p, R).rotation
        assert np.array_equal(held, R) and not held.flags.writeable
    else:
        with pytest.raises(InvalidInputError, match="not a rotation"):
            Pose(p, R)


def test_fast_rotation_check_rejects_non_finite() -> None:
    R = np.eye(3)
    assert not _single_rotation_ok(np.array([np.nan, 0, 0]), R, ROTATION_TOLERANCE)
    R2 = R.copy()
    R2[1, 1] = np.inf
    assert not _single_rotation_ok(np.zeros(3), R2, ROTATION_TOLERANCE)
    with pytest.raises(InvalidInputError, match="position"):
        Pose(np.array([np.nan, 0, 0]), R)
    with pytest.raises(InvalidInputError, match="rotation"):
        Pose(np.zeros(3), R2)


# -- agreement at the reach limit ----------------------------------------------------------------


@pytest.mark.parametrize("back", [0.0, 1e-15, 1e-12, 1e-9, 1e-6])
def test_compiled_and_reference_feet_at_the_reach_limit(back: float) -> None:
    """``cos(phi) = sqrt(1 - sin^2 phi)`` has an infinite slope where a limb is fully stretched
    (``cos phi = 0``): a rounding difference of a few ulps in ``sin phi`` between the two paths
    becomes ``L sqrt(eps) ~ 4e-9 L`` in the feet there, and ``L eps / cos(phi)`` near it. The
    documented bound, ``|dq| <= 1e-14 + 4 L eps / max(cos phi, sqrt(eps))``, is checked on poses
    at the limit of one limb (``B_iz = L_i |z x s6_i|``) and ``back`` metres inside it."""
    eps = np.finfo(float).eps
    rng = np.random.default_rng(0)
    checked = 0
    for model in MODELS:
        for _ in range(60):
            R = exp_so3(rng.uniform(-0.3, 0.3, 3))
            i = int(rng.integers(3))
            s6 = R @ model.revolute_axes[i]
            L = float(model.limb_lengths[i])
            z = L * np.hypot(s6[0], s6[1]) - (R @ model.platform_points[i])[2] - back
            pose = Pose(np.r_[rng.uniform(-0.03, 0.03, 2), z], R)
            try:
                q_ref = model.inverse_kinematics(pose)
            except UnreachablePoseError:  # another limb cannot reach this pose
                continue
            cos_phi = np.sqrt(np.maximum(model.reach_arguments(pose), 0.0))
            bound = 1e-14 + 4 * model.limb_lengths * eps / np.maximum(cos_phi, np.sqrt(eps))
            q_fast = model.evaluate(pose).q
            q_batch = model.evaluate_batch(pose.position[None], pose.rotation[None]).q[0]
            for q in (q_fast, q_batch):
                dq = np.abs(q - q_ref).reshape(3, 2).max(axis=1)
                assert np.all(dq <= bound), (dq, bound)
            checked += 1
    assert checked > 50
