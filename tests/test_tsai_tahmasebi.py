"""Tsai-Tahmasebi model: IK, FK, Jacobians, margins, CasADi agreement and bad input.

Every check compares with a computation that does not share the code under test: loop-closure
residuals written out here, finite differences of the IK along left-increment twists, the general
``Limb`` assembly of the core, and the margins recomputed with mixed pencil bases.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from screwkin import Pose, parallel_jacobians
from screwkin.errors import (
    DegenerateGeometryError,
    ForwardKinematicsError,
    InvalidInputError,
    ScrewkinError,
    UnreachablePoseError,
)
from screwkin.manipulators import TsaiTahmasebi
from screwkin.pose import exp_so3
from screwkin.singularity import pencil_margin

SYM = TsaiTahmasebi.symmetric()
HOME = Pose([0.0, 0.0, 0.2], np.eye(3))


def general_model(branches=(1, 1, 1)) -> TsaiTahmasebi:
    """An asymmetric design: uneven triangle, non-tangential axes, unequal limbs."""
    b = np.array([[0.02, 0.11, 0.0], [-0.1, -0.04, 0.0], [0.09, -0.06, 0.0]])
    th = np.deg2rad([100.0, 200.0, 345.0])
    e = np.stack([-np.sin(th), np.cos(th), np.zeros(3)], axis=-1) * np.array([[1.0], [2.0], [0.5]])
    return TsaiTahmasebi(b, e, [0.24, 0.27, 0.22], branches)


GEN = general_model()
MODELS = [SYM, SYM.with_branches((1, -1, 1)), GEN, general_model((-1, 1, -1))]


def random_pose(rng: np.random.Generator, tilt: float = 0.35) -> Pose:
    p = np.array([*rng.uniform(-0.04, 0.04, 2), rng.uniform(0.08, 0.2)])
    return Pose.from_rotvec(p, rng.uniform(-tilt, tilt, 3))


def reachable_poses(model: TsaiTahmasebi, n: int, seed: int, margin: float = 0.1) -> list[Pose]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        pose = random_pose(rng)
        try:
            m_inv = model.inverse_margins(pose)
        except UnreachablePoseError:
            continue
        if m_inv.min() > margin and model.forward_margin(pose) > margin:
            out.append(pose)
    return out


def move(pose: Pose, twist: np.ndarray, t: float) -> Pose:
    """Left increment: ``R <- exp(t [omega]x) R``, ``p <- p + t v``."""
    return Pose(pose.position + t * twist[3:], exp_so3(t * twist[:3]) @ pose.rotation)


def closure_residual(model: TsaiTahmasebi, pose: Pose, q: np.ndarray) -> np.ndarray:
    """Independent loop closure: |B - A| - L and (B - A) . s6 per limb."""
    A = np.column_stack([q.reshape(3, 2), np.zeros(3)])
    out = []
    for i in range(3):
        B = pose.position + pose.rotation @ model.platform_points[i]
        s6 = pose.rotation @ model.revolute_axes[i]
        out += [np.linalg.norm(B - A[i]) - model.limb_lengths[i], (B - A[i]) @ s6]
    return np.array(out)


# -- construction -------------------------------------------------------------------------------


def test_symmetric_design_matches_spec() -> None:
    th = np.deg2rad([90, 210, 330])
    np.testing.assert_allclose(SYM.platform_points[:, 0], 0.1 * np.cos(th), atol=1e-15)
    np.testing.assert_allclose(SYM.revolute_axes[:, 1], np.cos(th), atol=1e-15)
    np.testing.assert_array_equal(SYM.kappa, [-1, -1, -1])
    assert SYM.characteristic_length == pytest.approx(0.1)
    assert (SYM.n_motors, SYM.n_limbs) == (6, 3)
    other = SYM.with_branches((-1, 1, -1))
    assert other.branches == (-1, 1, -1)
    np.testing.assert_array_equal(other.platform_points, SYM.platform_points)


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"limb_lengths": [0.2, -0.1, 0.2]}, InvalidInputError),
        ({"limb_lengths": [0.2, np.nan, 0.2]}, InvalidInputError),
        ({"limb_lengths": [0.2, 0.2]}, InvalidInputError),
        ({"branches": (1, 0, 1)}, InvalidInputError),
        ({"branches": (1, 1)}, InvalidInputError),
        ({"revolute_axes": [[0, 0, 0], [1, 0, 0], [0, 1, 0]]}, InvalidInputError),
        ({"revolute_axes": [[0, 0.5, 1], [1, 0, 0], [0, 1, 0]]}, InvalidInputError),
        ({"platform_points": [[0, 0.1, 0.01], [0.1, 0, 0], [0, -0.1, 0]]}, InvalidInputError),
        ({"platform_points": [[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]}, DegenerateGeometryError),
        ({"platform_points": np.zeros((2, 3))}, InvalidInputError),
        ({"characteristic_length": 0.0}, InvalidInputError),
    ],
)
def test_constructor_validates(kwargs: dict, error: type) -> None:
    args = {
        "platform_points": SYM.platform_points,
        "revolute_axes": SYM.revolute_axes,
        "limb_lengths": SYM.limb_lengths,
    }
    args.update(kwargs)
    with pytest.raises(error):
        TsaiTahmasebi(**args)


def test_model_parameters_are_read_only_copies() -> None:
    """The reference path, the loop closure and the compiled path's packed vector all read the
    parameters: changing one in place must be impossible (it once made evaluate(fast=True) and
    evaluate(fast=False) disagree silently), and so must changing them through the inputs."""
    b = GEN.platform_points.copy()
    e = GEN.revolute_axes.copy()
    L = np.array([0.24, 0.27, 0.22])
    model = TsaiTahmasebi(b, e, L)
    pose = reachable_poses(model, 1, seed=3)[0]
    before = model.evaluate(pose, gradients=True)
    for name in ("platform_points", "revolute_axes", "limb_lengths", "sigma", "kappa"):
        arr = getattr(model, name)
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 0.3
    b[0, 0] += 0.01
    e[1, 1] = 0.5
    L[0] = 0.3
    np.testing.assert_array_equal(model.limb_lengths, [0.24, 0.27, 0.22])
    fast = model.evaluate(pose, gradients=True)
    ref = model.evaluate(pose, fast=False)  # (no gradients: building their Function is slow)
    np.testing.assert_array_equal(fast.q, before.q)
    np.testing.assert_array_equal(fast.margin_gradients, before.margin_gradients)
    np.testing.assert_allclose(fast.q, ref.q, atol=1e-12)
    np.testing.assert_allclose(fast.Jx, ref.Jx, atol=1e-12)
    assert fast.forward_margin == pytest.approx(ref.forward_margin, abs=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"limb_length": "x"},
        {"limb_length": None},
        {"limb_length": -0.2},
        {"limb_length": np.nan},
        {"platform_radius": "x"},
        {"platform_radius": 0.0},
    ],
)
def test_symmetric_validates_lengths(kwargs: dict) -> None:
    (name,) = kwargs
    with pytest.raises(InvalidInputError, match=name):
        TsaiTahmasebi.symmetric(**kwargs)


def test_docstrings_have_no_escape_characters() -> None:
    """Maths in docstrings must reach the reader as written: a non-raw docstring with ``\\b``,
    ``\\t`` or ``\\f`` in LaTeX turns into a backspace, tab or form feed."""
    import inspect

    import screwkin._compiled
    import screwkin.pose
    import screwkin.workspace
    from screwkin.manipulators.tsai_tahmasebi import _compiled as _tt_fast
    from screwkin.manipulators.tsai_tahmasebi import model as tsai_tahmasebi

    modules = (tsai_tahmasebi, _tt_fast, screwkin.pose, screwkin.workspace, screwkin._compiled)
    docs = {}
    for mod in modules:
        docs[mod.__name__] = mod.__doc__
        for name, obj in vars(mod).items():
            if getattr(obj, "__module__", None) != mod.__name__:
                continue
            docs[f"{mod.__name__}.{name}"] = inspect.getdoc(obj)
            if inspect.isclass(obj):
                for attr, member in vars(obj).items():
                    docs[f"{mod.__name__}.{name}.{attr}"] = inspect.getdoc(member)
    assert "screwkin.manipulators.tsai_tahmasebi.model.TsaiTahmasebi.forward_margin" in docs
    bad = [k for k, d in docs.items() if d and any(c in d for c in "\b\t\f\v\r\a\x00")]
    assert bad == []


def test_characteristic_length_is_circumradius() -> None:
    b = GEN.platform_points
    # circumcentre by solving the perpendicular-bisector equations
    M = 2 * np.array([b[1, :2] - b[0, :2], b[2, :2] - b[0, :2]])
    rhs = np.array(
        [b[1, :2] @ b[1, :2] - b[0, :2] @ b[0, :2], b[2, :2] @ b[2, :2] - b[0, :2] @ b[0, :2]]
    )
    c = np.linalg.solve(M, rhs)
    assert GEN.characteristic_length == pytest.approx(np.linalg.norm(b[0, :2] - c), rel=1e-12)


# -- inverse kinematics -------------------------------------------------------------------------


def test_home_pose_values() -> None:
    # level platform at 0.2 m: sin(phi) = 0.8, the foot 0.15 m further out than B_i
    q = SYM.inverse_kinematics(HOME)
    th = np.deg2rad([90, 210, 330])
    np.testing.assert_allclose(
        q, (0.25 * np.stack([np.cos(th), np.sin(th)], -1)).ravel(), atol=1e-15
    )
    np.testing.assert_allclose(SYM.inverse_margins(HOME), 0.6, atol=1e-15)


@pytest.mark.parametrize("model", MODELS)
def test_ik_satisfies_loop_closure(model: TsaiTahmasebi) -> None:
    for pose in reachable_poses(model, 10, seed=1, margin=0.0):
        q = model.inverse_kinematics(pose)
        np.testing.assert_allclose(closure_residual(model, pose, q), 0.0, atol=1e-14)


def test_branches_put_feet_on_either_side() -> None:
    out, inward = SYM, SYM.with_branches((-1, -1, -1))
    for pose in [HOME, *reachable_poses(inward, 5, seed=2, margin=0.05)]:
        qa, qb = out.inverse_kinematics(pose), inward.inverse_kinematics(pose)
        np.testing.assert_allclose(closure_residual(inward, pose, qb), 0.0, atol=1e-14)
        assert np.all(np.linalg.norm((qa - qb).reshape(3, 2), axis=1) > 1e-3)
    # level platform: branch +1 splays out, -1 in
    B = HOME.position + SYM.platform_points
    o = SYM.platform_points / 0.1
    Aa = np.column_stack([out.inverse_kinematics(HOME).reshape(3, 2), np.zeros(3)])
    Ab = np.column_stack([inward.inverse_kinematics(HOME).reshape(3, 2), np.zeros(3)])
    assert np.all(np.einsum("ij,ij->i", Aa - B, o) > 0)
    assert np.all(np.einsum("ij,ij->i", Ab - B, o) < 0)


@pytest.mark.parametrize("model", MODELS)
def test_batched_ik_equals_single(model: TsaiTahmasebi) -> None:
    poses = reachable_poses(model, 6, seed=3, margin=0.0)
    batch = Pose(np.stack([p.position for p in poses]), np.stack([p.rotation for p in poses]))
    q = model.inverse_kinematics(batch)
    assert q.shape == (6, 6)
    for k, pose in enumerate(poses):
        np.testing.assert_array_equal(q[k], model.inverse_kinematics(pose))
    Jx, Jq = model.jacobians(batch)
    assert Jx.shape == Jq.shape == (6, 6, 6)
    np.testing.assert_allclose(Jx[2], model.jacobians(poses[2])[0], atol=1e-15)
    np.testing.assert_allclose(model.forward_margin(batch)[4], model.forward_margin(poses[4]))
    G = model.margin_gradients(batch)
    np.testing.assert_allclose(G[1], model.margin_gradients(poses[1]), atol=1e-14)


def test_unreachable_pose_names_limb_and_miss() -> None:
    R = exp_so3(np.array([0.4, 0.0, 0.0]))
    pose = Pose([0.0, 0.0, 0.26], R)  # limb 0 is lifted highest by this tilt
    with pytest.raises(UnreachablePoseError) as info:
        SYM.inverse_kinematics(pose)
    err = info.value
    B = pose.position + R @ SYM.platform_points[err.limb]
    s6 = R @ SYM.revolute_axes[err.limb]
    expected = abs(B[2]) - 0.25 * np.hypot(s6[0], s6[1])
    assert err.limb == 0
    assert err.miss == pytest.approx(expected, rel=1e-12)
    assert f"{expected:.4g}" in str(err)
    batch = Pose(np.stack([HOME.position, pose.position]), np.stack([np.eye(3), R]))
    with pytest.raises(UnreachablePoseError, match="pose 1 of the batch"):
        SYM.inverse_kinematics(batch)


def test_vertical_revolute_axis_is_unreachable() -> None:
    pose = Pose.from_rotvec([0.0, 0.0, 0.1], [0.0, np.pi / 2, 0.0])  # limb 0's axis -x -> +z
    with pytest.raises(UnreachablePoseError, match="vertical") as info:
        SYM.inverse_kinematics(pose)
    assert info.value.limb == 0


@pytest.mark.parametrize(
    "bad",
    [
        lambda: Pose([0, 0, 0.2], np.eye(3) * 1.01),
        lambda: Pose([0, 0, np.nan], np.eye(3)),
        lambda: Pose([0, 0], np.eye(3)),
        lambda: SYM.inverse_kinematics(np.zeros(3)),
        lambda: SYM.jacobians([0, 0, 0.2]),
        lambda: SYM.forward_kinematics(np.zeros(5), HOME),
        lambda: SYM.forward_kinematics(np.full(6, np.nan), HOME),
        lambda: SYM.forward_kinematics(SYM.inverse_kinematics(HOME), np.eye(3)),
        lambda: SYM.singularity(Pose(np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)))),
        lambda: SYM.singularity(Pose(ca.SX.sym("p", 3), ca.SX.sym("R", 3, 3))),
        lambda: SYM.evaluate(Pose(np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)))),
        lambda: SYM.loop_closure_jacobians(Pose(ca.SX.sym("p", 3), ca.SX.sym("R", 3, 3))),
        lambda: SYM.loop_closure_jacobians((np.zeros(3), np.eye(3))),
    ],
)
def test_bad_input_raises_package_error(bad) -> None:
    with pytest.raises(InvalidInputError):
        bad()


@pytest.mark.parametrize("call", ["inverse_kinematics", "singularity", "evaluate", "limbs"])
def test_non_pose_message_says_how_to_build_one(call: str) -> None:
    with pytest.raises(InvalidInputError, match=r"expected a screwkin\.Pose, got tuple.*Pose\("):
        getattr(SYM, call)((np.zeros(3), np.eye(3)))


@pytest.mark.parametrize("call", ["singularity", "evaluate"])
def test_batched_pose_message_names_the_call(call: str) -> None:
    batch = Pose(np.tile([0.0, 0.0, 0.2], (2, 1)), np.tile(np.eye(3), (2, 1, 1)))
    with pytest.raises(InvalidInputError, match=rf"{call}\(\) takes one numeric pose"):
        getattr(SYM, call)(batch)


# -- Jacobians ----------------------------------------------------------------------------------


def ik_velocity_fd(model: TsaiTahmasebi, pose: Pose, twist: np.ndarray, h: float = 1e-6):
    qp = model.inverse_kinematics(move(pose, twist, h))
    qm = model.inverse_kinematics(move(pose, twist, -h))
    return (qp - qm) / (2 * h)


@pytest.mark.parametrize("model", MODELS)
def test_jacobians_closed_form_vs_limb_assembly_vs_finite_differences(model) -> None:
    rng = np.random.default_rng(4)
    for pose in reachable_poses(model, 5, seed=5):
        Jx, Jq = model.jacobians(pose)
        np.testing.assert_array_equal(Jq, np.diag(np.diag(Jq)))
        closed = np.linalg.solve(Jq, Jx)
        Gx, Gq = parallel_jacobians(model.limbs(pose))
        np.testing.assert_allclose(np.linalg.solve(Gq, Gx), closed, atol=1e-11)
        for _ in range(3):
            twist = rng.normal(size=6)
            np.testing.assert_allclose(
                closed @ twist, ik_velocity_fd(model, pose, twist), atol=1e-7
            )


def test_jacobian_rows_are_reciprocal_lines_through_the_feet() -> None:
    for pose in reachable_poses(GEN, 5, seed=6):
        Jx, Jq = GEN.jacobians(pose)
        A = np.column_stack([GEN.inverse_kinematics(pose).reshape(3, 2), np.zeros(3)])
        for k in range(6):
            s, m = Jx[k, 3:], Jx[k, :3]
            assert np.linalg.norm(s) == pytest.approx(1.0)
            np.testing.assert_allclose(m, np.cross(A[k // 2] - pose.position, s), atol=1e-15)
            # reciprocal to the other motor: s_r1 . y = 0, s_r2 . x = 0
            assert abs(s[1 - k % 2]) < 1e-15
            assert Jq[k, k] == pytest.approx(s[k % 2], abs=1e-15)


def test_joint_screws_are_unit_and_s4_normalised() -> None:
    for pose in reachable_poses(GEN, 3, seed=7):
        for screws in GEN.joint_screws(pose):
            S = np.array(screws)
            np.testing.assert_allclose(np.linalg.norm(S[:, :3], axis=1)[2:], 1.0, atol=1e-14)
            np.testing.assert_allclose(np.linalg.norm(S[:2, 3:], axis=1), 1.0)
            triple = np.linalg.det(S[2:5, :3])
            assert abs(triple) > 1e-2


def test_limb_along_x_switches_spherical_triple() -> None:
    # planar pose rotated 90 deg about z: limb 0 lies along the base x axis
    pose = Pose.from_rotvec([0.0, 0.0, 0.0], [0.0, 0.0, np.pi / 2])
    screws = np.array(SYM.joint_screws(pose)[0])
    assert abs(abs(screws[4, 0]) - 1.0) < 1e-12  # s5 along x
    np.testing.assert_allclose(screws[2, :3], [0, 1, 0])  # s3 = y instead of x
    assert abs(np.linalg.det(screws[2:5, :3])) == pytest.approx(1.0)
    Jx, Jq = SYM.jacobians(pose)
    Gx, Gq = parallel_jacobians(SYM.limbs(pose))
    np.testing.assert_allclose(np.linalg.solve(Gq, Gx), np.linalg.solve(Jq, Jx), atol=1e-11)


# -- margins ------------------------------------------------------------------------------------


def base_change(pose: Pose, angle: float, shift) -> Pose:
    Rz = exp_so3(np.array([0.0, 0.0, angle]))
    return Pose(Rz @ pose.position + np.append(shift, 0.0), Rz @ pose.rotation)


@pytest.mark.parametrize("model", MODELS)
def test_margins_invariant_under_base_rotation_about_z_and_shift(model) -> None:
    rng = np.random.default_rng(8)
    for pose in reachable_poses(model, 5, seed=9, margin=0.02):
        moved = base_change(pose, rng.uniform(-np.pi, np.pi), rng.uniform(-1, 1, 2))
        np.testing.assert_allclose(
            model.inverse_margins(moved), model.inverse_margins(pose), atol=1e-13
        )
        assert model.forward_margin(moved) == pytest.approx(model.forward_margin(pose), abs=1e-13)


@pytest.mark.parametrize("model", MODELS)
def test_forward_margin_independent_of_pencil_basis(model) -> None:
    rng = np.random.default_rng(10)
    Lc = model.characteristic_length
    for pose in reachable_poses(model, 5, seed=11, margin=0.02):
        ref = model.forward_margin(pose)
        blocks = model.forward_rows(pose)
        for _ in range(3):
            mixed = []
            for ra, rb in blocks:
                T = rng.normal(size=(2, 2))
                mixed.append((T[0, 0] * ra + T[0, 1] * rb, T[1, 0] * ra + T[1, 1] * rb))
            assert pencil_margin(mixed) == pytest.approx(ref, rel=1e-10)
        # the paper's own lines (rows of J_x, moments over Lc) give the same value
        Jx, _ = model.jacobians(pose)
        rows = np.column_stack([Jx[:, :3] / Lc, Jx[:, 3:]])
        paper = pencil_margin([(rows[2 * i], rows[2 * i + 1]) for i in range(3)])
        assert paper == pytest.approx(ref, rel=1e-10)


def test_forward_margin_by_definition() -> None:
    """Recompute the margin from its definition with the limb plane built independently."""
    for pose in reachable_poses(GEN, 3, seed=12):
        q = GEN.inverse_kinematics(pose)
        A = np.column_stack([q.reshape(3, 2), np.zeros(3)])
        rows, gram = [], 1.0
        for i in range(3):
            B = pose.position + pose.rotation @ GEN.platform_points[i]
            s6 = pose.rotation @ GEN.revolute_axes[i]
            # any two independent directions in the plane of A_i, B_i and s6
            block = []
            for s in (B - A[i] + 0.3 * s6, s6 - 2 * (B - A[i])):
                block.append(
                    np.r_[np.cross(A[i] - pose.position, s) / GEN.characteristic_length, s]
                )
            block = np.array(block)
            rows += list(block)
            gram *= np.sqrt(np.linalg.det(block @ block.T))
        assert GEN.forward_margin(pose) == pytest.approx(abs(np.linalg.det(rows)) / gram, rel=1e-10)


@given(
    xy=st.tuples(*[st.floats(-0.06, 0.06)] * 2),
    z=st.floats(-0.24, 0.24),
    rotvec=st.tuples(*[st.floats(-0.8, 0.8)] * 3),
    branches=st.tuples(*[st.sampled_from([1, -1])] * 3),
)
def test_margins_in_unit_interval_and_finite(xy, z, rotvec, branches) -> None:
    model = SYM.with_branches(branches)
    pose = Pose.from_rotvec([*xy, z], rotvec)
    try:
        q = model.inverse_kinematics(pose)
    except UnreachablePoseError:
        assume(False)
        return
    m_inv = model.inverse_margins(pose)
    m_fwd = model.forward_margin(pose)
    assert np.all((m_inv >= 0) & (m_inv <= 1 + 1e-15))
    assert 0 <= m_fwd <= 1 + 1e-12
    Jx, Jq = model.jacobians(pose)
    state = model.evaluate(pose, gradients=True)
    for arr in (q, Jx, Jq, state.margin_gradients):
        assert np.all(np.isfinite(arr))
    np.testing.assert_allclose(closure_residual(model, pose, q), 0.0, atol=1e-13)


@pytest.mark.parametrize("model", MODELS)
def test_margin_gradients_match_finite_differences(model) -> None:
    rng = np.random.default_rng(13)

    def margins(pose: Pose) -> np.ndarray:
        return np.append(model.inverse_margins(pose), model.forward_margin(pose))

    for pose in reachable_poses(model, 4, seed=14):
        G = model.margin_gradients(pose)
        assert G.shape == (4, 6)
        for _ in range(3):
            twist = rng.normal(size=6)
            h = 1e-6
            fd = (margins(move(pose, twist, h)) - margins(move(pose, twist, -h))) / (2 * h)
            np.testing.assert_allclose(G @ twist, fd, atol=1e-7)


# -- numpy vs CasADi ----------------------------------------------------------------------------


@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
@pytest.mark.parametrize("model", [MODELS[1], MODELS[3]])
def test_numpy_and_casadi_agree(model, sym) -> None:
    p, R = sym.sym("p", 3), sym.sym("R", 3, 3)
    spose = Pose(p, R)
    Jx, Jq = model.jacobians(spose)
    f = ca.Function(
        "f",
        [p, R],
        [
            model.inverse_kinematics(spose),
            Jx,
            Jq,
            model.inverse_margins(spose),
            model.forward_margin(spose),
        ],
    )
    fns = model.margin_functions()
    assert model.margin_functions() is fns  # cached
    for pose in reachable_poses(model, 4, seed=15, margin=0.02):
        out = [np.asarray(o) for o in f(pose.position, pose.rotation)]
        Jx_n, Jq_n = model.jacobians(pose)
        np.testing.assert_allclose(out[0].ravel(), model.inverse_kinematics(pose), atol=1e-12)
        np.testing.assert_allclose(out[1], Jx_n, atol=1e-12)
        np.testing.assert_allclose(out[2], Jq_n, atol=1e-12)
        np.testing.assert_allclose(out[3].ravel(), model.inverse_margins(pose), atol=1e-12)
        assert out[4].item() == pytest.approx(model.forward_margin(pose), abs=1e-12)
        m = np.asarray(fns.margins(pose.position, pose.rotation)).ravel()
        np.testing.assert_allclose(m[:3], model.inverse_margins(pose), atol=1e-12)
        assert m[3] == pytest.approx(model.forward_margin(pose), abs=1e-12)


def test_evaluate_matches_individual_calls() -> None:
    for pose in reachable_poses(GEN, 3, seed=16):
        s = GEN.evaluate(pose, gradients=True, fast=False)
        Jx, Jq = GEN.jacobians(pose)
        np.testing.assert_array_equal(s.q, GEN.inverse_kinematics(pose))
        np.testing.assert_array_equal(s.Jx, Jx)
        np.testing.assert_array_equal(s.Jq, Jq)
        np.testing.assert_array_equal(s.inverse_margins, GEN.inverse_margins(pose))
        assert s.forward_margin == GEN.forward_margin(pose)
        np.testing.assert_array_equal(s.margin_gradients, GEN.margin_gradients(pose))
        assert GEN.evaluate(pose, fast=False).margin_gradients is None


# -- forward kinematics -------------------------------------------------------------------------


@pytest.mark.parametrize("fast", [True, False])
@pytest.mark.parametrize("model", MODELS)
def test_fk_inverts_ik_from_a_nearby_guess(model, fast: bool) -> None:
    rng = np.random.default_rng(17)
    for pose in reachable_poses(model, 5, seed=18, margin=0.05):
        q = model.inverse_kinematics(pose)
        guess = move(pose, rng.normal(size=6), 0.02)
        sol = model.forward_kinematics(q, guess, fast=fast)
        np.testing.assert_allclose(sol.position, pose.position, atol=1e-10)
        np.testing.assert_allclose(sol.rotation, pose.rotation, atol=1e-10)
        np.testing.assert_allclose(model.inverse_kinematics(sol), q, atol=1e-11)


def test_fk_batch() -> None:
    poses = reachable_poses(SYM, 4, seed=19)
    q = np.stack([SYM.inverse_kinematics(p) for p in poses])
    guess = Pose(
        np.stack([p.position for p in poses]) + 0.005, np.stack([p.rotation for p in poses])
    )
    sol = SYM.forward_kinematics(q, guess)
    np.testing.assert_allclose(sol.position, np.stack([p.position for p in poses]), atol=1e-10)


def test_fk_all_finds_distinct_assemblies_including_the_original() -> None:
    pose = Pose.from_rotvec([0.01, 0.02, 0.19], [0.1, -0.05, 0.2])
    q = SYM.inverse_kinematics(pose)
    sols = SYM.forward_kinematics_all(q, n_starts=48, seed=1)
    assert len(sols) >= 2
    assert any(np.linalg.norm(s.position - pose.position) < 1e-9 for s in sols)
    for s in sols:
        np.testing.assert_allclose(SYM.inverse_kinematics(s), q, atol=1e-9)
    for i in range(len(sols)):
        for j in range(i):
            gap = np.linalg.norm(sols[i].position - sols[j].position) + np.linalg.norm(
                sols[i].rotation - sols[j].rotation
            )
            assert gap > 1e-6
    # each assembly is reproduced by forward_kinematics from a guess near it (assembly mode kept)
    for s in sols[:3]:
        back = SYM.forward_kinematics(q, move(s, np.array([0.01, 0, 0, 0, 0.002, 0]), 1.0))
        np.testing.assert_allclose(back.position, s.position, atol=1e-10)


def test_fk_rejects_feet_with_no_assembly() -> None:
    q = SYM.inverse_kinematics(HOME)
    q[0:2] = [2.0, 2.0]  # foot 0 two metres away
    with pytest.raises(ForwardKinematicsError, match="no assembly") as info:
        SYM.forward_kinematics(q, HOME)
    assert info.value.iterations == 0
    with pytest.raises(ForwardKinematicsError):
        SYM.forward_kinematics_all(q)


@pytest.mark.parametrize("fast", [True, False])
def test_fk_reports_non_convergence(fast: bool) -> None:
    # feet at radius 0.375 m: the platform centre would have to be within r + L = 0.35 m of all
    # three (no assembly), yet every pair passes the quick triangle-inequality check
    q = 1.5 * SYM.inverse_kinematics(HOME)
    with pytest.raises(ForwardKinematicsError) as info:
        SYM.forward_kinematics(q, HOME, fast=fast)
    assert info.value.residual > 1e-6
    assert info.value.iterations > 0
    assert isinstance(info.value, ScrewkinError)


@pytest.mark.parametrize("fast", [True, False])
def test_fk_refuses_an_assembly_of_other_branches(fast: bool) -> None:
    inward = SYM.with_branches((-1, 1, 1))
    pose = Pose.from_rotvec([0.0, 0.01, 0.18], [0.05, 0.0, 0.1])
    q = inward.inverse_kinematics(pose)
    with pytest.raises(ForwardKinematicsError, match=r"with_branches\(\(-1, 1, 1\)\)"):
        SYM.forward_kinematics(q, pose, fast=fast)
    np.testing.assert_allclose(
        inward.forward_kinematics(q, pose, fast=fast).position, pose.position, atol=1e-12
    )


@given(
    xy=st.tuples(*[st.floats(-0.04, 0.04)] * 2),
    z=st.floats(0.08, 0.22),
    rotvec=st.tuples(*[st.floats(-0.4, 0.4)] * 3),
    branches=st.tuples(*[st.sampled_from([1, -1])] * 3),
    twist=st.tuples(*[st.floats(-1, 1)] * 6),
)
def test_random_reachable_poses_round_trip_and_velocity(xy, z, rotvec, branches, twist) -> None:
    model = GEN.with_branches(branches)
    pose = Pose.from_rotvec([*xy, z], rotvec)
    try:
        m_inv = model.inverse_margins(pose)
    except UnreachablePoseError:
        assume(False)
        return
    assume(m_inv.min() > 0.05 and model.forward_margin(pose) > 0.05)
    q = model.inverse_kinematics(pose)
    sol = model.forward_kinematics(q, move(pose, np.array([0.02, 0, -0.01, 0.003, 0, 0]), 1.0))
    np.testing.assert_allclose(sol.position, pose.position, atol=1e-9)
    Jx, Jq = model.jacobians(pose)
    twist = np.array(twist)
    np.testing.assert_allclose(
        np.linalg.solve(Jq, Jx @ twist), ik_velocity_fd(model, pose, twist), atol=1e-6
    )


@pytest.mark.parametrize("value", [1e-300, 1e-7, 1e7, 1e300])
@pytest.mark.parametrize("name", ["platform_radius", "limb_length"])
def test_design_scale_is_checked_first_with_a_clear_message(name: str, value: float) -> None:
    with pytest.raises(InvalidInputError, match=rf"{name}: .* is outside \[1e-06, 1e\+06\] m"):
        TsaiTahmasebi.symmetric(**{name: value})
    b = SYM.platform_points * (value / 0.1 if name == "platform_radius" else 1.0)
    L = SYM.limb_lengths * (value / 0.25 if name == "limb_length" else 1.0)
    field = "platform_points" if name == "platform_radius" else "limb_lengths"
    with pytest.raises(InvalidInputError, match=rf"{field}: .*outside \[1e-06, 1e\+06\] m") as info:
        TsaiTahmasebi(b, SYM.revolute_axes, L)
    assert "u-v plane" not in str(info.value) and "collinear" not in str(info.value)


def test_design_at_the_ends_of_the_scale_range_is_accepted() -> None:
    for r in (1e-6, 4e5):
        model = TsaiTahmasebi.symmetric(platform_radius=r, limb_length=2.5 * r)
        pose = Pose([0.0, 0.0, 2 * r], np.eye(3))
        np.testing.assert_allclose(
            model.inverse_kinematics(pose),
            SYM.inverse_kinematics(Pose([0, 0, 0.2], np.eye(3))) * r / 0.1,
            rtol=1e-9,
            atol=1e-15 * r,
        )
