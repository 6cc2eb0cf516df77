"""Every path the package uses, rooted at the repository (or overridden by
environment variables), so that notebooks and commands run from any working
directory."""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

#: The repository root (the folder holding ``pyproject.toml``).
REPO_ROOT = Path(__file__).resolve().parent.parent


def data_dir() -> Path:
    """``data/``: shipped inputs (Table I annotations, physical trial CSVs)."""
    return REPO_ROOT / "data"


#: Whether the physical analysis reads the shipped SIMULATED example beside a
#: lab's own files: ``auto`` (only when there are none), ``include``, ``exclude``.
EXAMPLE_MODES = ("auto", "include", "exclude")


def physical_dir() -> Path:
    """``data/physical/``: physical trial logs, one CSV per file.

    ``$SFO_REPRO_PHYSICAL_DIR`` if set (a lab's own folder of logs, or a
    test's scratch folder), else the repository's ``data/physical/``."""
    override = os.environ.get("SFO_REPRO_PHYSICAL_DIR")
    return Path(override) if override else data_dir() / "physical"


def notebooks_dir() -> Path:
    return REPO_ROOT / "notebooks"


def figures_dir() -> Path:
    """``paper_figures/``: the committed artefacts of a full-scale run."""
    return REPO_ROOT / "paper_figures"


#: File name of the per-heap results in an output folder (:mod:`sfo_repro.run.results`).
HEAP_RESULTS = "heap_results.parquet"


def heap_results_path() -> Path:
    """The per-heap results the statistics read when the run cache is cold:
    ``$SFO_REPRO_RESULTS`` if set, else the committed ``paper_figures/heap_results.parquet``."""
    return Path(os.environ.get("SFO_REPRO_RESULTS", figures_dir() / HEAP_RESULTS))


def cache_dir() -> Path:
    """Generated object sets and cached simulation runs.

    ``$SFO_REPRO_CACHE`` if set, else ``<repo>/.cache`` (git-ignored). Created on
    first use.
    """
    root = Path(os.environ.get("SFO_REPRO_CACHE", REPO_ROOT / ".cache"))
    root.mkdir(parents=True, exist_ok=True)
    return root


def writable_dir(path: str | os.PathLike) -> Path:
    """Create ``path`` (and its parents) if needed and check that a file can
    be written in it; returns it as a :class:`Path`.

    The check writes and removes a probe file, because ``os.access`` says yes
    to root even on a read-only mount. Raises
    :class:`~sfo_repro.errors.UserInputError` with a one-line reason.
    """
    from sfo_repro.errors import UserInputError

    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UserInputError(f"{out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test.{os.getpid()}.tmp"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UserInputError(f"cannot write to {out}: {exc.strerror or exc}") from None
    return out


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically: a temporary file beside it, then
    :func:`os.replace`, so a reader (or an interrupted run) never sees half a
    file. Parent folders are created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


@contextlib.contextmanager
def file_lock(path: str | os.PathLike, waiting: str | None = None):
    """Hold an exclusive lock on ``path`` (created, never removed) for the
    body: the one way processes of this package take turns building a shared
    input (an object set, a run folder). ``waiting``: a line printed on
    stderr when another process holds the lock and this one waits for it.

    An advisory ``flock``: released by the kernel when its holder exits,
    however it exits, so a killed process never leaves a stale lock. Without
    ``fcntl`` (Windows) the body runs unlocked.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+b") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if waiting:
                print(waiting, file=sys.stderr, flush=True)
            fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
