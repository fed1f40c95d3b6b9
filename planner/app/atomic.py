"""Atomic outputs: a command's files are written to a staging folder and moved into place at once.

:class:`OutputSet` is what ``screwplan plan``, ``track``, ``analyze`` and ``bench`` write through::

    with OutputSet(out) as files:           # creates out/.screwplan-XXXX/ (fails early: exit 2)
        trajectory.to_csv(files.path("trajectory.csv"), ...)
        ...
    # on a normal exit every staged file replaces its namesake in ``out`` (os.replace each)

* Each file is written under its final name in a staging folder inside the output folder (same
  file system, so the moves are renames), flushed to disk, then renamed over the old file: a
  reader never sees a truncated file.
* The moves of one set run with ``SIGINT``, ``SIGTERM`` and ``SIGHUP`` blocked, so Ctrl-C during
  them takes effect once the set is complete: an interrupted run leaves either the old complete
  outputs or the new complete ones (only ``SIGKILL`` or a power loss in the few renames of the
  commit can leave a mix).
* On an error or an interrupt before the commit the staging folder is removed and the old
  outputs stay as they were. Errors of the file system (unwritable folder, full disk) become
  :class:`OutputError`, which ``screwplan`` reports in one line with exit code 2.
"""

from __future__ import annotations

import errno
import os
import shutil
import signal
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType

from ._cli_common import BadInputError

__all__ = ["OutputError", "OutputSet", "deferred_signals", "describe_os_error"]

_STAGING_PREFIX = ".screwplan-staging-"
_DEFERRED = tuple(
    s
    for s in (signal.SIGINT, getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None))
    if s is not None
)


class OutputError(BadInputError):
    """The outputs cannot be written (unwritable folder, full disk); exit code 2."""


def describe_os_error(exc: OSError) -> str:
    """One line for an ``OSError`` of the file system: the file and the reason."""
    reason = exc.strerror or str(exc)
    if exc.errno == errno.ENOSPC:
        reason = "no space left on the device"
    where = f"{exc.filename}: " if exc.filename else ""
    return f"{where}{reason}"


@contextmanager
def deferred_signals() -> Iterator[None]:
    """Block ``SIGINT``/``SIGTERM``/``SIGHUP`` in the body; one that arrived is delivered after.

    Outside the main thread (or where ``pthread_sigmask`` is missing) the body simply runs.
    """
    mask = getattr(signal, "pthread_sigmask", None)
    if mask is None:  # pragma: no cover - not POSIX
        yield
        return
    old = mask(signal.SIG_BLOCK, _DEFERRED)
    try:
        yield
    finally:
        mask(signal.SIG_SETMASK, old)


class OutputSet:
    """Files of one command, staged in ``folder`` and moved into place together on success.

    Parameters
    ----------
    folder
        The output folder (it must exist; see :func:`planner.app._cli_common.output_dir`).

    Raises
    ------
    OutputError
        On entry when the folder is not writable; on a write or the commit when the file system
        fails (e.g. full disk), after removing the staged files.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self._root: Path | None = None

    @property
    def root(self) -> Path:
        """The staging folder (inside the output folder) while the ``with`` block runs."""
        if self._root is None:
            raise RuntimeError("OutputSet.root outside its with block")
        return self._root

    def __enter__(self) -> OutputSet:
        try:
            self._root = Path(tempfile.mkdtemp(prefix=_STAGING_PREFIX, dir=self.folder))
        except OSError as exc:
            raise OutputError(
                f"-o {self.folder}: cannot write the outputs there ({describe_os_error(exc)})"
            ) from None
        return self

    def path(self, name: str | Path) -> Path:
        """The staged path of the output ``name`` (relative to the folder; parents created)."""
        rel = Path(name)
        if rel.is_absolute() or ".." in rel.parts:
            raise ValueError(f"output name {name!s} must stay inside the output folder")
        target = self.root / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        return target

    def final(self, staged: Path) -> Path:
        """Where the staged file ``staged`` ends up."""
        return self.folder / Path(staged).relative_to(self.root)

    def staged_files(self) -> list[Path]:
        """The staged files, relative to the folder, sorted."""
        return sorted(p.relative_to(self.root) for p in self.root.rglob("*") if p.is_file())

    def commit(self) -> list[Path]:
        """Flush every staged file and rename it over its final path (signals deferred)."""
        files = self.staged_files()
        for rel in files:
            with open(self.root / rel, "rb") as fh:
                os.fsync(fh.fileno())
        with deferred_signals():
            for rel in files:
                dest = self.folder / rel
                dest.parent.mkdir(parents=True, exist_ok=True)
                os.replace(self.root / rel, dest)
        return [self.folder / rel for rel in files]

    def discard(self) -> None:
        """Remove the staging folder (and whatever is left in it)."""
        if self._root is not None:
            shutil.rmtree(self._root, ignore_errors=True)
            self._root = None

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if exc_type is None:
                try:
                    self.commit()
                except OSError as err:
                    raise OutputError(
                        f"cannot write the outputs to {self.folder} ({describe_os_error(err)}); "
                        "the previous outputs are unchanged"
                    ) from None
            elif isinstance(exc, OSError):
                raise OutputError(
                    f"cannot write the outputs to {self.folder} ({describe_os_error(exc)}); "
                    "the previous outputs are unchanged"
                ) from None
        finally:
            self.discard()


@contextmanager
def deferred_interrupt() -> Iterator[None]:
    """Hold back Ctrl-C (``SIGINT``) in the body and raise :class:`KeyboardInterrupt` after it.

    For a start-up that must not be cut in half (a Dask cluster: an interrupt while it starts
    leaves half-built objects whose ``atexit`` hooks fail with a traceback). Unlike
    :func:`deferred_signals` this installs a Python handler instead of blocking the signal, so
    child processes started in the body do not inherit a blocked mask. Outside the main thread
    the body simply runs.
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        if not callable(previous):  # SIG_IGN / SIG_DFL / None: Python's default behaviour
            raise KeyboardInterrupt
        previous(signal.SIGINT, None)  # the handler in place decides: it raises, or records
