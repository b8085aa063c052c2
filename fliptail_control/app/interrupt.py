"""Ctrl-C that no library can swallow.

Python's own SIGINT handler raises KeyboardInterrupt in whatever Python code runs next. When that is a finalizer
(``__del__``, a weakref callback: "Exception ignored in ..."), or a C extension's module initialisation that turns
the error into an ImportError or clears it, the interruption is lost: a fresh-clone CI run sent SIGINT to ``fliptail
up`` 0.78 s after its start (its modules importing) and the run went on to its full duration and exit 0. The handler
here raises KeyboardInterrupt as Python's does and also remembers the signal, so that the command line's checkpoints
(:func:`check`: after its imports, before ``up`` starts a node, every turn of ``up``'s supervising loop) stop it all the
same, and an error that follows a Ctrl-C is reported as the interruption it is.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

#: the exit statuses of a stopped run: Ctrl-C (SIGINT), SIGTERM
STOPPED = (130, 143)
#: whether a SIGINT came since the handler was installed; whether a SIGTERM came since :func:`take_sigterm`
_seen = {"sigint": False, "sigterm": False}
#: how deep in :func:`deferred` the main thread is, and whether a stop came there
_defer = {"depth": 0, "pending": False}


def stop() -> None:
    """Raise KeyboardInterrupt (a stop signal came), or, inside :func:`deferred`, when it ends."""
    if _defer["depth"]:
        _defer["pending"] = True
        return
    raise KeyboardInterrupt


def on_sigint(_signum: int, _frame: FrameType | None) -> None:
    """The SIGINT handler: remember it, and raise KeyboardInterrupt as Python's own handler does (:func:`stop`)."""
    _seen["sigint"] = True
    stop()


def on_sigterm(_signum: int, _frame: FrameType | None) -> None:
    """The SIGTERM handler of a command that takes it (``fliptail up``): remembered, and a stop as Ctrl-C's."""
    _seen["sigterm"] = True
    stop()


def take_sigterm() -> Callable[[int, FrameType | None], Any] | int | None:
    """SIGTERM stops the command from now on as Ctrl-C does (:func:`on_sigterm`; :func:`terminated` says which came);
    returns the handler it replaced, for the caller to put back."""
    _seen["sigterm"] = False
    return signal.signal(signal.SIGTERM, on_sigterm)


def terminated() -> bool:
    """Whether a SIGTERM came since :func:`take_sigterm`."""
    return _seen["sigterm"]


@contextmanager
def deferred() -> Iterator[None]:
    """A stretch a stop must not cut in two (a child started and recorded): a stop that comes inside it raises
    KeyboardInterrupt when it ends. Blocking the signals in the main thread does not do it: a process's signal goes
    to any thread that does not block it (DDS's own), and Python then runs the handler in the main thread at once."""
    _defer["depth"] += 1
    try:
        yield
    finally:
        _defer["depth"] -= 1
        if not _defer["depth"] and _defer["pending"]:
            _defer["pending"] = False
            raise KeyboardInterrupt


def install() -> None:
    """Take SIGINT where Python's own handler has it (not where the parent left it ignored, as for a background job)."""
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, on_sigint)


def take() -> None:
    """Take SIGINT whatever the parent left (``fliptail up``: Ctrl-C must stop the children in order)."""
    signal.signal(signal.SIGINT, on_sigint)


def interrupted() -> bool:
    """Whether a SIGINT came (its KeyboardInterrupt may have been swallowed)."""
    return _seen["sigint"]


def check() -> None:
    """Raise KeyboardInterrupt when a SIGINT came whose KeyboardInterrupt did not stop the command."""
    if _seen["sigint"]:
        raise KeyboardInterrupt


def leave_stopped(code: int) -> None:
    """End a process whose run was stopped (Ctrl-C, SIGTERM: ``code`` 130 or 143) at once, once its teardown is done
    and its output written: the children are stopped, the run's files removed and the context shut down, so all that
    is left is the interpreter's finalization, where the DDS participant's own destruction can block (a CI run of
    ``test_ctrl_c_at_any_moment_is_clean`` printed "interrupted; stopping every node" and then neither ended nor hit
    the teardown's deadline in 60 s). Other statuses return to the caller. It lives here, with no import of its own:
    where a Ctrl-C cut ``fliptail up``'s imports short, importing them again for it fails (numba, half imported:
    "partially initialized module 'numba.core.types' has no attribute 'misc'", a traceback and exit 1)."""
    if code in STOPPED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
