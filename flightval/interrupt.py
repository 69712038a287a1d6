"""Ctrl-C as users of MIP solvers expect it: the first stops the current solve, the second ends at once.

The command line runs each command inside :func:`handling`. There, the first
SIGINT only sets a flag, which the long loops read: HiGHS's callbacks stop the
solve they are in (:mod:`flightval.solve`), the heuristic and the search stop
between solves (a :class:`flightval.budget.Budget` is exhausted once the flag
is set), a replay stops between samples (:mod:`flightval.validate`), and a
stage never starts its next formulation or replay. The stage then writes what
is finished, marks its run folder interrupted (:mod:`flightval.runfolder`,
"Interrupted runs"), and the command prints one line and exits with
:data:`EXIT_STATUS`.

The same handler gives SIGINT back its default action, so a second Ctrl-C
ends the process at once, wherever it is (inside a solver that calls nothing
back, too), with no traceback; a shell reports it as 130 as well. Every file
is written atomically and each completion mark last, so what that leaves is
incomplete and never looks finished.

Python runs a signal handler only when its main thread runs Python code,
which is why solvers run in a thread of their own while the main thread
waits (:func:`flightval.solve.in_worker_thread`): the flag is set at once,
and read at HiGHS's next callback. Outside :func:`handling` (a notebook, a
script) Ctrl-C raises KeyboardInterrupt as usual, and
:func:`stopping_solvers` stops the solver it interrupted the wait for.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

#: Exit status of a command stopped by Ctrl-C: 128 + SIGINT, what a shell reports for a process SIGINT ended.
EXIT_STATUS = 128 + signal.SIGINT

_requested = False


class Interrupted(Exception):
    """Ctrl-C before a command wrote anything worth keeping; ``str()`` says when, for the one line printed."""


def requested() -> bool:
    """Whether Ctrl-C was pressed since the current command began (:func:`handling`)."""
    return _requested


def check(when: str) -> None:
    """Raise :class:`Interrupted` (``when``: e.g. "during the trim; nothing was written") if Ctrl-C was pressed."""
    if _requested:
        raise Interrupted(when)


def request() -> None:
    """What the first Ctrl-C does: set the flag, and give SIGINT its default action (a second one ends the process).

    The handler :func:`handling` installs; a caller that stops a run for
    other reasons (a test, a GUI's stop button) may call it too.
    """
    global _requested
    _requested = True
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_DFL)


def _on_sigint(signum, frame) -> None:
    request()


@contextlib.contextmanager
def stopping_solvers() -> Iterator[None]:
    """The flag set for the block only, so that the solver running in another thread stops at its next callback.

    For a KeyboardInterrupt outside :func:`handling` (flightval used from a
    notebook or a script): the solver it interrupted the wait for must not
    go on computing in the background.
    """
    global _requested
    before, _requested = _requested, True
    try:
        yield
    finally:
        _requested = before


@contextlib.contextmanager
def handling() -> Iterator[None]:
    """Run the block with Ctrl-C handled as the module docstring says; the flag is cleared on entry and exit.

    Outside the main thread (where Python cannot install signal handlers)
    the block runs with SIGINT as it is, and only :func:`request` sets the flag.
    """
    global _requested
    _requested = False
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, _on_sigint) if main else None
    try:
        yield
    finally:
        _requested = False
        if main:
            signal.signal(signal.SIGINT, previous)
