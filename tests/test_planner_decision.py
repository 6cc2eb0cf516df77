"""The calibration rule for planner changes (``sfo-repro planner-decision``)."""

import numpy as np
import pandas as pd
import pytest

from sfo_repro.errors import UserInputError
from sfo_repro.studies import planner_decision as pd_


def _log(trials):
    """An attempt log of one env/policy: trial -> outcomes in order (1/0)."""
    rows = []
    for trial, outcomes in trials.items():
        if not outcomes:
            rows.append({"env": "plain", "policy": "markov", "trial": trial, "attempt": 0, "success": np.nan,
                         "gripper": None})
        for i, s in enumerate(outcomes, 1):
            rows.append({"env": "plain", "policy": "markov", "trial": trial, "attempt": i, "success": bool(s),
                         "gripper": "jaw" if i % 2 else "suction"})
    return pd.DataFrame(rows)


def test_per_heap_fresh_success_by_hand():
    # heap 0: S F F S -> fresh attempts 1 (S), 2 (F, after a success); 3 follows a failure, 4 too: 1/2
    # heap 1: F F F -> only attempt 1 is fresh: 0/1; heap 2: no attempt: NaN; heap 3 not in the log: NaN
    log = _log({0: [1, 0, 0, 1], 1: [0, 0, 0], 2: []})
    rate = pd_.per_heap_fresh_success(log, 4)
    assert rate[0] == 0.5 and rate[1] == 0.0 and np.isnan(rate[2]) and np.isnan(rate[3])


def test_pooled_counts_per_gripper_by_hand():
    log = _log({0: [1, 0, 0, 1], 1: [0, 0, 0]})
    # fresh: heap 0 attempts 1 (jaw, S) and 2 (suction, F); heap 1 attempt 1 (jaw, F)
    assert pd_._pooled(log) == {"all": (1, 3), "jaw": (1, 2), "suction": (0, 1)}


def test_training_and_calibration_seeds_are_refused():
    from sfo_repro.planner.calibration import CALIBRATION_SEED
    from sfo_repro.studies.gqcnn_labels import GQCNN_HELDOUT_SEED, GQCNN_SEED

    for seed in (CALIBRATION_SEED, GQCNN_SEED, GQCNN_HELDOUT_SEED):
        with pytest.raises(UserInputError, match="not fitted on"):
            pd_.check_seed(seed)
    pd_.check_seed(pd_.DECISION_SEED)
    assert pd_.DECISION_SEED not in pd_._training_seeds()


def test_only_a_planner_change_may_be_decided():
    with pytest.raises(UserInputError, match="only the planner"):
        pd_.decide(["sim.outcome.exec_position_std=0.0"], 1)
    with pytest.raises(UserInputError, match="--set planner"):
        pd_.decide([], 1)


def _decision(low):
    from sfo_repro.stats import BootstrapResult

    diff = BootstrapResult("difference", 0.1, low, 0.2, 0.95, "percentile bootstrap, paired by heap", 100, 100,
                           n_pairs=3)
    pooled = {"default": {"all": (1, 2)}, "candidate": {"all": (2, 2)}}
    return pd_.Decision(("planner.x=1",), 0, 3, np.array([0.5, 1, 0]), np.array([1, 1, 0.5]), diff, pooled)


def test_adopted_only_when_the_interval_lies_above_zero():
    assert _decision(0.01).adopt and "ADOPT" in "\n".join(_decision(0.01).lines())
    assert not _decision(0.0).adopt and not _decision(-0.05).adopt
    # seed 0 is an evaluation seed: said in the lines
    assert "evaluation seed" in "\n".join(_decision(0.01).lines())


def test_a_decision_runs_both_settings_on_the_same_heaps():
    d = pd_.decide(["planner.ranking=analytic"], 1, seed=pd_.DECISION_SEED)
    assert d.default.shape == d.candidate.shape == (1,)
    assert d.difference.n_pairs == 1
    assert d.pooled["default"]["all"][1] >= 1 and d.pooled["candidate"]["all"][1] >= 1
