"""How a command sees Ctrl-C: as :class:`KeyboardInterrupt`, and without the noise of the
half-built objects it leaves behind.

A ``SIGINT`` raises :class:`KeyboardInterrupt` wherever the main thread is, also inside the
constructor of a native library's wrapper (llvmlite's ``OutputString`` while numba compiles a
kernel, a CasADi function object). Such an object has no handle yet; when it is collected its
``__del__`` fails (``AttributeError: 'OutputString' object has no attribute '_ptr'``) and Python
prints that as "Exception ignored in ... Traceback ..." on stderr, after the command's own
one-line "interrupted" message. :func:`interrupt_handling` installs a ``SIGINT`` handler that
raises :class:`KeyboardInterrupt` as Python's default one does and records that it did; from then
on the errors of finalisers (:data:`sys.unraisablehook`) are dropped: they are the interrupted
objects' teardown, not news to the user. Before an interrupt every such report is printed as
usual.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

__all__ = ["interrupt_handling", "was_interrupted"]

_seen = threading.Event()


def was_interrupted() -> bool:
    """Whether a ``SIGINT`` reached a command run under :func:`interrupt_handling`."""
    return _seen.is_set()


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    _seen.set()
    raise KeyboardInterrupt


def _quiet_after_interrupt(report: Any) -> None:
    if _seen.is_set():
        return
    sys.__unraisablehook__(report)


@contextmanager
def interrupt_handling() -> Iterator[None]:
    """Run the body with the recording ``SIGINT`` handler and the finaliser-report filter.

    On exit the previous ``SIGINT`` handler is back; the filter stays in place once an interrupt
    was seen (the half-built objects are freed when the caller has handled the
    :class:`KeyboardInterrupt`, after this body), else the previous hook is back too. Outside the
    main thread the body simply runs.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _seen.clear()
    previous_handler = signal.signal(signal.SIGINT, _raise_interrupt)
    previous_hook = sys.unraisablehook
    sys.unraisablehook = _quiet_after_interrupt
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous_handler)
        if not _seen.is_set():
            sys.unraisablehook = previous_hook
