"""The planner's derivative blocks take the geometry as an input, so a new design compiles nothing.

Checked independently of the shared Functions: the knot outputs, Jacobian and weighted Hessian
with the geometry fed as a vector against the same quantities built the old way, with the
model's numeric geometry baked into the expression, at random knots, for two designs of each
model (a symmetric one and a perturbed, asymmetric one); and the C compiler invocations counted
(``subprocess.Popen`` in :mod:`planner.trajopt._compiled`) while planning on a second design.
"""

from __future__ import annotations

import logging

import casadi as ca
import numpy as np
import pytest

from planner import MotorLimits, PlanOptions, SingularityMargin, plan_trajectory
from planner.trajopt import _compiled
from planner.trajopt.blocks import _BLOCKS
from planner.trajopt.knot_kinematics import knot_function, knot_outputs
from screwkin import Pose
from screwkin.manipulators.base import GeometryParameters
from screwkin.manipulators.gough_stewart.model import GoughStewart
from screwkin.manipulators.three_rps.model import ThreeRPS
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi

RNG = np.random.default_rng(12)


def _perturbed_tt() -> TsaiTahmasebi:
    base = TsaiTahmasebi.symmetric(platform_radius=0.12, limb_length=0.27, axis_angle=0.2)
    b = base.platform_points + np.c_[RNG.uniform(-0.01, 0.01, (3, 2)), np.zeros(3)]
    e = base.revolute_axes + np.c_[RNG.uniform(-0.1, 0.1, (3, 2)), np.zeros(3)]
    return TsaiTahmasebi(b, e, [0.26, 0.27, 0.28], branches=(1, -1, 1))


def _perturbed_gs() -> GoughStewart:
    base = GoughStewart.symmetric(base_radius=0.3, platform_radius=0.12)
    return GoughStewart(
        base.base_points + RNG.uniform(-0.01, 0.01, (6, 3)),
        base.platform_points + RNG.uniform(-0.01, 0.01, (6, 3)),
        characteristic_length=0.2,
    )


def _perturbed_rps() -> ThreeRPS:
    base = ThreeRPS.symmetric(base_radius=0.22, platform_radius=0.09)
    return ThreeRPS(
        base.base_points + RNG.uniform(-0.01, 0.01, (3, 3)),
        base.base_axes + RNG.uniform(-0.05, 0.05, (3, 3)),
        base.platform_points + RNG.uniform(-0.01, 0.01, (3, 3)),
    )


#: (model, height of the random knots): two designs per class.
DESIGNS = {
    "tt": [(TsaiTahmasebi.symmetric(), 0.18), (_perturbed_tt(), 0.2)],
    "gs": [(GoughStewart.symmetric(), 0.25), (_perturbed_gs(), 0.28)],
    "rps": [(ThreeRPS.symmetric(), 0.25), (_perturbed_rps(), 0.22)],
}


def _knots(height: float, n: int = 4) -> list[np.ndarray]:
    """Random knot states ``[p; r; xi; xi_dot]`` near the level pose at ``height``."""
    return [
        np.concatenate(
            [
                [*RNG.uniform(-0.02, 0.02, 2), height + RNG.uniform(-0.01, 0.01)],
                RNG.uniform(-0.15, 0.15, 3),
                RNG.uniform(-0.5, 0.5, 6),
                RNG.uniform(-3.0, 3.0, 6),
            ]
        )
        for _ in range(n)
    ]


