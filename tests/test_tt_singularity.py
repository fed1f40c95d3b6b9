"""Section 4 of the paper, case by case: singular configurations of the Tsai-Tahmasebi robot.

Each case is built exactly; its nullities are checked against finite differences of the
loop-closure constraints written out here (no screw basis, no package code), and against the
physical motion the null space must contain. Where the paper's count differs (see
docs/singularities.md), the test asserts the computed count and shows where the paper's
reciprocal screws (eqs. 10-11) break down.
"""

from __future__ import annotations

import numpy as np
import pytest

from screwkin import Pose
from screwkin.manipulators import TsaiTahmasebi
from screwkin.pose import exp_so3
from screwkin.screw import reciprocal_product

R_PLAT, L = 0.1, 0.25
SYM = TsaiTahmasebi.symmetric(R_PLAT, L)
INWARD = SYM.with_branches((-1, -1, -1))
YAW = 0.35  # keeps every n_i off the x and y axes, so the paper's formulas are not 0/0


def rz(angle: float) -> np.ndarray:
    return exp_so3(np.array([0.0, 0.0, angle]))


def rx(angle: float) -> np.ndarray:
    return exp_so3(np.array([angle, 0.0, 0.0]))


def at_reach_limit(model: TsaiTahmasebi, R: np.ndarray, limb: int, xy=(0.01, 0.02)) -> Pose:
    """Pose with orientation R at the height that puts limb ``limb`` at |B_z| = L |w_z|."""
    Rb = R @ model.platform_points[limb]
    s6 = R @ model.revolute_axes[limb]
    z = model.limb_lengths[limb] * np.hypot(s6[0], s6[1]) - Rb[2]
    return Pose([*xy, z], R)


# name: (model, pose, kind, jq_nullity, jx_nullity)
CASES = {
    "one_vertical_plane": (SYM, at_reach_limit(SYM, rz(YAW) @ rx(0.3), 0), "inverse", 1, 0),
    "two_vertical_planes": (SYM, at_reach_limit(SYM, rz(YAW) @ rx(-0.3), 1), "inverse", 2, 0),
    "three_vertical_planes": (SYM, Pose([0.01, 0.02, L], rz(YAW)), "inverse", 3, 0),
    "planar": (SYM, Pose([0.01, 0.02, 0.0], rz(YAW)), "forward", 0, 3),
    "feet_under_centroid": (
        INWARD,
        Pose([0.01, 0.02, np.sqrt(L**2 - R_PLAT**2)], rz(YAW)),
        "forward",
        0,
        3,
    ),
}


