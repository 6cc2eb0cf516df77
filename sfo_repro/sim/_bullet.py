"""The one place pybullet is imported, and where clients are opened.

pybullet prints its build date into C's buffered stdout when a client
connects, and onto stderr when one disconnects; the line would surface at
exit and corrupt ``--json`` output or clutter notebooks, so
:func:`connect_direct` runs with file descriptor 1 and :func:`disconnect`
with descriptors 1 and 2 pointed at /dev/null, flushing C's buffers before
restoring them.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys

import pybullet as p


@contextlib.contextmanager
def _c_output_silenced(fds: tuple[int, ...] = (1,)):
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


def connect_direct() -> int:
    """A new DIRECT physics client, without pybullet's banner on stdout."""
    with _c_output_silenced((1,)):
        return p.connect(p.DIRECT)


def disconnect(client: int) -> None:
    """Close a client, without the banner pybullet writes to stderr then
    (raises ``p.error`` as ``p.disconnect`` does)."""
    with _c_output_silenced((1, 2)):
        p.disconnect(physicsClientId=client)
