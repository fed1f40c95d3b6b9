"""The braking-consistent velocity bound (numba): one formula for numpy callers and kernels.

A rate-limited axis ``d`` (m) from a limit, commanded at ``u`` for one tick of ``dt`` (s) and
then braking at the deceleration ``a`` (m/s^2), stops before the limit when
``u dt + u^2 / (2 a) <= d``. The largest such ``u`` is

.. math::  \\beta(d) = \\mathrm{sign}(d)\\big(\\sqrt{a^2 dt^2 + 2 a |d|} - a\\,dt\\big),

mirrored for ``d < 0`` (beyond the limit the bound is negative: head back). :func:`braking` is
the scalar kernel (compiled callers use it directly); :func:`braking_into` applies it to
arrays for the numpy wrapper ``planner.control.braking_velocity``.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["braking", "braking_into"]


@njit(cache=True)
def braking(d, a, dt):  # pragma: no cover - compiled
    """``beta(d)`` for one distance ``d`` (m, ``+-inf`` allowed), deceleration ``a`` (m/s^2)
    and period ``dt`` (s), m/s."""
    if d == math.inf:
        return math.inf
    if d == -math.inf:
        return -math.inf
    adt = a * dt
    v = math.sqrt(adt * adt + 2.0 * a * abs(d)) - adt
    return v if d >= 0 else -v


@njit(cache=True)
def braking_into(d, a, dt, out):  # pragma: no cover - compiled
    """``out[k] = braking(d[k], a[k], dt)`` over flat arrays of one length."""
    for k in range(d.shape[0]):
        out[k] = braking(d[k], a[k], dt)
