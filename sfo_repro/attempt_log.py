"""The attempt log: one row per grasp attempt, for simulated runs (Parquet) and
for users' physical trials (CSV) alike.

The column table :data:`COLUMNS` is the single source of truth: the validator,
:func:`column_table_markdown` (for the README) and :func:`template_csv` (the
physical-trial template) all derive from it.

A *trial* is one heap, identified by ``(source, env, policy, trial)``; inside
it ``attempt`` counts 1, 2, ... in execution order, and rows may come in any
order. ``trial`` is a label: any non-empty text (lab sheets number heaps
``h01`` or ``2020-06-01-3``) or a whole number. A trial that ended before its
first attempt (no grasp found at the first step) is one row with
``attempt = 0`` and an empty ``success``; it counts as a trial with r = 0,
no attempts and T = 0 (:mod:`sfo_repro.metrics`). Metrics
(:mod:`sfo_repro.metrics`) only ever see logs that passed :func:`read_attempt_log`.

Problems are reported as ``FILE:LINE: column 'name': what is wrong (got 'value')``,
every problem at once, with the CSV header as line 1 (the first data row is
line 2; a quoted field holding a newline spans several lines and the row is
reported at the line where it starts). Parquet files have no lines: the row's
index + 2 stands in, so that the numbering matches the same log saved as CSV.

Choices the paper leaves open (pinned by ``tests/test_attempt_log.py``):

- Duplicate and gap checks key on ``(env, policy, trial, attempt)`` when the
  file has an ``env`` column, because trials are told apart by env too.
- Blank lines and rows whose every field is empty (spreadsheet exports) are
  skipped; they do not count as rows but do count as lines.
- Header names are stripped of surrounding whitespace and matched exactly
  (case-sensitive); a header cell that is empty in the header and on every
  row (a trailing comma) is dropped.
- Every cell is stripped; an empty cell in an optional column means "unknown".
- ``n_objects`` must be the same on every row of a trial; a row that leaves it
  empty while another row of the trial gives it counts as varying.
- ``failure_mode`` is free text (a physical user may use their own taxonomy);
  it must be empty on a successful attempt.
- ``trial`` labels are compared as text after stripping. A file whose labels
  are all whole numbers written without leading zeros or signs (``0``, ``17``)
  gets integer trials, so the simulator's Parquet logs and the same log saved
  as CSV read alike; otherwise every label of that file stays text (``007``
  and ``7`` are then two heaps). When files of both kinds are loaded
  together, every trial becomes text.
- ``attempt = 0`` marks a trial with no attempts: it must be the trial's only
  row and its ``success`` must be empty; ``success`` may be empty nowhere
  else. Such a row reads back with ``success`` False and adds no attempt.
- A file is read as Parquet when its name ends in ``.parquet`` or ``.pq``,
  otherwise as UTF-8 CSV (a byte-order mark is accepted).
- The learned group (``depth_image``, ``grasp_row``, ``grasp_col``,
  ``grasp_depth_m``, ``grasp_angle_rad``, ``approach_angle_rad``,
  ``grasp_width_m``, with ``quality``) is all or nothing per row: a row that
  gives any of them but ``quality`` must give ``depth_image``, ``grasp_row``,
  ``grasp_col``, ``grasp_depth_m``, ``quality`` and ``gripper`` (the angles
  and the width default to 0), and must not be an attempt-0 row. ``quality``
  alone does not start the group, because the simulator writes it on every
  attempt (it is then any finite number; with the group, 0 to 1). The image
  path is relative to the log's folder (or absolute); the validator opens
  each image once, memory-mapped, and checks that it exists, loads without
  pickle, is a non-empty 2-D float array and holds the grasp centre
  (``0 <= grasp_row <= H - 1``, ``0 <= grasp_col <= W - 1``); that the image
  holds a valid depth at all is checked when it is read whole
  (:func:`learned_inputs`).
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from sfo_repro.errors import LogFormatError, UserInputError
from sfo_repro.metrics import SETTINGS as METRIC_SETTINGS


@dataclass(frozen=True)
class Column:
    """One column of the attempt log.

    name : header name, exact.
    type : ``"str"``, ``"int"``, ``"float"``, ``"bool"`` or ``"label"`` (a
        non-empty text such as ``h01``, or a whole number; see the module
        docstring).
    required : every log must have it, and no cell of it may be empty.
    meaning : one sentence, units included.
    minimum : smallest allowed value (numbers only); ``strict`` makes it exclusive.
    nonempty : a string column whose cells may not be empty.
    group : ``"core"`` (required), ``"physical"`` (optional, in the physical
        template), ``"learned"`` (optional, in the template: a physical
        attempt's depth image and grasp, which train the learned policy,
        :func:`learned_inputs`) or ``"sim"`` (written by the simulator).
    example : the template's example cells, one per example row.
    """

    name: str
    type: str
    required: bool
    meaning: str
    minimum: float | None = None
    strict: bool = False
    nonempty: bool = False
    group: str = "physical"
    example: tuple[str, ...] = ()

    @property
    def type_text(self) -> str:
        """Human-readable type with its range, e.g. ``int >= 0``."""
        if self.type == "bool":
            return "bool (1/0, true/false, yes/no)"
        if self.type == "label":
            return "non-empty label (text or whole number)"
        if self.minimum is None:
            return "non-empty str" if self.nonempty else self.type
        op = ">" if self.strict else ">="
        low = int(self.minimum) if float(self.minimum).is_integer() else self.minimum
        return f"{self.type} {op} {low}"


#: The attempt-log format. Order = the template's column order.
COLUMNS: tuple[Column, ...] = (
    Column("policy", "str", True, "policy name (markov, cluster, cache, circle, swap, or your own label)",
           nonempty=True, group="core", example=("markov", "markov", "markov", "swap", "cluster")),
    Column("trial", "label", True, "heap label (e.g. 0, 1, ... or h01); one heap (bin fill) is one trial",
           nonempty=True, group="core", example=("h01", "h01", "h01", "h01", "h02")),
    Column("attempt", "int", True,
           "1, 2, ... in execution order within the trial, no gaps; 0 on the one row of a trial with no "
           "attempts (no grasp found at its first step)",
           minimum=0, group="core", example=("1", "2", "3", "1", "0")),
    Column("success", "bool", True,
           "the attempt lifted an object out of the bin (any case accepted); empty only on an attempt-0 row",
           group="core", example=("0", "0", "1", "1", "")),
    Column("env", "str", False, "environment / setup label; trials are told apart by (env, policy, trial)",
           example=("physical",) * 5),
    Column("gripper", "str", False, "gripper that executed the attempt",
           example=("suction", "suction", "jaw", "suction", "")),
    Column("duration_s", "float", False,
           "seconds the attempt took (planning + execution); a trial's T is their sum. Without it T = attempts x "
           f"T_pick, {METRIC_SETTINGS.t_pick_s:g} s unless --t-pick SECONDS says otherwise",
           minimum=0.0, strict=True, example=("12", "12", "12", "12", "")),
    Column("n_objects", "int", False, "objects in the heap when the trial started, the same on every row; gives POSP",
           minimum=1, example=("12", "12", "12", "12", "12")),
    Column("heap", "str", False, "label of the heap / object set", example=("sfo12",) * 5),
    Column("object", "str", False, "object the gripper was aimed at",
           example=("sponge", "sponge", "sponge", "mug", "")),
    Column("failure_mode", "str", False, "why a failed attempt failed (e.g. Table I's taxonomy); empty on a success",
           example=("porous_surface", "porous_surface", "", "", "")),
    Column("notes", "str", False, "free text",
           example=("", "", "picked with the jaw", "", "no grasp found at the first step")),
    Column("depth_image", "str", False,
           "the attempt's depth image: path, relative to the log's folder, of a .npy 2-D float array (H x W, "
           "metres; NaN or <= 0 = missing) taken before the attempt; with the grasp columns it lets the log train "
           "the learned policy (sfo-repro train-learned --from-csv)", group="learned", example=("",) * 5),
    Column("grasp_row", "float", False, "image row of the grasp centre in depth_image, pixels (0 to H - 1)",
           group="learned", example=("",) * 5),
    Column("grasp_col", "float", False, "image column of the grasp centre in depth_image, pixels (0 to W - 1)",
           group="learned", example=("",) * 5),
    Column("grasp_depth_m", "float", False, "camera depth of the grasp centre, metres (along the optical axis)",
           minimum=0.0, strict=True, group="learned", example=("",) * 5),
    Column("grasp_angle_rad", "float", False,
           "image angle of the jaw's closing axis, radians (atan2 of its d row, d col); 0 or empty for suction",
           group="learned", example=("",) * 5),
    Column("approach_angle_rad", "float", False,
           "angle between the approach direction and the camera's optical axis, radians (0 to pi/2; empty = 0)",
           minimum=0.0, group="learned", example=("",) * 5),
    Column("grasp_width_m", "float", False, "the jaw's planned opening, metres; 0 or empty for suction",
           minimum=0.0, group="learned", example=("",) * 5),
    Column("seed", "int", False, "root seed of the simulated run", minimum=0, group="sim"),
    Column("x", "float", False, "grasp point x, world frame, metres", group="sim"),
    Column("y", "float", False, "grasp point y, world frame, metres", group="sim"),
    Column("z", "float", False, "grasp point z, world frame, metres (bin floor at 0)", group="sim"),
    Column("quality", "float", False,
           "planner's predicted grasp quality (nominally 0 to 1; the simulator writes it on every attempt); "
           "0 to 1 on a row that gives depth_image", group="learned", example=("",) * 5),
    Column("pixel_row", "int", False, "image row of the grasp point, pixels", minimum=0, group="sim"),
    Column("pixel_col", "int", False, "image column of the grasp point, pixels", minimum=0, group="sim"),
    Column("plan_s", "float", False, "planning time of the attempt, seconds (modelled)", minimum=0.0, group="sim"),
    Column("exec_s", "float", False, "execution time of the attempt, seconds (modelled)", minimum=0.0, group="sim"),
    Column("wall_s", "float", False, "wall-clock seconds the simulator spent on the attempt", minimum=0.0, group="sim"),
    Column("end_reason", "str", False, "why the trial ended (e.g. bin empty, 20 failures in a row, no grasp)",
           group="sim"),
    Column("object_id", "int", False, "id in its object set of the object the grasp was aimed at (-1: none)", group="sim"),
    Column("n_candidates", "int", False, "grasp candidates the planner proposed for the attempt, all grippers",
           minimum=0, group="sim"),
    Column("perception", "str", False, "segmentation and tracking of the run: oracle or estimated", group="sim"),
    Column("radius", "float", False, "the run's circle/swap disc radius r, metres", minimum=0.0, strict=True,
           group="sim"),
    Column("min_radius", "float", False, "swap's smallest disc radius r', metres (empty for the other policies)",
           minimum=0.0, strict=True, group="sim"),
    Column("sim_version", "str", False, "SIM_VERSION of the simulator code that made the row", group="sim"),
)

COLUMN_BY_NAME: dict[str, Column] = {c.name: c for c in COLUMNS}
REQUIRED_COLUMNS: tuple[str, ...] = tuple(c.name for c in COLUMNS if c.required)
#: Identify one trial after :func:`load_logs`.
TRIAL_KEYS: tuple[str, ...] = ("source", "env", "policy", "trial")
PARQUET_SUFFIXES: tuple[str, ...] = (".parquet", ".pq")

_TRUE = ("1", "true", "yes")
_FALSE = ("0", "false", "no")
_BOOL_WORDS = {**{w: True for w in _TRUE}, **{w: False for w in _FALSE}}
_FILE = "(file)"  # column name of problems about the file as a whole


#: The columns the top-level README's short table shows (the rest: data/physical/README.md).
README_COLUMNS: tuple[str, ...] = ("policy", "trial", "attempt", "success", "duration_s", "n_objects", "gripper",
                                   "failure_mode", "notes")


def column_table_markdown(names: Sequence[str] | None = None) -> str:
    """The column table as a Markdown table (name, type, required?, meaning):
    every column, or only ``names`` in that order."""
    lines = ["| column | type | required | meaning |", "|---|---|---|---|"]
    for c in (COLUMNS if names is None else [COLUMN_BY_NAME[n] for n in names]):
        extra = " (simulated logs)" if c.group == "sim" else ""
        lines.append(f"| `{c.name}` | {c.type_text} | {'yes' if c.required else 'no'} | {c.meaning}{extra} |")
    return "\n".join(lines) + "\n"


def template_csv() -> str:
    """A physical-trial CSV template: the required, physical and learned
    columns (the learned ones empty), with example rows (three attempts of one Markov trial, one swap attempt, and a
    cluster trial with no attempts: attempt 0, success empty)."""
    cols = [c for c in COLUMNS if c.group != "sim"]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([c.name for c in cols])
    for i in range(len(cols[0].example)):
        writer.writerow([c.example[i] for c in cols])
    return buf.getvalue()


def write_template(path: str | os.PathLike) -> Path:
    """Write :func:`template_csv` to ``path``; an existing file is never replaced."""
    path = Path(path)
    if path.exists():
        raise UserInputError(f"{path} already exists; not overwriting it")
    path.write_text(template_csv(), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------
# problems


def _show(value) -> str:
    """A cell as it appears in a problem line: one line, no surrounding quotes."""
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return ""
    text = str(value)
    return text.replace("\r", "\\r").replace("\n", "\\n")


class _Problems:
    """Collects ``(line, column position, text)`` and renders them sorted."""

    def __init__(self, file: str, header: Sequence[str] = ()):
        self.file = file
        self.order = {name: i for i, name in enumerate(header)}
        self.items: list[tuple[int, int, str]] = []

    def add(self, line: int, column: str, what: str, got) -> None:
        text = f"{self.file}:{line}: column '{column}': {what} (got '{_show(got)}')"
        self.items.append((int(line), self.order.get(column, -1), text))

    def lines(self) -> list[str]:
        return [t for _, _, t in sorted(self.items, key=lambda item: (item[0], item[1]))]


# ---------------------------------------------------------------------------
# reading raw tables


@dataclass(frozen=True, eq=False)
class _RawTable:
    """A log as read, before parsing. ``frame`` holds the cells (strings for
    CSV, typed for Parquet); ``lines`` (n,) int64 the line of each row."""

    frame: pd.DataFrame
    lines: np.ndarray
    header: tuple[str, ...]


def _is_parquet(path: Path) -> bool:
    return path.suffix.lower() in PARQUET_SUFFIXES


def _read_csv_raw(path: Path, out: _Problems) -> _RawTable | None:
    data = path.read_bytes()
    if len(data) == 0:
        out.add(1, REQUIRED_COLUMNS[0], "the file is empty (0 bytes); the header must name "
                + ", ".join(REQUIRED_COLUMNS), "")
        return None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        out.add(1, _FILE, f"not UTF-8 text (byte {exc.start})", "")
        return None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header_row = next(reader)
    except StopIteration:  # only whitespace/newlines
        out.add(1, REQUIRED_COLUMNS[0], "no header line", "")
        return None
    header_line_text = ",".join(header_row)
    header = [h.strip() for h in header_row]
    out.order = {name: i for i, name in enumerate(header)}

    rows: list[list[str]] = []
    lines: list[int] = []
    previous_end = reader.line_num
    for row in reader:
        start, previous_end = previous_end + 1, reader.line_num
        if not any(cell.strip() for cell in row):
            continue  # blank line or a spreadsheet's empty row
        if len(row) != len(header):
            if len(row) < len(header):
                missing = header[len(row)]
                out.add(start, missing, f"the row has {len(row)} fields but the header has {len(header)}",
                        ",".join(row))
            else:
                out.add(start, f"#{len(header) + 1}",
                        f"the row has {len(row)} fields but the header has {len(header)}",
                        ",".join(row[len(header):]))
            continue
        rows.append(row)
        lines.append(start)

    columns = {}
    for j, name in enumerate(header):
        values = [r[j] for r in rows]
        if name == "":
            if any(v.strip() for v in values):
                out.add(1, f"#{j + 1}", "the header cell is empty but rows have values there", header_line_text)
            continue
        if name in columns:
            first = header.index(name) + 1
            out.add(1, name, f"appears twice in the header (fields {first} and {j + 1})", header_line_text)
            continue
        columns[name] = values
    _check_header(list(columns), header_line_text, out)
    if not rows and not out.items:
        out.add(1, REQUIRED_COLUMNS[0], "the header has no attempt rows after it", header_line_text)
    frame = pd.DataFrame({k: pd.Series(v, dtype=object) for k, v in columns.items()})
    return _RawTable(frame, np.asarray(lines, dtype=np.int64), tuple(columns))


def _check_header(names: list[str], header_text: str, out: _Problems) -> None:
    for name in REQUIRED_COLUMNS:
        if name not in names:
            hint = " (is the file ';'-separated? use ',')" if ";" in header_text else ""
            out.add(1, name, f"required column missing from the header{hint}", header_text)


def _read_parquet_raw(path: Path, out: _Problems) -> _RawTable | None:
    if path.stat().st_size == 0:
        out.add(1, REQUIRED_COLUMNS[0], "the file is empty (0 bytes)", "")
        return None
    import pyarrow.parquet as pq

    try:
        frame = pq.read_table(path).to_pandas()
    except Exception as exc:  # noqa: BLE001 -- any reader failure is a format problem
        out.add(1, _FILE, f"not a readable Parquet file ({type(exc).__name__}: {exc})", "")
        return None
    frame = frame.reset_index(drop=True)
    header = tuple(str(c) for c in frame.columns)
    frame.columns = list(header)
    out.order = {name: i for i, name in enumerate(header)}
    _check_header(list(header), ",".join(header), out)
    if len(frame) == 0 and not out.items:
        out.add(1, REQUIRED_COLUMNS[0], "the table has no attempt rows", ",".join(header))
    return _RawTable(frame, np.arange(len(frame), dtype=np.int64) + 2, header)


# ---------------------------------------------------------------------------
# parsing cells


def _text(raw: pd.Series) -> pd.Series:
    """Cells as stripped strings ('' for missing)."""
    return raw.astype(object).where(raw.notna(), "").astype(str).str.strip()


def _numbers(raw: pd.Series) -> tuple[np.ndarray, np.ndarray]:
    """(values float64 with NaN where unparseable or missing, missing bool)."""
    if pd.api.types.is_bool_dtype(raw.dtype) or pd.api.types.is_numeric_dtype(raw.dtype):
        values = raw.astype("float64").to_numpy()
        return values, np.isnan(values)
    text = _text(raw)
    missing = (text == "").to_numpy()
    values = pd.to_numeric(text.where(~missing), errors="coerce").to_numpy(dtype=np.float64)
    return values, missing


def _label_text(raw: pd.Series) -> pd.Series:
    """Trial labels as stripped text; whole numbers of a numeric (Parquet)
    column as their decimal digits ('' for missing)."""
    if pd.api.types.is_numeric_dtype(raw.dtype) and not pd.api.types.is_bool_dtype(raw.dtype):
        v = raw.astype("float64")
        whole = np.isfinite(v) & (v == np.floor(v.where(np.isfinite(v), 0.0)))
        return pd.Series(np.where(whole, v.where(whole, 0).astype(np.int64).astype(str),
                                  raw.astype(str).where(raw.notna(), "")), index=raw.index, dtype=object)
    return _text(raw)


def _parse(col: Column, raw: pd.Series, lines: np.ndarray, out: _Problems,
           may_be_empty: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Parse one column; report bad cells. Returns (values, ok) where ``ok``
    marks cells that hold a valid, non-missing value.

    values : (n,) object (str, label), float64 (int, float) or bool.
    may_be_empty : (n,) bool, rows where a required column may be empty
        (``success`` on an attempt-0 row).
    """
    n = len(raw)
    if col.type == "label":
        text = _label_text(raw)
        values = text.to_numpy(dtype=object)
        ok = (text != "").to_numpy()
        for i in np.flatnonzero(~ok):
            out.add(lines[i], col.name, "empty; every row needs a value (a label such as 0 or h01)", raw.iloc[i])
        return values, ok

    if col.type == "str":
        text = _text(raw)
        values = text.to_numpy(dtype=object)
        ok = (text != "").to_numpy()
        bad_missing = ~ok if (col.required or col.nonempty) else np.zeros(n, bool)
        for i in np.flatnonzero(bad_missing):
            out.add(lines[i], col.name, "empty; every row needs a value", raw.iloc[i])
        return values, ok

    if col.type == "bool":
        if pd.api.types.is_bool_dtype(raw.dtype):
            values = raw.to_numpy(dtype=bool)
            return values, np.ones(n, bool)
        if pd.api.types.is_numeric_dtype(raw.dtype):
            num = raw.astype("float64").to_numpy()
            missing = np.isnan(num)
            mapped = np.where(num == 1, 1.0, np.where(num == 0, 0.0, np.nan))
        else:
            text = _text(raw)
            missing = (text == "").to_numpy()
            mapped = text.str.lower().map(_BOOL_WORDS).astype("float64").to_numpy()
        bad = ~missing & np.isnan(mapped)
        for i in np.flatnonzero(bad):
            out.add(lines[i], col.name, "not a yes/no value; use 1/0, true/false or yes/no", raw.iloc[i])
        if col.required:
            allowed = np.zeros(n, bool) if may_be_empty is None else may_be_empty
            for i in np.flatnonzero(missing & ~allowed):
                out.add(lines[i], col.name, "empty; every attempt needs a value (only an attempt-0 row, a trial "
                        "with no attempts, leaves it empty)", raw.iloc[i])
            for i in np.flatnonzero(~missing & allowed):
                out.add(lines[i], col.name, "must be empty on attempt 0 (a trial with no attempts)", raw.iloc[i])
        ok = ~np.isnan(mapped)
        return np.where(ok, mapped == 1.0, False), ok

    values, missing = _numbers(raw)
    finite = np.isfinite(values)
    if col.type == "int":
        bad_type = ~missing & ~(finite & (values == np.floor(np.where(finite, values, 0.0))))
        kind = "not a whole number"
    else:
        bad_type = ~missing & ~finite
        kind = "not a finite number"
    for i in np.flatnonzero(bad_type):
        out.add(lines[i], col.name, kind, raw.iloc[i])
    ok = ~missing & ~bad_type
    if col.minimum is not None:
        with np.errstate(invalid="ignore"):
            low = values <= col.minimum if col.strict else values < col.minimum
        bad_range = ok & low
        for i in np.flatnonzero(bad_range):
            out.add(lines[i], col.name, f"must be {col.type_text.split(' ', 1)[1]}", raw.iloc[i])
        ok &= ~bad_range
    if col.required:
        for i in np.flatnonzero(missing):
            out.add(lines[i], col.name, "empty; every row needs a value", raw.iloc[i])
    return values, ok


