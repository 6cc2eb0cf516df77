"""Uncertainty for the paper's comparisons: percentile-bootstrap intervals,
permutation tests, Holm's correction and heap counts for a target power.

The resampling unit is the trial (one heap), as produced by
:func:`sfo_repro.metrics.per_trial_table`. Two designs:

- **paired** (simulation): every policy of an environment runs on the same
  heaps (trial ``i`` of every policy is built from the same seed), so trials
  are matched by ``(env, trial)`` and one resample draws heap indices once,
  used for both policies;
- **independent** (physical logs): each policy had its own heaps, so each
  policy's trials are resampled separately.

Statistics are on means of per-trial values: ``difference`` = mean(other) -
mean(baseline), ``ratio`` = mean(other) / mean(baseline) (ratio of means; the
paper's "+107 %" is 168.3 / 81.4 = 2.07, i.e. ratio - 1).

SFR per trial (M / r) is undefined when r = 0, and the policy's SFR is the
mean over its trials with r > 0. Choice (pinned by the tests): a resample or
a permutation keeps whole heaps, and each side's SFR is the mean over *its*
heaps with r > 0 among those drawn. A heap where one policy picked nothing
thus still contributes the other policy's value, and the point estimate is
exactly the difference of the two reported SFRs.

**Valid resamples** (pinned by the tests). A resample's statistic can be
undefined (NaN: a side drew no heap with a defined value) or infinite (a
ratio whose baseline mean is 0, e.g. MPPH when most Markov heaps pick
nothing). Every interval reports the share of resamples whose statistic is
finite (``n_valid / n_resamples``). When that share is at least
:attr:`StatsSettings.min_valid_share` (99 %) the percentiles of the finite
values are the interval, as before. Below it, dropping the rest would hide
where the mass is, so instead:

- if at least that share is *defined* (finite or +-inf), the percentiles are
  taken over the defined values with the infinities in their place (numpy's
  ``inverted_cdf``, no interpolation): a bound that lands on an infinity is
  ``inf`` / ``-inf`` and the interval is **unbounded** on that side;
- otherwise the interval is **not estimable** (NaN, NaN).

Permutation p-values count only permutations whose statistic is finite, in
the numerator and the denominator; below the same share the p-value is NaN.

Everything is vectorised: a chunk of resamples is an index matrix
``(chunk, n)``; sums over it are row sums, so 10,000 resamples of 8,400
heaps take about a second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from sfo_repro.errors import UserInputError
from sfo_repro.rng import as_generator


@dataclass(frozen=True)
class StatsSettings:
    """Defaults of the resampling procedures.

    n_resamples : bootstrap resamples (10,000 keeps the Monte-Carlo error of
        a 95 % bound near 1 % of the interval's width).
    n_permutations : permutations per test (smallest attainable p ~ 1e-4).
    level : two-sided confidence level of the intervals.
    chunk_cells : index-matrix cells per chunk; bounds memory (about 8 bytes
        per cell, twice) whatever the number of heaps.
    tie_rtol : relative tolerance when counting permuted statistics "as
        extreme" as the observed one (equal values from discrete data must
        count despite rounding).
    min_valid_share : share of resamples (or permutations) with a finite
        statistic below which an interval is called unbounded or not
        estimable and a p-value NaN (module docstring). At 99 % the set-aside
        resamples (at most 1 %) are fewer than half of either 2.5 % tail:
        even if all of them belonged to one tail, the printed 95 % interval
        would be at worst a 93-97 % interval of all resamples. At 35 % set
        aside (the physical MPPH ratio with mostly-zero Markov heaps) a
        "95 %" interval of the finite values says nothing about the rest.
    """

    n_resamples: int = 10_000
    n_permutations: int = 10_000
    level: float = 0.95
    chunk_cells: int = 2_000_000
    tie_rtol: float = 1e-9
    min_valid_share: float = 0.99


SETTINGS = StatsSettings()
STATISTICS = ("mean", "difference", "ratio")


@dataclass(frozen=True)
class BootstrapResult:
    """A percentile-bootstrap interval.

    statistic : ``"mean"``, ``"difference"`` (other - baseline) or ``"ratio"``
        (other / baseline).
    estimate : the statistic on the data.
    low, high : the interval's bounds (percentiles (1 -+ level) / 2 of the
        resampled statistic, numpy's linear interpolation).
    method : e.g. ``"percentile bootstrap, paired by heap"``.
    n_resamples : resamples drawn; n_valid : those in which the statistic was
        defined (the percentiles use these).
    n_pairs : matched heaps (paired); n_a, n_b : trials of baseline / other
        (for a single mean, n_a).
    """

    statistic: str
    estimate: float
    low: float
    high: float
    level: float
    method: str
    n_resamples: int
    n_valid: int
    n_pairs: int | None = None
    n_a: int | None = None
    n_b: int | None = None

    @property
    def valid_share(self) -> float:
        """Share of resamples with a finite statistic, in [0, 1]."""
        return self.n_valid / self.n_resamples if self.n_resamples else float("nan")

    @property
    def status(self) -> str:
        """``"finite"``, ``"unbounded"`` or ``"not estimable"`` (:func:`interval_status`)."""
        return interval_status(self.low, self.high)


def interval_status(low: float, high: float) -> str:
    """``"not estimable"`` if a bound is NaN, ``"unbounded"`` if one is
    infinite, else ``"finite"``."""
    if math.isnan(low) or math.isnan(high):
        return "not estimable"
    if math.isinf(low) or math.isinf(high):
        return "unbounded"
    return "finite"


@dataclass(frozen=True)
class PermutationResult:
    """A two-sided permutation test of ``mean(other) - mean(baseline) = 0``.

    p_value : (1 + #{|T*| >= |T|}) / (1 + n_valid) over the permutations
        whose statistic T* is finite; NaN when n_valid / n_permutations is
        below :attr:`StatsSettings.min_valid_share`.
    method : ``"permutation, paired sign flips"`` or ``"permutation, label shuffles"``.
    n_valid : permutations with a finite statistic.
    """

    estimate: float
    p_value: float
    method: str
    n_permutations: int
    n_valid: int = 0
    n_pairs: int | None = None
    n_a: int | None = None
    n_b: int | None = None


# ---------------------------------------------------------------------------
# core


def _clean(values) -> tuple[np.ndarray, np.ndarray]:
    """(values with NaN -> 0, defined mask) as float64 arrays of shape (n,)."""
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    ok = np.isfinite(x)
    return np.where(ok, x, 0.0), ok.astype(np.float64)


def _mean(x0: np.ndarray, ok: np.ndarray) -> float:
    k = ok.sum()
    return float(x0.sum() / k) if k > 0 else float("nan")


def _combine(ma, mb, statistic: str):
    with np.errstate(divide="ignore", invalid="ignore"):
        if statistic == "difference":
            return mb - ma
        if statistic == "ratio":
            # np.divide: a zero baseline gives +-inf or NaN (not finite: counted against the valid
            # share), for Python floats (the point estimate) as for arrays (the resamples)
            return np.divide(mb, ma)
    raise ValueError(f"unknown statistic {statistic!r}")


def resample_chunks(total: int, n: int):
    """Split ``total`` resamples of ``n`` cells each into chunks that keep an
    index matrix under ``SETTINGS.chunk_cells`` cells (bounded memory)."""
    per = max(1, SETTINGS.chunk_cells // max(n, 1))
    for start in range(0, total, per):
        yield min(per, total - start)


def _resampled_means(x0, ok, rng, n_resamples, idx_source=None):
    """(n_resamples,) masked means of bootstrap resamples of one sample."""
    n = len(x0)
    out = np.empty(n_resamples)
    pos = 0
    for size in resample_chunks(n_resamples, n):
        idx = rng.integers(0, n, size=(size, n))
        with np.errstate(invalid="ignore", divide="ignore"):
            out[pos:pos + size] = x0[idx].sum(axis=1) / ok[idx].sum(axis=1)
        pos += size
    return out


def _paired_resampled_means(a0, oka, b0, okb, rng, n_resamples):
    """Both sides' masked means over the same resampled heap indices."""
    n = len(a0)
    ma, mb = np.empty(n_resamples), np.empty(n_resamples)
    pos = 0
    for size in resample_chunks(n_resamples, n):
        idx = rng.integers(0, n, size=(size, n))
        with np.errstate(invalid="ignore", divide="ignore"):
            ma[pos:pos + size] = a0[idx].sum(axis=1) / oka[idx].sum(axis=1)
            mb[pos:pos + size] = b0[idx].sum(axis=1) / okb[idx].sum(axis=1)
        pos += size
    return ma, mb


def percentile_interval(stats: np.ndarray, level: float,
                        min_valid_share: float | None = None) -> tuple[float, float, int]:
    """(low, high, n_valid): the central ``level`` percentile interval of the
    resampled statistics, ``n_valid`` the number of finite ones.

    At least ``min_valid_share`` (default :attr:`StatsSettings.min_valid_share`)
    finite: percentiles of the finite values. Else, at least that share
    defined (not NaN): percentiles over the defined values, infinities in
    place, without interpolation (a bound may be +-inf: unbounded). Else
    (NaN, NaN): not estimable. See the module docstring.
    """
    share = SETTINGS.min_valid_share if min_valid_share is None else min_valid_share
    stats = np.asarray(stats, dtype=np.float64).reshape(-1)
    n = len(stats)
    finite = np.isfinite(stats)
    n_valid = int(finite.sum())
    tail = 100.0 * (1.0 - level) / 2.0
    if n and n_valid >= share * n:
        low, high = np.percentile(stats[finite], [tail, 100.0 - tail])
        return float(low), float(high), n_valid
    defined = stats[~np.isnan(stats)]
    if n and len(defined) >= share * n:
        low, high = np.percentile(defined, [tail, 100.0 - tail], method="inverted_cdf")
        return float(low), float(high), n_valid
    return float("nan"), float("nan"), n_valid


def _check(n_resamples: int, level: float) -> None:
    if n_resamples < 1:
        raise UserInputError(f"n_resamples must be >= 1, got {n_resamples}")
    if not 0 < level < 1:
        raise UserInputError(f"level must be in (0, 1), got {level}")


# ---------------------------------------------------------------------------
# bootstrap


def bootstrap_mean(values, rng: np.random.Generator, *, n_resamples: int = SETTINGS.n_resamples,
                   level: float = SETTINGS.level) -> BootstrapResult:
    """Percentile-bootstrap interval of one policy's metric, the mean of its
    per-trial values.

    values : (n,) float, one value per trial; NaN marks a trial where the
        metric is undefined (SFR at r = 0): it is resampled like any heap but
        left out of that resample's mean.
    """
    _check(n_resamples, level)
    rng = as_generator(rng)
    x0, ok = _clean(values)
    if len(x0) == 0:
        raise UserInputError("no trials to bootstrap")
    stats = _resampled_means(x0, ok, rng, n_resamples)
    low, high, n_valid = percentile_interval(stats, level)
    return BootstrapResult("mean", _mean(x0, ok), low, high, level, "percentile bootstrap over trials",
                           n_resamples, n_valid, n_a=len(x0))


def bootstrap_ratio_of_sums(num, den, rng: np.random.Generator, *, n_resamples: int = SETTINGS.n_resamples,
                            level: float = SETTINGS.level, with_share: bool = False) -> tuple[float, ...]:
    """(estimate, low, high) of sum(num) / sum(den), percentile bootstrap over
    trials (element i of ``num`` and ``den`` is trial i; both (n,) float).
    Reliability is num = successes, den = attempts per trial. ``with_share``
    appends the share of resamples with a finite ratio (a resample of only
    zero-attempt trials has none)."""
    _check(n_resamples, level)
    rng = as_generator(rng)
    num = np.asarray(num, dtype=np.float64)
    den = np.asarray(den, dtype=np.float64)
    if len(num) == 0 or len(den) != len(num):
        raise UserInputError("ratio of sums needs equal-length, non-empty samples")
    est = float(num.sum() / den.sum()) if den.sum() > 0 else float("nan")
    low, high, n_valid = percentile_interval(_resampled_means(num, den, rng, n_resamples), level)
    return (est, low, high, n_valid / n_resamples) if with_share else (est, low, high)


def bootstrap_compare(baseline, other, rng: np.random.Generator, *, paired: bool, statistic: str = "difference",
                      n_resamples: int = SETTINGS.n_resamples, level: float = SETTINGS.level) -> BootstrapResult:
    """Percentile-bootstrap interval of ``difference`` (mean(other) -
    mean(baseline)) or ``ratio`` (mean(other) / mean(baseline)).

    baseline, other : (n_a,), (n_b,) float per-trial values (NaN = undefined,
        see the module docstring). Paired: n_a == n_b and element i of both
        is the same heap; one index matrix resamples both. Independent: each
        is resampled on its own.
    """
    _check(n_resamples, level)
    rng = as_generator(rng)
    a0, oka = _clean(baseline)
    b0, okb = _clean(other)
    if len(a0) == 0 or len(b0) == 0:
        raise UserInputError("both samples need at least one trial")
    estimate = float(_combine(_mean(a0, oka), _mean(b0, okb), statistic))
    if paired:
        if len(a0) != len(b0):
            raise UserInputError(f"paired samples differ in length ({len(a0)} vs {len(b0)})")
        ma, mb = _paired_resampled_means(a0, oka, b0, okb, rng, n_resamples)
        method, sizes = "percentile bootstrap, paired by heap", {"n_pairs": len(a0)}
    else:
        ma = _resampled_means(a0, oka, rng, n_resamples)
        mb = _resampled_means(b0, okb, rng, n_resamples)
        method, sizes = "percentile bootstrap, independent samples", {"n_a": len(a0), "n_b": len(b0)}
    low, high, n_valid = percentile_interval(_combine(ma, mb, statistic), level)
    return BootstrapResult(statistic, estimate, low, high, level, method, n_resamples, n_valid, **sizes)


# ---------------------------------------------------------------------------
# permutation test


def permutation_test(baseline, other, rng: np.random.Generator, *, paired: bool,
                     n_permutations: int = SETTINGS.n_permutations) -> PermutationResult:
    """Two-sided permutation test of the difference of means.

    Paired: each heap's two values swap labels with probability 1/2 (for
    complete pairs this is a random sign flip of the per-heap difference;
    the swap form also covers SFR's undefined values). Independent: the
    pooled trials are shuffled and split n_a / n_b. The p-value carries the
    +1 correction, so it is never 0.
    """
    if n_permutations < 1:
        raise UserInputError(f"n_permutations must be >= 1, got {n_permutations}")
    rng = as_generator(rng)
    a0, oka = _clean(baseline)
    b0, okb = _clean(other)
    observed = _mean(b0, okb) - _mean(a0, oka)
    if not math.isfinite(observed):
        return PermutationResult(float("nan"), float("nan"), "undefined", n_permutations, 0)
    stats = np.empty(n_permutations)
    pos = 0
    if paired:
        if len(a0) != len(b0):
            raise UserInputError(f"paired samples differ in length ({len(a0)} vs {len(b0)})")
        dv, dk = b0 - a0, okb - oka
        sa, ka, sb, kb = a0.sum(), oka.sum(), b0.sum(), okb.sum()
        for size in resample_chunks(n_permutations, len(a0)):
            swap = (rng.random((size, len(a0))) < 0.5).astype(np.float64)
            moved, moved_k = swap @ dv, swap @ dk
            with np.errstate(invalid="ignore", divide="ignore"):
                stats[pos:pos + size] = (sb - moved) / (kb - moved_k) - (sa + moved) / (ka + moved_k)
            pos += size
        method, sizes = "permutation, paired sign flips", {"n_pairs": len(a0)}
    else:
        v0, ok = np.concatenate([a0, b0]), np.concatenate([oka, okb])
        n_a, n = len(a0), len(a0) + len(b0)
        total, total_k = v0.sum(), ok.sum()
        for size in resample_chunks(n_permutations, n):
            perm = rng.permuted(np.broadcast_to(np.arange(n), (size, n)), axis=1)[:, :n_a]
            s_a, k_a = v0[perm].sum(axis=1), ok[perm].sum(axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                stats[pos:pos + size] = (total - s_a) / (total_k - k_a) - s_a / k_a
            pos += size
        method, sizes = "permutation, label shuffles", {"n_a": n_a, "n_b": len(b0)}
    threshold = abs(observed) * (1.0 - SETTINGS.tie_rtol)
    valid = stats[np.isfinite(stats)]
    extreme = int(np.count_nonzero(np.abs(valid) >= threshold))
    n_valid = len(valid)
    p = (1 + extreme) / (1 + n_valid) if n_valid >= SETTINGS.min_valid_share * n_permutations else float("nan")
    return PermutationResult(float(observed), float(p), method, n_permutations, n_valid, **sizes)


def holm(pvalues) -> np.ndarray:
    """Holm-adjusted p-values (``statsmodels.stats.multitest.multipletests``,
    ``method='holm'``); NaN entries stay NaN and do not count in the family."""
    from statsmodels.stats.multitest import multipletests

    p = np.asarray(pvalues, dtype=np.float64).reshape(-1)
    out = np.full(p.shape, np.nan)
    ok = np.isfinite(p)
    if ok.any():
        out[ok] = multipletests(p[ok], method="holm")[1]
    return out


# ---------------------------------------------------------------------------
# power


def effect_size(mean_a: float, mean_b: float, sd_a: float, sd_b: float) -> float:
    """Cohen's d = |mean_b - mean_a| / sqrt((sd_a^2 + sd_b^2) / 2) (the pooled
    SD of two equal-sized groups)."""
    pooled = math.sqrt((sd_a ** 2 + sd_b ** 2) / 2.0)
    if not pooled > 0:
        raise UserInputError("the standard deviations must not both be 0")
    return abs(mean_b - mean_a) / pooled


def heaps_needed(mean_a: float, mean_b: float, sd_a: float, sd_b: float, alpha: float = 0.05,
                 power: float = 0.8) -> int:
    """Heaps per policy for a two-sided two-sample t-test of MPPH to reach
    ``power`` at level ``alpha`` (statsmodels ``TTestIndPower``, equal group
    sizes, Cohen's d from :func:`effect_size`), rounded up; at least 2."""
    from statsmodels.stats.power import TTestIndPower

    d = effect_size(mean_a, mean_b, sd_a, sd_b)
    if d == 0:
        raise UserInputError("equal means: no number of heaps detects a zero difference")
    n = TTestIndPower().solve_power(effect_size=d, alpha=alpha, power=power, ratio=1.0,
                                    alternative="two-sided")
    return max(2, int(math.ceil(float(np.asarray(n).item()) - 1e-9)))


def simulated_power(mean_a: float, mean_b: float, sd_a: float, sd_b: float, n_per_policy: int,
                    rng: np.random.Generator, alpha: float = 0.05, n_simulations: int = 4000) -> float:
    """Power of the same test estimated by simulation: the fraction of
    ``n_simulations`` experiments (normal draws with the given moments,
    ``n_per_policy`` per side) whose Student t-test has p < alpha."""
    from scipy.stats import ttest_ind

    rng = as_generator(rng)
    a = rng.normal(mean_a, sd_a, size=(n_simulations, n_per_policy))
    b = rng.normal(mean_b, sd_b, size=(n_simulations, n_per_policy))
    p = ttest_ind(a, b, axis=1, equal_var=True).pvalue
    return float(np.mean(p < alpha))


def _stream(seed_seq: np.random.SeedSequence, n: int) -> np.random.Generator:
    """The generator of one candidate size ``n``: the same stream for the same
    n (common random numbers across the search), derived from ``seed_seq``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed_seq.entropy,
                                                                      spawn_key=(*seed_seq.spawn_key, int(n)))))


def bootstrap_power(baseline, other, n_per_policy: int, rng: np.random.Generator, *, level: float = SETTINGS.level,
                    n_experiments: int = 400, n_resamples: int = 400) -> float:
    """Power of the claims' direction verdict for an experiment of
    ``n_per_policy`` heaps per policy, by bootstrap from a pilot (no normal
    theory): each of ``n_experiments`` experiments draws ``n_per_policy``
    heaps with replacement from each pilot sample (``baseline``, ``other``:
    per-heap values, NaN = undefined and left out), and succeeds when its
    ``level`` percentile-bootstrap interval (``n_resamples`` resamples, each
    policy resampled on its own, as for physical logs) of mean(other) -
    mean(baseline) excludes 0 on the pilot's side. Returns the share of
    successes (Monte-Carlo SE sqrt(p (1 - p) / n_experiments): 0.02 at
    p = 0.8 and 400 experiments). It is the power of the verdict rule as the
    claims apply it: at a handful of heaps a percentile interval covers less
    than its 95 %, so the answer there is smaller than an exact test's."""
    rng = as_generator(rng)
    a = np.asarray(baseline, dtype=np.float64)
    b = np.asarray(other, dtype=np.float64)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if len(a) < 2 or len(b) < 2:
        raise UserInputError(f"the pilot needs >= 2 heaps with a value per policy (has {len(a)} and {len(b)})")
    sign = np.sign(b.mean() - a.mean())
    if sign == 0:
        raise UserInputError("the pilot's two policies have equal means: no number of heaps detects a zero difference")
    n = int(n_per_policy)
    q = ((1.0 - level) / 2.0, (1.0 + level) / 2.0)
    hits = 0
    chunk = max(1, 2_000_000 // max(1, n_resamples * n))
    for start in range(0, n_experiments, chunk):
        e = min(chunk, n_experiments - start)
        xa = a[rng.integers(0, len(a), size=(e, n))]
        xb = b[rng.integers(0, len(b), size=(e, n))]
        ia = rng.integers(0, n, size=(e, n_resamples, n))
        ib = rng.integers(0, n, size=(e, n_resamples, n))
        diff = (np.take_along_axis(xb[:, None, :], ib, axis=2).mean(axis=2)
                - np.take_along_axis(xa[:, None, :], ia, axis=2).mean(axis=2))
        low, high = np.quantile(diff, q, axis=1)
        hits += int(np.count_nonzero(low > 0 if sign > 0 else high < 0))
    return hits / n_experiments


def bootstrap_heaps_needed(baseline, other, rng: np.random.Generator, *, power: float = 0.8,
                           level: float = SETTINGS.level, n_experiments: int = 400, n_resamples: int = 400,
                           max_heaps: int = 5000) -> tuple[int, float, float]:
    """(n, power at n, power at n - 1): the smallest number of heaps per
    policy at which :func:`bootstrap_power` reaches ``power`` (doubling from
    2, then bisection; every candidate n uses its own fixed stream, so the
    search compares sizes on common random numbers). More than ``max_heaps``
    -> :class:`UserInputError`."""
    rng = as_generator(rng)
    seq = rng.spawn(1)[0].bit_generator.seed_seq
    cache: dict[int, float] = {}

    def pw(n):
        if n not in cache:
            cache[n] = bootstrap_power(baseline, other, n, _stream(seq, n), level=level, n_experiments=n_experiments,
                                       n_resamples=n_resamples)
        return cache[n]

    lo, hi = 1, 2
    while pw(hi) < power:
        lo, hi = hi, hi * 2
        if hi > max_heaps:
            raise UserInputError(f"the pilot's effect needs more than {max_heaps} heaps per policy for "
                                 f"{power:.0%} power")
    while hi - lo > 1:  # pw(lo) < power <= pw(hi) (lo = 1: not evaluated)
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if pw(mid) >= power else (mid, hi)
    return hi, pw(hi), (pw(hi - 1) if hi - 1 >= 2 else float("nan"))


# ---------------------------------------------------------------------------
# tables


def paired_values(per_trial: pd.DataFrame, metric: str, env: str, baseline: str,
                  policy: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(baseline values, policy values, trial indices) of one environment,
    matched by trial index. Every heap must have been run by both policies."""
    sub = per_trial[per_trial["env"] == env]
    a = sub[sub["policy"] == baseline].set_index("trial")[metric]
    b = sub[sub["policy"] == policy].set_index("trial")[metric]
    for name, s in ((baseline, a), (policy, b)):
        if s.index.has_duplicates:
            raise UserInputError(f"env '{env}', policy '{name}': a trial index occurs in several "
                                 "sources; pairing by (env, trial) needs one run per environment")
    if not a.index.equals(b.index) and set(a.index) != set(b.index):
        only_a, only_b = sorted(set(a.index) - set(b.index)), sorted(set(b.index) - set(a.index))
        raise UserInputError(f"env '{env}': heaps {only_a[:5]} ran only under '{baseline}' and "
                             f"{only_b[:5]} only under '{policy}'; a paired comparison needs the same heaps "
                             "(pass paired=False for independent samples)")
    trials = np.sort(a.index.to_numpy())
    return a.loc[trials].to_numpy(np.float64), b.loc[trials].to_numpy(np.float64), trials


def policy_intervals(per_trial: pd.DataFrame, rng: np.random.Generator, *, metrics=("mpph", "sfr", "posp"),
                     n_resamples: int = SETTINGS.n_resamples, level: float = SETTINGS.level) -> pd.DataFrame:
    """Bootstrap interval of each metric's mean per (env, policy): columns
    ``env, policy, metric, estimate, low, high, n_trials, method, n_resamples``."""
    rng = as_generator(rng)
    rows = []
    for (env, policy), g in per_trial.groupby(["env", "policy"], sort=True):
        for metric in metrics:
            values = g[metric].to_numpy(np.float64)
            if not np.isfinite(values).any():
                continue
            res = bootstrap_mean(values, rng.spawn(1)[0], n_resamples=n_resamples, level=level)
            rows.append(dict(env=env, policy=policy, metric=metric, estimate=res.estimate, low=res.low,
                             high=res.high, n_trials=len(values), method=res.method, n_resamples=n_resamples))
    return pd.DataFrame(rows)


#: Columns of :func:`comparison_table`.
COMPARISON_COLUMNS = (
    "env", "policy", "baseline", "design", "n_pairs", "n_a", "n_b",
    "mpph_baseline", "mpph_policy", "mpph_diff", "mpph_diff_low", "mpph_diff_high", "mpph_diff_valid",
    "mpph_ratio", "mpph_ratio_low", "mpph_ratio_high", "mpph_ratio_valid",
    "sfr_baseline", "sfr_policy", "sfr_diff", "sfr_diff_low", "sfr_diff_high", "sfr_diff_valid",
    "p_mpph", "p_sfr", "p_mpph_valid", "p_sfr_valid", "p_mpph_holm", "p_sfr_holm", "n_resamples",
    "n_permutations", "level",
)


def comparison_table(per_trial: pd.DataFrame, *, rng: np.random.Generator, baseline: str = "markov",
                     paired: bool = True, n_resamples: int = SETTINGS.n_resamples,
                     n_permutations: int = SETTINGS.n_permutations, level: float = SETTINGS.level) -> pd.DataFrame:
    """Every policy against ``baseline``, per environment.

    per_trial : :func:`sfo_repro.metrics.per_trial_table` output.
    paired : True for simulation (heaps matched by (env, trial)), False for
        physical logs (independent samples).

    Returns one row per (env, policy != baseline) with :data:`COMPARISON_COLUMNS`:
    MPPH difference and ratio (other / baseline) with bootstrap intervals,
    SFR difference with its interval, two-sided permutation p-values of the
    MPPH and SFR differences, and their Holm adjustment over the whole family
    (every p-value of the table, MPPH and SFR together). ``*_valid`` is the
    share of resamples (permutations, for ``p_*_valid``) whose statistic was
    finite; below :attr:`StatsSettings.min_valid_share` the interval is
    unbounded (an infinite bound) or not estimable (NaN), and the p-value NaN
    (module docstring). Each row uses its own
    child generator (``rng.spawn``), so a row's numbers do not depend on the
    other rows.
    """
    rng = as_generator(rng)
    rows = []
    for env in sorted(per_trial["env"].unique(), key=str):
        sub = per_trial[per_trial["env"] == env]
        policies = [p for p in sorted(sub["policy"].unique()) if p != baseline]
        if baseline not in set(sub["policy"]):
            if policies:
                raise UserInputError(f"env '{env}': no trials of the baseline policy '{baseline}'")
            continue
        for policy in policies:
            child = rng.spawn(1)[0]
            if paired:
                a_m, b_m, trials = paired_values(per_trial, "mpph", env, baseline, policy)
                a_s, b_s, _ = paired_values(per_trial, "sfr", env, baseline, policy)
                sizes = dict(n_pairs=len(trials), n_a=len(trials), n_b=len(trials))
            else:
                a_m = sub.loc[sub["policy"] == baseline, "mpph"].to_numpy(np.float64)
                b_m = sub.loc[sub["policy"] == policy, "mpph"].to_numpy(np.float64)
                a_s = sub.loc[sub["policy"] == baseline, "sfr"].to_numpy(np.float64)
                b_s = sub.loc[sub["policy"] == policy, "sfr"].to_numpy(np.float64)
                sizes = dict(n_pairs=None, n_a=len(a_m), n_b=len(b_m))
            kw = dict(paired=paired, n_resamples=n_resamples, level=level)
            diff = bootstrap_compare(a_m, b_m, child, statistic="difference", **kw)
            ratio = bootstrap_compare(a_m, b_m, child, statistic="ratio", **kw)
            sfr = bootstrap_compare(a_s, b_s, child, statistic="difference", **kw)
            p_m = permutation_test(a_m, b_m, child, paired=paired, n_permutations=n_permutations)
            p_s = permutation_test(a_s, b_s, child, paired=paired, n_permutations=n_permutations)
            rows.append(dict(
                env=env, policy=policy, baseline=baseline, design="paired" if paired else "independent",
                **sizes,
                mpph_baseline=_mean(*_clean(a_m)), mpph_policy=_mean(*_clean(b_m)),
                mpph_diff=diff.estimate, mpph_diff_low=diff.low, mpph_diff_high=diff.high,
                mpph_diff_valid=diff.valid_share,
                mpph_ratio=ratio.estimate, mpph_ratio_low=ratio.low, mpph_ratio_high=ratio.high,
                mpph_ratio_valid=ratio.valid_share,
                sfr_baseline=_mean(*_clean(a_s)), sfr_policy=_mean(*_clean(b_s)),
                sfr_diff=sfr.estimate, sfr_diff_low=sfr.low, sfr_diff_high=sfr.high, sfr_diff_valid=sfr.valid_share,
                p_mpph=p_m.p_value, p_sfr=p_s.p_value, p_mpph_valid=p_m.n_valid / n_permutations,
                p_sfr_valid=p_s.n_valid / n_permutations,
                n_resamples=n_resamples, n_permutations=n_permutations, level=level,
            ))
    table = pd.DataFrame(rows, columns=[c for c in COMPARISON_COLUMNS if c not in ("p_mpph_holm", "p_sfr_holm")])
    if len(table):
        adjusted = holm(np.concatenate([table["p_mpph"].to_numpy(), table["p_sfr"].to_numpy()]))
        table["p_mpph_holm"] = adjusted[:len(table)]
        table["p_sfr_holm"] = adjusted[len(table):]
    else:
        table["p_mpph_holm"] = pd.Series(dtype=float)
        table["p_sfr_holm"] = pd.Series(dtype=float)
    return table[list(COMPARISON_COLUMNS)]
