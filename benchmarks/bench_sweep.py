"""Design sweep throughput: designs per second serially and on a local Dask cluster (2 workers).

The sweep is ``sweeps/example.toml`` (96 Latin-hypercube designs; per design: two workspace
grids, two time-optimal timings and one peak-speed evaluation). Figures:

* serial: :func:`planner.app.sweep_runner.run_sweep` with ``executor="serial"`` in this process,
  after one warm-up design (numba compilation);
* cluster, warm: the same sweep sent to an already running ``LocalCluster`` of 2 single-threaded
  worker processes (with the runner's quiet ``LOCAL_CLUSTER_CONFIG``) through its scheduler
  address (the ``--scheduler`` path), workers warmed up,
  with batches sized automatically from the measured cost and at fixed sizes;
* cluster, cold: ``run_sweep`` starting its own 2-worker cluster (process start, imports and
  compilation on each worker included), as ``screwplan sweep`` does by default.

A design that fails does not abort the benchmark: the failed designs are counted and their
reasons printed. Also printed: the per-design compute time, the resident memory of a worker
after the sweep, and the load average of the machine before and after (the machine is shared:
with other work on the 2 cores the speed-up cannot reach 2). Rates are medians over repeats.
Run from the repository root: ``python benchmarks/bench_sweep.py``.
"""

from __future__ import annotations

import logging
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # measure this checkout, not an installed copy

from planner.app.sweep import evaluate_design, load_sweep, sample_designs  # noqa: E402
from planner.app.sweep_results import failure_groups  # noqa: E402
from planner.app.sweep_runner import (  # noqa: E402
    LOCAL_CLUSTER_CONFIG,
    require_distributed,
    run_sweep,
)

SWEEP = ROOT / "sweeps" / "example.toml"
REPEATS = 3
BATCH_SIZES = ("auto", 1, 8)


def load() -> str:
    """The 1, 5 and 15 minute load averages."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def cpu_seconds(client=None) -> float:
    """CPU time (user + system) of this process, plus that of the cluster's workers, s."""
    import psutil

    own = psutil.Process().cpu_times()
    total = own.user + own.system
    if client is not None:
        times = client.run(lambda: sum(psutil.Process().cpu_times()[:2]))
        total += sum(times.values())
    return total


def run(spec, failures: dict, client=None, **kwargs) -> tuple[float, float, float]:
    """Designs per second of one full run into a fresh folder, wall s per design on the
    workers, and CPU s per design (this process and the workers)."""
    cpu0 = cpu_seconds(client)
    with tempfile.TemporaryDirectory() as tmp:
        out = run_sweep(spec, tmp, **kwargs)
    cpu = cpu_seconds(client) - cpu0
    if not out.complete:
        raise RuntimeError("the sweep did not complete")
    for reason, n in failure_groups(out.table):
        failures[reason] = n
    per = max(out.evaluated, 1)
    return out.evaluated / out.elapsed, out.compute / per, cpu / per


def median_rate(spec, failures: dict, client=None, **kwargs) -> tuple[float, float, float]:
    runs = [run(spec, failures, client, **kwargs) for _ in range(REPEATS)]
    return tuple(statistics.median(r[k] for r in runs) for k in range(3))


def worker_memory(client) -> list[float]:
    """Resident set size of each worker process, MB."""
    import psutil

    rss = client.run(lambda: psutil.Process().memory_info().rss)
    return [v / 2**20 for v in rss.values()]


def main() -> None:
    spec = load_sweep(SWEEP)
    n = len(sample_designs(spec))
    failures: dict[str, int] = {}
    print(f"sweep {spec.name}: {n} designs, {os.cpu_count()} cores, load {load()}")
    evaluate_design(spec, sample_designs(spec)[0])
    serial, cost, cpu = median_rate(spec, failures, executor="serial")
    print(
        f"serial                          {serial:6.2f} designs/s ({cost:.3f} s wall, "
        f"{cpu:.3f} s CPU per design) | load {load()}"
    )

    distributed = require_distributed()
    import dask

    with (
        dask.config.set(LOCAL_CLUSTER_CONFIG),
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            scheduler_kwargs={"dashboard": False},
            silence_logs=logging.ERROR,
        ) as cluster,
    ):
        address = cluster.scheduler_address
        run(spec, failures, executor="dask", scheduler=address, batch_size=4)  # warm up both
        warm = {}
        with distributed.Client(address) as client:
            for size in BATCH_SIZES:
                warm[size], per, cpu_c = median_rate(
                    spec, failures, client, executor="dask", scheduler=address, batch_size=size
                )
                print(
                    f"cluster (2 workers, warm), batch {size!s:>4}: {warm[size]:6.2f} designs/s "
                    f"({per:.3f} s wall on a worker, {cpu_c:.3f} s CPU per design in all), "
                    f"speed-up {warm[size] / serial:.2f}x | load {load()}"
                )
            mem = worker_memory(client)
        print(f"worker memory after the sweeps: {', '.join(f'{m:.0f}' for m in mem)} MB")
    t0 = time.perf_counter()
    cold, _, _ = run(spec, failures, executor="dask", n_workers=2)
    wall = time.perf_counter() - t0
    print(
        f"cluster (2 workers, cold start) {cold:6.2f} designs/s including start-up "
        f"({wall:.1f} s wall for {n} designs), speed-up {cold / serial:.2f}x | load {load()}"
    )
    best = max(warm, key=warm.get)
    print(f"speed-up, warm cluster at batch {best} vs serial: {warm[best] / serial:.2f}x")
    print(f"failed designs per run: {sum(failures.values())}")
    for reason, count in failures.items():
        print(f"  x{count}: {reason}")
    print(f"load after: {load()}")


if __name__ == "__main__":
    main()
