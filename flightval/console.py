"""The process's C-level standard output, which JSBSim and HiGHS write to directly.

Python's ``sys.stdout`` does not see what a C library prints, so ``--json``
output stays clean only if file descriptor 1 is pointed elsewhere while
those libraries run.
"""

from __future__ import annotations

import contextlib
import os
import sys


@contextlib.contextmanager
def c_stdout_to(target: str):
    """Point file descriptor 1 at ``target`` for the block: ``"stderr"`` or ``"devnull"``.

    Where descriptor 1 cannot be duplicated (no console), the block runs unchanged.
    """
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:
        yield
        return
    devnull = None
    try:
        if target == "stderr":
            os.dup2(2, 1)
        elif target == "devnull":
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
        else:
            raise ValueError(f"unknown target '{target}' (use 'stderr' or 'devnull')")
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        if devnull is not None:
            os.close(devnull)
