"""The process's C-level standard output and error, which JSBSim and HiGHS write to directly.

Python's ``sys.stdout`` does not see what a C library prints, so ``--json``
output stays clean only if file descriptor 1 is pointed elsewhere while
those libraries run. This module is the one place that points descriptors
elsewhere; nothing it opens stays open.
"""

from __future__ import annotations

import contextlib
import os
import sys

#: What a descriptor can be pointed at.
TARGETS = ("stderr", "devnull")


def point_at(target: str, descriptors: tuple[int, ...] = (1,)) -> None:
    """Point each of ``descriptors`` at ``target`` (``"stderr"`` or ``"devnull"``) until something points it back.

    Python's buffers are not flushed here (after a broken pipe that would
    raise again); :func:`c_output_to` flushes them first. The descriptor
    opened for ``"devnull"`` is closed once duplicated, so nothing is left open.
    """
    if target not in TARGETS:
        raise ValueError(f"unknown target '{target}' (use {' or '.join(repr(t) for t in TARGETS)})")
    source = os.open(os.devnull, os.O_WRONLY) if target == "devnull" else 2
    try:
        for descriptor in descriptors:
            os.dup2(source, descriptor)
    finally:
        if target == "devnull":
            os.close(source)


@contextlib.contextmanager
def c_output_to(target: str, descriptors: tuple[int, ...] = (1,)):
    """Point ``descriptors`` (by default 1, stdout) at ``target`` for the block: ``"stderr"`` or ``"devnull"``.

    Each descriptor is restored after the block and its saved copy closed.
    Where a descriptor cannot be duplicated (no console), the block runs unchanged.
    """
    saved = {}
    try:
        for descriptor in descriptors:
            saved[descriptor] = os.dup(descriptor)
    except OSError:
        for copy in saved.values():
            os.close(copy)
        saved = None
    if saved is None:
        yield
        return
    try:
        _flush()
        point_at(target, descriptors)
        yield
    finally:
        _flush()
        for descriptor, copy in saved.items():
            os.dup2(copy, descriptor)
            os.close(copy)


def _flush() -> None:
    # what Python buffered goes where it was meant to, before and after the descriptors change
    sys.stdout.flush()
    sys.stderr.flush()