def _baked(model) -> tuple[ca.Function, ca.Function, ca.Function]:
    """The knot outputs, their Jacobian and weighted Hessian with the geometry as constants
    (the construction before the geometry became an input)."""
    x, R_ref, outs = knot_outputs(model, ca.SX(0, 1))
    o = ca.vertcat(*outs)
    w = ca.SX.sym("w", o.shape[0])
    return (
        ca.Function("o", [x, R_ref], [o]),
        ca.Function("J", [x, R_ref], [ca.jacobian(o, x)]),
        ca.Function("H", [x, R_ref, w], [ca.hessian(ca.dot(w, o), x)[0]]),
    )


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_parameterised_blocks_match_the_baked_geometry(name):
    """Outputs, Jacobian and Hessian with ``g`` as an input equal the baked ones to rounding."""
    kfs = [knot_function(model) for model, _ in DESIGNS[name]]
    assert kfs[0].hessian is kfs[1].hessian  # one Function for both designs
    assert not np.allclose(kfs[0].geometry, kfs[1].geometry)
    for (model, height), kf in zip(DESIGNS[name], kfs, strict=True):
        assert isinstance(model, GeometryParameters)
        np.testing.assert_array_equal(kf.geometry, model.geometry_vector())
        o_ref, J_ref, H_ref = _baked(model)
        R_ref = Pose.from_rotvec(np.zeros(3), RNG.uniform(-0.1, 0.1, 3)).rotation
        g = kf.geometry_dm
        for x in _knots(height):
            w = RNG.standard_normal(kf.n_out)
            o = np.asarray(o_ref(x, R_ref)).ravel()
            assert np.all(np.isfinite(o))
            got = np.asarray(kf.stacked(x, R_ref, g)).ravel()
            np.testing.assert_allclose(got, o, rtol=1e-12, atol=1e-12)
            bound = np.concatenate([np.asarray(v).ravel() for v in kf.function(x, R_ref)])
            np.testing.assert_allclose(bound, o, rtol=1e-12, atol=1e-12)
            J = np.asarray(ca.DM(J_ref(x, R_ref)))
            np.testing.assert_allclose(
                np.asarray(ca.DM(kf.jacobian(x, R_ref, g))), J, rtol=0, atol=1e-11 * abs(J).max()
            )
            H = np.triu(np.asarray(ca.DM(H_ref(x, R_ref, w))))
            np.testing.assert_allclose(
                np.asarray(ca.DM(kf.hessian(x, R_ref, w, g))),
                H,
                rtol=0,
                atol=1e-11 * abs(H).max(),
            )


LIMITS = MotorLimits(velocity=0.5, acceleration=5.0)
MARGIN = SingularityMargin(inverse=0.2, forward=0.05)
START = Pose(np.array([0.0, 0.0, 0.18]), np.eye(3))
GOAL = Pose.from_rotvec(np.array([0.03, 0.02, 0.19]), np.array([0.05, 0.0, 0.1]))


class _Counter:
    """``subprocess.Popen`` that counts its calls."""

    def __init__(self, real):
        self.real, self.calls = real, 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        return self.real(*args, **kwargs)


@pytest.mark.skipif(_compiled.compiler() is None, reason="no C compiler")
def test_a_plan_on_a_second_geometry_compiles_nothing(monkeypatch, caplog, tmp_path):
    options = PlanOptions(compiled=True)
    first = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
    plan_trajectory(first, START, GOAL, LIMITS, MARGIN, knots=12, options=options)
    counter = _Counter(_compiled.subprocess.Popen)
    monkeypatch.setattr(_compiled.subprocess, "Popen", counter)
    second = TsaiTahmasebi.symmetric(platform_radius=0.11, limb_length=0.27, axis_angle=0.1)
    with caplog.at_level(logging.INFO, logger="screwplan"):
        planned = plan_trajectory(second, START, GOAL, LIMITS, MARGIN, knots=12, options=options)
    shared = knot_function(second).stacked
    assert shared is knot_function(first).stacked
    assert any(b.compiled for kf, b in _BLOCKS.values() if kf is shared)
    assert planned.duration > 0 and counter.calls == 0
    assert not [r for r in caplog.records if "compiling" in r.getMessage()]
    # Control: the counter and the notice see a compilation that does run (a new Function, in
    # an empty cache).
    monkeypatch.setenv("SCREWPLAN_CACHE", str(tmp_path))
    x = ca.SX.sym("x")
    with caplog.at_level(logging.INFO, logger="screwplan"):
        done = _compiled.compiled([ca.Function("control", [x], [2 * x])], "the control")
    assert done is not None and float(done[0](3.0)) == 6.0
    assert counter.calls == 1
    notices = [r.getMessage() for r in caplog.records if "compiling" in r.getMessage()]
    assert len(notices) == 1 and "the control" in notices[0]


def test_without_a_compiler_the_blocks_stay_interpreted(monkeypatch):
    monkeypatch.setattr(_compiled, "compiler", lambda: None)
    x = ca.SX.sym("x")
    assert _compiled.compiled([ca.Function("plain", [x], [x])]) is None
