"""The reproduction layer's library: table builders, intervals, significance
and power wrappers, the claims' verdict rule, physical-file selection."""

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from sfo_repro import SIM_VERSION, paper
from sfo_repro.attempt_log import column_table_markdown, template_csv
from sfo_repro.errors import LogFormatError, UserInputError
from sfo_repro.metrics import compute_metrics, per_trial_table
from sfo_repro.paths import physical_dir
from sfo_repro.report import claims, notebook_parameters, physical, significance, tables
from sfo_repro.stats import heaps_needed, holm
from verdicts import Z, recheck

DT = 1.6  # seconds per simulated attempt in the hand-built logs


def rng(seed=0):
    return np.random.default_rng(seed)


def hand_log(trials: dict, env="type", n_objects=2, duration=DT, radius=0.015) -> pd.DataFrame:
    """trials: policy -> list of success strings, e.g. {"markov": ["0011", "00010"]}."""
    rows = []
    for policy, seqs in trials.items():
        for t, seq in enumerate(seqs):
            for a, ch in enumerate(seq, start=1):
                s = ch == "1"
                rows.append(dict(env=env, policy=policy, trial=t, attempt=a, success=s, n_objects=n_objects,
                                 gripper="suction_a" if a % 2 else "suction_b",
                                 failure_mode=None if s else "gripper_placement", duration_s=duration, radius=radius))
    return pd.DataFrame(rows)


def random_log(envs=("type",), policies=("markov", "swap"), n_trials=20, p=None, seed=0, n_objects=12,
               radius=0.015, max_attempts=60) -> pd.DataFrame:
    g = rng(seed)
    p = p or {}
    rows = []
    for env in envs:
        for policy in policies:
            for t in range(n_trials):
                r = streak = a = 0
                while r < n_objects and streak < 20 and a < max_attempts:
                    a += 1
                    s = bool(g.random() < p.get(policy, 0.4))
                    r += s
                    streak = 0 if s else streak + 1
                    rows.append(dict(env=env, policy=policy, trial=t, attempt=a, success=s, n_objects=n_objects,
                                     gripper="suction_a", failure_mode=None if s else "uneven_surface",
                                     duration_s=DT, radius=radius))
    return pd.DataFrame(rows)


# ---------------------------------------------------------------- Table I


def test_table1_percentages_and_misprint_flag():
    t = tables.table1().set_index(["section", "failure_type"])
    assert t.loc[("gripper", "suction"), "count"] == 51
    assert t.loc[("gripper", "suction"), "percent"] == 67.1  # printed 67 %
    assert t.loc[("gripper", "suction"), "paper_percent"] == 67
    assert t.loc[("gripper", "suction"), "flag"] == ""
    assert t.loc[("gripper", "parallel_jaw"), "percent"] == 32.9
    edge = t.loc[("suction", "edge_contact")]
    assert (edge["count"], edge["denominator"], edge["percent"], edge["paper_percent"]) == (6, 51, 11.8, 13)
    assert edge["flag"].startswith("misprint")
    # 12 / 51 = 23.5 % is printed as 23 %: not a rounding of ours
    assert t.loc[("suction", "broken_seal"), "flag"].startswith("rounding")
    assert t.loc[("suction", "uneven_surface"), "flag"] == ""
    assert t.loc[("parallel_jaw", "insufficient_friction"), "percent"] == 96.0
    assert t.loc[("gripper", "suction"), "count"] + t.loc[("gripper", "parallel_jaw"), "count"] == 76
    flagged = t[t["flag"].str.startswith("misprint")].index.tolist()
    assert flagged == [("suction", "edge_contact")]


def test_table1_sim_maps_labels_and_gives_coded_labels_own_rows():
    log = pd.DataFrame(dict(
        gripper=["suction", "suction", "suction", "jaw", "jaw", "suction"],
        success=[False, False, False, False, True, True],
        failure_mode=["porous_surface", "porous_surface", "gripper_placement", "insufficient_friction", None, None],
    ))
    t = tables.table1_sim(log).set_index(["section", "failure_type"])
    assert t.loc[("gripper", "suction"), "count"] == 3
    assert t.loc[("gripper", "suction"), "percent"] == 75.0
    assert t.loc[("suction", "porous_surface"), "percent"] == pytest.approx(66.7)
    assert t.loc[("suction", "porous_surface"), "paper_percent"] == 20
    assert t.loc[("suction", "edge_contact"), "count"] == 0  # Table I rows always present
    coded = t.loc[("suction", "gripper_placement")]
    assert coded["count"] == 1 and math.isnan(coded["paper_percent"]) and "coded" in coded["note"]
    assert t.loc[("parallel_jaw", "insufficient_friction"), "percent"] == 100.0
    assert ("parallel_jaw", "gripper_placement") not in t.index  # extra rows only when seen
    assert (t["flag"] == "").all()


# ---------------------------------------------------------------- helpers


@pytest.mark.parametrize("seed", range(5))
def test_histogram_quantile_equals_numpy(seed):
    g = rng(seed)
    values = g.integers(2, 21, size=g.integers(1, 40))
    hist = np.bincount(values, minlength=21)
    for q in (0.25, 0.5, 0.75, 0.1):
        assert tables.histogram_quantile(hist, q) == pytest.approx(np.quantile(values, q))
    assert math.isnan(tables.histogram_quantile(np.zeros(5, int), 0.5))


def test_ratio_of_sums_interval_matches_scipy():
    g = rng(1)
    att = g.integers(10, 40, size=30).astype(float)
    r = np.minimum(att, g.binomial(att.astype(int), 0.4)).astype(float)
    est, low, high = tables.bootstrap_ratio_of_sums(r, att, rng(2), n_resamples=20000)
    ref = sps.bootstrap((r, att), lambda a, b, axis=-1: a.sum(axis) / b.sum(axis), paired=True, vectorized=True,
                        n_resamples=20000, method="percentile", rng=rng(3))
    assert est == pytest.approx(r.sum() / att.sum())
    tol = 0.15 * ref.standard_error
    assert abs(low - ref.confidence_interval.low) < tol
    assert abs(high - ref.confidence_interval.high) < tol


def test_pooled_quantile_interval_degenerate_and_ordered():
    same = np.tile(np.bincount([2, 3, 3], minlength=6), (8, 1))
    est, low, high = tables.bootstrap_pooled_quantile(same, 0.5, rng(0), n_resamples=500)
    assert est == low == high == 3.0
    mixed = np.array([np.bincount([2], minlength=8), np.bincount([7], minlength=8), np.bincount([4, 5], minlength=8)])
    est, low, high = tables.bootstrap_pooled_quantile(mixed, 0.5, rng(0), n_resamples=2000)
    assert est == 4.5 and 2 <= low <= est <= high <= 7


# ---------------------------------------------------------------- Tables II / III


