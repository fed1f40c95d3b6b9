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

The other way round, a ``SIGINT`` that lands while a finaliser or a weakref callback runs (a
CasADi or Dask object collected mid-run) raises there, and Python reports and swallows it: the
command would run on as if Ctrl-C had not been pressed. While the command runs, the hook hands
such an interrupt back: a timer thread sends ``SIGINT`` to the main thread again 10 ms later, and
the handler raises it in the command's own code.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

__all__ = ["interrupt_handling"]

_seen = threading.Event()
_running = threading.Event()

#: Delay (s) before a swallowed interrupt is raised again in the command.
_REDELIVERY_DELAY_S = 0.01


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    _seen.set()
    raise KeyboardInterrupt


def _signal_main_thread() -> None:
    """Send ``SIGINT`` to the main thread itself (it wakes a blocking call there), if the
    command still runs."""
    main = threading.main_thread().ident
    if main is not None and _running.is_set():
        signal.pthread_kill(main, signal.SIGINT)


def _quiet_after_interrupt(report: Any) -> None:
    if report.exc_type is not None and issubclass(report.exc_type, KeyboardInterrupt):
        if _running.is_set():  # swallowed in a callback: deliver it to the command again,
            # a moment later from another thread, so that the handler runs in the command's
            # code, not in this hook
            threading.Timer(_REDELIVERY_DELAY_S, _signal_main_thread).start()
        return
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
    _running.set()
    try:
        yield
    finally:
        _running.clear()
        signal.signal(signal.SIGINT, previous_handler)
        if not _seen.is_set():
            sys.unraisablehook = previous_hook
