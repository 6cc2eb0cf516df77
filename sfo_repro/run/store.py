"""A run on disk: the run folder, its per-trial files and the log snapshot.

Layout of a run folder (``out_dir``)::

    run.json                          what determines the numbers (checked on reuse)
    heaps/trial-00007.json            the settled heap of trial 7 (shared by policies)
    log/<policy>/trial-00007.parquet  attempt rows of one trial
    done/<policy>/trial-00007.json    completion record (end reason, or the error)
    log.parquet                       all log files in one (a cache of :func:`read_run`)

Every file is written atomically (temporary file, then rename) as each trial
finishes: an interrupted run loses only the trials in flight, and running the
same command again reuses what is done.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from sfo_repro.errors import UserInputError
from sfo_repro.paths import atomic_write_text
from sfo_repro.run.spec import RunConfig
from sfo_repro.run.trial import ATTEMPT_COLUMNS, Attempt


def _atomic_write_json(path: Path, obj, *, compact: bool = False) -> None:
    """``compact``: one line, no indentation. For heaps: ``indent`` forces
    json's pure-Python encoder, and indenting a heap's poses and coded faces
    cost the main process ~10 ms a trial, CPU taken from the workers."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":")) if compact else json.dumps(obj, indent=1, sort_keys=True)
    atomic_write_text(path, text + "\n")


def _write_rows(path: Path, rows: list[dict]) -> None:
    import pandas as pd

    from sfo_repro.attempt_log import write_parquet

    # our own rows: validated by the tests, not on every write (the hot path)
    write_parquet(pd.DataFrame(rows, columns=list(ATTEMPT_COLUMNS)), path, overwrite=True, validate=False)


@dataclass
class RunDir:
    """The on-disk layout of one run (see the module docstring)."""

    root: Path

    def heap(self, trial: int) -> Path:
        return self.root / "heaps" / f"trial-{trial:05d}.json"

    def log(self, policy: str, trial: int) -> Path:
        return self.root / "log" / policy / f"trial-{trial:05d}.parquet"

    def done(self, policy: str, trial: int) -> Path:
        return self.root / "done" / policy / f"trial-{trial:05d}.json"

    def is_done(self, policy: str, trial: int) -> bool:
        """Whether the trial finished and its log file is sound (:meth:`state`)."""
        return self.state(policy, trial)[0]

    def state(self, policy: str, trial: int) -> tuple[bool, str | None]:
        """(finished and sound, what is damaged): ``(False, None)`` for a
        trial never finished or recorded as failed, ``(False, reason)`` when
        its files contradict each other -- its done marker unreadable, its log
        file missing, of another size than the marker records (truncated by a
        full disk or a copy), or without Parquet's magic bytes at both ends
        (markers of older runs record no size). Only a few bytes are read, so
        checking Table II's 8,000 trials stays cheap."""
        marker = self.done(policy, trial)
        try:
            record = json.loads(marker.read_text())
            failed = record.get("error") is not None
            want = record.get("log_bytes")
        except FileNotFoundError:
            return False, None
        except (OSError, ValueError, AttributeError):
            return False, f"its done marker {marker} is unreadable"
        if failed:
            return False, None
        log = self.log(policy, trial)
        try:
            size = log.stat().st_size
            with open(log, "rb") as fh:
                head = fh.read(4)
                fh.seek(max(0, size - 4))
                tail = fh.read(4)
        except FileNotFoundError:
            return False, f"its log file {log} is missing"
        except OSError as exc:
            return False, f"its log file {log} is unreadable ({exc.strerror or exc})"
        if want is not None and size != want:
            return False, f"its log file {log} has {size} bytes, its done marker records {want}"
        if head != _PARQUET_MAGIC or tail != _PARQUET_MAGIC or size < 12:
            return False, f"its log file {log} is not a whole Parquet file"
        return True, None

    def mark_done(self, policy: str, trial: int, end_reason: str, n_attempts: int) -> None:
        """Record a finished trial whose log file is written (with its size, checked on resume)."""
        _atomic_write_json(self.done(policy, trial), {"end_reason": end_reason, "error": None, "n_attempts": n_attempts,
                                                      "log_bytes": self.log(policy, trial).stat().st_size})

    def check_config(self, config: RunConfig, object_set_hash: str | None, *, keyed: bool = False) -> None:
        """Write ``run.json`` (the run's :meth:`RunConfig.describe` and its
        digest) or check that the existing one matches: a run directory never
        mixes trials made under different settings. ``keyed``: the folder is
        named by the run's digest (the cache's run folders), so a damaged
        ``run.json`` is rewritten (with one line) instead of refused."""
        want = {"digest": config.digest(object_set_hash), **config.describe(object_set_hash)}
        path = self.root / "run.json"
        if path.exists():
            try:
                have = json.loads(path.read_text())
            except (OSError, ValueError):
                if not keyed:
                    raise UserInputError(f"{path}: not readable JSON; choose another --out directory") from None
                print(f"sfo-repro: rewriting damaged {path}", file=sys.stderr)
                _atomic_write_json(path, want)
                return
            if have != want:
                diff = sorted(_differences(have, want))
                raise UserInputError(
                    f"{self.root} holds a run made with other settings ({', '.join(diff[:8])}"
                    f"{', ...' if len(diff) > 8 else ''}); choose another --out directory")
        else:
            _atomic_write_json(path, want)