def test_table2_hand_computed_values_paper_columns_and_intervals():
    log = pd.concat([hand_log({"markov": ["0011", "00010"], "swap": ["11", "011"]}),
                     hand_log({"markov": ["1", "01"], "swap": ["1", "1"]}, env="egad")], ignore_index=True)
    t = tables.table2(log, rng(0), n_resamples=2000)
    assert list(t.columns) == list(tables.TABLE2_COLUMNS)
    assert list(zip(t["env"], t["policy"])) == [("type", "markov"), ("type", "swap"), ("egad", "markov"), ("egad", "swap")]
    m = t.iloc[0]
    # trial 0: 0011 -> r 2, M 1, one run of 2; trial 1: 00010 -> r 1, M 2, runs 3 (and a final 1, not a sequence)
    assert m["sfr"] == pytest.approx((1 / 2 + 2 / 1) / 2)
    assert m["msl"] == 2.5 and m["msl_q1"] == 2.25 and m["msl_q3"] == 2.75
    assert m["mpph"] == pytest.approx((2 / (4 * DT / 3600) + 1 / (5 * DT / 3600)) / 2)
    assert m["posp"] == pytest.approx((1.0 + 0.5) / 2)
    assert m["reliability"] == pytest.approx(3 / 9)
    assert m["n_trials"] == 2 and m["n_attempts"] == 9
    # the paper's printed cell, from values.json
    assert (m["sfr_paper"], m["msl_paper"], m["mpph_paper"], m["posp_paper"]) == (1.71, 3.0, 789, 0.69)
    assert m["reliability_paper"] == "< 0.50"
    assert t.iloc[3]["reliability_paper"] == "> 0.85" and t.iloc[2]["reliability_paper"] == ""
    for _, row in t.iterrows():
        for metric in ("sfr", "mpph", "posp", "reliability", "msl"):
            if np.isfinite(row[metric]):
                assert row[f"{metric}_low"] - 1e-9 <= row[metric] <= row[f"{metric}_high"] + 1e-9, (metric, row)
    assert t.iloc[1]["msl"] != t.iloc[1]["msl"]  # swap on 'type' has no sequence: MSL undefined (NaN)
    # estimates are compute_metrics' own
    ref = compute_metrics(log)
    assert np.allclose(t["mpph"], ref["mpph"]) and np.allclose(t["sfr"], ref["sfr"], equal_nan=True)


def test_table2_same_seed_same_table():
    log = random_log(policies=("markov", "circle"), n_trials=10)
    a = tables.table2(log, rng(5), n_resamples=300)
    b = tables.table2(log, rng(5), n_resamples=300)
    pd.testing.assert_frame_equal(a, b)


def test_table3_rows_by_radius_with_paper_rows():
    log = pd.concat([random_log(envs=("placement",), policies=("circle",), n_trials=6, seed=i, radius=r)
                     for i, r in enumerate((0.005, 0.015, 0.030, 0.045, 0.02))], ignore_index=True)
    t = tables.table3(log, rng(0), n_resamples=300)
    assert list(t["radius"]) == [0.005, 0.015, 0.02, 0.03, 0.045]
    assert list(t["sfr_paper"][[0, 1, 3, 4]]) == [2.48, 1.79, 1.38, 1.12]
    assert math.isnan(t["sfr_paper"][2])  # a radius the paper did not run
    assert (t["n_trials"] == 6).all()


def test_table3_correlation_sign_and_paper_value():
    # per-trial SFR grows... decreases with the radius by construction: POSP and SFR fall
    rows = []
    for i, r in enumerate((0.005, 0.015, 0.030, 0.045)):
        seqs = ["0" * (4 - i) + "1" * (12 - 2 * i)] * 5  # fewer failures and fewer picks at larger r
        rows.append(hand_log({"circle": seqs}, env="placement", n_objects=12, radius=r))
    log = pd.concat(rows, ignore_index=True)
    c = tables.table3_correlation(log, rng(0), n_resamples=300)
    assert list(c.columns) == list(tables.CORRELATION_COLUMNS)
    trial_rows = c[c["unit"] == "trials"]
    assert (trial_rows["our_sign"] == "negative").all()
    assert (trial_rows["ci_high"] < 0).all()
    sp = c[(c["unit"] == "radius means") & (c["method"] == "spearman")]
    assert list(sp["paper_value"]) == [-1.0, -1.0]  # the paper's four rows decrease monotonically
    assert list(sp["estimate"]) == [-1.0, -1.0]
    # every heap of a radius is the same heap here: resampling within a radius cannot move its
    # mean, so the like-for-like interval is the point -1 itself, every resample valid
    assert list(sp["ci_low"]) == list(sp["ci_high"]) == [-1.0, -1.0] and (sp["valid_share"] == 1.0).all()
    rows = {r["id"]: r for r in claims.radius_claims(c)}
    assert set(rows) == {"III-radius-sfr", "III-radius-posp", "III-radius-sfr-trials", "III-radius-posp-trials"}
    lfl = rows["III-radius-sfr"]
    assert (lfl["ours"], lfl["paper_value"], lfl["direction"], lfl["magnitude"]) == (-1.0, -1.0, "reproduced",
                                                                                    "not applicable")
    # the paper prints no correlation: its -1 is derived from its rows, marked so, with no magnitude verdict
    assert lfl["paper_source"].startswith("derived") and math.isnan(lfl["effect_ratio"])
    assert "4 radius means" in lfl["quantity"] and rows["III-radius-sfr-trials"]["magnitude"] == "not applicable"


def test_radius_means_correlation_interval_resamples_within_radius():
    # POSP per heap at the four radii: {1, 0}, {1, 0}, {0.5, 0.5}, {0, 0} (of 2 objects). The means
    # 0.5, 0.5, 0.5, 0 give Spearman -0.775 (ties averaged); a resample draws 2 heaps per radius, so
    # radius 1's and 2's means are each 1, 0.5 or 0 (probabilities 1/4, 1/2, 1/4), radius 3's stays
    # 0.5 and radius 4's 0. Means (1, 1, 0.5, 0), probability 1/16, give -0.949; (0, 1, 0.5, 0) a
    # positive value: the interval straddles the estimate and is wider than a point
    parts = []
    for r, seqs in zip((0.005, 0.015, 0.030, 0.045), (["11", "00"], ["11", "00"], ["1", "1"], ["0", "0"])):
        parts.append(hand_log({"circle": seqs}, env="placement", n_objects=2, radius=r))
    c = tables.table3_correlation(pd.concat(parts, ignore_index=True), rng(1), n_resamples=4000)
    row = c[(c["metric"] == "posp") & (c["unit"] == "radius means") & (c["method"] == "spearman")].iloc[0]
    assert row["estimate"] == pytest.approx(sps.spearmanr([0.005, 0.015, 0.03, 0.045], [0.5, 0.5, 0.5, 0]).statistic)
    # all defined: the means are never all equal (radius 4's 0 differs from radius 3's 0.5)
    assert row["valid_share"] == 1.0 and -1.0 <= row["ci_low"] <= -0.9486 < row["estimate"] < row["ci_high"] <= 1.0
    assert row["n"] == 4 and row["ci_high"] > 0


def test_fig5_table_uses_t_pick_and_paper_labels():
    log = hand_log({"markov": ["0011", "00010"], "swap": ["11", "011"]}, env="").drop(columns=["duration_s"])
    t = tables.fig5_table(log, rng(0), t_pick_s=12.0, n_resamples=300)
    m = t.set_index("policy").loc["markov"]
    assert m["mpph"] == pytest.approx((2 / (4 / 300) + 1 / (5 / 300)) / 2)
    assert (m["sfr_paper"], m["msl_paper"], m["mpph_paper"]) == (2.42, 4.0, 81.4)
    assert m["sfr_se"] == pytest.approx(np.std([0.5, 2.0], ddof=1) / math.sqrt(2))


# ---------------------------------------------------------------- verdicts