# ---------------------------------------------------------------------------
# cross-row checks


def _trial_text(env: str, policy: str, trial) -> str:
    where = f"env '{env}', " if env else ""
    return f"trial ({where}policy '{policy}', trial {trial})"


def _cross_row_checks(parsed: dict[str, np.ndarray], ok: dict[str, np.ndarray], lines: np.ndarray,
                      raw: pd.DataFrame, out: _Problems) -> None:
    keyed = ok["policy"] & ok["trial"] & ok["attempt"]
    n = len(lines)
    env = parsed["env"] if "env" in parsed else np.full(n, "", dtype=object)
    t = pd.DataFrame({
        "env": env, "policy": parsed["policy"], "trial": parsed["trial"], "attempt": parsed["attempt"],
        "line": lines, "pos": np.arange(n),
    })[keyed]
    if t.empty:
        return
    t["attempt"] = t["attempt"].astype(np.int64)
    tkeys = ["env", "policy", "trial"]

    # attempt 0 (a trial with no attempts) must be its trial's only row
    zero = t["attempt"] == 0
    if zero.any():
        size = t.groupby(tkeys, sort=False)["attempt"].transform("size")
        first_other = t[~zero].groupby(tkeys, sort=False)["line"].min()
        for _, row in t[zero & (size > 1)].iterrows():
            key = (row["env"], row["policy"], row["trial"])
            other = first_other.get(key)
            where = f" (an attempt is on line {int(other)})" if other is not None else " (it appears twice)"
            out.add(row["line"], "attempt", f"attempt 0 marks a trial with no attempts, but "
                    f"{_trial_text(*key)} has other rows{where}", raw["attempt"].iloc[row["pos"]])
        t = t[~(zero & (size > 1))] if (zero & (size > 1)).any() else t

    # duplicates: report every repeat, naming the first line
    dup = t.duplicated(tkeys + ["attempt"], keep=False)
    if dup.any():
        for _, g in t[dup].sort_values("line").groupby(tkeys + ["attempt"], sort=False):
            first = int(g["line"].iloc[0])
            for line, pos in zip(g["line"].iloc[1:], g["pos"].iloc[1:]):
                e, p, tr, a = g.iloc[0][["env", "policy", "trial", "attempt"]]
                out.add(line, "attempt", f"attempt {a} of {_trial_text(e, p, tr)} appears twice, "
                        f"on lines {first} and {int(line)}", raw["attempt"].iloc[pos])

    # gaps in numbering (each attempt number counted once; a lone attempt 0 is a whole trial)
    u = t[t["attempt"] > 0].drop_duplicates(tkeys + ["attempt"]).sort_values(tkeys + ["attempt"], kind="stable")
    prev = u.groupby(tkeys, sort=False)["attempt"].shift(1)
    first_row = prev.isna().to_numpy()
    a = u["attempt"].to_numpy()
    prev_a = prev.fillna(0).to_numpy(dtype=np.int64)
    bad_start = first_row & (a != 1)
    bad_jump = ~first_row & (a != prev_a + 1)
    for i in np.flatnonzero(bad_start | bad_jump):
        row = u.iloc[i]
        trial = _trial_text(row["env"], row["policy"], row["trial"])
        if bad_start[i]:
            what = f"numbering of {trial} starts at {a[i]}, not 1"
        else:
            missing = f"{prev_a[i] + 1}" if a[i] == prev_a[i] + 2 else f"{prev_a[i] + 1}..{a[i] - 1}"
            what = f"attempt {missing} of {trial} missing (jumps from {prev_a[i]} to {a[i]})"
        out.add(row["line"], "attempt", what, raw["attempt"].iloc[row["pos"]])

    # n_objects constant within a trial (reference: the trial's first line)
    if "n_objects" in parsed:
        nobj = np.where(ok["n_objects"], parsed["n_objects"], np.nan)
        t["n_objects"] = nobj[t["pos"].to_numpy()]
        by_line = t.sort_values("line", kind="stable")
        ref = by_line.groupby(tkeys, sort=False)[["n_objects", "line"]].transform("first")
        differs = ~((by_line["n_objects"] == ref["n_objects"]) |
                    (by_line["n_objects"].isna() & ref["n_objects"].isna()))
        # a cell that failed to parse was reported already
        parsed_or_empty = ok["n_objects"][by_line["pos"].to_numpy()] | (
            _text(raw["n_objects"]).to_numpy()[by_line["pos"].to_numpy()] == "")
        for i in np.flatnonzero(differs.to_numpy() & parsed_or_empty):
            row = by_line.iloc[i]
            r = ref.iloc[i]
            ref_value = "empty" if np.isnan(r["n_objects"]) else str(int(r["n_objects"]))
            out.add(row["line"], "n_objects",
                    f"varies within {_trial_text(row['env'], row['policy'], row['trial'])}: "
                    f"{ref_value} on line {int(r['line'])}", raw["n_objects"].iloc[row["pos"]])

        # more successes than objects (reported at the first excess success)
        if ok["success"].any():
            s = t.assign(success=np.where(ok["success"], parsed["success"], False)[t["pos"].to_numpy()])
            s = s.sort_values(tkeys + ["attempt", "line"], kind="stable")
            s["cum"] = s.groupby(tkeys, sort=False)["success"].cumsum()
            s["limit"] = s.groupby(tkeys, sort=False)["n_objects"].transform("first")
            over = s["success"] & (s["cum"] == s["limit"] + 1)
            for _, row in s[over].iterrows():
                total = int(s.loc[(s["env"] == row["env"]) & (s["policy"] == row["policy"]) &
                                  (s["trial"] == row["trial"]), "success"].sum())
                out.add(row["line"], "success",
                        f"{_trial_text(row['env'], row['policy'], row['trial'])} has {total} successes, "
                        f"more than n_objects = {int(row['limit'])}", raw["success"].iloc[row["pos"]])


