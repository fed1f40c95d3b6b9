"""The compiled dual active-set QP solver against DAQP, and the controller's fused tick against
the path that calls the solver from Python (deterministic; no timing)."""

from __future__ import annotations

import _soak
import numpy as np
import pytest
from conftest import DT, HOME

from planner import MotorLimits, ResolvedRateController, SingularityMargin
from planner.control.active_set import (
    ITERATION_LIMIT,
    NOT_CONVEX,
    NOT_FINITE,
    PRIMAL_INFEASIBLE,
    SOLVED,
    ActiveSetWorkspace,
    _qr,
    _qr_add,
    solve_dense,
)
from planner.errors import InvalidStateError
from screwkin import Pose

daqp = pytest.importorskip("daqp")


def _random_qp(rng, n, m, feasible=True):
    """A strictly convex QP whose box and rows hold at a random point (when ``feasible``),
    with some bounds absent and some rows one-sided."""
    B = rng.standard_normal((n, n))
    P = B @ B.T + 1e-3 * np.eye(n)
    q = 3.0 * rng.standard_normal(n)
    A = rng.standard_normal((m, n))
    x0 = rng.uniform(-0.5, 0.5, n) if feasible else np.zeros(n)
    lb, ub = x0 - rng.uniform(0.05, 1.0, n), x0 + rng.uniform(0.05, 1.0, n)
    r0 = A @ x0
    l, u = r0 - rng.uniform(0.0, 0.5, m), r0 + rng.uniform(0.0, 0.5, m)
    lb[rng.random(n) < 0.2] = -np.inf
    ub[rng.random(n) < 0.2] = np.inf
    l[rng.random(m) < 0.3] = -np.inf
    u[rng.random(m) < 0.1] = np.inf
    return P, q, lb, ub, A, l, u


def _daqp(P, q, lb, ub, A, l, u):
    bu = np.clip(np.concatenate([ub, u]), -1e30, 1e30)
    bl = np.clip(np.concatenate([lb, l]), -1e30, 1e30)
    sense = np.zeros(len(bu), dtype=np.int32)
    return daqp.solve(P, q, A, bu, bl, sense, primal_tol=1e-10, iter_limit=500)


def _solve(ws, P, q, lb, ub, A, l, u, iter_limit=200):
    return solve_dense(P, q, lb, ub, A, l, u, ws.x, ws.wsf, ws.ws_k, ws.ws_s, 1e-10, iter_limit)


@pytest.mark.parametrize("n", [3, 4, 6])
def test_random_qps_match_daqp(n):
    rng = np.random.default_rng(n)
    for _ in range(60):
        m = int(rng.integers(0, 30))
        qp = _random_qp(rng, n, m)
        ws = ActiveSetWorkspace(n, m)
        status, its = _solve(ws, *qp)
        x_ref, _, flag, _ = _daqp(*qp)
        assert flag == 1 and status == SOLVED
        np.testing.assert_allclose(ws.x, x_ref, atol=1e-9)
        _, _, lb, ub, A, l, u = qp
        assert np.all(lb - 1e-10 <= ws.x) and np.all(ws.x <= ub + 1e-10)
        assert np.all(l - 1e-10 <= A @ ws.x) and np.all(A @ ws.x <= u + 1e-10)
        # warm started from its own working set, the same problem takes no iteration
        x1 = ws.x.copy()
        status, its = _solve(ws, *qp)
        assert status == SOLVED and its == 0
        np.testing.assert_allclose(ws.x, x1, atol=1e-12)


def test_warm_start_from_a_neighbouring_problem_gives_the_same_answer():
    rng = np.random.default_rng(11)
    n, m = 6, 28
    P, q, lb, ub, A, l, u = _random_qp(rng, n, m)
    ws = ActiveSetWorkspace(n, m)
    for k in range(40):  # a slowly moving cost, like the controller's ticks
        qk = q + 0.3 * np.sin(0.2 * k) * np.ones(n)
        status, _ = _solve(ws, P, qk, lb, ub, A, l, u)
        cold = ActiveSetWorkspace(n, m)
        assert status == SOLVED and _solve(cold, P, qk, lb, ub, A, l, u)[0] == SOLVED
        np.testing.assert_allclose(ws.x, cold.x, atol=1e-10)


def test_infeasible_rows_are_reported_as_daqp_reports_them():
    rng = np.random.default_rng(5)
    n, m = 4, 6
    P, q, lb, ub, A, l, u = _random_qp(rng, n, m)
    A[1] = A[0]
    l[0], u[0], l[1], u[1] = 1.0, 2.0, 3.0, 4.0  # the same row in [1, 2] and in [3, 4]
    ws = ActiveSetWorkspace(n, m)
    status, _ = _solve(ws, P, q, lb, ub, A, l, u)
    assert status == PRIMAL_INFEASIBLE
    assert ws.ws_k[n] == 0  # no warm start kept from a failure
    assert _daqp(P, q, lb, ub, A, l, u)[2] < 1


