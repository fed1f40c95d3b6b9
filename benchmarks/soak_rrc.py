"""Long soak of the resolved-rate controller toward random reachable targets.

The configurations of ``tests/_soak.py`` (the Tsai-Tahmasebi robot of the margin-crossing pose
pair at ``dt = 2`` ms, velocity 0.6 m/s, acceleration 6 m/s^2, a new random reachable target every
0.3 s; travel limits, foot polygons, a 10 ms motor lag, pose and motor-reading noise), each over
several seeds, and the lags outside the margin guard's guarantee (not modelled, or modelled too
short). The test suite runs six targets per seed; this runs ``--targets`` per seed.

Run: ``python benchmarks/soak_rrc.py [--targets N] [--seeds S] [--solver NAME] [--outside]``.
Prints per configuration: ticks, seeds, the smallest true margin excess over the bounds,
fallback ticks, margin-guard corrections, runs that lost forward kinematics, runs with a limit
or margin violation (the first one named), the tick time median, p99.9 and max (wall time of
``controller.step``; on a shared machine its tail is other processes' time slices, so the load
average is printed beside them) and the median and p99.9 of the tick's CPU time
(``time.process_time``, which a time slice given to another process does not count).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import _soak  # the soak's definition, beside the test that runs it short


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=100, help="targets per seed (0.3 s each)")
    parser.add_argument("--seeds", type=int, default=6, help="seeds per configuration")
    parser.add_argument("--solver", default="daqp")
    parser.add_argument(
        "--outside", action="store_true", help="also the lags outside the guarantee"
    )
    args = parser.parse_args()
    configs = _soak.CONFIGS + (_soak.OUTSIDE if args.outside else ())
    model = _soak.robot()
    load0 = os.getloadavg()[0]
    print(
        f"{args.targets} targets x {_soak.PERIOD} s per seed, {args.seeds} seeds, "
        f"solver {args.solver}"
    )
    head = (
        f"{'configuration':30s} {'ticks':>8s} {'seeds':>5s} {'min excess':>11s} {'fallb':>6s} "
        f"{'corr':>6s} {'FK lost':>7s} {'viol':>5s}  {'median':>7s} {'p99.9':>7s} {'max':>8s}"
        f"  {'cpu med':>7s} {'p99.9':>7s}"
    )
    print(head + "  (tick time wall / CPU, us)")
    for config in configs:
        t0 = time.process_time()
        runs = [
            _soak.soak(config, seed, args.targets, args.solver, model) for seed in range(args.seeds)
        ]
        ticks = np.concatenate([r.tick_times for r in runs]) * 1e6
        cpu = np.concatenate([r.cpu_times for r in runs]) * 1e6
        bad = [r for r in runs if r.violations]
        print(
            f"{config.name:30s} {sum(r.ticks for r in runs):8d} {len(runs):5d} "
            f"{min(r.min_excess for r in runs):+11.2e} {sum(r.fallbacks for r in runs):6d} "
            f"{sum(r.corrections for r in runs):6d} {sum(r.fk_lost for r in runs):7d} "
            f"{len(bad):5d}  {np.median(ticks):7.1f} {np.percentile(ticks, 99.9):7.1f} "
            f"{ticks.max():8.1f}  {np.median(cpu):7.1f} {np.percentile(cpu, 99.9):7.1f}"
            f"   ({time.process_time() - t0:.0f} s CPU)"
        )
        if bad:
            print(f"{'':30s} first: seed {bad[0].seed}: {bad[0].violations[0]}")
    print(f"load average {load0:.2f} -> {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
