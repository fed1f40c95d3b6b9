"""Motor force limits (planner.limits.force) in the fixed-path timing, the checker and the app.

The references are independent of the planner's rows: toppra's ``JointTorqueConstraint`` fed an
inverse dynamics in motor coordinates (forward kinematics, the twist from the Jacobians, the
velocity-product part of ``qddot`` from ``motor_accelerations``), finite differences of the
sampled twists, and ``model.inverse_dynamics`` called directly on stretched motions.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from planner import MotorLimits, time_optimal_along_path
from planner.app.pipeline import plan_scenario, result_of, track_scenario
from planner.app.report import ScenarioResult, summary_table
from planner.app.scenario import load_scenario, scenarios_dir
from planner.errors import (
    InvalidLimitsError,
    ScenarioError,
    UnsupportedLimitError,
)
from planner.limits import Dynamics, FootForce, LimitSet, MotorForce
from planner.topp.solve import solve_timing_adaptive
from planner.trajectory.path import SplinePath
from planner.trajectory.result import PathTrajectory
from screwkin import PlatformInertia
from screwkin.dynamics import motor_accelerations
from screwkin.manipulators import GoughStewart, TsaiTahmasebi
from screwkin.pose import Pose, exp_so3

TT = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
PAYLOAD = PlatformInertia.from_com(20.0, np.diag([0.05, 0.05, 0.08]), (0.0, 0.0, 0.03))
LIFT = scenarios_dir() / "payload_lift.toml"


def lift_path(n: int = 30) -> Pose:
    """A 5 cm lift with a small sideways bow, a tilt and a 11 deg turn."""
    s = np.linspace(0, 1, n)
    pos = np.stack([0.02 * np.sin(np.pi * s), 0.01 * s, 0.15 + 0.05 * s], 1)
    rv = np.stack([0.05 * np.sin(np.pi * s), 0 * s, 0.2 * s], 1)
    return Pose(pos, exp_so3(rv))


POSES = lift_path()
FAST = MotorLimits(velocity=0.5, acceleration=5.0)


def static_peak() -> float:
    return float(np.abs(Dynamics(PAYLOAD).static(TT, POSES)).max())


def forces_on(sample, inertia=PAYLOAD) -> np.ndarray:
    """``model.inverse_dynamics`` on a sample's poses, twists and twist rates."""
    tau = TT.inverse_dynamics(sample.poses, sample.twists, sample.twist_rates, inertia)
    return np.asarray(tau).reshape(len(sample.times), -1)


# -- the constructor and the refusals -----------------------------------------------------------


def test_force_fields_validate_and_decompose() -> None:
    lim = MotorLimits(velocity=1.0, acceleration=2.0, force=[10, 20, 30, 40, 50, 60])
    assert lim.n_axes == 6 and lim.has_force and not lim.has_feet
    with pytest.raises(InvalidLimitsError, match="force"):
        MotorLimits(velocity=1.0, acceleration=2.0, force=-1.0)
    with pytest.raises(InvalidLimitsError, match="per-axis lengths disagree"):
        MotorLimits(velocity=[1.0] * 6, acceleration=2.0, force=[1.0] * 3)
    feet = MotorLimits(velocity=1.0, acceleration=2.0, foot_force=[5.0, 6.0, 7.0])
    assert feet.n_axes == 6 and feet.has_feet
    items = LimitSet.build(TT, replace(lim, foot_force=feet.foot_force), dynamics=Dynamics(PAYLOAD))
    assert items.get(MotorForce).labels(TT) == tuple(f"force[{j}]" for j in range(6))
    assert items.get(FootForce).labels(TT) == ("foot_force[0]", "foot_force[1]", "foot_force[2]")
    assert items.rate_order("force[2]") is None


def test_a_force_limit_without_inertia_is_refused_by_name_before_any_work() -> None:
    lim = replace(FAST, force=100.0)
    with pytest.raises(UnsupportedLimitError, match=r"force.*inertia=PlatformInertia"):
        time_optimal_along_path(TT, POSES, lim)
    with pytest.raises(UnsupportedLimitError, match=r"foot_force.*PlanarFeet"):
        time_optimal_along_path(
            GoughStewart.symmetric(), POSES, replace(FAST, foot_force=1.0), inertia=PAYLOAD
        )
    # The checker cannot compute forces without the mass properties either.
    smp = time_optimal_along_path(TT, POSES, FAST).sample_at_rate(200)
    with pytest.raises(InvalidLimitsError, match="force"):
        LimitSet.build(TT, lim).excess(smp)
    # Every formulation lowers it once the dynamics are given.
    item = LimitSet.build(TT, lim, dynamics=Dynamics(PAYLOAD)).get(MotorForce)
    for formulation in ("plan", "topp", "control"):
        assert item.unsupported(TT, formulation) is None
    assert LimitSet.build(TT, lim).get(MotorForce).unsupported(TT, "control") is not None


