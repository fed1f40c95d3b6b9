"""``ResolvedRateController(..., warmup=pose)`` leaves no lazy compilation for a tick, and no
trace in the controller's state.

Every kernel a tick can call is compiled (or loaded from numba's cache) on the first call of its
argument types. The check runs in a fresh interpreter (this file run as a script) so that the
compilations of other tests cannot hide a missing one: it builds a warmed controller for one
robot, then runs ticks that take every path (solved, the margin guard's second Newton step and
secant correction, the margin fallback, the kinematics fallback, ``step_from_motors``, the
accessors) with numba's ``Dispatcher._compile_for_args`` (the entry of every lazy compilation
and cache load) wrapped to record each call. With ``solver="active-set"`` on the
Tsai-Tahmasebi robot those ticks are one compiled call each (:mod:`planner.control._fused`),
but for the kinematics fallback, which takes the path that calls the solver from Python.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import json
import os
import subprocess
import sys
from typing import Any

import numpy as np
import pytest

from planner import MotorLimits, ResolvedRateController, SingularityMargin
from screwkin import Pose
from screwkin.manipulators import GoughStewart, ThreeRPS, TsaiTahmasebi
from screwkin.manipulators.base import LowerMobility

DT = 0.002
#: Near the forward bound of the symmetric Tsai-Tahmasebi robot (forward margin 0.069).
TT_POSE = Pose.from_rotvec([-0.0405, -0.0882, 0.0456], np.radians([24.98, 50.13, 33.72]))
TT_GOAL = Pose.from_rotvec([-0.1264, -0.0683, 0.2027], np.radians([13.23, -7.75, -1.74]))
#: A previous command from which the first tick at ``TT_POSE`` toward ``TT_GOAL`` takes one
#: secant correction of the margin guard and is then solved (found by a random search).
TT_CORRECTED = [-0.1673, -0.1017, -0.2971, -0.4493, -0.2871, 0.4155]
#: Modules whose classes' methods make up the tick (with the accessors and the fallback).
TICK_MODULES = (
    "planner.control.rrc",
    "planner.control.margin_guard",
    "planner.control.stop_point",
    "planner.control.backends",
    "planner.control.kinematics",
    "planner.control.assembly",
)


def _case(name: str) -> tuple[Any, Pose, Pose]:
    """Robot, a pose near its forward bound and a nearby target."""
    if name == "tsai_tahmasebi":
        return TsaiTahmasebi.symmetric(), TT_POSE, TT_GOAL
    if name == "gough_stewart":
        pose = Pose.from_rotvec([0.0, 0.0, 0.25], [0.3, 0.2, 0.1])
        return GoughStewart.symmetric(), pose, Pose.from_rotvec([0.01, 0.0, 0.25], [0.3, 0.2, 0.0])
    rps = ThreeRPS.symmetric()
    return rps, rps.complete_pose(0.28, 0.15, -0.1), rps.complete_pose(0.27, 0.1, -0.05)


def _controller(name: str, solver: str, warm: bool, lag: float = 0.0) -> ResolvedRateController:
    """A controller whose bounds sit just under the margins at the case's pose (5e-3 under the
    forward margin), so a fast approach falls back."""
    robot, pose, _ = _case(name)
    st = robot.evaluate(pose)
    margin = SingularityMargin(
        float(np.min(st.inverse_margins)) - 0.05, float(st.forward_margin) - 0.005
    )
    q = np.asarray(robot.inverse_kinematics(pose), dtype=float)
    limits = MotorLimits(velocity=0.5, acceleration=5.0, lower=q - 0.1, upper=q + 0.1)
    return ResolvedRateController(
        robot, limits, margin, DT, solver=solver, motor_lag=lag, warmup=pose if warm else None
    )


def tick_kernels(skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """The numba dispatchers that the methods of the tick's classes (:data:`TICK_MODULES`)
    call from Python, by qualified name, read from their source (``name(...)`` of a module
    global, ``alias.name(...)`` of an imported module), except in the classes and methods
    (``"Class.method"``) named in ``skip``. Kernels called only from other kernels are
    compiled into their callers and have no signatures of their own when those are loaded
    from the cache, so they are not listed."""
    from numba.core.registry import CPUDispatcher

    out: dict[str, Any] = {}
    for modname in TICK_MODULES:
        mod = importlib.import_module(modname)
        tree = ast.parse(inspect.getsource(mod))
        methods = [
            m
            for c in tree.body
            if isinstance(c, ast.ClassDef) and c.name not in skip
            for m in c.body
            if isinstance(m, ast.FunctionDef) and f"{c.name}.{m.name}" not in skip
        ]
        for method in methods:
            for call in (n for n in ast.walk(method) if isinstance(n, ast.Call)):
                f, obj = call.func, None
                if isinstance(f, ast.Name):
                    obj = getattr(mod, f.id, None)
                elif isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
                    obj = getattr(getattr(mod, f.value.id, None), f.attr, None)
                if isinstance(obj, CPUDispatcher):
                    out[f"{obj.py_func.__module__}.{obj.py_func.__name__}"] = obj
    return out


def _signatures() -> dict[str, int]:
    from numba.core.registry import CPUDispatcher

    out = {}
    for modname, mod in list(sys.modules.items()):
        if mod is None or not modname.startswith(("planner", "screwkin")):
            continue
        for key, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher):
                out[f"{modname}.{key}"] = len(obj.signatures)
    return out


def probe(name: str, solver: str) -> dict[str, Any]:
    """Build a warmed controller for robot ``name``, run ticks through every path and report
    the lazy compilations they triggered (run in a fresh interpreter by the test)."""
    from numba.core import dispatcher

    compiled: list[str] = []
    original = dispatcher.Dispatcher._compile_for_args

    def recording(self: Any, *args: Any, **kwargs: Any) -> Any:
        compiled.append(f"{self.py_func.__module__}.{self.py_func.__name__}")
        return original(self, *args, **kwargs)

    dispatcher.Dispatcher._compile_for_args = recording  # type: ignore[method-assign]
    robot, pose, goal = _case(name)
    ctrl = _controller(name, solver, warm=True)
    issue = None
    if name == "tsai_tahmasebi":  # the limits and margin of the issue's pose pair
        lim = MotorLimits(velocity=0.6, acceleration=6.0, lower=-0.4, upper=0.4)
        issue = ResolvedRateController(
            robot, lim, SingularityMargin(0.2, 0.05), DT, solver=solver, warmup=pose
        )
    # the other backends' methods, and the projection of a lower-mobility model
    backends = {"OsqpBackend", "DaqpBackend", "QpsolversBackend", "ActiveSetBackend"}
    skip = (*(backends - {type(ctrl._backend).__name__}),)
    if not isinstance(robot, LowerMobility):
        skip += ("MarginGuard._project", "MarginGuard._project_lstsq")
    # the fused tick's call in ``step`` is reached only by a controller that has one
    unused = () if ctrl._fused is not None else ("planner.control._fused.fused_step",)
    # and the platform-bound rows only by a controller with bounds (tests/test_rrc_bounds.py)
    if not ctrl._bounds:
        unused += ("planner.control.bounds.assemble",)
    unwarmed = sorted(
        k for k, d in tick_kernels(skip).items() if not d.signatures and k not in unused
    )
    at_warmup, before = len(compiled), _signatures()
    q = np.asarray(robot.inverse_kinematics(pose), dtype=float)
    paths: dict[str, str] = {}

    def tick(c: ResolvedRateController, label: str, *args: Any, qdot: Any = None) -> None:
        c.reset(qdot=qdot)
        c.step(q, *args)
        _ = c.last_n_active, c.last_iterations
        rep = c.last
        assert rep is not None and c._guard is not None
        paths[label] = f"{rep.status}: {rep.solver_status} ({c._guard.corrections} corrections)"

    tick(ctrl, "solved", pose, goal)
    ctrl.step(q + DT * ctrl.previous_command, pose, goal)  # carried curvature, warm start
    # full speed down the forward margin's gradient: the barrier cannot brake in time, the
    # guard predicts the shortfall near the bound (second Newton step), its correction is out
    # of reach and the fallback scores the braking and the ascent candidates
    snap = ctrl.last.qp  # type: ignore[union-attr]
    assert snap is not None
    a = snap.A[snap.labels.index("forward_margin")]
    tick(ctrl, "margin fallback", pose, pose, qdot=-0.5 * np.sign(a))
    # out of reach (Tsai-Tahmasebi) or in the base plane (J_x singular)
    height = 10.0 if name == "tsai_tahmasebi" else 0.0
    tick(ctrl, "kinematics fallback", Pose(np.array([0.0, 0.0, height]), np.eye(3)), pose)
    if issue is not None:
        tick(issue, "correction", pose, goal, qdot=TT_CORRECTED)
    ctrl.reset()
    ctrl.step_from_motors(q, goal, guess=pose)
    ctrl.step_from_motors(q + 1e-5, goal)
    after = _signatures()
    return {
        "fused": [c._fused is not None for c in (ctrl, issue) if c is not None],
        "unwarmed": unwarmed,
        "compiled_in_ticks": compiled[at_warmup:],
        "new_signatures": sorted(k for k in after if after[k] != before.get(k, 0)),
        "paths": paths,
    }


@pytest.mark.parametrize(
    ("solver", "lag"),
    [("daqp", 0.0), ("daqp", 0.01), ("osqp", 0.0), ("active-set", 0.0), ("active-set", 0.01)],
)
def test_warmed_controller_commands_are_those_of_a_fresh_one(solver, lag):
    """A warmed and an un-warmed controller, fed the same states, give the same commands
    bit for bit over a run toward three step targets from rest (the warm-up's tick, fallbacks
    and scratch work leave no carried state, warm start or solver parameter behind)."""
    model = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
    home = Pose(np.array([0.0, 0.0, 0.17]), np.eye(3))
    q0 = np.asarray(model.inverse_kinematics(home), dtype=float)
    limits = MotorLimits(
        velocity=0.5, acceleration=5.0, lower=q0 - 0.08, upper=q0 + 0.08,
        foot_speed=0.5, foot_acceleration=6.0,
    )  # fmt: skip
    margin = SingularityMargin(0.2, 0.05)
    kw = {"solver": solver, "motor_lag": lag}
    warm = ResolvedRateController(model, limits, margin, 1e-3, warmup=home, **kw)
    fresh = ResolvedRateController(model, limits, margin, 1e-3, **kw)
    rng = np.random.default_rng(3)
    q, pose, worst = q0.copy(), home, 0.0
    for k in range(450):
        if k % 150 == 0:
            offset = rng.uniform(-0.04, 0.04, 3)
            target = Pose.from_rotvec(home.position + offset, rng.uniform(-0.2, 0.2, 3))
        u = fresh.step(q, pose, target)
        worst = max(worst, float(np.max(np.abs(warm.step(q, pose, target) - u))))
        q = q + 1e-3 * u
        pose = model.forward_kinematics(q, pose)
    assert worst == 0.0


@pytest.mark.parametrize("solver", ["daqp", "osqp", "active-set"])
def test_warmup_near_a_bound_leaves_no_warm_start(solver):
    """Warmed at a pose 5e-3 above its forward bound (where the warm-up's margin fallback
    and the guard's scratch work see a barrier close to binding), the controller commands what
    a fresh one does on the approach from there."""
    robot, pose, goal = _case("tsai_tahmasebi")
    warm, fresh = (_controller("tsai_tahmasebi", solver, w) for w in (True, False))
    q, p, worst = np.asarray(robot.inverse_kinematics(pose), dtype=float), pose, 0.0
    for _ in range(200):
        u = fresh.step(q, p, goal)
        worst = max(worst, float(np.max(np.abs(warm.step(q, p, goal) - u))))
        q = q + DT * u
        p = robot.forward_kinematics(q, p)
    assert worst == 0.0


@pytest.mark.parametrize("lag", [0.0, 0.01])
@pytest.mark.parametrize("solver", ["daqp", "active-set"])
def test_warmed_controller_starting_elsewhere_commands_what_a_fresh_one_does(solver, lag):
    """Warmed at the pose near the forward bound, the controller starts at the goal and heads
    back: its commands are a fresh controller's (the warm-up's accepted prediction is not held
    against the first tick as a miss)."""
    robot, pose, goal = _case("tsai_tahmasebi")
    warm, fresh = (_controller("tsai_tahmasebi", solver, w, lag) for w in (True, False))
    q, p = np.asarray(robot.inverse_kinematics(goal), dtype=float), goal
    worst = 0.0
    for _ in range(100):
        u = fresh.step(q, p, pose)
        worst = max(worst, float(np.max(np.abs(warm.step(q, p, pose) - u))))
        q = q + DT * u
        p = robot.forward_kinematics(q, p)
    assert worst == 0.0


ROBOTS = ("tsai_tahmasebi", "gough_stewart", "three_rps")


@pytest.mark.parametrize(
    ("name", "solver"),
    [(r, "daqp") for r in ROBOTS] + [("tsai_tahmasebi", "osqp"), ("tsai_tahmasebi", "active-set")],
)
def test_warmup_leaves_no_compilation_for_any_tick_path(name, solver):
    root = os.path.dirname(
        os.path.dirname(os.path.abspath(importlib.import_module("planner").__file__))
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run(
        [sys.executable, __file__, name, solver], capture_output=True, text=True, env=env,
        timeout=600, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    paths = out["paths"]
    # the ticks took the paths they are meant to take
    assert paths["solved"].startswith("solved")
    assert paths["margin fallback"].startswith("fallback: margin: predicted")
    assert paths["kinematics fallback"].startswith("fallback: kinematics")
    if name == "tsai_tahmasebi":
        assert paths["correction"] == "solved: solved (1 corrections)"
    # the active-set solver on the Tsai-Tahmasebi robot runs the whole tick in one compiled call
    assert out["fused"] == ([True, True] if solver == "active-set" else [False] * len(out["fused"]))
    assert out["unwarmed"] == []
    assert out["compiled_in_ticks"] == []
    assert out["new_signatures"] == []


if __name__ == "__main__":
    print(json.dumps(probe(sys.argv[1], sys.argv[2])))
