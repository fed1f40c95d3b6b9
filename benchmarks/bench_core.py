"""Timings of the screwkin core: reciprocal product, reciprocal systems, one limb's J rows.

Run ``python benchmarks/bench_core.py``. Each figure is the median over ``REPEATS`` runs of the
mean time per call in a loop (the machine is shared, so medians are reported). CasADi figures time
the call of a ``casadi.Function`` built once from the symbolic path; building it is timed
separately.
"""

from __future__ import annotations

import functools
import math
import time

import _timing
import casadi as ca
import numpy as np

from screwkin import Limb, ScrewSystem, reciprocal_product, screw

REPEATS = 7
N_BATCH = 100_000

#: ``median_time(fn, number)``: median over REPEATS of the mean seconds per call of ``fn``.
median_time = functools.partial(_timing.median_time, repeats=REPEATS)


def tsai_limb_screws() -> np.ndarray:
    """The six joint screws of one Tsai-Tahmasebi limb (section 4), about the platform point."""
    A, B = np.array([0.05, -0.2, -0.18]), np.array([0.0, -0.1, 0.0])
    s5 = (B - A) / np.linalg.norm(B - A)
    s6 = np.cross(s5, [0.2, 1.0, 0.1])
    s6 /= np.linalg.norm(s6)
    x, y = np.eye(3)[0], np.eye(3)[1]
    s4 = np.cross(s5, x)
    s4 /= np.linalg.norm(s4)
    return np.array(
        [
            screw(x, A, math.inf),
            screw(y, A, math.inf),
            screw(x, A),
            screw(s4, A),
            screw(s5, B),
            screw(s6, B),
        ]
    )


def main() -> None:
    rng = np.random.default_rng(0)
    rows: list[tuple[str, str, float]] = []

    a, b = rng.normal(size=6), rng.normal(size=6)
    A, B = rng.normal(size=(N_BATCH, 6)), rng.normal(size=(N_BATCH, 6))
    rows.append(
        ("reciprocal_product, single", "numpy", median_time(lambda: reciprocal_product(a, b), 2000))
    )
    rows.append(
        (
            f"reciprocal_product, batch {N_BATCH}",
            "numpy",
            median_time(lambda: reciprocal_product(A, B), 5),
        )
    )
    x, y = ca.SX.sym("a", 6), ca.SX.sym("b", 6)
    f_rp = ca.Function("rp", [x, y], [reciprocal_product(x, y)])
    rows.append(("reciprocal_product, single", "casadi", median_time(lambda: f_rp(a, b), 2000)))
    f_map = f_rp.map(N_BATCH)
    At, Bt = A.T.copy(), B.T.copy()
    rows.append(
        (
            f"reciprocal_product, batch {N_BATCH}",
            "casadi map",
            median_time(lambda: f_map(At, Bt), 5),
        )
    )

    S3 = tsai_limb_screws()[2:5]  # a spherical joint's 3-system
    S5 = tsai_limb_screws()[1:]
    sys3, sys5 = ScrewSystem(S3), ScrewSystem(S5)
    rows.append(("ScrewSystem(3 screws).reciprocal()", "numpy", median_time(sys3.reciprocal, 500)))
    rows.append(("ScrewSystem(5 screws).reciprocal()", "numpy", median_time(sys5.reciprocal, 500)))
    rows.append(
        (
            "ScrewSystem(5 screws) + reciprocal",
            "numpy",
            median_time(lambda: ScrewSystem(S5).reciprocal(), 500),
        )
    )

    S = tsai_limb_screws()
    rows.append(
        (
            "Limb(6 joints, g=2).jacobian_rows()",
            "numpy",
            median_time(lambda: Limb(S, (0, 1)).jacobian_rows(), 200),
        )
    )
    X = ca.SX.sym("X", 6, 6)
    t0 = time.perf_counter()
    Jx, Jq = Limb(X, (0, 1)).jacobian_rows()
    f_limb = ca.Function("rows", [X], [Jx, Jq])
    build = time.perf_counter() - t0
    rows.append(
        ("Limb(6 joints, g=2).jacobian_rows()", "casadi", median_time(lambda: f_limb(S), 2000))
    )
    rows.append(("  (building that casadi.Function once)", "casadi", build))

    width = max(len(r[0]) for r in rows)
    print(f"{'operation':<{width}}  {'path':<10}  {'median':>13}")
    print("-" * (width + 28))
    for name, path, t in rows:
        print(f"{name:<{width}}  {path:<10}  {_timing.fmt_seconds(t)}")
    print(f"\n(median of {REPEATS} repeats; machine shared, expect noise)")


if __name__ == "__main__":
    main()
