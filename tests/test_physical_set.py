"""The physical emulation's set: the selection rule, its calibration heaps, the shipped result."""

import pytest

from sfo_repro.errors import UserInputError
from sfo_repro.objects.physical_set import (
    ROLES, SELECTION_SEED, CandidateStats, PhysicalSet, SelectionSettings, calibration_heaps, candidate_pool, choose,
    load_physical_set, save_physical_set)
from sfo_repro.studies.select_set import calibrate


def stats(oid, role, attempts, successes, jaw_successes):
    return CandidateStats(oid, role, 2, attempts, successes, other_attempts=5, other_successes=jaw_successes)


def test_rule_takes_markovs_lowest_reliability_among_the_graspable():
    s = [
        stats(1, "porous", 10, 0, 0),    # the jaw never picked it: not graspable by the other gripper
        stats(2, "porous", 10, 1, 1),    # 0.10
        stats(3, "porous", 4, 2, 3),     # 0.50
        stats(4, "porous", 20, 2, 1),    # 0.10, more attempts than 2: first
        stats(5, "porous", 0, 0, 2),     # Markov never aimed at it: last
        stats(9, "porous", 12, 0, 1),    # 0.0: Markov never picked it, the jaw alone did
        stats(6, "placement", 5, 5, 0),  # 1.0
        stats(7, "placement", 8, 2, 0),  # 0.25
        stats(8, "placement", 8, 2, 0),  # 0.25, tie with 7 on both keys: lower id first
        stats(10, "placement", 8, 0, 0),  # never picked by either run: not graspable
    ]
    assert choose(s, 2) == {"porous": (9, 4), "placement": (7, 8)}
    assert choose(s, 3)["porous"] == (9, 4, 2) and choose(s, 3)["placement"] == (7, 8, 6)
    with pytest.raises(UserInputError, match="graspable by the other gripper"):
        choose(s, 4)  # only 3 placement candidates were ever picked


def test_calibration_heaps_use_each_candidate_once_per_round_and_a_seed_of_their_own():
    st = SelectionSettings()
    assert st.seed == SELECTION_SEED != 0  # evaluation runs and the example data use seed 0
    pool = candidate_pool(st, 1929)
    assert pool == candidate_pool(st, 1929)
    allc = [i for r in ROLES for i in pool[r]]
    assert len(allc) == len(set(allc)) == 2 * st.pool and all(0 <= i < 1929 for i in allc)
    later = [i for b in (1, 2) for r in ROLES for i in candidate_pool(st, 1929, b)[r]]
    assert len(set(later)) == len(later) and not set(later) & set(allc)  # no object is a candidate twice
    heaps = calibration_heaps(st, pool)
    assert len(heaps) == st.rounds * st.pool // st.per_role
    for role in ROLES:
        seen = [i for h in heaps for i in h[role]]
        assert all(len(h[role]) == st.per_role for h in heaps)
        assert sorted(seen) == sorted(list(pool[role]) * st.rounds)
    with pytest.raises(UserInputError):
        SelectionSettings(pool=10, per_role=6)


def test_shipped_set_is_what_the_physical_environment_uses(tmp_path):
    from sfo_repro.sim import PHYSICAL_OBJECT_IDS, PHYSICAL_POROUS_IDS

    s = load_physical_set()
    assert len(s.object_ids) == 12 and len(s.porous_ids) == 6
    assert s.object_ids == PHYSICAL_OBJECT_IDS and s.porous_ids == PHYSICAL_POROUS_IDS
    assert set(s.object_ids[:6]) == s.porous_ids  # porous ones dropped first
    save_physical_set(s, tmp_path / "set.json")
    assert load_physical_set(tmp_path / "set.json") == s
    with pytest.raises(ValueError):
        PhysicalSet((1, 1), frozenset({1}))


def test_calibration_runs_markov_and_is_deterministic():
    st = SelectionSettings(pool=2, per_role=1, rounds=1, max_batches=2)
    a, rec_a = calibrate(st, progress=False)
    b, rec_b = calibrate(st, progress=False)
    assert a == b and rec_a == rec_b
    assert {c.role for c in a} == set(ROLES) and all(c.heaps == st.rounds for c in a)
    # batches go on until each role has an eligible candidate (or max_batches)
    n_batches = len(rec_a["pool"])
    assert 1 <= n_batches <= st.max_batches and len(rec_a["heaps"]) == n_batches * st.pool // st.per_role
    eligible = {r: sum(c.eligible for c in a if c.role == r) for r in ROLES}
    assert n_batches == st.max_batches or all(n >= st.per_role for n in eligible.values())
    total = rec_a["markov_calibration"]
    assert sum(c.attempts for c in a) <= total["attempts"] and sum(c.successes for c in a) == total["successes"]
    for c in a:
        assert 0 <= c.successes <= c.attempts and 0 <= c.other_successes <= c.other_attempts
        if c.role == "porous":  # suction never succeeds on a porous object
            assert set(c.successes_by_gripper) <= {"jaw"}


def test_select_set_command_writes_or_explains(tmp_path, capsys):
    from sfo_repro.cli import main

    out = tmp_path / "set.json"
    args = ["select-set", "--pool", "2", "--per-role", "1", "--rounds", "1", "--max-batches", "1", "--no-progress", "--out", str(out)]
    code = main(args)
    text = capsys.readouterr()
    if code == 0:  # the rule found a picked candidate per role
        s = load_physical_set(out)
        assert len(s.object_ids) == 2 and len(s.porous_ids) == 1 and "chosen (drop order)" in text.out
        assert main(args) == 2 and "exists" in capsys.readouterr().err  # never overwrites silently
    else:
        assert code == 2 and "graspable by the other gripper" in text.err and not out.exists()
