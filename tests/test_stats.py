import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from sfo_repro.errors import UserInputError
from sfo_repro.metrics import per_trial_table
from sfo_repro.stats import (
    COMPARISON_COLUMNS, bootstrap_compare, bootstrap_mean, comparison_table, effect_size, heaps_needed,
    holm, paired_values, permutation_test, policy_intervals, simulated_power,
)

N_CHECK = 20_000  # resamples when comparing against scipy


def rng(seed=0):
    return np.random.default_rng(seed)


# -- against scipy.stats.bootstrap(method='percentile') ---------------------


def test_mean_interval_matches_scipy():
    x = rng(1).exponential(size=40)
    ours = bootstrap_mean(x, rng(2), n_resamples=N_CHECK)
    ref = sps.bootstrap((x,), np.mean, n_resamples=N_CHECK, method="percentile", rng=rng(3))
    tol = 0.15 * ref.standard_error  # Monte-Carlo error of a 2.5 % bound is ~0.03 SE here
    assert ours.estimate == pytest.approx(x.mean())
    assert abs(ours.low - ref.confidence_interval.low) < tol
    assert abs(ours.high - ref.confidence_interval.high) < tol
    assert (ours.n_resamples, ours.n_valid, ours.n_a, ours.statistic) == (N_CHECK, N_CHECK, 40, "mean")


def test_paired_difference_matches_scipy():
    g = rng(4)
    a = g.normal(80, 25, size=30)
    b = a + g.normal(30, 15, size=30)
    ours = bootstrap_compare(a, b, rng(5), paired=True, n_resamples=N_CHECK)
    ref = sps.bootstrap((a, b), lambda u, v, axis=-1: v.mean(axis) - u.mean(axis), paired=True,
                        n_resamples=N_CHECK, method="percentile", rng=rng(6))
    tol = 0.15 * ref.standard_error
    assert abs(ours.low - ref.confidence_interval.low) < tol
    assert abs(ours.high - ref.confidence_interval.high) < tol
    assert ours.method == "percentile bootstrap, paired by heap" and ours.n_pairs == 30


def test_independent_ratio_matches_scipy():
    g = rng(7)
    a, b = g.normal(81.4, 20, size=10), g.normal(168.3, 30, size=12)
    ours = bootstrap_compare(a, b, rng(8), paired=False, statistic="ratio", n_resamples=N_CHECK)
    ref = sps.bootstrap((a, b), lambda u, v, axis=-1: v.mean(axis) / u.mean(axis), paired=False,
                        n_resamples=N_CHECK, method="percentile", rng=rng(9))
    tol = 0.15 * ref.standard_error
    assert ours.estimate == pytest.approx(b.mean() / a.mean())
    assert abs(ours.low - ref.confidence_interval.low) < tol
    assert abs(ours.high - ref.confidence_interval.high) < tol
    assert (ours.n_a, ours.n_b, ours.n_pairs) == (10, 12, None)


# -- design properties -------------------------------------------------------


def test_pairing_uses_the_shared_heap_index():
    g = rng(10)
    heap = g.normal(0, 50, size=200)  # heap difficulty shared by both policies
    a, b = 100 + heap + g.normal(0, 5, 200), 110 + heap + g.normal(0, 5, 200)
    paired = bootstrap_compare(a, b, rng(11), paired=True, n_resamples=2000)
    indep = bootstrap_compare(a, b, rng(11), paired=False, n_resamples=2000)
    assert paired.estimate == indep.estimate == pytest.approx(b.mean() - a.mean())
    assert (paired.high - paired.low) < 0.25 * (indep.high - indep.low)
    assert paired.low > 0


def test_same_seed_same_result_and_interval_brackets_estimate():
    x = rng(12).normal(size=50)
    r1 = bootstrap_mean(x, rng(13), n_resamples=500)
    r2 = bootstrap_mean(x, rng(13), n_resamples=500)
    assert r1 == r2 and r1.low < r1.estimate < r1.high


