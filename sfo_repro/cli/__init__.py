"""The ``sfo-repro`` command.

Each sub-command lives in its own module here and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (called with
the parsed arguments, returning an exit code). Heavy imports happen inside
``func``, so ``--help`` is instant.

Errors the package raises on purpose (:class:`~sfo_repro.errors.SfoReproError`)
are printed as one line on stderr with exit code 2; no traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import sys
from collections.abc import Callable

from sfo_repro import __version__
from sfo_repro.errors import LogFormatError, SfoReproError, Stopped

#: Sub-command modules, in the order ``--help`` lists them.
COMMAND_MODULES = (
    "objects",
    "render",
    "simulate",
    "validate",
    "metrics",
    "physical",
    "reproduce",
    "bench",
    "shift",
    "crosscheck",
    "train_embedding",
    "select_set",
    "calibrate_planner",
    "train_gqcnn",
    "geometry_check",
    "ceiling",
    "planner_decision",
    "train_learned",
    "learning_curve",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line, exit 2
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="sfo-repro",
        description=(
            "Reproduce Sanders et al. (CASE 2020), 'Non-Markov Policies to Reduce Sequential "
            "Failures in Robot Bin Picking': simulate heaps, run the five policies, compute "
            "SFR / MSL / MPPH / POSP, and rebuild the paper's tables and figures."
        ),
    )
    parser.add_argument("--version", action="version", version=f"sfo-repro {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:  # a misspelt name here is an ImportError, never a silently missing command
        module = importlib.import_module(f"sfo_repro.cli.{name}")
        module.register(sub)
    return parser


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    value = nonnegative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a float > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def name_list(kind: str, choices) -> Callable[[str], tuple[str, ...]]:
    """argparse type: a comma-separated list of names, each one of ``choices``
    (duplicates dropped, order kept)."""

    def parse(text: str) -> tuple[str, ...]:
        names = tuple(dict.fromkeys(x.strip() for x in text.split(",") if x.strip()))
        bad = [x for x in names if x not in choices]
        if not names or bad:
            raise argparse.ArgumentTypeError(
                f"unknown {kind} {', '.join(bad) or repr(text)} (choose from {', '.join(choices)}, comma-separated)")
        return names

    return parse


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        with _stop_on_signals():
            try:
                return int(args.func(args) or 0)
            except KeyboardInterrupt as exc:  # inside: a second signal is ignored while this cleans up
                return _stopped(args, exc)
    except LogFormatError as exc:
        for line in exc.problems:
            print(line, file=sys.stderr)
        print(f"sfo-repro {args.command}: {len(exc.problems)} problem(s) found", file=sys.stderr)
        return 1
    except SfoReproError as exc:
        print(f"sfo-repro {args.command}: error: {exc}", file=sys.stderr)
        return 2


def _stopped(args, exc: KeyboardInterrupt) -> int:
    """A command stopped by Ctrl-C or a signal: end its children, say how to resume, 128 + signal."""
    import signal

    signum = exc.signum if isinstance(exc, Stopped) else signal.SIGINT
    _end_children()
    hint = getattr(args, "resume_hint", None)
    print(f"sfo-repro {args.command}: stopped by {signal.Signals(signum).name}"
          + (f"; {hint(args)}" if hint else ""), file=sys.stderr)
    return 128 + signum


#: Signals that stop a command: Ctrl-C, a scheduler's or ``timeout``'s SIGTERM, a closed terminal's SIGHUP.
STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


@contextlib.contextmanager
def _stop_on_signals():
    """Turn :data:`STOP_SIGNALS` into :class:`~sfo_repro.errors.Stopped` in
    the main thread for the body (then restore the previous handlers). The
    first one stops the command; later ones are ignored, so that its
    clean-up (the pool killed, finished trials written; bounded by a few
    seconds) is not cut short and no traceback is printed."""
    import signal

    def stop(signum, frame):
        for sig in saved:
            signal.signal(sig, signal.SIG_IGN)
        _end_children(kernels_only=True)
        raise Stopped(signum)

    import threading

    saved = {}
    if threading.current_thread() is not threading.main_thread():  # only the main thread may set handlers
        yield
        return
    for name in STOP_SIGNALS:
        sig = getattr(signal, name, None)
        if sig is not None:
            saved[sig] = signal.signal(sig, stop)
    try:
        yield
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)


def _end_children(grace_s: float = 3.0, kernels_only: bool = False) -> None:
    """After a stop, end what this command started and has not ended itself
    (a notebook's kernel and its workers, a dask nanny): terminate, then kill
    after ``grace_s``. Python's resource tracker is left alone: it exits when
    this process does. ``kernels_only``: just the notebook kernels, at the
    signal itself, before papermill closes its side of their sockets (a
    kernel still running a cell would then log a ZMQ traceback as it replies);
    the kernel's workers follow their parent within half a second."""
    try:
        import psutil
    except ImportError:  # pragma: no cover - psutil comes with dask.distributed
        return
    children = []
    with contextlib.suppress(psutil.Error):
        for child in psutil.Process().children(recursive=not kernels_only):
            with contextlib.suppress(psutil.Error):
                cmd = " ".join(child.cmdline())
                if "resource_tracker" not in cmd and (not kernels_only or "ipykernel" in cmd):
                    children.append(child)
    for child in children:
        with contextlib.suppress(psutil.Error):
            child.terminate()
    _, alive = psutil.wait_procs(children, timeout=grace_s)
    for child in alive:
        with contextlib.suppress(psutil.Error):
            child.kill()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
