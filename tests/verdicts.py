"""The claims' verdict rules written out a second time, on purpose, for the
tests (tests/test_report.py, tests/test_notebooks.py): every verdict of a
claims table must follow from its own row by these rules, so that a rule
and its implementation (sfo_repro/report/claims.py) that drift apart fail."""

import math

import numpy as np
from scipy import stats as sps

from sfo_repro.report import claims

Z = sps.norm.ppf(0.975)


def recheck(row) -> tuple[str, str]:
    """The (direction, magnitude) verdicts of one claims row recomputed from
    the row's own columns, written out here again on purpose (not calling
    sfo_repro.report.claims), so that a rule and its implementation that drift
    apart fail a test."""
    rule, lo, hi, est, pv = row["rule"], row["ci_low"], row["ci_high"], row["ours"], row["paper_value"]
    fixed = ("not testable (simulated example data)", "not testable (no deficit under oracle perception)")
    if row["direction"] in fixed:
        direction = row["direction"]
    elif rule == "estimate":
        direction = "not applicable"
    elif math.isnan(lo) or math.isnan(hi):
        direction = "not estimable"
    else:
        if rule in ("beats", "best"):
            a, b = (lo, hi) if row["sign"] > 0 else (-hi, -lo)
            t = 0.0
        elif rule == "at_least":
            a, b, t = lo, hi, -row["threshold"]
        elif rule == "above":
            a, b, t = lo, hi, row["threshold"]
        else:  # below
            a, b, t = -hi, -lo, -row["threshold"]
        direction = "reproduced" if a > t else "not reproduced" if b < t else "inconclusive"
    if row["magnitude"] in fixed:
        return direction, row["magnitude"]
    printed = row["paper_source"] == "printed"
    if rule in ("above", "below") or not printed and rule != "estimate" or not np.isfinite(pv) or \
            (rule != "at_least" and pv == 0):
        return direction, "not applicable"
    if math.isnan(est) or math.isnan(lo) or math.isnan(hi):
        return direction, "not estimable"
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return direction, "inconclusive"
    se = (hi - lo) / (2 * Z)
    se_p = se * math.sqrt(row["n"] / row["n_paper"])
    if abs(est - pv) > Z * math.sqrt(se ** 2 + se_p ** 2):
        return direction, "not reproduced"
    half = (hi - lo) / 2
    if rule == "at_least":
        ok = half <= claims.SETTINGS.posp_margin
    else:
        ok = (lo > 0 if pv > 0 else hi < 0) and half <= abs(pv) / 2
    return direction, "reproduced" if ok else "inconclusive"