def test_sfr_difference_with_undefined_trials():
    # heap 1: baseline picked nothing (SFR undefined); heap 3: the policy picked nothing
    a = np.array([2.0, np.nan, 1.0, 3.0])
    b = np.array([0.5, 0.0, 0.5, np.nan])
    res = bootstrap_compare(a, b, rng(14), paired=True, n_resamples=2000)
    # the estimate is exactly the difference of the two reported SFRs
    assert res.estimate == pytest.approx(np.mean([0.5, 0.0, 0.5]) - np.mean([2.0, 1.0, 3.0]))
    # resamples drawing only heap 1 (no baseline SFR) or only heap 3: P = 2 / 4**4, left out
    assert res.n_pairs == 4 and 0.97 * 2000 < res.n_valid < 2000
    assert res.low <= res.estimate <= res.high


def test_too_few_defined_resamples_is_not_estimable():
    res = bootstrap_mean(np.array([1.0, np.nan]), rng(15), n_resamples=4000)
    assert 0.7 * 4000 < res.n_valid < 0.8 * 4000  # P(both draws are the NaN heap) = 1/4
    # 75 % valid is below the 99 % threshold: no finite interval is printed
    assert res.estimate == 1.0 and math.isnan(res.low) and math.isnan(res.high)
    assert res.status == "not estimable" and res.valid_share == res.n_valid / 4000


def test_percentile_interval_valid_share_rule_hand_computed():
    from sfo_repro.stats import SETTINGS, interval_status, percentile_interval

    assert SETTINGS.min_valid_share == 0.99
    base = np.arange(1.0, 1001.0)  # 1..1000: 2.5 / 97.5 % percentiles 25.975 and 975.025
    low, high, n = percentile_interval(base, 0.95)
    assert (low, high, n) == (pytest.approx(25.975), pytest.approx(975.025), 1000)
    # 5 of 1000 undefined (99.5 % valid): dropped, the percentiles of the 995 finite values
    five_nan = np.concatenate([base[:995], [np.nan] * 5])
    low, high, n = percentile_interval(five_nan, 0.95)
    assert n == 995 and (low, high) == tuple(pytest.approx(v) for v in np.percentile(base[:995], [2.5, 97.5]))
    # 350 of 1000 infinite (65 % valid): unbounded above, the lower bound the 2.5 % point of all 1000
    # (inverted CDF, no interpolation: the 25th smallest value, or the 26th as 100 * 0.025 rounds up
    # in floating point), the upper bound +inf
    inf = np.concatenate([base[:650], [np.inf] * 350])
    low, high, n = percentile_interval(inf, 0.95)
    assert low in (25.0, 26.0) and (high, n) == (math.inf, 650) and interval_status(low, high) == "unbounded"
    # 20 of 1000 NaN (98 % defined): not estimable
    low, high, n = percentile_interval(np.concatenate([base[:980], [np.nan] * 20]), 0.95)
    assert math.isnan(low) and math.isnan(high) and n == 980
    assert interval_status(low, high) == "not estimable" and interval_status(1.0, 2.0) == "finite"
    # the threshold is a parameter: at 95 % the 98 % defined case keeps its finite interval
    assert np.isfinite(percentile_interval(np.concatenate([base[:980], [np.nan] * 20]), 0.95, 0.95)[0])


def test_ratio_with_zero_baseline_heaps_is_unbounded():
    # baseline heaps: one with 30, nine with 0; P(a resample misses the 30) = 0.9 ** 10 = 35 %
    a = np.array([30.0] + [0.0] * 9)
    b = np.full(10, 300.0)
    res = bootstrap_compare(a, b, rng(3), paired=False, statistic="ratio", n_resamples=4000)
    assert res.valid_share == pytest.approx(1 - 0.9 ** 10, abs=0.03)
    # the lower bound: the 30-heap drawn k times gives 300 / (3 k); P(k >= 4) = 1.3 % < 2.5 % < P(k >= 3) = 7 %
    assert res.status == "unbounded" and res.high == math.inf and res.low == pytest.approx(300 / 9)


