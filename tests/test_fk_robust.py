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
