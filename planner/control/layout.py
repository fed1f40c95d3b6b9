"""The named memory layout of one controller tick: float buffer, integer layout, packed state.

A tick touches only preallocated memory, passed to the compiled kernels
(:mod:`planner.control._kernel`) as three flat arrays, because every array argument of a
compiled call costs ~70 ns to unbox:

* ``fb`` (float64): the controller's constants, the state carried between ticks and the work
  of one tick, one *segment* per name of :class:`F`;
* the QP data ``DenseQP.data`` (float64): the parts of :class:`Q`, at
  :attr:`planner.control.qp.DenseQP.offsets`;
* ``ci`` (int64): the header fields :class:`H` (sizes of the row kinds), then where every
  segment of ``fb`` starts (``len(F) + 1`` entries), where every part of the QP data starts
  (``len(Q) + 1``), where every integer table :class:`I` starts (``len(I) + 1``, positions in
  ``ci``), then the tables.

The kernels read a segment as ``fseg(fb, ci, F.X)``, a QP part as ``qseg(qd, ci, Q.A)`` and a
table as ``iseg(ci, I.DISK_AXES)``; Python code reads them through :class:`TickLayout`. The
model's packed kinematic state ``kin`` has its own layout, :class:`KinLayout` (one home for its
offsets, used by the packing code and by the kernels through :func:`kin_views`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

__all__ = ["CI_F", "CI_I", "CI_Q", "F", "H", "I", "KinLayout", "Q", "S", "TickLayout"]


class F(IntEnum):
    """Segments of the float buffer ``fb``: constants, state, work of one tick."""

    # constants (set at construction)
    VELOCITY = 0  # (n,) order-1 box bound, m/s (inf: none)
    ADT = 1  # (n,) order-2 box bound times dt, m/s (inf: none)
    BRAKE = 2  # (n,) braking deceleration per axis, m/s^2
    LOWER = 3  # (n,) damper travel, m (+-inf: none)
    UPPER = 4  # (n,)
    K = 5  # (6,) pose-error gains, 1/s
    W = 6  # (6,) twist weights
    M_MIN = 7  # (nb,) margin bounds of the cost's log-barrier reward
    TWIST_C = 8  # (nt, 6) constant twist-row coefficients
    TWIST_LO = 9  # (nt,) constant twist-row bounds
    TWIST_HI = 10  # (nt,)
    TWIST_MMIN = 11  # (nt,) margin bound of a barrier row
    A_CONST = 12  # (m, n) constant part of the rows
    POLY_SPEED = 13  # (np,) order-1 bound of a constant row (inf: none)
    POLY_ACC = 14  # (np,) order-2 bound times dt
    LIN_B = 15  # (ne,) linear-damper offsets, m
    LIN_A = 16  # (ne,) linear-damper decelerations, m/s^2
    DISK_C = 17  # (nd, 2) radial-damper centres, m
    DISK_R = 18  # (nd,) radii, m
    DISK_A = 19  # (nd,) decelerations, m/s^2
    SCALARS = 20  # (len(S),)
    # state carried between ticks
    U_PREV = 21  # (n,) last command
    V_EST = 22  # (n,) lag model's motor velocity
    Q_REF = 23  # (n,) posture reference
    # work of one tick (what the step report exposes)
    X = 24  # (n,) rest position
    SRC = 25  # (3, 2, n) box candidates [order 1, order 2, damper] x [lower, upper]
    POLY_SRC = 26  # (2, 2, np) constant-row candidates [order 1, order 2] x [lower, upper]
    ERR = 27  # (6,) pose error
    XD = 28  # (6,) desired twist
    MARGINS = 29  # (nb,) margins at the measured pose
    M = 30  # (6, n) twist map
    TRUE_L = 31  # (m,) row bounds before the back-off
    TRUE_U = 32  # (m,)
    XS = 33  # (n,) committed command
    TWIST = 34  # (6,) its twist
    RESIDUAL = 35  # (6,) task residual
    LU = 36  # (48,) LU factors of J_x (36), right side (6), solution (6)
    # state carried between ticks (after the work segments: the report copies stay as they are)
    CURV = 37  # (nt,) last tick's second-order margin change per twist row (<= 0 used), margin
    # work of one tick
    CLOSE = 38  # (nt,) closure a barrier row allows this tick (margin units; < 0: must grow)
    # stop-point rows (one per barrier row, :mod:`planner.control.margin_guard`)
    STOP_CURV = 39  # (ns,) state: last accepted command's second-order stop-margin change
    STOP_LIN = 40  # (ns,) work: constant of the linear stop excess, e(u) ~ STOP_LIN + a . u
    STOP_GOAL = 41  # (ns,) work: stop excess the acceptance asks for (-inf: not checked)
    STOP_SCREEN = 42  # (n + 2,) state: last predicted stop excess, gradient bound, stop point


class S(IntEnum):
    """Entries of the ``SCALARS`` segment."""

    GAMMA = 0
    DT = 1
    W_POST = 2
    K_POST = 3
    W_DAMP = 4
    W_MARGIN = 5
    BACKOFF = 6
    LAG = 7
    LAG_ALPHA = 8
    TOLERANCE = 9
    ADAPTIVE = 10  # 1: adaptive barrier closure, 0: the fixed fraction GAMMA
    BARRIER_BRAKE = 11  # fraction of the margin deceleration the adaptive barrier uses
    CLOSURE_CAP = 12  # largest fraction of the excess the adaptive barrier closes per tick


class H(IntEnum):
    """Header fields of ``ci``: sizes and where each row kind starts among the rows."""

    N = 0  # motor axes
    NB = 1  # margins in the packed state (n_limbs + 1)
    M = 2  # general rows
    NT = 3  # twist rows (barriers, constant twist rows): rows [0, NT)
    POLY0 = 4  # constant tier-1 rows: [POLY0, LIN0)
    LIN0 = 5  # linear dampers: [LIN0, DISK0)
    DISK0 = 6  # radial dampers: [DISK0, STOP0)
    STOP0 = 7  # stop-point rows of the margin barriers: [STOP0, M)


class Q(IntEnum):
    """Parts of the QP data (:attr:`planner.control.qp.DenseQP.data`)."""

    P = 0
    QV = 1
    LB = 2
    UB = 3
    A = 4
    L = 5
    U = 6


class I(IntEnum):  # noqa: E742 - the integer tables, named like F, H, Q
    """Integer tables stored in ``ci``."""

    TWIST_SRC = 0  # (nt,) margin index of a barrier row, -1 for a constant twist row
    DISK_AXES = 1  # (nd, 2) the axis pair of a radial damper


#: Where the segment starts of ``fb``, the QP part starts and the table starts begin in ``ci``.
CI_F = len(H)
CI_Q = CI_F + len(F) + 1
CI_I = CI_Q + len(Q) + 1


@njit(cache=True, error_model="numpy")
def fseg(fb, ci, k):  # pragma: no cover - compiled
    """Segment ``k`` (:class:`F`) of ``fb`` (a view)."""
    return fb[ci[CI_F + k] : ci[CI_F + k + 1]]


@njit(cache=True, error_model="numpy")
def qseg(qd, ci, k):  # pragma: no cover - compiled
    """Part ``k`` (:class:`Q`) of the QP data ``qd`` (a view)."""
    return qd[ci[CI_Q + k] : ci[CI_Q + k + 1]]


@njit(cache=True, error_model="numpy")
def iseg(ci, k):  # pragma: no cover - compiled
    """Integer table ``k`` (:class:`I`) of ``ci`` (a view)."""
    return ci[ci[CI_I + k] : ci[CI_I + k + 1]]


@njit(cache=True, error_model="numpy")
def kin_views(kin, n, nb):  # pragma: no cover - compiled
    """``(J_x (6, 6), J_q (6, n), margins (nb,), G (nb, 6))`` views of the packed state (the
    layout of :class:`KinLayout`)."""
    o = n
    Jx = kin[o : o + 36].reshape(6, 6)
    o += 36
    Jq = kin[o : o + 6 * n].reshape(6, n)
    o += 6 * n
    margins = kin[o : o + nb]
    o += nb
    G = kin[o : o + 6 * nb].reshape(nb, 6)
    return Jx, Jq, margins, G


@dataclass(frozen=True)
class KinLayout:
    """The packed kinematic state ``[q (n); J_x (36); J_q (6 n); margins (nb); G (6 nb)]``.

    Matrices row-major; ``margins = [inverse_margins; forward_margin]``, ``G`` their gradients
    per unit twist. ``J_x`` is the square ``6 x 6`` velocity matrix and ``J_q`` its ``6 x n``
    right side, ``J_x xdot = J_q u``: for a lower-mobility robot the actuation rows followed by
    the constraint rows with zero right side (:meth:`ResolvedRateController._pack_state`).
    """

    n: int
    nb: int

    @property
    def size(self) -> int:
        """Length of the vector."""
        return self.n + 36 + 6 * self.n + 7 * self.nb

    def views(self, kin: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(J_x, J_q, margins, G)`` as writable views of ``kin``."""
        return kin_views(kin, self.n, self.nb)


