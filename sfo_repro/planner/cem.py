"""Cross-entropy refinement with a small Gaussian-mixture EM (Dex-Net 4.0's
cross-entropy policy, re-implemented from its public description).

The loop is: draw seed samples, score them, keep the top ``elite_fraction``,
fit a ``n_components`` Gaussian mixture to the elites, draw
``n_gmm_samples`` new samples from it, score them, and repeat ``n_iterations``
times. Every sample ever scored is returned, so the caller ranks the whole
history (the best seed is never lost to an unlucky refit).

Everything random goes through the ``rng`` argument, in this order:
``rng.choice(n, size=K, replace=False)`` per fit, ``rng.choice(K, size=n,
p=weights)`` then ``rng.standard_normal((n, D))`` per sampling round.

The results are bit-identical to the plain numpy loop this module used to be
(kept as the specification in tests/reference_cem.py). Compiled kernels
(:mod:`sfo_repro.jit`) fuse its elementwise arithmetic and reductions,
repeating numpy's operation order: sums over a contiguous axis in numpy's
pairwise order (:func:`sfo_repro.jit.pairwise_sum`), sums over
the leading axis in row order, ``einsum``'s two-accumulator order for the
draws' affine map. What numba cannot reproduce bit for bit stays numpy,
called on arrays of the same values and memory layout as in the
specification: ``exp``/``log`` (numpy's SIMD versions differ from libm's in
the last bit; one ``np.log`` call per EM step takes the log-likelihood's
totals, the log-determinants and the log-weights together, an element's
logarithm not depending on its neighbours), the matrix products (OpenBLAS),
``np.linalg.inv``/``slogdet``/``cholesky`` (LAPACK), and the initial mean
and spread (once per fit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from sfo_repro.jit import kernel, pairwise_sum


@dataclass(frozen=True)
class CemSettings:
    """Constants of the cross-entropy loop.

    n_seed_samples : samples in the initial, uniform round (Dex-Net's
        policies use 200-250).
    n_gmm_samples : samples drawn from the mixture per refinement round.
    n_iterations : refinement rounds (Dex-Net: 3).
    elite_fraction : top fraction of a round kept to refit the mixture
        (Dex-Net: 0.25).
    n_components : mixture components K (upper bound; fewer when there are
        fewer elites than components).
    em_iterations : EM steps per fit (the elites are few, EM converges fast).
    em_tolerance : stop EM when the mean log-likelihood changes by less.
    """

    n_seed_samples: int = 250
    n_gmm_samples: int = 100
    n_iterations: int = 3
    elite_fraction: float = 0.25
    n_components: int = 3
    em_iterations: int = 10
    em_tolerance: float = 1e-4


@dataclass(frozen=True)
class Mixture:
    """A Gaussian mixture. weights : (K,); means : (K, D); covariances :
    (K, D, D)."""

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray


_LOG_2PI = np.log(2 * np.pi)  # np.float64, as in the specification


# --- kernels ------------------------------------------------------------------------------------
# The parts of one EM step between its numpy calls (exp, log, matrix products, LAPACK), and the
# draws' affine map, compiled (sfo_repro.jit). Each repeats the numpy expression of
# tests/reference_cem.py named in its docstring, operation for operation. Buffers: ``diff`` (K,
# n, D) point-to-mean differences; ``z`` (K, n) shifted log densities, then (after np.exp)
# responsibilities; ``top`` (n,) their column maxima; ``logs_in`` (n + 2K,) the arguments of
# the step's np.log: the previous step's column totals, then the determinants (D = 2), then the
# weights.


@kernel
def _start(x, means, spread, floor, diff, covs, logs_in):
    """The EM's start: ``covs[k] = spread + diag(floor)``, ``diff = x[None] -
    means[:, None]``, the determinants (D = 2) and weights ``1 / K`` into
    ``logs_in``."""
    n, D = x.shape
    K = means.shape[0]
    for k in range(K):
        for a in range(D):
            for b in range(D):
                covs[k, a, b] = spread[a, b] + (floor[a] if a == b else 0.0)
        for i in range(n):
            for a in range(D):
                diff[k, i, a] = x[i, a] - means[k, a]
        if D == 2:
            logs_in[n + k] = covs[k, 0, 0] * covs[k, 1, 1] - covs[k, 0, 1] * covs[k, 0, 1]
        logs_in[n + K + k] = 1.0 / K


@kernel
def _expect(diff, covs, quad, logs, logdet, z, top, shift):
    """The E-step up to its exp: ``z = logp - logp.max(axis=0)`` and ``top =
    logp.max(axis=0)`` for ``logp = _log_gauss(...) + log(weights)[:,
    None]``. D = 2: the closed-form
    Mahalanobis term from ``covs`` and the log determinants ``logs[n:n +
    K]``; other D: ``(quad * diff).sum(axis=2)`` with ``quad = diff @
    inv(covs)`` and ``logdet`` from ``slogdet``. Log weights
    ``logs[n + K:]``. ``shift`` False: ``z = logp``, ``top`` untouched."""
    K, n, D = diff.shape
    c = D * _LOG_2PI
    for k in range(K):
        lw = logs[n + K + k]
        if D == 2:
            a = covs[k, 0, 0]
            b = covs[k, 0, 1]
            d = covs[k, 1, 1]
            det = a * d - b * b
            b2 = 2.0 * b
            const = logs[n + k] + c
            for i in range(n):
                u = diff[k, i, 0]
                v = diff[k, i, 1]
                maha = (d * (u * u) - b2 * (u * v) + a * (v * v)) / det
                z[k, i] = -0.5 * (maha + const) + lw
        else:
            const = logdet[k] + c
            for i in range(n):
                if D < 8:  # numpy's pairwise sum is sequential below 8 terms
                    maha = 0.0
                    for a in range(D):
                        maha += quad[k, i, a] * diff[k, i, a]
                else:
                    maha = pairwise_sum(quad[k, i], diff[k, i], D)
                z[k, i] = -0.5 * (maha + const) + lw
    if not shift:
        return
    for i in range(n):
        t = z[0, i]
        for k in range(1, K):
            v = z[k, i]
            if v > t or v != v:
                t = v
        top[i] = t
        for k in range(K):
            z[k, i] = z[k, i] - t


@kernel
def _loglik(top, logs, ones):
    """The mean log-likelihood ``(top + log(total)).sum() / n`` of the E-step
    that left ``top`` and the column totals (their logs ``logs[:n]``)."""
    n = top.shape[0]
    s = np.empty(n)
    for i in range(n):
        s[i] = top[i] + logs[i]
    return pairwise_sum(s, ones, n) / n


@kernel
def _responsibilities(p, logs_in, nk, ones):
    """After ``p = exp(z)``: ``total = p.sum(axis=0)`` into ``logs_in[:n]``,
    ``resp = p / total`` in place, ``nk = resp.sum(axis=1) + 1e-12`` and the
    weights ``nk / n`` into ``logs_in[n + K:]``."""
    K, n = p.shape
    for i in range(n):
        t = p[0, i]
        for k in range(1, K):
            t = t + p[k, i]
        logs_in[i] = t
        for k in range(K):
            p[k, i] = p[k, i] / t
    for k in range(K):
        nk[k] = (0.0 + pairwise_sum(p[k], ones, n)) + 1e-12
        logs_in[n + K + k] = nk[k] / n


@kernel
def _centre(x, rx, nk, resp, means, diff, weighted):
    """After ``rx = resp @ x``: ``means = rx / nk[:, None]``, ``diff = x[None]
    - means[:, None]``, and ``weighted`` (K, n, D), whose transpose(0, 2, 1)
    is ``diff.transpose(0, 2, 1) * resp[:, None, :]`` in numpy's memory
    layout for that product."""
    K, n, D = diff.shape
    for k in range(K):
        for a in range(D):
            means[k, a] = rx[k, a] / nk[k]
        for i in range(n):
            r = resp[k, i]
            for a in range(D):
                d = x[i, a] - means[k, a]
                diff[k, i, a] = d
                weighted[k, i, a] = d * r


@kernel
def _covariances(s, nk, floor, covs, logs_in):
    """After ``s = weighted.transpose(0, 2, 1) @ diff``: ``covs = s / nk[:,
    None, None] + diag(floor)`` and the determinants (D = 2) into
    ``logs_in[n:n + K]``."""
    K, D, _ = s.shape
    n = logs_in.shape[0] - 2 * K
    for k in range(K):
        for a in range(D):
            for b in range(D):
                covs[k, a, b] = s[k, a, b] / nk[k] + (floor[a] if a == b else 0.0)
        if D == 2:
            logs_in[n + k] = covs[k, 0, 0] * covs[k, 1, 1] - covs[k, 0, 1] * covs[k, 0, 1]


@kernel
def _draw(means, chol, comp, z):
    """``means[comp] + np.einsum("nij,nj->ni", chol[comp], z)`` in einsum's
    order for D <= 7: the even-indexed products summed in order, the odd ones
    likewise, then the two sums added (to the zero output)."""
    n, D = z.shape
    out = np.empty((n, D))
    for i in range(n):
        c = comp[i]
        for a in range(D):
            even = 0.0
            odd = 0.0
            for b in range(0, D, 2):
                even += chol[c, a, b] * z[i, b]
            for b in range(1, D, 2):
                odd += chol[c, a, b] * z[i, b]
            out[i, a] = means[c, a] + (0.0 + (even + odd))
    return out


@kernel
def _elites(x, q, n_elite):
    """The (m, D) rows of ``x`` with the ``n_elite`` highest qualities ``q >
    0``, best first, ties in row order (a stable sort of ``-q`` over the
    valid rows, here a bottom-up merge sort); m = min(n_elite, valid rows),
    0 when none is valid."""
    n = q.shape[0]
    src = np.empty(n, np.int64)
    dst = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        if q[i] > 0:
            src[m] = i
            m += 1
    width = 1
    while width < m:
        for lo in range(0, m, 2 * width):
            mid = min(lo + width, m)
            hi = min(lo + 2 * width, m)
            i, j = lo, mid
            for k in range(lo, hi):
                if j < hi and (i == mid or q[src[j]] > q[src[i]]):
                    dst[k] = src[j]
                    j += 1
                else:
                    dst[k] = src[i]
                    i += 1
        src, dst = dst, src
        width *= 2
    m = min(n_elite, m)
    out = np.empty((m, x.shape[1]))
    for r in range(m):
        out[r] = x[src[r]]
    return out



def _log_gauss(x: np.ndarray, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """(K, n) log densities of (n, D) points under K Gaussians (means (K, D),
    covariances (K, D, D)), the E-step's (:func:`_expect`): the bits of the
    specification's ``_log_gauss``."""
    x = np.asarray(x, np.float64)
    means = np.asarray(means, np.float64)
    covs = np.ascontiguousarray(covs, np.float64)
    n, D = x.shape
    K = len(means)
    diff = x[None, :, :] - means[:, None, :]
    logs = np.zeros(n + 2 * K)  # log weights 0
    quad, logdet = np.empty((1, 1, 1)), np.empty(0)
    if D == 2:
        logs[n:n + K] = np.log(covs[:, 0, 0] * covs[:, 1, 1] - covs[:, 0, 1] * covs[:, 0, 1])
    else:
        quad = diff @ np.linalg.inv(covs)
        logdet = np.linalg.slogdet(covs)[1]
    out = np.empty((K, n))
    _expect(diff, covs, quad, logs, logdet, out, np.empty(n), False)
    return out


