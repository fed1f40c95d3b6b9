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
define exactly the quintic Hermite segments of :class:`~planner.trajectory.KnotTrajectory` for the
position (a cubic is its own quintic interpolant); for the orientation they agree to the order
above.

Constraints at every knot
-------------------------
Travel ``lower <= q <= upper``, ``|qdot| <= v``, ``|qddot| <= a`` (see
:mod:`planner.knot_kinematics`), every per-limb inverse margin ``>= mu_inv``, the forward margin
``>= mu_fwd``, the IK square-root argument ``cos^2 phi_i >= reach_margin``; optionally the jerk
``|qddot_{k+1} - qddot_k| / h_k <= j`` (per interval), per-foot speed and acceleration
``|(xdot_i, ydot_i)|^2 <= s_i^2``, foot travel regions, platform height (as variable bounds),
tilt ``R_zz >= cos(tilt_max)`` and the spherical cone ``s5_iz >= cos(cone)``. Limits enter only
through the bounds ``lbg``/``ubg``/``lbx``/``ubx``; start, goal and waypoints are fixed through
variable bounds. So one solver instance serves every request with the same structure.

Objective
---------
``w_time * sum T_j + w_effort * E - w_margin * (mu_inv + mu_fwd)`` with the effort
``E = sum_k h_k (|qddot_k / a|^2 + |qddot_{k+1} / a|^2) / 2`` (s; squared motor accelerations
normalised by their limits, trapezoidal rule), plus ``w_jerk * sum_k |a_{k+1} - a_k|^2 / h_k``,
which is ``int |d^3 x/dt^3|^2 dt`` of the platform (a small regulariser, see
:class:`~planner.trajopt.PlanOptions`).

