"""Significance and power tables: thin wrappers around :mod:`sfo_repro.stats`.

:func:`significance_table` compares every non-Markov policy with Markov

- in each simulated environment, **paired** on the shared heaps (trial i of
  every policy is the same heap), and
- in the physical logs, as **independent** samples (each policy had its own
  heaps),

giving the MPPH difference and ratio (the paper's "+107 %" is ratio - 1) and
the SFR difference, each with a 95 % percentile-bootstrap interval that
resamples whole trials, and two-sided permutation p-values. The Holm
correction (statsmodels ``multipletests(method='holm')``) runs over the whole
family: every MPPH and SFR p-value of the table, simulation and physical
rows together.

:func:`power_table` answers: how many heaps per policy does a lab need to
detect the paper's physical MPPH effect (Markov 81.4 vs swap 168.3 picks per
hour) with 80 % power at alpha = 0.05, with a two-sided two-sample t-test?
The means are the paper's Fig. 5 labels; the standard deviations, which the
paper does not give, are the sample SDs (ddof = 1) of per-trial MPPH in the
physical logs analysed (stated per row in ``sd_source``). The answer is
checked by simulation (normal draws with those moments) at n and n - 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from sfo_repro import paper
from sfo_repro.errors import UserInputError
from sfo_repro.metrics import per_trial_table
from sfo_repro.rng import as_generator
from sfo_repro.stats import SETTINGS as STATS_SETTINGS, comparison_table, effect_size, holm, simulated_power


@dataclass(frozen=True)
class PowerSettings:
    """alpha : two-sided test level. power : target power.
    n_simulations : simulated experiments per power check (Monte-Carlo SE of
    a power near 0.8 is about 0.006 at 4000).
    baseline, target : the paper's headline comparison (Fig. 5)."""

    alpha: float = 0.05
    power: float = 0.8
    n_simulations: int = 4000
    baseline: str = "markov"
    target: str = "swap"


POWER = PowerSettings()

SIGNIFICANCE_COLUMNS = (
    "data", "env", "policy", "baseline", "design", "n_pairs", "n_a", "n_b",
    "mpph_baseline", "mpph_policy", "mpph_diff", "mpph_diff_low", "mpph_diff_high", "mpph_diff_paper",
    "mpph_ratio", "mpph_ratio_low", "mpph_ratio_high", "mpph_ratio_paper",
    "mpph_gain_pct", "mpph_gain_pct_low", "mpph_gain_pct_high",
    "sfr_baseline", "sfr_policy", "sfr_diff", "sfr_diff_low", "sfr_diff_high", "sfr_diff_paper",
    "p_mpph", "p_sfr", "p_mpph_holm", "p_sfr_holm", "n_resamples", "n_permutations", "level", "method",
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
                       level: float = STATS_SETTINGS.level) -> pd.DataFrame:
    """Every policy against ``baseline``: simulation (paired) and physical
    (independent) rows, Holm-adjusted over the whole table.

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
    p = holm(np.concatenate([table["p_mpph"].to_numpy(), table["p_sfr"].to_numpy()]))
    table["p_mpph_holm"], table["p_sfr_holm"] = p[:len(table)], p[len(table):]
    n_family = int(np.isfinite(np.concatenate([table["p_mpph"], table["p_sfr"]])).sum())
    table["method"] = [
        f"95 % percentile bootstrap over whole trials ({'paired by heap' if d == 'paired' else 'each policy resampled independently'}), "
        f"{n_resamples} resamples; two-sided permutation test ({'paired label swaps' if d == 'paired' else 'label shuffles'}), "
        f"{n_permutations} permutations; Holm (statsmodels method='holm') over all {n_family} p-values of this table"
        for d in table["design"]]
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


POWER_COLUMNS = ("baseline", "policy", "paper_mean_baseline", "paper_mean_policy", "sd_baseline", "sd_policy",
                 "sd_source", "cohens_d", "alpha", "target_power", "heaps_per_policy", "simulated_power_at_n",
                 "simulated_power_at_n_minus_1", "n_simulations", "method")


def power_table(physical_log: pd.DataFrame, rng: np.random.Generator, *, physical_label: str = "physical logs",
                t_pick_s: float = 12.0, settings: PowerSettings = POWER, all_policies: bool = True) -> pd.DataFrame:
    """Heaps per policy needed to detect the paper's physical MPPH effects.

    The first row is the headline (``settings.baseline`` vs
    ``settings.target``: Markov 81.4 vs swap 168.3); with ``all_policies``
    every other Fig. 5 policy follows. Means: the paper's Fig. 5 labels.
    SDs: sample SD (ddof = 1) of per-trial MPPH of that policy in
    ``physical_log``. ``heaps_per_policy`` from statsmodels
    ``TTestIndPower`` (Cohen's d with the pooled SD); the simulated power at
    n should reach the target and at n - 1 fall short of it (up to
    Monte-Carlo error).
    """
    rng = as_generator(rng)
    trials = per_trial_table(physical_log.assign(env="physical"), t_pick_s)
    sds = trials.groupby("policy")["mpph"].agg(lambda x: float(x.std(ddof=1)))
    counts = trials.groupby("policy").size()
    fig5 = paper.paper_values()["fig5"]
    order = [settings.target] + ([p for p in fig5 if p not in (settings.baseline, settings.target)] if all_policies else [])
    if settings.baseline not in sds or not np.isfinite(sds[settings.baseline]):
        raise UserInputError(f"the physical logs need >= 2 trials of '{settings.baseline}' to estimate its SD")
    rows = []
    for policy in order:
        if policy not in sds or not np.isfinite(sds[policy]):
            if policy == settings.target:
                raise UserInputError(f"the physical logs need >= 2 trials of '{policy}' to estimate its SD")
            continue
        ma, mb = fig5[settings.baseline]["mpph"], fig5[policy]["mpph"]
        sa, sb = float(sds[settings.baseline]), float(sds[policy])
        n = _heaps_needed(ma, mb, sa, sb, settings)
        g1, g2 = rng.spawn(2)
        at_n = simulated_power(ma, mb, sa, sb, n, g1, alpha=settings.alpha, n_simulations=settings.n_simulations)
        below = (simulated_power(ma, mb, sa, sb, n - 1, g2, alpha=settings.alpha, n_simulations=settings.n_simulations)
                 if n - 1 >= 2 else float("nan"))
        rows.append(dict(
            baseline=settings.baseline, policy=policy, paper_mean_baseline=ma, paper_mean_policy=mb,
            sd_baseline=sa, sd_policy=sb,
            sd_source=(f"sample SD (ddof=1) of per-trial MPPH in {physical_label} "
                       f"({int(counts[settings.baseline])} {settings.baseline} and {int(counts[policy])} {policy} trials)"),
            cohens_d=effect_size(ma, mb, sa, sb), alpha=settings.alpha, target_power=settings.power,
            heaps_per_policy=n, simulated_power_at_n=at_n, simulated_power_at_n_minus_1=below,
            n_simulations=settings.n_simulations,
            method=("two-sided two-sample Student t-test, equal heaps per policy (statsmodels TTestIndPower); "
                    "checked by simulating normal per-heap MPPH with the paper's means and these SDs"),
        ))
    return pd.DataFrame(rows, columns=list(POWER_COLUMNS))