# --- the mixture ------------------------------------------------------------------------------


def fit_mixture(x: np.ndarray, n_components: int, covariance_floor: np.ndarray, rng: np.random.Generator,
                settings: CemSettings = CemSettings()) -> Mixture:
    """Fit a Gaussian mixture to points by EM.

    x : (n, D) float64 points, n >= 1.
    n_components : K; reduced to ``n`` when there are fewer points.
    covariance_floor : (D,) float64 variances added to every component's
        diagonal, so that a component fitted to one or two points stays a
        usable search distribution (units of ``x`` squared).
    rng : initialises the means (K distinct points drawn without
        replacement, ``rng.choice(n, size=K, replace=False)``: its only use).

    EM: means start at the drawn points, every covariance at the points'
    (biased) covariance plus the floor, weights uniform; each step computes
    the responsibilities (E), then weights, means and floored covariances
    (M); the loop stops after ``settings.em_iterations`` steps or when the
    mean log-likelihood of the E-step changed by less than
    ``settings.em_tolerance`` (that step's M-step is kept). Bit-identical
    to tests/reference_cem.py (see the module docstring); a step is four
    kernels around numpy's log, exp and two matrix products (D = 2; other D
    add ``inv``, ``slogdet`` and a third product).
    """
    return _fit(x, n_components, covariance_floor, rng, settings)[0]


