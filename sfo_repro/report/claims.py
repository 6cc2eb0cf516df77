"""The paper's claims, one row each, with a verdict.

Every claim is a statement about a quantity with a 95 % percentile-bootstrap
interval (resampling whole trials: paired on shared heaps in simulation,
independent for physical logs). The verdict follows from the interval alone,
by a rule fixed before looking at the data (:func:`verdict`):

``beats`` (direction + : higher is better, - : lower is better), on the
    difference policy - Markov (or any signed quantity, e.g. a correlation
    claimed negative): the interval excludes 0 on the claimed side ->
    **reproduced**; excludes 0 on the other side -> **not reproduced**;
    contains 0 -> **inconclusive**.
``at_least`` ("matches or exceeds"), on the difference policy - Markov with
    an equivalence margin ``m`` (:attr:`ClaimSettings.posp_margin`): the
    interval lies above -m -> reproduced; below -m -> not reproduced; else
    inconclusive.
``above`` / ``below`` a bound ``b`` (reliability > 0.85, < 0.50): the
    interval lies entirely on the claimed side of b -> reproduced; entirely
    on the other side -> not reproduced; else inconclusive.
``magnitude`` (the "+107 %"), on the MPPH gain in %: the interval excludes
    the paper's value -> not reproduced; contains it and excludes 0 ->
    reproduced; contains both -> inconclusive (too few trials to tell).
``best`` (swap is the best physical policy), on swap - other for every
    other policy: every interval on swap's side -> reproduced; any interval
    on the other policy's side -> not reproduced; else inconclusive. The row
    reports the closest competitor.

The perception rows (:func:`perception_claims`, notebook ``07_perception``)
use ``beats`` (+) on the change of cluster's POSP deficit vs Markov under
estimated (depth-only) perception: POSP(cluster, estimated) -
POSP(cluster, oracle), paired on shared heaps.

An undefined interval (NaN) is inconclusive. A claim that does not
reproduce is a finding: nothing here is tuned to make a claim hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from sfo_repro import paper
from sfo_repro.environments import TABLE_II_ENVS
from sfo_repro.errors import UserInputError
from sfo_repro.metrics import per_trial_table
from sfo_repro.rng import as_generator
from sfo_repro.stats import SETTINGS as STATS_SETTINGS, bootstrap_compare, paired_values

VERDICTS = ("reproduced", "not reproduced", "inconclusive")
RULES = ("beats", "at_least", "above", "below", "magnitude", "best")


@dataclass(frozen=True)
class ClaimSettings:
    """posp_margin : equivalence margin of "match or exceed" for POSP (a
        fraction of the heap): 0.03 is about a third of one object of a
        12-object heap, smaller than any POSP gap the paper calls a
        difference (cluster's 0.11-0.13) and larger than the gaps it calls
        "similar" (0.01).
    level : interval level.
    non_markov : the simulated non-Markov policies (Table II).
    sfo_envs : the three SFO environments.
    """

    posp_margin: float = 0.03
    level: float = STATS_SETTINGS.level
    non_markov: tuple[str, ...] = ("cluster", "circle", "swap")
    sfo_envs: tuple[str, ...] = ("type", "placement", "both")


SETTINGS = ClaimSettings()

CLAIM_COLUMNS = ("id", "claim", "paper_value", "ours", "ci_low", "ci_high", "verdict", "rule", "quantity", "data")


def verdict(rule: str, low: float, high: float, *, direction: int = 1, margin: float = 0.0,
            bound: float = 0.0, paper_value: float | None = None) -> str:
    """The verdict of one claim from its interval ``[low, high]`` (module
    docstring). ``direction`` +1 / -1 for ``beats``; ``margin`` for
    ``at_least``; ``bound`` for ``above`` / ``below``; ``paper_value`` for
    ``magnitude``. ``best`` on one interval is ``beats``; several intervals
    go through :func:`best_verdict`."""
    if rule not in RULES:
        raise ValueError(f"unknown rule {rule!r}")
    if not (math.isfinite(low) and math.isfinite(high)):
        return "inconclusive"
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
    if rule == "below":
        return "reproduced" if high < bound else "not reproduced" if low > bound else "inconclusive"
    # magnitude
    if paper_value is None:
        raise ValueError("magnitude needs paper_value")
    if not low <= paper_value <= high:
        return "not reproduced"
    return "inconclusive" if low <= 0 <= high else "reproduced"


def best_verdict(intervals: list[tuple[float, float]], direction: int = 1) -> str:
    """``best``: every (low, high) of best - other on the claimed side ->
    reproduced; any on the other side -> not reproduced; else inconclusive."""
    each = [verdict("beats", lo, hi, direction=direction) for lo, hi in intervals]
    if not each:
        return "inconclusive"
    if "not reproduced" in each:
        return "not reproduced"
    return "reproduced" if all(v == "reproduced" for v in each) else "inconclusive"


# ---------------------------------------------------------------------------


def _row(cid, claim, paper_value, est, low, high, v, rule, quantity, data):
    return dict(id=cid, claim=claim, paper_value=paper_value, ours=est, ci_low=low, ci_high=high, verdict=v,
                rule=rule, quantity=quantity, data=data)


def _reliability_interval(log, rng, n_resamples, level):
    from sfo_repro.stats import bootstrap_ratio_of_sums

    t = per_trial_table(log)
    return bootstrap_ratio_of_sums(t["r"].to_numpy(), t["attempts"].to_numpy(), rng,
                                   n_resamples=n_resamples, level=level)


_NAMES = {"sfr": "SFR", "mpph": "MPPH", "posp": "POSP"}


def simulation_claims(sim_log: pd.DataFrame, rng: np.random.Generator, *, n_resamples: int = STATS_SETTINGS.n_resamples,
                      settings: ClaimSettings = SETTINGS) -> list[dict]:
    """Table II's claims (paired on shared heaps within each env)."""
    rng = as_generator(rng)
    trials = per_trial_table(sim_log)
    level = settings.level
    rows = []
    envs = [e for e in TABLE_II_ENVS if e in set(trials["env"])]
    data = "simulation, paired on shared heaps"

    def diff(env, metric, policy, g):
        a, b, tr = paired_values(trials, metric, env, "markov", policy)
        r = bootstrap_compare(a, b, g, paired=True, statistic="difference", n_resamples=n_resamples, level=level)
        return r, len(tr)

    for env in envs:
        for metric, direction in (("sfr", -1), ("mpph", 1)):
            for policy in settings.non_markov:
                r, n = diff(env, metric, policy, rng.spawn(1)[0])
                pv = paper.table_ii(env, policy)[metric] - paper.table_ii(env, "markov")[metric]
                word = "lower" if direction < 0 else "higher"
                rows.append(_row(f"II-{env}-{metric}-{policy}",
                                 f"{env}: {policy} beats Markov in {_NAMES[metric]} ({word})", pv, r.estimate, r.low,
                                 r.high, verdict("beats", r.low, r.high, direction=direction), "beats",
                                 f"{_NAMES[metric]} difference {policy} - markov", f"{data} (n = {n})"))
    for env in [e for e in settings.sfo_envs if e in envs]:
        r, n = diff(env, "posp", "cluster", rng.spawn(1)[0])
        pv = paper.table_ii(env, "cluster")["posp"] - paper.table_ii(env, "markov")["posp"]
        rows.append(_row(f"II-{env}-posp-cluster", f"{env}: cluster's POSP is below Markov's", pv, r.estimate, r.low,
                         r.high, verdict("beats", r.low, r.high, direction=-1), "beats",
                         "POSP difference cluster - markov", f"{data} (n = {n})"))
    for env in envs:
        for policy in ("circle", "swap"):
            r, n = diff(env, "posp", policy, rng.spawn(1)[0])
            pv = paper.table_ii(env, policy)["posp"] - paper.table_ii(env, "markov")["posp"]
            rows.append(_row(f"II-{env}-posp-{policy}",
                             f"{env}: {policy} matches or exceeds Markov's POSP (margin {settings.posp_margin})", pv,
                             r.estimate, r.low, r.high,
                             verdict("at_least", r.low, r.high, margin=settings.posp_margin), "at_least",
                             f"POSP difference {policy} - markov", f"{data} (n = {n})"))
    bounds = paper.paper_values()["reliability"]
    if "egad" in envs:
        for policy in settings.non_markov:
            sub = sim_log[(sim_log["env"] == "egad") & (sim_log["policy"] == policy)]
            est, lo, hi = _reliability_interval(sub, rng.spawn(1)[0], n_resamples, level)
            b = bounds["egad_non_markov_min"]
            rows.append(_row(f"VI-egad-reliability-{policy}", f"egad: {policy}'s reliability is above {b:.0%}", b,
                             est, lo, hi, verdict("above", lo, hi, bound=b), "above", "reliability (successes / attempts)",
                             "simulation, trials resampled"))
    for env in [e for e in settings.sfo_envs if e in envs]:
        for policy in ("markov", *settings.non_markov):
            sub = sim_log[(sim_log["env"] == env) & (sim_log["policy"] == policy)]
            if not len(sub):
                continue
            est, lo, hi = _reliability_interval(sub, rng.spawn(1)[0], n_resamples, level)
            b = bounds["sfo_all_policies_max"]
            rows.append(_row(f"VI-{env}-reliability-{policy}", f"{env}: {policy}'s reliability is below {b:.0%}", b,
                             est, lo, hi, verdict("below", lo, hi, bound=b), "below", "reliability (successes / attempts)",
                             "simulation, trials resampled"))
    return rows


def radius_claims(correlation: pd.DataFrame) -> list[dict]:
    """Table III's claims from :func:`sfo_repro.report.tables.table3_correlation`
    (the trial-level Spearman rows)."""
    rows = []
    for metric in ("sfr", "posp"):
        sel = correlation[(correlation["metric"] == metric) & (correlation["method"] == "spearman")
                          & (correlation["unit"] == "trials")]
        means = correlation[(correlation["metric"] == metric) & (correlation["method"] == "spearman")
                            & (correlation["unit"] == "radius means")]
        if not len(sel):
            continue
        r = sel.iloc[0]
        pv = float(means["paper_value"].iloc[0]) if len(means) else float("nan")
        rows.append(_row(f"III-radius-{metric}", f"radius correlates negatively with {_NAMES[metric]}", pv,
                         float(r["estimate"]), float(r["ci_low"]), float(r["ci_high"]),
                         verdict("beats", float(r["ci_low"]), float(r["ci_high"]), direction=-1), "beats",
                         "Spearman correlation over trials (paper: over its 4 radius rows)",
                         f"simulation, placement env, circle; {r['bootstrap']} (n = {int(r['n'])})"))
    return rows


def physical_claims(physical_log: pd.DataFrame, rng: np.random.Generator, *, data_label: str,
                    t_pick_s: float = 12.0, n_resamples: int = STATS_SETTINGS.n_resamples,
                    settings: ClaimSettings = SETTINGS) -> list[dict]:
    """Section VII's claims (independent samples per policy)."""
    rng = as_generator(rng)
    trials = per_trial_table(physical_log.assign(env="physical"), t_pick_s)
    level = settings.level
    fig5 = paper.paper_values()["fig5"]
    have = set(trials["policy"])
    rows = []

    def values(policy, metric):
        return trials.loc[trials["policy"] == policy, metric].to_numpy(np.float64)

    def compare(base, other, metric, statistic="difference"):
        return bootstrap_compare(values(base, metric), values(other, metric), rng.spawn(1)[0], paired=False,
                                 statistic=statistic, n_resamples=n_resamples, level=level)

    if "markov" in have:
        for policy in [p for p in fig5 if p != "markov" and p in have]:
            for metric, direction in (("sfr", -1), ("mpph", 1)):
                r = compare("markov", policy, metric)
                word = "lower" if direction < 0 else "higher"
                rows.append(_row(f"VII-{metric}-{policy}", f"physical: {policy} beats Markov in {_NAMES[metric]} ({word})",
                                 fig5[policy][metric] - fig5["markov"][metric], r.estimate, r.low, r.high,
                                 verdict("beats", r.low, r.high, direction=direction), "beats",
                                 f"{_NAMES[metric]} difference {policy} - markov", data_label))
    if "swap" in have:
        others = [p for p in fig5 if p != "swap" and p in have]
        for metric, direction in (("mpph", 1), ("sfr", -1)):
            res = {p: compare(p, "swap", metric) for p in others}
            if not res:
                continue
            closest = min(res, key=lambda p: direction * res[p].estimate)
            r = res[closest]
            v = best_verdict([(x.low, x.high) for x in res.values()], direction=direction)
            pv = min(direction * (fig5["swap"][metric] - fig5[p][metric]) for p in fig5 if p != "swap") * direction
            rows.append(_row(f"VII-best-{metric}", f"physical: swap is the best policy in {_NAMES[metric]}", pv,
                             r.estimate, r.low, r.high, v, "best",
                             f"{_NAMES[metric]} difference swap - {closest} (closest of {', '.join(others)})", data_label))
    if {"swap", "markov"} <= have:
        r = compare("markov", "swap", "mpph", statistic="ratio")
        pv = 100.0 * paper.paper_values()["physical_swap_mpph_gain"]
        lo, hi = 100.0 * (r.low - 1.0), 100.0 * (r.high - 1.0)
        rows.append(_row("VII-gain-107", "physical: swap raises MPPH over Markov by 107 %", pv,
                         100.0 * (r.estimate - 1.0), lo, hi, verdict("magnitude", lo, hi, paper_value=pv),
                         "magnitude", "MPPH gain swap / markov - 1, %", data_label))
    return rows


def perception_claims(perception_log: pd.DataFrame, rng: np.random.Generator, *,
                      n_resamples: int = STATS_SETTINGS.n_resamples, settings: ClaimSettings = SETTINGS) -> list[dict]:
    """Sec. VI-B's prediction, per SFO environment: cluster's POSP deficit vs
    Markov "is not an issue ... where segmentation techniques are not as
    exact". Quantity: the change of the deficit under estimated perception,
    POSP(cluster, estimated) - POSP(cluster, oracle) on shared heaps
    (:func:`sfo_repro.report.perception.posp_deficit`); ``beats`` with
    direction +1 (the deficit shrinks when the change is above 0). The
    paper value is its own (oracle) deficit cluster - Markov."""
    from sfo_repro.report.perception import posp_deficit

    table = posp_deficit(perception_log[perception_log["env"].isin(settings.sfo_envs)], rng, policies=("cluster",),
                         n_resamples=n_resamples)
    rows = []
    for r in table.itertuples(index=False):
        rows.append(_row(f"VI-{r.env}-posp-deficit-estimated",
                         f"{r.env}: cluster's POSP deficit vs Markov shrinks under estimated (depth-only) perception",
                         r.paper_deficit, r.change, r.change_low, r.change_high,
                         verdict("beats", r.change_low, r.change_high, direction=1), "beats",
                         "change of the POSP deficit: POSP cluster (estimated) - cluster (oracle); "
                         f"deficit vs markov (oracle) {r.deficit_oracle:+.3f} -> {r.deficit_estimated:+.3f}",
                         f"simulation, paired on shared heaps (n = {r.n_pairs})"))
    return rows


def build_claims(sim_log: pd.DataFrame | None, correlation: pd.DataFrame | None, physical_log: pd.DataFrame | None,
                 rng: np.random.Generator, *, physical_label: str = "physical logs", t_pick_s: float = 12.0,
                 n_resamples: int = STATS_SETTINGS.n_resamples, settings: ClaimSettings = SETTINGS,
                 perception_log: pd.DataFrame | None = None) -> pd.DataFrame:
    """Every claim with its verdict: :data:`CLAIM_COLUMNS`.

    sim_log : Table II runs (4 envs x markov, cluster, circle, swap).
    correlation : :func:`sfo_repro.report.tables.table3_correlation` output.
    physical_log : physical attempt logs; ``physical_label`` says which
        files (and that the example is SIMULATED, when it is).
    perception_log : :func:`sfo_repro.report.perception.table2_perception_runs`
        output (oracle and estimated perception on shared heaps).
    """
    rng = as_generator(rng)
    g_sim, g_phys = rng.spawn(2)
    g_perc = rng.spawn(1)[0]
    rows = []
    if sim_log is not None:
        rows += simulation_claims(sim_log, g_sim, n_resamples=n_resamples, settings=settings)
    if correlation is not None:
        rows += radius_claims(correlation)
    if physical_log is not None:
        rows += physical_claims(physical_log, g_phys, data_label=physical_label, t_pick_s=t_pick_s,
                                n_resamples=n_resamples, settings=settings)
    if perception_log is not None:
        rows += perception_claims(perception_log, g_perc, n_resamples=n_resamples, settings=settings)
    if not rows:
        raise UserInputError("no evidence given for any claim")
    return pd.DataFrame(rows, columns=list(CLAIM_COLUMNS))
