"""Significance and power tables: thin wrappers around :mod:`sfo_repro.stats`.

:func:`significance_table` compares every non-Markov policy with Markov

- in each simulated environment, **paired** on the shared heaps (trial i of
  every policy is the same heap), and
- in the physical logs, as **independent** samples (each policy had its own
  heaps),

giving the MPPH difference and ratio (the paper's "+107 %" is ratio - 1) and
the SFR difference, each with a 95 % percentile-bootstrap interval that
resamples whole trials, and two-sided permutation p-values. The Holm
correction (statsmodels ``multipletests(method='holm')``) runs within each
question, the families of :func:`sfo_repro.report.claims.holm_family`: the
simulation's SFR and MPPH tests form one (Table II's), the physical ones
another (Fig. 5's; none on the SIMULATED example, which tests nothing), so
a test has the same adjusted p here and in ``claims.csv``.

:func:`power_table` answers a lab's question: how many heaps per policy do
we need for the MPPH comparison with Markov (swap first) to come out
"reproduced" with 80 % power? From a pilot the lab supplies (its physical
CSVs) by bootstrap, resampling the pilot's heaps (no normal theory); on the
shipped SIMULATED example the rows are labelled a demonstration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from sfo_repro import paper
from sfo_repro.errors import UserInputError
from sfo_repro.metrics import per_trial_table
from sfo_repro.report import claims
from sfo_repro.rng import as_generator
from sfo_repro.stats import SETTINGS as STATS_SETTINGS, comparison_table, effect_size, holm, simulated_power


@dataclass(frozen=True)
class PowerSettings:
    """alpha : two-sided test level. power : target power.
    n_simulations : simulated experiments per power check (Monte-Carlo SE of
    a power near 0.8 is about 0.02 at 400; the bootstrap from a pilot runs a
    nested bootstrap of 400 resamples in each).
    baseline, target : the paper's headline comparison (Fig. 5)."""

    alpha: float = 0.05
    power: float = 0.8
    n_simulations: int = 400
    baseline: str = "markov"
    target: str = "swap"


POWER = PowerSettings()

SIGNIFICANCE_COLUMNS = (
    "data", "env", "policy", "baseline", "design", "n_pairs", "n_a", "n_b",
    "mpph_baseline", "mpph_policy", "mpph_diff", "mpph_diff_low", "mpph_diff_high", "mpph_diff_valid",
    "mpph_diff_paper", "mpph_ratio", "mpph_ratio_low", "mpph_ratio_high", "mpph_ratio_valid", "mpph_ratio_paper",
    "mpph_gain_pct", "mpph_gain_pct_low", "mpph_gain_pct_high",
    "sfr_baseline", "sfr_policy", "sfr_diff", "sfr_diff_low", "sfr_diff_high", "sfr_diff_valid", "sfr_diff_paper",
    "p_mpph", "p_sfr", "p_mpph_valid", "p_sfr_valid", "p_mpph_holm", "p_sfr_holm", "n_resamples",
    "n_permutations", "level", "method",
)


def _paper_cell(env: str, policy: str, physical: bool) -> dict:
    try:
        return paper.fig5(policy) if physical else paper.table_ii(env, policy)
    except KeyError:
        return {}


def _with_paper(table: pd.DataFrame, physical: bool) -> pd.DataFrame:
    rows = []
    for row in table.to_dict("records"):
        base = _paper_cell(row["env"], row["baseline"], physical)
        other = _paper_cell(row["env"], row["policy"], physical)
        nan = float("nan")
        row["mpph_diff_paper"] = other["mpph"] - base["mpph"] if base and other else nan
        row["mpph_ratio_paper"] = other["mpph"] / base["mpph"] if base and other else nan
        row["sfr_diff_paper"] = other["sfr"] - base["sfr"] if base and other else nan
        for suffix in ("", "_low", "_high"):
            row[f"mpph_gain_pct{suffix}"] = 100.0 * (row[f"mpph_ratio{suffix}"] - 1.0)
        rows.append(row)
    return pd.DataFrame(rows)