@pytest.mark.parametrize("rule, interval, kw, expected", [
    ("beats", (0.1, 2.0), {"direction": 1}, "reproduced"),
    ("beats", (-2.0, -0.1), {"direction": 1}, "not reproduced"),
    ("beats", (-0.1, 2.0), {"direction": 1}, "inconclusive"),
    ("beats", (-2.0, -0.1), {"direction": -1}, "reproduced"),
    ("beats", (0.1, 2.0), {"direction": -1}, "not reproduced"),
    ("beats", (0.0, 2.0), {"direction": 1}, "inconclusive"),  # touching 0 is not excluding it
    ("at_least", (-0.02, 0.05), {"margin": 0.03}, "reproduced"),
    ("at_least", (-0.10, -0.04), {"margin": 0.03}, "not reproduced"),
    ("at_least", (-0.05, 0.01), {"margin": 0.03}, "inconclusive"),
    ("above", (0.86, 0.93), {"bound": 0.85}, "reproduced"),
    ("above", (0.70, 0.80), {"bound": 0.85}, "not reproduced"),
    ("above", (0.80, 0.90), {"bound": 0.85}, "inconclusive"),
    ("below", (0.20, 0.40), {"bound": 0.5}, "reproduced"),
    ("below", (0.55, 0.60), {"bound": 0.5}, "not reproduced"),
    ("below", (0.45, 0.55), {"bound": 0.5}, "inconclusive"),
    ("beats", (1388.0, float("inf")), {"direction": 1}, "reproduced"),  # unbounded above, still excludes 0
    ("best", (-3.0, -1.0), {"direction": -1}, "reproduced"),
    ("beats", (float("nan"), 1.0), {"direction": 1}, "not estimable"),
])
def test_verdict_rule(rule, interval, kw, expected):
    assert claims.verdict(rule, *interval, **kw) == expected


@pytest.mark.parametrize("est, interval, paper_value, kw, expected", [
    # a wide interval that contains the paper's value no longer reproduces it: half-width 145 > 107 / 2
    (150.0, (10.0, 300.0), 107.0, dict(n_ours=10, n_paper=10), "inconclusive"),
    (105.0, (60.0, 150.0), 107.0, dict(n_ours=10, n_paper=10), "reproduced"),  # half-width 45 <= 53.5
    ((50.0 + 200.0) / 2, (50.0, float("inf")), 107.0, dict(n_ours=10, n_paper=10), "inconclusive"),
    # II-egad-mpph-cluster: 426 against [464, 513] (ours 488, n = n_paper = 500): se 12.5 each,
    # 1.96 x 17.7 = 34.6 < |488 - 426| = 62 -> the two estimates disagree
    (488.0, (464.0, 513.0), 426.0, dict(n_ours=500, n_paper=500), "not reproduced"),
    # SFR -1.1 [-1.5, -0.7] against -0.962: agree (0.14 < 0.57), half-width 0.4 <= 0.481 -> reproduced
    (-1.1, (-1.5, -0.7), -0.962, dict(n_ours=500, n_paper=500), "reproduced"),
    # the same interval against a paper value it cannot tell from its double: half-width 0.4 > 0.3
    (-1.1, (-1.5, -0.7), -0.6, dict(n_ours=500, n_paper=500), "inconclusive"),
    # narrow enough but on both sides of 0: never the paper's size (the paper's SE is large at n_paper = 1)
    (1.0, (-1.0, 3.0), 10.0, dict(n_ours=100, n_paper=1), "inconclusive"),
    # ... and with the paper's SE at n_paper = 10 the two disagree: se 1.02, se_paper 3.23, 9 > 6.6
    (1.0, (-1.0, 3.0), 10.0, dict(n_ours=100, n_paper=10), "not reproduced"),
    # the other sign, tight: disagree
    (-70.0, (-114.1, -34.46), 366.0, dict(n_ours=500, n_paper=500), "not reproduced"),
    (float("nan"), (float("nan"), float("nan")), 107.0, dict(n_ours=10, n_paper=10), "not estimable"),
    (1.5, (1.0, 2.0), float("nan"), dict(n_ours=10, n_paper=10), "not applicable"),
    (1.5, (1.0, 2.0), 0.0, dict(n_ours=10, n_paper=10), "not applicable"),  # no factor of a zero effect
    # additive margin (POSP "similar"): resolution = half-width <= m = 0.03
    (0.03, (0.01, 0.05), 0.03, dict(n_ours=500, n_paper=500, margin=0.03), "reproduced"),
    (0.125, (0.11, 0.14), 0.03, dict(n_ours=500, n_paper=500, margin=0.03), "not reproduced"),
    (0.015, (-0.05, 0.08), 0.0, dict(n_ours=500, n_paper=500, margin=0.03), "inconclusive"),
])
def test_magnitude_verdict(est, interval, paper_value, kw, expected):
    assert claims.magnitude_verdict(est, *interval, paper_value, **kw) == expected


def test_paper_standard_error_is_our_spread_at_the_papers_n():
    # interval width 2 z -> our se 1.0 at n = 50 heaps; at the paper's 500 heaps sqrt(50 / 500) of it
    assert claims.paper_standard_error(-Z, Z, 50, 500) == pytest.approx(math.sqrt(0.1))
    assert claims.paper_standard_error(0.0, 2 * Z, 10, 10) == pytest.approx(1.0)
    assert math.isnan(claims.paper_standard_error(0.0, math.inf, 10, 10))


def test_magnitude_factor_is_stated_once_and_effect_ratio_hand_computed():
    assert claims.SETTINGS.magnitude_factor == 2.0
    # half-width 75 around 100: too wide for a factor of 2 (<= 50), narrow enough for 3 (<= 66.7)? no: 75 > 66.7
    assert claims.magnitude_verdict(100.0, 25.0, 175.0, 100.0, n_ours=500, n_paper=500, factor=2.0) == "inconclusive"
    assert claims.magnitude_verdict(100.0, 25.0, 175.0, 100.0, n_ours=500, n_paper=500, factor=5.0) == "reproduced"
    ratio, lo, hi = claims.effect_ratio(484.0, 442.6, 525.7, 65.0)
    assert (ratio, lo, hi) == (pytest.approx(484 / 65), pytest.approx(442.6 / 65), pytest.approx(525.7 / 65))
    ratio, lo, hi = claims.effect_ratio(-4.134, -4.521, -3.757, -0.962)
    assert lo == pytest.approx(3.757 / 0.962) and hi == pytest.approx(4.521 / 0.962) and lo < ratio < hi


