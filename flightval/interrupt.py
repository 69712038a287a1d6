"""Stopping early as users of MIP solvers expect it: the first Ctrl-C stops the current solve, the second ends at once.

Batch systems and closed terminals stop a job with a signal, not a keypress,
so every signal of :data:`STOP_SIGNALS` counts as a Ctrl-C: SIGINT (Ctrl-C),
SIGTERM (what ``kill``, Slurm's ``scancel`` and time limit, PBS's ``qdel``
send, before SIGKILL) and SIGHUP (the terminal or SSH session closed). Not
SIGXCPU, which the kernel repeats every second past a soft CPU limit, so
that its second would end the run at once; nor SIGUSR1/SIGUSR2, whose
meaning each site chooses (Grid Engine's ``-notify`` sends SIGUSR1 before it
suspends a job). A signal the parent ignores (``nohup`` for SIGHUP, ``&`` in
a script for SIGINT) stays ignored.

The command line runs each command inside :func:`handling`. There, the first
stop signal prints one line at once and sets a flag, which the long loops
read: HiGHS's callbacks stop the solve they are in (:mod:`flightval.solve`),
the heuristic and the search stop between solves (a
:class:`flightval.budget.Budget` is exhausted once the flag is set), a
replay stops between samples (:mod:`flightval.validate`), and a stage never
starts its next formulation or replay. The stage then writes what is
finished, marks its run folder interrupted (:mod:`flightval.runfolder`,
"Interrupted runs"), and the command prints one line and exits with
:func:`exit_status`, 128 + the signal's number (130 for SIGINT, 143 for
SIGTERM), as a shell reports a process that signal ended.

A second stop signal ends the process at once, wherever it is (inside a
solver that calls nothing back, too), with no traceback: it removes the
folders of :func:`temporary_folder` and lets the signal's default action end
the process, which a shell reports as 128 + its number too. Every file is
written atomically and each completion mark last, so what that leaves is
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
import os
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: Exit status of a command stopped by Ctrl-C: 128 + SIGINT, what a shell reports for a process SIGINT ended.
EXIT_STATUS = 128 + signal.SIGINT
#: What the line printed at the first stop signal says by default.
STOPPING = "stopping after the current solve step and keeping what is finished"

_requested = False
_stopped_by: signal.Signals | None = None
#: Handlers :func:`handling` replaced, by signal, to put back on leaving it.
_replaced: dict[signal.Signals, object] = {}
_announcement = ("flightval", STOPPING)
_raise_keyboard_interrupt = False
#: Folders of :func:`temporary_folder` in use, which a second stop signal removes before it ends the process.
_temporary_folders: set[str] = set()


class Interrupted(Exception):
    """Ctrl-C before a command wrote anything worth keeping; ``str()`` says when, for the one line printed."""


def requested() -> bool:
    """Whether Ctrl-C (or another stop signal) came since the current command began (:func:`handling`)."""
    return _requested


def check(when: str) -> None:
    """Raise :class:`Interrupted` (``when``: e.g. "during the trim; nothing was written") if Ctrl-C was pressed."""
    if _requested:
        raise Interrupted(when)


def cause() -> str:
    """What stopped the command, as its lines say it: "Ctrl-C", or the signal's name ("SIGTERM")."""
    return describe(signal_name())


def describe(signal_name: str | None) -> str:
    """A stop signal's name as a line says it: "Ctrl-C" for SIGINT and for none (a caller's :func:`request`)."""
    return "Ctrl-C" if signal_name in (None, "SIGINT") else signal_name


def signal_name() -> str | None:
    """The name of the signal that stopped the command ("SIGTERM"), for the run folder; None: none did."""
    return _stopped_by.name if _stopped_by is not None else None


def exit_status() -> int:
    """128 + the number of the signal that stopped the command: 130 for Ctrl-C (and for a caller's request)."""
    return 128 + (_stopped_by if _stopped_by is not None else signal.SIGINT)


def request(signum: int | None = None) -> None:
    """What the first stop signal does: set the flag, and make the next stop signal end the process.

    The handler :func:`handling` installs; a caller that stops a run for
    other reasons (a test, a GUI's stop button) may call it too.
    """
    global _requested, _stopped_by
    _requested = True
    if signum is not None:
        _stopped_by = signal.Signals(signum)
    if threading.current_thread() is threading.main_thread():
        for stop in _replaced:
            signal.signal(stop, _quit_now)


def _on_stop_signal(signum, frame) -> None:
    prefix, stopping = _announcement
    quit_now = "Ctrl-C again to quit now" if signum == signal.SIGINT else "a second signal quits now"
    # os.write, not print: the handler may run while the main thread is inside a print to stderr
    with contextlib.suppress(OSError):  # a closed terminal (SIGHUP) has no stderr left
        os.write(sys.stderr.fileno(),
                 f"{prefix}: {describe(signal.Signals(signum).name)}: {stopping}; {quit_now}\n".encode())
    request(signum)
    if _raise_keyboard_interrupt:
        raise KeyboardInterrupt


def _quit_now(signum, frame) -> None:
    for folder in list(_temporary_folders):
        shutil.rmtree(folder, ignore_errors=True)
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)


@contextlib.contextmanager
def temporary_folder(prefix: str) -> Iterator[Path]:
    """A new folder in the system's temporary folder, removed when the block ends, or by a second stop signal."""
    with tempfile.TemporaryDirectory(prefix=prefix) as folder:
        _temporary_folders.add(folder)
        try:
            yield Path(folder)
        finally:
            _temporary_folders.discard(folder)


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
def handling(prefix: str = "flightval", stopping: str = STOPPING,
             raise_keyboard_interrupt: bool = False) -> Iterator[None]:
    """Run the block with the stop signals handled as the module docstring says; the flag is cleared on entry and exit.

    The line the first signal prints is ``PREFIX: Ctrl-C: STOPPING; Ctrl-C
    again to quit now``. With ``raise_keyboard_interrupt`` the first signal
    also raises KeyboardInterrupt, for a block whose waits nothing else
    stops (a Dask client's). Outside the main thread (where Python cannot
    install signal handlers) the block runs with the signals as they are,
    and only :func:`request` sets the flag.
    """
    global _requested, _stopped_by, _announcement, _raise_keyboard_interrupt
    _requested, _stopped_by = False, None
    _announcement, _raise_keyboard_interrupt = (prefix, stopping), raise_keyboard_interrupt
    if threading.current_thread() is threading.main_thread():
        for stop in STOP_SIGNALS:
            previous = signal.getsignal(stop)
            if previous is not signal.SIG_IGN:
                _replaced[stop] = previous
                signal.signal(stop, _on_stop_signal)
    try:
        yield
    finally:
        _requested, _stopped_by = False, None
        _raise_keyboard_interrupt = False
        while _replaced:
            stop, previous = _replaced.popitem()
            signal.signal(stop, previous if previous is not None else signal.SIG_DFL)