def _failure_mode_check(parsed, ok, lines, raw, out) -> None:
    if "failure_mode" not in parsed:
        return
    bad = ok["success"] & parsed["success"].astype(bool) & ok["failure_mode"]
    for i in np.flatnonzero(bad):
        out.add(lines[i], "failure_mode", "set on a successful attempt (leave it empty)",
                raw["failure_mode"].iloc[i])


# ---------------------------------------------------------------------------
# the learned group: a physical attempt's depth image and grasp


#: Columns that, given on a row, make it an attempt the learned policy can train on.
LEARNED_TRIGGERS: tuple[str, ...] = tuple(c.name for c in COLUMNS if c.group == "learned" and c.name != "quality")
#: What such a row must then give (the rest of the group defaults to 0).
LEARNED_REQUIRED: tuple[str, ...] = ("depth_image", "grasp_row", "grasp_col", "grasp_depth_m", "quality", "gripper")


def _depth_image_shape(path: Path) -> tuple[tuple[int, int] | None, str]:
    """(shape, '') of a loadable 2-D float ``.npy`` image, or (None, what is wrong).
    Reads the header only (memory-mapped)."""
    if not path.is_file():
        return None, f"no such file: {path}"
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 -- any reader failure is a format problem
        return None, f"{path} is not a NumPy .npy array ({type(exc).__name__}: {exc})"
    if not isinstance(arr, np.ndarray):  # an .npz archive
        arr.close()
        return None, f"{path} is a .npz archive; save one array with numpy.save"
    shape, dtype = arr.shape, arr.dtype
    del arr
    if len(shape) != 2 or not np.issubdtype(dtype, np.floating) or 0 in shape:
        return None, (f"{path} must hold a non-empty 2-D float array (H x W, metres), not a "
                      f"{'x'.join(map(str, shape)) or 'scalar'} {dtype} array")
    return (int(shape[0]), int(shape[1])), ""