@dataclass(frozen=True)
class TickLayout:
    """The float buffer ``fb`` and the integer layout ``ci`` of one controller.

    Build with :meth:`build` from the segment sizes, the header, the QP offsets and the integer
    tables; read segments with :meth:`view` (a view into :attr:`fb`).
    """

    fb: np.ndarray
    ci: np.ndarray
    starts: np.ndarray

    @classmethod
    def build(
        cls,
        sizes: Mapping[F, int],
        header: Mapping[H, int],
        qp_offsets: np.ndarray,
        tables: Mapping[I, np.ndarray],
    ) -> TickLayout:
        starts = np.concatenate([[0], np.cumsum([int(sizes[f]) for f in F])]).astype(np.int64)
        base = CI_I + len(I) + 1
        lengths = [int(np.asarray(tables[i]).size) for i in I]
        table_starts = base + np.concatenate([[0], np.cumsum(lengths)])
        ci = np.concatenate(
            [
                [int(header[h]) for h in H],
                starts,
                np.asarray(qp_offsets, dtype=np.int64),
                table_starts,
                *[np.asarray(tables[i], dtype=np.int64).reshape(-1) for i in I],
            ]
        ).astype(np.int64)
        return cls(np.zeros(int(starts[-1])), ci, starts)

    def view(self, seg: F) -> np.ndarray:
        """Segment ``seg`` of :attr:`fb` (flat view)."""
        return self.fb[self.starts[seg] : self.starts[seg + 1]]

    @property
    def work_start(self) -> int:
        """Where the work segments (from ``X`` on) start in :attr:`fb`."""
        return int(self.starts[F.X])

    def work_view(self, work: np.ndarray, seg: F) -> np.ndarray:
        """Segment ``seg`` (a work segment) of a copy ``work = fb[work_start:]``."""
        a = int(self.starts[seg]) - self.work_start
        return work[a : a + int(self.starts[seg + 1] - self.starts[seg])]
