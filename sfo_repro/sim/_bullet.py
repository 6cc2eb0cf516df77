"""The one place pybullet is imported, and where clients are opened.

pybullet prints its build date into C's buffered stdout when a client
connects; the line would surface at exit and corrupt ``--json`` output or
clutter notebooks, so :func:`connect_direct` runs with file descriptor 1
pointed at /dev/null and flushes C's buffer before restoring it.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys

import pybullet as p


@contextlib.contextmanager
def _c_stdout_silenced():
    sys.stdout.flush()
    libc = ctypes.CDLL(None)
    libc.fflush(None)
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
        libc.fflush(None)  # the banner sits in C's stdout buffer until flushed
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def connect_direct() -> int:
    """A new DIRECT physics client, without pybullet's banner on stdout."""
    with _c_stdout_silenced():
        return p.connect(p.DIRECT)
