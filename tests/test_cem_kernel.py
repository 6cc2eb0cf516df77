"""sfo_repro.planner.cem against the numpy code it compiles
(tests/reference_cem.py, the specification): bit-identical mixtures, draws
and cross-entropy histories, the same generator calls and the same EM step
count, on synthetic inputs of seven kinds and on the elites of real planner
runs; and bit-identical repeats."""

import dataclasses

import numpy as np
import pytest

import reference_cem as ref
from sfo_repro.grippers import ParallelJaw, SuctionGripper
from sfo_repro.planner import cem, core, plan, prepare

BOTH = (SuctionGripper("cup"), ParallelJaw("jaw"))  # tests/test_planner.py's grippers
from sfo_repro.planner.cem import CemSettings, Mixture, cross_entropy, fit_mixture, sample_mixture

SETTINGS = CemSettings()
KINDS = ("gauss", "duplicates", "clusters", "suction", "jaw", "identical", "floor")
FIELDS = ("weights", "means", "covariances")


def generator(state):
    g = np.random.default_rng()
    g.bit_generator.state = state
    return g


def case(kind, g):
    """(x, K, floor) of one kind: spread points, points drawn from a few with
    repeats, tight clusters far apart, integer pixels of a 200 x 200 image
    (the suction search, floor 1 px^2), pixel centres + 6 (cos 2 phi,
    sin 2 phi) (the jaw search, floor 1, 1, 0.36, 0.36), one point
    repeated, a floor far above the spread. D is 2 or 4 (the planner's), or
    3 for the general-D path."""
    n = int(g.integers(1, 71))
    K = int(g.integers(1, 4))
    D = 2 if kind == "suction" else 4 if kind == "jaw" else int(g.choice([2, 3, 4]))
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


def reference_fit(monkeypatch, x, K, floor, g, settings=SETTINGS):
    """The reference's mixture and its EM step count (its E-step calls of
    _log_gauss)."""
    calls = []
    inner = ref._log_gauss
    with monkeypatch.context() as m:
        m.setattr(ref, "_log_gauss", lambda *a: calls.append(1) or inner(*a))
        mix = ref.fit_mixture(x, K, floor, g, settings)
    return mix, len(calls)


def assert_same_mixture(a: Mixture, b: Mixture):
    for name in FIELDS:
        u, v = getattr(a, name), getattr(b, name)
        assert u.dtype == v.dtype and u.shape == v.shape and np.array_equal(u, v), name


def assert_sample_is_the_reference(mixture, n, state, sample_ref=ref.sample_mixture):
    ga, gb = generator(state), generator(state)
    a, b = sample_ref(mixture, n, ga), sample_mixture(mixture, n, gb)
    assert ga.bit_generator.state == gb.bit_generator.state
    assert a.shape == b.shape == (n, mixture.means.shape[1]) and np.array_equal(a, b)


def assert_fit_is_the_reference(monkeypatch, x, K, floor, state, settings=SETTINGS):
    ga, gb = generator(state), generator(state)
    a, steps = reference_fit(monkeypatch, x, K, floor, ga, settings)
    b, kernel_steps = cem._fit(x, K, floor, gb, settings)
    assert ga.bit_generator.state == gb.bit_generator.state  # the same generator calls
    assert kernel_steps == steps  # the tolerance stop fires at the same step
    assert_same_mixture(a, b)
    assert_same_mixture(a, fit_mixture(x, K, floor, generator(state), settings))
    return a


@pytest.mark.parametrize("kind", KINDS)
def test_fit_and_sample_are_the_reference(kind, monkeypatch):
    g = np.random.default_rng(KINDS.index(kind))
    short = [dataclasses.replace(SETTINGS, em_iterations=i) for i in (0, 1, 2)]
    for r in range(100):
        x, K, floor = case(kind, g)
        state = g.bit_generator.state
        g.random()  # the next case from a fresh state
        mix = assert_fit_is_the_reference(monkeypatch, x, K, floor, state)
        assert_fit_is_the_reference(monkeypatch, x, K, floor, state, short[r % 3])
        state = g.bit_generator.state
        g.random()
        assert_sample_is_the_reference(mix, int(g.integers(0, 150)), state)


@pytest.mark.parametrize("x", [[[3.0, -4.0, 1.0, 2.0]], [[1.0, 2.0], [1.0, 2.0]], [[1.0, 2.0]] * 5, [[1.0], [2.5], [7.0]]])
def test_one_point_identical_points_and_one_dimension(x, monkeypatch):
    # K reduced to n; the mean is the point shrunk by nk / (nk + 1e-12), every
    # covariance the floor plus the cancellation noise of (point - mean)^2
    x = np.array(x)
    floor = np.linspace(2.0, 0.1, x.shape[1])
    mix = assert_fit_is_the_reference(monkeypatch, x, 3, floor, np.random.default_rng(1).bit_generator.state)
    assert mix.weights.shape == (min(3, len(x)),)
    assert_sample_is_the_reference(mix, 50, np.random.default_rng(2).bit_generator.state)


