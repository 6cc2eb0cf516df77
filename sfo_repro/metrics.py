"""The paper's metrics (Sec. III-B and VI) on attempt logs, simulated or physical.

One implementation for both: the input is an attempt log as returned by
:func:`sfo_repro.attempt_log.load_logs` (one row per attempt). A *trial* is
one heap, identified by ``(source, env, policy, trial)``; its attempts are
taken in ``attempt`` order whatever the row order.

Per trial tau (r = successes, n = attempts):

- ``M`` = failed attempts immediately followed by another failed attempt;
- ``F`` = successful attempts immediately preceded by two or more failures;
- a *sequential-failure sequence* is a maximal run of >= 2 consecutive
  failures; a run that ends the trial (e.g. the 20-failure cut-off) counts,
  with its full length. Every run of length L contributes L - 1 to M, so
  M = sum over runs (L - 1); F = number of runs followed by a success.
- ``T`` (hours) = sum of ``duration_s`` / 3600 over the attempts; an
  attempt without ``duration_s`` takes ``t_pick`` (default
  :attr:`MetricsSettings.t_pick_s`, the paper's 12 s).

A trial with **no attempts** (it ended before its first attempt: no grasp
found; one log row with ``attempt = 0``) has r = 0, n = 0, T = 0, M = F = 0,
MPPH 0 (it picked nothing, whatever its duration), POSP 0, SFR undefined; it
counts in ``n_trials`` and ``n_no_pick``. Leaving it out would raise POSP and
MPPH to the trials that got started.

Per group (``(env, policy)``; env is '' when the logs have none):

==============  ===========================================================
``n_trials``    trials; ``n_attempts`` attempts
``reliability`` sum r / sum n, in [0, 1]
``sfr``         SFR = E[M / r], the mean of M / r over trials with r > 0
                (M / r is undefined at r = 0); ``n_no_pick`` counts the
                trials with r = 0, which ``sfr`` leaves out
``sfr_pooled``  sum M / sum r over all trials (null if sum r = 0)
``sfr_se``      sample SD (ddof = 1) of M / r / sqrt(k) over the k trials in
                ``sfr``; null if k < 2
``msl``         median length of all sequences pooled over the group's
                trials (the paper's *name*, "median sequence length");
                ``msl_q1`` / ``msl_q3`` their 25th / 75th percentiles
                (numpy's linear interpolation); null if no sequences.
                A trial ending in a 20-failure run adds a run of 20.
``msl_formula`` E[(M + F) / F] over trials with F > 0 (the paper's
                *written* formula; undefined at F = 0, such trials are left
                out; note a run that ends the trial adds to M but not F)
``n_sequences`` number of sequences
``mpph``        MPPH = E[r / T], the mean of per-trial rates (not total
                picks / total hours), picks per hour; ``mpph_se`` as sfr_se
``posp``        E[r / n_objects], fraction in [0, 1] when every trial of the
                group has ``n_objects``, else null
==============  ===========================================================

Undefined values are NaN in DataFrames and null in JSON. Ranges: sfr >= 0,
msl >= 2 when defined, 0 <= reliability <= 1, posp >= 0.

As the notebooks show them (:func:`definitions_markdown`)
---------------------------------------------------------

**Definitions** (Sec. III-B). A *trial* is one heap of 12 objects picked until (a) the bin is empty, (b) no grasp can be computed, or (c) 20 attempts in a row fail. Per trial: *r* = successful picks; *M* = failed attempts immediately followed by another failure; *F* = successes immediately preceded by two or more failures; *T* = time in hours.
- **SFR** = E[M / r], the mean over trials (a trial with r = 0 has no SFR and is left out; `n_no_pick` counts them).
- **MSL**: the paper *names* it "median sequence length of sequential failures" but *writes* E[(M + F) / F]; its tabulated values (2.0, 2.5, 3.0, 20.0) read as medians, so we report the **median length of all runs of >= 2 consecutive failures** pooled over the trials, with quartiles (a run that ends the trial counts).
- **MPPH** = E[r / T], a mean of per-trial rates (not total picks / total hours). In simulation T sums a deterministic 0.4 s planning + 1.2 s execution per attempt (the paper gives no values; `sfo_repro/timing.py`); physical logs use their `duration_s` or T_pick = 12 s.
- **POSP** = E[r / n_objects]; **reliability** = successes / attempts.
- A heap where no grasp is found at its first step is a trial too: r = 0, MPPH 0, POSP 0 (counted in `n_no_pick`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sfo_repro.errors import UserInputError
from sfo_repro.paper import paper_values
from sfo_repro.policies import ALL_POLICIES

if TYPE_CHECKING:  # pandas is imported where used: the registry below is read at CLI start-up
    import pandas as pd


def definitions_markdown() -> str:
    """The metric definitions as the notebooks display them: the section of
    this module's docstring after its "As the notebooks show them" heading,
    written once here instead of in every notebook."""
    doc = __doc__ or ""
    head = "As the notebooks show them"
    text = doc[doc.index(head):].split("\n", 2)[2]  # drop the heading and its underline
    return text.strip() + "\n"


@dataclass(frozen=True)
class MetricsSettings:
    """Fixed choices of the metric definitions.

    min_sequence : shortest failure run that counts as a sequential-failure
        sequence (the paper's M and F both start at two failures in a row).
    t_pick_s : seconds per attempt without ``duration_s`` when the caller
        gives none: the paper's physical protocol (T_pick = 12 s = 1/300 h,
        Sec. VII; read from ``fig5_t_pick_s`` in ``sfo_repro/paper/values.json``,
        the one source of the CLI's default and the column table's text).
        ``sfo-repro metrics`` says on stderr when it uses it.
    quartiles : percentiles reported around MSL (the paper's Fig. 5 error bars).
    seconds_per_hour : T is in hours.
    """

    min_sequence: int = 2
    t_pick_s: float = float(paper_values()["fig5_t_pick_s"])
    quartiles: tuple[float, float] = (25.0, 75.0)
    seconds_per_hour: float = 3600.0


SETTINGS = MetricsSettings()


@dataclass(frozen=True)
class Metric:
    """One of the paper's metrics, as every table, comparison and claim reads it.

    name : its column in :func:`compute_metrics` (and the per-trial frame
        where it has a per-trial value).
    label : how tables and the command line head it.
    better : +1 when higher is better (MPPH, POSP, reliability), -1 when
        lower is (SFR, MSL).
    formula : the definition, as the module docstring gives it.
    """

    name: str
    label: str
    better: int
    formula: str


#: The metrics, in the column order of Tables II and III: the one list that
#: the tables, ``shift``, the claims and ``sfo-repro metrics`` read.
METRICS: dict[str, Metric] = {m.name: m for m in (
    Metric("sfr", "SFR", -1, "E[M / r] over trials with r > 0"),
    Metric("msl", "MSL", -1, "median length of the runs of >= 2 failures, pooled"),
    Metric("mpph", "MPPH", 1, "E[r / T], picks per hour"),
    Metric("posp", "POSP", 1, "E[r / n_objects]"),
    Metric("reliability", "reliab.", 1, "sum r / sum n"),
)}

#: Identify a trial.
TRIAL_KEYS = ("source", "env", "policy", "trial")
GROUP_KEYS = ("env", "policy")
#: The metric columns of :func:`compute_metrics`, in order.
METRIC_COLUMNS = (
    "n_trials", "n_attempts", "reliability",
    "sfr", "sfr_se", "sfr_pooled", "n_no_pick",
    "msl", "msl_q1", "msl_q3", "msl_formula", "n_sequences",
    "mpph", "mpph_se", "posp",
)
PER_TRIAL_COLUMNS = (*TRIAL_KEYS, "r", "attempts", "M", "F", "n_sequences", "T_h", "mpph", "sfr",
                     "n_objects", "posp")
#: Display order of known policies (the registry's, which is the paper's); other names follow alphabetically.
POLICY_ORDER = ALL_POLICIES


@dataclass(frozen=True, eq=False)
class _Analysis:
    trials: pd.DataFrame  # PER_TRIAL_COLUMNS
    runs: pd.DataFrame  # env, policy, length: one row per sequence


def _normalised(df: pd.DataFrame) -> pd.DataFrame:
    import pandas as pd

    missing = [c for c in ("policy", "trial", "attempt", "success") if c not in df]
    if missing:
        raise UserInputError(f"attempt log lacks column(s) {', '.join(missing)}")
    if len(df) == 0:
        raise UserInputError("the attempt log has no attempts")
    out = df.copy()
    for key in ("source", "env"):
        out[key] = out[key].fillna("").astype(str) if key in out else ""
    s = out["success"]
    if not pd.api.types.is_bool_dtype(s.dtype):
        # an attempt-0 row (a trial with no attempts) carries no outcome: read it as False
        zero = pd.to_numeric(out["attempt"], errors="coerce").to_numpy() == 0
        s = s.where(~zero, False)
        if s.isna().any() or not s.isin([0, 1]).all():
            raise UserInputError("column 'success' must be bool or 0/1 (read logs with load_logs)")
        out["success"] = s.astype(bool)
    return out


def untimed_attempts(df: pd.DataFrame) -> int:
    """Attempts (rows with ``attempt >= 1``) without a ``duration_s``: the
    ones timed by T_pick."""
    import pandas as pd

    real = pd.to_numeric(df["attempt"], errors="coerce").to_numpy(dtype=np.float64) >= 1
    if "duration_s" not in df:
        return int(real.sum())
    d = pd.to_numeric(df["duration_s"], errors="coerce").to_numpy(dtype=np.float64)
    return int((real & np.isnan(d)).sum())


def _durations_s(df: pd.DataFrame, t_pick_s: float | None, real: np.ndarray) -> np.ndarray:
    """(n,) float64 seconds per row: ``duration_s`` where given, else t_pick
    (default :attr:`MetricsSettings.t_pick_s`); 0 on attempt-0 rows."""
    import pandas as pd

    t_pick_s = SETTINGS.t_pick_s if t_pick_s is None else t_pick_s
    if not (t_pick_s > 0 and math.isfinite(t_pick_s)):
        raise UserInputError(f"t_pick must be a positive number of seconds, got {t_pick_s}")
    if "duration_s" in df:
        d = pd.to_numeric(df["duration_s"], errors="coerce").to_numpy(dtype=np.float64)
    else:
        d = np.full(len(df), np.nan)
    return np.where(real, np.where(np.isnan(d), t_pick_s, d), 0.0)


def _analyse(df: pd.DataFrame, t_pick_s: float | None) -> _Analysis:
    import pandas as pd

    df = _normalised(df)
    keys = list(TRIAL_KEYS)
    df = df.sort_values(keys + ["attempt"], kind="stable").reset_index(drop=True)
    real = df["attempt"].to_numpy(dtype=np.int64) >= 1  # attempt 0: a trial with no attempts
    seconds = _durations_s(df, t_pick_s, real)
    code = df.groupby(keys, sort=False).ngroup().to_numpy()
    n = len(df)
    start = np.ones(n, bool)
    start[1:] = code[1:] != code[:-1]
    s = df["success"].to_numpy(dtype=bool) & real
    f = ~df["success"].to_numpy(dtype=bool) & real
    has_prev = ~start
    has_next = np.zeros(n, bool)
    has_next[:-1] = has_prev[1:]
    f_next = np.zeros(n, bool)
    f_next[:-1] = f[1:]
    prev1 = np.zeros(n, bool)  # the attempt before, in the same trial, failed
    prev1[1:] = f[:-1]
    prev1 &= has_prev
    prev2 = np.zeros(n, bool)  # ... and the one before that too
    prev2[1:] = prev1[:-1]
    prev2 &= has_prev
    m_att = f & f_next & has_next
    f_att = s & prev1 & prev2

    n_trials = int(code[-1]) + 1 if n else 0
    count = lambda w: np.bincount(code, weights=w, minlength=n_trials)  # noqa: E731
    r = count(s.astype(np.float64))
    attempts = count(real.astype(np.float64))
    M = count(m_att.astype(np.float64))
    F = count(f_att.astype(np.float64))
    T_h = count(seconds) / SETTINGS.seconds_per_hour

    # maximal failure runs: a run starts at a failure whose predecessor is not a failure
    run_start = f & ~prev1
    run_id = np.cumsum(run_start) - 1
    lengths = np.bincount(run_id[f], minlength=int(run_start.sum()))
    run_trial = code[run_start]
    seq = lengths >= SETTINGS.min_sequence
    n_seq = np.bincount(run_trial[seq], minlength=n_trials)

    first = df.loc[start, keys].reset_index(drop=True)
    if "n_objects" in df:
        n_obj = pd.to_numeric(df.loc[start, "n_objects"], errors="coerce").to_numpy(dtype=np.float64)
    else:
        n_obj = np.full(n_trials, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        trials = first.assign(
            r=r.astype(np.int64), attempts=attempts.astype(np.int64), M=M.astype(np.int64),
            F=F.astype(np.int64), n_sequences=n_seq.astype(np.int64), T_h=T_h,
            mpph=np.where(attempts > 0, r / np.where(T_h > 0, T_h, 1.0), 0.0),
            sfr=np.where(r > 0, M / np.where(r > 0, r, 1), np.nan), n_objects=n_obj, posp=r / n_obj,
        )
    runs = first.iloc[run_trial[seq]][list(GROUP_KEYS)].reset_index(drop=True).assign(length=lengths[seq])
    return _Analysis(trials[list(PER_TRIAL_COLUMNS)], runs)


def per_trial_table(df: pd.DataFrame, t_pick_s: float | None = None) -> pd.DataFrame:
    """One row per trial (the unit the statistics resample).

    df : attempt log (see :func:`sfo_repro.attempt_log.load_logs`).
    t_pick_s : seconds per attempt for attempts without ``duration_s``
        (None: :attr:`MetricsSettings.t_pick_s`).

    Returns columns ``source, env, policy, trial`` (keys), ``r`` successes,
    ``attempts``, ``M``, ``F``, ``n_sequences``, ``T_h`` hours, ``mpph`` =
    r / T_h (0 for a trial with no attempts), ``sfr`` = M / r (NaN at r = 0),
    ``n_objects`` (NaN if unknown), ``posp`` = r / n_objects; sorted by the keys.
    """
    return _analyse(df, t_pick_s).trials


def _group_order(frame: pd.DataFrame) -> pd.DataFrame:
    from sfo_repro.environments import ENVIRONMENTS  # pure data, no simulator

    def rank(names, known):
        return names.map(lambda v: (known.index(v), "") if v in known else (len(known), v))

    env_rank = rank(frame["env"], tuple(ENVIRONMENTS))
    pol_rank = rank(frame["policy"], POLICY_ORDER)
    order = sorted(range(len(frame)), key=lambda i: (env_rank.iloc[i], pol_rank.iloc[i]))
    return frame.iloc[order].reset_index(drop=True)


def _se(x: pd.Series) -> float:
    x = x.dropna()
    return float(x.std(ddof=1) / math.sqrt(len(x))) if len(x) >= 2 else float("nan")


def compute_metrics(df: pd.DataFrame, t_pick_s: float | None = None) -> pd.DataFrame:
    """SFR, MSL, MPPH, POSP and friends per ``(env, policy)`` group.

    df : attempt log (see :func:`sfo_repro.attempt_log.load_logs`); logs
        without ``env`` form one group per policy (env = '').
    t_pick_s : seconds per attempt where ``duration_s`` is absent (None:
        :attr:`MetricsSettings.t_pick_s`, the paper's 12 s); ``duration_s``
        wins where both exist.

    Returns one row per group: ``env``, ``policy`` and :data:`METRIC_COLUMNS`
    (formulas and edge cases in the module docstring), known environments and
    policies in the paper's order. Undefined values are NaN.
    """
    import pandas as pd

    a = _analyse(df, t_pick_s)
    t = a.trials
    g = t.groupby(list(GROUP_KEYS), sort=False)
    out = pd.DataFrame({
        "n_trials": g.size(),
        "n_attempts": g["attempts"].sum(),
        "reliability": g["r"].sum() / g["attempts"].sum(),
        "sfr": g["sfr"].mean(),
        "sfr_se": g["sfr"].agg(_se),
        "sfr_pooled": g["M"].sum() / g["r"].sum().where(g["r"].sum() > 0),
        "n_no_pick": g["r"].agg(lambda r: int((r == 0).sum())),
        "mpph": g["mpph"].mean(),
        "mpph_se": g["mpph"].agg(_se),
        "posp": g["posp"].agg(lambda p: float(p.mean()) if p.notna().all() else float("nan")),
    })
    with_f = t[t["F"] > 0]
    out["msl_formula"] = ((with_f["M"] + with_f["F"]) / with_f["F"]).groupby(
        [with_f[k] for k in GROUP_KEYS]).mean()
    rg = a.runs.groupby(list(GROUP_KEYS), sort=False)["length"]
    q1, q3 = SETTINGS.quartiles
    out["msl"] = rg.median()
    out["msl_q1"] = rg.quantile(q1 / 100.0)
    out["msl_q3"] = rg.quantile(q3 / 100.0)
    out["n_sequences"] = rg.size()
    out["n_sequences"] = out["n_sequences"].fillna(0).astype(np.int64)
    for c in ("msl", "msl_q1", "msl_q3", "msl_formula", "sfr_pooled"):
        out[c] = out[c].astype(np.float64)
    out = out.reset_index()
    return _group_order(out[[*GROUP_KEYS, *METRIC_COLUMNS]])


def fresh_state_attempts(log: pd.DataFrame) -> pd.DataFrame:
    """The attempts of ``log`` made on a fresh heap state: a trial's first
    attempt, or the one right after a success (the heap changed since the
    last grasp was planned). Dex-Net 4.0's published reliability is a rate of
    such grasps; a trial's reliability also counts the retries after a
    failure. Rows keep their columns, sorted by (env, policy, trial, attempt);
    attempt-0 rows (no attempt) are left out."""
    keys = [c for c in ("env", "policy", "trial") if c in log.columns]
    df = log[log["attempt"] >= 1].sort_values([*keys, "attempt"])
    prev = df.groupby(keys)["success"].shift(1)
    return df[(df["attempt"] == 1) | (prev == True)]  # noqa: E712  (NaN is not True)


def metrics_records(metrics: pd.DataFrame) -> list[dict]:
    """JSON-ready group objects (``env``, ``policy`` and :data:`METRIC_COLUMNS`;
    counts as int, rates as float, undefined as None) from :func:`compute_metrics`."""
    records = []
    for row in metrics.itertuples(index=False):
        d = row._asdict()
        rec = {"env": str(d["env"]), "policy": str(d["policy"])}
        for c in METRIC_COLUMNS:
            v = d[c]
            if c.startswith("n_"):
                rec[c] = int(v)
            else:
                rec[c] = None if v is None or not math.isfinite(float(v)) else float(v)
        records.append(rec)
    return records


def metrics_json(df: pd.DataFrame, t_pick_s: float | None = None, *, indent: int | None = 2) -> str:
    """:func:`compute_metrics` of an attempt log as a JSON list of group objects."""
    return json.dumps(metrics_records(compute_metrics(df, t_pick_s)), indent=indent, allow_nan=False)