def residual(model: TsaiTahmasebi, p: np.ndarray, R: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Loop closure |B - A|^2 - L^2 (over 2L) and (B - A) . s6, written out independently."""
    out = []
    for i in range(3):
        A = np.array([q[2 * i], q[2 * i + 1], 0.0])
        B = p + R @ model.platform_points[i]
        s6 = R @ model.revolute_axes[i]
        Li = model.limb_lengths[i]
        out += [((B - A) @ (B - A) - Li**2) / (2 * Li), (B - A) @ s6]
    return np.array(out)


def fd_loop_jacobians(model: TsaiTahmasebi, pose: Pose, h: float = 1e-6):
    """Central differences of the closure along the twist [Lc omega; v] and along q."""
    q = model.inverse_kinematics(pose)
    Lc = model.characteristic_length
    Fx, Fq = np.zeros((6, 6)), np.zeros((6, 6))
    for k in range(6):
        e = np.eye(6)[k]
        w, v = e[:3] / Lc, e[3:]
        plus = residual(model, pose.position + h * v, exp_so3(h * w) @ pose.rotation, q)
        minus = residual(model, pose.position - h * v, exp_so3(-h * w) @ pose.rotation, q)
        Fx[:, k] = (plus - minus) / (2 * h)
        Fq[:, k] = (
            residual(model, pose.position, pose.rotation, q + h * e)
            - residual(model, pose.position, pose.rotation, q - h * e)
        ) / (2 * h)
    return Fx, Fq


def rank_nullity(M: np.ndarray, tol: float = 1e-6) -> int:
    return M.shape[1] - np.linalg.matrix_rank(M, tol=tol)


@pytest.mark.parametrize("name", list(CASES))
def test_case_counts(name: str) -> None:
    model, pose, kind, jq, jx = CASES[name]
    rep = model.singularity(pose)
    assert (rep.kind, rep.jq_nullity, rep.jx_nullity) == (kind, jq, jx)
    # the same counts from finite differences of the closure, with no package code involved
    Fx, Fq = fd_loop_jacobians(model, pose)
    assert (rank_nullity(Fq), rank_nullity(Fx)) == (jq, jx)
    # and the analytic closure Jacobians are those derivatives
    Phi_x, Phi_q = model.loop_closure_jacobians(pose)
    np.testing.assert_allclose(Phi_x, Fx, atol=1e-8)
    np.testing.assert_allclose(Phi_q, Fq, atol=1e-8)
    # the margins say the same thing, and nothing returned is NaN
    if kind in ("inverse", "combined"):
        assert rep.inverse_margin <= 1e-12
    else:
        assert rep.inverse_margin > 0.1
    if kind in ("forward", "combined"):
        assert rep.forward_margin <= 1e-12
    else:
        assert rep.forward_margin > 0.05
    state = model.evaluate(pose, gradients=True, fast=False)
    for arr in (state.Jx, state.Jq, state.inverse_margins, state.margin_gradients):
        assert np.all(np.isfinite(arr))


def test_singularity_builds_the_limb_geometry_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """The report reuses one IK (limb geometry) for the margins and the closure Jacobians."""
    model, pose, kind, jq, jx = CASES["one_vertical_plane"]
    calls = []
    original = TsaiTahmasebi.limb_geometry

    def counting(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(TsaiTahmasebi, "limb_geometry", counting)
    rep = model.singularity(pose)
    assert len(calls) == 1
    assert (rep.kind, rep.jq_nullity, rep.jx_nullity) == (kind, jq, jx)


def test_regular_pose_report() -> None:
    rep = SYM.singularity(Pose([0.0, 0.0, 0.2], np.eye(3)))
    assert (rep.kind, rep.jq_nullity, rep.jx_nullity) == ("regular", 0, 0)
    np.testing.assert_allclose(rep.inverse_margins, 0.6)


def test_near_singular_pose_is_regular_with_small_margin() -> None:
    model, pose, *_ = CASES["one_vertical_plane"]
    lower = Pose(pose.position - [0, 0, 1e-6], pose.rotation)
    rep = model.singularity(lower)
    assert rep.kind == "regular"
    assert 0 < rep.inverse_margin < 1e-2


def test_one_vertical_plane_paper_screws_break_down() -> None:
    """n_z = 0: eqs. (10)-(11) both give the vertical line through A_1."""
    model, pose, *_ = CASES["one_vertical_plane"]
    n = model.limb_geometry(pose).n[0]
    assert abs(n[2]) < 1e-12 and min(abs(n[0]), abs(n[1])) > 0.1
    Jx, Jq = model.jacobians(pose)
    np.testing.assert_allclose(Jq[0, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(Jq[1, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(Jx[0]), np.abs(Jx[1]), atol=1e-12)  # same line
    np.testing.assert_allclose(np.abs(Jx[0, 3:]), [0, 0, 1], atol=1e-12)  # vertical
    # so the paper's J_x loses rank although the limbs still hold the platform...
    assert np.linalg.matrix_rank(Jx, tol=1e-9) == 5
    assert model.singularity(pose).jx_nullity == 0
    # ...and its J_q loses two while only one motor velocity leaves the platform still:
    # moving foot 1 along n_1 (perpendicular to its vertical plane) needs no platform motion
    _, Fq = fd_loop_jacobians(model, pose)
    qdot = np.zeros(6)
    qdot[0:2] = n[:2]
    np.testing.assert_allclose(Fq @ qdot, 0.0, atol=1e-8)


def test_three_vertical_planes_is_not_a_forward_singularity() -> None:
    """The paper's 'combined' case: no x-y translation is free with the motors locked."""
    model, pose, *_ = CASES["three_vertical_planes"]
    Fx, _ = fd_loop_jacobians(model, pose)
    for v in ([0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 1, 1, 0]):
        assert np.linalg.norm(Fx @ np.array(v, float)) > 0.1
    # whereas the paper's J_x indeed has zero 4th and 5th columns here
    Jx, _ = model.jacobians(pose)
    np.testing.assert_allclose(Jx[:, 3:5], 0.0, atol=1e-12)


def test_planar_null_twists_are_out_of_plane_motions() -> None:
    """Platform and limbs in z = 0: omega_x, omega_y and v_z are free (three, not one)."""
    model, pose, *_ = CASES["planar"]
    Fx, _ = fd_loop_jacobians(model, pose)
    for k in (0, 1, 5):  # columns of [Lc omega; v]
        np.testing.assert_allclose(Fx[:, k], 0.0, atol=1e-8)
    assert np.linalg.matrix_rank(Fx[:, [2, 3, 4]], tol=1e-6) == 3


def test_feet_under_centroid_null_twists_are_rotations_about_the_common_foot() -> None:
    model, pose, *_ = CASES["feet_under_centroid"]
    q = model.inverse_kinematics(pose)
    A = np.array([q[0], q[1], 0.0])
    np.testing.assert_allclose(q.reshape(3, 2), np.tile(q[:2], (3, 1)), atol=1e-12)
    np.testing.assert_allclose(A[:2], pose.position[:2], atol=1e-12)
    Fx, _ = fd_loop_jacobians(model, pose)
    Lc = model.characteristic_length
    for w in np.eye(3):
        twist = np.r_[w * Lc, np.cross(w, pose.position - A)]  # rotation about A
        np.testing.assert_allclose(Fx @ twist, 0.0, atol=1e-8)


@pytest.mark.parametrize(
    ("yaw", "fallback_row", "entries"), [(0.0, 0, (1.0, 0.0)), (np.pi / 2, 1, (0.0, 1.0))]
)
def test_pencil_fallback_when_n_is_along_y_or_x(yaw: float, fallback_row: int, entries) -> None:
    """n_1 along y (or x): the paper's s_r1 (s_r2) is 0/0; the fallback line is x (y)."""
    pose = Pose([0.0, 0.0, L], rz(yaw))
    n = SYM.limb_geometry(pose).n[0]
    assert abs(abs(n[fallback_row ^ 1]) - 1.0) < 1e-12  # n along y for yaw 0, along x for yaw 90
    Jx, Jq = SYM.jacobians(pose)
    assert np.all(np.isfinite(Jx)) and np.all(np.isfinite(Jq))
    np.testing.assert_allclose(np.abs(np.diag(Jq)[:2]), entries, atol=1e-12)
    # every row of limb 1 is reciprocal to its unactuated joints and to the other motor,
    # and its product with its own motor screw is the J_q entry (eq. 12), fallback included
    screws = SYM.joint_screws(pose)[0]
    for k in (0, 1):
        wrench = Jx[k]  # [moment; force] -> the reciprocal screw is [force; moment]
        rs = np.r_[wrench[3:], wrench[:3]]
        for j in (2, 3, 4, 5, 1 - k):
            assert abs(reciprocal_product(rs, screws[j])) < 1e-12
        assert reciprocal_product(rs, screws[k]) == pytest.approx(Jq[k, k], abs=1e-12)
    assert SYM.singularity(pose).jq_nullity == 3


# -- kind and nullities at the threshold --------------------------------------------------------


def _boundary_models():
    from screwkin.manipulators import GoughStewart, ThreeRPS

    rps = ThreeRPS.symmetric()
    gs = GoughStewart.symmetric()
    near_forward = Pose.from_rotvec([-0.075, 0.0718, 0.0391], [0.9928, -0.9871, 0.0941])
    near_inverse = Pose(np.array([0.0, 0.0, 0.2]), exp_so3([0.0, 0.0, YAW]))
    return [
        (SYM, near_forward, lambda p: SYM.loop_closure_jacobians(p)),
        (SYM, near_inverse, lambda p: SYM.loop_closure_jacobians(p)),
        (rps, rps.complete_pose(0.1879, -0.8817, -0.9849), rps.loop_closure_derivatives),
        (gs, gs.home, gs.loop_closure_derivatives),
    ]


@pytest.mark.parametrize("case", range(4))
@pytest.mark.parametrize("side", [1 - 1e-9, 1 + 1e-9])
def test_kind_follows_the_nullities_on_the_threshold(case: int, side: float) -> None:
    """With the tolerance a hair above or below a smallest normalised singular value (the
    boundary case), ``kind`` says exactly what the nullities say."""
    from screwkin.singularity import singular_values

    model, pose, closure = _boundary_models()[case]
    Phi_x, Phi_q = closure(pose)
    for sigma in (singular_values(Phi_x)[-1], singular_values(Phi_q)[-1]):
        rep = model.singularity(pose, tolerance=float(sigma * side))
        inverse = rep.kind in ("inverse", "combined")
        forward = rep.kind in ("forward", "combined")
        assert inverse == (rep.jq_nullity > 0), rep
        assert forward == (rep.jx_nullity > 0), rep
    if model is not SYM:  # the leg models scale the closure matrices before counting
        return
    # just above the smallest singular value of Phi_x the pose counts as forward-singular
    rep = model.singularity(pose, tolerance=float(singular_values(Phi_x)[-1] * (1 + 1e-9)))
    assert rep.jx_nullity >= 1 and rep.kind in ("forward", "combined")