def test_column_by_column_qr_is_householder_qr_and_extends_bit_for_bit():
    """The working set's QR: ``Q`` orthogonal with ``Q R = N`` (numpy's ``R`` up to the
    signs of its rows), a factorisation extended by one column equal to the one from scratch
    to the last bit, and a dependent column refused with the factored ones left as they were."""
    rng = np.random.default_rng(5)
    n = 6
    for p in range(1, n + 1):
        Nw = np.zeros((n, n + 1))
        Nw[:, :p] = rng.standard_normal((n, p))
        Qm, R, Hr, hh = np.zeros((n, n)), np.zeros((n + 1, n + 1)), np.zeros((n, n)), np.zeros(n)
        assert _qr(Nw, p, Qm, R, Hr, hh)
        np.testing.assert_allclose(Qm @ Qm.T, np.eye(n), atol=1e-14)
        np.testing.assert_allclose(Qm[:, :p] @ R[:p, :p], Nw[:, :p], atol=1e-14)
        np.testing.assert_allclose(
            np.abs(R[:p, :p]), np.abs(np.linalg.qr(Nw[:, :p])[1]), atol=1e-13
        )
        Qs, Rs, Hs, hs = np.zeros_like(Qm), np.zeros_like(R), np.zeros_like(Hr), np.zeros_like(hh)
        assert _qr(Nw, p - 1, Qs, Rs, Hs, hs)
        assert _qr_add(Nw, p - 1, Qs, Rs, Hs, hs)
        assert np.array_equal(Qs, Qm) and np.array_equal(Rs[:p, :p], R[:p, :p])
        if p < n:
            Nw[:, p] = Nw[:, :p] @ rng.standard_normal(p)  # in the span of the others
            Q0, R0 = Qm.copy(), R[:p, :p].copy()
            assert not _qr_add(Nw, p, Qm, R, Hr, hh)
            assert np.array_equal(Qm, Q0) and np.array_equal(R[:p, :p], R0)


def test_bad_data_and_budget():
    rng = np.random.default_rng(2)
    n, m = 5, 12
    P, q, lb, ub, A, l, u = _random_qp(rng, n, m)
    ws = ActiveSetWorkspace(n, m)
    assert _solve(ws, -P, q, lb, ub, A, l, u)[0] == NOT_CONVEX
    q_nan = q.copy()
    q_nan[2] = np.nan
    assert _solve(ws, P, q_nan, lb, ub, A, l, u)[0] == NOT_FINITE
    status, its = _solve(ws, P, 50.0 * q, lb, ub, A, l, u)
    assert status == SOLVED and its >= 2
    ws.reset()
    assert _solve(ws, P, 50.0 * q, lb, ub, A, l, u, iter_limit=1) == (ITERATION_LIMIT, 1)


