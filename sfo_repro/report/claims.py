"""The paper's claims, one row each, with two verdicts.

Every claim is a statement about a quantity with a 95 % percentile-bootstrap
interval (resampling whole trials: paired on shared heaps in simulation,
independent for physical logs), the share of resamples in which the quantity
was finite (``valid_share``; below 99 % the interval is unbounded or not
estimable, :mod:`sfo_repro.stats`), the **effect ratio** ours / paper with
its interval (the interval divided by the paper's value), and two verdicts
fixed before looking at the data:

**direction** (:func:`verdict`), as before:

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
``best`` (swap is the best physical policy): ``beats`` on swap minus the
    best *other* policy, each data set taking its own runner-up (ours: the
    best other policy of our data, recomputed in every resample; the paper's:
    the best other of Fig. 5).

A NaN interval is **not estimable**. Physical claims on the shipped
SIMULATED example (``data/physical/example_simulated.csv`` among the files)
are **not testable (simulated example data)**, numbers still shown; a user's
real CSVs get the rules above.

**magnitude** (:func:`magnitude_verdict`): is our effect the paper's size?
With R = [low, high] / paper_value (the effect ratio's interval) and the
factor k = :attr:`ClaimSettings.magnitude_factor` (2):

- the paper's value lies inside our interval (1 in R), or R lies inside
  [1/k, k] -> **reproduced**;
- R misses [1/k, k] entirely (our effect is more than k times the paper's,
  less than 1/k of it, or of the other sign) -> **not reproduced**;
- else -> **inconclusive**.

For ``at_least`` claims (POSP "similar or more", paper differences of
-0.01 to 0.06, where a ratio means nothing) the factor is replaced by the
additive margin m: inside [pv - m, pv + m] -> reproduced, disjoint from
it -> not reproduced. Bounds (``above`` / ``below``) and quantities the
paper gives no number for are ``not applicable``.

**Multiplicity.** The intervals are unadjusted 95 % intervals, one per claim.
The ``beats`` and ``best`` claims on policy differences also carry a
two-sided permutation p-value (paired label swaps in simulation, label
shuffles for physical logs) and its Holm adjustment ``p_holm`` over the
family of every claim with a p-value (the count is in the ``family``
column); ``significance.csv`` adjusts its own family of 32 tests.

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
RULES = ("beats", "at_least", "above", "below", "best")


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

CLAIM_COLUMNS = ("id", "claim", "direction", "magnitude", "paper_value", "ours", "ci_low", "ci_high",
                 "valid_share", "effect_ratio", "ratio_low", "ratio_high", "p_value", "p_holm", "family", "rule",
                 "quantity", "data")


def verdict(rule: str, low: float, high: float, *, direction: int = 1, margin: float = 0.0,
            bound: float = 0.0) -> str:
    """The direction verdict of one claim from its interval ``[low, high]``
    (module docstring; bounds may be infinite). ``direction`` +1 / -1 for
    ``beats`` and ``best``; ``margin`` for ``at_least``; ``bound`` for
    ``above`` / ``below``. A NaN bound -> ``not estimable``."""
    if rule not in RULES:
        raise ValueError(f"unknown rule {rule!r}")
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


def magnitude_verdict(low: float, high: float, paper_value: float, *, factor: float = SETTINGS.magnitude_factor,
                      margin: float | None = None) -> str:
    """The magnitude verdict (module docstring): is the paper's value inside
    ``[low, high]``, or is the interval within a factor ``factor`` of it?
    With ``margin`` the tolerance is additive instead (``at_least`` claims):
    ``[paper_value - margin, paper_value + margin]``."""
    if paper_value is None or not math.isfinite(paper_value):
        return NOT_APPLICABLE
    if math.isnan(low) or math.isnan(high):
        return NOT_ESTIMABLE
    if low <= paper_value <= high:
        return "reproduced"
    if margin is not None:
        lo_ok, hi_ok = paper_value - margin, paper_value + margin
        inside = lo_ok <= low and high <= hi_ok
        disjoint = high < lo_ok or low > hi_ok
    else:
        if paper_value == 0:
            return NOT_APPLICABLE
        _, r_lo, r_hi = effect_ratio(0.0, low, high, paper_value)
        inside = 1.0 / factor <= r_lo and r_hi <= factor
        disjoint = r_hi < 1.0 / factor or r_lo > factor
    return "reproduced" if inside else "not reproduced" if disjoint else "inconclusive"


# ---------------------------------------------------------------------------


def _row(cid, claim, paper_value, est, low, high, direction, rule, quantity, data, *, valid_share=1.0,
         magnitude=None, p_value=float("nan"), margin=None, settings=SETTINGS):
    """One claim row; ``magnitude`` None -> :func:`magnitude_verdict`."""
    ratio, r_lo, r_hi = effect_ratio(est, low, high, paper_value)
    if magnitude is None:
        magnitude = magnitude_verdict(low, high, paper_value, factor=settings.magnitude_factor, margin=margin)
    return dict(id=cid, claim=claim, direction=direction, magnitude=magnitude, paper_value=paper_value, ours=est,
                ci_low=low, ci_high=high, valid_share=valid_share, effect_ratio=ratio, ratio_low=r_lo,
                ratio_high=r_hi, p_value=p_value, p_holm=float("nan"), family="", rule=rule, quantity=quantity,
                data=data)


def _reliability_interval(log, rng, n_resamples, level):
    """(estimate, low, high, valid share) of successes / attempts."""
    from sfo_repro.stats import bootstrap_ratio_of_sums

    t = per_trial_table(log)
    return bootstrap_ratio_of_sums(t["r"].to_numpy(), t["attempts"].to_numpy(), rng, n_resamples=n_resamples,
                                   level=level, with_share=True)


_NAMES = {m: METRICS[m].label for m in ("sfr", "mpph", "posp")}


def simulation_claims(sim_log: pd.DataFrame, rng: np.random.Generator, *, n_resamples: int = STATS_SETTINGS.n_resamples,
                      n_permutations: int = STATS_SETTINGS.n_permutations,
                      settings: ClaimSettings = SETTINGS) -> list[dict]:
    """Table II's claims (paired on shared heaps within each env)."""
    rng = as_generator(rng)
    trials = per_trial_table(sim_log)
    level = settings.level
    rows = []
    envs = [e for e in TABLE_II_ENVS if e in set(trials["env"])]
    data = "simulation, paired on shared heaps"

    def diff(env, metric, policy, g, test=False):
        a, b, tr = paired_values(trials, metric, env, "markov", policy)
        r = bootstrap_compare(a, b, g, paired=True, statistic="difference", n_resamples=n_resamples, level=level)
        p = permutation_test(a, b, g, paired=True, n_permutations=n_permutations).p_value if test else float("nan")
        return r, len(tr), p

    for env in envs:
        for metric, direction in ((m, METRICS[m].better) for m in ("sfr", "mpph")):
            for policy in settings.non_markov:
                r, n, p = diff(env, metric, policy, rng.spawn(1)[0], test=True)
                pv = paper.table_ii(env, policy)[metric] - paper.table_ii(env, "markov")[metric]
                word = "lower" if direction < 0 else "higher"
                rows.append(_row(f"II-{env}-{metric}-{policy}",
                                 f"{env}: {policy} beats Markov in {_NAMES[metric]} ({word})", pv, r.estimate, r.low,
                                 r.high, verdict("beats", r.low, r.high, direction=direction), "beats",
                                 f"{_NAMES[metric]} difference {policy} - markov", f"{data} (n = {n})",
                                 valid_share=r.valid_share, p_value=p, settings=settings))
    for env in [e for e in settings.sfo_envs if e in envs]:
        r, n, p = diff(env, "posp", "cluster", rng.spawn(1)[0], test=True)
        pv = paper.table_ii(env, "cluster")["posp"] - paper.table_ii(env, "markov")["posp"]
        rows.append(_row(f"II-{env}-posp-cluster", f"{env}: cluster's POSP is below Markov's", pv, r.estimate, r.low,
                         r.high, verdict("beats", r.low, r.high, direction=-1), "beats",
                         "POSP difference cluster - markov", f"{data} (n = {n})", valid_share=r.valid_share,
                         p_value=p, settings=settings))
    for env in envs:
        for policy in ("circle", "swap"):
            r, n, _ = diff(env, "posp", policy, rng.spawn(1)[0])
            pv = paper.table_ii(env, policy)["posp"] - paper.table_ii(env, "markov")["posp"]
            rows.append(_row(f"II-{env}-posp-{policy}",
                             f"{env}: {policy} matches or exceeds Markov's POSP (margin {settings.posp_margin})", pv,
                             r.estimate, r.low, r.high,
                             verdict("at_least", r.low, r.high, margin=settings.posp_margin), "at_least",
                             f"POSP difference {policy} - markov", f"{data} (n = {n})", valid_share=r.valid_share,
                             margin=settings.posp_margin, settings=settings))
    bounds = paper.paper_values()["reliability"]
    if "egad" in envs:
        for policy in settings.non_markov:
            sub = sim_log[(sim_log["env"] == "egad") & (sim_log["policy"] == policy)]
            est, lo, hi, share = _reliability_interval(sub, rng.spawn(1)[0], n_resamples, level)
            b = bounds["egad_non_markov_min"]
            rows.append(_row(f"VI-egad-reliability-{policy}", f"egad: {policy}'s reliability is above {b:.0%}", b,
                             est, lo, hi, verdict("above", lo, hi, bound=b), "above", "reliability (successes / attempts)",
                             "simulation, trials resampled", valid_share=share, magnitude=NOT_APPLICABLE,
                             settings=settings))
    for env in [e for e in settings.sfo_envs if e in envs]:
        for policy in ("markov", *settings.non_markov):
            sub = sim_log[(sim_log["env"] == env) & (sim_log["policy"] == policy)]
            if not len(sub):
                continue
            est, lo, hi, share = _reliability_interval(sub, rng.spawn(1)[0], n_resamples, level)
            b = bounds["sfo_all_policies_max"]
            rows.append(_row(f"VI-{env}-reliability-{policy}", f"{env}: {policy}'s reliability is below {b:.0%}", b,
                             est, lo, hi, verdict("below", lo, hi, bound=b), "below", "reliability (successes / attempts)",
                             "simulation, trials resampled", valid_share=share, magnitude=NOT_APPLICABLE,
                             settings=settings))
    for r in rows:  # a bound is not an effect: no ratio
        if r["rule"] in ("above", "below"):
            r["effect_ratio"] = r["ratio_low"] = r["ratio_high"] = float("nan")
    return rows


