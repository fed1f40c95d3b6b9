"""Gough-Stewart forward kinematics on Dietmaier's (1998) 40-real-assembly geometry.

P. Dietmaier, "The Stewart-Gough platform of general geometry can have 40 real postures",
Advances in Robot Kinematics: Analysis and Control, Kluwer 1998, pp. 7-16: the 6-6 platform below
(base joints ``A``, platform joints ``B``, leg lengths ``L``; the values as reproduced in the test
data of public SGP solvers) has all 40 assemblies real, the most a Gough-Stewart platform can have.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from screwkin import Pose
from screwkin.errors import InvalidInputError
from screwkin.manipulators import GoughStewart
from screwkin.manipulators.gough_stewart._compiled import fast_fk
from screwkin.pose import exp_so3

A = np.array(
    [
        [0, 0, 0],
        [1.107915, 0, 0],
        [0.549094, 0.756063, 0],
        [0.735077, -0.223935, 0.525991],
        [0.514188, -0.526063, -0.368418],
        [0.590473, 0.094733, -0.205018],
    ]
)
B = np.array(
    [
        [0, 0, 0],
        [0.542805, 0, 0],
        [0.956919, -0.528915, 0],
        [0.665885, -0.353482, 1.402538],
        [0.478359, 1.158742, 0.107672],
        [-0.137087, -0.235121, 0.353913],
    ]
)
L = np.array([1, 0.645275, 1.086284, 1.503439, 1.281933, 0.771071])


@pytest.fixture(scope="module")
def robot() -> GoughStewart:
    return GoughStewart(A, B)


@pytest.fixture(scope="module")
def assemblies(robot: GoughStewart) -> list[Pose]:
    return robot.forward_kinematics_all(L)


def _legs(pose: Pose) -> np.ndarray:
    """Leg lengths computed independently of the model: |p + R b_i - a_i|."""
    return np.linalg.norm(pose.position + B @ pose.rotation.T - A, axis=1)


def test_forward_kinematics_all_finds_all_40_with_its_defaults(assemblies: list[Pose]) -> None:
    assert len(assemblies) == 40
    for pose in assemblies:
        assert np.abs(_legs(pose) - L).max() < 1e-10
    # pairwise distinct (the dedup threshold is 1e-7)
    for i in range(40):
        for j in range(i):
            d = np.abs(assemblies[i].position - assemblies[j].position).max()
            d = max(d, np.abs(assemblies[i].rotation - assemblies[j].rotation).max())
            assert d > 1e-6


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_all_40_for_other_seeds(robot: GoughStewart, seed: int) -> None:
    assert len(robot.forward_kinematics_all(L, seed=seed)) == 40


def test_quadratic_convergence_near_an_ill_conditioned_assembly(
    robot: GoughStewart, assemblies: list[Pose]
) -> None:
    conds = [np.linalg.cond(robot.evaluate(s).Jx) for s in assemblies]
    k = int(np.argmax(conds))
    assert conds[k] > 5e4  # the hard case of the issue: condition number ~6e4
    sol = assemblies[k]
    rng = np.random.default_rng(7)
    d, w = rng.normal(size=3), rng.normal(size=3)
    guess = Pose(
        sol.position + 1e-3 * d / np.linalg.norm(d),
        exp_so3(1e-3 * w / np.linalg.norm(w)) @ sol.rotation,
    )
    errors = []
    for iterations in range(1, 8):
        _, _, err, _, _ = fast_fk(
            L,
            guess.position.copy(),
            guess.rotation.copy(),
            A,
            B,
            robot.characteristic_length,
            1e-300,
            iterations,
        )
        errors.append(err)
    # residual after k steps: quadratic, e_{k+1} <= C e_k^2, until the rounding level
    # the first step may be cut by the trust region; from then on the full Newton step
    for e0, e1 in itertools.pairwise(errors[1:]):
        if e1 > 1e-14:
            assert e1 <= 1e5 * e0**2, errors
    assert errors[4] < 1e-13, errors  # 1e-3 -> 1e-14 in five steps (linear: about 200)
    pose = robot.forward_kinematics(L, guess, max_iterations=8)
    assert np.abs(pose.position - sol.position).max() < 1e-8  # the same assembly mode


def test_one_centimetre_guess_converges_in_the_default_iterations(
    robot: GoughStewart, assemblies: list[Pose]
) -> None:
    conds = [np.linalg.cond(robot.evaluate(s).Jx) for s in assemblies]
    sol = assemblies[int(np.argmax(conds))]
    rng = np.random.default_rng(1)
    kept = 0
    for _ in range(20):
        d, w = rng.normal(size=3), rng.normal(size=3)
        guess = Pose(
            sol.position + 0.01 * d / np.linalg.norm(d),
            exp_so3(0.01 * w / np.linalg.norm(w)) @ sol.rotation,
        )
        try:
            pose = robot.forward_kinematics(L, guess)
        except Exception:
            continue
        # never another assembly mode
        assert np.abs(pose.position - sol.position).max() < 1e-6
        kept += 1
    # from 1 cm most guesses converge within the default 50 iterations (about 70 % on the
    # damped-Newton code before, some of them into another assembly mode)
    assert kept >= 12


@pytest.mark.parametrize("tolerance", [0, 0.0, -1e-12, float("nan"), float("inf")])
def test_non_positive_tolerance_is_refused(
    robot: GoughStewart, assemblies: list[Pose], tolerance: float
) -> None:
    with pytest.raises(InvalidInputError, match="tolerance"):
        robot.forward_kinematics(L, assemblies[0], tolerance=tolerance)


def test_tolerance_below_rounding_says_so(robot: GoughStewart, assemblies: list[Pose]) -> None:
    from screwkin.errors import ForwardKinematicsError

    with pytest.raises(ForwardKinematicsError, match=r"rounding level|did not converge"):
        robot.forward_kinematics(L, assemblies[0], tolerance=1e-30)


# ---------------------------------------------------------------- Tsai-Tahmasebi

# A regular assembly of the symmetric design next to a forward singularity (forward margin
# 5.7e-5, loop-closure Jacobian condition ~1e4, inverse margins >= 0.2), found by scanning
# random poses for small forward margins.
TT_POSE = Pose.from_rotvec([-0.075, 0.0718, 0.0391], [0.9928, -0.9871, 0.0941])


def _tt_closure(model, q: np.ndarray, pose: Pose) -> np.ndarray:
    """Loop-closure residual computed here: |B - A| - L and (B - A) . R e per limb, metres."""
    A = np.c_[q.reshape(3, 2), np.zeros(3)]
    d = pose.position + model.platform_points @ pose.rotation.T - A
    s6 = model.revolute_axes @ pose.rotation.T
    return np.r_[np.linalg.norm(d, axis=1) - model.limb_lengths, np.sum(d * s6, axis=1)]


def _near(pose: Pose, rng: np.random.Generator, h: float) -> Pose:
    d, w = rng.normal(size=3), rng.normal(size=3)
    return Pose(
        pose.position + h * d / np.linalg.norm(d),
        exp_so3(h * w / np.linalg.norm(w)) @ pose.rotation,
    )


@pytest.fixture(scope="module")
def tt():
    from screwkin.manipulators import TsaiTahmasebi

    return TsaiTahmasebi.symmetric()


def test_tt_case_is_ill_conditioned_and_regular(tt) -> None:
    Phi_x, _ = tt.loop_closure_jacobians(TT_POSE)
    assert np.linalg.cond(Phi_x) > 5e3
    assert float(tt.forward_margin(TT_POSE)) < 1e-4
    assert tt.inverse_margins(TT_POSE).min() > 0.2


def test_tt_quadratic_convergence_near_a_forward_singularity(tt) -> None:
    from screwkin.manipulators.tsai_tahmasebi import _compiled as tt_fast

    q = tt.inverse_kinematics(TT_POSE)
    rng = np.random.default_rng(1)
    for _ in range(10):
        guess = _near(TT_POSE, rng, 0.01)  # 1 cm and 0.01 rad away
        errors = [
            tt_fast.forward_kinematics(
                q, guess.position, guess.rotation, tt_fast.geometry(tt), 1e-300, k
            )[3]
            for k in range(1, 6)
        ]
        for e0, e1 in itertools.pairwise(errors):
            if e1 > 1e-14:
                assert e1 <= 1e3 * e0**2, errors
        for fast in (True, False):
            sol = tt.forward_kinematics(q, guess, tolerance=1e-13, max_iterations=6, fast=fast)
            assert np.abs(_tt_closure(tt, q, sol)).max() < 1e-13
            # the same assembly mode: the pose the lengths came from
            assert np.abs(sol.position - TT_POSE.position).max() < 1e-9
            assert np.abs(sol.rotation - TT_POSE.rotation).max() < 1e-9


def test_tt_reference_and_compiled_take_the_same_iterates(tt) -> None:
    from screwkin.manipulators.tsai_tahmasebi import _compiled as tt_fast

    q = tt.inverse_kinematics(TT_POSE)
    guess = _near(TT_POSE, np.random.default_rng(3), 0.02)
    for k in (1, 2, 3):
        res = tt._loop.solve(q[None], guess.position[None], guess.rotation[None], max_iterations=k)
        _, p, R, _, it, _ = tt_fast.forward_kinematics(
            q, guess.position, guess.rotation, tt_fast.geometry(tt), 1e-12, k
        )
        assert it == res.iterations[0] == k
        np.testing.assert_allclose(p, res.position[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(R, res.rotation[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("fast", [True, False])
@pytest.mark.parametrize("tolerance", [0, 0.0, -1e-12, float("nan"), float("inf"), True])
def test_tt_non_positive_tolerance_is_refused(tt, tolerance, fast: bool) -> None:
    q = tt.inverse_kinematics(TT_POSE)
    with pytest.raises(InvalidInputError, match="tolerance"):
        tt.forward_kinematics(q, TT_POSE, tolerance=tolerance, fast=fast)
    with pytest.raises(InvalidInputError, match="tolerance"):
        tt.forward_kinematics_all(q, tolerance=tolerance)


@pytest.mark.parametrize("fast", [True, False])
def test_tt_tolerance_below_rounding_says_so(tt, fast: bool) -> None:
    from screwkin.errors import ForwardKinematicsError

    q = tt.inverse_kinematics(TT_POSE)
    with pytest.raises(ForwardKinematicsError, match="rounding level") as info:
        tt.forward_kinematics(
            q, _near(TT_POSE, np.random.default_rng(2), 1e-3), tolerance=1e-30, fast=fast
        )
    assert "did not converge" not in str(info.value)
    with pytest.raises(InvalidInputError, match="max_iterations"):
        tt.forward_kinematics(q, TT_POSE, max_iterations=0, fast=fast)


#: Function evaluations per start of the independent search: a start that converges does so in
#: 10-40 (to 1e-14); one that wanders does not in 200 either, and 300 starts of 60 still find
#: every assembly of these cases (checked with seeds 0-7), four times faster.
NFEV = 60


def _independent_assemblies(model, q: np.ndarray, n: int, seed: int) -> list[Pose]:
    """Every assembly found by SciPy least squares on ``(p, quaternion)`` from ``n`` starts."""
    from scipy.optimize import least_squares

    rng = np.random.default_rng(seed)
    A = np.c_[q.reshape(3, 2), np.zeros(3)]
    span = model.limb_lengths.max()

    def rotation(x: np.ndarray) -> np.ndarray:
        w, a, b, c = x / np.linalg.norm(x)
        return np.array(
            [
                [1 - 2 * (b * b + c * c), 2 * (a * b - w * c), 2 * (a * c + w * b)],
                [2 * (a * b + w * c), 1 - 2 * (a * a + c * c), 2 * (b * c - w * a)],
                [2 * (a * c - w * b), 2 * (b * c + w * a), 1 - 2 * (a * a + b * b)],
            ]
        )

    points, axes, lengths = model.platform_points, model.revolute_axes, model.limb_lengths

    def fun(x: np.ndarray) -> np.ndarray:
        # _tt_closure's residual, on plain arrays (a Pose per evaluation would validate R)
        R = rotation(x[3:])
        d = x[:3] + points @ R.T - A
        return np.r_[
            np.linalg.norm(d, axis=1) - lengths,
            np.sum(d * (axes @ R.T), axis=1),
            np.linalg.norm(x[3:]) - 1,
        ]

    out: list[Pose] = []
    for _ in range(n):
        x0 = np.r_[A.mean(axis=0) + rng.uniform(-span, span, 3), rng.normal(size=4)]
        sol = least_squares(fun, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=NFEV)
        if np.abs(sol.fun).max() > 1e-10:
            continue
        U, _, Vt = np.linalg.svd(rotation(sol.x[3:]))
        pose = Pose(sol.x[:3], U @ Vt)
        if all(
            np.abs(pose.position - o.position).max() + np.abs(pose.rotation - o.rotation).max()
            > 1e-6
            for o in out
        ):
            out.append(pose)
    return out


@pytest.mark.parametrize("case", range(3))
def test_tt_forward_kinematics_all_finds_every_assembly_of_a_dense_independent_search(
    tt, case: int
) -> None:
    from screwkin.manipulators import TsaiTahmasebi

    th = np.deg2rad([100.0, 200.0, 345.0])  # the asymmetric design of test_tsai_tahmasebi
    GEN = TsaiTahmasebi(
        [[0.02, 0.11, 0.0], [-0.1, -0.04, 0.0], [0.09, -0.06, 0.0]],
        np.stack([-np.sin(th), np.cos(th), np.zeros(3)], axis=-1) * [[1.0], [2.0], [0.5]],
        [0.24, 0.27, 0.22],
    )
    model, pose = [
        (tt, Pose.from_rotvec([0.01, 0.02, 0.19], [0.1, -0.05, 0.2])),
        (GEN, Pose.from_rotvec([0.0, -0.01, 0.15], [0.05, 0.1, -0.1])),
        (tt, TT_POSE),
    ][case]
    q = model.inverse_kinematics(pose)
    found = model.forward_kinematics_all(q, any_branch=True)
    reference = _independent_assemblies(model, q, 300, seed=case)
    assert len(reference) >= 2
    assert len(found) == len(reference)
    for r in reference:  # each independent assembly is in the list (and so the converse)
        assert (
            min(
                np.abs(f.position - r.position).max() + np.abs(f.rotation - r.rotation).max()
                for f in found
            )
            < 1e-8
        )
    for f in found:
        assert np.abs(_tt_closure(model, q, f)).max() < 1e-11
    # mirror pairs through the base plane
    for f in found:
        mirrored = f.position * [1, 1, -1]
        assert min(np.abs(g.position - mirrored).max() for g in found) < 1e-9
    # the default (this model's branches) keeps exactly those whose IK gives q back
    kept = model.forward_kinematics_all(q)
    assert any(np.abs(k.position - pose.position).max() < 1e-9 for k in kept)
    for k in kept:
        np.testing.assert_allclose(model.inverse_kinematics(k), q, rtol=0, atol=1e-9)


def test_tt_forward_kinematics_all_checks_n_starts(tt) -> None:
    q = tt.inverse_kinematics(TT_POSE)
    for bad in (0, -1, 2.5, True, 10**7):
        with pytest.raises(InvalidInputError, match="n_starts"):
            tt.forward_kinematics_all(q, n_starts=bad)


# ---------------------------------------------------------------- 3-RPS


# A regular 3-RPS assembly near a forward singularity (forward margin 2.2e-3, closure Jacobian
# condition ~1.3e4). Another assembly lies 0.47 mm / 0.0065 rad away (the two merge at the
# singularity), so a guess 1 cm away is as near to it as to this one: the guesses here are 1 mm /
# 0.001 rad away.
@pytest.fixture(scope="module")
def rps():
    from screwkin.manipulators import ThreeRPS

    m = ThreeRPS.symmetric()
    return m, m.complete_pose(0.1879, -0.8817, -0.9849)


def _rps_closure(m, lengths: np.ndarray, pose: Pose) -> np.ndarray:
    """Leg-length error and revolute constraints t_i . (p + R b_i - a_i), computed here."""
    d = pose.position + m.platform_points @ pose.rotation.T - m.base_points
    return np.r_[np.linalg.norm(d, axis=1) - lengths, np.sum(m.base_axes * d, axis=1)]


def test_rps_quadratic_convergence_near_a_forward_singularity(rps) -> None:
    m, pose = rps
    Fx, _ = m.loop_closure_derivatives(pose)
    assert np.linalg.cond(Fx) > 5e3
    assert float(m.forward_margin(pose)) < 3e-3
    lengths = m.inverse_kinematics(pose)
    rng = np.random.default_rng(1)
    for _ in range(10):
        guess = _near(pose, rng, 1e-3)
        errors = []
        for k in range(1, 8):
            try:
                m.forward_kinematics(lengths, guess, tolerance=1e-300, max_iterations=k)
            except Exception as exc:  # the residual after k steps
                errors.append(exc.residual)
        # quadratic after the first step, e_{k+1} <= C e_k^2 with C ~ cond * curvature ~ 1e5
        # (linear convergence, e_{k+1} ~ e_k / 2, fails this from e ~ 1e-6 on)
        tail = [e for e in errors if e > 1e-14]
        for e0, e1 in itertools.pairwise(tail[1:]):
            assert e1 <= 1e6 * e0**2, errors
        sol = m.forward_kinematics(lengths, guess, tolerance=1e-13, max_iterations=8)
        assert np.abs(_rps_closure(m, lengths, sol)).max() < 1e-13
        assert np.abs(sol.position - pose.position).max() < 1e-9  # the same assembly mode
        assert np.abs(sol.rotation - pose.rotation).max() < 1e-9


@pytest.mark.parametrize("tolerance", [0, 0.0, -1e-12, float("nan"), float("inf"), "1e-12"])
def test_rps_non_positive_tolerance_is_refused(rps, tolerance) -> None:
    m, pose = rps
    with pytest.raises(InvalidInputError, match="tolerance"):
        m.forward_kinematics(m.inverse_kinematics(pose), pose, tolerance=tolerance)


def test_rps_tolerance_below_rounding_says_so(rps) -> None:
    from screwkin.errors import ForwardKinematicsError

    m, pose = rps
    with pytest.raises(ForwardKinematicsError, match="rounding level"):
        m.forward_kinematics(
            m.inverse_kinematics(pose), _near(pose, np.random.default_rng(4), 1e-4), tolerance=1e-30
        )
