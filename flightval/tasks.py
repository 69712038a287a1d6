"""What every Dask task of flightval shares: folders that travel as bytes, a quiet console, the worker's name.

A task's files (an aircraft folder to fly, a run folder it wrote) travel
between client and worker as a dict of relative paths to bytes, so a remote
worker needs no access to the client's disk; its outcome travels back as its
result or its exception, never as text on a worker's console.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

from flightval.console import c_output_to


def pack(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` by its relative path (POSIX), as bytes."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def unpack(files: dict[str, bytes], folder: Path) -> Path:
    """Write ``files`` (as :func:`pack` gives them) under ``folder``; returns ``folder``."""
    for relative, data in files.items():
        path = folder / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return folder


def quiet_worker():
    """Descriptors 1 and 2 to /dev/null for a task's ``with`` block: JSBSim and HiGHS print to them (HiGHS's
    banner on 2).

    A task's outcome travels back as its result or its exception, never as
    text on a worker's console, which is the client's own on a local cluster.
    """
    return c_output_to("devnull", (1, 2))


def worker_name() -> str:
    """``host:pid`` of the process a task runs in."""
    return f"{socket.gethostname()}:{os.getpid()}"