Cost (measured, Tsai-Tahmasebi): the per-knot expressions are inlined into one SX graph. The
exact Hessian of one knot's constraints takes about 1.1e5 SX instructions (6.5e4 of them for
the forward margin's 6x6 determinant, 3.8e4 for the motor accelerations), which makes the
construction slow and each evaluation costly (see :class:`~planner.trajopt.PlanOptions`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from screwkin.pose import exp_so3

from .knot_kinematics import knot_function

__all__ = ["NLP_STATE_SIZE", "GridStructure", "NLPSolution", "Transcription", "transcription"]

#: Decision variables per knot: p (3), r (3), xi (6), xi_dot (6).
NLP_STATE_SIZE = 18

_P, _R, _XI, _XID = slice(0, 3), slice(3, 6), slice(6, 12), slice(12, 18)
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
    jerk, foot_speed, foot_acceleration, tilt, cone
        Which optional constraint families are present.
    foot_regions
        Per foot ``("disk", cx, cy, r)`` or ``("polygon", A..., b...)`` (flattened), or ``()``.
    hessian
        ``"exact"`` or ``"limited-memory"``.
    """

    n_knots: int
    phase_knots: tuple[int, ...]
    jerk: bool = False
    foot_speed: bool = False
    foot_acceleration: bool = False
    tilt: bool = False
    cone: bool = False
    foot_regions: tuple[tuple, ...] = ()
    hessian: str = "exact"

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


@dataclass
class _Rows:
    """Row bookkeeping of ``g``: per family an ``(occurrences, size)`` index array and knots."""

    count: int = 0
    families: dict[str, np.ndarray] = field(default_factory=dict)
    knots: dict[str, np.ndarray] = field(default_factory=dict)

    def add(self, name: str, size: int, knots: np.ndarray) -> None:
        """Register a block of ``len(knots)`` occurrences of ``size`` rows (column-major)."""
        n = len(knots)
        idx = self.count + np.arange(n * size).reshape(n, size)
        self.count += n * size
        self.families[name] = idx
        self.knots[name] = np.asarray(knots, dtype=int)


def _rotation_residual() -> ca.Function:
    """``vee(E - E^T)/2`` of ``E = exp(r1) exp(r0)^T exp(-delta)`` (see the module docstring)."""
    r0, r1, w0, w1, al0, al1 = (ca.SX.sym(n, 3) for n in ("r0", "r1", "w0", "w1", "al0", "al1"))
    h = ca.SX.sym("h")
    delta = h / 2 * (w0 + w1) - h**2 / 12 * (al1 - al0)
    E = ca.mtimes(ca.mtimes(exp_so3(r1), exp_so3(r0).T), exp_so3(-delta))
    res = 0.5 * ca.vertcat(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1])
    return ca.Function("rotation_residual", [r0, r1, w0, w1, al0, al1, h], [res])


_ROTATION_RESIDUAL = _rotation_residual()


class Transcription:
    """The NLP of one :class:`GridStructure` for one model, with its IPOPT solver(s).

    Parameters of the NLP: ``R_ref`` (9, column-major), grid fractions ``f`` (``N - 1``,
    summing to one per phase), weights ``(w_time, w_effort, w_margin, w_jerk)`` and the
    acceleration scales (``n_motors``) of the effort term. The per-knot kinematics is one
    CasADi Function mapped over the knots, so building a grid of any size reuses its
    derivatives.
    """

    def __init__(self, model: Any, structure: GridStructure) -> None:
        t0 = time.perf_counter()
        self.model = model
        self.structure = structure
        kf = knot_function(model)
        self.n_motors, self.n_limbs, self.n_reach = kf.n_motors, kf.n_limbs, kf.n_reach
        N = structure.n_knots
        n_ph = structure.n_phases
        nm = self.n_motors
        X = _SYM("X", NLP_STATE_SIZE, N)
        T = _SYM("T", n_ph)
        mu = _SYM("mu", 2)
        R_ref = _SYM("R_ref", 3, 3)
        frac = _SYM("f", N - 1)
        weights = _SYM("w", 4)
        a_scale = _SYM("a_scale", nm)
        phase = structure.interval_phase()
        rows = _Rows()
        g: list[Any] = []

        def put(name: str, block: Any, knots: np.ndarray) -> None:
            """Append ``block`` (size x len(knots)), column by column."""
            rows.add(name, int(block.shape[0]), knots)
            g.append(ca.vec(block))

        onehot = np.zeros((n_ph, N - 1))
        onehot[phase, np.arange(N - 1)] = 1.0
        h = ca.mtimes(T.T, ca.DM(onehot)) * frac.T  # 1 x (N-1)
        k_int = np.arange(N - 1)
        x0, x1 = X[:, :-1], X[:, 1:]
        hh = ca.repmat(h, 6, 1)
        put("dynamics_twist", x1[_XI, :] - x0[_XI, :] - hh / 2 * (x0[_XID, :] + x1[_XID, :]), k_int)
        h3 = ca.repmat(h, 3, 1)
        put(
            "dynamics_position",
            x1[_P, :]
            - x0[_P, :]
            - h3 / 2 * (x0[9:12, :] + x1[9:12, :])
            + h3**2 / 12 * (x1[15:18, :] - x0[15:18, :]),
            k_int,
        )
        rot = _ROTATION_RESIDUAL.map(N - 1)
        put(
            "dynamics_rotation",
            rot(x0[_R, :], x1[_R, :], x0[6:9, :], x1[6:9, :], x0[12:15, :], x1[12:15, :], h),
            k_int,
        )

        knot = kf.function.map(N)
        q, qdot, qddot, inv, fwd, reach, cone, Rzz = knot(X, ca.repmat(R_ref, 1, N))
        free = np.array([k for k in range(N) if k not in set(structure.phase_knots)])
        moving = np.arange(1, N - 1)
        every = np.arange(N)
        put("q", q[:, free], free)
        put("inverse_margin", inv[:, free] - ca.repmat(mu[0], self.n_limbs, len(free)), free)
        put("forward_margin", fwd[:, free] - mu[1], free)
        if self.n_reach:
            put("reach", reach[:, free], free)
        if structure.tilt:
            put("tilt", Rzz[:, free], free)
        if structure.cone:
            put("cone", cone[:, free], free)
        for i, region in enumerate(structure.foot_regions):
            xy = q[2 * i : 2 * i + 2, free]
            if region[0] == "disk":
                _, cx, cy, rad = region
                expr = ((xy[0, :] - cx) ** 2 + (xy[1, :] - cy) ** 2) / rad**2
            else:
                n_edges = (len(region) - 1) // 3
                A = np.reshape(region[1 : 1 + 2 * n_edges], (n_edges, 2))
                b = np.asarray(region[1 + 2 * n_edges :])
                expr = ca.mtimes(ca.DM(A), xy) - ca.repmat(ca.DM(b), 1, len(free))
            put(f"foot_region[{i}]", expr, free)
        put("qdot", qdot[:, moving], moving)
        if structure.foot_speed:
            put("foot_speed", _pair_norms2(qdot[:, moving], nm), moving)
        put("qddot", qddot, every)
        if structure.foot_acceleration:
            put("foot_acceleration", _pair_norms2(qddot, nm), every)
        if structure.jerk:
            put("jerk", (qddot[:, 1:] - qddot[:, :-1]) / ca.repmat(h, nm, 1), k_int)
        put("duration", ca.sum1(T), np.array([-1]))

        scaled2 = ca.sum1((qddot / ca.repmat(a_scale, 1, N)) ** 2)  # 1 x N
        wk = ca.horzcat(h, 0) + ca.horzcat(0, h)
        effort = ca.dot(wk, scaled2) / 2
        djerk = x1[_XID, :] - x0[_XID, :]
        jerk2 = ca.sum2(ca.sum1(djerk**2) / h)
        f = weights[0] * ca.sum1(T) + weights[1] * effort - weights[2] * ca.sum1(mu)
        f = f + weights[3] * jerk2
        self.x_sym = ca.vertcat(ca.vec(X), T, mu)
        self.p_sym = ca.vertcat(ca.vec(R_ref), frac, weights, a_scale)
        self.nlp = {"x": self.x_sym, "p": self.p_sym, "f": f, "g": ca.vertcat(*g)}
        self.rows = rows
        self.n_x = int(self.x_sym.shape[0])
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
                "ipopt.print_level": 0,
                "ipopt.sb": "yes",
                "ipopt.linear_solver": "mumps",
                "ipopt.hessian_approximation": self.structure.hessian,
                "ipopt.tol": 1e-8,
                "ipopt.acceptable_tol": 1e-5,
                "ipopt.constr_viol_tol": 1e-9,
                "ipopt.max_iter": 500,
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
            opts.update({f"ipopt.{k}": v for k, v in ipopt})
            self._solvers[key] = ca.nlpsol("trajopt", "ipopt", self.nlp, opts)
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
            iterations=int(stats.get("iter_count", -1)),
            solve_time=elapsed,
        )


def _pair_norms2(v: Any, n: int) -> Any:
    """Squared norms of consecutive row pairs ``(v_0, v_1), (v_2, v_3), ...`` (per column)."""
    return ca.vertcat(*[v[2 * i, :] ** 2 + v[2 * i + 1, :] ** 2 for i in range(n // 2)])


#: Most NLPs kept; the oldest is dropped beyond this.
CACHE_SIZE = 32

_CACHE: dict[tuple[int, GridStructure], Transcription] = {}


def transcription(model: Any, structure: GridStructure) -> Transcription:
    """The cached :class:`Transcription` of ``(model, structure)`` (built on first use)."""
    key = (id(model), structure)
    entry = _CACHE.get(key)
    if entry is None or entry.model is not model:
        entry = Transcription(model, structure)
        _CACHE[key] = entry
        while len(_CACHE) > CACHE_SIZE:
            del _CACHE[next(iter(_CACHE))]
    return entry