def significance_table(sim_log: pd.DataFrame | None, physical_log: pd.DataFrame | None, rng: np.random.Generator, *,
                       physical_label: str = "physical logs", t_pick_s: float = 12.0, baseline: str = "markov",
                       n_resamples: int = STATS_SETTINGS.n_resamples,
                       n_permutations: int = STATS_SETTINGS.n_permutations,
                       level: float = STATS_SETTINGS.level, physical_simulated: bool | None = None) -> pd.DataFrame:
    """Every policy against ``baseline``: simulation (paired) and physical
    (independent) rows, Holm-adjusted within each question of the claims
    (:func:`sfo_repro.report.claims.holm_family`: Table II's SFR and MPPH
    tests; Fig. 5's, unless the physical logs are the SIMULATED example,
    ``physical_simulated`` None: decided from their ``source`` column).

    sim_log : simulated attempt log (one run per env, policies on the same
        heaps) or None. physical_log : physical attempt logs or None.
    physical_label : what the physical rows' ``data`` column says (e.g. the
        files and whether they are the SIMULATED example).
    Returns :data:`SIGNIFICANCE_COLUMNS`; ``method`` states the interval and
    test procedure and the number of resamples / permutations.
    """
    rng = as_generator(rng)
    parts = []
    kw = dict(baseline=baseline, n_resamples=n_resamples, n_permutations=n_permutations, level=level)
    child_sim, child_phys = rng.spawn(2)
    if sim_log is not None and len(sim_log):
        t = comparison_table(per_trial_table(sim_log), rng=child_sim, paired=True, **kw)
        parts.append(_with_paper(t, physical=False).assign(data="simulation"))
    if physical_log is not None and len(physical_log):
        trials = per_trial_table(physical_log.assign(env="physical"), t_pick_s)
        t = comparison_table(trials, rng=child_phys, paired=False, **kw)
        parts.append(_with_paper(t, physical=True).assign(data=physical_label))
    if not parts:
        raise UserInputError("no logs to compare")
    table = pd.concat(parts, ignore_index=True)
    if physical_simulated is None:
        physical_simulated = physical_log is not None and claims._is_simulated_example(physical_log)
    # one test = one claim id, Holm within the claims' question (claims.holm_family): the same p_holm in claims.csv
    tests = []
    for i, row in enumerate(table.itertuples(index=False)):
        physical = row.design == "independent"
        for metric in ("mpph", "sfr"):
            cid = f"VII-{metric}-{row.policy}" if physical else f"II-{row.env}-{metric}-{row.policy}"
            tests.append(dict(i=i, metric=metric, id=cid, p_value=getattr(row, f"p_{metric}"),
                              testable=not (physical and physical_simulated)))
    tests = claims.apply_holm(pd.DataFrame(tests), testable=pd.DataFrame(tests)["testable"])
    for metric in ("mpph", "sfr"):
        sel = tests[tests["metric"] == metric].set_index("i")
        table[f"p_{metric}_holm"] = sel["p_holm"].reindex(range(len(table))).to_numpy()
    families = tests.groupby("i")["family"].agg(
        lambda f: "; ".join(f"{x} (statsmodels method='holm')" for x in sorted({x for x in f if x}))
        or "no Holm adjustment (simulated example data: not testable)")
    table["method"] = [
        f"95 % percentile bootstrap over whole trials ({'paired by heap' if d == 'paired' else 'each policy resampled independently'}), "
        f"{n_resamples} resamples; two-sided permutation test ({'paired label swaps' if d == 'paired' else 'label shuffles'}), "
        f"{n_permutations} permutations; {families[i]}"
        for i, d in enumerate(table["design"])]
    return table[list(SIGNIFICANCE_COLUMNS)]


def _heaps_needed(ma: float, mb: float, sa: float, sb: float, settings: PowerSettings) -> int:
    """The smallest n >= 2 heaps per policy at which the t-test's power
    (statsmodels ``TTestIndPower().power``) reaches the target: the same
    answer as :func:`sfo_repro.stats.heaps_needed` (ceil of the solved n), by
    a monotone integer search, because statsmodels' root finder returns NaN
    for large effects (n near 2; e.g. Cohen's d ~ 4)."""
    from statsmodels.stats.power import TTestIndPower

    d = effect_size(ma, mb, sa, sb)
    power = lambda n: float(TTestIndPower().power(effect_size=d, nobs1=n, alpha=settings.alpha, ratio=1.0))  # noqa: E731
    lo, hi = 2, 2
    while power(hi) < settings.power:
        lo, hi = hi, hi * 2
        if hi > 10_000_000:
            raise UserInputError(f"the effect (Cohen's d = {d:.3g}) needs more than 10 million heaps per policy")
    if power(lo) >= settings.power:
        return lo
    while hi - lo > 1:  # power(lo) < target <= power(hi)
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if power(mid) >= settings.power else (mid, hi)
    return hi