def _learned_check(parsed, ok, lines, raw: pd.DataFrame, out: _Problems, base_dir: Path) -> None:
    """The learned group's rules (module docstring): all-or-nothing per row,
    the image exists and is a 2-D float array, the grasp centre lies inside it,
    quality in [0, 1], the approach angle in [0, pi/2]."""
    present = [c for c in LEARNED_TRIGGERS if c in raw]
    if not present:
        return
    cells = {c: _text(raw[c]).to_numpy() for c in present}
    given = np.zeros(len(lines), bool)
    for c in present:
        given |= cells[c] != ""
    if not given.any():
        return
    attempt0 = ok["attempt"] & (np.where(ok["attempt"], parsed["attempt"], -1) == 0)
    for i in np.flatnonzero(given & attempt0):
        c = next(c for c in present if cells[c][i] != "")
        out.add(lines[i], c, "set on an attempt-0 row (a trial with no attempts has no grasp); leave it empty",
                raw[c].iloc[i])
    rows = given & ~attempt0
    first = int(lines[np.flatnonzero(rows)[0]]) if rows.any() else None
    need = ", ".join(LEARNED_REQUIRED)
    for c in LEARNED_REQUIRED:
        if c not in raw:
            if first is not None:
                out.add(1, c, f"missing from the header, but rows give the learned columns (first on line {first}), "
                        f"and each such row needs {need}", ",".join(raw.columns))
            continue
        for i in np.flatnonzero(rows & (_text(raw[c]).to_numpy() == "")):
            named = ", ".join(x for x in present if cells[x][i] != "")
            out.add(lines[i], c, f"empty, but the row gives {named}: a row with the learned columns needs {need}",
                    raw[c].iloc[i])
    if "quality" in parsed:
        q = parsed["quality"]
        with np.errstate(invalid="ignore"):
            bad = rows & ok["quality"] & ((q < 0) | (q > 1))
        for i in np.flatnonzero(bad):
            out.add(lines[i], "quality", "must be between 0 and 1 on a row with the learned columns (the planner's "
                    "predicted success probability)", raw["quality"].iloc[i])
    if "approach_angle_rad" in parsed:
        a = parsed["approach_angle_rad"]
        with np.errstate(invalid="ignore"):
            bad = ok["approach_angle_rad"] & (a > np.pi / 2)
        for i in np.flatnonzero(bad):
            out.add(lines[i], "approach_angle_rad", "must be between 0 and pi/2 (1.5708) radians",
                    raw["approach_angle_rad"].iloc[i])
    if "depth_image" not in parsed:
        return
    shapes: dict[Path, tuple[tuple[int, int] | None, str]] = {}
    for i in np.flatnonzero(ok["depth_image"] & ~attempt0):
        path = base_dir / parsed["depth_image"][i]
        if path not in shapes:
            shapes[path] = _depth_image_shape(path)
        shape, what = shapes[path]
        if shape is None:
            out.add(lines[i], "depth_image", what, raw["depth_image"].iloc[i])
            continue
        for c, size, axis in (("grasp_row", shape[0], "rows"), ("grasp_col", shape[1], "columns")):
            if c in parsed and ok[c][i] and not 0 <= parsed[c][i] <= size - 1:
                out.add(lines[i], c, f"the grasp centre lies outside the depth image ({axis} 0 to {size - 1} of "
                        f"{path.name}, {shape[0]} x {shape[1]})", raw[c].iloc[i])


