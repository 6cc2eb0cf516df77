"""The paper's claims, one row each, with two verdicts.

Every claim is a statement about a quantity with a 95 % percentile-bootstrap
interval (resampling whole trials: paired on shared heaps in simulation,
independent for physical logs), the share of resamples in which the quantity
was finite (``valid_share``; below 99 % the interval is unbounded or not
estimable, :mod:`sfo_repro.stats`), the **effect ratio** ours / paper with
its interval (the interval divided by the paper's value), and two verdicts
fixed before looking at the data:

**direction** (:func:`verdict`):

``beats`` (direction + : higher is better, - : lower is better), on the
    difference policy - Markov (or any signed quantity: a correlation
    claimed negative, the physical MPPH gain claimed positive): the interval
    excludes 0 on the claimed side -> **reproduced**; excludes 0 on the other
    side -> **not reproduced**; contains 0 -> **inconclusive**.
``at_least`` ("matches or exceeds"), on the difference policy - Markov with
    an equivalence margin ``m`` (:attr:`ClaimSettings.posp_margin`): the
    interval lies above -m -> reproduced; below -m -> not reproduced; else
    inconclusive.
``above`` / ``below`` a bound ``b`` (reliability > 0.85, < 0.50): the
    interval lies entirely on the claimed side of b -> reproduced; entirely
    on the other side -> not reproduced; else inconclusive.
``best`` (swap is the best physical policy in MPPH, SFR and MSL -- Fig. 5's
    "swap lowest MSL", 4.00 -> 2.0): ``beats`` on swap minus the best
    *other* policy, each data set taking its own runner-up (ours: the best
    other policy of our data, recomputed in every resample with the same
    NaN rule as the point estimate; the paper's: the best other of Fig. 5).

MSL is a pooled median of failure-run lengths, not a mean of per-trial
values: its differences (Table II, wherever the paper's MSL is below
Markov's; Fig. 5's swap) and Table III's radius correlation
(:func:`radius_msl_claims`) resample trials and pool their runs
(:func:`sfo_repro.report.tables.bootstrap_pooled_difference`). Dex-Net 4.0's
95 % on standard objects (:func:`dexnet_claims`) is an ``above`` bound on
our Markov's fresh-state success in the ``plain`` environment.

A NaN interval is **not estimable**. Physical claims on the shipped
SIMULATED example (``data/physical/example_simulated.csv`` among the files)
are **not testable (simulated example data)**, numbers still shown; a user's
real CSVs get the rules above.

**magnitude** (:func:`magnitude_verdict`): is our effect the paper's size?
Ours and the paper's are two estimates, each with its uncertainty:

- ours: our estimate, with the standard error se = (high - low) / (2 z) of
  our 95 % interval (z = 1.96);
- the paper's: its printed value, with a standard error the paper does not
  print, so we give it from the paper's n and **our own per-heap spread**:
  se_paper = se x sqrt(n / n_paper), where n is our number of heaps
  (``n``; per policy, the smaller, for physical logs) and ``n_paper`` the
  paper's: 500 heaps per cell in simulation (Table II), 10 per policy
  physically (Fig. 5). Column ``paper_se``.

They **agree** when |ours - paper| <= z sqrt(se^2 + se_paper^2). Our interval
**can tell a factor** k = :attr:`ClaimSettings.magnitude_factor` (2) when
its half-width is at most |paper| (1 - 1/k) -- half the paper's value: an
interval that narrow around the paper's value excludes paper / 2 and
2 x paper -- and it lies on the paper's side of 0. Then:

- they do not agree -> **not reproduced**;
- they agree and our interval can tell a factor of 2 -> **reproduced**;
- they agree but our interval is too wide (or unbounded) -> **inconclusive**.

So a wide interval never reproduces a magnitude, and a paper value outside
our interval can still agree (the paper's own sampling error). For
``at_least`` claims (POSP "similar or more", paper differences of -0.01 to
0.06, where neither a ratio nor a factor means anything) the resolution
asked is the additive margin m (half-width <= m) and no effect ratio is
given. Bounds (``above`` / ``below``), quantities the paper gives no number
for, and values *derived* from the paper rather than printed by it
(``paper_source``; the Table III rank correlation, -1 from its monotone
rows) have magnitude ``not applicable``. ``estimate`` rows (a value the
paper states without claiming a direction: physical Markov's 27 %) have
direction ``not applicable`` and a magnitude. The **effect ratio** ours /
paper (with its interval) is given for ``beats`` and ``best`` claims with
a printed paper value only.

**Multiplicity.** Every verdict rests on the unadjusted 95 % interval
(column ``basis``); none rests on an adjusted p. The ``beats`` claims on
policy differences also carry a two-sided permutation p-value (paired label
swaps in simulation, label shuffles for physical logs) and its Holm
adjustment ``p_holm`` within one family per question (:func:`holm_family`:
Table II's SFR and MPPH tests; cluster's POSP deficit; Fig. 5's tests),
over the *testable* claims only (the physical claims on the SIMULATED
example are in no family); ``significance.csv`` uses the same families, so
a test has one adjusted p in every file. The SFR and MPPH differences,
intervals and p-values are read from notebook 05's ``significance.csv``
(:func:`read_inputs`), the robustness columns from notebook 08's
``sensitivity_long.csv`` (:func:`with_robustness`): nothing is computed
twice.

The perception rows (:func:`perception_claims`, notebook ``07_perception``)
state the deficit in the paper's sign convention, cluster - Markov POSP
(negative: cluster picks fewer), under oracle and estimated perception, and
test ``beats`` (+) on the change (estimated - oracle) -- the deficit
shrinks -- only when our oracle deficit is a deficit (interval below 0);
otherwise there is nothing to shrink and the row is **not testable (no
deficit under oracle perception)**.

A claim that does not reproduce is a finding: nothing here is tuned to make a
claim hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from sfo_repro import paper
from sfo_repro.environments import TABLE_II_ENVS
from sfo_repro.errors import UserInputError
from sfo_repro.metrics import METRICS, per_trial_table
from sfo_repro.rng import as_generator
from sfo_repro.stats import (
    SETTINGS as STATS_SETTINGS, bootstrap_compare, holm, paired_values, percentile_interval, permutation_test,
    resample_chunks,
)

VERDICTS = ("reproduced", "not reproduced", "inconclusive")
NOT_ESTIMABLE = "not estimable"
NOT_APPLICABLE = "not applicable"  # not "n/a": pandas reads that back as NaN
SIMULATED_EXAMPLE = "not testable (simulated example data)"
NO_ORACLE_DEFICIT = "not testable (no deficit under oracle perception)"
#: Every value the ``direction`` and ``magnitude`` columns can take.
ALL_VERDICTS = (*VERDICTS, NOT_ESTIMABLE, NOT_APPLICABLE, SIMULATED_EXAMPLE, NO_ORACLE_DEFICIT)
RULES = ("beats", "at_least", "above", "below", "best", "estimate")


@dataclass(frozen=True)
class ClaimSettings:
    """posp_margin : equivalence margin of "match or exceed" for POSP (a
        fraction of the heap): 0.03 is about a third of one object of a
        12-object heap, smaller than any POSP gap the paper calls a
        difference (cluster's 0.11-0.13) and larger than the gaps it calls
        "similar" (0.01). It is also the additive tolerance of those claims'
        magnitude verdict.
    magnitude_factor : k of the magnitude verdict: our effect is the paper's
        size when it is within a factor k of it (between 1/k and k times).
        k = 2 because the paper's own effect for one policy varies by more
        than 2x between environments that it reads as the same finding
        (swap's MPPH gain over Markov is +65, +109, +148 picks/h in type,
        placement, both: 2.3x; cluster's SFR gain -0.96 to -3.40: 3.5x), so
        a reproduction within 2x is as close as the paper is to itself; and
        our absolute MPPH scale rests on a timing model the paper does not
        give (environment.md, "Time per attempt").
    level : interval level.
    non_markov : the simulated non-Markov policies (Table II).
    sfo_envs : the three SFO environments.
    """

    posp_margin: float = 0.03
    magnitude_factor: float = 2.0
    level: float = STATS_SETTINGS.level
    non_markov: tuple[str, ...] = ("cluster", "circle", "swap")
    sfo_envs: tuple[str, ...] = ("type", "placement", "both")


SETTINGS = ClaimSettings()

CLAIM_COLUMNS = ("id", "claim", "direction", "magnitude", "paper_value", "paper_source", "paper_se", "ours",
                 "ci_low", "ci_high", "valid_share", "n", "n_paper", "sign", "threshold", "effect_ratio", "ratio_low", "ratio_high",
                 "p_value", "p_holm", "family", "basis", "rule", "quantity", "data")

#: Where a paper value comes from (``paper_source``).
PRINTED = "printed"
DERIVED_CORRELATION = "derived: the rank correlation of the paper's printed Table III rows (the paper prints none)"

#: Holm families (``family``), one per question; only testable claims with a p-value belong to one.
FAMILY_TABLE_II = "Table II: a non-Markov policy beats Markov in SFR or MPPH (simulation)"
FAMILY_CLUSTER_POSP = "Table II: cluster's POSP is below Markov's (simulation)"
FAMILY_FIG5 = "Fig. 5: a policy beats Markov in SFR or MPPH (physical)"
#: What every verdict rests on (``basis``): no verdict uses an adjusted p.
BASIS = ("direction and magnitude: the unadjusted 95 % interval (magnitude also the paper's standard error); "
         "p_holm is reported beside, no verdict uses it")


def holm_family(claim_id: str) -> str:
    """The Holm family (question) of a claim with a permutation p-value, from
    its id; "" for claims in none. The same function names the families of
    ``significance.csv`` (:func:`sfo_repro.report.significance.significance_table`),
    so one test has one adjusted p in every file."""
    if claim_id.startswith("II-") and ("-sfr-" in claim_id or "-mpph-" in claim_id):
        return FAMILY_TABLE_II
    if claim_id.startswith("II-") and claim_id.endswith("-posp-cluster"):
        return FAMILY_CLUSTER_POSP
    if claim_id.startswith("VII-sfr-") or claim_id.startswith("VII-mpph-"):
        return FAMILY_FIG5
    return ""


def apply_holm(table: pd.DataFrame, testable: pd.Series | None = None) -> pd.DataFrame:
    """``table`` (with ``id`` and ``p_value``) with ``p_holm`` and ``family``:
    Holm's adjustment within each :func:`holm_family`, over the rows that are
    ``testable`` (default: every row) and have a finite p. Other rows get
    NaN and family ""."""
    out = table.copy()
    fam = out["id"].map(holm_family)
    ok = np.isfinite(out["p_value"].to_numpy(np.float64)) & (fam != "").to_numpy()
    if testable is not None:
        ok &= np.asarray(testable, bool)
    out["p_holm"] = np.nan
    out["family"] = ""
    for name in sorted(set(fam[ok])):
        sel = ok & (fam == name).to_numpy()
        out.loc[sel, "p_holm"] = holm(out.loc[sel, "p_value"].to_numpy(np.float64))
        out.loc[sel, "family"] = f"Holm over the {int(sel.sum())} tests of: {name}"
    return out


def verdict(rule: str, low: float, high: float, *, direction: int = 1, margin: float = 0.0,
            bound: float = 0.0) -> str:
    """The direction verdict of one claim from its interval ``[low, high]``
    (module docstring; bounds may be infinite). ``direction`` +1 / -1 for
    ``beats`` and ``best``; ``margin`` for ``at_least``; ``bound`` for
    ``above`` / ``below``. A NaN bound -> ``not estimable``."""
    if rule not in RULES:
        raise ValueError(f"unknown rule {rule!r}")
    if rule == "estimate":  # a value the paper states, no direction claimed
        return NOT_APPLICABLE
    if math.isnan(low) or math.isnan(high):
        return NOT_ESTIMABLE
    if low > high:
        raise ValueError(f"interval low {low} > high {high}")
    if rule in ("beats", "best"):
        if direction not in (1, -1):
            raise ValueError("direction must be +1 or -1")
        lo, hi = (low, high) if direction == 1 else (-high, -low)
        return "reproduced" if lo > 0 else "not reproduced" if hi < 0 else "inconclusive"
    if rule == "at_least":
        return "reproduced" if low > -margin else "not reproduced" if high < -margin else "inconclusive"
    if rule == "above":
        return "reproduced" if low > bound else "not reproduced" if high < bound else "inconclusive"
    return "reproduced" if high < bound else "not reproduced" if low > bound else "inconclusive"


def effect_ratio(estimate: float, low: float, high: float, paper_value: float) -> tuple[float, float, float]:
    """(ours / paper, interval low / paper, high / paper), the bounds sorted
    (a negative paper value flips them); NaN when the paper's value is 0 or
    missing."""
    if not (isinstance(paper_value, (int, float)) and math.isfinite(paper_value)) or paper_value == 0:
        return float("nan"), float("nan"), float("nan")
    with np.errstate(invalid="ignore"):
        a, b = low / paper_value, high / paper_value
    return estimate / paper_value, min(a, b), max(a, b)


def paper_standard_error(low: float, high: float, n_ours: float, n_paper: float, level: float = SETTINGS.level) -> float:
    """The paper's standard error of the same quantity, which it does not
    print: our per-heap spread at the paper's number of heaps. Our standard
    error is the interval's width / (2 z) (z the normal quantile of
    ``level``); the paper's is that times sqrt(n_ours / n_paper), i.e. the
    per-heap SD our ``n_ours`` heaps show, divided by sqrt(n_paper). NaN when
    a bound or n is not finite and positive."""
    z = _z(level)
    if not (math.isfinite(low) and math.isfinite(high) and n_ours and n_paper and n_ours > 0 and n_paper > 0):
        return float("nan")
    return (high - low) / (2.0 * z) * math.sqrt(n_ours / n_paper)


def _z(level: float) -> float:
    from scipy.stats import norm

    return float(norm.ppf(0.5 + level / 2.0))


def magnitude_verdict(estimate: float, low: float, high: float, paper_value: float, *, n_ours: float,
                      n_paper: float, factor: float = SETTINGS.magnitude_factor, margin: float | None = None,
                      level: float = SETTINGS.level) -> str:
    """The magnitude verdict (module docstring): our estimate and the paper's
    value as two estimates with standard errors (ours from our interval, the
    paper's from :func:`paper_standard_error`).

    - ``agree``: |ours - paper| <= z sqrt(se_ours^2 + se_paper^2);
    - ``resolved``: our interval can tell a factor ``factor``: its half-width
      is at most |paper| (1 - 1/factor) (for k = 2: half the paper's value;
      an interval that narrow centred on the paper's value excludes both
      paper / k and paper x k), and it lies on the paper's side of 0; with
      ``margin`` (``at_least`` claims, where a ratio means nothing) the
      half-width is at most ``margin`` instead and the sign is not asked.

    Not agreeing -> **not reproduced**; agreeing and resolved ->
    **reproduced**; agreeing but not resolved (or an unbounded interval) ->
    **inconclusive**. A NaN estimate or bound -> **not estimable**; no paper
    value (or 0 under the factor rule) -> **not applicable**."""
    if paper_value is None or not math.isfinite(paper_value) or (margin is None and paper_value == 0):
        return NOT_APPLICABLE
    if math.isnan(estimate) or math.isnan(low) or math.isnan(high):
        return NOT_ESTIMABLE
    if low > high:
        raise ValueError(f"interval low {low} > high {high}")
    if not (math.isfinite(low) and math.isfinite(high)):
        return "inconclusive"
    z = _z(level)
    se_ours = (high - low) / (2.0 * z)
    se_paper = paper_standard_error(low, high, n_ours, n_paper, level)
    if not math.isfinite(se_paper):
        raise ValueError(f"n_ours {n_ours} and n_paper {n_paper} must be positive")
    agree = abs(estimate - paper_value) <= z * math.hypot(se_ours, se_paper)
    if not agree:
        return "not reproduced"
    half = (high - low) / 2.0
    if margin is not None:
        resolved = half <= margin
    else:
        same_side = low > 0 if paper_value > 0 else high < 0
        resolved = same_side and half <= abs(paper_value) * (1.0 - 1.0 / factor)
    return "reproduced" if resolved else "inconclusive"


# ---------------------------------------------------------------------------


def _row(cid, claim, paper_value, est, low, high, direction, rule, quantity, data, *, valid_share=1.0,
         magnitude=None, p_value=float("nan"), margin=None, n=float("nan"), n_paper=float("nan"),
         paper_source=PRINTED, settings=SETTINGS):
    """One claim row. ``direction``: (rule, sign) for ``beats`` / ``best``,
    (rule, margin) for ``at_least``, (rule, bound) for ``above`` / ``below``
    -> :func:`verdict` on ``[low, high]``, the parameter kept in the row's
    ``sign`` / ``threshold`` (so every verdict can be recomputed from its
    row alone); or a fixed verdict string. ``magnitude`` None ->
    :func:`magnitude_verdict`. The
    effect ratio is given for ``beats`` and ``best`` claims with a printed
    paper value only (module docstring)."""
    sign = threshold = float("nan")
    if isinstance(direction, tuple):  # (rule, its parameter): the verdict follows from the row's own interval
        kind, param = direction
        if kind != rule:
            raise ValueError(f"claim {cid}: verdict rule {kind!r} is not the row's rule {rule!r}")
        if rule in ("beats", "best"):
            sign, direction = param, verdict(rule, low, high, direction=param)
        elif rule == "at_least":
            threshold, direction = param, verdict(rule, low, high, margin=param)
        else:
            threshold, direction = param, verdict(rule, low, high, bound=param)
    if rule in ("beats", "best") and paper_source == PRINTED:
        ratio, r_lo, r_hi = effect_ratio(est, low, high, paper_value)
    else:
        ratio = r_lo = r_hi = float("nan")
    if magnitude is None:
        magnitude = magnitude_verdict(est, low, high, paper_value, n_ours=n, n_paper=n_paper,
                                      factor=settings.magnitude_factor, margin=margin, level=settings.level)
    paper_se = (paper_standard_error(low, high, n, n_paper, settings.level)
                if magnitude not in (NOT_APPLICABLE,) else float("nan"))
    return dict(id=cid, claim=claim, direction=direction, magnitude=magnitude, paper_value=paper_value,
                paper_source=paper_source, paper_se=paper_se, ours=est, ci_low=low, ci_high=high,
                valid_share=valid_share, n=n, n_paper=n_paper, sign=sign, threshold=threshold, effect_ratio=ratio, ratio_low=r_lo, ratio_high=r_hi,
                p_value=p_value, p_holm=float("nan"), family="", basis=BASIS, rule=rule, quantity=quantity, data=data)


def _reliability_interval(log, rng, n_resamples, level):
    """(estimate, low, high, valid share) of successes / attempts."""
    from sfo_repro.stats import bootstrap_ratio_of_sums

    t = per_trial_table(log)
    return bootstrap_ratio_of_sums(t["r"].to_numpy(), t["attempts"].to_numpy(), rng, n_resamples=n_resamples,
                                   level=level, with_share=True)


_NAMES = {m: METRICS[m].label for m in ("sfr", "msl", "mpph", "posp")}


def _from_significance(significance: pd.DataFrame | None, env: str, policy: str, metric: str):
    """(estimate, low, high, valid share, n, p) of ``metric``'s difference
    policy - markov from a :func:`sfo_repro.report.significance.significance_table`
    row, or None when the table has no such row: the claims state the
    significance table's numbers rather than computing them a second time."""
    if significance is None or metric not in ("sfr", "mpph"):
        return None
    sel = significance[(significance["env"] == env) & (significance["policy"] == policy)
                       & (significance["baseline"] == "markov")]
    if len(sel) != 1:
        return None
    r = sel.iloc[0]
    n = r["n_pairs"] if r["design"] == "paired" else min(r["n_a"], r["n_b"])
    return (float(r[f"{metric}_diff"]), float(r[f"{metric}_diff_low"]), float(r[f"{metric}_diff_high"]),
            float(r[f"{metric}_diff_valid"]), int(n), float(r[f"p_{metric}"]))


def _msl_histograms(log: pd.DataFrame, trials: pd.DataFrame) -> np.ndarray:
    """Per row of ``trials`` (a per-trial table of one env and policy), the
    histogram of its failure-run lengths (:func:`sfo_repro.report.tables.failure_run_histograms`)."""
    from sfo_repro.report.tables import failure_run_histograms

    keys = ["source", "env", "policy", "trial"]
    t = trials.copy()
    for k in ("source", "env"):
        t[k] = t[k].fillna("").astype(str) if k in t else ""
    return failure_run_histograms(log).reindex(pd.MultiIndex.from_frame(t[keys])).fillna(0).to_numpy(np.int64)


def simulation_claims(sim_log: pd.DataFrame, rng: np.random.Generator, *, n_resamples: int = STATS_SETTINGS.n_resamples,
                      n_permutations: int = STATS_SETTINGS.n_permutations,
                      settings: ClaimSettings = SETTINGS, significance: pd.DataFrame | None = None) -> list[dict]:
    """Table II's claims (paired on shared heaps within each env).

    significance : :func:`sfo_repro.report.significance.significance_table`
        of the same runs; when given, the SFR and MPPH differences, their
        intervals and p-values are read from it (one source per number)."""
    from sfo_repro.report.tables import bootstrap_pooled_difference

    rng = as_generator(rng)
    trials = per_trial_table(sim_log)
    level = settings.level
    rows = []
    envs = [e for e in TABLE_II_ENVS if e in set(trials["env"])]
    data = "simulation, paired on shared heaps"
    n_paper = int(paper.paper_values()["table_ii_trials"])

    def diff(env, metric, policy, g, test=False):
        given = _from_significance(significance, env, policy, metric)
        if given is not None:
            est, lo, hi, share, n, p = given
            return est, lo, hi, share, n, (p if test else float("nan"))
        a, b, tr = paired_values(trials, metric, env, "markov", policy)
        r = bootstrap_compare(a, b, g, paired=True, statistic="difference", n_resamples=n_resamples, level=level)
        p = permutation_test(a, b, g, paired=True, n_permutations=n_permutations).p_value if test else float("nan")
        return r.estimate, r.low, r.high, r.valid_share, len(tr), p

    for env in envs:
        for metric, direction in ((m, METRICS[m].better) for m in ("sfr", "mpph")):
            for policy in settings.non_markov:
                est, lo, hi, share, n, p = diff(env, metric, policy, rng.spawn(1)[0], test=True)
                pv = paper.table_ii(env, policy)[metric] - paper.table_ii(env, "markov")[metric]
                word = "lower" if direction < 0 else "higher"
                rows.append(_row(f"II-{env}-{metric}-{policy}",
                                 f"{env}: {policy} beats Markov in {_NAMES[metric]} ({word})", pv, est, lo, hi,
                                 ("beats", direction), "beats",
                                 f"{_NAMES[metric]} difference {policy} - markov", f"{data} (n = {n})",
                                 valid_share=share, p_value=p, n=n, n_paper=n_paper, settings=settings))
    for env in [e for e in settings.sfo_envs if e in envs]:
        est, lo, hi, share, n, p = diff(env, "posp", "cluster", rng.spawn(1)[0], test=True)
        pv = paper.table_ii(env, "cluster")["posp"] - paper.table_ii(env, "markov")["posp"]
        rows.append(_row(f"II-{env}-posp-cluster", f"{env}: cluster's POSP is below Markov's", pv, est, lo, hi,
                         ("beats", -1), "beats",
                         "POSP difference cluster - markov", f"{data} (n = {n})", valid_share=share,
                         p_value=p, n=n, n_paper=n_paper, settings=settings))
    for env in envs:
        for policy in ("circle", "swap"):
            est, lo, hi, share, n, _ = diff(env, "posp", policy, rng.spawn(1)[0])
            pv = paper.table_ii(env, policy)["posp"] - paper.table_ii(env, "markov")["posp"]
            rows.append(_row(f"II-{env}-posp-{policy}",
                             f"{env}: {policy} matches or exceeds Markov's POSP (margin {settings.posp_margin})", pv,
                             est, lo, hi, ("at_least", settings.posp_margin), "at_least",
                             f"POSP difference {policy} - markov", f"{data} (n = {n})", valid_share=share,
                             margin=settings.posp_margin, n=n, n_paper=n_paper, settings=settings))
    # MSL: a pooled median, not a mean of per-trial values; a claim wherever the paper's MSL is lower than Markov's
    for env in envs:
        t_env = trials[trials["env"] == env]
        base = t_env[t_env["policy"] == "markov"].sort_values("trial")
        for policy in settings.non_markov:
            pv = paper.table_ii(env, policy)["msl"] - paper.table_ii(env, "markov")["msl"]
            other = t_env[t_env["policy"] == policy].sort_values("trial")
            if not len(base) or not len(other) or not pv < 0:
                continue
            shared = sorted(set(base["trial"]) & set(other["trial"]))
            b_t, o_t = base[base["trial"].isin(shared)], other[other["trial"].isin(shared)]
            sub = sim_log[sim_log["env"] == env]
            est, lo, hi, share = bootstrap_pooled_difference(
                _msl_histograms(sub, b_t), _msl_histograms(sub, o_t), 0.5, rng.spawn(1)[0], paired=True,
                n_resamples=n_resamples, level=level)
            rows.append(_row(f"II-{env}-msl-{policy}", f"{env}: {policy} beats Markov in MSL (lower)", pv, est, lo,
                             hi, ("beats", -1), "beats",
                             f"MSL difference {policy} - markov (pooled medians of the failure runs)",
                             f"{data} (n = {len(shared)})", valid_share=share, n=len(shared), n_paper=n_paper,
                             settings=settings))
    bounds = paper.paper_values()["reliability"]
    if "egad" in envs:
        for policy in settings.non_markov:
            sub = sim_log[(sim_log["env"] == "egad") & (sim_log["policy"] == policy)]
            est, lo, hi, share = _reliability_interval(sub, rng.spawn(1)[0], n_resamples, level)
            b = bounds["egad_non_markov_min"]
            rows.append(_row(f"VI-egad-reliability-{policy}", f"egad: {policy}'s reliability is above {b:.0%}", b,
                             est, lo, hi, ("above", b), "above", "reliability (successes / attempts)",
                             "simulation, trials resampled", valid_share=share, magnitude=NOT_APPLICABLE,
                             paper_source="text", settings=settings))
    for env in [e for e in settings.sfo_envs if e in envs]:
        for policy in ("markov", *settings.non_markov):
            sub = sim_log[(sim_log["env"] == env) & (sim_log["policy"] == policy)]
            if not len(sub):
                continue
            est, lo, hi, share = _reliability_interval(sub, rng.spawn(1)[0], n_resamples, level)
            b = bounds["sfo_all_policies_max"]
            rows.append(_row(f"VI-{env}-reliability-{policy}", f"{env}: {policy}'s reliability is below {b:.0%}", b,
                             est, lo, hi, ("below", b), "below", "reliability (successes / attempts)",
                             "simulation, trials resampled", valid_share=share, magnitude=NOT_APPLICABLE,
                             paper_source="text", settings=settings))
    return rows


def dexnet_claims(plain_log: pd.DataFrame, rng: np.random.Generator, *,
                  n_resamples: int = STATS_SETTINGS.n_resamples, settings: ClaimSettings = SETTINGS) -> list[dict]:
    """Dex-Net 4.0's 95 % on standard objects (cited by the paper, Sec. I),
    against our Dex-Net stand-in (Markov) in the ``plain`` environment
    (uncoded SFO objects): the success of attempts on a fresh heap state
    (attempt 1 or right after a success, :func:`sfo_repro.report.baseline.fresh_state_success`),
    a ratio of sums over trials resampled. A bound: rule ``above``,
    magnitude not applicable."""
    from sfo_repro.stats import bootstrap_ratio_of_sums

    rng = as_generator(rng)
    df = plain_log[plain_log["policy"] == "markov"].sort_values(["trial", "attempt"])
    if not len(df):
        return []
    prev = df.groupby("trial")["success"].shift(1)
    fresh = df[(df["attempt"] == 1) | (prev == True)]  # noqa: E712  (NaN is not True)
    g = fresh.groupby("trial")["success"]
    succ, att = g.sum().to_numpy(np.float64), g.size().to_numpy(np.float64)
    est, lo, hi, share = bootstrap_ratio_of_sums(succ, att, rng, n_resamples=n_resamples, level=settings.level,
                                                 with_share=True)
    b = paper.paper_values()["dexnet_standard_reliability"]
    return [_row("I-plain-fresh-success-markov",
                 f"plain: Dex-Net (our Markov) succeeds on at least {b:.0%} of attempts on standard objects", b,
                 est, lo, hi, ("above", b), "above",
                 "success of attempts on a fresh heap state (attempt 1 or after a success)",
                 f"simulation, plain env (uncoded SFO objects), trials resampled (n = {len(succ)})",
                 valid_share=share, magnitude=NOT_APPLICABLE, n=len(succ), paper_source="text (Dex-Net 4.0)",
                 settings=settings)]


def radius_claims(correlation: pd.DataFrame, settings: ClaimSettings = SETTINGS) -> list[dict]:
    """Table III's claims from :func:`sfo_repro.report.tables.table3_correlation`.

    The claim (``III-radius-<metric>``) is like for like with the paper's -1:
    the Spearman correlation of the radius with the four radius *means*, its
    interval from resampling trials within each radius. The trial-level
    Spearman correlation follows as ``III-radius-<metric>-trials`` (the
    paper has no such number: magnitude not applicable).

    The paper prints no correlation: its -1 is *derived* from its monotone
    rows (``paper_source`` says so), and a rank correlation of four points
    has no factor-of-2 scale, so the magnitude is not applicable; the
    direction verdict is the test."""
    rows = []
    for metric in ("sfr", "posp"):
        sel = correlation[(correlation["metric"] == metric) & (correlation["method"] == "spearman")]
        means, per_trial = sel[sel["unit"] == "radius means"], sel[sel["unit"] == "trials"]
        if len(means):
            m = means.iloc[0]
            lo, hi = float(m["ci_low"]), float(m["ci_high"])
            rows.append(_row(f"III-radius-{metric}", f"radius correlates negatively with {_NAMES[metric]}",
                             float(m["paper_value"]), float(m["estimate"]), lo, hi,
                             ("beats", -1), "beats",
                             f"Spearman correlation of the radius with the {int(m['n'])} radius means (as the paper's)",
                             f"simulation, placement env, circle; {m['bootstrap']}",
                             valid_share=float(m.get("valid_share", 1.0)), magnitude=NOT_APPLICABLE,
                             n=int(m["n"]), paper_source=DERIVED_CORRELATION, settings=settings))
        if len(per_trial):
            r = per_trial.iloc[0]
            lo, hi = float(r["ci_low"]), float(r["ci_high"])
            rows.append(_row(f"III-radius-{metric}-trials",
                             f"radius correlates negatively with {_NAMES[metric]} (per trial)", float("nan"),
                             float(r["estimate"]), lo, hi, ("beats", -1), "beats",
                             "Spearman correlation of the radius with per-trial values (the paper has none)",
                             f"simulation, placement env, circle; {r['bootstrap']} (n = {int(r['n'])})",
                             valid_share=float(r.get("valid_share", 1.0)), magnitude=NOT_APPLICABLE,
                             settings=settings))
    return rows


def radius_msl_claims(radius_log: pd.DataFrame, rng: np.random.Generator, *,
                      n_resamples: int = STATS_SETTINGS.n_resamples, settings: ClaimSettings = SETTINGS) -> list[dict]:
    """Table III's MSL (3, 3, 2, 2 over the radii): the radius correlates
    negatively with MSL, ``III-radius-msl``, from
    :func:`sfo_repro.report.tables.radius_msl_correlation` (the paper's -0.894
    is derived from its rows: magnitude not applicable, as for the other
    radius claims)."""
    from sfo_repro.report.tables import radius_msl_correlation

    r = radius_msl_correlation(radius_log, rng, n_resamples=n_resamples, level=settings.level)
    return [_row("III-radius-msl", "radius correlates negatively with MSL", r["paper_value"], r["estimate"],
                 r["ci_low"], r["ci_high"], ("beats", -1), "beats",
                 f"Spearman correlation of the radius with the {r['n']} radius MSLs (pooled medians, as the paper's)",
                 "simulation, placement env, circle; percentile, trials resampled within each radius",
                 valid_share=r["valid_share"], magnitude=NOT_APPLICABLE, n=r["n"], paper_source=DERIVED_CORRELATION,
                 settings=settings)]


def _is_simulated_example(physical_log: pd.DataFrame) -> bool:
    from sfo_repro.report.physical import EXAMPLE_NAME

    if "source" not in physical_log:
        return False
    return any(Path(str(s)).name == EXAMPLE_NAME for s in physical_log["source"].unique())


def _mean_resamples(v: np.ndarray, rng: np.random.Generator, n_resamples: int) -> tuple[float, np.ndarray]:
    """(mean over finite values, (n_resamples,) resampled means; NaN where a
    resample has no finite value)."""
    ok = np.isfinite(v)
    x = np.where(ok, v, 0.0)
    k = ok.astype(np.float64)
    out = np.empty(n_resamples)
    pos = 0
    for size in resample_chunks(n_resamples, len(v)):
        idx = rng.integers(0, len(v), size=(size, len(v)))
        with np.errstate(invalid="ignore", divide="ignore"):
            out[pos:pos + size] = x[idx].sum(axis=1) / k[idx].sum(axis=1)
        pos += size
    return (float(x.sum() / k.sum()) if k.sum() else float("nan")), out


def _median_resamples(hists: np.ndarray, rng: np.random.Generator, n_resamples: int) -> tuple[float, np.ndarray]:
    """(pooled median, resampled pooled medians) of per-trial run-length histograms."""
    from sfo_repro.report.tables import histogram_quantile

    out = np.empty(n_resamples)
    pos = 0
    for size in resample_chunks(n_resamples, hists.size):
        idx = rng.integers(0, len(hists), size=(size, len(hists)))
        out[pos:pos + size] = histogram_quantile(hists[idx].sum(axis=1), 0.5)
        pos += size
    return float(histogram_quantile(hists.sum(axis=0), 0.5)), out


def _best_other(samples: dict[str, tuple[float, np.ndarray]], direction: int, best: str, level: float):
    """(estimate, low, high, valid share, runner-up) of best - (best of the
    others): ``direction`` +1 takes the others' max (MPPH), -1 their min
    (SFR, MSL). ``samples`` : per policy (point, resamples), each policy
    resampled on its own. One NaN rule for the point and every resample: a
    policy whose statistic is undefined (NaN; e.g. no picking heap in the
    resample) is left out of the runner-up choice (nanmax / nanmin), and the
    runner-up is recomputed in every resample."""
    others = [p for p in samples if p != best]
    b_point, b_res = samples[best]
    pts = np.array([samples[p][0] for p in others])
    res = np.vstack([samples[p][1] for p in others])
    pick = np.nanmax if direction > 0 else np.nanmin
    import warnings

    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns stay NaN
        stats = b_res - pick(res, axis=0)
        point = b_point - float(pick(pts)) if np.isfinite(pts).any() else float("nan")
    runner = others[int(np.nanargmax(pts) if direction > 0 else np.nanargmin(pts))] if np.isfinite(pts).any() else "none"
    low, high, n_valid = percentile_interval(stats, level)
    return point, low, high, n_valid / len(stats), runner


def physical_claims(physical_log: pd.DataFrame, rng: np.random.Generator, *, data_label: str,
                    t_pick_s: float = 12.0, n_resamples: int = STATS_SETTINGS.n_resamples,
                    n_permutations: int = STATS_SETTINGS.n_permutations, settings: ClaimSettings = SETTINGS,
                    simulated: bool | None = None, significance: pd.DataFrame | None = None) -> list[dict]:
    """Section VII's claims (independent samples per policy).

    simulated : the data are the SIMULATED example (None: decided from the
        ``source`` column, :data:`sfo_repro.report.physical.EXAMPLE_NAME`);
        then both verdicts are :data:`SIMULATED_EXAMPLE`, numbers still shown.
    significance : as :func:`simulation_claims`' (its physical rows).
    """
    rng = as_generator(rng)
    if simulated is None:
        simulated = _is_simulated_example(physical_log)
    trials = per_trial_table(physical_log.assign(env="physical"), t_pick_s)
    level = settings.level
    values_json = paper.paper_values()
    fig5 = values_json["fig5"]
    n_paper = int(values_json["fig5_trials_per_policy"])
    have = set(trials["policy"])
    rows = []

    def values(policy, metric):
        return trials.loc[trials["policy"] == policy, metric].to_numpy(np.float64)

    def n_of(*policies):
        return int(min(int((trials["policy"] == p).sum()) for p in policies))

    def compare(base, other, metric, statistic="difference"):
        g = rng.spawn(1)[0]
        r = bootstrap_compare(values(base, metric), values(other, metric), g, paired=False,
                              statistic=statistic, n_resamples=n_resamples, level=level)
        p = (permutation_test(values(base, metric), values(other, metric), g, paired=False,
                              n_permutations=n_permutations).p_value if statistic == "difference" else float("nan"))
        return r.estimate, r.low, r.high, r.valid_share, p

    if "markov" in have:
        for policy in [p for p in fig5 if p != "markov" and p in have]:
            for metric, direction in ((m, METRICS[m].better) for m in ("sfr", "mpph")):
                given = _from_significance(significance, "physical", policy, metric)
                est, lo, hi, share, p = given[:4] + given[5:] if given is not None else compare("markov", policy, metric)
                word = "lower" if direction < 0 else "higher"
                rows.append(_row(f"VII-{metric}-{policy}", f"physical: {policy} beats Markov in {_NAMES[metric]} ({word})",
                                 fig5[policy][metric] - fig5["markov"][metric], est, lo, hi,
                                 ("beats", direction), "beats",
                                 f"{_NAMES[metric]} difference {policy} - markov", data_label,
                                 valid_share=share, p_value=p, n=n_of("markov", policy), n_paper=n_paper,
                                 settings=settings))
        sub = physical_log[physical_log["policy"] == "markov"]
        est, lo, hi, share = _reliability_interval(sub, rng.spawn(1)[0], n_resamples, level)
        pv = values_json["reliability"]["physical_markov"]
        rows.append(_row("VII-reliability-markov", f"physical: Markov's reliability on the 12 SFOs is {pv:.0%}", pv,
                         est, lo, hi, NOT_APPLICABLE, "estimate", "reliability (successes / attempts)", data_label,
                         valid_share=share, n=n_of("markov"), n_paper=n_paper, paper_source="text", settings=settings))
    if "swap" in have:
        others = [p for p in fig5 if p != "swap" and p in have]
        for metric, direction in ((m, METRICS[m].better) for m in ("mpph", "sfr", "msl")):
            if not others:
                continue
            g = rng.spawn(1)[0]
            if metric == "msl":
                sub_trials = trials.assign(env=trials["env"].astype(str))
                log = physical_log.assign(env="physical")
                samples = {p: _median_resamples(_msl_histograms(log, sub_trials[sub_trials["policy"] == p]), g,
                                                n_resamples) for p in ["swap", *others]}
            else:
                samples = {p: _mean_resamples(values(p, metric), g, n_resamples) for p in ["swap", *others]}
            est, lo, hi, share, runner = _best_other(samples, direction, "swap", level)
            paper_others = {p: fig5[p][metric] for p in fig5 if p != "swap"}
            best_value = (max if direction > 0 else min)(paper_others.values())
            paper_runner = "/".join(p for p, v in paper_others.items() if v == best_value)
            pv = fig5["swap"][metric] - best_value
            rows.append(_row(f"VII-best-{metric}", f"physical: swap is the best policy in {_NAMES[metric]}", pv,
                             est, lo, hi, ("best", direction), "best",
                             f"{_NAMES[metric]} of swap minus the best other policy, each side its own runner-up "
                             f"(ours: {runner}, recomputed per resample; paper: {paper_runner})", data_label,
                             valid_share=share, n=n_of("swap", *others), n_paper=n_paper, settings=settings))
    gains = (("VII-gain-107", "markov", "swap", values_json["physical_swap_mpph_gain"],
              "physical: swap raises MPPH over Markov by {:.0f} %"),
             ("VII-gain-circle-cache", "cache", "circle", values_json["physical_circle_over_cache_mpph_gain"],
              "physical: circle's MPPH is {:.1f} % above cache's"))
    for cid, base, other, gain, text in gains:
        if {base, other} <= have:
            est, lo, hi, share, _ = compare(base, other, "mpph", statistic="ratio")
            pv = 100.0 * gain
            est, lo, hi = 100.0 * (est - 1.0), 100.0 * (lo - 1.0), 100.0 * (hi - 1.0)
            rows.append(_row(cid, text.format(pv), pv, est, lo, hi, ("beats", 1), "beats",
                             f"MPPH gain {other} / {base} - 1, %", data_label, valid_share=share,
                             n=n_of(base, other), n_paper=n_paper, settings=settings))
    if simulated:
        for row in rows:
            row["direction"] = row["magnitude"] = SIMULATED_EXAMPLE
    return rows


def perception_claims(perception_log: pd.DataFrame, rng: np.random.Generator, *,
                      n_resamples: int = STATS_SETTINGS.n_resamples, settings: ClaimSettings = SETTINGS) -> list[dict]:
    """Sec. VI-B's prediction, per SFO environment: cluster's POSP deficit vs
    Markov "is not an issue ... where segmentation techniques are not as
    exact" (:func:`sfo_repro.report.perception.posp_deficit`).

    In the paper's sign convention (deficit = POSP cluster - Markov,
    negative when cluster picks fewer): the row's ``ours`` is the change,
    deficit(estimated) - deficit(oracle), which equals POSP(cluster,
    estimated) - POSP(cluster, oracle) on shared heaps; ``quantity`` gives
    both deficits with their intervals. ``beats`` (+): the deficit shrinks.
    When our oracle deficit is not below 0 (interval not below 0) there is
    no deficit to shrink: :data:`NO_ORACLE_DEFICIT`. The paper gives no
    number for the estimated case: paper value NaN, magnitude not applicable."""
    from sfo_repro.report.perception import posp_deficit

    table = posp_deficit(perception_log[perception_log["env"].isin(settings.sfo_envs)], rng, policies=("cluster",),
                         n_resamples=n_resamples)
    rows = []
    for r in table.itertuples(index=False):
        has_deficit = r.deficit_oracle_high < 0
        v = ("beats", 1) if has_deficit else NO_ORACLE_DEFICIT
        rows.append(_row(f"VI-{r.env}-posp-deficit-estimated",
                         f"{r.env}: cluster's POSP deficit vs Markov shrinks under estimated (depth-only) perception",
                         float("nan"), r.change, r.change_low, r.change_high, v, "beats",
                         "POSP deficit cluster - markov (paper's sign; paper, oracle: "
                         f"{r.paper_deficit:+.3f}): oracle {r.deficit_oracle:+.3f} "
                         f"[{r.deficit_oracle_low:+.3f}, {r.deficit_oracle_high:+.3f}], estimated "
                         f"{r.deficit_estimated:+.3f} [{r.deficit_estimated_low:+.3f}, {r.deficit_estimated_high:+.3f}]; "
                         "ours = the change, estimated - oracle",
                         f"simulation, paired on shared heaps (n = {r.n_pairs})", magnitude=NOT_APPLICABLE,
                         settings=settings))
    return rows


def build_claims(sim_log: pd.DataFrame | None, correlation: pd.DataFrame | None, physical_log: pd.DataFrame | None,
                 rng: np.random.Generator, *, physical_label: str = "physical logs", t_pick_s: float = 12.0,
                 n_resamples: int = STATS_SETTINGS.n_resamples, n_permutations: int | None = None,
                 settings: ClaimSettings = SETTINGS, perception_log: pd.DataFrame | None = None,
                 physical_simulated: bool | None = None, significance: pd.DataFrame | None = None,
                 plain_log: pd.DataFrame | None = None, radius_log: pd.DataFrame | None = None) -> pd.DataFrame:
    """Every claim with its verdicts: :data:`CLAIM_COLUMNS`.

    sim_log : Table II runs (4 envs x markov, cluster, circle, swap).
    correlation : :func:`sfo_repro.report.tables.table3_correlation` output.
    physical_log : physical attempt logs; ``physical_label`` says which
        files (and that the example is SIMULATED, when it is);
        ``physical_simulated`` as :func:`physical_claims`' ``simulated``.
    perception_log : :func:`sfo_repro.report.perception.table2_perception_runs`
        output (oracle and estimated perception on shared heaps).
    significance : :func:`sfo_repro.report.significance.significance_table`
        of the same runs and logs (notebook 05's ``significance.csv``): the SFR
        and MPPH differences, intervals and p-values are read from it.
    plain_log : Markov's runs in the ``plain`` environment (:func:`dexnet_claims`).
    radius_log : Table III's runs (:func:`radius_msl_claims`: the MSL column).
    n_permutations : per claim p-value (None: ``n_resamples``).

    ``p_holm`` is Holm's adjustment within each question (:func:`apply_holm`,
    :func:`holm_family`) over the testable claims; ``family`` names it.
    """
    rng = as_generator(rng)
    g_sim, g_phys = rng.spawn(2)
    g_perc = rng.spawn(1)[0]
    g_plain = rng.spawn(1)[0]
    g_radius = rng.spawn(1)[0]
    n_perm = n_resamples if n_permutations is None else n_permutations
    rows = []
    if sim_log is not None:
        rows += simulation_claims(sim_log, g_sim, n_resamples=n_resamples, n_permutations=n_perm, settings=settings,
                                  significance=significance)
    if plain_log is not None:
        rows += dexnet_claims(plain_log, g_plain, n_resamples=n_resamples, settings=settings)
    if correlation is not None:
        rows += radius_claims(correlation, settings=settings)
    if radius_log is not None:
        rows += radius_msl_claims(radius_log, g_radius, n_resamples=n_resamples, settings=settings)
    if physical_log is not None:
        rows += physical_claims(physical_log, g_phys, data_label=physical_label, t_pick_s=t_pick_s,
                                n_resamples=n_resamples, n_permutations=n_perm, settings=settings,
                                simulated=physical_simulated, significance=significance)
    if perception_log is not None:
        rows += perception_claims(perception_log, g_perc, n_resamples=n_resamples, settings=settings)
    if not rows:
        raise UserInputError("no evidence given for any claim")
    table = pd.DataFrame(rows, columns=list(CLAIM_COLUMNS))
    return apply_holm(table, testable=~table["direction"].isin([SIMULATED_EXAMPLE, NO_ORACLE_DEFICIT]))


def verdict_counts(table: pd.DataFrame) -> pd.DataFrame:
    """How many claims got each (direction, magnitude) verdict pair:
    columns ``direction``, ``magnitude``, ``n``, most frequent first."""
    return (table.groupby(["direction", "magnitude"]).size().rename("n").reset_index()
            .sort_values(["n", "direction", "magnitude"], ascending=[False, True, True], ignore_index=True))


#: Columns :func:`with_robustness` adds.
ROBUSTNESS_COLUMNS = ("robust", "flips_under")


def robustness(table: pd.DataFrame) -> pd.DataFrame:
    """Per claim of a sensitivity long table (notebook 08's
    ``sensitivity_long.csv``, :func:`sfo_repro.report.sensitivity.sensitivity_table`):
    the default's direction verdict, ``robust`` (the same verdict under
    every variant) and ``flips_under`` (the variants whose verdict differs,
    with the verdict they give). Owned here, beside :func:`with_robustness`,
    so that ``claims.csv`` and ``sensitivity.csv`` state one robustness."""
    out = []
    for cid, g in table.groupby("id", sort=False):
        base = g.loc[g["variant"] == "default", "direction"]
        default = base.iloc[0] if len(base) else None
        flips = [f"{v} ({d})" for v, d in zip(g["variant"], g["direction"]) if v != "default" and d != default]
        out.append({"id": cid, "claim": g["claim"].iloc[0], "default": default, "robust": not flips,
                    "flips_under": "; ".join(flips)})
    return pd.DataFrame(out, columns=["id", "claim", "default", "robust", "flips_under"])


def with_robustness(table: pd.DataFrame, sensitivity_long: pd.DataFrame | None) -> pd.DataFrame:
    """``table`` with the sensitivity study's ``robust`` (yes / no, or "not
    studied" for claims outside it: the radius, physical and perception
    claims; "not studied (sensitivity_long.csv not computed)" for every claim
    when ``sensitivity_long`` is None) and ``flips_under`` (the variants that
    change the direction verdict) columns, from notebook 08's long table
    (:func:`sfo_repro.report.sensitivity.robustness`), never a second run of
    the study: ``sensitivity.csv`` and ``claims.csv`` say the same."""
    out = table.copy()
    if sensitivity_long is None:
        out["robust"], out["flips_under"] = "not studied (sensitivity_long.csv not computed)", ""
        return out
    r = robustness(sensitivity_long).set_index("id")
    out["robust"] = [("yes" if r.at[i, "robust"] else "no") if i in r.index else "not studied" for i in out["id"]]
    out["flips_under"] = [r.at[i, "flips_under"] if i in r.index else "" for i in out["id"]]
    return out


def read_inputs(out_dir: str | Path, *, n_trials: int, seed: int, variant: str | None,
                sensitivity_trials: int) -> tuple[pd.DataFrame, pd.DataFrame | None]:
    """The two artefacts the claims read instead of recomputing them
    (one source per number): notebook 05's ``significance.csv`` (SFR and
    MPPH differences, intervals, p-values) and notebook 08's
    ``sensitivity_long.csv`` (the robustness columns), both in ``out_dir``.

    Each must come from the runs the claims describe: significance at
    ``n_trials`` heaps with the same ``seed`` and ``variant`` (its
    provenance record and its ``n_pairs``), the sensitivity table at
    ``sensitivity_trials`` heaps and the same ``seed``; a mismatch is a
    :class:`UserInputError` naming the file and the values. A missing
    ``significance.csv`` is an error (run notebook 05 first: ``sfo-repro
    reproduce --only significance --only claims``); a missing
    ``sensitivity_long.csv`` gives None (the robustness column then says
    the study was not run)."""
    import json

    out = Path(out_dir)

    def provenance(stem):
        path = out / f"{stem}.provenance.json"
        return json.loads(path.read_text()).get("parameters", {}) if path.exists() else {}

    def check(stem, name, want, got):
        if got is not None and got != want:
            raise UserInputError(f"{out / (stem + '.csv')}: made with {name} = {got!r}, the claims need {want!r}; "
                                 f"re-run its notebook with the claims' parameters")

    sig_path = out / "significance.csv"
    if not sig_path.exists():
        raise UserInputError(f"{sig_path} does not exist: the claims read notebook 05's significance table "
                             "(sfo-repro reproduce --only significance --only claims)")
    sig = pd.read_csv(sig_path)
    p = provenance("significance")
    check("significance", "seed", seed, p.get("seed"))
    check("significance", "variant", variant, p.get("variant", variant))
    sim = sig[sig["design"] == "paired"]
    if len(sim) and (sim["n_pairs"] != n_trials).any():
        check("significance", "n_trials (n_pairs)", n_trials, int(sim["n_pairs"].iloc[0]))
    long_path = out / "sensitivity_long.csv"
    if not long_path.exists():
        return sig, None
    long = pd.read_csv(long_path)
    check("sensitivity_long", "seed", seed, provenance("sensitivity_long").get("seed"))
    if len(long) and (long["n_trials"] != sensitivity_trials).any():
        check("sensitivity_long", "n_trials", sensitivity_trials, int(long["n_trials"].iloc[0]))
    return sig, long
