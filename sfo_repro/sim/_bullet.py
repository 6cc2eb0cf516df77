"""The one place pybullet is imported, and where clients are opened.

pybullet prints its build date when it is imported (onto stderr), when a
client connects (into C's buffered stdout) and when one disconnects; the
line would corrupt ``--json`` output or clutter notebooks (a pool worker's
stderr lands in the notebook that started it), so the import,
:func:`connect_direct` and :func:`disconnect` run with file descriptors 1
and 2 pointed at /dev/null, flushing C's buffers before restoring them.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys


@contextlib.contextmanager
def _c_output_silenced(fds: tuple[int, ...] = (1, 2)):
    sys.stdout.flush()
    sys.stderr.flush()
    libc = ctypes.CDLL(None)
    libc.fflush(None)
    saved = [os.dup(fd) for fd in fds]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in fds:
            os.dup2(devnull, fd)
        yield
        libc.fflush(None)  # the banner sits in C's stdout buffer until flushed
    finally:
        for fd, old in zip(fds, saved):
            os.dup2(old, fd)
            os.close(old)
        os.close(devnull)


with _c_output_silenced((1, 2)):
    import pybullet as p


def connect_direct() -> int:
    """A new DIRECT physics client, without pybullet's banner."""
    with _c_output_silenced((1, 2)):
        return p.connect(p.DIRECT)


def disconnect(client: int) -> None:
    """Close a client, without the banner pybullet writes to stderr then
    (raises ``p.error`` as ``p.disconnect`` does)."""
    with _c_output_silenced((1, 2)):
        p.disconnect(physicsClientId=client)