def test_ratio_whose_baseline_mean_is_zero_is_infinite_not_an_error():
    # every baseline heap 0 (e.g. swap picking nothing on a one-heap smoke run): the estimate is
    # +inf (another policy's positive mean over 0), 0 / 0 is NaN; neither raises
    res = bootstrap_compare([0.0, 0.0], [1.0, 2.0], rng(5), paired=True, statistic="ratio", n_resamples=200)
    assert res.estimate == math.inf and res.valid_share == 0.0
    both = bootstrap_compare([0.0], [0.0], rng(5), paired=True, statistic="ratio", n_resamples=200)
    assert math.isnan(both.estimate)


def test_permutation_p_counts_only_finite_permutations():
    # SFR-like values: baseline defined on one heap only. Label shuffles that leave a side with
    # no defined value are not permutations of the statistic: they are out of numerator and denominator
    from sfo_repro.stats import permutation_test

    a = np.array([2.0, np.nan, np.nan])
    b = np.array([0.5, np.nan, np.nan])
    res = permutation_test(a, b, rng(4), paired=False, n_permutations=3000)
    # 2 defined values among 6 pooled; a side of 3 has none with P = C(4,3)/C(6,3) = 4/20, twice: 40 % invalid
    assert res.n_valid == pytest.approx(0.6 * 3000, rel=0.06)
    assert math.isnan(res.p_value)  # below 99 %
    full = permutation_test([1.0, 2.0, 3.0], [4.0, 5.0, 6.0], rng(4), paired=False, n_permutations=999)
    assert full.n_valid == 999 and full.p_value == pytest.approx(
        (1 + round(full.p_value * 1000 - 1)) / 1000)


def test_paired_requires_equal_lengths():
    with pytest.raises(UserInputError):
        bootstrap_compare([1.0, 2.0], [1.0], rng(), paired=True, n_resamples=10)


# -- permutation tests --------------------------------------------------------


def test_paired_sign_flip_p_value_matches_enumeration():
    # d = [1, 2, 3]: of the 8 sign patterns, 2 give |mean| >= 2 (+++, ---)
    a = np.zeros(3)
    b = np.array([1.0, 2.0, 3.0])
    res = permutation_test(a, b, rng(16), paired=True, n_permutations=20_000)
    assert res.estimate == 2.0 and res.n_permutations == 20_000 and res.n_pairs == 3
    assert res.method == "permutation, paired sign flips"
    assert abs(res.p_value - 0.25) < 0.015


def test_label_shuffle_p_value_matches_enumeration():
    # a = [0, 0], b = [1, 1]: of the 6 splits, 2 give |difference| = 1
    res = permutation_test([0.0, 0.0], [1.0, 1.0], rng(17), paired=False, n_permutations=20_000)
    assert res.method == "permutation, label shuffles" and (res.n_a, res.n_b) == (2, 2)
    assert abs(res.p_value - 1 / 3) < 0.015


def test_p_value_has_the_plus_one_correction():
    a = np.arange(30.0)
    res = permutation_test(a, a + 1000.0, rng(18), paired=True, n_permutations=999)
    assert res.p_value == 1 / 1000


def test_permutation_is_seeded():
    a, b = rng(19).normal(size=20), rng(20).normal(size=20)
    assert permutation_test(a, b, rng(21), paired=True, n_permutations=300) == \
        permutation_test(a, b, rng(21), paired=True, n_permutations=300)


def test_holm_by_hand():
    adj = holm([0.01, 0.04, 0.03, np.nan])
    # sorted 0.01*3 = 0.03, 0.03*2 = 0.06, 0.04*1 = 0.04 -> running max 0.03, 0.06, 0.06
    np.testing.assert_allclose(adj[:3], [0.03, 0.06, 0.06])
    assert math.isnan(adj[3])


# -- power -------------------------------------------------------------------


def test_heaps_needed_textbook_value_and_simulation():
    assert effect_size(0.0, 1.0, 2.0, 2.0) == 0.5
    n = heaps_needed(0.0, 1.0, 2.0, 2.0)
    assert n == 64  # the classic d = 0.5, alpha = 0.05, power = 0.8 answer (63.8 rounded up)
    assert abs(simulated_power(0.0, 1.0, 2.0, 2.0, n, rng(22)) - 0.80) < 0.03
    assert simulated_power(0.0, 1.0, 2.0, 2.0, 16, rng(23)) < 0.4


