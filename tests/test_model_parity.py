"""One parity harness for every robot model with a compiled (numba) twin.

Each model subpackage ``screwkin/manipulators/<model>/`` has a reference implementation
(``model.py``: numpy and CasADi, the separate calls ``inverse_kinematics``, ``jacobians``,
``inverse_margins``, ``forward_margin``) and may have a compiled twin (``_compiled.py``) behind
``evaluate`` and the other fast calls. This module checks, for every such model and each
capability it has, that the two agree:

* ``evaluate`` (IK, Jacobians, margins and margin gradients) against the separate reference
  calls and a reference gradient (CasADi automatic differentiation);
* ``evaluate_batch`` against single poses (:class:`~screwkin.manipulators.base.BatchEvaluation`);
* the fast forward kinematics against the reference Newton iteration (models with one);
* ``state_vector`` against ``evaluate`` packed (:class:`~screwkin.manipulators.base.PackedState`).

A new model with a compiled twin adds one :class:`Twin` to :data:`TWINS`. Checks against
independent computations (finite differences, closed forms) stay in each model's own test module.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from screwkin.errors import ForwardKinematicsError, UnreachablePoseError
from screwkin.manipulators import GoughStewart, TsaiTahmasebi
from screwkin.manipulators.base import (
    BatchEvaluation,
    BatchKinematics,
    KinematicState,
    PackedState,
    ParallelManipulator,
)
from screwkin.manipulators.tsai_tahmasebi import _compiled as _tt_fast
from screwkin.pose import Pose, exp_so3

# ---------------------------------------------------------------- the models and their poses


def tt_general(branches: tuple[int, int, int]) -> TsaiTahmasebi:
    """An asymmetric Tsai-Tahmasebi design: scalene triangle, skewed axes, unequal limbs."""
    b = np.array([[0.02, 0.11, 0.0], [-0.09, -0.04, 0.0], [0.08, -0.06, 0.0]])
    e = np.array([[-1.0, 0.3, 0.0], [0.2, -1.0, 0.0], [0.7, 0.8, 0.0]])
    return TsaiTahmasebi(b, e, [0.24, 0.27, 0.22], branches)


#: Tsai-Tahmasebi designs: symmetric in three branch patterns and a general one in two.
TT_MODELS = [
    TsaiTahmasebi.symmetric(0.1, 0.25, (1, 1, 1)),
    TsaiTahmasebi.symmetric(0.1, 0.25, (-1, 1, -1)),
    TsaiTahmasebi.symmetric(0.1, 0.25, (-1, -1, -1)),
    tt_general((1, 1, 1)),
    tt_general((1, -1, 1)),
]


def tt_pose(offset: np.ndarray, rotvec: np.ndarray, height: float = 0.17) -> Pose:
    """A pose near the Tsai-Tahmasebi workspace centre; ``offset``, ``rotvec`` in ``[-1, 1]^3``."""
    return Pose(np.array([0.0, 0.0, height]) + 0.06 * offset, exp_so3(0.4 * rotvec))


def gs_random(rng: np.random.Generator) -> GoughStewart:
    """A perturbed symmetric hexapod with random radii and half angles."""
    g = GoughStewart.symmetric(
        base_radius=rng.uniform(0.2, 0.3),
        platform_radius=rng.uniform(0.1, 0.18),
        base_half_angle=rng.uniform(0.1, 0.4),
        platform_half_angle=rng.uniform(0.1, 0.4),
    )
    return GoughStewart(
        g.base_points + rng.normal(scale=0.01, size=(6, 3)),
        g.platform_points + rng.normal(scale=0.01, size=(6, 3)),
    )


def _tt_sample(rng: np.random.Generator) -> tuple[ParallelManipulator, Pose]:
    model = TT_MODELS[int(rng.integers(len(TT_MODELS)))]
    return model, tt_pose(rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3))


def _gs_sample(rng: np.random.Generator) -> tuple[ParallelManipulator, Pose]:
    model = gs_random(rng)
    pose = Pose.from_rotvec(
        np.array([0.0, 0.0, 0.25]) + rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.3, 0.3, 3)
    )
    return model, pose


def _tt_reference_gradients(model: TsaiTahmasebi, pose: Pose) -> np.ndarray:
    return np.asarray(model.margin_gradients(pose))


def _ad_forward_margin_gradient(model: ParallelManipulator, pose: Pose) -> np.ndarray:
    """``d forward_margin / d xi`` at ``xi = 0`` for the left increment ``xi = [omega; v_P]``,
    by CasADi automatic differentiation of the reference ``forward_margin``."""
    p, R, xi = ca.SX.sym("p", 3), ca.SX.sym("R", 3, 3), ca.SX.sym("xi", 6)
    m = model.forward_margin(Pose(p + xi[3:], ca.mtimes(exp_so3(xi[:3]), R)))
    grad = ca.Function("grad", [p, R, xi], [ca.jacobian(m, xi)])
    return np.asarray(grad(pose.position, pose.rotation, np.zeros(6)).full()).ravel()


def _far_above(model: ParallelManipulator, pose: Pose) -> Pose:
    """The pose 10 m above ``pose``: out of reach of limbs of bounded length."""
    return Pose(pose.position + np.array([0.0, 0.0, 10.0]), pose.rotation)


def _zero_leg(model: GoughStewart, pose: Pose) -> Pose:
    """``pose`` moved so that leg 0 has zero length (the only unreachable leg pose)."""
    return Pose(model.base_points[0] - pose.rotation @ model.platform_points[0], pose.rotation)


def _gs_reference_gradients(model: GoughStewart, pose: Pose) -> np.ndarray:
    G = np.zeros((7, 6))  # the inverse margins are constant ones
    G[6] = _ad_forward_margin_gradient(model, pose)
    return G


@dataclass(frozen=True)
class Twin:
    """A model family with a compiled twin, and how to compare it with its reference.

    Attributes
    ----------
    name
        The family (test ids).
    sample
        ``rng -> (model, pose)``: a model of the family and a pose near its workspace (possibly
        unreachable: such samples are skipped).
    reference_gradients
        ``(model, pose) -> (n_limbs + 1, 6)`` margin gradients from the reference model.
    tol
        Largest difference of values (q, Jacobians, margins), in their units.
    gradient_tol
        Largest difference of the gradients, relative to ``max(1, max |G|)`` when
        ``gradient_relative`` (absolute otherwise).
    gradient_relative
        Whether ``gradient_tol`` scales with the gradients' size.
    reference_evaluate
        ``(model, pose) -> KinematicState`` by the reference path of ``evaluate`` itself (with
        gradients), or ``None`` when ``evaluate`` has only the compiled path.
    reference_forward
        ``(model, q, guess) -> Pose`` by the reference forward kinematics, or ``None`` when the
        compiled iteration is the only one.
    unreachable
        ``(model, pose) -> Pose``: a pose near ``pose`` that the reference inverse kinematics
        rejects.
    """

    name: str
    sample: Callable[[np.random.Generator], tuple[ParallelManipulator, Pose]]
    reference_gradients: Callable[[ParallelManipulator, Pose], np.ndarray]
    tol: float
    gradient_tol: float
    gradient_relative: bool = True
    reference_evaluate: Callable[[ParallelManipulator, Pose], KinematicState] | None = None
    reference_forward: Callable[[ParallelManipulator, np.ndarray, Pose], Pose] | None = None
    unreachable: Callable[[ParallelManipulator, Pose], Pose] = _far_above

    def check(self, model: ParallelManipulator, pose: Pose, gradient_tol: float | None = None):
        """Assert that ``evaluate`` at ``pose`` matches the reference (:func:`assert_matches`)."""
        assert_matches(
            self, model, pose, self.gradient_tol if gradient_tol is None else gradient_tol
        )


TWINS = [
    Twin(
        "tsai_tahmasebi",
        _tt_sample,
        _tt_reference_gradients,
        tol=1e-12,
        gradient_tol=1e-9,
        reference_evaluate=lambda m, pose: m.evaluate(pose, gradients=True, fast=False),
        reference_forward=lambda m, q, guess: m.forward_kinematics(q, guess, fast=False),
    ),
    Twin(
        "gough_stewart",
        _gs_sample,
        _gs_reference_gradients,
        tol=1e-14,
        gradient_tol=1e-11,
        gradient_relative=False,
        unreachable=_zero_leg,
    ),
]

#: The Tsai-Tahmasebi entry (its own test module checks special poses with it).
TT_TWIN = TWINS[0]

seeds = st.integers(min_value=0, max_value=2**32 - 1)


def _reachable(model: ParallelManipulator, pose: Pose) -> bool:
    try:
        model.inverse_kinematics(pose)
    except UnreachablePoseError:
        return False
    return True


def assert_matches(twin: Twin, model: ParallelManipulator, pose: Pose, gradient_tol: float) -> None:
    """``evaluate(pose, gradients=True)`` equals the separate reference calls within
    ``twin.tol``, the reference gradients within ``gradient_tol`` (times ``max(1, max |G|)``
    when ``twin.gradient_relative``) and the reference ``evaluate`` where there is one."""
    s = model.evaluate(pose, gradients=True)
    tol = twin.tol
    assert isinstance(s, KinematicState)
    Jx, Jq = model.jacobians(pose)
    np.testing.assert_allclose(s.q, model.inverse_kinematics(pose), rtol=0, atol=tol)
    np.testing.assert_allclose(s.Jx, Jx, rtol=0, atol=tol)
    np.testing.assert_allclose(s.Jq, Jq, rtol=0, atol=tol)
    np.testing.assert_allclose(s.inverse_margins, model.inverse_margins(pose), rtol=0, atol=tol)
    assert abs(s.forward_margin - float(model.forward_margin(pose))) <= tol
    G = twin.reference_gradients(model, pose)
    assert s.margin_gradients.shape == G.shape == (model.n_limbs + 1, 6)
    scale = max(1.0, float(np.abs(G).max())) if twin.gradient_relative else 1.0
    np.testing.assert_allclose(s.margin_gradients, G, rtol=0, atol=gradient_tol * scale)
    assert model.evaluate(pose).margin_gradients is None
    if twin.reference_evaluate is not None:
        ref = twin.reference_evaluate(model, pose)
        np.testing.assert_allclose(s.q, ref.q, rtol=0, atol=tol)
        np.testing.assert_allclose(s.Jx, ref.Jx, rtol=0, atol=tol)
        np.testing.assert_allclose(s.Jq, ref.Jq, rtol=0, atol=tol)
        assert abs(s.forward_margin - ref.forward_margin) <= tol


def _twins_with(predicate: Callable[[Twin], bool]) -> list:
    return [pytest.param(t, id=t.name) for t in TWINS if predicate(t)]


def _has(capability: type) -> Callable[[Twin], bool]:
    return lambda t: isinstance(t.sample(np.random.default_rng(0))[0], capability)


# ---------------------------------------------------------------- evaluate vs reference


@pytest.mark.parametrize("twin", _twins_with(lambda t: True))
@given(seed=seeds)
def test_evaluate_matches_the_reference(twin: Twin, seed: int) -> None:
    model, pose = twin.sample(np.random.default_rng(seed))
    assume(_reachable(model, pose))
    twin.check(model, pose)


# ---------------------------------------------------------------- batch vs single


@pytest.mark.parametrize("twin", _twins_with(_has(BatchEvaluation)))
@given(seed=seeds)
def test_batch_matches_single_poses(twin: Twin, seed: int) -> None:
    rng = np.random.default_rng(seed)
    model, pose = twin.sample(rng)
    P = pose.position + rng.uniform(-0.08, 0.08, size=(16, 3))
    R = exp_so3(rng.uniform(-0.6, 0.6, size=(16, 3)))
    out = model.evaluate_batch(P, R)
    assert isinstance(out, BatchKinematics)
    for arr in (out.q, out.inverse_margins, out.forward_margin):
        assert np.isfinite(arr).all()
    for i in range(16):
        pose = Pose(P[i], R[i])
        try:
            q = model.inverse_kinematics(pose)
        except UnreachablePoseError:
            assert not out.reachable[i]
            assert (out.q[i] == 0).all() and (out.inverse_margins[i] == 0).all()
            assert out.forward_margin[i] == 0
            continue
        assert out.reachable[i]
        np.testing.assert_allclose(out.q[i], q, rtol=0, atol=twin.tol)
        np.testing.assert_allclose(
            out.inverse_margins[i], model.inverse_margins(pose), rtol=0, atol=twin.tol
        )
        assert abs(out.forward_margin[i] - float(model.forward_margin(pose))) <= twin.tol
    assert out.inverse_margin == pytest.approx(out.inverse_margins.min(axis=1))


# ---------------------------------------------------------------- forward kinematics


@pytest.mark.parametrize("twin", _twins_with(lambda t: t.reference_forward is not None))
@given(seed=seeds)
def test_fast_forward_kinematics_matches_the_reference(twin: Twin, seed: int) -> None:
    rng = np.random.default_rng(seed)
    model, pose = twin.sample(rng)
    assume(_reachable(model, pose))
    q = model.inverse_kinematics(pose)
    guess = Pose(
        pose.position + 0.01 * rng.uniform(-1, 1, 3),
        exp_so3(0.05 * rng.uniform(-1, 1, 3)) @ pose.rotation,
    )
    try:
        ref = twin.reference_forward(model, q, guess)
    except ForwardKinematicsError as err:
        with pytest.raises(ForwardKinematicsError) as fast_err:
            model.forward_kinematics(q, guess)
        assert str(fast_err.value) == str(err)
        return
    if isinstance(model, TsaiTahmasebi):  # the kernel's own entry point, before any fallback
        fast = _tt_fast.solve_forward(model, q, guess, 1e-12, 50)
        assert fast is not None
        np.testing.assert_allclose(fast.position, ref.position, rtol=0, atol=twin.tol)
        np.testing.assert_allclose(fast.rotation, ref.rotation, rtol=0, atol=twin.tol)
    sol = model.forward_kinematics(q, guess)
    np.testing.assert_allclose(sol.position, ref.position, rtol=0, atol=twin.tol)
    np.testing.assert_allclose(sol.rotation, ref.rotation, rtol=0, atol=twin.tol)
    np.testing.assert_allclose(model.inverse_kinematics(sol), q, rtol=0, atol=1e-10)


# ---------------------------------------------------------------- packed state vs evaluate


def _packed(s: KinematicState, n_limbs: int) -> np.ndarray:
    """``[q; J_x; J_q; inverse_margins; forward_margin; G]`` (row-major), zeros for no G."""
    G = np.zeros((n_limbs + 1, 6)) if s.margin_gradients is None else s.margin_gradients
    parts = (s.q, s.Jx, s.Jq, s.inverse_margins, [s.forward_margin], G)
    return np.concatenate([np.ravel(np.asarray(x, dtype=float)) for x in parts])


@pytest.mark.parametrize("twin", _twins_with(_has(PackedState)))
@given(seed=seeds)
def test_packed_state_is_evaluate_packed(twin: Twin, seed: int) -> None:
    model, pose = twin.sample(np.random.default_rng(seed))
    assume(_reachable(model, pose))
    for gradients in (False, True):
        v = model.state_vector(pose, gradients=gradients)
        assert v.dtype == np.float64 and v.ndim == 1
        expected = _packed(model.evaluate(pose, gradients=gradients), model.n_limbs)
        assert v.shape == expected.shape
        np.testing.assert_allclose(v, expected, rtol=0, atol=twin.tol)
        ref = model.jacobians(pose)[0]
        n = model.n_motors
        np.testing.assert_allclose(v[n : n + ref.size].reshape(ref.shape), ref, atol=twin.tol)


@pytest.mark.parametrize("twin", _twins_with(_has(PackedState)))
def test_packed_state_raises_the_reference_error_when_unreachable(twin: Twin) -> None:
    model, pose = twin.sample(np.random.default_rng(0))
    far = twin.unreachable(model, pose)
    with pytest.raises(UnreachablePoseError) as ref:
        model.inverse_kinematics(far)
    with pytest.raises(UnreachablePoseError) as fast:
        model.state_vector(far, gradients=True)
    assert fast.value.limb == ref.value.limb
    assert str(fast.value) == str(ref.value)