def radius_claims(correlation: pd.DataFrame, settings: ClaimSettings = SETTINGS) -> list[dict]:
    """Table III's claims from :func:`sfo_repro.report.tables.table3_correlation`.

    The claim (``III-radius-<metric>``) is like for like with the paper's -1:
    the Spearman correlation of the radius with the four radius *means*, its
    interval from resampling trials within each radius. The trial-level
    Spearman correlation follows as ``III-radius-<metric>-trials`` (the
    paper has no such number: magnitude not applicable)."""
    rows = []
    for metric in ("sfr", "posp"):
        sel = correlation[(correlation["metric"] == metric) & (correlation["method"] == "spearman")]
        means, per_trial = sel[sel["unit"] == "radius means"], sel[sel["unit"] == "trials"]
        if len(means):
            m = means.iloc[0]
            lo, hi = float(m["ci_low"]), float(m["ci_high"])
            rows.append(_row(f"III-radius-{metric}", f"radius correlates negatively with {_NAMES[metric]}",
                             float(m["paper_value"]), float(m["estimate"]), lo, hi,
                             verdict("beats", lo, hi, direction=-1), "beats",
                             f"Spearman correlation of the radius with the {int(m['n'])} radius means (as the paper's)",
                             f"simulation, placement env, circle; {m['bootstrap']}",
                             valid_share=float(m.get("valid_share", 1.0)), settings=settings))
        if len(per_trial):
            r = per_trial.iloc[0]
            lo, hi = float(r["ci_low"]), float(r["ci_high"])
            rows.append(_row(f"III-radius-{metric}-trials",
                             f"radius correlates negatively with {_NAMES[metric]} (per trial)", float("nan"),
                             float(r["estimate"]), lo, hi, verdict("beats", lo, hi, direction=-1), "beats",
                             "Spearman correlation of the radius with per-trial values (the paper has none)",
                             f"simulation, placement env, circle; {r['bootstrap']} (n = {int(r['n'])})",
                             valid_share=float(r.get("valid_share", 1.0)), magnitude=NOT_APPLICABLE,
                             settings=settings))
    return rows


