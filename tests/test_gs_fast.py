"""The Gough-Stewart packed state (``state_vector``) against the reference, and the controller on
it.

``GoughStewart.state_vector`` is one compiled call (``_compiled.packed_state``) and
``evaluate`` views it. Checked here against the reference calls (``inverse_kinematics``,
``jacobians``, ``forward_margin`` and its gradient by CasADi automatic differentiation) to
1e-12 on random designs and poses, near and at
the forward singularity of the symmetric hexapod (where the cofactors switch from one LU to
explicit minors), against central finite differences, on the error paths, and through the
controller: its commands on the packed path equal those of a model seen through the reference
calls only. Leg lengths are ``|d_i|`` (no reach limit, no square root of a difference), so no
pose needs the reach-limit tolerance of the Tsai-Tahmasebi tests. No timings here (see
``benchmarks/bench_rrc_models.py``).
"""

from __future__ import annotations

import math
import weakref

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq
from test_model_parity import gs_random

from planner import MotorLimits, SingularityMargin
from planner.control.rrc import ResolvedRateController
from planner.control.simulate import simulate
from screwkin import Pose
from screwkin.errors import InvalidInputError, UnreachablePoseError
from screwkin.manipulators import GoughStewart
from screwkin.manipulators.base import KinematicState, PackedState
from screwkin.pose import exp_so3

TOL = 1e-12
HOME = np.array([0.0, 0.0, 0.25])
seeds = st.integers(min_value=0, max_value=2**32 - 1)


def moved(pose: Pose, twist: np.ndarray, t: float) -> Pose:
    """Left increment: ``R <- exp(t [w]x) R``, ``p <- p + t v``."""
    return Pose(pose.position + t * twist[3:], exp_so3(t * twist[:3]) @ pose.rotation)


def random_case(seed: int) -> tuple[GoughStewart, Pose]:
    rng = np.random.default_rng(seed)
    g = gs_random(rng)
    return g, Pose.from_rotvec(HOME + rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.3, 0.3, 3))


def _margin_gradient_function(g: GoughStewart) -> ca.Function:
    """``(p, R) -> d forward_margin / d xi`` at ``xi = 0`` (left increments ``xi = [omega;
    v_P]``), by CasADi automatic differentiation of the reference ``forward_margin``."""
    p, R, xi = ca.SX.sym("p", 3), ca.SX.sym("R", 3, 3), ca.SX.sym("xi", 6)
    m = g.forward_margin(Pose(p + xi[3:], ca.mtimes(exp_so3(xi[:3]), R)))
    grad = ca.substitute(ca.jacobian(m, xi), xi, ca.DM.zeros(6))
    return ca.Function("gs_margin_gradient", [p, R], [grad])


_GRADIENTS: weakref.WeakKeyDictionary[GoughStewart, ca.Function] = weakref.WeakKeyDictionary()


def reference_state(g: GoughStewart, pose: Pose) -> KinematicState:
    """The state from the separate reference calls (numpy), the gradient by CasADi AD."""
    Jx, Jq = g.jacobians(pose)
    if g not in _GRADIENTS:
        _GRADIENTS[g] = _margin_gradient_function(g)
    fn = _GRADIENTS[g]
    G = np.zeros((7, 6))
    G[6] = np.asarray(fn(pose.position, pose.rotation).full()).ravel()
    return KinematicState(
        q=g.inverse_kinematics(pose),
        Jx=Jx,
        Jq=Jq,
        inverse_margins=g.inverse_margins(pose),
        forward_margin=float(g.forward_margin(pose)),
        margin_gradients=G,
    )