# ---------------------------------------------------------------------------
# the public reading API


def _trial_labels(labels: pd.Series) -> pd.Series:
    """int64 when every label is a whole number without sign or leading
    zeros, else the labels as text (module docstring)."""
    text = labels.astype(str)
    if len(text) and text.str.fullmatch(r"0|[1-9][0-9]{0,17}").all():
        return text.astype(np.int64)
    return text.astype(object)


def _typed_frame(raw: _RawTable, parsed: dict[str, np.ndarray]) -> pd.DataFrame:
    """The validated log with normalised dtypes (known columns typed, unknown
    ones as read)."""
    frame = raw.frame.copy()
    for name, values in parsed.items():
        col = COLUMN_BY_NAME[name]
        if col.type == "bool":
            frame[name] = values.astype(bool)
        elif col.type == "int":
            gaps = np.isnan(values)
            frame[name] = (values.astype(np.int64) if not gaps.any()
                           else pd.arrays.IntegerArray(np.where(gaps, 0, values).astype(np.int64), gaps))
        elif col.type == "float":
            frame[name] = values.astype(np.float64)
        elif col.type == "label":
            frame[name] = _trial_labels(pd.Series(values, dtype=object))
        else:
            frame[name] = pd.Series(values, dtype=object).where(lambda s: s != "", None)
    if "policy" in frame:
        frame["policy"] = frame["policy"].astype(str)
    frame["env"] = frame["env"].fillna("").astype(str) if "env" in frame else ""
    return frame