def _is_simulated_example(physical_log: pd.DataFrame) -> bool:
    from sfo_repro.report.physical import EXAMPLE_NAME

    if "source" not in physical_log:
        return False
    return any(Path(str(s)).name == EXAMPLE_NAME for s in physical_log["source"].unique())


def _best_other(trials: pd.DataFrame, metric: str, direction: int, best: str, others: list[str],
                rng: np.random.Generator, n_resamples: int, level: float):
    """(estimate, low, high, valid share, runner-up) of best - (best of the
    others): ``direction`` +1 takes the others' max (MPPH), -1 their min
    (SFR); each policy resampled on its own, the runner-up recomputed in
    every resample."""
    def means(policy):
        v = trials.loc[trials["policy"] == policy, metric].to_numpy(np.float64)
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
        point = float(x.sum() / k.sum()) if k.sum() else float("nan")
        return point, out

    b_point, b_res = means(best)
    pts, res = zip(*(means(p) for p in others))
    pts, res = np.array(pts), np.vstack(res)
    pick = np.nanmax if direction > 0 else np.nanmin
    with np.errstate(invalid="ignore"):
        stats = b_res - (res.max(axis=0) if direction > 0 else res.min(axis=0))
    runner = others[int(np.nanargmax(pts) if direction > 0 else np.nanargmin(pts))]
    low, high, n_valid = percentile_interval(stats, level)
    return b_point - float(pick(pts)), low, high, n_valid / n_resamples, runner


