"""What a warm replan at 50 knots costs at the least with this transcription, whatever the solver.

The replan target (10 ms) is far below what ``profile_replan.py`` measures (60-70 ms, four
fifths in IPOPT). This script measures the parts any Newton-type solver of the same NLP pays,
from the plan of ``bench_trajopt.py`` (Tsai-Tahmasebi, 50 knots):

* the derivative evaluations one iteration needs (the exact Hessian of the Lagrangian, the
  constraint Jacobian, the objective gradient, f and g), each the median of ``--calls`` calls;
* one factorisation of the KKT matrix ``[[H + I, J^T], [J, -1e-8 I]]`` at the plan's solution
  (the free variables only): QDLDL's numeric refactorisation on its fixed ordering when the
  ``qdldl`` package is installed (the floor for a sparse LDL^T without pivoting, the kind a
  structured interior-point method would use), and SciPy's SuperLU (ordering and factorisation)
  beside it;
* IPOPT started from the plan's own solution and multipliers (nothing left to do): the
  replan's settings, then a smaller barrier and bound push -- its fixed cost per solve (set-up,
  MUMPS' analysis, the first evaluations) and the cost of one iteration;
* replans to the unchanged goal from random times: how many iterations IPOPT needs even when
  the goal did not move.

It prints the floor ``iterations x (evaluations + factorisation)`` beside the measured replan.

Run: ``python benchmarks/replan_floor.py [--calls 200] [--replans 8]``. The evaluations and
factorisations are median wall times of single calls (``_timing.per_call``), the IPOPT solves
and the replans CPU times (``time.process_time``); the load average is printed beside them.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _timing import per_call
from bench_trajopt import GOAL, LIMITS, MARGIN, MODEL, START

from planner import plan_trajectory, replan
from planner.trajopt import transcription
from planner.trajopt.replan import REPLAN_IPOPT


def _median_ms(fn: Any, calls: int) -> float:
    """Median wall time of one call of ``fn`` over ``calls`` calls, ms."""
    return float(np.median(per_call(fn, calls, warmup=1))) / 1e3


def _kkt(tr: Any, x: np.ndarray, p: np.ndarray, lam_g: np.ndarray, free: np.ndarray) -> Any:
    d = tr._derivatives
    H = sp.csc_matrix(d["hess_lag"](x, p, 1.0, lam_g).sparse())
    H = H + sp.triu(H, 1).T
    J = sp.csc_matrix(d["jac_g"](x, p)[1].sparse())
    H, J = H[free][:, free], J[:, free]
    n, m = H.shape[0], J.shape[0]
    return sp.bmat([[H + sp.eye(n), J.T], [J, -1e-8 * sp.eye(m)]]).tocsc()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--replans", type=int, default=8)
    args = ap.parse_args()

    solves: list[tuple] = []
    inner = transcription.Transcription.solve

    def record(tr: Any, x0: Any, p: Any, bounds: Any, *rest: Any, **kw: Any) -> Any:
        sol = inner(tr, x0, p, bounds, *rest, **kw)
        solves.append((tr, p, bounds, sol))
        return sol

    transcription.Transcription.solve = record
    plan = plan_trajectory(MODEL, START, GOAL, LIMITS, MARGIN, knots=50)
    transcription.Transcription.solve = inner
    tr, p, bounds, sol = next(s for s in reversed(solves) if s[0].n_knots == 50)
    load0 = os.getloadavg()[0]

    d = tr._derivatives
    evals = {
        "hess_lag": _median_ms(lambda: d["hess_lag"](sol.x, p, 1.0, sol.lam_g), args.calls),
        "jac_g": _median_ms(lambda: d["jac_g"](sol.x, p), args.calls),
        "grad_f": _median_ms(lambda: d["grad_f"](sol.x, p), args.calls),
        "f and g": _median_ms(lambda: tr._oracle(sol.x, p), args.calls),
    }
    per_iteration = sum(evals.values())
    print(f"NLP at 50 knots: {tr.n_x} variables, {tr.n_g} rows; load {load0:.2f}")
    print("derivative evaluations, ms per call (median wall time):")
    for name, ms in evals.items():
        print(f"  {name:10s} {ms:7.3f}")
    print(f"  one iteration's evaluations (each once): {per_iteration:.2f} ms")

    lbx, ubx = bounds[0], bounds[1]
    K = _kkt(tr, sol.x, p, sol.lam_g, np.flatnonzero(lbx < ubx))
    print(f"KKT matrix {K.shape[0]} x {K.shape[1]}, {K.nnz} nonzeros")
    factor = _median_ms(
        lambda: sla.splu(
            K,
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        ),
        max(args.calls // 10, 5),
    )
    print(f"  SuperLU (symmetric mode), ordering and factorisation: {factor:.2f} ms")
    try:
        import qdldl
    except ImportError:
        print("  (qdldl not installed: pip install qdldl for the LDL^T refactorisation floor)")
    else:
        solver = qdldl.Solver(K)
        factor = _median_ms(lambda: solver.update(K), args.calls)
        print(f"  QDLDL numeric refactorisation (fixed ordering): {factor:.2f} ms")

    print("IPOPT from the plan's own solution and multipliers (CPU ms, iterations):")
    settings = {
        "replan settings": dict(REPLAN_IPOPT),
        "mu_init 1e-5, push 1e-6": {**REPLAN_IPOPT, "mu_init": 1e-5}
        | {k: 1e-6 for k in REPLAN_IPOPT if k.endswith("push")},
        "mu_init 1e-9, push 1e-12": {**REPLAN_IPOPT, "mu_init": 1e-9}
        | {k: 1e-12 for k in REPLAN_IPOPT if k.endswith("push")},
    }
    for label, opts in settings.items():
        c0 = time.process_time()
        again = tr.solve(sol.x, p, bounds, sol.lam_x, sol.lam_g, tuple(sorted(opts.items())))
        ms = 1e3 * (time.process_time() - c0)
        print(f"  {label:26s} {ms:7.1f} ms, {again.iterations} iterations ({again.status})")

    rng = np.random.default_rng(0)
    its, cpu = [], []
    for _ in range(args.replans):
        t = rng.uniform(0.1, 0.8) * plan.duration
        c0 = time.process_time()
        new = replan(plan, t, GOAL)
        cpu.append(1e3 * (time.process_time() - c0))
        its.append(new.stats.iterations)
    k = float(np.median(its))
    print(f"replans to the unchanged goal: iterations {its}, CPU ms median {np.median(cpu):.1f}")
    print(
        f"floor at the median {k:.0f} iterations: {k:.0f} x ({per_iteration:.2f} evaluations + "
        f"{factor:.2f} factorisation) = {k * (per_iteration + factor):.1f} ms, before any "
        f"set-up, line search or dense check; load {os.getloadavg()[0]:.2f}"
    )


if __name__ == "__main__":
    main()
