"""The replan's knot NLP in stage-wise form, solved by fatrop, against the IPOPT replan.

An experiment, not a planner path: it shows what fatrop (CasADi 3.8's ``nlpsol("fatrop")``)
does with the NLP of ``planner.replan`` at 50 knots, from the same first iterate.

The stage-wise form
-------------------
fatrop needs an optimal-control layout: per stage ``k`` a state ``s_k`` and a control ``u_k``,
the constraints of stage ``k`` after the gap-closing rows ``s_{k+1} - F(s_k, u_k) = 0``, and
every row and Hessian entry within one stage. The knot NLP (``planner.trajopt.transcription``)
becomes, with ``x_k`` the knot state ``[p; r; xi; xi_dot]``:

* state ``s_k = [x_k; T_k; mu_k]`` (21): the duration and the two margin levels are carried
  from knot to knot (``T_{k+1} = T_k``), their bounds on the first stage only (bounds on every
  stage would repeat the equality and make the rows rank-deficient);
* control ``u_k`` = a copy of ``x_{k+1}`` (18), gap-closing rows ``s_{k+1} = [u_k; T_k; mu_k]``;
* stage ``k``'s rows: the interval's dynamics residuals (the transcription's, with ``x_{k+1}``
  read from ``u_k``; equalities), every limit row at knot ``k`` and the interval rows of
  ``[k, k+1]`` (``h_j = T_k f_j``), the duration row on the first stage; the objective split per
  stage (``T_k (f_{k-1} + f_k) / 2 |qddot_k / a|^2`` for the effort, the jerk term of interval
  ``k``). A row that used another knot's outputs would be refused (:class:`StructureError`).

It is the same NLP (same rows, same optimum) in another order with 18 more variables and 21
more equalities per stage. The structure is given by hand (``structure_detection: manual``:
``nx = 21``, ``nu = 18`` (0 on the last stage), ``ng`` the rows per stage). The derivatives are
those of the IPOPT path: the chain rule through the compiled knot and interval blocks
(:mod:`planner.trajopt.blocks`), with selection matrices for the stage layout; fatrop's CasADi
interface has no ``grad_f`` / ``jac_g`` / ``hess_lag`` options, but its ``cache`` option
pre-populates the Functions it would generate (``nlp_grad_f``, ``nlp_jac_g``, ``nlp_hess_l``
with outputs ``(grad_gamma_x, hess_gamma_x_x)``, full symmetric, ``nlp_grad``), and it uses
them (checked: a wrong Hessian there changes its iterations).

What it shows (measured, ``python benchmarks/fatrop_replan.py --replans 6``, CPU time):
fatrop reaches the IPOPT replan's duration (``|T_fatrop / T_ipopt - 1| <= 4e-4``, both stopping
at an acceptable tolerance; fatrop's status 1, not 0), but takes about three times IPOPT's CPU
time (median 180 against 61 ms at a load of 2.9). Its CasADi interface passes no initial
multipliers (only ``x0``; the solver is even created per solve), so from the same shifted first
iterate it needs 6-25 iterations, and 141 on the replan whose shifted guess breaks the
acceleration rows most, where IPOPT, warm from the old plan's multipliers, needs 5-7; and its
search direction costs 3-6 ms per iteration here (the stage is 39 variables with 21 gap rows,
12 dynamics equalities and the limit rows), not far below IPOPT's own linear algebra. With
``--mu-init 1e-2`` (IPOPT's replan barrier) it needs 12-28 iterations (2.8 times IPOPT's CPU
time at a load of 1.8, one duration ``2e-3`` off).

Run: ``python benchmarks/fatrop_replan.py [--replans 6] [--mu-init 1e-4]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_trajopt import GOAL, LIMITS, MARGIN, MODEL, START

from planner import PlanOptions, plan_trajectory, replan
from planner.limits.nlp_rows import KNOT_SETS, collect_rows
from planner.trajopt import bounded
from planner.trajopt.blocks import (
    INTERVAL_IN,
    INTERVAL_OUT,
    block_diagonal,
    block_functions,
    used_rows,
)
from planner.trajopt.knot_kinematics import knot_function
from planner.trajopt.layout import NLP_STATE_SIZE, knot_context, knot_dynamics
from planner.trajopt.problem import TrajectoryProblem
from planner.trajopt.solve import NLPBounds, nlp_parameters
from planner.trajopt.transcription import NLPSolution, Transcription
from screwkin import Pose

_S = NLP_STATE_SIZE
#: Per stage: the knot state, the duration, the two margin levels.
STAGE_STATE = _S + 3
#: Per stage: the copy of the next knot's state.
STAGE_CONTROL = _S


class StructureError(ValueError):
    """The NLP's rows do not split into stages (a row uses another knot's outputs)."""


class StagewiseNLP:
    """The knot NLP of a one-phase :class:`~planner.trajopt.transcription.Transcription` in
    fatrop's stage-wise layout (module docstring), with its fatrop solver."""

    def __init__(self, tr: Transcription, limits: Any) -> None:
        st = tr.structure
        if st.n_phases != 1:
            raise StructureError("the stage-wise form is built for one phase")
        N, model = st.n_knots, tr.model
        kf = knot_function(model, knot_dynamics(limits))
        m, nq, n_z = kf.n_out, INTERVAL_OUT, tr.n_x
        n_p = 9 + (N - 1) + 4 + kf.n_motors
        nx, nu = STAGE_STATE, STAGE_CONTROL

        # -- the transcription's rows and objective over the whole grid (its symbols) ----------
        z = ca.SX.sym("z", n_z)
        O = ca.SX.sym("O", m, N)
        Q = ca.SX.sym("Q", nq, N - 1)
        p = ca.SX.sym("p", n_p)
        T, mu = z[_S * N], z[n_z - 2 :]
        frac = p[9 : 9 + N - 1]
        weights = p[9 + N - 1 : 9 + N - 1 + 4]
        a_scale = p[9 + N - 1 + 4 :]
        Z = ca.reshape(z[: _S * N], _S, N)
        ctx = knot_context(model, kf.sizes, N, st.phase_knots, O=O, Z=Z, h=T * frac.T, mu=mu)
        specs = collect_rows(limits, ctx)
        blocks_g: list[Any] = [Q[0:6, :], Q[6:9, :], Q[9:12, :]]
        knots_g: list[np.ndarray] = [np.arange(N - 1)] * 3
        for i in sorted(range(len(specs)), key=lambda i: KNOT_SETS.index(specs[i].where)):
            blocks_g.append(specs[i].expr)
            knots_g.append(ctx.knots[specs[i].where])
        blocks_g.append(T)
        knots_g.append(np.array([0]))
        g_all = ca.vertcat(*(ca.vec(b) for b in blocks_g))
        stage_of = np.concatenate(
            [np.repeat(k, b.shape[0]) for b, k in zip(blocks_g, knots_g, strict=True)]
        )
        if g_all.size1() != tr.n_g:
            raise StructureError("the rows differ from the transcription's")

        # -- per stage: substitute the stage's own symbols --------------------------------------
        offs = np.arange(N) * (nx + nu)
        n_w = int(offs[-1] + nx)
        w = ca.SX.sym("w", n_w)
        scaled2 = ca.sum1((ctx.qddot / ca.repmat(a_scale, 1, N)) ** 2)
        g_rows: list[Any] = []
        g_map: list[np.ndarray] = []  # per stage-wise row: the transcription's row, -1 a gap
        row_stage: list[np.ndarray] = []
        ng: list[int] = []
        f_terms: list[Any] = []
        for k, o in enumerate(int(v) for v in offs):
            X_k, T_k, mu_k = w[o : o + _S], w[o + _S], w[o + _S + 1 : o + _S + 3]
            old, new = [Z[:, k], z[_S * N], mu], [X_k, T_k, mu_k]
            if k < N - 1:
                U_k = w[o + nx : o + nx + nu]
                old.append(Z[:, k + 1])
                new.append(U_k)
                nxt = offs[k + 1]
                g_rows.append(w[nxt : nxt + nx] - ca.vertcat(U_k, T_k, mu_k))
                g_map.append(np.full(nx, -1))
                row_stage.append(np.full(nx, k))
            idx = np.flatnonzero(stage_of == k)
            g_rows.append(ca.substitute(g_all[idx.tolist()], ca.vertcat(*old), ca.vertcat(*new)))
            g_map.append(idx)
            row_stage.append(np.full(len(idx), k))
            ng.append(len(idx))
            quad = (frac[k - 1] if k > 0 else 0) + (frac[k] if k < N - 1 else 0)
            f_k = weights[1] * T_k * quad / 2 * scaled2[k]
            if k < N - 1:
                f_k = f_k + weights[3] * Q[12, k]
            if k == 0:
                f_k = f_k + weights[0] * T_k - weights[2] * ca.sum1(mu_k)
            f_terms.append(f_k)
        g_w = ca.vertcat(*g_rows)
        f_w = ca.sum1(ca.vertcat(*f_terms))
        if ca.depends_on(ca.vertcat(f_w, g_w), z):
            raise StructureError("a row still uses the knot states of another stage")
        stage_rows = np.concatenate(row_stage)
        vO, vQ = ca.vec(O), ca.vec(Q)
        for sym, size, what in ((vO, m, "knot"), (vQ, nq, "interval")):
            r, c = (np.array(v, dtype=int) for v in ca.jacobian(g_w, sym).sparsity().get_triplet())
            if np.any(c // size != stage_rows[r]):
                raise StructureError(f"a row uses the {what} outputs of another stage")

        # -- the assembly and its partial derivatives (SX), the chain rule (MX) ----------------
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g_w.size1())
        lag = lam_f * f_w + ca.dot(lam_g, g_w)
        omega, nu_ = ca.gradient(lag, vO), ca.gradient(lag, vQ)
        grad_w = ca.gradient(lag, w)
        ins = [w, vO, vQ, p]
        assemble = ca.Function("stage_assembly", ins, [f_w, g_w])
        assemble_grad = ca.Function(
            "stage_gradients",
            ins,
            [ca.gradient(f_w, w), ca.gradient(f_w, vO), ca.gradient(f_w, vQ)],
        )
        assemble_jac = ca.Function(
            "stage_jacobians",
            ins,
            [ca.jacobian(g_w, w), ca.jacobian(g_w, vO), ca.jacobian(g_w, vQ)],
        )
        assemble_hess = ca.Function(
            "stage_hessian",
            [*ins, lam_f, lam_g],
            [
                ca.reshape(omega, m, N),
                ca.reshape(nu_, nq, N - 1),
                ca.jacobian(grad_w, w),
                ca.jacobian(grad_w, vO),
                ca.jacobian(omega, vO),
            ],
        )
        f_rows = used_rows(ca.jacobian(f_w, vO).sparsity(), m)
        blocks = block_functions(kf, f_rows, st.compiled, type(model).__name__)
        w_mx, p_mx = ca.MX.sym("w", n_w), ca.MX.sym("p", n_p)
        lf_mx, lg_mx = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g_w.size1())
        sel_x = _selection([np.arange(o, o + _S) for o in offs], n_w)
        sel_y = _selection(
            [np.r_[o : o + _S, o + nx : o + nx + nu, o + _S] for o in offs[:-1]], n_w
        )
        X = ca.reshape(ca.mtimes(sel_x, w_mx), _S, N)
        Y = ca.reshape(ca.mtimes(sel_y, w_mx), INTERVAL_IN, N - 1)
        R_ref, geo = ca.reshape(p_mx[0:9], 3, 3), kf.geometry_dm
        frac_mx = p_mx[9 : 9 + N - 1].T
        vO_mx = ca.vec(blocks.knot.map(N)(X, R_ref, geo))
        vQ_mx = ca.vec(blocks.interval.map(N - 1)(Y, frac_mx))
        f_mx, g_mx = assemble(w_mx, vO_mx, vQ_mx, p_mx)
        J_O = ca.mtimes(block_diagonal(blocks.knot_jac, [X, R_ref, geo], N), sel_x)
        J_Q = ca.mtimes(block_diagonal(blocks.interval_jac, [Y, frac_mx], N - 1), sel_y)
        J_Of = ca.mtimes(block_diagonal(blocks.knot_jac_f, [X, R_ref, geo], N), sel_x)
        f_w_, f_O, f_Q = assemble_grad(w_mx, vO_mx, vQ_mx, p_mx)
        g_w_, g_O, g_Q = assemble_jac(w_mx, vO_mx, vQ_mx, p_mx)
        f_Of = ca.vec(ca.reshape(f_O, m, N)[f_rows, :])
        grad_f = f_w_ + ca.mtimes(J_Of.T, f_Of) + ca.mtimes(J_Q.T, f_Q)
        jac_g = g_w_ + ca.mtimes(g_O, J_O) + ca.mtimes(g_Q, J_Q)
        om, nu_mx, L_ww, L_wO, L_OO = assemble_hess(w_mx, vO_mx, vQ_mx, p_mx, lf_mx, lg_mx)
        H_knots = _symmetric(block_diagonal(blocks.knot_hess, [X, R_ref, om, geo], N))
        H_int = _symmetric(block_diagonal(blocks.interval_hess, [Y, frac_mx, nu_mx], N - 1))
        S_ = ca.mtimes(L_wO, J_O)
        hess = L_ww + ca.mtimes(sel_x.T, ca.mtimes(H_knots, sel_x)) + S_ + S_.T
        hess = hess + ca.mtimes(sel_y.T, ca.mtimes(H_int, sel_y))
        if L_OO.nnz():
            hess = hess + ca.mtimes(J_O.T, ca.mtimes(L_OO, J_O))
        grad_lag = lf_mx * grad_f + ca.mtimes(jac_g.T, lg_mx)
        io, lio = ["x", "p"], ["x", "p", "lam_f", "lam_g"]
        wp, wpl = [w_mx, p_mx], [w_mx, p_mx, lf_mx, lg_mx]
        #: The Functions fatrop's interface would generate, given instead (``cache`` option).
        self.cache = {
            "nlp_f": ca.Function("nlp_f", wp, [f_mx], io, ["f"]),
            "nlp_g": ca.Function("nlp_g", wp, [g_mx], io, ["g"]),
            "nlp_grad_f": ca.Function("nlp_grad_f", wp, [grad_f], io, ["grad_f_x"]),
            "nlp_jac_g": ca.Function("nlp_jac_g", wp, [g_mx, jac_g], io, ["g", "jac_g_x"]),
            "nlp_hess_l": ca.Function(
                "nlp_hess_l", wpl, [grad_lag, hess], lio, ["grad_gamma_x", "hess_gamma_x_x"]
            ),
            # the parameter sensitivity is not asked for (calc_lam_p False): an empty column
            "nlp_grad": ca.Function(
                "nlp_grad",
                wpl,
                [f_mx, g_mx, grad_lag, ca.MX(n_p, 1)],
                lio,
                ["f", "g", "grad_gamma_x", "grad_gamma_p"],
            ),
        }
        self.oracle = ca.Function("nlp", wp, [f_mx, g_mx], io, ["f", "g"])
        self.tr, self.N, self.ng = tr, N, ng
        self.offs, self.n_w = offs, n_w
        self.g_map = np.concatenate(g_map)
        self._solvers: dict[tuple, Any] = {}

    def solver(self, options: tuple[tuple[str, Any], ...]) -> Any:
        """The fatrop solver with ``options`` (names without ``fatrop.``), built once."""
        if options not in self._solvers:
            opts: dict[str, Any] = {
                "structure_detection": "manual",
                "N": self.N - 1,
                "nx": [STAGE_STATE] * self.N,
                "nu": [STAGE_CONTROL] * (self.N - 1) + [0],
                "ng": self.ng,
                "cache": self.cache,
                "calc_lam_p": False,
                "print_time": False,
                "show_eval_warnings": False,
                "fatrop.print_level": 0,
            }
            opts.update({f"fatrop.{k}": v for k, v in options})
            self._solvers[options] = ca.nlpsol("stagewise", "fatrop", self.oracle, opts)
        return self._solvers[options]

    def to_stages(self, x: np.ndarray) -> np.ndarray:
        """The stage-wise vector of a transcription vector ``x``."""
        states, T, mu = self.tr.unpack(x)
        w = np.zeros(self.n_w)
        for k, o in enumerate(self.offs):
            w[o : o + _S] = states[k]
            w[o + _S], w[o + _S + 1 : o + _S + 3] = T[0], mu
            if k < self.N - 1:
                w[o + STAGE_STATE : o + STAGE_STATE + STAGE_CONTROL] = states[k + 1]
        return w

    def from_stages(self, w: np.ndarray) -> np.ndarray:
        """The transcription vector of a stage-wise vector ``w``."""
        states = np.stack([w[o : o + _S] for o in self.offs])
        o = self.offs[0]
        return self.tr.pack(states, w[o + _S : o + _S + 1], w[o + _S + 1 : o + _S + 3])

    def bounds(self, nlp_bounds: tuple) -> tuple[np.ndarray, ...]:
        """The stage-wise ``(lbx, ubx, lbg, ubg)`` of the transcription's."""
        lbx, ubx, lbg, ubg = nlp_bounds
        lw, uw = np.full(self.n_w, -np.inf), np.full(self.n_w, np.inf)
        for k, o in enumerate(self.offs):
            i = self.tr.state_index(k, slice(0, _S))
            lw[o : o + _S], uw[o : o + _S] = lbx[i], ubx[i]
        i = np.r_[self.tr.time_index, self.tr.margin_index]
        lw[_S : _S + 3], uw[_S : _S + 3] = lbx[i], ubx[i]
        gap, row = self.g_map < 0, np.maximum(self.g_map, 0)
        return lw, uw, np.where(gap, 0.0, lbg[row]), np.where(gap, 0.0, ubg[row])

    def solve(self, x0: np.ndarray, p: np.ndarray, nlp_bounds: tuple, options: tuple) -> dict:
        """fatrop from ``x0`` (transcription layout); the solution in that layout and stats."""
        lw, uw, lg, ug = self.bounds(nlp_bounds)
        S = self.solver(options)
        c0 = time.process_time()
        res = S(x0=np.clip(self.to_stages(x0), lw, uw), p=p, lbx=lw, ubx=uw, lbg=lg, ubg=ug)
        cpu = time.process_time() - c0
        stats = S.stats()
        return {
            "x": self.from_stages(np.asarray(res["x"]).reshape(-1)),
            "cpu": cpu,
            "iterations": int(stats.get("iter_count", 0)),
            "status": int(stats.get("return_status", -1)),
            "search_direction": float(stats["fatrop"]["compute_sd_time"]),
        }