# -- the checker --------------------------------------------------------------------------------


def test_sampled_twist_rates_are_the_derivative_of_the_twists_and_feed_the_checker() -> None:
    traj = time_optimal_along_path(TT, POSES, FAST)
    t = np.linspace(0.05, 0.9, 7) * traj.duration
    h = 1e-6
    fd = (traj.twist_at(t + h) - traj.twist_at(t - h)) / (2 * h)
    smp = traj.sample(t)
    np.testing.assert_allclose(smp.twist_rates, fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max())
    F = 50.0
    lim = LimitSet.build(TT, replace(FAST, force=F), dynamics=Dynamics(PAYLOAD))
    ex = lim.excess(smp)
    tau = forces_on(smp)
    for j in range(6):
        np.testing.assert_allclose(ex[f"force[{j}]"], np.abs(tau[:, j]) / F - 1, rtol=1e-12)


def test_stretch_restores_the_force_limit_exactly() -> None:
    """``k`` from :meth:`ForceLimit.stretch`: the motion slowed by ``k`` (twist / k, rate / k^2)
    meets the limit, with equality where ``k > 1``."""
    traj = time_optimal_along_path(TT, POSES, FAST)
    smp = traj.sample(np.linspace(0, traj.duration, 40))
    F = 1.1 * static_peak()
    for item, ratio in (
        (MotorForce(np.full(6, F), Dynamics(PAYLOAD)), lambda tau: np.abs(tau)),
        (
            FootForce(np.full(3, F), Dynamics(PAYLOAD)),
            lambda tau: np.linalg.norm(tau.reshape(len(tau), 3, 2), axis=-1),
        ),
    ):
        k = np.stack(list(item.stretch(TT, smp).values()), axis=1)
        assert np.all(k >= 1) and np.any(k > 1.05)
        for i in range(k.shape[1]):
            kk = k[:, i]
            tau = TT.inverse_dynamics(
                smp.poses, smp.twists / kk[:, None], smp.twist_rates / kk[:, None] ** 2, PAYLOAD
            )
            r = ratio(np.asarray(tau))[:, i] / F
            assert np.all(r <= 1 + 1e-9)
            np.testing.assert_allclose(r[kk > 1], 1.0, rtol=1e-9)
    small = MotorForce(np.full(6, 0.5 * static_peak()), Dynamics(PAYLOAD))
    assert np.isinf(np.stack(list(small.stretch(TT, smp).values()))).any()


def test_pose_violations_name_a_payload_the_motors_cannot_hold() -> None:
    F = 0.8 * static_peak()
    lim = LimitSet.build(TT, replace(FAST, force=F), dynamics=Dynamics(PAYLOAD))
    broken = [v for k in range(len(POSES)) for v in lim.pose_violations(POSES[k])]
    assert broken and all(v.label.startswith("force[") for v in broken)
    assert "holding the payload at rest" in str(broken[0])


# -- fixed-path timing --------------------------------------------------------------------------


