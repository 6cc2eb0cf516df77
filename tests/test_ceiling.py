"""The candidate-ceiling study (``sfo-repro ceiling``): its summary, hand
computed, and a tiny run that repeats exactly."""

import numpy as np
import pytest

from sfo_repro.studies.ceiling import CEILING_SEED, Ceiling, candidate_ceiling
from sfo_repro.studies.gqcnn_labels import EVALUATION_SEEDS, OTHER_STUDY_SEEDS, GQCNN_HELDOUT_SEED, GQCNN_SEED


def test_summary_by_hand():
    c = Ceiling(env="plain", seed=1, heaps=3, draws=4, limit=5,
                rates={"jaw": [np.array([0.5, 1.0]), np.array([]), np.array([0.25])]})
    s = c.summary("jaw")
    assert s["heaps"] == 3 and s["length"] == 1.0 and s["empty"] == pytest.approx(1 / 3)
    assert s["top1"] == pytest.approx((0.5 + 0 + 0.25) / 3)  # an empty list counts 0
    assert s["best"] == pytest.approx((1.0 + 0 + 0.25) / 3)
    assert s["best_ge_0.5"] == pytest.approx(1 / 3) and s["best_ge_0.9"] == pytest.approx(1 / 3)
    assert any("jaw" in line for line in c.lines())


def test_the_study_seed_is_its_own():
    assert CEILING_SEED not in EVALUATION_SEEDS | OTHER_STUDY_SEEDS | {GQCNN_SEED, GQCNN_HELDOUT_SEED}


def test_a_tiny_ceiling_repeats_and_keeps_its_limits():
    from sfo_repro.run import RunConfig

    config = RunConfig(env="plain", seed=CEILING_SEED)
    a = candidate_ceiling(config, 1, draws=2, limit=3, progress=False)
    b = candidate_ceiling(config, 1, draws=2, limit=3, progress=False)
    assert set(a.rates) == {"suction", "jaw"}
    for g in a.rates:
        assert len(a.rates[g]) == 1 and a.rates[g][0].size <= 3
        assert np.isin(a.rates[g][0], [0.0, 0.5, 1.0]).all()
        np.testing.assert_array_equal(a.rates[g][0], b.rates[g][0])
    assert a.rates["suction"][0].size == 3  # a fresh plain heap has many suction candidates