def _selection(columns: list[np.ndarray], n: int) -> ca.DM:
    """The 0/1 matrix that stacks ``w[columns[0]], w[columns[1]], ...`` of ``w`` (``n``)."""
    c = np.concatenate(columns).astype(int)
    sp = ca.Sparsity.triplet(len(c), n, list(range(len(c))), c.tolist())
    return ca.DM(sp, 1.0)


def _symmetric(upper: Any) -> Any:
    """The symmetric matrix of an upper triangle."""
    return upper + ca.triu(upper, False).T


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--replans", type=int, default=6)
    ap.add_argument("--mu-init", type=float, default=1e-4, help="fatrop's initial barrier")
    args = ap.parse_args()
    fatrop_options = tuple(
        sorted(
            {
                "mu_init": args.mu_init,
                "bound_push": min(args.mu_init, 1e-3),
                "bound_frac": min(args.mu_init, 1e-3),
                "tol_acceptable": 1e-4,
                "acceptable_iter": 1,
                "constr_viol_tol": 1e-6,
                "max_iter": 300,
            }.items()
        )
    )
    options = PlanOptions()
    base = plan_trajectory(MODEL, START, GOAL, LIMITS, MARGIN, knots=50, options=options)
    rng = np.random.default_rng(12)
    todo = [
        (
            rng.uniform(0.1, 0.8) * base.duration,
            Pose(GOAL.position + rng.normal(0.0, 0.003, 3), GOAL.rotation),
        )
        for _ in range(args.replans)
    ]
    built: dict[int, StagewiseNLP] = {}
    rows: list[tuple] = []
    first = [True]
    inner = bounded.solve_nlp

    def both(
        tr: Transcription,
        problem: TrajectoryProblem,
        fractions: np.ndarray,
        x0: np.ndarray,
        lam: tuple[np.ndarray, np.ndarray] | None,
        options: PlanOptions,
        nlp_bounds: NLPBounds,
    ) -> NLPSolution:
        """The replan's first IPOPT solve, and fatrop on the same NLP from the same point."""
        c0 = time.process_time()
        sol = inner(tr, problem, fractions, x0, lam, options, nlp_bounds)
        cpu = time.process_time() - c0
        if not first[0]:
            return sol
        first[0] = False
        nlp = built.setdefault(id(tr), StagewiseNLP(tr, problem.limit_set.items))
        p = nlp_parameters(tr, problem, fractions, options)
        fat = nlp.solve(x0, p, nlp_bounds, fatrop_options)
        T_ipopt = tr.unpack(sol.x)[1][0]
        T_fatrop = tr.unpack(fat["x"])[1][0]
        rows.append((sol.iterations, cpu, fat["iterations"], fat["cpu"], T_fatrop / T_ipopt, fat))
        return sol

    bounded.solve_nlp = both
    replan(base, *todo[0], options=options)  # builds (and compiles, once) both solvers
    rows.clear()
    load = os.getloadavg()[0]
    for t, goal in todo:
        first[0] = True
        replan(base, t, goal, options=options)
    bounded.solve_nlp = inner
    print(
        f"replan NLP at 50 knots, {len(rows)} replans, the first solve of each; fatrop "
        f"mu_init {args.mu_init:g}; CPU ms; load {load:.1f}"
    )
    print(
        f"{'ipopt it':>9} {'ipopt ms':>9} {'fatrop it':>10} {'fatrop ms':>10} "
        f"{'sd ms/it':>9} {'status':>7} {'T_f/T_i':>9}"
    )
    for it_i, cpu_i, it_f, cpu_f, ratio, fat in rows:
        sd = fat["search_direction"] / max(it_f, 1)
        print(
            f"{it_i:>9} {1e3 * cpu_i:>9.1f} {it_f:>10} {1e3 * cpu_f:>10.1f} {1e3 * sd:>9.2f} "
            f"{fat['status']:>7} {ratio:>9.6f}"
        )
    cpu_i = np.array([r[1] for r in rows])
    cpu_f = np.array([r[3] for r in rows])
    print(
        f"median CPU: ipopt {1e3 * np.median(cpu_i):.1f} ms, fatrop {1e3 * np.median(cpu_f):.1f} "
        f"ms (fatrop / ipopt {np.median(cpu_f) / np.median(cpu_i):.2f}); "
        f"duration ratio max |T_f / T_i - 1| {np.max(np.abs([r[4] - 1 for r in rows])):.1e}"
    )


if __name__ == "__main__":
    main()