def _fit(x, n_components, covariance_floor, rng, settings):
    """:func:`fit_mixture` and the number of EM steps it ran (E-steps)."""
    x = np.asarray(x, np.float64)
    n, D = x.shape
    K = max(1, min(int(n_components), n))
    floor = np.asarray(covariance_floor, np.float64).reshape(D)
    means = x[rng.choice(n, size=K, replace=False)]
    if n > 1:  # the specification's numpy, verbatim
        centred = x - x.mean(axis=0)
        spread = centred.T @ centred / n
    else:
        spread = np.zeros((D, D))
    diff = np.empty((K, n, D))
    covs = np.empty((K, D, D))
    logs_in = np.ones(n + 2 * K)  # column totals | determinants (D = 2) | weights
    _start(x, means, spread, floor, diff, covs, logs_in)
    z = np.empty((K, n))
    top = np.zeros(n)
    nk = np.empty(K)
    weighted = np.empty((K, n, D))
    ones = np.ones(max(n, D))
    quad = np.empty((1, 1, 1))
    logdet = np.empty(0)
    logs = np.empty(n + 2 * K)
    rx = np.empty((K, D))
    s = np.empty((K, D, D))
    weighted_t = weighted.transpose(0, 2, 1)
    previous = -np.inf
    steps = 0
    for step in range(settings.em_iterations):
        np.log(logs_in, out=logs)
        if step:
            ll = _loglik(top, logs, ones)
            if abs(ll - previous) < settings.em_tolerance:
                break
            previous = ll
        if D != 2:
            quad = diff @ np.linalg.inv(covs)
            logdet = np.linalg.slogdet(covs)[1]
        _expect(diff, covs, quad, logs, logdet, z, top, True)
        steps += 1
        np.exp(z, out=z)
        _responsibilities(z, logs_in, nk, ones)
        _centre(x, np.matmul(z, x, out=rx), nk, z, means, diff, weighted)
        _covariances(np.matmul(weighted_t, diff, out=s), nk, floor, covs, logs_in)
    weights = logs_in[n + K:].copy()
    return Mixture(weights / weights.sum(), means, covs), steps


