"""Direct transcription of the free-path problem into one IPOPT NLP (built once, then cached).

Decision variables
------------------
Per knot ``k = 0 .. N-1`` (18 numbers): position ``p_k`` (m), exponential coordinates ``r_k``
(rad) of the orientation about a reference rotation, ``R_k = exp([r_k]x) R_ref`` (``R_ref`` is
the start orientation, a parameter), twist ``xi_k = [omega_k; v_k]`` (rad/s, m/s) and twist rate
``a_k = [alpha_k; a_k]`` (rad/s^2, m/s^2). Per phase ``j`` (the stretch between two waypoints) its
duration ``T_j`` (s). Two margin levels ``mu = (mu_inv, mu_fwd)`` that every knot's margins must
stay above (fixed at the requested margin unless the objective maximises them).

Dynamics (between knots ``k`` and ``k+1``, ``h_k = T_j f_k``, ``f_k`` the grid fractions)
------------------------------------------------------------------------------------------
The twist rate is linear on each interval (piecewise-constant jerk), so the position is the cubic
through the knot values and

.. math::

    \\xi_{k+1} = \\xi_k + \\tfrac{h}{2}(a_k + a_{k+1}),\\qquad
    p_{k+1} = p_k + \\tfrac{h}{2}(v_k + v_{k+1}) - \\tfrac{h^2}{12}(a_{k+1} - a_k),

    R_{k+1} = \\exp([\\delta_k]_\\times) R_k,\\quad
    \\delta_k = \\tfrac{h}{2}(\\omega_k + \\omega_{k+1})
               - \\tfrac{h^2}{12}(\\alpha_{k+1}-\\alpha_k),

the same quadrature for the rotation with left increments (exact for a fixed rotation axis; the
error is third order in ``h |omega|`` otherwise). The rotation condition is imposed as the three
components ``vee(E - E^T)/2 = 0`` of ``E = R_{k+1} (exp([delta]x) R_k)^T``. These knot values
define exactly the quintic Hermite segments of :class:`~planner.trajectory.result.KnotTrajectory`
for the
position (a cubic is its own quintic interpolant); for the orientation they agree to the order
above.

Constraints at the knots
------------------------
Every limit of the problem lowers itself into rows (:meth:`planner.limits.Limit.knot_rows`):
it picks expressions of the knot outputs (motor coordinates and rates, margins, reach
arguments, limb cones, constraint residuals; :mod:`planner.trajopt.knot_kinematics`) and of the
decision variables (pose, twist, interval lengths, margin levels) from a
:class:`~planner.limits.nlp_rows.KnotContext`, at the knots it names (the free knots, the moving
knots, every knot or every interval). The rows' structural signature is part of the cache key
(:class:`GridStructure`); their bounds enter only through ``lbg``/``ubg``, and start, goal and
waypoints are fixed through variable bounds, so one solver instance serves every request with
the same structure (:mod:`planner.trajopt.layout` holds the row bookkeeping).

Objective
---------
``w_time * sum T_j + w_effort * E - w_margin * (mu_inv + mu_fwd)`` with the effort
``E = sum_k h_k (|qddot_k / a|^2 + |qddot_{k+1} / a|^2) / 2`` (s; squared motor accelerations
normalised by their limits, trapezoidal rule), plus ``w_jerk * sum_k |a_{k+1} - a_k|^2 / h_k``,
which is ``int |d^3 x/dt^3|^2 dt`` of the platform (a small regulariser, see
:class:`~planner.trajopt.plan.PlanOptions`).

Evaluation and cost
-------------------
The per-knot kinematics is one SX Function of one knot (:mod:`planner.trajopt.knot_kinematics`) and
the
dynamics one SX Function of one interval; both, with their Jacobians and the Hessians of their
weighted outputs, are generated once (per model class: the knot blocks take the design's
geometry vector as an input, fed here as a constant) and mapped over the grid, and IPOPT gets the
objective and constraints from the mapped blocks and the gradient, Jacobian and Hessian of the
NLP by the chain rule through them (see :class:`Transcription`), so a grid of any size builds in
a fraction of a second. When a C compiler is found they are compiled once per model class and
machine (:mod:`planner.trajopt._compiled`), not per design.
Measured (Tsai-Tahmasebi, 50 knots, shared 2-core machine, ``benchmarks/bench_trajopt.py``):
one knot's exact Hessian is 4.8e4 SX instructions (0.2 ms interpreted, 16 us compiled), an
IPOPT iteration costs about 8 ms compiled (half of it IPOPT's own linear algebra) and 30 ms
interpreted. IPOPT runs with the adaptive barrier update (about half the iterations of the
monotone one here) and MUMPS with the AMD ordering (MUMPS' automatic choice needs twice the
iterations and eight times the time per factorisation at 200 knots).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..limits import Limit
from ..limits.nlp_rows import KNOT_SETS, collect_rows, signature
from .blocks import (
    INTERVAL_OUT,
    block_diagonal,
    block_functions,
    interval_selection,
    used_rows,
)
from .dense import KnotSampler
from .knot_kinematics import knot_function
from .layout import (
    NLP_STATE_SIZE,
    RowBlock,
    Rows,
    knot_context,
    knot_dynamics,
    knot_sets,
    row_specs,
)

__all__ = [
    "NLP_STATE_SIZE",
    "GridStructure",
    "NLPSolution",
    "RowBlock",
    "Transcription",
    "knot_context",
    "knot_sets",
    "row_specs",
    "transcription",
]

_SYM = ca.SX.sym


@dataclass(frozen=True)
class GridStructure:
    """Everything that fixes the NLP's shape (and so the cache key).

    Attributes
    ----------
    n_knots
        Number of knots ``N``.
    phase_knots
        Knot indices where the phases begin and end: ``(0, k_1, ..., N - 1)``; the inner ones
        are the waypoints.
    rows
        Structural signature of the limits' row blocks (:func:`planner.limits.nlp_rows.signature`):
        problems with the same signature share the NLP, their bounds enter through ``lbg``.
    hessian
        ``"exact"`` or ``"limited-memory"``.
    compiled
        Compile the block Functions to C when a compiler is available
        (:mod:`planner.trajopt._compiled`).
    """

    n_knots: int
    phase_knots: tuple[int, ...]
    rows: tuple = ()
    hessian: str = "exact"
    compiled: bool = False

    @property
    def n_phases(self) -> int:
        """Number of phases (waypoints + 1)."""
        return len(self.phase_knots) - 1

    def interval_phase(self) -> np.ndarray:
        """Phase index of each interval ``(N - 1,)``."""
        out = np.zeros(self.n_knots - 1, dtype=int)
        for j in range(self.n_phases):
            out[self.phase_knots[j] : self.phase_knots[j + 1]] = j
        return out


@dataclass(frozen=True)
class NLPSolution:
    """The raw result of one IPOPT solve (primal, duals, status)."""

    x: np.ndarray
    g: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    objective: float
    status: str
    success: bool
    iterations: int
    solve_time: float


class Transcription:
    """The NLP of one :class:`GridStructure` for one model, with its IPOPT solver(s).

    Parameters of the NLP: ``R_ref`` (9, column-major), grid fractions ``f`` (``N - 1``,
    summing to one per phase), weights ``(w_time, w_effort, w_margin, w_jerk)`` and the
    acceleration scales (``n_motors``) of the effort term.

    Structure of the evaluation (see the module docstring): the knot outputs
    ``O = [o(x_0), ..., o(x_{N-1})]`` (:mod:`planner.trajopt.knot_kinematics`) and the interval
    outputs
    ``Q = [c(x_0, x_1, T), ...]`` (dynamics residuals and the jerk term) are SX Functions of one
    knot or interval mapped over the grid; the objective and the constraints are a cheap SX
    "assembly" ``(f, g) = G(z, O, Q, p)`` of them (``z`` the decision variables). IPOPT's
    derivatives are given explicitly by the chain rule through the blocks:

    .. math::

        \\partial g/\\partial z = G_z + G_O J_O + G_Q J_Q A,\\qquad
        \\nabla^2 L = \\Lambda_{zz} + \\mathrm{sym}(\\Lambda_{zO} J_O)
            + J_O^T \\Lambda_{OO} J_O + \\sum_k H_o(x_k, \\omega_k)
            + A^T \\mathrm{diag}_k H_c(y_k, \\nu_k) A,

    with ``L = lam_f f + lam_g . g`` as a function of ``(z, O, Q)``, ``Lambda_..`` its partial
    derivatives, ``omega = dL/dO`` and ``nu = dL/dQ`` the weights of the per-knot and
    per-interval Hessians, ``J_O`` and ``J_Q`` the block-diagonal block Jacobians and ``A`` the
    selection of each interval's inputs ``y_k = (x_k, x_{k+1}, T_phase)`` from ``z`` (``G`` is
    linear in ``Q``, so no ``Q``-``Q`` or ``z``-``Q`` terms arise). Every block derivative is
    built once per model (or once) and reused for every grid, so building an NLP costs a
    fraction of a second at any size, and each evaluation costs ``N`` times one knot's.
    """

    def __init__(self, model: Any, structure: GridStructure, limits: Sequence[Limit]) -> None:
        t0 = time.perf_counter()
        self.model = model
        self.structure = structure
        kf = knot_function(model, knot_dynamics(limits))
        self.n_motors, self.n_limbs, self.n_reach = kf.n_motors, kf.n_limbs, kf.n_reach
        N = structure.n_knots
        n_ph = structure.n_phases
        nm = self.n_motors
        m = kf.n_out
        nq = INTERVAL_OUT
        n_z = NLP_STATE_SIZE * N + n_ph + 2
        n_p = 9 + (N - 1) + 4 + nm
        phase = structure.interval_phase()
        onehot = np.zeros((n_ph, N - 1))
        onehot[phase, np.arange(N - 1)] = 1.0

        # -- the assembly G(z, O, Q, p) in SX ----------------------------------------------------
        z = _SYM("z", n_z)
        O = _SYM("O", m, N)
        Q = _SYM("Q", nq, N - 1)
        p = _SYM("p", n_p)
        T = z[NLP_STATE_SIZE * N : NLP_STATE_SIZE * N + n_ph]
        mu = z[n_z - 2 :]
        frac = p[9 : 9 + N - 1]
        weights = p[9 + N - 1 : 9 + N - 1 + 4]
        a_scale = p[9 + N - 1 + 4 :]
        h = ca.mtimes(T.T, ca.DM(onehot)) * frac.T  # 1 x (N-1)
        Z = ca.reshape(z[: NLP_STATE_SIZE * N], NLP_STATE_SIZE, N)
        ctx = knot_context(model, kf.sizes, N, structure.phase_knots, O=O, Z=Z, h=h, mu=mu)
        qddot = ctx.qddot
        specs = collect_rows(limits, ctx)
        if signature(specs) != structure.rows:
            raise ValueError("internal: the limits' rows do not match the grid structure")
        rows = Rows()
        g: list[Any] = []

        def put(
            name: str,
            labels: tuple[str, ...],
            block: Any,
            knots: np.ndarray,
            where: str,
            spec: int = -1,
        ) -> None:
            """Append ``block`` (size x len(knots)), column by column."""
            rows.add(name, labels, knots, where, spec)
            g.append(ca.vec(block))

        k_int = ctx.knots["interval"]
        put("dynamics_twist", ("dynamics_twist",) * 6, Q[0:6, :], k_int, "interval")
        put("dynamics_position", ("dynamics_position",) * 3, Q[6:9, :], k_int, "interval")
        put("dynamics_rotation", ("dynamics_rotation",) * 3, Q[9:12, :], k_int, "interval")
        # Blocks grouped by knot set (free, moving, every, interval): the KKT matrix keeps the
        # layout for which MUMPS' AMD ordering was tuned (its fill-in depends on the row order).
        for i in sorted(range(len(specs)), key=lambda i: KNOT_SETS.index(specs[i].where)):
            spec = specs[i]
            put(spec.stem, spec.labels, spec.expr, ctx.knots[spec.where], spec.where, i)
        put("duration", ("duration",), ca.sum1(T), np.array([-1]), "global")

        scaled2 = ca.sum1((qddot / ca.repmat(a_scale, 1, N)) ** 2)  # 1 x N
        wk = ca.horzcat(h, 0) + ca.horzcat(0, h)
        effort = ca.dot(wk, scaled2) / 2
        jerk2 = ca.sum2(Q[12, :])
        f = weights[0] * ca.sum1(T) + weights[1] * effort - weights[2] * ca.sum1(mu)
        f = f + weights[3] * jerk2
        g_all = ca.vertcat(*g)
        vO, vQ = ca.vec(O), ca.vec(Q)
        lam_f = _SYM("lam_f")
        lam_g = _SYM("lam_g", rows.count)
        lag = lam_f * f + ca.dot(lam_g, g_all)
        grad_z = ca.gradient(lag, z)
        omega = ca.gradient(lag, vO)
        nu = ca.gradient(lag, vQ)
        for what, expr in (("Q-Q", ca.jacobian(nu, vQ)), ("z-Q", ca.jacobian(nu, z))):
            if expr.nnz():
                raise RuntimeError(f"internal: the NLP assembly is not linear in Q ({what})")
        if ca.jacobian(nu, vO).nnz():
            raise RuntimeError("internal: the NLP assembly couples O and Q")
        ins = [z, vO, vQ, p]
        names = ["z", "O", "Q", "p"]
        assemble = ca.Function("assembly", ins, [f, g_all], names, ["f", "g"])
        # The objective's and the constraints' partial derivatives are separate Functions: the
        # gradient (which IPOPT evaluates about twice per iteration) does not compute the
        # constraints' Jacobian blocks, nor the Jacobian their values.
        assemble_grad = ca.Function(
            "assembly_gradients",
            ins,
            [f, ca.gradient(f, z), ca.gradient(f, vO), ca.gradient(f, vQ)],
            names,
            ["f", "f_z", "f_O", "f_Q"],
        )
        assemble_jac = ca.Function(
            "assembly_jacobians",
            ins,
            [g_all, ca.jacobian(g_all, z), ca.jacobian(g_all, vO), ca.jacobian(g_all, vQ)],
            names,
            ["g", "g_z", "g_O", "g_Q"],
        )
        # The objective depends on a few of the knot outputs (the motor accelerations): only
        # their rows of the knot Jacobian are evaluated for its gradient.
        f_rows = used_rows(assemble_grad.sparsity_out(2), m)
        blocks = block_functions(kf, f_rows, structure.compiled, type(model).__name__)
        self.compiled = blocks.compiled
        #: The dense check's evaluation of the knot states (:mod:`planner.trajopt.dense`).
        self.sampler = KnotSampler(blocks.knot, kf.sizes, kf.geometry_dm)
        L_OO = ca.jacobian(omega, vO)
        assemble_hess = ca.Function(
            "assembly_hessian",
            [*ins, lam_f, lam_g],
            [
                ca.reshape(omega, m, N),
                ca.reshape(nu, nq, N - 1),
                ca.triu(ca.jacobian(grad_z, z)),
                ca.jacobian(grad_z, vO),
                L_OO,
            ],
            [*names, "lam_f", "lam_g"],
            ["omega", "nu", "L_zz", "L_zO", "L_OO"],
        )

        # -- the mapped blocks and the chain rule in MX --------------------------------------------
        x_mx = ca.MX.sym("x", n_z)
        p_mx = ca.MX.sym("p", n_p)
        lf_mx = ca.MX.sym("lam_f")
        lg_mx = ca.MX.sym("lam_g", rows.count)
        X = ca.reshape(x_mx[: NLP_STATE_SIZE * N], NLP_STATE_SIZE, N)
        T_mx = x_mx[NLP_STATE_SIZE * N : NLP_STATE_SIZE * N + n_ph]
        R_ref = ca.reshape(p_mx[0:9], 3, 3)
        geo = kf.geometry_dm
        frac_mx = p_mx[9 : 9 + N - 1].T
        Y = ca.vertcat(X[:, :-1], X[:, 1:], ca.mtimes(T_mx.T, ca.DM(onehot)))  # 37 x (N-1)
        O_mx = blocks.knot.map(N)(X, R_ref, geo)
        Q_mx = blocks.interval.map(N - 1)(Y, frac_mx)
        vO_mx, vQ_mx = ca.vec(O_mx), ca.vec(Q_mx)
        f_mx, g_mx = assemble(x_mx, vO_mx, vQ_mx, p_mx)
        if blocks.compiled:
            # The symbolic NLP (``self.nlp``) keeps the interpreted blocks, which CasADi can
            # differentiate (compiled Functions cannot be); the solver evaluates f and g by the
            # compiled ones (``self._oracle``) and every derivative by the chain rule below.
            plain = block_functions(kf, f_rows, False)
            f_nlp, g_nlp = assemble(
                x_mx,
                ca.vec(plain.knot.map(N)(X, R_ref, geo)),
                ca.vec(plain.interval.map(N - 1)(Y, frac_mx)),
                p_mx,
            )
        else:
            f_nlp, g_nlp = f_mx, g_mx
        select = interval_selection(N, n_ph, phase)  # vec(Y) = select @ x
        J_O = block_diagonal(blocks.knot_jac, [X, R_ref, geo], N, n_z)
        J_Q = ca.mtimes(block_diagonal(blocks.interval_jac, [Y, frac_mx], N - 1), select)
        f_val, f_z, f_O, f_Q = assemble_grad(x_mx, vO_mx, vQ_mx, p_mx)
        g_val, g_z, g_O, g_Q = assemble_jac(x_mx, vO_mx, vQ_mx, p_mx)
        jac_g = g_z + ca.mtimes(g_O, J_O) + ca.mtimes(g_Q, J_Q)
        J_Of = block_diagonal(blocks.knot_jac_f, [X, R_ref, geo], N, n_z)
        f_Of = ca.vec(ca.reshape(f_O, m, N)[f_rows, :])
        grad_f = f_z + ca.mtimes(J_Of.T, f_Of) + ca.mtimes(J_Q.T, f_Q)
        om, nu_mx, L_zz, L_zO, L_OO_mx = assemble_hess(x_mx, vO_mx, vQ_mx, p_mx, lf_mx, lg_mx)
        H_knots = block_diagonal(blocks.knot_hess, [X, R_ref, om, geo], N, n_z, square=True)
        H_int = block_diagonal(blocks.interval_hess, [Y, frac_mx, nu_mx], N - 1)
        S = ca.mtimes(L_zO, J_O)
        hess = L_zz + H_knots + ca.mtimes(select.T, ca.mtimes(H_int, select))
        hess = hess + ca.triu(S + S.T)
        if L_OO.nnz():
            hess = hess + ca.triu(ca.mtimes(J_O.T, ca.mtimes(L_OO_mx, J_O)))
        io = ["x", "p"]
        self._derivatives = {
            "grad_f": ca.Function("grad_f", [x_mx, p_mx], [f_val, grad_f], io, ["f", "grad_f_x"]),
            "jac_g": ca.Function("jac_g", [x_mx, p_mx], [g_val, jac_g], io, ["g", "jac_g_x"]),
            "hess_lag": ca.Function(
                "hess_lag",
                [x_mx, p_mx, lf_mx, lg_mx],
                [ca.triu(hess)],
                [*io, "lam_f", "lam_g"],
                ["triu_hess_gamma_x_x"],
            ),
        }
        self.x_sym = x_mx
        self.p_sym = p_mx
        #: The NLP as CasADi expressions (interpreted blocks: differentiable by CasADi).
        self.nlp = {"x": x_mx, "p": p_mx, "f": f_nlp, "g": g_nlp}
        #: What IPOPT evaluates for f and g (the compiled blocks when there are).
        self._oracle = ca.Function("nlp", [x_mx, p_mx], [f_mx, g_mx], io, ["f", "g"])
        self.rows = rows
        self.n_x = n_z
        self.n_g = rows.count
        self._solvers: dict[tuple, Any] = {}
        self._solver(False, ())
        self.build_time = time.perf_counter() - t0
        self._build_reported = False

    def take_build_time(self) -> float:
        """The construction time the first time it is asked for, then zero (s)."""
        if self._build_reported:
            return 0.0
        self._build_reported = True
        return self.build_time

    # -- layout -----------------------------------------------------------------------------------

    @property
    def n_knots(self) -> int:
        """Number of knots."""
        return self.structure.n_knots

    def state_index(self, k: int, part: slice) -> np.ndarray:
        """Indices into ``x`` of ``part`` (e.g. ``slice(0, 3)``) of knot ``k``."""
        return np.arange(NLP_STATE_SIZE * k, NLP_STATE_SIZE * (k + 1))[part]

    @property
    def time_index(self) -> np.ndarray:
        """Indices of the phase durations in ``x``."""
        start = NLP_STATE_SIZE * self.n_knots
        return np.arange(start, start + self.structure.n_phases)

    @property
    def margin_index(self) -> np.ndarray:
        """Indices of ``(mu_inv, mu_fwd)`` in ``x``."""
        return np.arange(self.n_x - 2, self.n_x)

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Knot states ``(N, 18)``, phase durations ``(n_phases,)`` and ``mu (2,)``."""
        x = np.asarray(x, dtype=float).reshape(-1)
        states = x[: NLP_STATE_SIZE * self.n_knots].reshape(self.n_knots, NLP_STATE_SIZE)
        return states, x[self.time_index], x[self.margin_index]

    def pack(self, states: np.ndarray, durations: np.ndarray, mu: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`unpack`."""
        return np.concatenate([np.asarray(states).reshape(-1), durations, mu])

    # -- solving ----------------------------------------------------------------------------------

    def _solver(self, warm: bool, ipopt: tuple[tuple[str, Any], ...]) -> Any:
        key = (warm, ipopt)
        if key not in self._solvers:
            opts: dict[str, Any] = {
                "print_time": False,
                # a trial step that leaves the reachable set evaluates to NaN and IPOPT cuts it
                # back; CasADi's warning for each such evaluation tells the user nothing
                "show_eval_warnings": False,
                "ipopt.print_level": 0,
                "ipopt.sb": "yes",
                "ipopt.linear_solver": "mumps",
                "ipopt.mu_strategy": "adaptive",
                "ipopt.mumps_pivot_order": 0,
                "ipopt.hessian_approximation": self.structure.hessian,
                "ipopt.tol": 1e-8,
                "ipopt.acceptable_tol": 1e-5,
                "ipopt.constr_viol_tol": 1e-9,
                "ipopt.max_iter": 500,
                # The fixed variables (start, goal and waypoint states, the margin levels unless
                # maximised) are removed from the NLP, as by IPOPT's default, but their bound
                # multipliers are not recovered from ``grad f + J^T lam``: that costs one more
                # gradient evaluation per iteration (CasADi reads the iterate every iteration),
                # half of all gradient evaluations, and nothing uses them (a warm start of the
                # same structure has the same variables fixed; their ``lam_x`` come back zero).
                # Measured on 12 warm replans at 50 knots: 10 instead of 20 gradient
                # evaluations, the same objectives to the last bit, about 10 % less solver time.
                "ipopt.fixed_variable_treatment": "make_parameter_nodual",
            }
            if warm:
                opts.update(
                    {
                        "ipopt.warm_start_init_point": "yes",
                        "ipopt.warm_start_bound_push": 1e-6,
                        "ipopt.warm_start_slack_bound_push": 1e-6,
                        "ipopt.warm_start_mult_bound_push": 1e-6,
                        "ipopt.mu_init": 1e-5,
                    }
                )
            # The parameter sensitivities are not used, and IPOPT returns the multipliers
            # itself: CasADi's gradient of the Lagrangian for their post-processing (which
            # would have to differentiate the compiled blocks) is not built.
            opts["calc_lam_p"] = False
            opts["no_nlp_grad"] = True
            opts["grad_f"] = self._derivatives["grad_f"]
            opts["jac_g"] = self._derivatives["jac_g"]
            if self.structure.hessian == "exact":
                opts["hess_lag"] = self._derivatives["hess_lag"]
            opts.update({f"ipopt.{k}": v for k, v in ipopt})
            self._solvers[key] = ca.nlpsol("trajopt", "ipopt", self._oracle, opts)
        return self._solvers[key]

    def solve(
        self,
        x0: np.ndarray,
        p: np.ndarray,
        bounds: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
        ipopt: tuple[tuple[str, Any], ...] = (),
    ) -> NLPSolution:
        """Run IPOPT (warm-started when both multiplier guesses are given).

        ``ipopt`` holds extra IPOPT options (name, value); one solver is kept per set.
        """
        lbx, ubx, lbg, ubg = bounds
        warm = lam_x0 is not None and lam_g0 is not None
        solver = self._solver(warm, ipopt)
        args: dict[str, Any] = {"x0": x0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if warm:
            args.update({"lam_x0": lam_x0, "lam_g0": lam_g0})
        t0 = time.perf_counter()
        res = solver(**args)
        elapsed = time.perf_counter() - t0
        stats = solver.stats()
        return NLPSolution(
            x=np.asarray(res["x"]).reshape(-1),
            g=np.asarray(res["g"]).reshape(-1),
            lam_x=np.asarray(res["lam_x"]).reshape(-1),
            lam_g=np.asarray(res["lam_g"]).reshape(-1),
            objective=float(res["f"]),
            status=str(stats.get("return_status", "unknown")),
            success=bool(stats.get("success", False)),
            iterations=max(int(stats.get("iter_count", 0)), 0),
            solve_time=elapsed,
        )


#: Most NLPs kept; the oldest is dropped beyond this.
CACHE_SIZE = 32

_CACHE: dict[tuple[int, GridStructure], Transcription] = {}


def transcription(model: Any, structure: GridStructure, limits: Sequence[Limit]) -> Transcription:
    """The cached :class:`Transcription` of ``(model, structure)`` (built on first use).

    ``limits`` give the rows (:meth:`planner.limits.Limit.knot_rows`); their structural
    signature must be ``structure.rows`` (problems that differ only in bounds share the NLP).
    """
    key = (id(model), structure)
    entry = _CACHE.get(key)
    if entry is None or entry.model is not model:
        entry = Transcription(model, structure, limits)
        _CACHE[key] = entry
        while len(_CACHE) > CACHE_SIZE:
            del _CACHE[next(iter(_CACHE))]
    return entry