def physical_claims(physical_log: pd.DataFrame, rng: np.random.Generator, *, data_label: str,
                    t_pick_s: float = 12.0, n_resamples: int = STATS_SETTINGS.n_resamples,
                    n_permutations: int = STATS_SETTINGS.n_permutations, settings: ClaimSettings = SETTINGS,
                    simulated: bool | None = None) -> list[dict]:
    """Section VII's claims (independent samples per policy).

    simulated : the data are the SIMULATED example (None: decided from the
        ``source`` column, :data:`sfo_repro.report.physical.EXAMPLE_NAME`);
        then both verdicts are :data:`SIMULATED_EXAMPLE`, numbers still shown.
    """
    rng = as_generator(rng)
    if simulated is None:
        simulated = _is_simulated_example(physical_log)
    trials = per_trial_table(physical_log.assign(env="physical"), t_pick_s)
    level = settings.level
    fig5 = paper.paper_values()["fig5"]
    have = set(trials["policy"])
    rows = []

    def values(policy, metric):
        return trials.loc[trials["policy"] == policy, metric].to_numpy(np.float64)

    def compare(base, other, metric, statistic="difference"):
        g = rng.spawn(1)[0]
        r = bootstrap_compare(values(base, metric), values(other, metric), g, paired=False,
                              statistic=statistic, n_resamples=n_resamples, level=level)
        p = (permutation_test(values(base, metric), values(other, metric), g, paired=False,
                              n_permutations=n_permutations).p_value if statistic == "difference" else float("nan"))
        return r, p

    if "markov" in have:
        for policy in [p for p in fig5 if p != "markov" and p in have]:
            for metric, direction in ((m, METRICS[m].better) for m in ("sfr", "mpph")):
                r, p = compare("markov", policy, metric)
                word = "lower" if direction < 0 else "higher"
                rows.append(_row(f"VII-{metric}-{policy}", f"physical: {policy} beats Markov in {_NAMES[metric]} ({word})",
                                 fig5[policy][metric] - fig5["markov"][metric], r.estimate, r.low, r.high,
                                 verdict("beats", r.low, r.high, direction=direction), "beats",
                                 f"{_NAMES[metric]} difference {policy} - markov", data_label,
                                 valid_share=r.valid_share, p_value=p, settings=settings))
    if "swap" in have:
        others = [p for p in fig5 if p != "swap" and p in have]
        for metric, direction in ((m, METRICS[m].better) for m in ("mpph", "sfr")):
            if not others:
                continue
            est, lo, hi, share, runner = _best_other(trials, metric, direction, "swap", others, rng.spawn(1)[0],
                                                     n_resamples, level)
            paper_others = {p: fig5[p][metric] for p in fig5 if p != "swap"}
            paper_runner = (max if direction > 0 else min)(paper_others, key=paper_others.get)
            pv = fig5["swap"][metric] - paper_others[paper_runner]
            rows.append(_row(f"VII-best-{metric}", f"physical: swap is the best policy in {_NAMES[metric]}", pv,
                             est, lo, hi, verdict("best", lo, hi, direction=direction), "best",
                             f"{_NAMES[metric]} of swap minus the best other policy, each side its own runner-up "
                             f"(ours: {runner}, recomputed per resample; paper: {paper_runner})", data_label,
                             valid_share=share, settings=settings))
    if {"swap", "markov"} <= have:
        r, _ = compare("markov", "swap", "mpph", statistic="ratio")
        pv = 100.0 * paper.paper_values()["physical_swap_mpph_gain"]
        lo, hi = 100.0 * (r.low - 1.0), 100.0 * (r.high - 1.0)
        rows.append(_row("VII-gain-107", "physical: swap raises MPPH over Markov by 107 %", pv,
                         100.0 * (r.estimate - 1.0), lo, hi, verdict("beats", lo, hi, direction=1),
                         "beats", "MPPH gain swap / markov - 1, %", data_label, valid_share=r.valid_share,
                         settings=settings))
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
        v = verdict("beats", r.change_low, r.change_high, direction=1) if has_deficit else NO_ORACLE_DEFICIT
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
                 physical_simulated: bool | None = None) -> pd.DataFrame:
    """Every claim with its verdicts: :data:`CLAIM_COLUMNS`.

    sim_log : Table II runs (4 envs x markov, cluster, circle, swap).
    correlation : :func:`sfo_repro.report.tables.table3_correlation` output.
    physical_log : physical attempt logs; ``physical_label`` says which
        files (and that the example is SIMULATED, when it is);
        ``physical_simulated`` as :func:`physical_claims`' ``simulated``.
    perception_log : :func:`sfo_repro.report.perception.table2_perception_runs`
        output (oracle and estimated perception on shared heaps).
    n_permutations : per claim p-value (None: ``n_resamples``).

    ``p_holm`` is Holm's adjustment over every claim with a p-value;
    ``family`` names that family and its size (module docstring).
    """
    rng = as_generator(rng)
    g_sim, g_phys = rng.spawn(2)
    g_perc = rng.spawn(1)[0]
    n_perm = n_resamples if n_permutations is None else n_permutations
    rows = []
    if sim_log is not None:
        rows += simulation_claims(sim_log, g_sim, n_resamples=n_resamples, n_permutations=n_perm, settings=settings)
    if correlation is not None:
        rows += radius_claims(correlation, settings=settings)
    if physical_log is not None:
        rows += physical_claims(physical_log, g_phys, data_label=physical_label, t_pick_s=t_pick_s,
                                n_resamples=n_resamples, n_permutations=n_perm, settings=settings,
                                simulated=physical_simulated)
    if perception_log is not None:
        rows += perception_claims(perception_log, g_perc, n_resamples=n_resamples, settings=settings)
    if not rows:
        raise UserInputError("no evidence given for any claim")
    table = pd.DataFrame(rows, columns=list(CLAIM_COLUMNS))
    p = table["p_value"].to_numpy(np.float64)
    table["p_holm"] = holm(p)
    n_family = int(np.isfinite(p).sum())
    table["family"] = [f"Holm over the {n_family} claims with a permutation p-value" if np.isfinite(x)
                       else "unadjusted 95 % interval" for x in p]
    return table


def verdict_counts(table: pd.DataFrame) -> pd.DataFrame:
    """How many claims got each (direction, magnitude) verdict pair:
    columns ``direction``, ``magnitude``, ``n``, most frequent first."""
    return (table.groupby(["direction", "magnitude"]).size().rename("n").reset_index()
            .sort_values(["n", "direction", "magnitude"], ascending=[False, True, True], ignore_index=True))


#: Columns :func:`with_robustness` adds.
ROBUSTNESS_COLUMNS = ("robust", "flips_under")


def with_robustness(table: pd.DataFrame, robust: pd.DataFrame) -> pd.DataFrame:
    """``table`` with the sensitivity study's ``robust`` (yes / no, or "not
    studied" for claims outside it: the radius, physical and perception
    claims) and ``flips_under`` (the variants that change the direction
    verdict) columns (:func:`sfo_repro.report.sensitivity.robustness`)."""
    r = robust.set_index("id")
    out = table.copy()
    out["robust"] = [("yes" if r.at[i, "robust"] else "no") if i in r.index else "not studied" for i in out["id"]]
    out["flips_under"] = [r.at[i, "flips_under"] if i in r.index else "" for i in out["id"]]
    return out