@pytest.mark.parametrize("D", [1, 2, 3, 4, 5, 8])
def test_sample_is_the_reference(D):
    # D <= 4 through the compiled einsum order, larger D through numpy's einsum
    g = np.random.default_rng(30 + D)
    for _ in range(40):
        K = int(g.integers(1, 4))
        A = g.normal(0, 3, (K, D, D))
        mix = Mixture(g.dirichlet(np.ones(K)), g.normal(0, 50, (K, D)), A @ A.transpose(0, 2, 1) + 0.1 * np.eye(D))
        state = g.bit_generator.state
        g.random()
        assert_sample_is_the_reference(mix, int(g.integers(0, 150)), state)


@pytest.mark.parametrize("D", [2, 3, 4])
def test_log_density_is_the_reference(D):
    g = np.random.default_rng(10 + D)
    for _ in range(20):
        K, n = int(g.integers(1, 4)), int(g.integers(1, 71))
        x = g.normal(0, 30, (n, D))
        means = g.normal(0, 30, (K, D))
        A = g.normal(0, 2, (K, D, D))
        covs = A @ A.transpose(0, 2, 1) + g.uniform(0.01, 1) * np.eye(D)
        assert np.array_equal(cem._log_gauss(x, means, covs), ref._log_gauss(x, means, covs))


def test_sample_rejects_a_covariance_that_is_not_positive_definite():
    bad = Mixture(np.array([0.5, 0.5]), np.zeros((2, 2)), np.array([np.eye(2), [[1.0, 2.0], [2.0, 1.0]]]))
    for fn in (ref.sample_mixture, sample_mixture):
        with pytest.raises(np.linalg.LinAlgError):
            fn(bad, 5, np.random.default_rng(0))


@pytest.mark.parametrize("D", [2, 4])
def test_two_runs_are_bit_identical(D):
    x = np.random.default_rng(D).normal(0, 20, (63, D))
    floor = np.full(D, 0.7)
    a, b = (fit_mixture(x, 3, floor, np.random.default_rng(3)) for _ in range(2))
    assert_same_mixture(a, b)
    assert np.array_equal(sample_mixture(a, 100, np.random.default_rng(4)), sample_mixture(a, 100, np.random.default_rng(4)))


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
def test_cross_entropy_is_the_reference(D):
    target = np.linspace(10, -10, D)

    def score(x):
        return np.exp(-np.sum((x - target) ** 2, axis=1) / 50.0) - 0.05

    seeds = np.random.default_rng(50).uniform(-50, 50, (250, D))
    floor = np.full(D, 0.5)
    for seed in range(51, 61):
        ga, gb = np.random.default_rng(seed), np.random.default_rng(seed)
        xa, qa = ref.cross_entropy(seeds, score, floor, ga)
        xb, qb = cross_entropy(seeds, score, floor, gb)
        assert ga.bit_generator.state == gb.bit_generator.state
        assert xb.shape == xa.shape == (250 + 3 * 100, D)
        assert np.array_equal(xa, xb) and np.array_equal(qa, qb)
        assert np.array_equal(np.argsort(-qa, kind="stable"), np.argsort(-qb, kind="stable"))


# --- real elites: the planner's own fits ------------------------------------------------------


@pytest.fixture(scope="module")
def planner_scenes(heap, box_and_cylinder):
    return [prepare(heap), prepare(box_and_cylinder)]


def test_planner_fits_are_the_reference(planner_scenes, monkeypatch):
    # every fit and draw of real planner runs (the reference loop in charge), replayed
    fits, draws = [], []
    fit_ref, sample_ref = ref.fit_mixture, ref.sample_mixture

    def fit(x, K, floor, g, settings=SETTINGS):
        fits.append((np.array(x), K, np.array(floor), g.bit_generator.state, settings))
        return fit_ref(x, K, floor, g, settings)

    def draw(mixture, n, g):
        draws.append((mixture, n, g.bit_generator.state))
        return sample_ref(mixture, n, g)

    with monkeypatch.context() as m:
        m.setattr(ref, "fit_mixture", fit)
        m.setattr(ref, "sample_mixture", draw)
        m.setattr(core, "cross_entropy", ref.cross_entropy)
        for scene in planner_scenes:
            plan(scene, BOTH, np.random.default_rng(3))
    assert len(fits) >= 6 and {f[0].shape[1] for f in fits} == {2, 4}
    for x, K, floor, state, settings in fits:
        assert_fit_is_the_reference(monkeypatch, x, K, floor, state, settings)
    for mixture, n, state in draws:
        assert_sample_is_the_reference(mixture, n, state, sample_ref)


def test_planner_output_is_the_reference_loops(planner_scenes, monkeypatch):
    for scene in planner_scenes:
        ours = plan(scene, BOTH, np.random.default_rng(3))
        with monkeypatch.context() as m:
            m.setattr(core, "cross_entropy", ref.cross_entropy)
            theirs = plan(scene, BOTH, np.random.default_rng(3))
        assert repr(ours) == repr(theirs)