def test_claims_on_constructed_logs():
    envs = ("type", "placement", "both", "egad")
    pol = ("markov", "cluster", "circle", "swap")
    strong = random_log(envs=envs, policies=pol, n_trials=25, p={"markov": 0.25, "cluster": 0.9, "circle": 0.9,
                                                                 "swap": 0.9})
    phys = random_log(envs=("physical",), policies=("markov", "cluster", "cache", "circle", "swap"), n_trials=10,
                      p={"markov": 0.3, "cluster": 0.5, "cache": 0.5, "circle": 0.5, "swap": 0.6}, seed=3)
    plain = random_log(envs=("plain",), policies=("markov",), n_trials=10, p={"markov": 0.8}, seed=5)
    sig = significance.significance_table(strong, phys, rng(1), n_resamples=300, n_permutations=300)
    t = claims.build_claims(strong, None, phys, rng(0), physical_label="constructed", n_resamples=500,
                            significance=sig, plain_log=plain)
    assert list(t.columns) == list(claims.CLAIM_COLUMNS)
    for _, r in t.iterrows():  # every verdict follows from its own row
        assert recheck(r) == (r["direction"], r["magnitude"]), r["id"]
    assert set(t["direction"]) | set(t["magnitude"]) <= set(claims.ALL_VERDICTS)
    assert t["id"].is_unique
    v = t.set_index("id")["direction"]
    for env in envs:
        for policy in pol[1:]:
            assert v[f"II-{env}-mpph-{policy}"] == "reproduced"
            assert v[f"II-{env}-sfr-{policy}"] == "reproduced"
    # the constructed cluster picks *more* (p = 0.9): "cluster's POSP below Markov's" must not reproduce
    assert v["II-type-posp-cluster"] == "not reproduced"
    # EGAD reliability 0.9 > 0.85? the interval decides; SFO "below 50 %" fails for p = 0.9 policies
    assert v["VI-type-reliability-swap"] == "not reproduced"
    assert v["VI-type-reliability-markov"] == "reproduced"
    paper_gain = t.set_index("id").loc["VII-gain-107", "paper_value"]
    assert paper_gain == pytest.approx(107.0)
    row = t.set_index("id").loc["II-type-sfr-cluster"]
    assert row["paper_value"] == pytest.approx(0.748 - 1.71)
    assert row["ci_low"] <= row["ours"] <= row["ci_high"]
    assert row["effect_ratio"] == pytest.approx(row["ours"] / row["paper_value"])
    assert row["ratio_low"] == pytest.approx(row["ci_high"] / row["paper_value"])  # negative paper value: flipped
    assert (row["n"], row["n_paper"]) == (25, 500)
    assert row["valid_share"] == 1.0
    # the SFR / MPPH numbers are the significance table's, not a second bootstrap
    s_row = sig[(sig["env"] == "type") & (sig["policy"] == "cluster")].iloc[0]
    assert (row["ours"], row["ci_low"], row["ci_high"], row["p_value"]) == (
        s_row["sfr_diff"], s_row["sfr_diff_low"], s_row["sfr_diff_high"], s_row["p_sfr"])
    # Holm within one family per question; the same adjusted p as significance.csv's
    tested = t[np.isfinite(t["p_value"])]
    assert set(tested["rule"]) == {"beats"} and len(tested) == 4 * 6 + 3 + 8
    for name, size in ((claims.FAMILY_TABLE_II, 24), (claims.FAMILY_CLUSTER_POSP, 3), (claims.FAMILY_FIG5, 8)):
        fam = tested[tested["family"] == f"Holm over the {size} tests of: {name}"]
        assert len(fam) == size and np.allclose(fam["p_holm"], holm(fam["p_value"]))
    for metric in ("sfr", "mpph"):
        ids = np.where(sig["design"] == "paired", "II-" + sig["env"] + f"-{metric}-" + sig["policy"],
                       f"VII-{metric}-" + sig["policy"])
        assert np.array_equal(t.set_index("id").loc[ids, "p_holm"].to_numpy(), sig[f"p_{metric}_holm"].to_numpy())
    assert t[t["rule"].isin(["above", "below"])]["magnitude"].eq("not applicable").all()
    # no effect ratio where it means nothing: bounds, "at least" rows
    assert t[t["rule"].isin(["above", "below", "at_least", "estimate"])]["effect_ratio"].isna().all()
    # the missing claims have rows: MSL wherever the paper's is below Markov's, Fig. 5's swap MSL, Dex-Net's 95 %,
    # and every number of values.json
    ids = set(t["id"])
    assert {"II-type-msl-cluster", "II-type-msl-swap", "II-placement-msl-circle", "II-egad-msl-swap",
            "VII-best-msl", "I-plain-fresh-success-markov", "VII-reliability-markov", "VII-gain-circle-cache"} <= ids
    assert "II-type-msl-circle" not in ids  # the paper's 3.0 = Markov's 3.0: no claim
    assert t.set_index("id").loc["VII-gain-circle-cache", "paper_value"] == pytest.approx(7.1)
    assert t.set_index("id").loc["I-plain-fresh-success-markov", "threshold"] == 0.95
    # every verdict survives a CSV round trip (no value pandas reads back as NaN, such as "n/a")
    import io

    back = pd.read_csv(io.StringIO(t.to_csv(index=False)))
    assert back["direction"].tolist() == t["direction"].tolist() and back["magnitude"].tolist() == t["magnitude"].tolist()
    # physical data that are not the SIMULATED example get the rules
    phys_rows = t[t["id"].str.startswith("VII-")]
    assert not phys_rows["direction"].str.startswith("not testable").any()
    best = t.set_index("id").loc["VII-best-mpph"]
    fig5 = paper.paper_values()["fig5"]
    assert best["paper_value"] == pytest.approx(fig5["swap"]["mpph"] - fig5["circle"]["mpph"])  # its runner-up
    trials = per_trial_table(phys.assign(env="physical"), 12.0)
    means = trials.groupby("policy")["mpph"].mean()
    assert best["ours"] == pytest.approx(means["swap"] - means.drop("swap").max())  # ours: our runner-up
    assert f"ours: {means.drop('swap').idxmax()}" in best["quantity"] and "paper: circle" in best["quantity"]


def test_physical_claims_on_the_simulated_example_are_not_testable():
    phys = random_log(envs=("physical",), policies=("markov", "swap"), n_trials=6, p={"markov": 0.3, "swap": 0.6})
    phys = phys.assign(source=str(physical_dir() / physical.EXAMPLE_NAME))
    rows = claims.physical_claims(phys, rng(0), data_label="example", n_resamples=200, n_permutations=200)
    assert rows and all(r["direction"] == r["magnitude"] == claims.SIMULATED_EXAMPLE for r in rows)
    assert all(np.isfinite(r["ours"]) for r in rows)  # the numbers are still shown
    real = claims.physical_claims(phys.assign(source="lab.csv"), rng(0), data_label="lab", n_resamples=200,
                                  n_permutations=200)
    assert not any(r["direction"] == claims.SIMULATED_EXAMPLE for r in real)


def test_mpph_gain_with_mostly_zero_markov_heaps_is_unbounded():
    # Markov picks in 1 heap of 10 (MPPH 0 in nine): a resample without that heap has mean 0, and
    # swap / markov is infinite there, with probability 0.9 ** 10 = 35 %; a gain is then at most
    # 300 / (300 / 10) - 1 = 900 %, and the lower bound is finite
    rows = [dict(policy="markov", trial=t, attempt=1, success=t == 0, duration_s=12.0) for t in range(10)]
    rows += [dict(policy="swap", trial=t, attempt=1, success=True, duration_s=12.0) for t in range(10)]
    phys = pd.DataFrame(rows)
    (row,) = [r for r in claims.physical_claims(phys, rng(0), data_label="x", n_resamples=4000, n_permutations=200)
              if r["id"] == "VII-gain-107"]
    assert row["valid_share"] == pytest.approx(1 - 0.9 ** 10, abs=0.03)
    assert row["ci_high"] == math.inf and 0 < row["ci_low"] <= 900.0
    assert row["direction"] == "reproduced"
    assert row["magnitude"] == "inconclusive"  # an unbounded interval cannot tell a factor of 2


# ---------------------------------------------------------------- significance / power


