"""Controller tick per robot model (Tsai-Tahmasebi, Gough-Stewart, 3-RPS), default backend.

A tick is one ``ResolvedRateController.step`` at 1 kHz: the model's packed kinematic state
(``state_vector`` with margin gradients; for the 3-RPS robot the square system with its
constraint rows), the QP assembly and solve, and the margin guard's prediction (one more packed
evaluation, and for the 3-RPS robot the projection onto its motion manifold). Between ticks the
platform follows by the model's ``forward_kinematics`` from the last pose, timed separately:
``tick + fk`` is what ``step_from_motors`` costs. Each model runs a step-target workload from
rest: a new controller per episode (warmed up at home), a random reachable target retargeted
twice per 0.9 s episode, travel, velocity, acceleration and the singularity barrier.

For the Gough-Stewart and 3-RPS robots a short run of the generic path, the model without its
``state_vector`` (the controller packs ``evaluate``), gives the speed-up of the packed path in the
same process: for the 3-RPS robot its reference ``evaluate(fast=False)`` (CasADi gradient), the
margin guard's numpy least-squares projection and the numpy forward kinematics; for the
Gough-Stewart robot its ``evaluate``, which is compiled too (the row shows the cost of the
packing and of the result objects only).

With ``--bounds`` each model also runs the same episodes (same targets) with platform bounds,
held by the controller's bound rows and their check at the predicted pose
(:mod:`planner.control.bounds`): bounds the targets cross (:data:`BOUNDS`: a height ceiling
1.5-2 cm above home and a tilt limit inside the targets' tilts; on the Tsai-Tahmasebi robot also
the spherical-joint cones), where many ticks run near a bound (the check's Newton step there is
one more kinematic evaluation) and the rows bind, and the same kinds far away (:data:`FAR`:
the rows' fixed cost). It prints those ticks' figures beside the plain ones with the ratios of
the medians and of the p99.9.

Run: ``python benchmarks/bench_rrc_models.py [--episodes E] [--generic-ticks N] [--bounds]``.
Prints per model the median, p99, p99.9 and max of the tick, of the forward kinematics and of
their sum (microseconds), the largest iteration count and the number of fallback ticks, the
generic path's median, and the load average (the machine may be shared: read the tails with it).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner import MotorLimits, PlatformBounds, ResolvedRateController, SingularityMargin
from screwkin import Pose
from screwkin.manipulators import GoughStewart, ThreeRPS, TsaiTahmasebi

DT = 1e-3
MARGIN = SingularityMargin(0.2, 0.05)
#: Per model the platform bounds of ``--bounds`` (home at 0.17 m, 0.25 m, 0.25 m, level; the
#: Tsai-Tahmasebi cones are 47.2 deg there).
BOUNDS = {
    "Tsai-Tahmasebi": PlatformBounds(z_max=0.19, tilt_max=0.12, spherical_cone=np.radians(52)),
    "Gough-Stewart": PlatformBounds(z_max=0.265, tilt_max=0.1),
    "3-RPS": PlatformBounds(z_max=0.265, tilt_max=0.1),
}
#: The same bound kinds, out of the targets' reach.
FAR = {
    "Tsai-Tahmasebi": PlatformBounds(z_max=0.3, tilt_max=1.0, spherical_cone=np.radians(80)),
    "Gough-Stewart": PlatformBounds(z_max=0.4, tilt_max=1.0),
    "3-RPS": PlatformBounds(z_max=0.4, tilt_max=1.0),
}


@dataclass(frozen=True)
class Workload:
    """A robot, its home pose, its limits and a sampler of reachable step targets."""

    name: str
    model: Any
    home: Pose
    limits: MotorLimits
    target: Callable[[np.random.Generator], Pose]


def _tsai_tahmasebi() -> Workload:
    model = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
    home = Pose(np.array([0.0, 0.0, 0.17]), np.eye(3))
    q0 = np.asarray(model.inverse_kinematics(home), dtype=float)
    limits = MotorLimits(
        velocity=0.5, acceleration=5.0, lower=q0 - 0.08, upper=q0 + 0.08,
        foot_speed=0.5, foot_acceleration=6.0,
    )  # fmt: skip

    def target(rng: np.random.Generator) -> Pose:
        return Pose.from_rotvec(
            home.position + rng.uniform(-0.04, 0.04, 3), rng.uniform(-0.2, 0.2, 3)
        )

    return Workload("Tsai-Tahmasebi", model, home, limits, target)


def _gough_stewart() -> Workload:
    model = GoughStewart.symmetric()
    home = Pose(np.array([0.0, 0.0, 0.25]), np.eye(3))
    q0 = np.asarray(model.inverse_kinematics(home), dtype=float)
    limits = MotorLimits(velocity=0.5, acceleration=5.0, lower=q0 - 0.05, upper=q0 + 0.05)

    def target(rng: np.random.Generator) -> Pose:
        return Pose.from_rotvec(
            home.position + rng.uniform(-0.03, 0.03, 3), rng.uniform(-0.15, 0.15, 3)
        )

    return Workload("Gough-Stewart", model, home, limits, target)


def _three_rps() -> Workload:
    model = ThreeRPS.symmetric()
    home = model.home
    q0 = np.asarray(model.inverse_kinematics(home), dtype=float)
    limits = MotorLimits(velocity=0.2, acceleration=2.0, lower=q0 - 0.1, upper=q0 + 0.1)

    def target(rng: np.random.Generator) -> Pose:
        return model.complete_pose(rng.uniform(0.22, 0.28), *rng.uniform(-0.15, 0.15, 2))

    return Workload("3-RPS", model, home, limits, target)


class _Generic:
    """A model without ``state_vector`` and without a compiled projection; a 3-RPS model also
    through its reference ``evaluate`` and forward kinematics (``fast=False``)."""

    _NAMES = (
        "n_motors", "n_limbs", "n_dof", "inverse_kinematics", "jacobians", "singularity",
        "inverse_margins", "forward_margin", "constraint_residuals", "constraint_wrenches",
    )  # fmt: skip

    def __init__(self, model: Any) -> None:
        self._m = model
        for name in self._NAMES:
            if hasattr(model, name):
                setattr(self, name, getattr(model, name))

    def evaluate(self, pose: Pose, gradients: bool = False) -> Any:
        if isinstance(self._m, ThreeRPS):
            return self._m.evaluate(pose, gradients, fast=False)
        return self._m.evaluate(pose, gradients)

    def forward_kinematics(self, q: Any, guess: Pose) -> Pose:
        if isinstance(self._m, ThreeRPS):
            return self._m.forward_kinematics(q, guess, fast=False)
        return self._m.forward_kinematics(q, guess)


def run(
    w: Workload,
    model: Any,
    episodes: int,
    ticks: int = 900,
    seed: int = 0,
    bounds: PlatformBounds | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Tick and forward-kinematics times (s), iterations and fallbacks of the workload."""
    rng = np.random.default_rng(seed)
    q0 = np.asarray(model.inverse_kinematics(w.home), dtype=float)
    tick, fk, its, fallbacks = [], [], [], 0
    clock = time.perf_counter
    for _ in range(episodes):
        ctrl = ResolvedRateController(model, w.limits, MARGIN, DT, warmup=w.home, bounds=bounds)
        q, pose = q0.copy(), w.home
        for k in range(ticks):
            if k % (ticks // 3) == 0:
                target = w.target(rng)
            t0 = clock()
            u = ctrl.step(q, pose, target)
            t1 = clock()
            q = q + DT * u
            pose = model.forward_kinematics(q, pose)
            t2 = clock()
            tick.append(t1 - t0)
            fk.append(t2 - t1)
            its.append(ctrl.last_iterations)
            fallbacks += ctrl.last_status == "fallback"
    return np.array(tick), np.array(fk), np.array(its), fallbacks


def _stats(t: np.ndarray) -> str:
    us = t * 1e6
    vals = (np.median(us), np.percentile(us, 99), np.percentile(us, 99.9), us.max())
    return "".join(f" {v:9.1f}" for v in vals)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--generic-ticks", type=int, default=300)
    ap.add_argument("--bounds", action="store_true", help="also run with platform bounds")
    args = ap.parse_args()
    workloads = [_tsai_tahmasebi(), _gough_stewart(), _three_rps()]
    for w in workloads:  # compile the numba kernels and warm the caches
        run(w, w.model, 1, ticks=60)
        if args.bounds:
            run(w, w.model, 1, ticks=60, bounds=BOUNDS[w.name])
            run(w, w.model, 1, ticks=60, bounds=FAR[w.name])
    load0 = os.getloadavg()
    cpu0 = time.process_time()
    names = ("median", "p99", "p99.9", "max")
    head = f"  {'':22s}" + "".join(f" {c:>9s}" for c in names)
    rows = []
    for w in workloads:
        tick, fk, its, fallbacks = run(w, w.model, args.episodes)
        rows.append(
            f"{w.name}: {len(tick)} ticks, max iterations {int(its.max())}, "
            f"fallbacks {fallbacks}; microseconds"
        )
        rows.append(head)
        rows.append(f"  {'tick (step)':22s}" + _stats(tick))
        rows.append(f"  {'forward kinematics':22s}" + _stats(fk))
        rows.append(f"  {'tick + fk':22s}" + _stats(tick + fk))
        for label, table in (("bounds, crossed", BOUNDS), ("bounds, far", FAR)):
            if not args.bounds:
                break
            b_tick, _, b_its, b_fb = run(w, w.model, args.episodes, bounds=table[w.name])
            rows.append(f"  {'tick, ' + label:22s}" + _stats(b_tick))
            rows.append(
                f"    / without: median {np.median(b_tick) / np.median(tick):.2f} x, p99.9 "
                f"{np.percentile(b_tick, 99.9) / np.percentile(tick, 99.9):.2f} x; max "
                f"iterations {int(b_its.max())}, fallbacks {b_fb}"
            )
        if not isinstance(w.model, TsaiTahmasebi) and args.generic_ticks > 0:
            g_tick, g_fk, _, g_fb = run(w, _Generic(w.model), 1, ticks=args.generic_ticks)
            rows.append(f"  {'generic path, tick':22s}" + _stats(g_tick))
            ratio = np.median(g_tick) / np.median(tick)
            fk_ratio = np.median(g_fk) / np.median(fk)
            rows.append(
                f"  generic / compiled median: tick {ratio:.1f} x, forward kinematics "
                f"{fk_ratio:.1f} x ({len(g_tick)} generic ticks, {g_fb} fallbacks)"
            )
    load1 = os.getloadavg()
    print(
        f"load average {load0[0]:.2f} -> {load1[0]:.2f} on {os.cpu_count()} cores; "
        f"{time.process_time() - cpu0:.1f} s CPU; default backend, dt = {DT * 1e3:g} ms"
    )
    print("\n".join(rows))


if __name__ == "__main__":
    main()