def _differences(have, want, prefix: str = "") -> list[str]:
    """Dotted paths at which two descriptions differ (``config.sim.physics.time_step``)."""
    if isinstance(have, dict) and isinstance(want, dict):
        out = []
        for k in sorted(set(have) | set(want)):
            if k == "digest":
                continue
            out += _differences(have.get(k), want.get(k), f"{prefix}{k}." if prefix or k != "config" else "")
        return out
    return [] if have == want else [prefix.rstrip(".") or "run.json"]


#: The attempt log's nullable columns and their types (from :class:`Attempt`).
_NULLABLE_TYPES = {f.name: str(f.type).split(" ")[0] for f in fields(Attempt) if "None" in str(f.type)}


#: First and last bytes of every Parquet file.
_PARQUET_MAGIC = b"PAR1"

#: Schema-metadata key of ``log.parquet`` holding the digest of the listing it was built from.
_SNAPSHOT_KEY = b"sfo_repro_listing"


def _log_table(out: RunDir):
    """Every attempt row of a run as one arrow table, through the snapshot
    ``log.parquet``.

    The snapshot is a cache: it records the digest of the listing (relative
    path, size, modification time) of the per-trial files it was built
    from, and is rebuilt whenever the listing differs (a trial added, re-run
    or removed). Reading one file instead of 8,000 takes Table II's load from
    about 30 s to under a second. When the run directory is not writable the
    snapshot is skipped, never required.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((out.root / "log").glob("*/trial-*.parquet"))
    listing = []
    for path in files:
        st = path.stat()
        listing.append(f"{path.parent.name}/{path.name} {st.st_size} {st.st_mtime_ns}")
    digest = hashlib.sha256("\n".join(listing).encode()).hexdigest().encode()
    snapshot = out.root / "log.parquet"
    if snapshot.exists():
        try:
            meta = pq.read_schema(snapshot).metadata or {}
            if meta.get(_SNAPSHOT_KEY) == digest:
                return pq.read_table(snapshot)
        except (OSError, pa.ArrowException):
            pass  # unreadable: rebuilt below
    # a trial with no attempt is one attempt-0 row; empty files come only from older runs
    tables = [t for t in (_read_trial_file(path) for path in files) if t.num_rows]
    if not tables:
        return None
    table = pa.concat_tables(tables, promote_options="default")
    # a nullable column empty in every file is typed null: give it its declared type, so
    # the frame's dtypes do not depend on which policies or trials the run holds
    for name, kind in _NULLABLE_TYPES.items():
        i = table.schema.get_field_index(name)
        if i >= 0 and pa.types.is_null(table.schema.field(i).type):
            table = table.set_column(i, name, table.column(i).cast(pa.float64() if kind == "float" else pa.string()))
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), _SNAPSHOT_KEY: digest})
    tmp = snapshot.with_name(f".{snapshot.name}.{os.getpid()}.tmp")
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, snapshot)
    except OSError:
        pass  # a read-only run directory: no snapshot
    finally:
        if tmp.exists():
            tmp.unlink()
    return table


def _read_trial_file(path: Path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise UserInputError(f"{path}: damaged trial file ({exc}); delete it and run the same simulate "
                             f"command again to re-run that trial") from None


def read_run(out_dir: Path | str, policies: Sequence[str] | None = None, n_trials: int | None = None):
    """The attempt log of a run directory as one DataFrame (rows sorted by
    policy, trial, attempt), optionally restricted to some policies and to
    trials ``< n_trials``.

    A trial that ended before its first attempt (rule (b) at step one) is
    one row with ``attempt = 0`` (:func:`no_attempt_row`), so the metrics
    count it; ``done/<policy>/trial-*.json`` records it with
    ``n_attempts = 0``.

    The per-trial files are concatenated as arrow tables and converted once
    (cached in ``log.parquet``, see :func:`_log_table`); a column that is
    empty (null) in some files and numeric in others comes out numeric
    (NaN for the empty ones), text columns as pandas strings.
    """
    import pandas as pd

    table = _log_table(RunDir(Path(out_dir)))
    if table is None:
        return pd.DataFrame(columns=list(ATTEMPT_COLUMNS))
    df = table.to_pandas()
    keep = np.ones(len(df), bool)
    if policies is not None:
        keep &= df["policy"].isin(list(policies)).to_numpy()
    if n_trials is not None:
        keep &= (df["trial"] < n_trials).to_numpy()
    if not keep.all():
        df = df[keep]
    if not len(df):
        return pd.DataFrame(columns=list(ATTEMPT_COLUMNS))
    return df.sort_values(["policy", "trial", "attempt"], kind="stable").reset_index(drop=True)
