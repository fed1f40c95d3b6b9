"""Design sweep throughput: designs per second serially and on a local Dask cluster (2 workers).

The sweep is ``sweeps/example.toml`` (96 Latin-hypercube designs; per design: two workspace
grids, two time-optimal timings, one peak-speed evaluation and one holding force). Figures:

* serial: :func:`planner.app.sweep_runner.run_sweep` with ``executor="serial"`` in this process,
  after one warm-up design (numba's compiled kernels loaded);
* cluster, warm: the same sweep sent to an already running cluster of 2 single-threaded worker
  processes started by the runner (:func:`planner.app.sweep_runner.local_cluster`) through its
  scheduler address (the ``--scheduler`` path, run on this process's client of that
  scheduler as a notebook would), workers warmed up, with batches sized
  automatically from the measured cost and at fixed sizes;
* cluster, cold: ``run_sweep`` starting its own 2-worker cluster (process start, imports and
  loading the compiled kernels on each worker included), as ``screwplan sweep`` does.

Each repeat runs the serial sweep and then the cluster sweeps back to back (their order turning
from repeat to repeat), so a speed-up is a ratio of two runs a few seconds apart; the figures are
medians over the repeats.

Two speed-ups are printed for the warm cluster:

* wall: serial wall time over cluster wall time. This is the target's figure, but only on a
  machine whose cores are otherwise idle: with other sessions busy, Linux shares the cores
  between sessions (``sched_autogroup``: all the processes of one session get one session's
  share), so 2 workers get about the CPU the 1 serial process got and the ratio tends to 1
  whatever the runner does;
* CPU-time: serial CPU time per design over the CPU time per design of every process of the
  cluster (this one, holding the client, scheduler and nannies, and the workers) divided by the
  2 workers, i.e. the speed-up two idle cores would give if no worker ever waited for a task. It
  hardly depends on how the cores are shared, and shows the CPU the cluster adds (scheduling,
  serialisation, a worker's allocator or thread settings). The workers' waiting is shown apart
  as their busy fraction (task compute over workers x wall time, start-up of the run, the first
  one-design tasks and the tail included); CPU-time x busy estimates the wall speed-up on idle
  cores (conservatively: under load the waits between tasks stretch too).

The machine's own ceiling is printed beside them: the same sweep evaluated serially in two
plain processes at once (no Dask) against one such process alone. When both cores compute, a
design costs more CPU than on one (shared caches and memory bandwidth, or two vCPUs on one
physical core): with ``inflation`` the ratio of the two CPU times per design, ``2 / inflation``,
not 2, bounds what any 2-worker runner can reach on this machine, and the cluster's wall
speed-up is also printed as a fraction of that cap.

A design that fails does not abort the benchmark: the failed designs are counted and their
reasons printed. Also printed: the per-design compute and CPU time, the resident memory of a
worker after the sweeps, and the load average (1, 5, 15 min) as each figure is taken.
Run from the repository root: ``python benchmarks/bench_sweep.py``.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # measure this checkout, not an installed copy

from planner.app.sweep import evaluate_design, load_sweep, sample_designs  # noqa: E402
from planner.app.sweep_results import failure_groups  # noqa: E402
from planner.app.sweep_runner import local_cluster, require_distributed, run_sweep  # noqa: E402

SWEEP = ROOT / "sweeps" / "example.toml"
REPEATS = 3
AUTO = "auto"
BATCH_SIZES = (AUTO, 1, 8)
WORKERS = 2


def load() -> str:
    """The 1, 5 and 15 minute load averages."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def autogroup() -> str:
    """Whether Linux shares the cores between sessions (``kernel.sched_autogroup_enabled``)."""
    try:
        flag = Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip()
    except OSError:
        return "unknown"
    return "on" if flag == "1" else "off"


