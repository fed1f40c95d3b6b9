"""Trust-region Newton (Powell's dogleg) shared by the forward kinematics of the models.

Every model solves a square system ``r(x) = 0`` of six residuals (metres) in a scaled platform
twist ``x = [Lc dw; dv]`` (``R <- exp([dw]x) R``, ``p <- p + dv``), with the linear model
``r + J x``. One iteration:

1. the Newton step ``x_N = -J^-1 r`` (an LU of the square ``J``, never of ``J^T J``, so an
   ill-conditioned ``J`` is not squared), the gradient ``g = J^T r`` of ``|r|^2 / 2`` and the
   Cauchy point ``-(g.g / |J g|^2) g``;
2. the dogleg step of length at most ``delta`` (:func:`dogleg` / :func:`dogleg_batch`);
3. the step is kept when the actual decrease of ``|r|^2`` is a positive fraction of the predicted
   one, ``rho = ared / pred > ACCEPT``; ``delta`` doubles (at most ``delta_max``) after a very
   good step (``rho > EXPAND``) and shrinks to a quarter of the step after a poor
   (``rho < SHRINK``) or rejected one (:func:`next_radius`).

Near a regular assembly the full Newton step lies inside the region and is accepted, so the
convergence is quadratic however ill-conditioned ``J`` is; far away the steps are cut to the region
and bent towards steepest descent, which keeps the iterate from jumping to another assembly mode.
The iteration stalls when ``delta`` falls below ``delta_min`` (no assembly near the iterate, a
singular one, or a tolerance below the rounding level).

:func:`dogleg` is the compiled (numba) scalar-loop version for one problem, used by the models'
compiled kernels; :func:`dogleg_batch` and :func:`next_radius` are the numpy versions of the same
formulas, batched over a leading axis, used by the reference paths.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

from ..pose import exp_so3

__all__ = [
    "ACCEPT",
    "CONVERGED",
    "EXHAUSTED",
    "EXPAND",
    "ROUNDING",
    "SHRINK",
    "STALLED",
    "dogleg",
    "dogleg_batch",
    "failure_reason",
    "next_radius",
    "solve_batch",
]

#: Smallest ``rho = actual / predicted decrease of |r|^2`` for which a step is kept.
ACCEPT = 1e-4
#: ``rho`` above which the trust radius doubles.
EXPAND = 0.75
#: ``rho`` below which the trust radius shrinks to a quarter of the step.
SHRINK = 0.25
#: Relative rounding level of a residual in metres (a few ulps of the problem's length scale).
ROUNDING = 64 * np.finfo(float).eps


@njit(cache=True, error_model="numpy")
def dogleg(xn, newton_ok, g, gg, jgjg, delta, step):  # pragma: no cover - compiled
    """Powell's dogleg step of length at most ``delta`` into ``step``; returns its length.

    The Newton step ``xn`` when it is valid and inside the trust region; else the steepest-descent
    step to the boundary when the Cauchy point ``-(g.g / |J g|^2) g`` lies outside it; else the
    point where the segment from the Cauchy point to ``xn`` crosses the boundary (the Cauchy point
    itself when there is no Newton step). ``gg = g.g``, ``jgjg = |J g|^2``.
    """
    n = step.shape[0]
    nn = math.sqrt(np.sum(xn * xn)) if newton_ok else math.inf
    if nn <= delta:
        step[:] = xn
        return nn
    gn = math.sqrt(gg)
    tau = gg / jgjg if jgjg > 0.0 else math.inf
    if tau * gn >= delta:
        for a in range(n):
            step[a] = -delta * g[a] / gn
        return delta
    for a in range(n):
        step[a] = -tau * g[a]
    if not newton_ok:
        return tau * gn
    # |c + t (xn - c)| = delta for t in [0, 1]: a t^2 + 2 b t + (|c|^2 - delta^2) = 0
    a2 = 0.0
    b2 = 0.0
    c2 = 0.0
    for a in range(n):
        d = xn[a] - step[a]
        a2 += d * d
        b2 += step[a] * d
        c2 += step[a] * step[a]
    t = (-b2 + math.sqrt(max(b2 * b2 - a2 * (c2 - delta * delta), 0.0))) / a2
    for a in range(n):
        step[a] += t * (xn[a] - step[a])
    return delta


def dogleg_batch(
    xn: np.ndarray, newton_ok: np.ndarray, g: np.ndarray, Jg: np.ndarray, delta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`dogleg` for ``N`` problems at once: ``(step (N, n), length (N,))``.

    ``xn`` ``(N, n)`` Newton steps (ignored where ``newton_ok`` ``(N,)`` is false), ``g`` ``(N, n)``
    gradients ``J^T r``, ``Jg`` ``(N, m)`` products ``J g``, ``delta`` ``(N,)`` radii.
    """
    gg = np.einsum("ij,ij->i", g, g)
    jgjg = np.einsum("ij,ij->i", Jg, Jg)
    gn = np.sqrt(gg)
    nn = np.where(newton_ok, np.linalg.norm(np.where(newton_ok[:, None], xn, 0.0), axis=1), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(jgjg > 0, gg / np.where(jgjg > 0, jgjg, 1.0), np.inf)
        cauchy = -tau[:, None] * g
        to_edge = -(delta / np.where(gn > 0, gn, 1.0))[:, None] * g
        d = np.where(newton_ok[:, None], xn, 0.0) - cauchy
        a2 = np.einsum("ij,ij->i", d, d)
        b2 = np.einsum("ij,ij->i", cauchy, d)
        c2 = np.einsum("ij,ij->i", cauchy, cauchy)
        disc = np.sqrt(np.maximum(b2 * b2 - a2 * (c2 - delta * delta), 0.0))
        t = (-b2 + disc) / np.where(a2 > 0, a2, 1.0)
    bent = cauchy + t[:, None] * d
    inside = nn <= delta
    outside = ~inside & (tau * gn >= delta)
    cauchy_only = ~inside & ~outside & ~newton_ok
    step = np.where(
        inside[:, None],
        np.where(newton_ok[:, None], xn, 0.0),
        np.where(outside[:, None], to_edge, np.where(cauchy_only[:, None], cauchy, bent)),
    )
    length = np.where(inside, nn, np.where(outside, delta, np.where(cauchy_only, tau * gn, delta)))
    return step, length


def next_radius(
    accepted: np.ndarray,
    rho: np.ndarray,
    length: np.ndarray,
    delta: np.ndarray,
    delta_max: float | np.ndarray,
) -> np.ndarray:
    """Trust radii after a trial step (batched): doubled after a very good kept step, a quarter
    of the step after a poor or rejected one, else unchanged; never above ``delta_max`` (one
    radius or one per solve)."""
    grown = np.minimum(np.maximum(delta, 2.0 * length), delta_max)
    return np.where(
        accepted & (rho > EXPAND),
        grown,
        np.where(~accepted | (rho < SHRINK), 0.25 * length, delta),
    )


#: Outcomes of :func:`solve_batch` (and of the compiled kernels that follow it).
CONVERGED, EXHAUSTED, STALLED = 0, 1, 2


def _newton_steps(J: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``-J^-1 r`` per problem and whether it exists (finite, ``J`` not exactly singular)."""
    try:
        xn = -np.linalg.solve(J, r[..., None])[..., 0]
    except np.linalg.LinAlgError:
        xn = np.zeros_like(r)
        for k in range(len(r)):
            try:
                xn[k] = -np.linalg.solve(J[k], r[k])
            except np.linalg.LinAlgError:
                xn[k] = np.nan
    return xn, np.all(np.isfinite(xn), axis=1)


def solve_batch(
    evaluate: Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    position: np.ndarray,
    rotation: np.ndarray,
    length: float,
    tolerance: float,
    max_iterations: int,
    scale: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Trust-region Newton (module docstring) for ``N`` problems, one trial step an iteration.

    Parameters
    ----------
    evaluate
        ``(p (n, 3), R (n, 3, 3), rows (n,)) -> (r (n, 6), J (n, 6, 6))``: residuals (metres)
        and their Jacobian w.r.t. the scaled twist ``[length dw; dv]`` of the problems ``rows``.
    position, rotation
        Starting poses ``(N, 3)``, ``(N, 3, 3)`` (copied).
    length
        ``Lc``, metres: the scale of the angular part of the step and the first trust radius.
    tolerance
        Convergence threshold on ``max |r|``, metres.
    max_iterations
        Trial steps allowed per problem (a rejected trial counts).
    scale
        ``(N,)`` length scale of each problem, metres: ``delta <= 4 scale``, and the iteration
        stalls when ``delta < 1e-15 scale``.

    Returns
    -------
    position, rotation, residual, iterations, status
        Final iterates, ``max |r|`` there, trial steps used and the outcome per problem
        (:data:`CONVERGED`, :data:`EXHAUSTED` or :data:`STALLED`).
    """
    p = np.array(position, dtype=float, copy=True)
    R = np.array(rotation, dtype=float, copy=True)
    n = p.shape[0]
    r, J = evaluate(p, R, np.arange(n))
    err = np.abs(r).max(axis=1)
    cost = np.einsum("ij,ij->i", r, r)
    delta = np.full(n, float(length))
    delta_max, delta_min = 4.0 * scale, 1e-15 * scale
    iterations = np.zeros(n, dtype=int)
    status = np.where(err <= tolerance, CONVERGED, EXHAUSTED)
    for _ in range(max_iterations):
        idx = np.flatnonzero(status == EXHAUSTED)
        idx = idx[iterations[idx] < max_iterations]
        if idx.size == 0:
            break
        Ji, ri = J[idx], r[idx]
        g = np.einsum("kia,ki->ka", Ji, ri)
        flat = np.einsum("ka,ka->k", g, g) == 0.0
        xn, newton_ok = _newton_steps(Ji, ri)
        step, size = dogleg_batch(xn, newton_ok, g, np.einsum("kia,ka->ki", Ji, g), delta[idx])
        model = ri + np.einsum("kia,ka->ki", Ji, step)
        pred = cost[idx] - np.einsum("ki,ki->k", model, model)
        p_new = p[idx] + step[:, 3:]
        R_new = exp_so3(step[:, :3] / length) @ R[idx]
        r_new, J_new = evaluate(p_new, R_new, idx)
        cost_new = np.einsum("ki,ki->k", r_new, r_new)
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = (cost[idx] - cost_new) / pred
        ok = np.isfinite(cost_new) & (pred > 0) & (cost_new < cost[idx]) & (rho > ACCEPT)
        keep = idx[ok]
        p[keep], R[keep], r[keep], J[keep] = p_new[ok], R_new[ok], r_new[ok], J_new[ok]
        cost[keep] = cost_new[ok]
        err[keep] = np.abs(r_new[ok]).max(axis=1)
        delta[idx] = next_radius(ok, rho, size, delta[idx], delta_max[idx])
        iterations[idx] += 1
        status[idx[flat]] = STALLED
        status[idx[(delta[idx] < delta_min[idx]) & ~ok]] = STALLED
        status[keep[err[keep] <= tolerance]] = CONVERGED
    return p, R, err, iterations, status


def failure_reason(
    status: int, residual: float, scale: float, tolerance: float, at: str, hint: str
) -> str:
    """The message of a forward kinematics that did not converge.

    ``status`` :data:`STALLED` at a residual within the rounding level ``ROUNDING * scale``
    (metres) says the tolerance cannot be met and which one can; otherwise stalled or out of
    iterations, with ``at`` (e.g. ``" for problem 3 of the batch"``) and ``hint`` (what to try).
    """
    floor = ROUNDING * scale
    if status == STALLED and residual <= floor:
        return (
            f"forward kinematics reached the rounding level{at} (residual {residual:.3g} m) "
            f"without meeting tolerance {tolerance:g} m; use a tolerance above {floor:.1g} m"
        )
    if status == STALLED:
        return (
            f"forward kinematics stalled{at}: no step from here reduces the closure error (no "
            f"assembly near the guess, or a singular one); {hint}"
        )
    return (
        f"forward kinematics did not converge{at}; the motor positions may admit no assembly, "
        f"or the guess is too far from one: {hint}"
    )
