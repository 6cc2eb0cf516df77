"""Cross-entropy refinement with a small Gaussian-mixture EM (Dex-Net 4.0's
cross-entropy policy, re-implemented from its public description).

The loop is: draw seed samples, score them, keep the top ``elite_fraction``,
fit a ``n_components`` Gaussian mixture to the elites, draw
``n_gmm_samples`` new samples from it, score them, and repeat ``n_iterations``
times. Every sample ever scored is returned, so the caller ranks the whole
history (the best seed is never lost to an unlucky refit).

Everything random goes through the ``rng`` argument; with the same inputs and
generator state the result is bit-identical. The arithmetic (EM, Cholesky
factors, the draws' affine map, the elite selection) runs in compiled kernels
(:mod:`sfo_repro.jit`); the generator calls stay in Python, in this order:
``rng.choice(n, size=K, replace=False)`` per fit, ``rng.choice(K, size=n,
p=weights)`` then ``rng.standard_normal((n, D))`` per sampling round.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from sfo_repro.jit import kernel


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


_LOG_2PI = float(np.log(2 * np.pi))


# --- kernels ------------------------------------------------------------------------------------
# The EM arithmetic and the draws' affine transform, compiled (sfo_repro.jit); the random
# draws themselves stay in fit_mixture / sample_mixture, from the caller's generator.
# tests/reference_cem.py holds the numpy code these replace, as their specification.


@kernel
def _cholesky(c, L):
    """Lower Cholesky factor ``L`` (D, D) of the symmetric (D, D) ``c``,
    from its lower triangle, in LAPACK ``potf2`` order (dot product, then
    subtract; column scaled by ``1 / L[j, j]``). Returns False, with ``L``
    partly written, when ``c`` is not positive definite."""
    D = c.shape[0]
    for j in range(D):
        s = 0.0
        for m in range(j):
            s += L[j, m] * L[j, m]
        ljj = c[j, j] - s
        if not ljj > 0.0:
            return False
        ljj = np.sqrt(ljj)
        L[j, j] = ljj
        r = 1.0 / ljj
        for i in range(j + 1, D):
            s = 0.0
            for m in range(j):
                s += L[i, m] * L[j, m]
            L[i, j] = (c[i, j] - s) * r
        for i in range(j):
            L[i, j] = 0.0
    return True


@kernel
def _log_density(x, means, covs, out):
    """``out[k, i]`` = log N(x[i]; means[k], covs[k]) for (n, D) ``x``, (K, D)
    ``means``, (K, D, D) ``covs`` into (K, n) ``out``.

    D = 2 in closed form: Mahalanobis term ``(d u^2 - 2 b u v + a v^2) /
    (a d - b^2)`` for the covariance ``[[a, b], [b, d]]``, ``b`` its upper
    element. Other D: Cholesky factor L (lower triangle), ``maha = |L^-1
    (x - mean)|^2`` by forward substitution, log-determinant ``2 sum log
    L_jj``. The covariances must be positive definite (a positive floor
    makes them so); a component that is not gets NaN rows for D != 2.
    """
    n, D = x.shape
    K = means.shape[0]
    if D == 2:
        for k in range(K):
            a = covs[k, 0, 0]
            b = covs[k, 0, 1]
            d = covs[k, 1, 1]
            det = a * d - b * b
            const = np.log(det) + 2 * _LOG_2PI
            m0 = means[k, 0]
            m1 = means[k, 1]
            for i in range(n):
                u = x[i, 0] - m0
                v = x[i, 1] - m1
                maha = (d * (u * u) - 2.0 * b * (u * v) + a * (v * v)) / det
                out[k, i] = -0.5 * (maha + const)
        return
    L = np.empty((D, D))
    y = np.empty(D)
    for k in range(K):
        if not _cholesky(covs[k], L):
            out[k, :] = np.nan
            continue
        logdet = 0.0
        for j in range(D):
            logdet += np.log(L[j, j])
        const = 2.0 * logdet + D * _LOG_2PI
        for i in range(n):
            maha = 0.0
            for a in range(D):
                s = x[i, a] - means[k, a]
                for b in range(a):
                    s -= L[a, b] * y[b]
                y[a] = s / L[a, a]
                maha += y[a] * y[a]
            out[k, i] = -0.5 * (maha + const)


@kernel
def _em(x, start, floor, max_steps, tolerance):
    """EM of a K-component mixture on (n, D) points ``x``, K = len(start).

    Initial means ``x[start]``, covariances the points' biased covariance
    plus ``diag(floor)``, weights 1 / K. A step: E (log densities plus log
    weights, responsibilities by log-sum-exp over components), M (``nk =
    sum_i r_ki + 1e-12``, weights ``nk / n``, means ``sum_i r_ki x_i / nk``,
    covariances ``sum_i r_ki d_i d_i^T / nk + diag(floor)`` with ``d_i``
    from the new means), then stop when the E-step's mean log-likelihood
    moved by less than ``tolerance`` (the M-step of that step is kept), or
    after ``max_steps``. Returns ``(weights / sum(weights), means, covs,
    steps run)``.
    """
    n, D = x.shape
    K = start.shape[0]
    means = np.empty((K, D))
    for k in range(K):
        for a in range(D):
            means[k, a] = x[start[k], a]
    spread = np.zeros((D, D))
    if n > 1:
        centre = np.zeros(D)
        for i in range(n):
            for a in range(D):
                centre[a] += x[i, a]
        for a in range(D):
            centre[a] /= n
        for i in range(n):
            for a in range(D):
                for b in range(D):
                    spread[a, b] += (x[i, a] - centre[a]) * (x[i, b] - centre[b])
        for a in range(D):
            for b in range(D):
                spread[a, b] /= n
    covs = np.empty((K, D, D))
    for k in range(K):
        for a in range(D):
            for b in range(D):
                covs[k, a, b] = spread[a, b] + (floor[a] if a == b else 0.0)
    weights = np.full(K, 1.0 / K)
    resp = np.empty((K, n))  # log densities, then responsibilities
    acc = np.empty((D, D))
    previous = -np.inf
    steps = 0
    for _ in range(max_steps):
        steps += 1
        _log_density(x, means, covs, resp)
        for k in range(K):
            lw = np.log(weights[k])
            for i in range(n):
                resp[k, i] += lw
        ll = 0.0
        for i in range(n):
            t = resp[0, i]
            for k in range(1, K):
                if resp[k, i] > t:
                    t = resp[k, i]
            total = 0.0
            for k in range(K):
                p = np.exp(resp[k, i] - t)
                resp[k, i] = p
                total += p
            for k in range(K):
                resp[k, i] /= total
            ll += t + np.log(total)
        ll /= n
        for k in range(K):
            nk = 0.0
            for i in range(n):
                nk += resp[k, i]
            nk += 1e-12
            weights[k] = nk / n
            for a in range(D):
                s = 0.0
                for i in range(n):
                    s += resp[k, i] * x[i, a]
                means[k, a] = s / nk
            acc[:, :] = 0.0
            for i in range(n):
                r = resp[k, i]
                for a in range(D):
                    w = (x[i, a] - means[k, a]) * r
                    for b in range(a, D):
                        acc[a, b] += w * (x[i, b] - means[k, b])
            for a in range(D):
                for b in range(a, D):
                    c = acc[a, b] / nk + (floor[a] if a == b else 0.0)
                    covs[k, a, b] = c
                    covs[k, b, a] = c
        if abs(ll - previous) < tolerance:
            break
        previous = ll
    total = 0.0
    for k in range(K):
        total += weights[k]
    for k in range(K):
        weights[k] /= total
    return weights, means, covs, steps


@kernel
def _draw(means, covs, comp, z, out):
    """``out[i] = means[comp[i]] + L[comp[i]] @ z[i]`` with L the lower
    Cholesky factor of each (D, D) covariance. Returns the first component
    that is not positive definite (``out`` unwritten), else -1."""
    K, D = means.shape
    L = np.empty((K, D, D))
    for k in range(K):
        if not _cholesky(covs[k], L[k]):
            return k
    for i in range(out.shape[0]):
        c = comp[i]
        for a in range(D):
            s = 0.0
            for b in range(a + 1):
                s += L[c, a, b] * z[i, b]
            out[i, a] = means[c, a] + s
    return -1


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
    """(K, n) log densities of (n, D) points under K Gaussians (see
    :func:`_log_density`)."""
    x = np.ascontiguousarray(x, np.float64)
    out = np.empty((len(means), len(x)))
    _log_density(x, np.ascontiguousarray(means, np.float64), np.ascontiguousarray(covs, np.float64), out)
    return out


# --- the mixture ------------------------------------------------------------------------------


def fit_mixture(x: np.ndarray, n_components: int, covariance_floor: np.ndarray, rng: np.random.Generator,
                settings: CemSettings = CemSettings()) -> Mixture:
    """Fit a Gaussian mixture to points by EM.

    x : (n, D) float64 points, n >= 1.
    n_components : K; reduced to ``n`` when there are fewer points.
    covariance_floor : (D,) positive float64 variances added to every
        component's diagonal, so that a component fitted to one or two
        points stays a usable search distribution (units of ``x`` squared).
    rng : initialises the means (K distinct points drawn without
        replacement, ``rng.choice(n, size=K, replace=False)``: its only use).

    EM: means start at the drawn points, every covariance at the points'
    (biased) covariance plus the floor, weights uniform; each step computes
    the responsibilities (E), then weights, means and floored covariances
    (M); the loop stops after ``settings.em_iterations`` steps or when the
    mean log-likelihood of the E-step changed by less than
    ``settings.em_tolerance``. The arithmetic is one compiled kernel
    (:func:`_em`). Same inputs and generator state give bit-identical
    mixtures.
    """
    x = np.ascontiguousarray(x, np.float64)
    n = len(x)
    K = max(1, min(int(n_components), n))
    floor = np.ascontiguousarray(covariance_floor, np.float64)
    start = rng.choice(n, size=K, replace=False)
    weights, means, covs, _ = _em(x, start, floor, settings.em_iterations, settings.em_tolerance)
    return Mixture(weights, means, covs)


def sample_mixture(mixture: Mixture, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, D) float64 draws from the mixture: components by
    ``rng.choice(K, size=n, p=weights)``, then ``rng.standard_normal((n,
    D))`` mapped through each component's mean and lower Cholesky factor
    (:func:`_draw`). Raises ``np.linalg.LinAlgError`` if a covariance is not
    positive definite."""
    K, D = mixture.means.shape
    comp = rng.choice(K, size=n, p=mixture.weights)
    z = rng.standard_normal((n, D))
    out = np.empty((n, D))
    bad = _draw(np.ascontiguousarray(mixture.means, np.float64),
                np.ascontiguousarray(mixture.covariances, np.float64), comp, z, out)
    if bad >= 0:
        raise np.linalg.LinAlgError(f"covariance {bad} is not positive definite")
    return out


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
    samples = [np.ascontiguousarray(seeds, np.float64)]
    qualities = [np.ascontiguousarray(score(samples[0]), np.float64)]
    for _ in range(settings.n_iterations):
        q = qualities[-1]
        elites = _elites(samples[-1], q, max(1, math.ceil(settings.elite_fraction * len(q))))
        if len(elites) == 0:
            break
        mixture = fit_mixture(elites, settings.n_components, covariance_floor, rng, settings)
        new = sample_mixture(mixture, settings.n_gmm_samples, rng)
        samples.append(new)
        qualities.append(np.ascontiguousarray(score(new), np.float64))
    return np.concatenate(samples), np.concatenate(qualities)