def cpu_seconds(client=None) -> tuple[float, list[float]]:
    """CPU time (user + system) of this process, and of each of the cluster's workers, s."""
    import psutil

    own = psutil.Process().cpu_times()
    workers: list[float] = []
    if client is not None:
        times = client.run(lambda: sum(psutil.Process().cpu_times()[:2]))
        workers = [times[k] for k in sorted(times)]
    return own.user + own.system, workers


@dataclass(frozen=True)
class Run:
    """One full run of the sweep into a fresh folder (figures per design where it says so)."""

    rate: float  # designs per second, wall
    compute: float  # summed task compute time per design, s (wall on the workers)
    cpu: float  # CPU time per design in this process and the workers, s
    busy: float  # task compute over workers x wall time (1 serially: no worker waits)


def run(spec, failures: dict, client=None, **kwargs) -> Run:
    """One run of the sweep; failed designs counted into ``failures`` by reason.

    Without a client (serially) the CPU time is this thread's, which runs the whole serial sweep
    (not the idle cluster's scheduler thread in this process)."""
    own0, workers0 = cpu_seconds(client) if client is not None else (time.thread_time(), [])
    with tempfile.TemporaryDirectory() as tmp:
        out = run_sweep(spec, tmp, **kwargs)
    own1, workers1 = cpu_seconds(client) if client is not None else (time.thread_time(), [])
    if not out.complete:
        raise RuntimeError("the sweep did not complete")
    for reason, n in failure_groups(out.table):
        failures[reason] = n
    per = max(out.evaluated, 1)
    worker_cpu = [b - a for a, b in zip(workers0, workers1, strict=True)]
    threads = max(1, len(worker_cpu))
    return Run(
        rate=out.evaluated / out.elapsed,
        compute=out.compute / per,
        cpu=(own1 - own0 + sum(worker_cpu)) / per,
        busy=min(1.0, out.compute / (threads * out.elapsed)) if client is not None else 1.0,
    )


def cpu_speedup(serial: Run, cluster: Run, workers: int) -> float:
    """Serial CPU time per design over the cluster's (all its processes) per worker."""
    return serial.cpu / (cluster.cpu / workers)


def worker_memory(client) -> list[float]:
    """Resident set size of each worker process, MB."""
    import psutil

    rss = client.run(lambda: psutil.Process().memory_info().rss)
    return [v / 2**20 for v in rss.values()]


def _plain_sweep(start_at: float) -> tuple[float, float]:
    """In a fresh process: warm up, wait for the wall-clock time ``start_at``, evaluate every
    design of the sweep serially; its wall and CPU time, s."""
    spec = load_sweep(SWEEP)
    designs = sample_designs(spec)
    evaluate_design(spec, designs[0])
    time.sleep(max(0.0, start_at - time.time()))
    wall, cpu = time.perf_counter(), time.process_time()
    for d in designs:
        evaluate_design(spec, d)
    return time.perf_counter() - wall, time.process_time() - cpu