def sample_mixture(mixture: Mixture, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, D) float64 draws from the mixture: components by
    ``rng.choice(K, size=n, p=weights)``, then ``rng.standard_normal((n,
    D))`` mapped through each component's mean and lower Cholesky factor
    (``np.linalg.cholesky``, which raises ``np.linalg.LinAlgError`` if a
    covariance is not positive definite; the map :func:`_draw` for D <= 4,
    numpy's ``einsum`` above)."""
    K, D = mixture.means.shape
    comp = rng.choice(K, size=n, p=mixture.weights)
    z = rng.standard_normal((n, D))
    chol = np.linalg.cholesky(mixture.covariances)
    if D > 4:
        return mixture.means[comp] + np.einsum("nij,nj->ni", chol[comp], z)
    return _draw(np.asarray(mixture.means, np.float64), chol, comp, z)


def cross_entropy(seeds: np.ndarray, score: Callable[[np.ndarray], np.ndarray], covariance_floor: np.ndarray,
                  rng: np.random.Generator, settings: CemSettings = CemSettings()) -> tuple[np.ndarray, np.ndarray]:
    """Run the cross-entropy loop.

    seeds : (n0, D) float64 initial samples (already drawn by the caller).
    score : maps (n, D) samples to (n,) qualities; a quality <= 0 marks an
        invalid sample, which is never an elite.
    covariance_floor : (D,) variance floor of every mixture component.

    Returns ``(samples, qualities)``: (N, D) and (N,), every sample scored,
    in the order they were drawn (seeds first).
    """
    samples = [np.asarray(seeds, np.float64)]
    qualities = [np.asarray(score(samples[0]), np.float64)]
    for _ in range(settings.n_iterations):
        q = qualities[-1]
        elites = _elites(samples[-1], q, max(1, math.ceil(settings.elite_fraction * len(q))))
        if len(elites) == 0:
            break
        mixture = fit_mixture(elites, settings.n_components, covariance_floor, rng, settings)
        new = sample_mixture(mixture, settings.n_gmm_samples, rng)
        samples.append(new)
        qualities.append(np.asarray(score(new), np.float64))
    return np.concatenate(samples), np.concatenate(qualities)