def _read(path: Path, parquet: bool | None = None,
          image_dir: Path | None = None) -> tuple[pd.DataFrame | None, list[str], np.ndarray]:
    """(typed frame or None, problems, lines). ``parquet=None`` decides by suffix;
    relative ``depth_image`` paths start from ``image_dir`` (None: the file's folder)."""
    out = _Problems(str(path))
    parquet = _is_parquet(path) if parquet is None else parquet
    raw = _read_parquet_raw(path, out) if parquet else _read_csv_raw(path, out)
    if raw is None or any(name not in raw.frame for name in REQUIRED_COLUMNS):
        return None, out.lines(), np.zeros(0, np.int64)
    parsed, ok = {}, {}
    for name in raw.frame.columns:
        if name in COLUMN_BY_NAME and name != "success":
            parsed[name], ok[name] = _parse(COLUMN_BY_NAME[name], raw.frame[name], raw.lines, out)
    no_attempts = ok["attempt"] & (np.where(ok["attempt"], parsed["attempt"], -1) == 0)
    parsed["success"], ok["success"] = _parse(COLUMN_BY_NAME["success"], raw.frame["success"], raw.lines, out,
                                              may_be_empty=no_attempts)
    _cross_row_checks(parsed, ok, raw.lines, raw.frame, out)
    _failure_mode_check(parsed, ok, raw.lines, raw.frame, out)
    _learned_check(parsed, ok, raw.lines, raw.frame, out, path.parent if image_dir is None else Path(image_dir))
    problems = out.lines()
    if problems:
        return None, problems, raw.lines
    return _typed_frame(raw, parsed), [], raw.lines