def test_significance_holm_over_whole_family_and_method_text():
    sim = random_log(envs=("type", "egad"), policies=("markov", "circle", "swap"), n_trials=12,
                     p={"markov": 0.3, "circle": 0.5, "swap": 0.45})
    phys = random_log(envs=("physical",), policies=("markov", "swap"), n_trials=8, p={"markov": 0.3, "swap": 0.6}, seed=2)
    t = significance.significance_table(sim, phys, rng(0), physical_label="constructed", n_resamples=300,
                                        n_permutations=300)
    assert list(t.columns) == list(significance.SIGNIFICANCE_COLUMNS)
    assert list(t["design"]) == ["paired"] * 4 + ["independent"]
    # every interval carries its share of valid resamples; these samples have no empty side
    valid = t[["mpph_diff_valid", "mpph_ratio_valid", "p_mpph_valid"]].to_numpy()
    assert (valid == 1.0).all() and t["sfr_diff_valid"].between(0.99, 1.0).all()
    # one Holm family per question: the 8 simulated tests (Table II's), the 2 physical ones (Fig. 5's)
    sim_rows, phys_rows = t[t["design"] == "paired"], t[t["design"] == "independent"]
    family = holm(np.concatenate([sim_rows["p_mpph"], sim_rows["p_sfr"]]))
    assert np.allclose(sim_rows["p_mpph_holm"], family[:4]) and np.allclose(sim_rows["p_sfr_holm"], family[4:])
    family = holm([phys_rows["p_mpph"].iloc[0], phys_rows["p_sfr"].iloc[0]])
    assert np.allclose([phys_rows["p_mpph_holm"].iloc[0], phys_rows["p_sfr_holm"].iloc[0]], family)
    assert all("300 resamples" in m and "300 permutations" in m and "method='holm'" in m for m in t["method"])
    assert "Holm over the 8 tests of: Table II" in t["method"].iloc[0]
    # the SIMULATED example tests nothing: its rows are in no family
    ex = significance.significance_table(sim, phys, rng(0), n_resamples=300, n_permutations=300,
                                         physical_simulated=True)
    assert ex.loc[ex["design"] == "independent", ["p_mpph_holm", "p_sfr_holm"]].isna().all().all()
    assert np.allclose(ex.loc[ex["design"] == "paired", "p_mpph_holm"], t.loc[t["design"] == "paired", "p_mpph_holm"])
    phys_row = t[t["design"] == "independent"].iloc[0]
    assert phys_row["mpph_ratio_paper"] == pytest.approx(168.3 / 81.4)
    assert phys_row["mpph_gain_pct"] == pytest.approx(100 * (phys_row["mpph_ratio"] - 1))
    row = t[(t["env"] == "type") & (t["policy"] == "circle")].iloc[0]
    assert row["mpph_diff_paper"] == pytest.approx(paper.table_ii("type", "circle")["mpph"] - 789)
    assert row["sfr_diff_paper"] == pytest.approx(0.753 - 1.71)


def test_power_table_matches_heaps_needed_and_simulation():
    # per-trial MPPH = 300 r / attempts spreads from 30 to 270 (timed by T_pick = 12 s): SD ~ 80
    seqs = ["1" * i + "0" * (10 - i) for i in range(1, 10)]
    phys = hand_log({"markov": seqs, "swap": [s[::-1].replace("0", "1", 3) for s in seqs] + ["11111"]}, env="",
                    n_objects=10).drop(columns=["duration_s"])
    t = significance.power_table(phys, rng(0), physical_label="constructed", all_policies=False)
    row = t.iloc[0]
    trials = per_trial_table(phys, 12.0)
    g = trials.groupby("policy")["mpph"]
    sa, sb = g.std(ddof=1)["markov"], g.std(ddof=1)["swap"]
    ma, mb = g.mean()["markov"], g.mean()["swap"]
    # one source: the logs' means *and* SDs (the paper prints no values for its error bars)
    assert (row["mean_baseline"], row["mean_policy"]) == (pytest.approx(ma), pytest.approx(mb))
    assert (row["sd_baseline"], row["sd_policy"]) == (pytest.approx(sa), pytest.approx(sb))
    assert (row["paper_mean_baseline"], row["paper_mean_policy"]) == (81.4, 168.3)  # beside, not mixed in
    # by bootstrap from the pilot's heaps: its power at the answer reaches 80 %, one heap fewer does not
    assert row["simulated_power_at_n"] >= 0.8 and not row["simulated_power_at_n_minus_1"] >= 0.8
    assert "bootstrap" in row["method"] and "t-test" not in row["method"]
    assert row["source"] == "pilot: constructed" and (row["n_baseline"], row["n_policy"]) == (9, 10)
    # the same answer as the search itself gives on these heaps (deterministic from the seed)
    again = significance.power_table(phys, rng(0), physical_label="constructed", all_policies=False).iloc[0]
    assert again["heaps_per_policy"] == row["heaps_per_policy"]
    # the shipped SIMULATED example is a demonstration, and says so
    demo = significance.power_table(phys, rng(0), physical_label="example", all_policies=False, simulated=True)
    assert demo["source"].iloc[0].startswith("DEMONSTRATION")


def test_bootstrap_power_agrees_with_the_t_test_on_normal_data():
    from sfo_repro.stats import bootstrap_heaps_needed, bootstrap_power

    g = rng(0)
    a, b = g.normal(100, 50, 5000), g.normal(140, 50, 5000)  # a pilot so large it is the population: d = 0.8
    n, at_n, below = bootstrap_heaps_needed(a, b, rng(1))
    assert abs(n - heaps_needed(a.mean(), b.mean(), a.std(), b.std())) <= 3  # t-test: 25-26
    assert at_n >= 0.8 > below
    with pytest.raises(UserInputError, match="equal means"):
        bootstrap_power(np.ones(4), np.ones(4), 4, rng(0))


def test_power_table_from_the_papers_means_and_standard_errors():
    # SD = SE x sqrt(10): SEs of 10 and 20 picks/h give SDs of 31.6 and 63.2
    se = {"markov": 10.0, "swap": 20.0}
    t = significance.power_table(None, rng(0), all_policies=False, source="paper", paper_se=se)
    row = t.iloc[0]
    sa, sb = 10.0 * math.sqrt(10), 20.0 * math.sqrt(10)
    assert (row["mean_baseline"], row["mean_policy"]) == (81.4, 168.3)
    assert (row["sd_baseline"], row["sd_policy"]) == (pytest.approx(sa), pytest.approx(sb))
    assert row["heaps_per_policy"] == heaps_needed(81.4, 168.3, sa, sb) and "paper" in row["source"]
    with pytest.raises(UserInputError, match="standard errors"):
        significance.power_table(None, rng(0), source="paper")  # values.json has none


@pytest.mark.parametrize("d_scale", [0.5, 1.0, 2.0])
def test_heaps_search_agrees_with_stats_and_handles_huge_effects(d_scale):
    sd = 86.9 / d_scale
    assert significance._heaps_needed(81.4, 168.3, sd, sd, significance.POWER) == heaps_needed(81.4, 168.3, sd, sd)
    # d ~ 4.3 (the example data's circle): statsmodels' solver gives NaN; the search gives the smallest n
    n = significance._heaps_needed(81.4, 140.8, 5.1, 18.6, significance.POWER)
    from statsmodels.stats.power import TTestIndPower

    d = (140.8 - 81.4) / math.sqrt((5.1 ** 2 + 18.6 ** 2) / 2)
    assert TTestIndPower().power(effect_size=d, nobs1=n, alpha=0.05) >= 0.8
    assert n == 2 or TTestIndPower().power(effect_size=d, nobs1=n - 1, alpha=0.05) < 0.8


# ---------------------------------------------------------------- physical files


