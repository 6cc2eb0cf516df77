"""Per-heap results: one row per (run, policy, heap), enough to rebuild every
statistic without the simulator.

A cached run keeps every attempt (:mod:`sfo_repro.run.store`); the statistics
read only, per heap, the order of its successes and failures, the time per
attempt, the objects, the grippers, the failure modes and the end reason.
:func:`heap_results` keeps exactly that, :func:`attempt_log` expands it back
into the attempt log's columns the metrics, tables and claims read (the other
columns, planned poses and wall times, are not kept), in :func:`read_run`'s row
order, so every statistic computed from either is the same number.

Columns (:data:`COLUMNS`), one row per heap:

==================  ========================================================
``env``             environment
``variant``         modelling variant (:mod:`sfo_repro.variants`), '' the default model
``policy``          policy
``perception``      ``oracle`` or ``estimated``
``radius``          disc radius r, metres; ``min_radius`` swap's r' (NaN: none)
``seed``, ``trial`` root seed and heap index (trial i of every policy shares heap i)
``n_objects``       objects in the heap at the start
``successes``       r, objects picked
``attempts``        n, grasp attempts (0: no grasp at the first step)
``duration_s``      T, seconds (the sum of the attempts' durations)
``attempt_s``       seconds per attempt (the simulator's time model gives every
                    attempt of a heap the same; NaN when ``attempts`` = 0)
``outcomes``        one character per attempt in order: ``S`` success, ``F`` failure
``sequences``       lengths of the runs of >= 2 consecutive failures, in order
``grippers``        the gripper of each attempt
``failure_modes``   the simulator's failure label of each attempt (null on a success)
``end_reason``      ``cleared``, ``no_grasp`` or ``max_failures``
``digest``          :meth:`RunConfig.digest` of the run the heap belongs to
``sim_version``     :data:`sfo_repro.SIM_VERSION` of the run
``object_set``      the object set's cache key (name, generator version, shipped data digest)
``object_set_hash`` the object set's content hash (in ``digest``)
==================  ========================================================
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sfo_repro.errors import UserInputError

#: The per-heap columns, in file order.
COLUMNS = ("env", "variant", "policy", "perception", "radius", "min_radius", "seed", "trial", "n_objects",
           "successes", "attempts", "duration_s", "attempt_s", "outcomes", "sequences", "grippers",
           "failure_modes", "end_reason", "digest", "sim_version", "object_set", "object_set_hash")
#: The attempt-log columns :func:`attempt_log` rebuilds.
LOG_COLUMNS = ("env", "policy", "trial", "attempt", "seed", "heap", "n_objects", "gripper", "success",
               "failure_mode", "duration_s", "perception", "radius", "min_radius", "sim_version", "end_reason")
#: Parquet compression of the file (zstd: the smallest of pyarrow's codecs on these rows).
COMPRESSION = "zstd"
#: The command that regenerates the committed file; every refusal names it.
REGENERATE = "make reproduce"


def _runs(fails: np.ndarray) -> list[int]:
    """Lengths of the maximal runs of True in ``fails`` that are >= 2 long."""
    out, n = [], 0
    for f in fails:
        if f:
            n += 1
        else:
            if n >= 2:
                out.append(n)
            n = 0
    if n >= 2:
        out.append(n)
    return out


def heap_results(log, *, digest: str, variant: str | None, object_set: str, object_set_hash: str):
    """One row per (policy, heap) of one run's attempt log (:func:`read_run`'s
    frame): :data:`COLUMNS`. Raises :class:`UserInputError` if a heap's
    attempts do not all take the same time (the file keeps one per heap)."""
    import pandas as pd

    rows = []
    if not len(log):
        return pd.DataFrame(columns=list(COLUMNS))
    for (policy, trial), g in log.sort_values(["policy", "trial", "attempt"], kind="stable").groupby(
            ["policy", "trial"], sort=False):
        first, last = g.iloc[0], g.iloc[-1]
        real = g[g["attempt"].to_numpy() >= 1]
        success = real["success"].to_numpy(dtype=bool)
        durations = real["duration_s"].to_numpy(dtype=np.float64)
        if len(durations) and not (durations == durations[0]).all():
            raise UserInputError(f"{first['env']} {policy} trial {trial}: attempts of different durations; "
                                 "the per-heap file keeps one duration per heap")
        min_r = first["min_radius"]
        rows.append({
            "env": str(first["env"]), "variant": variant or "", "policy": str(policy),
            "perception": str(first["perception"]), "radius": float(first["radius"]),
            "min_radius": float("nan") if min_r is None or pd.isna(min_r) else float(min_r),
            "seed": int(first["seed"]), "trial": int(trial), "n_objects": int(first["n_objects"]),
            "successes": int(success.sum()), "attempts": int(len(real)),
            "duration_s": float(np.bincount(np.zeros(len(durations), np.int64), weights=durations, minlength=1)[0]),
            "attempt_s": float(durations[0]) if len(durations) else float("nan"),
            "outcomes": "".join("S" if s else "F" for s in success),
            "sequences": _runs(~success), "grippers": [str(x) for x in real["gripper"]],
            "failure_modes": [None if s or pd.isna(m) else str(m) for s, m in zip(success, real["failure_mode"])],
            "end_reason": str(last["end_reason"]), "digest": digest, "sim_version": str(first["sim_version"]),
            "object_set": object_set, "object_set_hash": object_set_hash,
        })
    return pd.DataFrame(rows, columns=list(COLUMNS))


def attempt_log(heaps):
    """The attempt log (:data:`LOG_COLUMNS`) of per-heap rows of *one* run,
    rows sorted by policy, trial, attempt as :func:`read_run` sorts them; a
    heap with no attempt is one ``attempt = 0`` row (``success`` and
    ``duration_s`` empty, as :func:`~sfo_repro.run.trial.no_attempt_row`)."""
    import pandas as pd

    heaps = heaps.sort_values(["policy", "trial"], kind="stable")
    n = np.maximum(heaps["attempts"].to_numpy(dtype=np.int64), 1)
    idx = np.repeat(np.arange(len(heaps)), n)
    start = np.cumsum(n) - n
    attempt = np.arange(len(idx)) - np.repeat(start, n) + 1
    empty = np.repeat(heaps["attempts"].to_numpy() == 0, n)
    attempt[empty] = 0
    outcomes = "".join(o if k else "F" for o, k in zip(heaps["outcomes"], heaps["attempts"]))
    success = np.frombuffer(outcomes.encode(), np.uint8) == ord("S")
    grippers = [g for gs, k in zip(heaps["grippers"], heaps["attempts"]) for g in (list(gs) if k else [None])]
    modes = [m for ms, k in zip(heaps["failure_modes"], heaps["attempts"]) for m in (list(ms) if k else [None])]
    last = np.r_[idx[1:] != idx[:-1], True]
    rep = heaps.iloc[idx].reset_index(drop=True)
    log = pd.DataFrame({
        "env": rep["env"], "policy": rep["policy"], "trial": rep["trial"].astype(np.int64), "attempt": attempt,
        "seed": rep["seed"].astype(np.int64),
        "heap": rep["env"] + ":" + rep["seed"].astype(str) + ":" + rep["trial"].astype(str),
        "n_objects": rep["n_objects"].astype(np.int64), "gripper": grippers,
        # as read_run gives it: bool, or objects with None when a heap had no attempt
        "success": np.where(empty, None, success) if empty.any() else success,
        "failure_mode": modes, "duration_s": np.where(empty, np.nan, rep["attempt_s"].to_numpy(np.float64)),
        "perception": rep["perception"], "radius": rep["radius"].astype(np.float64),
        "min_radius": rep["min_radius"].astype(np.float64), "sim_version": rep["sim_version"],
        "end_reason": np.where(last, rep["end_reason"].to_numpy(object), None),
    })
    return log[list(LOG_COLUMNS)]


def write_results(frame, path: Path | str) -> Path:
    """Write per-heap rows to ``path`` (parquet, :data:`COMPRESSION`), atomically,
    sorted by digest, policy, trial."""
    import os

    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    frame = frame.sort_values(["env", "variant", "perception", "radius", "digest", "policy", "trial"],
                              kind="stable").reset_index(drop=True)
    table = pa.Table.from_pandas(frame[list(COLUMNS)], preserve_index=False)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        pq.write_table(table, tmp, compression=COMPRESSION)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def read_results(path: Path | str):
    """The per-heap rows of a file :func:`write_results` wrote; a file that is
    not one raises :class:`UserInputError` naming the command that regenerates it."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    try:
        frame = pq.read_table(path).to_pandas()
    except (OSError, pa.ArrowException) as exc:
        raise UserInputError(f"{path}: not a per-heap results file ({exc}); regenerate it with `{REGENERATE}`") from None
    missing = [c for c in COLUMNS if c not in frame]
    if missing:
        raise UserInputError(f"{path}: per-heap results lack column(s) {', '.join(missing)}; "
                             f"regenerate it with `{REGENERATE}`")
    return frame


def select_run(frame, digest: str, policies: Sequence[str], n_trials: int):
    """The rows of run ``digest`` for ``policies`` and trials ``< n_trials``,
    or ``None`` unless every (policy, trial) is there."""
    rows = frame[(frame["digest"] == digest) & frame["policy"].isin(list(policies)) & (frame["trial"] < n_trials)]
    if len(rows) != len(set(policies)) * n_trials or rows[["policy", "trial"]].duplicated().any():
        return None
    return rows