def machine_ceiling() -> tuple[float, float]:
    """Throughput of two plain processes evaluating the sweep at once over one alone, and the
    CPU per design of the pair over the lone one's."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    with ProcessPoolExecutor(WORKERS, mp_context=get_context("spawn")) as pool:
        # start both processes (each call blocks until then: one per process), import, warm up
        list(pool.map(_plain_sweep, [time.time() + 5.0] * WORKERS))
        lone_wall, lone_cpu = pool.submit(_plain_sweep, 0.0).result()
        start_at = time.time() + 1.0
        pair = list(pool.map(_plain_sweep, [start_at] * WORKERS))
    slowest = max(w for w, _ in pair)
    return WORKERS * lone_wall / slowest, statistics.mean(c for _, c in pair) / lone_cpu


def median(values) -> float:
    return statistics.median(list(values))


def main() -> None:
    spec = load_sweep(SWEEP)
    n = len(sample_designs(spec))
    failures: dict[str, int] = {}
    print(
        f"sweep {spec.name}: {n} designs, {os.cpu_count()} cores, sched_autogroup "
        f"{autogroup()}, load {load()}"
    )
    evaluate_design(spec, sample_designs(spec)[0])
    distributed = require_distributed()
    serial: list[Run] = []
    warm: dict[object, list[Run]] = {size: [] for size in BATCH_SIZES}
    with local_cluster(WORKERS) as cluster, distributed.Client(cluster) as client:
        address = cluster.scheduler_address
        run(spec, failures, executor="dask", scheduler=address, batch_size=4)  # warm up both
        for k in range(REPEATS):
            serial.append(run(spec, failures, executor="serial"))
            s = serial[-1]
            line = f"repeat {k + 1}: serial {s.rate:5.2f}/s ({s.cpu:.4f} s CPU)"
            # the order of the batch sizes turns with each repeat: the first cluster run after
            # the serial one finds the idle workers' caches cold (it cost up to 20 % more CPU
            # per design), so each size takes that place once over three repeats
            for size in BATCH_SIZES[k % 3 :] + BATCH_SIZES[: k % 3]:
                c = run(spec, failures, client, executor="dask", scheduler=address, batch_size=size)
                warm[size].append(c)
                line += f", batch {size} {c.rate:5.2f}/s ({c.cpu:.4f} s CPU)"
            print(f"{line} | load {load()}")
        mem = worker_memory(client)

    s_rate = median(r.rate for r in serial)
    print(
        f"serial                          {s_rate:6.2f} designs/s "
        f"({median(r.compute for r in serial):.4f} s wall, "
        f"{median(r.cpu for r in serial):.4f} s CPU per design)"
    )
    for size in BATCH_SIZES:
        runs = warm[size]
        wall = median(c.rate / s.rate for c, s in zip(runs, serial, strict=True))
        cpu = median(cpu_speedup(s, c, WORKERS) for c, s in zip(runs, serial, strict=True))
        idle = median(
            cpu_speedup(s, c, WORKERS) * c.busy for c, s in zip(runs, serial, strict=True)
        )
        print(
            f"cluster ({WORKERS} workers, warm), batch {size!s:>4}: "
            f"{median(c.rate for c in runs):6.2f} designs/s "
            f"({median(c.compute for c in runs):.4f} s wall on a worker, "
            f"{median(c.cpu for c in runs):.4f} s CPU per design in all, workers busy "
            f"{median(c.busy for c in runs):.0%}), speed-up wall {wall:.2f}x, CPU-time {cpu:.2f}x, "
            f"CPU-time x busy {idle:.2f}x"
        )
    print(f"worker memory after the sweeps: {', '.join(f'{m:.0f}' for m in mem)} MB")
    ceilings = [machine_ceiling() for _ in range(REPEATS)]
    inflation = median(x for _, x in ceilings)
    cap = WORKERS / inflation
    best = median(c.rate / s.rate for c, s in zip(warm[AUTO], serial, strict=True))
    print(
        f"machine ceiling: with {WORKERS} plain processes at once (no Dask) a design costs "
        f"{inflation:.2f}x the CPU time of one process alone, which caps {WORKERS} workers at "
        f"{WORKERS} / {inflation:.2f} = {cap:.2f}x; their measured throughput "
        f"{median(c for c, _ in ceilings):.2f}x of one; the cluster's wall speed-up (batch auto) "
        f"is {best / cap:.0%} of the cap | load {load()}"
    )
    t0 = time.perf_counter()
    cold = run(spec, failures, executor="dask", n_workers=WORKERS)
    wall_s = time.perf_counter() - t0
    print(
        f"cluster ({WORKERS} workers, cold start) {cold.rate:6.2f} designs/s including start-up "
        f"({wall_s:.1f} s wall for {n} designs), speed-up {cold.rate / s_rate:.2f}x "
        f"| load {load()}"
    )
    print(f"failed designs per run: {sum(failures.values())}")
    for reason, count in failures.items():
        print(f"  x{count}: {reason}")
    print(f"load after: {load()}")


if __name__ == "__main__":
    main()