def toppra_duration(path: SplinePath, lim: MotorLimits, grid: np.ndarray) -> float:
    """toppra with its JointTorqueConstraint on the inverse dynamics in motor coordinates
    (docs/forces.md): pose = FK(q), xi = (J_q^-1 J_x)^-1 qdot, h = qddot of (xi, 0),
    xi_dot = (J_q^-1 J_x)^-1 (qddot - h), tau = inverse_dynamics(pose, xi, xi_dot)."""
    pytest.importorskip("toppra")
    import toppra
    import toppra.algorithm
    import toppra.constraint
    from toppra.constraint import DiscretizationType

    def inv_dyn(q, qd, qdd):
        k = int(np.argmin(np.linalg.norm(path.q_knots - q, axis=1)))
        pose = TT.forward_kinematics(q, path.poses[k])
        Jx, Jq = (np.asarray(J, dtype=float) for J in TT.jacobians(pose))
        M = np.linalg.solve(Jq, Jx)
        xi = np.linalg.solve(M, qd)
        h = motor_accelerations(TT, pose, xi, np.zeros(6))[1]
        xid = np.linalg.solve(M, qdd - h)
        return np.asarray(TT.inverse_dynamics(pose, xi, xid, PAYLOAD)).reshape(-1)

    spline = toppra.SplineInterpolator(path.s, path.q_knots)
    constraints = [
        toppra.constraint.JointVelocityConstraint(np.stack([-lim.velocity, lim.velocity], 1)),
        toppra.constraint.JointAccelerationConstraint(
            np.stack([-lim.acceleration, lim.acceleration], 1)
        ),
        toppra.constraint.JointTorqueConstraint(
            inv_dyn,
            np.stack([-lim.force, lim.force], 1),
            np.zeros(6),
            discretization_scheme=DiscretizationType.Interpolation,
        ),
    ]
    algo = toppra.algorithm.TOPPRA(constraints, spline, gridpoints=grid, solver_wrapper="seidel")
    _, sd, _ = algo.compute_parameterization(0, 0)
    return float(np.sum(2 * np.diff(grid) / (sd[1:] + sd[:-1])))


def test_topp_with_force_limits_matches_toppra_joint_torque_constraint() -> None:
    lim = replace(FAST, force=1.15 * static_peak()).bind(TT)
    grid = np.linspace(0, 1, 60)
    ref = toppra_duration(SplinePath(TT, POSES), lim, grid)
    ours = time_optimal_along_path(
        TT, POSES, lim, gridpoints=grid, interior_checks=0, tolerance=None, inertia=PAYLOAD
    )
    free = time_optimal_along_path(TT, POSES, FAST, gridpoints=grid, interior_checks=0)
    assert free.duration < 0.97 * ref  # the force limit binds
    assert ours.duration == pytest.approx(ref, rel=1e-3)  # brief: 1 %; measured 4e-7


@pytest.mark.parametrize("kind", ["force", "foot_force"])
def test_topp_holds_force_limits_on_a_dense_resample(kind: str) -> None:
    F = 1.15 * static_peak()
    lim = replace(FAST, **{kind: F})
    traj = time_optimal_along_path(TT, POSES, lim, inertia=PAYLOAD)
    smp = traj.sample_at_rate(2000)
    tau = forces_on(smp)
    ratio = (
        np.abs(tau) / F
        if kind == "force"
        else (np.linalg.norm(tau.reshape(len(tau), 3, 2), axis=-1) / F)
    )
    # Held to the default tolerance (1 %) between check points; and it binds (the foot disk
    # by its inscribed 16-gon, which gives away at most 1 - cos(pi/16) = 1.9 %).
    assert ratio.max() <= 1.01
    assert ratio.max() >= (0.99 if kind == "force" else np.cos(np.pi / 16) - 0.01)
    free = time_optimal_along_path(TT, POSES, FAST)
    assert traj.duration > 1.03 * free.duration
    check = LimitSet.build(TT, lim, dynamics=Dynamics(PAYLOAD)).excess(smp)
    assert max(v.max() for k, v in check.items() if k.startswith(kind)) <= 0.01


def loop_path(n: int = 30) -> Pose:
    """A tilting loop (the test loop of tests/test_toppath.py): fast, with centripetal forces."""
    s = np.linspace(0, 1, n)
    pos = np.stack(
        [0.05 * np.sin(2 * np.pi * s), 0.04 * (1 - np.cos(2 * np.pi * s)), 0.15 + 0.02 * s], 1
    )
    rv = np.stack([0.1 * np.sin(np.pi * s), 0.1 * s, 0.2 * s], 1)
    return Pose(pos, exp_so3(rv))


