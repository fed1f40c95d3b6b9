"""C code of a model's kinematics from CasADi's code generator (:func:`export_c`).

For a model at the pose ``(p, R)`` the generated functions compute

==============================  =================================================================
C function                      outputs
==============================  =================================================================
``<prefix>_ik``                 ``q`` (``n_motors``): the inverse kinematics, motor units (m)
``<prefix>_jacobians``          ``Jx`` (``n x 6``), ``Jq`` (``n x n_motors``) of
                                ``J_x xdot = J_q qdot``, ``xdot = [omega; v_P]``
``<prefix>_margins``            ``m`` (``n_limbs + 1``): the inverse margins, then the forward one
``<prefix>_margin_gradients``   ``G`` (``(n_limbs + 1) x 6``): ``dm/dt = G xdot`` along left
                                increments ``(exp(t [omega]x) R, p + t v_P)``
==============================  =================================================================

Every function takes two inputs, ``p`` (3 doubles, m) and ``R`` (9 doubles, the rotation matrix
**column-major**: ``R[0..2]`` is the platform's ``u`` axis in the base frame), and writes dense
column-major outputs, in CasADi's calling convention::

    int <prefix>_ik(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w,
                    int mem);
    int <prefix>_ik_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw,
                         casadi_int* sz_w);

``export_c`` writes ``<prefix>.c``, ``<prefix>.h`` and an example ``main.c`` that reads poses from
stdin (12 numbers a line: ``px py pz`` and ``R`` row by row) and prints every output with 17
significant digits. Build it with ``cc -O2 -o kin main.c <prefix>.c -lm``. The generated code is
plain C99 with no dependency; the unreachable-pose checks of the Python model are not in it
(an unreachable Tsai-Tahmasebi pose gives NaN, see :meth:`LimbReach.reach_arguments`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca

from ..errors import InvalidInputError
from ..pose import Pose, hat
from ._main_c import main_c

__all__ = ["CExport", "export_c", "kinematics_functions"]

_PREFIXES = {
    "TsaiTahmasebi": "tsai_tahmasebi",
    "GoughStewart": "gough_stewart",
    "ThreeRPS": "three_rps",
}


@dataclass(frozen=True)
class CExport:
    """What :func:`export_c` wrote: the ``source``, ``header`` and ``main`` files, the C
    ``functions`` (names) and the output sizes ``n_motors``, ``n_limbs``."""

    source: Path
    header: Path
    main: Path
    functions: tuple[str, ...]
    n_motors: int
    n_limbs: int


def kinematics_functions(model: Any, prefix: str) -> list[ca.Function]:
    """The four CasADi ``SX`` Functions of the module docstring, named ``<prefix>_...``.

    The model's own kinematics are evaluated on symbolic poses (every shipped model accepts
    CasADi poses). For the Tsai-Tahmasebi robot the margins and gradients are its
    :meth:`~screwkin.manipulators.tsai_tahmasebi.model.TsaiTahmasebi.margin_functions`; for the
    others the gradient is the Jacobian of the margins at ``(p + v, (I + [omega]x) R)`` with
    respect to ``xi = [omega; v]`` at 0, the first-order term of the left increment.
    """
    from ..manipulators.tsai_tahmasebi.model import TsaiTahmasebi  # numba: not at import time

    p = ca.SX.sym("p", 3)
    R = ca.SX.sym("R", 3, 3)
    pose = Pose(p, R)
    q = model.inverse_kinematics(pose)
    Jx, Jq = model.jacobians(pose)
    if isinstance(model, TsaiTahmasebi):
        mf = model.margin_functions()
        m, G = mf.margins(p, R), mf.gradients(p, R)
    else:
        xi = ca.SX.sym("xi", 6)
        moved = Pose(p + xi[3:6], R + ca.mtimes(hat(xi[0:3]), R))
        inv = ca.vertcat(model.inverse_margins(moved))
        mm = ca.vertcat(inv, model.forward_margin(moved))
        m = ca.substitute(mm, xi, ca.DM.zeros(6))
        G = ca.substitute(ca.jacobian(mm, xi), xi, ca.DM.zeros(6))
    sx = lambda e: ca.densify(ca.SX(e))  # noqa: E731 - dense outputs (Jq = I is sparse)
    return [
        ca.Function(f"{prefix}_ik", [p, R], [sx(q)], ["p", "R"], ["q"]),
        ca.Function(f"{prefix}_jacobians", [p, R], [sx(Jx), sx(Jq)], ["p", "R"], ["Jx", "Jq"]),
        ca.Function(f"{prefix}_margins", [p, R], [sx(m)], ["p", "R"], ["m"]),
        ca.Function(f"{prefix}_margin_gradients", [p, R], [sx(G)], ["p", "R"], ["G"]),
    ]


def export_c(model: Any, directory: str | Path, prefix: str | None = None) -> CExport:
    """Write C source, header and an example ``main.c`` of ``model``'s kinematics.

    Parameters
    ----------
    model
        A shipped robot model (anything whose kinematics take CasADi poses).
    directory
        Output folder (created).
    prefix
        C identifier prefix and file stem; default from the model class (``tsai_tahmasebi``,
        ``gough_stewart``, ``three_rps``).

    Raises
    ------
    InvalidInputError
        For a prefix that is not a C identifier, or a folder that cannot be created.
    """
    name = type(model).__name__
    prefix = prefix or _PREFIXES.get(name) or re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", prefix):
        raise InvalidInputError("prefix", f"must be a C identifier, got {prefix!r}")
    out = Path(directory)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInputError("directory", f"{out}: cannot create it ({exc.strerror})") from None
    functions = kinematics_functions(model, prefix)
    cg = ca.CodeGenerator(f"{prefix}.c", {"with_header": True})
    for f in functions:
        cg.add(f)
    cg.generate(str(out) + "/")
    n_motors = int(functions[0].size1_out(0))
    n_limbs = int(functions[2].size1_out(0)) - 1
    main = out / "main.c"
    main.write_text(main_c(prefix, n_motors, n_limbs), encoding="utf-8")
    return CExport(
        source=out / f"{prefix}.c",
        header=out / f"{prefix}.h",
        main=main,
        functions=tuple(f.name() for f in functions),
        n_motors=n_motors,
        n_limbs=n_limbs,
    )