def test_heaps_needed_for_the_physical_gap():
    # Fig. 5 means; pooled SD 40 -> d ~ 2.2 -> only a handful of heaps
    n = heaps_needed(81.4, 168.3, 40.0, 40.0)
    assert 2 <= n <= 6
    assert simulated_power(81.4, 168.3, 40.0, 40.0, n, rng(24)) >= 0.78


# -- tables ------------------------------------------------------------------


def synthetic_log(paired: bool, n_heaps=12):
    """Markov fails in long runs; swap in short ones. Same heap indices if paired."""
    g = rng(25)
    rows = []
    for env in ("type", "egad"):
        for k, policy in enumerate(("markov", "swap", "circle")):
            for trial in range(n_heaps):
                t = trial if paired else trial + 100 * k
                fails = {"markov": 5, "swap": 1, "circle": 2}[policy]
                seq = []
                for _ in range(4):
                    seq += [False] * int(g.integers(0, fails + 1)) + [True]
                rows += [dict(env=env, policy=policy, trial=t, attempt=i + 1, success=s)
                         for i, s in enumerate(seq)]
    return pd.DataFrame(rows)


@pytest.mark.parametrize("paired", [True, False])
def test_comparison_table(paired):
    per_trial = per_trial_table(synthetic_log(paired), t_pick_s=12.0)
    table = comparison_table(per_trial, rng=rng(26), paired=paired, n_resamples=500, n_permutations=500)
    assert list(table.columns) == list(COMPARISON_COLUMNS)
    assert sorted(zip(table["env"], table["policy"])) == [
        ("egad", "circle"), ("egad", "swap"), ("type", "circle"), ("type", "swap")]
    assert set(table["design"]) == {"paired" if paired else "independent"}
    for row in table.itertuples():
        base = per_trial[(per_trial.env == row.env) & (per_trial.policy == "markov")]
        pol = per_trial[(per_trial.env == row.env) & (per_trial.policy == row.policy)]
        assert row.mpph_diff == pytest.approx(pol.mpph.mean() - base.mpph.mean())
        assert row.mpph_ratio == pytest.approx(pol.mpph.mean() / base.mpph.mean())
        assert row.sfr_diff == pytest.approx(pol.sfr.mean() - base.sfr.mean())
        assert row.mpph_diff_low < row.mpph_diff < row.mpph_diff_high
        assert row.mpph_ratio_low > 1 and row.sfr_diff_high < 0  # the effect is large
        assert row.p_mpph_holm >= row.p_mpph and row.p_sfr_holm >= row.p_sfr
        assert (row.n_pairs == 12) if paired else (row.n_a, row.n_b) == (12, 12)
    # Holm over the whole family of 8 p-values
    family = np.concatenate([table.p_mpph, table.p_sfr])
    np.testing.assert_allclose(np.concatenate([table.p_mpph_holm, table.p_sfr_holm]), holm(family))
    again = comparison_table(per_trial, rng=rng(26), paired=paired, n_resamples=500, n_permutations=500)
    pd.testing.assert_frame_equal(table, again)


def test_paired_comparison_needs_the_same_heaps():
    per_trial = per_trial_table(synthetic_log(paired=False), t_pick_s=12.0)
    with pytest.raises(UserInputError, match="same heaps"):
        comparison_table(per_trial, rng=rng(), paired=True, n_resamples=10, n_permutations=10)
    a, b, trials = paired_values(per_trial_table(synthetic_log(True), 12.0), "mpph", "type", "markov", "swap")
    assert trials.tolist() == list(range(12)) and len(a) == len(b) == 12


def test_policy_intervals():
    per_trial = per_trial_table(synthetic_log(True), t_pick_s=12.0)
    out = policy_intervals(per_trial, rng(27), metrics=("mpph", "sfr"), n_resamples=300)
    assert len(out) == 2 * 3 * 2
    row = out[(out.env == "type") & (out.policy == "swap") & (out.metric == "mpph")].iloc[0]
    sel = per_trial[(per_trial.env == "type") & (per_trial.policy == "swap")]
    assert row.estimate == pytest.approx(sel.mpph.mean()) and row.low < row.estimate < row.high