def test_adaptive_loop_samples_force_limits_between_check_points() -> None:
    """On a sparse grid the force excess midway between check points is several percent; the
    adaptive loop refines until its sampled excess is within tolerance, and reports it. The
    sample tracks the dense excess (it is not a certificate)."""
    poses = loop_path()
    F = 2.0 * float(np.abs(Dynamics(PAYLOAD).static(TT, poses)).max())
    path = SplinePath(TT, poses)
    limits = LimitSet.build(
        TT, MotorLimits(velocity=5.0, acceleration=100.0, force=F), dynamics=Dynamics(PAYLOAD)
    )
    grid = np.linspace(0, 1, 15)
    tol = 2e-3
    coarse, b0 = solve_timing_adaptive(path, limits, grid, 0, tolerance=None)
    fine, b1 = solve_timing_adaptive(path, limits, grid, 0, tolerance=tol)
    assert b0.sampled["force"] > 0.02
    assert b1.sampled["force"] <= tol
    assert len(fine.s) > len(coarse.s)
    assert "force" not in b1.factors  # not certified, only sampled
    for timing, sampled in ((coarse, b0.sampled["force"]), (fine, b1.sampled["force"])):
        smp = PathTrajectory(TT, path, timing).sample_at_rate(5000)
        dense = max(v.max() for k, v in limits.excess(smp).items() if k.startswith("force"))
        assert sampled <= dense + 1e-12 and dense <= 1.2 * max(sampled, tol)


def test_gravity_and_carriage_masses_enter_the_timing() -> None:
    F = 1.15 * static_peak()
    lim = replace(FAST, force=F)
    base = time_optimal_along_path(TT, POSES, lim, inertia=PAYLOAD)
    weightless = time_optimal_along_path(TT, POSES, lim, inertia=PAYLOAD, gravity=(0, 0, 0))
    heavy = time_optimal_along_path(TT, POSES, lim, inertia=PAYLOAD, carriage_mass=2.0)
    assert weightless.duration < base.duration < heavy.duration


# -- the app ------------------------------------------------------------------------------------


def test_payload_lift_scenario_is_force_limited_and_reports_it() -> None:
    s = load_scenario(LIFT)
    assert s.payload is not None and s.payload.inertia.mass == pytest.approx(25.0)
    plan = plan_scenario(s)
    r = result_of(s, plan)
    assert not plan.violations
    assert r.force_ratio == pytest.approx(1.0, abs=0.01)
    assert r.force_limit_n == pytest.approx(150.0)
    assert r.speed_ratio < 0.9 and r.acceleration_ratio < 0.9  # the force decides
    free = plan_scenario(replace(s, limits=replace(s.limits, force=None)))
    assert free.trajectory.duration < 0.5 * plan.trajectory.duration
    tracked = result_of(s, plan, track_scenario(s, plan))
    assert not tracked.violations and tracked.closed_loop_force_ratio is not None


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = LIFT.read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / "v.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


def test_scenario_force_keys_without_payload_or_bad_payload_are_refused_by_key(
    tmp_path: Path,
) -> None:
    start = LIFT.read_text().index("[payload]")
    end = LIFT.read_text().index("[margin]")
    no_payload = _variant(tmp_path, LIFT.read_text()[start:end], "")
    with pytest.raises(ScenarioError, match=r"limits\.force_n.*\[payload\]"):
        load_scenario(no_payload)
    with pytest.raises(ScenarioError, match=r"payload\.mass_kg"):
        load_scenario(_variant(tmp_path, "mass_kg = 25.0", "mass_kg = -1.0"))
    with pytest.raises(ScenarioError, match=r"payload\.inertia_kg_m2"):
        load_scenario(_variant(tmp_path, "[0.10, 0.10, 0.15]", "[0.10, 0.10, 0.50]"))
    full = _variant(
        tmp_path, "[0.10, 0.10, 0.15]", "[[0.10, 0.0, 0.0], [0.0, 0.10, 0.0], [0.0, 0.0, 0.15]]"
    )
    np.testing.assert_allclose(
        load_scenario(full).payload.inertia.inertia_about_com, np.diag([0.10, 0.10, 0.15])
    )
    weak = _variant(tmp_path, "force_n = 150.0", "force_n = 100.0")
    with pytest.raises(ScenarioError, match=r"task\.path.*holding the payload at rest"):
        load_scenario(weak)


def test_bench_table_shows_the_force_column_only_with_a_payload() -> None:
    from rich.console import Console

    r = ScenarioResult("payload-lift", "x", "tsai_tahmasebi", "fixed_path", duration_s=0.25)
    r.peak_force_n, r.force_limit_n, r.force_ratio = 1499.6, 1500.0, 0.9997
    plain = ScenarioResult("machining-circle", "y", "tsai_tahmasebi", "fixed_path")
    for rows, shown in (([r, plain], True), ([plain], False)):
        console = Console(width=80, record=True, color_system=None)
        console.print(summary_table(rows))
        text = console.export_text()
        assert max(len(line) for line in text.splitlines()) <= 80
        assert ("1500/1500" in text) == shown and ("force" in text) == shown