def _run(ctrl, model, ticks, targets, rng_seed=0):
    """Commands and statuses of a closed loop from HOME toward ``targets`` (switching evenly)."""
    q = np.asarray(model.inverse_kinematics(HOME), dtype=float)
    pose = HOME
    out, statuses, reasons = [], [], []
    for k in range(ticks):
        target = targets[k * len(targets) // ticks]
        u = ctrl.step(q, pose, target)
        out.append(u)
        statuses.append(ctrl.last.status)
        reasons.append(ctrl.last.solver_status)
        q = q + DT * u
        pose = model.forward_kinematics(q, pose)
    return np.array(out), statuses, reasons


def _step_workload(model):
    q0 = np.asarray(model.inverse_kinematics(HOME), dtype=float)
    limits = MotorLimits(
        velocity=0.5, acceleration=5.0, lower=q0 - 0.08, upper=q0 + 0.08,
        foot_speed=0.5, foot_acceleration=6.0,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    targets = [
        Pose.from_rotvec(HOME.position + rng.uniform(-0.04, 0.04, 3), rng.uniform(-0.2, 0.2, 3))
        for _ in range(3)
    ]
    return limits, targets


@pytest.mark.parametrize("lag", [0.0, 0.01])
def test_fused_tick_equals_daqp_and_the_unfused_path(model, lag):
    """On a step-target run (from rest, retargeted, foot polygons, barriers; with and without
    the controller's 10 ms motor-lag model, whose guard works at the rest position) the fused
    tick's commands equal DAQP's and those of the same solver called from Python."""
    limits, targets = _step_workload(model)
    margin = SingularityMargin(0.2, 0.05)
    kw = {"motor_lag": lag}
    fused = ResolvedRateController(model, limits, margin, DT, solver="active-set", **kw)
    assert fused._fused is not None
    unfused = ResolvedRateController(model, limits, margin, DT, solver="active-set", **kw)
    unfused._fused = None
    ref = ResolvedRateController(model, limits, margin, DT, solver="daqp", **kw)
    u_f, s_f, r_f = _run(fused, model, 450, targets)
    u_p, s_p, r_p = _run(unfused, model, 450, targets)
    u_d, s_d, _ = _run(ref, model, 450, targets)
    assert s_f.count("fallback") == 0
    assert s_f == s_p == s_d and r_f == r_p
    np.testing.assert_allclose(u_f, u_p, atol=1e-12)
    np.testing.assert_allclose(u_f, u_d, atol=1e-9)
    assert np.max(np.abs(u_f)) > 0.1  # the run does move


def _soak_ticks(monkeypatch, config, seed, fused):
    """A short soak run (:func:`_soak.soak`, three targets) with the active-set solver, fused
    or with the solver called from Python: the run and per tick the status, solver status,
    iterations and margin-guard corrections."""
    ticks = []

    class Recording(ResolvedRateController):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            assert self._fused is not None
            if not fused:
                self._fused = None

        def step(self, *args):
            u = super().step(*args)
            rep = self.last
            ticks.append((rep.status, rep.solver_status, rep.iterations, self._guard.corrections))
            return u

    monkeypatch.setattr(_soak, "ResolvedRateController", Recording)
    return _soak.soak(config, seed, 3, solver="active-set"), ticks


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("config", (*_soak.CONFIGS, _soak.OUTSIDE[0]), ids=lambda c: c.name)
def test_fused_tick_equals_the_unfused_path_on_the_soak(monkeypatch, config, seed):
    """Every soak configuration (travel, foot polygons, modelled lag, pose and reading noise,
    and an unmodelled lag, whose ticks fall back and whose run loses forward kinematics):
    the fused tick gives the commands, statuses, reasons, iterations and corrections of the
    path that calls the same solver from Python, tick for tick."""
    run_f, ticks_f = _soak_ticks(monkeypatch, config, seed, fused=True)
    run_p, ticks_p = _soak_ticks(monkeypatch, config, seed, fused=False)
    assert ticks_f == ticks_p
    assert run_f.ticks == run_p.ticks and run_f.fk_lost == run_p.fk_lost
    np.testing.assert_allclose(run_f.result.qdot, run_p.result.qdot, rtol=0.0, atol=1e-12)
    assert np.max(np.abs(run_f.result.qdot)) > 0.1


def test_the_soak_equivalence_reaches_the_guards_corrections_and_fallbacks(monkeypatch):
    """The soak cases above take the guard's correction and fallback paths (pose noise from
    the issue's start; the unmodelled lag), so the equivalence covers them."""
    _, noisy = _soak_ticks(monkeypatch, _soak.CONFIGS[5], 0, fused=True)
    _, lagged = _soak_ticks(monkeypatch, _soak.OUTSIDE[0], 0, fused=True)
    assert sum(t[3] for t in noisy) > 0
    assert any(t[0] == "fallback" and t[1].startswith("margin") for t in noisy + lagged)


def test_fused_tick_errors_and_fallbacks_match_the_unfused_path(model, q_home):
    limits, _ = _step_workload(model)
    ctrl = ResolvedRateController(model, limits, SingularityMargin(0.2, 0.05), DT, "active-set")
    with pytest.raises(InvalidStateError, match="q"):
        ctrl.step(np.full(6, np.nan), HOME, HOME)
    with pytest.raises(InvalidStateError, match="feedforward"):
        ctrl.step(q_home, HOME, HOME, np.full(6, np.inf))
    # an unreachable measured pose: the model's error names it, the command brakes, as on
    # the path with DAQP called from Python
    ref = ResolvedRateController(model, limits, SingularityMargin(0.2, 0.05), DT, "daqp")
    far = Pose(np.array([0.0, 0.0, 0.9]), np.eye(3))
    for c in (ctrl, ref):
        c.reset(qdot=np.full(6, 0.3))
    u, u_ref = ctrl.step(q_home, far, HOME), ref.step(q_home, far, HOME)
    assert ctrl.last.status == ref.last.status == "fallback"
    assert ctrl.last.solver_status == ref.last.solver_status
    assert ctrl.last.solver_status.startswith("kinematics failed:")
    np.testing.assert_array_equal(u, u_ref)
    assert np.all(u < 0.3)