POWER_COLUMNS = ("baseline", "policy", "mean_baseline", "mean_policy", "sd_baseline", "sd_policy", "n_baseline",
                 "n_policy", "source", "paper_mean_baseline", "paper_mean_policy", "cohens_d", "alpha",
                 "target_power", "heaps_per_policy", "simulated_power_at_n", "simulated_power_at_n_minus_1",
                 "n_simulations", "method")
POWER_SOURCES = ("auto", "paper", "logs")


def _paper_sds(policies, paper_se: dict | None) -> dict | None:
    """The paper's per-heap MPPH SDs, SE x sqrt(heaps per policy), from
    ``paper_se`` ({policy: SE}) or ``fig5_mpph_se`` in values.json; None when
    neither gives every policy."""
    values = paper.paper_values()
    se = paper_se if paper_se is not None else values.get("fig5_mpph_se")
    if not se or any(p not in se for p in policies):
        return None
    n = float(values["fig5_trials_per_policy"])
    return {p: float(se[p]) * n ** 0.5 for p in policies}


def power_table(physical_log: pd.DataFrame | None, rng: np.random.Generator, *, physical_label: str = "physical logs",
                t_pick_s: float = 12.0, settings: PowerSettings = POWER, all_policies: bool = True,
                source: str = "auto", paper_se: dict | None = None, simulated: bool | None = None) -> pd.DataFrame:
    """How many heaps per policy does a lab need? The heaps per policy at
    which an MPPH comparison with Markov (the headline, ``settings.baseline``
    vs ``settings.target``, first; with ``all_policies`` every other Fig. 5
    policy after it) reaches ``settings.power``, from one source:

    - ``"logs"`` (a **pilot**: the physical CSVs a lab supplies, e.g. 5-10
      heaps per policy in ``data/physical/``): by **bootstrap**, no normal
      theory (:func:`sfo_repro.stats.bootstrap_heaps_needed`): experiments of
      n heaps per policy are drawn with replacement from the pilot's heaps,
      and one succeeds when the claims' 95 % percentile-bootstrap interval of
      the MPPH difference excludes 0 on the pilot's side (the direction
      verdict "reproduced"). The per-heap MPPH of bin picking is far from
      normal (many heaps of a weak policy pick nothing), which is why the
      pilot's own heaps are resampled. On the shipped SIMULATED example
      (``simulated``; None: decided from the ``source`` column) the rows are
      a **demonstration** of the method, labelled so in ``source``: our
      simulator's effect, not a recommendation for a lab;
    - ``"paper"``: Fig. 5's means with its standard errors as SDs (SD = SE x
      sqrt(10)), from ``paper_se`` ({policy: SE}) or values.json's
      ``fig5_mpph_se`` (the paper prints none): the paper has no per-heap
      data to resample, so this is the normal-theory t-test answer
      (statsmodels ``TTestIndPower``), checked by simulating normal draws;
    - ``"auto"``: ``"paper"`` when the SEs are available, else ``"logs"``.

    ``simulated_power_at_n`` / ``_at_n_minus_1``: the power at the answer
    and one heap fewer (bootstrap for logs, normal simulation for the
    paper), from ``n_simulations`` experiments.
    """
    from sfo_repro.stats import bootstrap_heaps_needed

    if source not in POWER_SOURCES:
        raise UserInputError(f"source must be one of {', '.join(POWER_SOURCES)}, got {source!r}")
    rng = as_generator(rng)
    fig5 = paper.paper_values()["fig5"]
    order = [settings.target] + ([p for p in fig5 if p not in (settings.baseline, settings.target)] if all_policies else [])
    wanted = [settings.baseline, *order]
    paper_sds = _paper_sds(wanted, paper_se)
    if source == "auto":
        source = "paper" if paper_sds is not None else "logs"
    samples = None
    if source == "paper":
        if paper_sds is None:
            raise UserInputError("the paper's Fig. 5 standard errors are not available (values.json has no "
                                 "fig5_mpph_se; pass paper_se={policy: SE})")
        n_paper = int(paper.paper_values()["fig5_trials_per_policy"])
        means = {p: float(fig5[p]["mpph"]) for p in wanted}
        sds, counts = paper_sds, {p: n_paper for p in wanted}
        label = f"the paper's Fig. 5: means and SE x sqrt({n_paper}) as SD"
        method = ("two-sided two-sample Student t-test, equal heaps per policy (statsmodels TTestIndPower); "
                  "checked by simulating normal per-heap MPPH with these means and SDs")
    else:
        if physical_log is None or not len(physical_log):
            raise UserInputError("source 'logs' needs physical logs (a pilot: your CSVs in data/physical/)")
        if simulated is None:
            from sfo_repro.report.claims import _is_simulated_example

            simulated = _is_simulated_example(physical_log)
        trials = per_trial_table(physical_log.assign(env="physical"), t_pick_s)
        g = trials.groupby("policy")["mpph"]
        means = g.mean().to_dict()
        sds = g.agg(lambda x: float(x.std(ddof=1))).to_dict()
        counts = g.size().to_dict()
        samples = {p: v.to_numpy(np.float64) for p, v in g}
        label = (f"DEMONSTRATION on {physical_label}: our simulator's effect, not a lab's pilot; run it on your own "
                 "pilot CSVs" if simulated else f"pilot: {physical_label}")
        method = (f"bootstrap from the pilot's heaps (sfo_repro.stats.bootstrap_heaps_needed): {settings.n_simulations} "
                  "experiments of n heaps per policy drawn with replacement, each a success when its 95 % "
                  "percentile-bootstrap interval of the MPPH difference excludes 0 on the pilot's side")
    if settings.baseline not in sds or not np.isfinite(sds[settings.baseline]):
        raise UserInputError(f"the physical logs need >= 2 trials of '{settings.baseline}' to estimate its SD")
    rows = []
    for policy in order:
        if policy not in sds or not np.isfinite(sds[policy]):
            if policy == settings.target:
                raise UserInputError(f"the physical logs need >= 2 trials of '{policy}' to estimate its SD")
            continue
        ma, mb = float(means[settings.baseline]), float(means[policy])
        sa, sb = float(sds[settings.baseline]), float(sds[policy])
        if ma == mb or not (sa > 0 or sb > 0):
            n, at_n, below, d = None, float("nan"), float("nan"), float("nan")
        elif samples is not None:
            d = effect_size(ma, mb, sa, sb)
            n, at_n, below = bootstrap_heaps_needed(samples[settings.baseline], samples[policy], rng.spawn(1)[0],
                                                    power=settings.power, level=1.0 - settings.alpha,
                                                    n_experiments=settings.n_simulations)
        else:
            d = effect_size(ma, mb, sa, sb)
            n = _heaps_needed(ma, mb, sa, sb, settings)
            g1, g2 = rng.spawn(2)
            at_n = simulated_power(ma, mb, sa, sb, n, g1, alpha=settings.alpha, n_simulations=settings.n_simulations)
            below = (simulated_power(ma, mb, sa, sb, n - 1, g2, alpha=settings.alpha,
                                     n_simulations=settings.n_simulations) if n - 1 >= 2 else float("nan"))
        rows.append(dict(
            baseline=settings.baseline, policy=policy, mean_baseline=ma, mean_policy=mb, sd_baseline=sa, sd_policy=sb,
            n_baseline=int(counts[settings.baseline]), n_policy=int(counts[policy]), source=label,
            paper_mean_baseline=float(fig5[settings.baseline]["mpph"]), paper_mean_policy=float(fig5[policy]["mpph"]),
            cohens_d=d, alpha=settings.alpha, target_power=settings.power, heaps_per_policy=n,
            simulated_power_at_n=at_n, simulated_power_at_n_minus_1=below, n_simulations=settings.n_simulations,
            method=method,
        ))
    return pd.DataFrame(rows, columns=list(POWER_COLUMNS))
