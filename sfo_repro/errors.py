"""Error types that reach the user. The command line prints them as one line
(no traceback) and exits non-zero."""

from __future__ import annotations


class SfoReproError(Exception):
    """Base of every error the package raises on purpose."""


class UserInputError(SfoReproError, ValueError):
    """Bad input from the user: an unknown name, an out-of-range value, a path
    that cannot be written."""


class PlacementError(SfoReproError, RuntimeError):
    """The heap could not be placed (objects keep leaving the bin)."""


class LogFormatError(SfoReproError):
    """An attempt log does not follow the format. ``problems`` holds every
    ``FILE:LINE: column 'name': what is wrong (got 'value')`` line."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


class Stopped(KeyboardInterrupt):
    """The command received ``signum`` (SIGINT, SIGTERM, SIGHUP;
    :data:`sfo_repro.cli.STOP_SIGNALS`): raised in the main thread as a
    ``KeyboardInterrupt``, so code that cleans up after Ctrl-C does so after
    any of them (the worker pool killed, finished trials kept)."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(signum)