def unpack(v: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(q, J_x, J_q, inverse margins, forward margin, G)`` of a packed state."""
    return (
        v[:6], v[6:42].reshape(6, 6), v[42:78].reshape(6, 6), v[78:84], v[84],
        v[85:].reshape(7, 6),
    )  # fmt: skip


def assert_state_matches(v: np.ndarray, ref: KinematicState, gradient_tol: float = TOL) -> None:
    q, Jx, Jq, inv, fwd, G = unpack(v)
    np.testing.assert_allclose(q, ref.q, rtol=0, atol=TOL)
    np.testing.assert_allclose(Jx, ref.Jx, rtol=0, atol=TOL)
    np.testing.assert_array_equal(Jq, ref.Jq)
    np.testing.assert_array_equal(inv, ref.inverse_margins)
    assert abs(fwd - ref.forward_margin) <= TOL
    np.testing.assert_allclose(G, ref.margin_gradients, rtol=0, atol=gradient_tol)


@pytest.fixture(scope="module")
def g() -> GoughStewart:
    return GoughStewart.symmetric()


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_state_vector_matches_the_reference(seed: int) -> None:
    g, pose = random_case(seed)
    assert isinstance(g, PackedState)
    v = g.state_vector(pose, True)
    assert v.shape == (127,) and v.dtype == np.float64
    assert_state_matches(v, reference_state(g, pose))
    plain = g.state_vector(pose)
    np.testing.assert_array_equal(plain[:85], v[:85])
    assert np.all(plain[85:] == 0.0)
    s = g.evaluate(pose, gradients=True)  # views of the same packed state
    np.testing.assert_array_equal(s.margin_gradients, unpack(v)[5])


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_margin_gradient_matches_central_differences(seed: int) -> None:
    g, pose = random_case(seed)
    rng = np.random.default_rng(seed)
    G = unpack(g.state_vector(pose, True))[5]
    assert np.all(G[:6] == 0.0)
    h = 1e-6
    for _ in range(3):
        twist = rng.normal(size=6)
        fd = (
            float(g.forward_margin(moved(pose, twist, h)))
            - float(g.forward_margin(moved(pose, twist, -h)))
        ) / (2 * h)
        assert abs(G[6] @ twist - fd) < 1e-8


@pytest.mark.parametrize("offset", [1e-2, 1e-5, 1e-8, 0.0])
def test_near_and_at_the_forward_singularity(g: GoughStewart, offset: float) -> None:
    """The level platform turned about z by ~90 degrees is singular: close to it ``M``'s LU
    pivots fall below the cofactor kernel's threshold and the minors take over; the packed
    state still matches the reference."""

    def det(yaw: float) -> float:
        return float(np.linalg.det(g.jacobians(Pose(HOME, exp_so3([0.0, 0.0, yaw])))[0]))

    yaw = brentq(det, math.radians(60), math.radians(120), xtol=1e-15)
    pose = Pose(HOME, exp_so3([0.0, 0.0, yaw + offset]))
    v = g.state_vector(pose, True)
    assert np.isfinite(v).all()
    assert_state_matches(v, reference_state(g, pose), gradient_tol=1e-10)
    if offset == 0.0:
        assert unpack(v)[4] < 1e-12


@pytest.mark.parametrize("leg", [0, 3, 5])
def test_zero_leg_raises_the_reference_error(g: GoughStewart, leg: int) -> None:
    pose = Pose(g.base_points[leg] - g.platform_points[leg], np.eye(3))
    with pytest.raises(UnreachablePoseError) as ref:
        g.inverse_kinematics(pose)
    with pytest.raises(UnreachablePoseError) as fast:
        g.state_vector(pose, True)
    assert (fast.value.limb, str(fast.value), fast.value.miss) == (
        ref.value.limb, str(ref.value), ref.value.miss,
    )  # fmt: skip


def test_non_single_poses_are_refused_and_strided_arrays_accepted(g: GoughStewart) -> None:
    batch = Pose(np.tile(HOME, (2, 1)), np.tile(np.eye(3), (2, 1, 1)))
    with pytest.raises(InvalidInputError, match="one numeric pose"):
        g.state_vector(batch)
    with pytest.raises(InvalidInputError, match="Pose"):
        g.state_vector(HOME)
    pose = Pose.from_rotvec(HOME + 0.01, [0.05, -0.02, 0.1])
    strided = Pose(np.repeat(pose.position, 2)[::2], np.asfortranarray(pose.rotation))
    np.testing.assert_array_equal(g.state_vector(strided, True), g.state_vector(pose, True))


class _ReferenceOnly:
    """The hexapod seen through its separate reference calls only (no packed state): the
    controller packs :func:`reference_state`."""

    n_motors, n_limbs = 6, 6

    def __init__(self, model: GoughStewart) -> None:
        self._m = model
        for name in (
            "inverse_kinematics", "forward_kinematics", "jacobians", "singularity",
            "inverse_margins", "forward_margin",
        ):  # fmt: skip
            setattr(self, name, getattr(model, name))

    def evaluate(self, pose: Pose, gradients: bool = False) -> KinematicState:
        return reference_state(self._m, pose)


def test_controller_commands_on_the_packed_path_equal_the_generic_path(g: GoughStewart) -> None:
    """A closed-loop run from yaw 1.2 rad (margin 0.13) toward yaw 1.55 rad (margin 0.005, next
    to the singular yaw): the forward-margin barrier becomes active and holds its bound 0.05,
    with the same statuses and commands on the packed state as on the reference calls."""
    ref_model = _ReferenceOnly(g)
    assert not isinstance(ref_model, PackedState)
    start = Pose(HOME, exp_so3([0.0, 0.0, 1.2]))
    target = Pose(HOME, exp_so3([0.0, 0.0, 1.55]))
    q0 = np.asarray(g.inverse_kinematics(start))
    lim = MotorLimits(velocity=0.2, acceleration=2.0, lower=q0 - 0.1, upper=q0 + 0.1)
    margin = SingularityMargin(inverse=0.2, forward=0.05)
    runs, ctrls = [], []
    for model in (g, ref_model):
        ctrl = ResolvedRateController(model, lim, margin, 2e-3)
        runs.append(simulate(model, ctrl, target, duration=0.2, pose0=start))
        ctrls.append(ctrl)
    assert ctrls[0]._kinematics.packed is not None and ctrls[1]._kinematics.packed is None
    a, b = runs
    assert a.completed and b.completed
    assert a.statuses == b.statuses == {"solved": 100}
    for ctrl in ctrls:
        assert "forward_margin" in ctrl.last.active_constraints
    assert 0.05 <= a.margins[:, -1].min() < 0.09
    np.testing.assert_allclose(a.qdot, b.qdot, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.margins, b.margins, rtol=0, atol=1e-12)
