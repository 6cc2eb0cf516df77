"""The one place pybullet is imported.

pybullet prints its build date on the C-level stdout when imported (into C's buffered stdout); that
line would corrupt ``--json`` output and clutter notebooks, so the import
runs with file descriptor 1 pointed at /dev/null.
"""

from __future__ import annotations

import ctypes
import os
import sys


def _quiet_import():
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        import pybullet

        ctypes.CDLL(None).fflush(None)  # the message sits in C's stdout buffer until flushed
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
    return pybullet


p = _quiet_import()