def _csv(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


GOOD = "policy,trial,attempt,success\nmarkov,0,1,0\nmarkov,0,2,1\nswap,0,1,1\n"


def test_physical_file_selection(tmp_path):
    _csv(tmp_path / physical.TEMPLATE_NAME, template_csv())
    _csv(tmp_path / physical.EXAMPLE_NAME, GOOD)
    sel = physical.physical_files(tmp_path)
    assert [f.name for f in sel.files] == [physical.EXAMPLE_NAME] and sel.simulated
    _csv(tmp_path / "lab.csv", GOOD)
    _csv(tmp_path / ".lab2.csv.123.tmp", "garbage")
    sel = physical.physical_files(tmp_path)
    assert [f.name for f in sel.files] == ["lab.csv"] and not sel.simulated  # auto: real trials only
    assert {f.name for f in physical.physical_files(tmp_path, "include").files} == {"lab.csv", physical.EXAMPLE_NAME}
    assert [f.name for f in physical.physical_files(tmp_path, "exclude").files] == ["lab.csv"]
    log, files = physical.load_physical(tmp_path)
    assert (log["env"] == "physical").all() and set(log["source"]) == {str(tmp_path / "lab.csv")}
    with pytest.raises(UserInputError, match="example"):
        physical.physical_files(tmp_path, "sometimes")


def test_physical_invalid_file_lists_every_problem(tmp_path):
    _csv(tmp_path / "a.csv", GOOD)
    _csv(tmp_path / "b.csv", "policy,trial,attempt,success\nmarkov,0,1,maybe\nmarkov,,2,1\n")
    with pytest.raises(LogFormatError) as err:
        physical.load_physical(tmp_path)
    assert err.value.problems == [
        f"{tmp_path / 'b.csv'}:2: column 'success': not a yes/no value; use 1/0, true/false or yes/no (got 'maybe')",
        f"{tmp_path / 'b.csv'}:3: column 'trial': empty; every row needs a value (a label such as 0 or h01) (got '')",
    ]


def test_physical_empty_folder_is_a_clear_error(tmp_path):
    _csv(tmp_path / physical.TEMPLATE_NAME, template_csv())
    with pytest.raises(UserInputError, match="no physical trial CSVs"):
        physical.physical_files(tmp_path)


def test_make_example_refuses_to_overwrite(tmp_path):
    target = _csv(tmp_path / "x.csv", "keep me")
    with pytest.raises(UserInputError, match="already exists"):
        physical.make_example_physical_csv(target)
    assert target.read_text() == "keep me"


def test_shipped_files_readme_template_and_example():
    d = physical_dir()
    readme = (d / "README.md").read_text()
    assert column_table_markdown() in readme  # the table cannot drift from attempt_log.COLUMNS
    from sfo_repro.attempt_log import README_COLUMNS

    top = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert column_table_markdown(README_COLUMNS) in top  # nor the README's short one (T_pick said once)
    assert "Add your own trials" in readme and "SIMULATED" in readme
    assert (d / physical.TEMPLATE_NAME).read_text() == template_csv()
    example = pd.read_csv(d / physical.EXAMPLE_NAME)
    assert example["notes"].str.contains("SIMULATED").all()
    # made by the current simulator (regenerate it when SIM_VERSION changes)
    assert example["notes"].str.endswith(f"; SIM_VERSION {SIM_VERSION}").all()
    assert sorted(example["policy"].unique()) == sorted(physical.EXAMPLE.policies)
    assert (example.groupby("policy")["trial"].nunique() == physical.EXAMPLE.n_trials).all()
    assert (example["env"] == "physical").all()


def test_notebook_parameters_keeps_literals_only():
    before = {"x"}
    ns = {"x": 1, "n_trials": 3, "scheduler": None, "radii": [0.1], "np": np, "_hidden": 2, "f": len,
          "n_trails": 4}
    assert notebook_parameters(ns, before) == {"n_trials": 3, "scheduler": None, "radii": [0.1], "n_trails": 4}


def test_fig5_figure_draws_paper_markers():
    import matplotlib.figure

    from sfo_repro.report import figures

    log = hand_log({"markov": ["0011", "00010"], "swap": ["11", "0011"]}, env="")
    t = tables.fig5_table(log, rng(0), n_resamples=200)
    fig = figures.fig5_physical(t, title="constructed")
    assert isinstance(fig, matplotlib.figure.Figure)
    axes = fig.axes
    assert len(axes) == 3
    offsets = axes[2].collections[-1].get_offsets()  # the paper's MPPH diamonds
    assert np.allclose(np.asarray(offsets)[:, 1], [81.4, 168.3])


# ---------------------------------------------------------------- perception (notebook 08)


def _perception_log(n_objects=2):
    """Hand-built oracle/estimated log: per heap, markov (oracle) picks 2/2,
    cluster (oracle) 1/2, cluster (estimated) 2/2, cache (estimated) 1/2."""
    from sfo_repro.report import perception

    parts = []
    for (policy, perc), seqs in {("markov", "oracle"): ["11", "011"], ("cluster", "oracle"): ["10", "0"],
                                 ("cluster", "estimated"): ["11", "0011"], ("cache", "estimated"): ["01", "0"]}.items():
        for env in ("type", "placement"):
            parts.append(hand_log({policy: seqs}, env=env, n_objects=n_objects).assign(perception=perc))
    return pd.concat(parts, ignore_index=True), perception


def test_posp_deficit_hand_computed_and_paired():
    log, perception = _perception_log()
    t = perception.posp_deficit(log, rng(0), n_resamples=500).set_index(["env", "policy"])
    assert list(t.reset_index().columns) == list(perception.DEFICIT_COLUMNS)
    r = t.loc[("type", "cluster")]
    # POSP per heap: markov (1, 1), cluster oracle (1/2, 0), cluster estimated (1, 1)
    assert r["deficit_oracle"] == pytest.approx(-0.75) and r["deficit_estimated"] == pytest.approx(0.0)
    assert r["change"] == pytest.approx(0.75) and r["change_low"] <= 0.75 <= r["change_high"]
    assert r["change_low"] > 0 and r["answer"] == "shrinks"  # both heaps gain: every paired resample is > 0
    assert r["paper_deficit"] == pytest.approx(paper.table_ii("type", "cluster")["posp"]
                                               - paper.table_ii("type", "markov")["posp"])
    c = t.loc[("placement", "cache")]  # cache estimated (1/2, 0) = cluster oracle: no change
    assert c["change"] == 0 and c["answer"] == "no detectable change"


def test_perception_claim_rows_follow_the_deficit_change():
    log, perception = _perception_log()
    rows = claims.perception_claims(log, rng(0), n_resamples=500)
    assert [r["id"] for r in rows] == ["VI-type-posp-deficit-estimated", "VI-placement-posp-deficit-estimated"]
    # oracle deficit -0.75 (paper's sign: cluster below Markov) -> estimated 0: it shrinks by +0.75
    assert all(r["direction"] == "reproduced" and r["ours"] == pytest.approx(0.75) for r in rows)
    assert all("oracle -0.750" in r["quantity"] and "estimated +0.000" in r["quantity"] for r in rows)
    assert all(math.isnan(r["paper_value"]) and r["magnitude"] == "not applicable" for r in rows)
    table = claims.build_claims(None, None, None, rng(0), perception_log=log, n_resamples=500)
    assert list(table.columns) == list(claims.CLAIM_COLUMNS) and len(table) == 2


def test_perception_surplus_is_not_called_a_deficit():
    from sfo_repro.report import perception

    # our oracle cluster picks *more* than Markov (a surplus): there is no deficit to shrink
    parts = []
    for (policy, perc), seqs in {("markov", "oracle"): ["10", "0"], ("cluster", "oracle"): ["11", "11"],
                                 ("cluster", "estimated"): ["10", "11"]}.items():
        parts.append(hand_log({policy: seqs}, env="both", n_objects=2).assign(perception=perc))
    log = pd.concat(parts, ignore_index=True)
    t = perception.posp_deficit(log, rng(0), policies=("cluster",), n_resamples=300).iloc[0]
    assert t["deficit_oracle"] == pytest.approx(0.75) and t["change"] == pytest.approx(-0.25)
    assert t["answer"] in ("surplus shrinks", "no detectable change") and t["answer"] != "grows"
    (row,) = claims.perception_claims(log, rng(0), n_resamples=300)
    assert row["direction"] == claims.NO_ORACLE_DEFICIT


def test_segmentation_table_is_a_ratio_of_sums():
    from sfo_repro.report import perception

    views = pd.DataFrame([dict(env="both", heap=0, picks=0, n_objects=4, n_segments=5, iou_sum=3.0, n_over=1, n_under=0),
                          dict(env="both", heap=1, picks=0, n_objects=6, n_segments=5, iou_sum=3.0, n_over=0, n_under=2),
                          dict(env="both", heap=0, picks=3, n_objects=1, n_segments=1, iou_sum=1.0, n_over=0, n_under=0)])
    t = perception.segmentation_table(views, rng(0), n_resamples=500)
    assert list(t["stage"]) == ["fresh heap", "after picks"] and list(t.columns) == list(perception.SEGMENTATION_COLUMNS)
    fresh = t.iloc[0]
    assert fresh["mean_iou"] == pytest.approx(6 / 10) and fresh["over_rate"] == pytest.approx(1 / 10)
    assert fresh["under_rate"] == pytest.approx(2 / 10) and fresh["segments_per_object"] == pytest.approx(1.0)
    assert fresh["mean_iou_low"] <= 0.6 <= fresh["mean_iou_high"]
    assert t.iloc[1]["mean_iou"] == 1.0 and t.iloc[1]["n_heaps"] == 1


def test_chance_top1_hand_computed():
    from sfo_repro.report.perception import chance_top1

    # objects 7, 7, 7, 8, 9: the three 7s each have 2 of 4 others; 8 and 9 have none (left out)
    assert chance_top1(np.array([7, 7, 7, 8, 9])) == pytest.approx(0.5)
    assert math.isnan(chance_top1(np.array([1, 2])))


def test_physical_ranking_orders_by_mpph_beside_fig5():
    from sfo_repro.report import perception

    log = hand_log({"markov": ["0011", "0001"], "swap": ["11", "11"], "circle": ["011", "101"]}, env="physical")
    r = perception.physical_ranking(log, rng(0), n_resamples=500)
    assert list(r["policy"]) == ["swap", "circle", "markov"] and list(r["rank"]) == [1, 2, 3]
    assert list(r["rank_paper"]) == [1, 2, 5]
    assert r["mpph_paper"].iloc[0] == pytest.approx(paper.fig5("swap")["mpph"])
    # swap - circle on both heaps: 2 picks in 2 vs 3 attempts -> gap > 0 on every resample
    assert r["gap_low"].iloc[0] > 0 and math.isnan(r["gap_to_next"].iloc[-1])
    assert perception.ranking_summary(r).startswith("ours (estimated perception): swap > circle")


def test_provenance_dirty_ignores_the_artefacts_a_reproduction_rewrites(tmp_path, monkeypatch):
    import subprocess

    from sfo_repro import provenance

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    (tmp_path / "paper_figures").mkdir()
    (tmp_path / "paper_figures" / "table.csv").write_text("a\n1\n")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "init")
    monkeypatch.setattr(provenance, "REPO_ROOT", tmp_path)
    assert provenance.git_commit()["dirty"] is False
    (tmp_path / "paper_figures" / "table.csv").write_text("a\n2\n")  # a reproduction rewrote it
    assert provenance.git_commit()["dirty"] is False
    (tmp_path / "code.py").write_text("x = 2\n")  # the code changed: that is dirty
    assert provenance.git_commit()["dirty"] is True


