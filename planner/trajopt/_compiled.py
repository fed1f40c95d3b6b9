"""Optional compilation of CasADi Functions to C with the system compiler, cached on disk.

CasADi's SX virtual machine runs about 4-5 ns per instruction; the same Function compiled to C
runs 5-13 times faster. When a C compiler is found (``$CC``, ``cc``, ``gcc`` or
``clang``), :func:`compiled` generates the C source of each Function, compiles the missing ones
in parallel into a cache directory (``$SCREWPLAN_CACHE``, else ``$XDG_CACHE_HOME/screwplan`` or
``~/.cache/screwplan``; the file name is a hash of the source, the flags and the CasADi
version, so a library is built once per machine) and loads them with ``casadi.external``.
Without a compiler, or when anything fails, it returns ``None`` and the caller keeps the
interpreted Functions: the results agree to rounding either way.

The planner's knot Functions take the design's geometry as an input
(:mod:`planner.trajopt.knot_kinematics`), so their C source, hence the cached library, is the
same for every design of a model class: a compilation runs once per model class and machine (and
CasADi version). When one does run, a one-time notice goes to the ``"screwplan"`` logger at
WARNING level (so it reaches stderr without any logging set up), with the expected duration.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import casadi as ca

__all__ = ["compiled", "compiler"]

#: Flags of every compilation (part of the cache key).
FLAGS = ("-shared", "-fPIC")
#: Functions up to this many SX instructions are compiled with ``-O1``, larger ones with
#: ``-O0``: gcc's time grows much faster than the size at ``-O1`` (measured: 8 s for the
#: 4.8e4-instruction Tsai-Tahmasebi knot Hessian, 60 s for the 8.9e4 Gough-Stewart one, 2.7 s
#: at ``-O0``, which still runs about six times faster than the interpreter).
OPTIMISE_UP_TO = 60_000
#: Seconds allowed for compiling one batch of Functions.
TIMEOUT = 300.0
#: Rough compile time per SX instruction at ``-O1`` and ``-O0`` (s; measured on the 2-core
#: development machine, for the notice only).
SECONDS_PER_INSTRUCTION = {"-O1": 1.7e-4, "-O0": 3.0e-5}

_LOG = logging.getLogger("screwplan")


def compiler() -> str | None:
    """Path of the C compiler to use, or ``None`` when there is none."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name:
            path = shutil.which(name)
            if path:
                return path
    return None


def _cache_dir() -> Path | None:
    env = os.environ.get("SCREWPLAN_CACHE")
    xdg = os.environ.get("XDG_CACHE_HOME")
    candidates = [Path(env)] if env else []
    candidates.append(Path(xdg) / "screwplan" if xdg else Path.home() / ".cache" / "screwplan")
    candidates.append(Path(tempfile.gettempdir()) / f"screwplan-{os.getuid()}")
    for path in candidates:
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(path, os.W_OK):
            return path
    return None


def _source(fn: ca.Function) -> str:
    cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
    cg.add(fn)
    return cg.dump()


def _notice(label: str, sizes: list[tuple[str, int]]) -> None:
    """Log that a compilation starts, with its expected duration (the jobs run in parallel)."""
    seconds = [SECONDS_PER_INSTRUCTION[flag] * n for flag, n in sizes]
    cores = max(os.cpu_count() or 1, 1)
    # Other work on the machine slows the compiler down in proportion.
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        load = 0.0
    busy = max(1.0, (load + len(sizes)) / cores)
    estimate = max(max(seconds), sum(seconds) / cores) * busy
    what = f" for {label}" if label else ""
    _LOG.warning(
        "compiling the planner's derivatives%s (one time, ~%.0f s; cached for every later "
        "design of this model)",
        what,
        max(estimate, 1.0),
    )


def compiled(functions: Sequence[ca.Function], label: str = "") -> list[ca.Function] | None:
    """``functions`` compiled to C and loaded (same signatures), or ``None`` if not possible.

    ``label`` (e.g. the model class) names what is compiled in the one-time notice.
    """
    cc = compiler()
    where = _cache_dir()
    if cc is None or where is None:
        return None
    targets, jobs = [], []
    sizes: list[tuple[str, int]] = []
    try:
        for fn in functions:
            src = _source(fn)
            flags = ("-O1" if fn.n_instructions() <= OPTIMISE_UP_TO else "-O0", *FLAGS)
            key = hashlib.sha256(
                "\n".join([ca.CasadiMeta.version(), " ".join(flags), src]).encode()
            ).hexdigest()[:24]
            lib = where / f"{fn.name()}_{key}.so"
            targets.append((fn.name(), lib))
            if lib.exists():
                continue
            sizes.append((flags[0], int(fn.n_instructions())))
            jobs.append((flags, lib, src))
        if jobs:
            _notice(label, sizes)
        running = []
        for flags, lib, src in jobs:
            tmp = where / f"{lib.stem}.{os.getpid()}"
            Path(f"{tmp}.c").write_text(src)
            cmd = [cc, *flags, "-o", f"{tmp}.so", f"{tmp}.c"]
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            running.append((proc, tmp, lib))
        ok = True
        for proc, tmp, lib in running:
            try:
                ok = proc.wait(timeout=TIMEOUT) == 0 and ok
            except subprocess.TimeoutExpired:
                proc.kill()
                ok = False
            if ok:
                os.replace(f"{tmp}.so", lib)
            Path(f"{tmp}.c").unlink(missing_ok=True)
            Path(f"{tmp}.so").unlink(missing_ok=True)
        if not ok:
            return None
        return [ca.external(name, str(lib)) for name, lib in targets]
    except (OSError, RuntimeError):
        return None
