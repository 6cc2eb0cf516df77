"""The compiled mixture kernels of sfo_repro.planner.cem against the numpy
code they replaced (tests/reference_cem.py, the specification): the same
generator calls, the same EM step count, the same numbers to rounding, and
bit-identical repeats."""

import dataclasses

import numpy as np
import pytest

import reference_cem as ref
from sfo_repro.planner import cem
from sfo_repro.planner.cem import CemSettings, Mixture, cross_entropy, fit_mixture, sample_mixture

SETTINGS = CemSettings()
KINDS = ("gauss", "duplicates", "clusters", "suction", "jaw", "identical", "floor")


def generator(state):
    g = np.random.default_rng()
    g.bit_generator.state = state
    return g


def case(kind, g):
    """(x, K, floor) of one kind: spread points, points drawn from a few with
    repeats, tight clusters far apart, integer pixels of a 200 x 200 image
    (the suction search, floor 1 px^2), pixel centres + 6 (cos 2 phi,
    sin 2 phi) (the jaw search, floor 1, 1, 0.36, 0.36), one point
    repeated, a floor far above the spread."""
    n = int(g.integers(1, 71))
    K = int(g.integers(1, 4))
    D = 2 if kind == "suction" else 4 if kind == "jaw" else int(g.choice([2, 4]))
    floor = 10 ** g.uniform(-3, 1, D)
    scale = 10 ** g.uniform(-1, 2)
    if kind == "gauss":
        x = g.normal(0, scale, (n, D))
    elif kind == "duplicates":
        x = g.normal(0, scale, (n, D))[g.integers(0, max(1, n // 3), n)]
    elif kind == "clusters":
        x = g.normal(0, scale, (3, D))[g.integers(0, 3, n)] + g.normal(0, 0.3, (n, D))
    elif kind == "suction":
        x = np.rint(g.normal(g.uniform(20, 180, 2), g.uniform(1, 15), (n, 2)))
        floor = np.ones(2)
    elif kind == "jaw":
        phi = g.normal(g.uniform(0, np.pi), 0.3, n)
        x = np.column_stack([np.rint(g.normal(g.uniform(20, 180, 2), g.uniform(1, 15), (n, 2))),
                             6 * np.cos(2 * phi), 6 * np.sin(2 * phi)])
        floor = np.array([1.0, 1.0, 0.36, 0.36])
    elif kind == "identical":
        x = np.repeat(g.normal(0, scale, (1, D)), n, axis=0)
    else:
        x = g.normal(0, 0.01, (n, D))
        floor = np.full(D, 1e3)
    return x, K, floor


def distance(a: Mixture, b: Mixture) -> float:
    """Largest difference of two mixtures: weights relative; means in units
    of max(|mean|, component standard deviation); covariances in units of
    sqrt(c_aa c_bb) (an off-diagonal entry whose true value is 0 is
    cancellation noise, not comparable relatively)."""
    w = np.max(np.abs(a.weights - b.weights) / np.maximum(a.weights, b.weights))
    sd = np.sqrt(np.maximum(np.diagonal(a.covariances, 0, 1, 2), np.diagonal(b.covariances, 0, 1, 2)))
    m = np.max(np.abs(a.means - b.means) / np.maximum(np.maximum(np.abs(a.means), np.abs(b.means)), sd))
    c = np.max(np.abs(a.covariances - b.covariances) / (sd[:, :, None] * sd[:, None, :]))
    return float(max(w, m, c))


def reference_fit(monkeypatch, x, K, floor, g, settings=SETTINGS):
    """The reference's mixture and its EM step count (its E-step calls of
    _log_gauss)."""
    calls = []
    inner = ref._log_gauss
    with monkeypatch.context() as m:
        m.setattr(ref, "_log_gauss", lambda *a: calls.append(1) or inner(*a))
        mix = ref.fit_mixture(x, K, floor, g, settings)
    return mix, len(calls)


def kernel_steps(x, K, floor, state, settings=SETTINGS):
    start = generator(state).choice(len(x), size=max(1, min(K, len(x))), replace=False)
    return cem._em(np.ascontiguousarray(x, np.float64), start, np.asarray(floor, np.float64),
                   settings.em_iterations, settings.em_tolerance)[3]


# The kernels sum in loop order and use libm's exp/log, numpy pairwise sums, BLAS products
# and its own SIMD exp/log, so one EM step agrees to rounding (measured <= 8e-12, the worst
# on duplicated points). EM feeds each step's rounding into the next; on ill-conditioned
# inputs (tight clusters far apart, small floor) a step can amplify it 2-5 times, so after
# 10 steps they part by up to 3e-10 there. On the planner's kinds (integer pixels, floor 1)
# the full fits stay <= 2e-12. Bounds: measured maxima with 3-10x margin.
ONE_STEP = 3e-11
FULL = {"gauss": 1e-13, "duplicates": 2e-13, "clusters": 1e-9, "suction": 1e-11, "jaw": 5e-12,
        "identical": 2e-14, "floor": 5e-14}


@pytest.mark.parametrize("kind", KINDS)
def test_fit_matches_the_reference(kind, monkeypatch):
    g = np.random.default_rng(KINDS.index(kind))
    one = dataclasses.replace(SETTINGS, em_iterations=1)
    for _ in range(120):
        x, K, floor = case(kind, g)
        state = g.bit_generator.state
        g.random()  # the next case from a fresh state
        ga, gb = generator(state), generator(state)
        a, steps = reference_fit(monkeypatch, x, K, floor, ga)
        b = fit_mixture(x, K, floor, gb)
        assert ga.bit_generator.state == gb.bit_generator.state  # the same generator calls
        assert kernel_steps(x, K, floor, state) == steps  # the tolerance stop fires at the same step
        assert a.means.shape == b.means.shape and a.covariances.shape == b.covariances.shape
        assert distance(a, b) <= FULL[kind]
        a1 = ref.fit_mixture(x, K, floor, generator(state), one)
        assert distance(a1, fit_mixture(x, K, floor, generator(state), one)) <= ONE_STEP


@pytest.mark.parametrize("x", [[[3.0, -4.0, 1.0, 2.0]], [[1.0, 2.0], [1.0, 2.0]], [[1.0, 2.0]] * 5])
def test_one_point_and_identical_points(x, monkeypatch):
    # K reduced to n; the mean is the point shrunk by nk / (nk + 1e-12), every
    # covariance the floor plus the cancellation noise of (point - mean)^2
    x = np.array(x)
    floor = np.linspace(2.0, 0.1, x.shape[1])
    state = np.random.default_rng(1).bit_generator.state
    a, steps = reference_fit(monkeypatch, x, 3, floor, generator(state))
    b = fit_mixture(x, 3, floor, generator(state))
    assert b.weights.shape == (min(3, len(x)),) and kernel_steps(x, 3, floor, state) == steps
    assert np.allclose(b.means, a.means, rtol=1e-15, atol=0) and np.allclose(b.means, x[:1], rtol=1e-11, atol=0)
    assert np.allclose(b.covariances, a.covariances, rtol=1e-15, atol=1e-20)
    assert np.allclose(b.covariances, np.diag(floor), rtol=1e-15, atol=1e-20)
    assert np.allclose(b.weights, a.weights, rtol=1e-15, atol=0)


@pytest.mark.parametrize("D", [2, 4])
def test_kernels_repeat_bit_for_bit(D):
    x = np.random.default_rng(D).normal(0, 20, (63, D))
    floor = np.full(D, 0.7)
    a, b = (fit_mixture(x, 3, floor, np.random.default_rng(3)) for _ in range(2))
    for name in ("weights", "means", "covariances"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert np.array_equal(sample_mixture(a, 100, np.random.default_rng(4)), sample_mixture(a, 100, np.random.default_rng(4)))


@pytest.mark.parametrize("D", [2, 3, 4])
def test_log_density_matches_the_reference(D):
    g = np.random.default_rng(10 + D)
    for _ in range(20):
        K, n = int(g.integers(1, 4)), int(g.integers(1, 71))
        x = g.normal(0, 30, (n, D))
        means = g.normal(0, 30, (K, D))
        A = g.normal(0, 2, (K, D, D))
        covs = A @ A.transpose(0, 2, 1) + g.uniform(0.01, 1) * np.eye(D)
        assert np.allclose(cem._log_gauss(x, means, covs), ref._log_gauss(x, means, covs), rtol=1e-12, atol=0)


def test_cholesky_is_numpys():
    g = np.random.default_rng(20)
    for D in (1, 2, 3, 4):
        for _ in range(20):
            A = g.normal(0, 3, (D, D))
            c = A @ A.T + 0.1 * np.eye(D)
            L = np.full((D, D), np.nan)
            assert cem._cholesky(c, L)
            assert np.allclose(L, np.linalg.cholesky(c), rtol=1e-13, atol=1e-13 * np.sqrt(c.max()))
    assert not cem._cholesky(np.array([[1.0, 2.0], [2.0, 1.0]]), np.empty((2, 2)))


@pytest.mark.parametrize("D", [2, 4])
def test_sample_matches_the_reference(D):
    g = np.random.default_rng(30 + D)
    for _ in range(30):
        x = g.normal(0, 20, (40, D))
        mix = fit_mixture(x, 3, np.full(D, 0.5), g)
        n = int(g.integers(0, 120))
        state = g.bit_generator.state
        ga, gb = generator(state), generator(state)
        a, b = ref.sample_mixture(mix, n, ga), sample_mixture(mix, n, gb)
        assert ga.bit_generator.state == gb.bit_generator.state
        assert b.shape == a.shape == (n, D)
        assert np.allclose(b, a, rtol=1e-13, atol=1e-13 * np.sqrt(mix.covariances.max()))


def test_sample_rejects_a_covariance_that_is_not_positive_definite():
    bad = Mixture(np.array([0.5, 0.5]), np.zeros((2, 2)), np.array([np.eye(2), [[1.0, 2.0], [2.0, 1.0]]]))
    for fn in (ref.sample_mixture, sample_mixture):
        with pytest.raises(np.linalg.LinAlgError):
            fn(bad, 5, np.random.default_rng(0))


def test_elites_are_the_stable_top_fraction():
    g = np.random.default_rng(40)
    for _ in range(300):
        n = int(g.integers(1, 260))
        q = np.round(g.uniform(-0.5, 1, n), int(g.integers(1, 4)))  # ties, zeros, negatives
        q[g.random(n) < 0.05] = np.nan
        x = g.normal(size=(n, 3))
        n_elite = max(1, int(np.ceil(0.25 * n)))
        valid = np.flatnonzero(q > 0)  # the reference loop's selection
        want = x[valid[np.argsort(-q[valid], kind="stable")][:n_elite]]
        assert np.array_equal(cem._elites(x, q, n_elite), want)


@pytest.mark.parametrize("D", [2, 4])
def test_cross_entropy_matches_the_reference(D):
    target = np.linspace(10, -10, D)

    def score(x):
        return np.exp(-np.sum((x - target) ** 2, axis=1) / 50.0) - 0.05

    seeds = np.random.default_rng(50).uniform(-50, 50, (250, D))
    floor = np.full(D, 0.5)
    ga, gb = np.random.default_rng(51), np.random.default_rng(51)
    xa, qa = ref.cross_entropy(seeds, score, floor, ga)
    xb, qb = cross_entropy(seeds, score, floor, gb)
    assert ga.bit_generator.state == gb.bit_generator.state
    assert xb.shape == xa.shape == (250 + 3 * 100, D)
    assert np.allclose(xb, xa, rtol=1e-10, atol=1e-10) and np.allclose(qb, qa, rtol=1e-9, atol=1e-12)