def _existing_file(path) -> Path:
    path = Path(path)
    if not path.exists():
        raise UserInputError(f"{path}: no such file")
    if path.is_dir():
        raise UserInputError(f"{path} is a directory, expected a CSV or Parquet file")
    return path


def read_attempt_log(path: str | os.PathLike) -> pd.DataFrame:
    """Read and validate one attempt log (CSV or Parquet).

    Returns a DataFrame with one row per attempt, in file order: ``policy``
    str, ``trial`` int64 or text (module docstring), ``attempt`` int64
    (0 on the row of a trial with no attempts), ``success`` bool, ``env`` str ('' when
    the file has none), other known columns typed (int columns with empty
    cells as pandas ``Int64``), unknown columns as read. The file is never
    modified.

    Raises :class:`~sfo_repro.errors.LogFormatError` listing every problem,
    :class:`~sfo_repro.errors.UserInputError` if the path does not exist.
    """
    frame, problems, _ = _read(_existing_file(path))
    if problems:
        raise LogFormatError(problems)
    return frame


def _log_files(path: Path) -> list[Path]:
    """A file, or the Parquet files under a directory (recursively, skipping
    names that start with '.' or end in '.tmp'). A run directory (it holds
    ``run.json`` and ``log/``, :mod:`sfo_repro.run.store`) is read from its
    per-trial files under ``log/`` only: its ``log.parquet`` is a cache of
    the same rows and would count every attempt twice."""
    if not path.exists():
        raise UserInputError(f"{path}: no such file or directory")
    if not path.is_dir():
        return [path]
    root = path / "log" if (path / "run.json").is_file() and (path / "log").is_dir() else path
    files = sorted(p for p in root.rglob("*.parquet")
                   if p.is_file() and not p.name.startswith(".") and not p.name.endswith(".tmp"))
    if not files:
        raise UserInputError(f"{path}: the directory holds no .parquet attempt logs")
    return files


def validate_files(paths: Iterable[str | os.PathLike], *, image_dir: str | os.PathLike | None = None) -> list[str]:
    """Every problem of every file (directories: their Parquet files), as
    ``FILE:LINE: column 'name': what is wrong (got 'value')`` lines; an empty
    list means all files are valid. ``image_dir``: the folder relative
    ``depth_image`` paths start from (None: each file's own folder; a file
    about to be copied elsewhere is checked against its destination)."""
    problems: list[str] = []
    for path in paths:
        for file in _log_files(Path(path)):
            problems.extend(_read(file, image_dir=None if image_dir is None else Path(image_dir))[1])
    return problems


def summarize_file(path: str | os.PathLike) -> tuple[int, int]:
    """(number of trials, number of attempts) of a valid log file or run directory."""
    frame = load_logs([path])
    return int(frame.groupby(list(TRIAL_KEYS), sort=False).ngroups), int((frame["attempt"] > 0).sum())


def _split_trials(placed) -> list[str]:
    """Problems for attempts that occur in two files of one directory."""
    keys = ["env", "policy", "trial", "attempt"]
    allrows = pd.concat([f[keys].assign(_file=str(file), _line=lines) for file, f, lines in placed],
                        ignore_index=True)
    dup = allrows.duplicated(keys, keep=False)
    out = []
    for _, g in allrows[dup].groupby(keys, sort=False):
        first_file, first_line = g["_file"].iloc[0], int(g["_line"].iloc[0])
        env, policy, trial, attempt = g.iloc[0][keys]
        for file, line in zip(g["_file"].iloc[1:], g["_line"].iloc[1:]):
            out.append(f"{file}:{int(line)}: column 'attempt': attempt {attempt} of "
                       f"{_trial_text(env, policy, trial)} is also on {first_file}:{first_line} (got '{attempt}')")
    return out


def load_logs(paths: Iterable[str | os.PathLike]) -> pd.DataFrame:
    """Read, validate and concatenate attempt logs.

    paths : CSV files, Parquet files, and directories (every ``*.parquet``
        under it, recursively, ignoring names that start with ``.`` or end
        in ``.tmp``; a run's ``--out`` directory: its per-trial files under
        ``log/``, not the ``log.parquet`` cache).

    Returns one row per attempt with a ``source`` column (the file for a file
    input, the directory for a directory input), ``env`` ('' when absent),
    ``success`` bool, sorted by ``(source, env, policy, trial, attempt)``
    whatever the input order, index 0..n-1. Raises
    :class:`~sfo_repro.errors.LogFormatError` with every problem of every file
    (including the same attempt of a trial in two files of one directory).
    """
    frames, problems = [], []
    for path in paths:
        path = Path(path)
        placed = []  # (file, frame, lines) of a directory, to find a trial split over two files
        for file in _log_files(path):
            frame, file_problems, lines = _read(file)
            problems.extend(file_problems)
            if frame is None:
                continue
            placed.append((file, frame, lines))
            frames.append(frame.assign(source=str(path)))
        if path.is_dir() and len(placed) > 1:
            problems.extend(_split_trials(placed))
    if problems:
        raise LogFormatError(problems)
    if not frames:
        raise UserInputError("no attempt logs given")
    if any(not pd.api.types.is_integer_dtype(f["trial"].dtype) for f in frames):
        frames = [f.assign(trial=f["trial"].astype(str).astype(object)) for f in frames]
    df = pd.concat(frames, ignore_index=True, sort=False)
    df["success"] = df["success"].astype(bool)
    df["attempt"] = df["attempt"].astype(np.int64)
    df["env"] = df["env"].fillna("").astype(str)
    df["policy"] = df["policy"].astype(str)
    df["source"] = df["source"].astype(str)
    df = df.sort_values(list(TRIAL_KEYS) + ["attempt"], kind="stable").reset_index(drop=True)
    front = list(TRIAL_KEYS) + ["attempt", "success"]
    return df[front + [c for c in df.columns if c not in front]]


