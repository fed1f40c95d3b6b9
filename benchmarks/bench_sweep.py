"""Design sweep throughput: designs per second serially and on a local Dask cluster (2 workers).

The sweep is ``sweeps/example.toml`` (96 Latin-hypercube designs; per design: two workspace
grids, two time-optimal timings and one peak-speed evaluation). Figures:

* serial: :func:`planner.app.sweep_runner.run_sweep` with ``executor="serial"`` in this process,
  after one warm-up design (numba compilation);
* cluster, warm: the same sweep sent to an already running ``LocalCluster`` of 2 single-threaded
  worker processes through its scheduler address (the ``--scheduler`` path), workers warmed up,
  for several batch sizes (designs per task);
* cluster, cold: ``run_sweep`` starting its own 2-worker cluster (process start, imports and
  compilation on each worker included), as ``screwplan sweep`` does by default.

Rates are medians over repeats; the machine has 2 cores shared with other work, so the speed-up
is bounded by 2 and noisy. Run: ``python benchmarks/bench_sweep.py``.
"""

from __future__ import annotations

import logging
import statistics
import tempfile
import time
from pathlib import Path

from planner.app.sweep import evaluate_design, load_sweep, sample_designs
from planner.app.sweep_runner import require_distributed, run_sweep

SWEEP = Path(__file__).resolve().parent.parent / "sweeps" / "example.toml"
REPEATS = 3
BATCH_SIZES = (1, 8, 24)


def rate(spec, **kwargs) -> float:
    """Designs per second of one full run into a fresh folder."""
    with tempfile.TemporaryDirectory() as tmp:
        out = run_sweep(spec, tmp, **kwargs)
    if not out.complete or out.failed:
        errors = {r["error"] for r in out.table if r["error"]}
        raise RuntimeError(f"the sweep did not complete cleanly ({out.failed} failed: {errors})")
    return out.evaluated / out.elapsed


def main() -> None:
    spec = load_sweep(SWEEP)
    n = len(sample_designs(spec))
    evaluate_design(spec, sample_designs(spec)[0])
    serial = statistics.median(rate(spec, executor="serial") for _ in range(REPEATS))
    print(f"sweep {spec.name}: {n} designs, 2 cores")
    print(f"serial                        {serial:7.1f} designs/s")

    distributed = require_distributed()
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
    ) as cluster:
        address = cluster.scheduler_address
        rate(spec, executor="dask", scheduler=address, batch_size=4)  # warm up both workers
        warm = {}
        for size in BATCH_SIZES:
            warm[size] = statistics.median(
                rate(spec, executor="dask", scheduler=address, batch_size=size)
                for _ in range(REPEATS)
            )
            print(
                f"cluster (2 workers, warm), batch {size:2d}: {warm[size]:7.1f} designs/s, "
                f"speed-up {warm[size] / serial:.2f}x"
            )
    t0 = time.perf_counter()
    cold = rate(spec, executor="dask", n_workers=2)
    wall = time.perf_counter() - t0
    print(
        f"cluster (2 workers, cold start) {cold:7.1f} designs/s including start-up "
        f"({wall:.1f} s wall for {n} designs), speed-up {cold / serial:.2f}x"
    )
    best = max(warm, key=warm.get)
    print(f"speed-up, warm cluster at batch {best} vs serial: {warm[best] / serial:.2f}x")


if __name__ == "__main__":
    main()