def test_full_scale_artefacts_only_from_a_clean_tree_and_the_manifest_names_each_commit(tmp_path, monkeypatch):
    import json
    import subprocess

    from sfo_repro import notebook_params, provenance, reproduce

    def git(*args):
        return subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True, text=True).stdout

    (tmp_path / "code.py").write_text("x = 1\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "init")
    monkeypatch.setattr(provenance, "REPO_ROOT", tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    full = notebook_params.start("05_significance", **{**notebook_params.full_values("05_significance"),
                                                       "out_dir": str(out)})
    quick = notebook_params.start("05_significance", **{**notebook_params.full_values("05_significance"),
                                                        **notebook_params.quick_overrides("05_significance"),
                                                        "out_dir": str(out)})
    assert full.full_scale and not quick.full_scale
    full.save_table(pd.DataFrame({"a": [1]}), "power", formats=("csv",))
    sha = git("rev-parse", "HEAD").strip()
    assert json.loads((out / "power.provenance.json").read_text())["git"] == {"commit": sha, "dirty": False}
    (tmp_path / "code.py").write_text("x = 2\n")  # the code changed
    with pytest.raises(UserInputError, match="modified tree"):
        full.save_table(pd.DataFrame({"a": [2]}), "significance", formats=("csv",))
    assert not (out / "significance.csv").exists()
    quick.save_table(pd.DataFrame({"a": [2]}), "significance", formats=("csv",))  # a smoke run may be dirty
    assert json.loads((out / "significance.provenance.json").read_text())["git"]["dirty"] is True
    # the manifest lists each artefact's own producing commit
    assert provenance.artefact_git(out, "power.csv") == {"commit": sha, "dirty": False, "full_scale": True}
    assert provenance.artefact_git(out, "notebooks/05_significance.ipynb")["commit"] is None
    spec = next(s for s in reproduce.NOTEBOOKS if s.name == "significance")
    assert set(reproduce.manifest_entries(spec)) >= {"power.csv", "significance.csv"}


def test_provenance_extras_hold_no_absolute_path_and_never_replace_the_record(tmp_path):
    """A notebook's extra fields (e.g. the physical CSVs it read) are made
    repository-relative like its parameters; an extra named as one of the
    record's own keys is refused instead of silently replacing it."""
    import json

    import pandas as pd

    from sfo_repro.paths import REPO_ROOT
    from sfo_repro.provenance import Artefacts

    art = Artefacts("04_fig5_physical", {"out_dir": str(tmp_path)}, tmp_path)
    inside = str(REPO_ROOT / "data" / "physical" / "example_simulated.csv")
    art.save_table(pd.DataFrame({"a": [1]}), "t", formats=("csv",),
                   extra={"data_files": [inside, "/elsewhere/lab.csv"], "nested": {"p": inside}})
    prov = json.loads((tmp_path / "t.provenance.json").read_text())
    assert prov["files"] == ["t.csv"]
    assert prov["data_files"] == ["data/physical/example_simulated.csv", "lab.csv"]
    assert prov["nested"] == {"p": "data/physical/example_simulated.csv"}
    with pytest.raises(ValueError, match="files"):
        art.save_table(pd.DataFrame({"a": [1]}), "u", formats=("csv",), extra={"files": [inside]})


def test_deficit_answers_follow_the_interval_and_the_sign_of_the_gap():
    from sfo_repro.report.perception import DEFICIT_ANSWERS, _answer

    cases = {(float("nan"), 1.0, -0.1): "undetermined", (-0.1, 0.2, -0.1): "no detectable change",
             (0.05, 0.2, -0.1): "shrinks", (-0.2, -0.05, -0.1): "grows",
             (0.05, 0.2, 0.1): "surplus grows", (-0.2, -0.05, 0.1): "surplus shrinks"}
    for (low, high, gap), want in cases.items():
        assert _answer(low, high, gap) == want
    assert set(cases.values()) == set(DEFICIT_ANSWERS)


def test_best_other_uses_one_nan_rule_for_point_and_interval():
    # Markov picks in one heap of 10 (SFR undefined in the other nine): a resample without that heap has no
    # Markov SFR, with probability 0.9 ** 10 = 35 %. The runner-up is then cluster, as it is for the point
    # (nanmin), so the interval of swap - best other is defined in every resample.
    seqs = {"markov": ["0001"] + ["0" * 20] * 9, "cluster": ["0011", "0101"] * 5, "swap": ["0111", "1011"] * 5}
    phys = hand_log(seqs, env="", n_objects=2).drop(columns=["radius"])
    rows = {r["id"]: r for r in claims.physical_claims(phys, rng(0), data_label="x", n_resamples=2000,
                                                       n_permutations=100, simulated=False)}
    best = rows["VII-best-sfr"]
    assert best["valid_share"] == 1.0 and np.isfinite(best["ci_low"]) and np.isfinite(best["ci_high"])
    t = per_trial_table(phys, 12.0).groupby("policy")["sfr"].mean()
    assert best["ours"] == pytest.approx(t["swap"] - min(t["cluster"], t["markov"]))


def test_claims_robustness_is_the_sensitivity_tables():
    from sfo_repro.report import sensitivity

    long = pd.DataFrame([
        dict(id="II-type-sfr-swap", claim="c", variant="default", direction="reproduced"),
        dict(id="II-type-sfr-swap", claim="c", variant="depth_noise_on", direction="inconclusive"),
        dict(id="II-type-mpph-swap", claim="d", variant="default", direction="reproduced"),
        dict(id="II-type-mpph-swap", claim="d", variant="depth_noise_on", direction="reproduced"),
    ]).assign(magnitude="inconclusive", effect_ratio=np.nan)
    table = pd.DataFrame({"id": ["II-type-sfr-swap", "II-type-mpph-swap", "VII-best-sfr"]})
    out = claims.with_robustness(table, long)
    assert out["robust"].tolist() == ["no", "yes", "not studied"]
    assert out["flips_under"].iloc[0] == "depth_noise_on (inconclusive)"
    wide = sensitivity.wide_table(long).set_index("id")
    for r in out.iloc[:2].itertuples():
        assert ("yes" if wide.at[r.id, "robust"] else "no") == r.robust and wide.at[r.id, "flips_under"] == r.flips_under
    assert claims.with_robustness(table, None)["robust"].str.startswith("not studied").all()


def test_claims_read_inputs_refuses_other_runs(tmp_path):
    with pytest.raises(UserInputError, match="significance.csv does not exist"):
        claims.read_inputs(tmp_path, n_trials=4, seed=0, variant=None, sensitivity_trials=2)
    pd.DataFrame({"design": ["paired"], "n_pairs": [4]}).to_csv(tmp_path / "significance.csv", index=False)
    (tmp_path / "significance.provenance.json").write_text('{"parameters": {"seed": 0, "variant": null}}')
    sig, long = claims.read_inputs(tmp_path, n_trials=4, seed=0, variant=None, sensitivity_trials=2)
    assert len(sig) == 1 and long is None
    with pytest.raises(UserInputError, match="n_pairs"):
        claims.read_inputs(tmp_path, n_trials=5, seed=0, variant=None, sensitivity_trials=2)
    with pytest.raises(UserInputError, match="seed"):
        claims.read_inputs(tmp_path, n_trials=4, seed=1, variant=None, sensitivity_trials=2)
    pd.DataFrame({"id": ["x"], "n_trials": [3]}).to_csv(tmp_path / "sensitivity_long.csv", index=False)
    with pytest.raises(UserInputError, match="sensitivity_long.csv: made with n_trials = 3"):
        claims.read_inputs(tmp_path, n_trials=4, seed=0, variant=None, sensitivity_trials=2)


def test_msl_difference_hand_computed():
    # heap i of both: Markov's runs 2, 3 / 4; swap's 2 / 2 -> pooled medians 3 and 2, difference -1;
    # paired resamples of identical heap pairs keep it at -1 exactly
    a = np.array([[0, 0, 1, 1, 0], [0, 0, 0, 0, 1]])
    b = np.array([[0, 0, 1], [0, 0, 1]])
    est, lo, hi, share = tables.bootstrap_pooled_difference(a, b, 0.5, rng(0), paired=True, n_resamples=500)
    assert est == -1.0 and share == 1.0 and lo <= -1.0 <= hi
    assert tables.bootstrap_pooled_difference(a[[0, 0]], b, 0.5, rng(0), paired=True, n_resamples=200)[1:3] == (
        -0.5, -0.5)


# ---------------------------------------------------------------- the committed artefacts agree with themselves

FIGS = Path(__file__).resolve().parents[1] / "paper_figures"


def _committed_claims() -> pd.DataFrame:
    t = pd.read_csv(FIGS / "claims.csv", keep_default_na=False, na_values=[""])
    if "paper_se" not in t.columns:  # written before the verdicts carried their inputs
        pytest.skip("paper_figures/claims.csv predates the recomputable schema: regenerate it (make reproduce)")
    return t


def test_committed_claims_verdicts_follow_from_their_rows():
    t = _committed_claims()
    for col in ("ours", "ci_low", "ci_high", "paper_value", "sign", "threshold", "n", "n_paper"):
        t[col] = pd.to_numeric(t[col], errors="coerce")
    bad = [(r["id"], (r["direction"], r["magnitude"]), recheck(r)) for _, r in t.iterrows()
           if recheck(r) != (r["direction"], r["magnitude"])]
    assert not bad


def test_committed_robustness_and_p_values_are_one_number_each():
    t = _committed_claims().set_index("id")
    wide = pd.read_csv(FIGS / "sensitivity.csv", keep_default_na=False).set_index("id")
    for cid in wide.index:
        robust = "yes" if str(wide.at[cid, "robust"]) == "True" else "no"
        flips = t.at[cid, "flips_under"]
        flips = "" if isinstance(flips, float) and math.isnan(flips) else str(flips)
        assert (t.at[cid, "robust"], flips) == (robust, str(wide.at[cid, "flips_under"])), cid
    sig = pd.read_csv(FIGS / "significance.csv")
    for metric in ("sfr", "mpph"):
        for r in sig.itertuples(index=False):
            cid = f"II-{r.env}-{metric}-{r.policy}" if r.design == "paired" else f"VII-{metric}-{r.policy}"
            if cid in t.index:
                mine, theirs = float(t.at[cid, "p_holm"]), float(getattr(r, f"p_{metric}_holm"))
                assert mine == theirs or (math.isnan(mine) and math.isnan(theirs)), cid
                mine, theirs = float(t.at[cid, "ci_low"]), float(getattr(r, f"{metric}_diff_low"))
                assert mine == theirs or (math.isnan(mine) and math.isnan(theirs)), cid


def test_committed_manifest_names_each_artefacts_commit():
    import json

    manifest = json.loads((FIGS / "MANIFEST.json").read_text())
    if "artefact_commits" not in manifest:
        pytest.skip("paper_figures/MANIFEST.json predates per-artefact commits: regenerate it (make reproduce)")
    for a in manifest["artefacts"]:
        if a["path"].startswith("notebooks/"):
            continue
        assert a["git"]["commit"] and a["git"]["dirty"] is False, a["path"]
    assert set(manifest["artefact_commits"]) == {a["git"]["commit"] for a in manifest["artefacts"]
                                                 if a["git"]["commit"]}


def test_radius_msl_claim_like_for_like_with_the_papers_rows():
    # runs of 4, 3, 2, 2 failures at the four radii (every heap the same): MSLs 4, 3, 2, 2 -> Spearman -0.949
    rows = []
    for r, k in zip((0.005, 0.015, 0.030, 0.045), (4, 3, 2, 2)):
        rows.append(hand_log({"circle": ["0" * k + "1" * 12] * 5}, env="placement", n_objects=12, radius=r))
    log = pd.concat(rows, ignore_index=True)
    (row,) = claims.radius_msl_claims(log, rng(0), n_resamples=200)
    assert row["ours"] == pytest.approx(sps.spearmanr([1, 2, 3, 4], [4, 3, 2, 2])[0])
    assert row["paper_value"] == pytest.approx(sps.spearmanr([1, 2, 3, 4], [3, 3, 2, 2])[0])  # -0.894, derived
    assert row["ci_low"] == row["ci_high"] == row["ours"] and row["direction"] == "reproduced"
    assert row["magnitude"] == "not applicable" and row["paper_source"].startswith("derived")
