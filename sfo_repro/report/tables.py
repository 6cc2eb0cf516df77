"""Table builders: Table I (failure taxonomy), Table II (simulation results),
Table III (circle radius) and the Fig. 5 table, each with the paper's printed
value beside ours and a 95 % bootstrap interval that resamples whole trials.

Point estimates come from :func:`sfo_repro.metrics.compute_metrics` (the one
implementation of SFR, MSL, MPPH, POSP, reliability); intervals:

- SFR, MPPH, POSP: :func:`sfo_repro.stats.bootstrap_mean` over the per-trial
  values (SFR's undefined r = 0 trials are resampled but left out of each
  resample's mean, as in :mod:`sfo_repro.stats`);
- reliability (sum r / sum attempts, a ratio of sums) and MSL (the median of
  the failure-run lengths pooled over the group's trials): the same
  percentile bootstrap over trials (:func:`sfo_repro.stats.bootstrap_ratio_of_sums`,
  :func:`bootstrap_pooled_quantile`) because they are not means of per-trial
  values. A resample draws trials with replacement and pools *their* runs, so
  the interval reflects between-heap variation, not run-to-run.

Choices (pinned by ``tests/test_report.py``):

- Table I's "% of total" is ours rounded to 0.1 %; a printed percentage that
  differs from the exact value by >= 1 percentage point is flagged
  ``misprint`` (the source prints 6 / 51 = 11.8 % as 13 %), one that differs
  by more than 0.5 (so cannot be its rounding) ``rounding`` (12 / 51 =
  23.53 % printed 23 %).
- The simulated Table I maps our labels onto the paper's rows by name
  (grippers: names starting ``suction`` -> Suction, ``jaw`` -> Parallel
  Jaw); labels Table I lacks (``gripper_type``, ``gripper_placement`` = the
  coded SFO failures, ``width_exceeded``, ``missed_object``) get their own
  rows with a note, and only when they occur.
- The paper prints no reliability per cell of Table II; the text bounds it
  (EGAD non-Markov > 0.85, SFO < 0.50 for every policy), shown as text in
  ``reliability_paper``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from sfo_repro import paper
from sfo_repro.errors import UserInputError
from sfo_repro.metrics import METRICS, SETTINGS as METRIC_SETTINGS, compute_metrics, per_trial_table
from sfo_repro.paths import data_dir
from sfo_repro.rng import as_generator
from sfo_repro.stats import (
    SETTINGS as STATS_SETTINGS, bootstrap_mean, bootstrap_ratio_of_sums, percentile_interval, resample_chunks,
)


@dataclass(frozen=True)
class TableSettings:
    """Fixed choices of the tables.

    level : two-sided level of every interval.
    chunk_cells : bootstrap index-matrix cells per chunk (memory bound).
    misprint_pp : |printed - ours| (percentage points) at or above which a
        Table I percentage is flagged ``misprint``.
    rounding_pp : above this (and below ``misprint_pp``) it is ``rounding``:
        the printed integer is not a rounding of our value.
    percent_decimals : decimals of our Table I percentages.
    """

    level: float = STATS_SETTINGS.level
    chunk_cells: int = 2_000_000
    misprint_pp: float = 1.0
    rounding_pp: float = 0.5
    percent_decimals: int = 1


SETTINGS = TableSettings()

#: Table I's rows, in the paper's order: (section, failure type).
TABLE1_ROWS = (
    ("gripper", "parallel_jaw"), ("gripper", "suction"),
    ("suction", "edge_contact"), ("suction", "uneven_surface"), ("suction", "porous_surface"),
    ("suction", "broken_seal"), ("suction", "grasp_interference"),
    ("parallel_jaw", "insufficient_friction"), ("parallel_jaw", "grasp_interference"),
)
#: Our labels that Table I has no row for, with the note printed beside them.
EXTRA_LABELS = {
    "gripper_type": "coded SFO failure: object made ungraspable for this gripper (no Table I row)",
    "gripper_placement": "coded SFO failure: grasp on a coded bad patch (no Table I row)",
    "width_exceeded": "object wider than the jaw opening (no Table I row)",
    "missed_object": "grasp touched no object, from execution noise (no Table I row)",
}
TABLE1_COLUMNS = ("section", "failure_type", "count", "percent", "denominator", "paper_count",
                  "paper_percent", "flag", "note")
#: Metrics of Tables II and III, in column order (the registry's).
TABLE_METRICS = tuple(METRICS)


# ---------------------------------------------------------------------------
# Table I


def _percent(count: int, total: int) -> float:
    return round(100.0 * count / total, SETTINGS.percent_decimals) if total else float("nan")


def _flag(exact: float, printed) -> str:
    """Compare a printed integer percentage with the exact one (unrounded)."""
    if printed is None or (isinstance(printed, float) and math.isnan(printed)) or math.isnan(exact):
        return ""
    shown = round(exact, SETTINGS.percent_decimals)
    gap = abs(float(printed) - exact)
    if gap >= SETTINGS.misprint_pp - 1e-9:
        return f"misprint: printed {printed} %, {shown} % here"
    if gap > SETTINGS.rounding_pp + 1e-9:
        return f"rounding: printed {printed} %, {shown} % rounds to {int(math.floor(exact + 0.5))} %"
    return ""


def _taxonomy(failures: pd.DataFrame, paper_counts: dict | None, printed: dict | None,
              notes: dict[str, str] | None) -> pd.DataFrame:
    """Rows of a Table I layout from (gripper, failure_mode) per failure."""
    by_gripper = failures["gripper"].value_counts()
    by_mode = failures.groupby(["gripper", "failure_mode"]).size()
    total = len(failures)
    rows = []
    seen = set()

    def add(section, ftype, count, denom, note=""):
        pc = (paper_counts or {}).get((section, ftype))
        pp = (printed or {}).get(section, {}).get(ftype)
        pct = _percent(int(count), int(denom))
        exact = 100.0 * int(count) / int(denom) if denom else float("nan")
        rows.append(dict(section=section, failure_type=ftype, count=int(count), percent=pct,
                         denominator=int(denom), paper_count=pc if pc is not None else np.nan,
                         paper_percent=float(pp) if pp is not None else np.nan,
                         flag=_flag(exact, pp), note=note))
        seen.add((section, ftype))

    for section, ftype in TABLE1_ROWS:
        if section == "gripper":
            add(section, ftype, by_gripper.get(ftype, 0), total)
        else:
            add(section, ftype, by_mode.get((section, ftype), 0), by_gripper.get(section, 0))
    for (section, ftype), count in by_mode.items():
        if (section, ftype) not in seen:
            add(section, ftype, count, by_gripper.get(section, 0), (notes or {}).get(ftype, "no Table I row"))
    out = pd.DataFrame(rows, columns=list(TABLE1_COLUMNS))
    order = {"gripper": 0, "suction": 1, "parallel_jaw": 2}
    out["_s"] = out["section"].map(lambda s: order.get(s, 3))
    return out.sort_values("_s", kind="stable").drop(columns="_s").reset_index(drop=True)


def _table1_paper(failures_csv: Path, meta_json: Path) -> tuple[pd.DataFrame, dict, dict]:
    failures = pd.read_csv(failures_csv)
    missing = {"gripper", "failure_mode"} - set(failures.columns)
    if missing:
        raise UserInputError(f"{failures_csv}: missing column(s) {', '.join(sorted(missing))}")
    meta = json.loads(Path(meta_json).read_text())
    counts = {("gripper", g): int(n) for g, n in failures["gripper"].value_counts().items()}
    counts.update({k: int(n) for k, n in failures.groupby(["gripper", "failure_mode"]).size().items()})
    return failures, counts, meta["printed_percent"]


def table1(failures_csv: str | Path | None = None, meta_json: str | Path | None = None) -> pd.DataFrame:
    """The paper's Table I from the per-failure CSV, with its printed percentages.

    failures_csv : one row per failure with ``gripper`` (``suction`` /
        ``parallel_jaw``) and ``failure_mode``; default ``data/table1_failures.csv``
        (expanded from the paper's published counts).
    meta_json : the printed percentages; default ``data/table1_meta.json``.

    Returns :data:`TABLE1_COLUMNS`: ``section`` (``gripper`` rows give % of all
    failures, gripper rows % of that gripper's failures), ``count``,
    ``percent`` (ours, 0.1 %), ``denominator``, ``paper_count``,
    ``paper_percent`` (printed), ``flag`` (``misprint`` / ``rounding``, see the
    module docstring), ``note``.
    """
    failures_csv = Path(failures_csv or data_dir() / "table1_failures.csv")
    meta_json = Path(meta_json or data_dir() / "table1_meta.json")
    failures, counts, printed = _table1_paper(failures_csv, meta_json)
    return _taxonomy(failures, counts, printed, None)


def table1_sim(log: pd.DataFrame, failures_csv: str | Path | None = None,
               meta_json: str | Path | None = None) -> pd.DataFrame:
    """Table I's breakdown of the failed attempts of a simulated log.

    log : attempt log with ``gripper``, ``success``, ``failure_mode``.
    Returns :data:`TABLE1_COLUMNS` with our counts and percentages and the
    paper's counts and printed percentages beside the rows Table I has;
    labels it lacks get their own rows (module docstring).
    """
    for c in ("gripper", "success", "failure_mode"):
        if c not in log:
            raise UserInputError(f"the attempt log lacks column {c!r}")
    real = log["attempt"] >= 1 if "attempt" in log else True  # an attempt-0 row is no attempt
    failed = log[~log["success"].fillna(False).astype(bool) & real]
    if len(failed) == 0:
        raise UserInputError("the log has no failed attempts to classify")

    def section(name: str) -> str:
        name = str(name)
        if name.startswith("suction"):
            return "suction"
        if name.startswith("jaw") or name.startswith("parallel"):
            return "parallel_jaw"
        return name

    failures = pd.DataFrame({"gripper": failed["gripper"].map(section).to_numpy(),
                             "failure_mode": failed["failure_mode"].fillna("unlabelled").astype(str).to_numpy()})
    _, counts, printed = _table1_paper(Path(failures_csv or data_dir() / "table1_failures.csv"),
                                       Path(meta_json or data_dir() / "table1_meta.json"))
    out = _taxonomy(failures, counts, printed, EXTRA_LABELS)
    out["flag"] = ""  # flags are about the paper's arithmetic, not a comparison
    return out


# ---------------------------------------------------------------------------
# bootstrap helpers for non-mean statistics


def histogram_quantile(hist: np.ndarray, q: float) -> np.ndarray:
    """numpy's linear-interpolation quantile of integer samples given as
    histograms.

    hist : (..., L) counts; bin v holds how many samples equal v.
    q : quantile in [0, 1].
    Returns (...,) float64, NaN where a histogram is empty. Equals
    ``np.quantile(np.repeat(np.arange(L), h), q)`` for every row ``h``.
    """
    hist = np.asarray(hist)
    cum = np.cumsum(hist, axis=-1)
    n = cum[..., -1].astype(np.float64)
    pos = q * (n - 1.0)
    lo = np.floor(pos)
    hi = np.ceil(pos)
    # value at sorted index k = number of bins whose cumulative count is <= k
    v_lo = (cum <= lo[..., None]).sum(axis=-1).astype(np.float64)
    v_hi = (cum <= hi[..., None]).sum(axis=-1).astype(np.float64)
    out = v_lo + (pos - lo) * (v_hi - v_lo)
    return np.where(n > 0, out, np.nan)


def bootstrap_pooled_quantile(hists: np.ndarray, q: float, rng: np.random.Generator, *,
                              n_resamples: int = STATS_SETTINGS.n_resamples,
                              level: float = SETTINGS.level, with_share: bool = False) -> tuple[float, ...]:
    """(estimate, low, high) of the ``q`` quantile of values pooled over
    trials, percentile bootstrap over trials.

    hists : (n_trials, L) int, trial i's histogram of its integer values
        (MSL: failure-run lengths). A resample draws n_trials trials with
        replacement and pools their histograms; a resample with no value at
        all has no quantile (:func:`sfo_repro.stats.percentile_interval`
        decides what that does to the interval). ``with_share`` appends the
        share of resamples with a quantile.
    """
    rng = as_generator(rng)
    hists = np.asarray(hists, dtype=np.int64)
    n = hists.shape[0]
    if n == 0:
        raise UserInputError("no trials to bootstrap")
    est = float(histogram_quantile(hists.sum(axis=0), q))
    out = np.empty(n_resamples)
    pos = 0
    per_trial_cells = hists.shape[1] * n
    for size in resample_chunks(n_resamples, per_trial_cells):
        idx = rng.integers(0, n, size=(size, n))
        pooled = hists[idx].sum(axis=1)  # (size, L)
        out[pos:pos + size] = histogram_quantile(pooled, q)
        pos += size
    low, high, n_valid = percentile_interval(out, level)
    return (est, low, high, n_valid / n_resamples) if with_share else (est, low, high)


def bootstrap_pooled_difference(hists_a: np.ndarray, hists_b: np.ndarray, q: float, rng: np.random.Generator, *,
                                paired: bool, n_resamples: int = STATS_SETTINGS.n_resamples,
                                level: float = SETTINGS.level) -> tuple[float, float, float, float]:
    """(estimate, low, high, valid share) of quantile(b) - quantile(a) of
    values pooled over trials (:func:`bootstrap_pooled_quantile`'s statistic
    for two groups). Paired (simulation: row i of both is heap i): one index
    draw resamples both; else each group is resampled on its own."""
    rng = as_generator(rng)
    a, b = np.asarray(hists_a, dtype=np.int64), np.asarray(hists_b, dtype=np.int64)
    width = max(a.shape[1], b.shape[1])
    a = np.pad(a, ((0, 0), (0, width - a.shape[1])))
    b = np.pad(b, ((0, 0), (0, width - b.shape[1])))
    if not len(a) or not len(b):
        raise UserInputError("no trials to bootstrap")
    if paired and len(a) != len(b):
        raise UserInputError(f"paired samples differ in length ({len(a)} vs {len(b)})")
    est = float(histogram_quantile(b.sum(axis=0), q) - histogram_quantile(a.sum(axis=0), q))
    out = np.empty(n_resamples)
    pos = 0
    for size in resample_chunks(n_resamples, width * (len(a) + len(b))):
        ia = rng.integers(0, len(a), size=(size, len(a)))
        ib = ia if paired else rng.integers(0, len(b), size=(size, len(b)))
        out[pos:pos + size] = histogram_quantile(b[ib].sum(axis=1), q) - histogram_quantile(a[ia].sum(axis=1), q)
        pos += size
    low, high, n_valid = percentile_interval(out, level)
    return est, low, high, n_valid / n_resamples


def failure_run_histograms(log: pd.DataFrame, trial_keys: Sequence[str] = ("source", "env", "policy", "trial"),
                           min_length: int = METRIC_SETTINGS.min_sequence) -> pd.DataFrame:
    """Per trial, a histogram of its sequential-failure run lengths.

    A run is a maximal stretch of consecutive failures (a run that ends the
    trial counts); only runs of at least ``min_length`` (2) are kept, as in
    :mod:`sfo_repro.metrics`. Returns a DataFrame indexed by the trial keys
    with integer columns 0..L (count of runs of that length), one row per
    trial of the log (trials without runs are rows of zeros).
    """
    df = log.copy()
    for k in ("source", "env"):
        if k not in df:
            df[k] = ""
        df[k] = df[k].fillna("").astype(str)
    keys = list(trial_keys)
    df = df.sort_values(keys + ["attempt"], kind="stable").reset_index(drop=True)
    code = df.groupby(keys, sort=False).ngroup().to_numpy()
    n_trials = int(code.max()) + 1 if len(code) else 0
    f = ~df["success"].fillna(False).astype(bool).to_numpy() & (df["attempt"].to_numpy() >= 1)
    same_prev = np.zeros(len(df), bool)
    same_prev[1:] = code[1:] == code[:-1]
    prev_f = np.zeros(len(df), bool)
    prev_f[1:] = f[:-1]
    start = f & ~(prev_f & same_prev)
    run_id = np.cumsum(start) - 1
    lengths = np.bincount(run_id[f], minlength=int(start.sum()))
    run_trial = code[start]
    keep = lengths >= min_length
    width = int(lengths[keep].max()) + 1 if keep.any() else min_length + 1
    hist = np.zeros((n_trials, width), np.int64)
    np.add.at(hist, (run_trial[keep], lengths[keep]), 1)
    index = pd.MultiIndex.from_frame(df.loc[np.r_[True, code[1:] != code[:-1]] if len(df) else [], keys])
    return pd.DataFrame(hist, index=index)


# ---------------------------------------------------------------------------
# Tables II / III / Fig. 5


def summarise(log: pd.DataFrame, rng: np.random.Generator, *, t_pick_s: float | None = None,
              n_resamples: int = STATS_SETTINGS.n_resamples, level: float = SETTINGS.level) -> dict:
    """Metrics of one group (one env and policy) with bootstrap intervals.

    log : the group's attempt log (a single (env, policy) after
        :func:`compute_metrics`' grouping).
    Returns a dict: every :data:`sfo_repro.metrics.METRIC_COLUMNS` value, and
    ``<m>_low`` / ``<m>_high`` / ``<m>_valid`` (the share of resamples in
    which the statistic was finite) for each of :data:`TABLE_METRICS`.
    """
    rng = as_generator(rng)
    m = compute_metrics(log, t_pick_s)
    if len(m) != 1:
        raise UserInputError(f"summarise() expects one (env, policy) group, got {len(m)}")
    row = m.iloc[0].to_dict()
    trials = per_trial_table(log, t_pick_s)
    child = rng.spawn(5)
    for metric, g in zip(("sfr", "mpph", "posp"), child[:3]):
        values = trials[metric].to_numpy(np.float64)
        if np.isfinite(values).any():
            res = bootstrap_mean(values, g, n_resamples=n_resamples, level=level)
            row[f"{metric}_low"], row[f"{metric}_high"] = res.low, res.high
            row[f"{metric}_valid"] = res.valid_share
        else:
            row[f"{metric}_low"] = row[f"{metric}_high"] = float("nan")
            row[f"{metric}_valid"] = 0.0
    _, row["reliability_low"], row["reliability_high"], row["reliability_valid"] = bootstrap_ratio_of_sums(
        trials["r"].to_numpy(), trials["attempts"].to_numpy(), child[3], n_resamples=n_resamples, level=level,
        with_share=True)
    hists = failure_run_histograms(log).reindex(
        pd.MultiIndex.from_frame(trials[["source", "env", "policy", "trial"]])).fillna(0).to_numpy()
    _, row["msl_low"], row["msl_high"], row["msl_valid"] = bootstrap_pooled_quantile(
        hists, 0.5, child[4], n_resamples=n_resamples, level=level, with_share=True)
    return row


def _metric_columns(with_paper: bool) -> list[str]:
    cols = []
    for m in TABLE_METRICS:
        cols += [m, f"{m}_low", f"{m}_high", f"{m}_valid"]
        if m == "msl":
            cols += ["msl_q1", "msl_q3"]
        if with_paper:
            cols.append(f"{m}_paper")
    return cols


TABLE2_COLUMNS = ("env", "policy", "n_trials", "n_attempts", "n_no_pick", *_metric_columns(True), "n_resamples")
TABLE3_COLUMNS = ("radius", "n_trials", "n_attempts", "n_no_pick", *_metric_columns(True), "n_resamples")


def _reliability_paper(env: str, policy: str) -> str:
    bounds = paper.paper_values()["reliability"]
    if env == "egad" and policy != "markov":
        return f"> {bounds['egad_non_markov_min']:.2f}"
    if env in ("type", "placement", "both"):
        return f"< {bounds['sfo_all_policies_max']:.2f}"
    return ""


def table2(log: pd.DataFrame, rng: np.random.Generator, *, n_resamples: int = STATS_SETTINGS.n_resamples,
           level: float = SETTINGS.level) -> pd.DataFrame:
    """Table II: one row per (env, policy) of the log, paper's order.

    Columns :data:`TABLE2_COLUMNS`: counts; for each of SFR, MSL, MPPH,
    POSP, reliability the estimate, ``_low`` / ``_high`` (95 % percentile
    bootstrap over trials) and ``_paper`` (the printed cell; NaN where the
    paper has none; reliability as the text's bound); MSL's quartiles
    ``msl_q1`` / ``msl_q3``.
    """
    rng = as_generator(rng)
    groups = compute_metrics(log)[["env", "policy"]]
    rows = []
    for env, policy in groups.itertuples(index=False):
        sub = log[(log["env"] == env) & (log["policy"] == policy)]
        row = summarise(sub, rng.spawn(1)[0], n_resamples=n_resamples, level=level)
        try:
            printed = paper.table_ii(env, policy)
        except KeyError:
            printed = {}
        for m in ("sfr", "msl", "mpph", "posp"):
            row[f"{m}_paper"] = float(printed[m]) if m in printed else float("nan")
        row["reliability_paper"] = _reliability_paper(env, policy)
        row["n_resamples"] = n_resamples
        rows.append(row)
    return pd.DataFrame(rows)[list(TABLE2_COLUMNS)]


def table3(log: pd.DataFrame, rng: np.random.Generator, *, n_resamples: int = STATS_SETTINGS.n_resamples,
           level: float = SETTINGS.level) -> pd.DataFrame:
    """Table III: one row per circle radius (``radius`` column of the log,
    metres), the paper's row beside ours (NaN for a radius it did not run).
    Columns :data:`TABLE3_COLUMNS`; reliability has no paper value."""
    rng = as_generator(rng)
    if "radius" not in log:
        raise UserInputError("the log has no 'radius' column (simulate with radius=...)")
    rows = []
    for radius in sorted(log["radius"].unique()):
        sub = log[log["radius"] == radius]
        if sub["policy"].nunique() != 1:
            raise UserInputError(f"radius {radius}: expected one policy, got {sorted(sub['policy'].unique())}")
        row = summarise(sub, rng.spawn(1)[0], n_resamples=n_resamples, level=level)
        try:
            printed = paper.table_iii(float(radius))
        except KeyError:
            printed = {}
        for m in ("sfr", "msl", "mpph", "posp"):
            row[f"{m}_paper"] = float(printed[m]) if m in printed else float("nan")
        row["reliability_paper"] = ""
        row["radius"] = float(radius)
        row["n_resamples"] = n_resamples
        rows.append(row)
    return pd.DataFrame(rows)[list(TABLE3_COLUMNS)]


# ---------------------------------------------------------------------------
# Table III correlation

CORRELATION_COLUMNS = ("metric", "method", "unit", "estimate", "ci_low", "ci_high", "valid_share", "n", "our_sign",
                       "paper_value", "paper_sign", "n_resamples", "bootstrap")


def _rowwise_pearson(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    xc = x - x.mean(axis=-1, keepdims=True)
    yc = y - y.mean(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (xc * yc).sum(-1) / np.sqrt((xc * xc).sum(-1) * (yc * yc).sum(-1))


def _correlation(x: np.ndarray, y: np.ndarray, method: str) -> np.ndarray:
    """Rowwise correlation of (..., n) arrays; Spearman = Pearson of average ranks."""
    if method == "spearman":
        from scipy.stats import rankdata

        x = rankdata(x, axis=-1)
        y = rankdata(y, axis=-1)
    return _rowwise_pearson(np.asarray(x, np.float64), np.asarray(y, np.float64))


def radius_msl_correlation(log: pd.DataFrame, rng: np.random.Generator, *,
                           n_resamples: int = STATS_SETTINGS.n_resamples, level: float = SETTINGS.level) -> dict:
    """Spearman correlation of the circle radius with the radii's MSLs (the
    pooled median failure-run length per radius, as Table III's MSL column),
    like for like with the same correlation of the paper's printed rows
    (3, 3, 2, 2: -0.894, derived, the paper prints none). The interval
    resamples trials within each radius and recomputes each radius's pooled
    median; a resample whose MSLs are all equal (or one without runs) has no
    correlation (``valid_share``). Returns estimate, ci_low, ci_high,
    valid_share, n (radii), paper_value."""
    rng = as_generator(rng)
    if "radius" not in log:
        raise UserInputError("the log has no 'radius' column")
    radii = sorted(float(r) for r in log["radius"].unique())
    hists = []
    for r in radii:
        sub = log[log["radius"] == r]
        trials = per_trial_table(sub)
        keys = trials[["source", "env", "policy", "trial"]].copy()
        for k in ("source", "env"):
            keys[k] = keys[k].fillna("").astype(str)
        hists.append(failure_run_histograms(sub).reindex(pd.MultiIndex.from_frame(keys)).fillna(0).to_numpy(np.int64))
    width = max(h.shape[1] for h in hists)
    hists = [np.pad(h, ((0, 0), (0, width - h.shape[1]))) for h in hists]
    x = np.array(radii)
    point = np.array([histogram_quantile(h.sum(axis=0), 0.5) for h in hists])
    est = float(_correlation(x, point, "spearman")) if len(x) > 2 and np.isfinite(point).all() else float("nan")
    out = np.empty(n_resamples)
    pos = 0
    for size in resample_chunks(n_resamples, width * sum(len(h) for h in hists)):
        meds = np.stack([histogram_quantile(h[rng.integers(0, len(h), size=(size, len(h)))].sum(axis=1), 0.5)
                         for h in hists], axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[pos:pos + size] = _correlation(np.broadcast_to(x, meds.shape), meds, "spearman")
        pos += size
    out[~np.isfinite(out)] = np.nan
    low, high, n_valid = percentile_interval(out, level)
    printed = paper.paper_values()["table_iii"]
    cols = paper.paper_values()["table_ii_columns"]
    pv = float(_correlation(np.array([float(k) for k in printed]),
                            np.array([printed[k][cols.index("msl")] for k in printed], np.float64), "spearman"))
    return dict(estimate=est, ci_low=low, ci_high=high, valid_share=n_valid / n_resamples, n=len(x), paper_value=pv)


def _sign(low: float, high: float) -> str:
    if low > 0:
        return "positive"
    if high < 0:
        return "negative"
    return "undetermined"


def table3_correlation(log: pd.DataFrame, rng: np.random.Generator, *,
                       n_resamples: int = STATS_SETTINGS.n_resamples, level: float = SETTINGS.level) -> pd.DataFrame:
    """Correlation of the circle radius with SFR and with POSP.

    Rows (``metric`` x ``method`` x ``unit``):

    - ``unit="trials"``: Spearman and Pearson correlation of radius with the
      per-trial value over every trial (SFR: trials with r > 0 only, as SFR
      is undefined at r = 0), with a 95 % percentile-bootstrap interval that
      resamples trials *within each radius* (stratified: the design fixed the
      number of heaps per radius). ``our_sign`` is ``negative`` when the
      interval lies below 0, ``positive`` above, else ``undetermined``.
    - ``unit="radius means"``: the correlation of the radii with the group
      means (what Table III shows; n = number of radii), like for like with
      the same correlation of the paper's own Table III rows
      (``paper_value``). Its interval resamples trials within each radius
      (the same stratified design), recomputes the four means and
      correlates them; with four points Spearman takes only a few values, so
      the interval is coarse.

    ``valid_share``: resamples with a defined correlation (a resample whose
    values are all equal has none; :mod:`sfo_repro.stats`).

    ``paper_sign`` is the paper's claim: negative for both.
    """
    rng = as_generator(rng)
    if "radius" not in log:
        raise UserInputError("the log has no 'radius' column")
    frames = []
    for radius in sorted(log["radius"].unique()):
        t = per_trial_table(log[log["radius"] == radius])
        frames.append(t.assign(radius=float(radius)))
    trials = pd.concat(frames, ignore_index=True)
    radii = sorted(trials["radius"].unique())
    printed = paper.paper_values()["table_iii"]
    cols = paper.paper_values()["table_ii_columns"]
    rows = []
    for metric in ("sfr", "posp"):
        t = trials[np.isfinite(trials[metric].to_numpy(np.float64))]
        x = t["radius"].to_numpy(np.float64)
        y = t[metric].to_numpy(np.float64)
        strata = [np.flatnonzero(x == r) for r in radii]
        strata = [s for s in strata if len(s)]
        means = t.groupby("radius")[metric].mean()
        paper_x = [float(k) for k in printed]
        paper_y = [printed[k][cols.index(metric)] for k in printed]
        mx = np.array([x[s[0]] for s in strata], np.float64)  # the radii, in stratum order
        for method in ("spearman", "pearson"):
            est = float(_correlation(x, y, method)) if len(x) > 2 else float("nan")
            stats = np.empty(n_resamples)
            mstats = np.empty(n_resamples)
            pos = 0
            for size in resample_chunks(n_resamples, len(x)):
                draws = [s[rng.integers(0, len(s), size=(size, len(s)))] for s in strata]
                idx = np.concatenate(draws, axis=1)
                with np.errstate(invalid="ignore", divide="ignore"):
                    stats[pos:pos + size] = _correlation(x[idx], y[idx], method)
                    rmeans = np.stack([y[d].mean(axis=1) for d in draws], axis=1)  # (size, n_radii)
                    mstats[pos:pos + size] = (_correlation(np.broadcast_to(mx, rmeans.shape), rmeans, method)
                                              if len(mx) > 2 else np.nan)
                pos += size
            low, high, n_valid = percentile_interval(stats, level)
            rows.append(dict(metric=metric, method=method, unit="trials", estimate=est, ci_low=low, ci_high=high,
                             valid_share=n_valid / n_resamples, n=len(x), our_sign=_sign(low, high),
                             paper_value=float("nan"), paper_sign="negative", n_resamples=n_resamples,
                             bootstrap="percentile, trials resampled within each radius"))
            mest = (float(_correlation(mx, means.loc[mx].to_numpy(np.float64), method)) if len(mx) > 2
                    else float("nan"))
            pest = float(_correlation(np.array(paper_x), np.array(paper_y, np.float64), method))
            m_low, m_high, m_valid = percentile_interval(mstats, level)
            rows.append(dict(metric=metric, method=method, unit="radius means", estimate=mest, ci_low=m_low,
                             ci_high=m_high, valid_share=m_valid / n_resamples, n=len(mx),
                             our_sign=_sign(m_low, m_high), paper_value=pest, paper_sign="negative",
                             n_resamples=n_resamples,
                             bootstrap="percentile, trials resampled within each radius, the radius means recomputed"))
    return pd.DataFrame(rows, columns=list(CORRELATION_COLUMNS))


# ---------------------------------------------------------------------------
# Fig. 5 table

FIG5_COLUMNS = ("policy", "n_trials", "n_attempts", "n_no_pick", "sfr", "sfr_se", "sfr_low", "sfr_high", "sfr_valid",
                "sfr_paper", "msl", "msl_q1", "msl_q3", "msl_paper", "mpph", "mpph_se", "mpph_low", "mpph_high",
                "mpph_valid", "mpph_paper", "reliability", "n_resamples")


def fig5_table(log: pd.DataFrame, rng: np.random.Generator, *, t_pick_s: float = 12.0,
               n_resamples: int = STATS_SETTINGS.n_resamples, level: float = SETTINGS.level) -> pd.DataFrame:
    """The numbers of Fig. 5 per policy of physical logs, the paper's bar
    labels beside ours.

    log : physical attempt logs (all files pooled per policy; see
        :func:`sfo_repro.report.physical.load_physical`).
    t_pick_s : seconds per attempt where a row has no ``duration_s`` (the
        paper: 12 s).
    Columns :data:`FIG5_COLUMNS`: SFR and MPPH with their standard errors
    (the paper's error bars) and bootstrap intervals, MSL with quartiles.
    """
    rng = as_generator(rng)
    log = log.assign(env="physical")
    rows = []
    for policy in compute_metrics(log, t_pick_s)["policy"]:
        row = summarise(log[log["policy"] == policy], rng.spawn(1)[0], t_pick_s=t_pick_s,
                        n_resamples=n_resamples, level=level)
        try:
            printed = paper.fig5(policy)
        except KeyError:
            printed = {}
        for m in ("sfr", "msl", "mpph"):
            row[f"{m}_paper"] = float(printed[m]) if m in printed else float("nan")
        row["n_resamples"] = n_resamples
        rows.append(row)
    return pd.DataFrame(rows)[list(FIG5_COLUMNS)]