def write_parquet(df: pd.DataFrame, path: str | os.PathLike, *, overwrite: bool = False,
                  validate: bool = True) -> Path:
    """Write an attempt log as Parquet, atomically (a temporary file in the same
    directory, then :func:`os.replace`), so readers never see half a file.

    overwrite : replace an existing ``path``; otherwise an existing file is an error.
    validate : check the written file with the same validator as users' logs
        and remove it (raising :class:`LogFormatError`) if it does not pass.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    if path.exists() and not overwrite:
        raise UserInputError(f"{path} already exists; not overwriting it")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp)
        if validate:
            problems = [p.replace(str(tmp), str(path), 1) for p in _read(tmp, parquet=True)[1]]
            if problems:
                raise LogFormatError(problems)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


# ---------------------------------------------------------------------------
# a physical log as the learned policy's experience


def _has_learned(log: pd.DataFrame) -> np.ndarray:
    """(n,) bool: rows that hold the learned group (an attempt with its depth image)."""
    if "depth_image" not in log:
        return np.zeros(len(log), bool)
    text = log["depth_image"].astype(object).where(log["depth_image"].notna(), "").astype(str).str.strip()
    return ((text != "") & (log["attempt"].to_numpy() > 0)).to_numpy()


def learned_grippers(log: pd.DataFrame, env_grippers: Sequence[str] = ()) -> tuple[tuple[str, ...], str]:
    """The grippers of the one-hot of a log's learned rows, and where they come
    from: ``env_grippers`` in their order (``"env"``) when every gripper of
    those rows is one of them, so that a policy of that environment reads the
    same feature columns; otherwise the rows' distinct names, sorted (``"log"``)."""
    used = sorted({str(g) for g in log.loc[_has_learned(log), "gripper"]} if "gripper" in log else set())
    if used and set(used) <= set(env_grippers):
        return tuple(env_grippers), "env"
    return tuple(used), "log"


def learned_inputs(log: pd.DataFrame, base_dir: str | os.PathLike | None, grippers: Sequence[str], *,
                   progress: bool = False) -> dict[str, np.ndarray]:
    """The learned policy's experience from a validated log's attempts that
    hold the learned group (``depth_image`` ... ``quality``; other rows are
    skipped), in the arrays :func:`sfo_repro.studies.learned.train_correction`
    reads.

    log : :func:`load_logs` / :func:`read_attempt_log` output.
    base_dir : the folder relative ``depth_image`` paths start from; ``None``:
        the folder of each row's ``source`` file (a directory ``source``:
        the directory itself).
    grippers : the one-hot's gripper names, in order (:func:`learned_grippers`).

    Returns ``X`` (n, F) float64 (:func:`~sfo_repro.policies.learned.grasp_features`:
    the image's missing pixels, NaN or <= 0, read as its largest valid depth),
    ``U`` (n, 256) the look-alike vectors, ``gripper`` (n,) int64 index into
    ``grippers``, ``logit_q`` (n,) the log-odds of ``quality``, ``reward`` (n,)
    0/1 float64, ``trial`` (n,) int64 heap index 0, 1, ... per trial
    (:data:`TRIAL_KEYS` present in ``log``) in order of first appearance.
    Raises :class:`UserInputError` if no row holds the group, a row's gripper
    is not in ``grippers``, or an image holds no valid depth.
    """
    from sfo_repro.policies.learned import grasp_features, logit
    from sfo_repro.progress import tqdm

    has = _has_learned(log)
    if not has.any():
        raise UserInputError(
            f"none of the log's {int((log['attempt'] > 0).sum())} attempts gives the learned columns "
            f"({', '.join(LEARNED_REQUIRED)}), which training the learned policy needs (data/physical/README.md, "
            "'Train the learned policy')")
    sub = log.loc[has].reset_index(drop=True)
    grippers = tuple(grippers)
    unknown = sorted({str(g) for g in sub["gripper"]} - set(grippers)) if "gripper" in sub else ["(no gripper column)"]
    if unknown:
        raise UserInputError(f"gripper(s) {', '.join(unknown)} of the log are not among the grippers {grippers}")
    if base_dir is None and "source" not in sub:
        raise UserInputError("the log has no source column: give the folder relative depth_image paths start from")

    def image_path(text: str, source) -> Path:
        p = Path(text.strip())
        if p.is_absolute():
            return p
        if base_dir is not None:
            return Path(base_dir) / p
        src = Path(source)
        return (src if src.is_dir() else src.parent) / p

    def zero(name: str) -> np.ndarray:
        if name not in sub:
            return np.zeros(len(sub))
        return np.nan_to_num(sub[name].astype("float64").to_numpy(), nan=0.0)

    angle, approach, width = zero("grasp_angle_rad"), zero("approach_angle_rad"), zero("grasp_width_m")
    rows = sub["grasp_row"].astype("float64").to_numpy()
    cols = sub["grasp_col"].astype("float64").to_numpy()
    depth_m = sub["grasp_depth_m"].astype("float64").to_numpy()
    quality = sub["quality"].astype("float64").to_numpy()
    g_index = np.array([grippers.index(str(g)) for g in sub["gripper"]], np.int64)
    sources = sub["source"].to_numpy() if "source" in sub else [None] * len(sub)
    paths = [image_path(str(t), s) for t, s in zip(sub["depth_image"], sources)]
    xs, us = [], []
    current, image, fill = None, None, 0.0
    for i in tqdm(range(len(sub)), desc="depth images", unit="attempt", disable=not progress, leave=False):
        if paths[i] != current:
            current = paths[i]
            image = np.array(np.load(current, allow_pickle=False), dtype=np.float64)
            image[~(np.isfinite(image) & (image > 0))] = np.nan
            if not np.isfinite(image).any():
                raise UserInputError(f"{current}: the depth image holds no valid depth (every pixel NaN or <= 0)")
            fill = float(np.nanmax(image))
        x, u = grasp_features(image, fill, (rows[i], cols[i]), angle[i], depth_m[i], quality=quality[i],
                              approach_angle=approach[i], width=width[i], gripper=g_index[i],
                              n_grippers=len(grippers))
        xs.append(x)
        us.append(u)
    keys = [k for k in TRIAL_KEYS if k in sub]
    return {"X": np.stack(xs), "U": np.stack(us), "gripper": g_index, "logit_q": logit(quality),
            "reward": sub["success"].to_numpy(bool).astype(np.float64),
            "trial": sub.groupby(keys, sort=False).ngroup().to_numpy(np.int64)}
