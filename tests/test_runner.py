"""Trials and runs: end rules, common random numbers, determinism across
executors, resuming, and failure handling."""

import json

import numpy as np
import pandas as pd
import pytest

from sfo_repro.errors import UserInputError
from sfo_repro.runner import WALL_TIME_COLUMNS, RunConfig, read_run, run_experiment

ENV = "both"
POLICIES = ("markov", "swap")


def _log(out, policies=POLICIES, n=None):
    return read_run(out, policies, n).drop(columns=list(WALL_TIME_COLUMNS))


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    summary = run_experiment(RunConfig(ENV, seed=3), POLICIES, 3, out, progress=False)
    assert not summary.errors
    return out


def test_every_trial_ends_by_one_of_the_papers_rules(serial_run):
    df = read_run(serial_run)
    for (_, _), t in df.groupby(["policy", "trial"]):
        assert list(t.attempt) == list(range(1, len(t) + 1))
        end = t.end_reason.iloc[-1]
        assert t.end_reason.iloc[:-1].isna().all()
        if end == "cleared":
            assert t.success.sum() == t.n_objects.iloc[0]
        elif end == "max_failures":
            assert not t.success.iloc[-20:].any() and len(t) >= 20
            # no earlier run of 20 failures: the trial would have ended there
            streak = longest = 0
            for ok in t.success.iloc[:-20]:
                streak = 0 if ok else streak + 1
                longest = max(longest, streak)
            assert longest < 20
        else:
            assert end == "no_grasp"
        assert t.success.sum() <= t.n_objects.iloc[0]


def test_policies_share_the_heap_of_each_trial(serial_run):
    assert len(list((serial_run / "heaps").glob("*.json"))) == 3
    df = read_run(serial_run)
    assert df.groupby("trial").heap.nunique().eq(1).all()


def test_duration_is_the_timing_model(serial_run):
    df = read_run(serial_run)
    assert np.allclose(df.duration_s, df.plan_s + df.exec_s)
    assert np.allclose(df.duration_s, 1.6)


def test_two_workers_give_the_serial_log_exactly(serial_run, tmp_path):
    out = tmp_path / "two"
    run_experiment(RunConfig(ENV, seed=3), POLICIES, 3, out, workers=2, progress=False)
    pd.testing.assert_frame_equal(_log(serial_run), _log(out))


def test_dask_local_cluster_gives_the_serial_log_exactly(serial_run, tmp_path):
    out = tmp_path / "dask"
    run_experiment(RunConfig(ENV, seed=3), POLICIES, 3, out, workers=2, scheduler="local", progress=False)
    pd.testing.assert_frame_equal(_log(serial_run), _log(out))


def test_resume_reuses_finished_trials_and_matches_a_fresh_run(serial_run, tmp_path):
    out = tmp_path / "resume"
    run_experiment(RunConfig(ENV, seed=3), POLICIES, 2, out, progress=False)
    before = {p: p.stat().st_mtime_ns for p in out.glob("log/*/*.parquet")}
    summary = run_experiment(RunConfig(ENV, seed=3), POLICIES, 3, out, progress=False)
    assert summary.n_reused == 4 and summary.n_run == 1
    assert all(p.stat().st_mtime_ns == t for p, t in before.items())  # nothing rewritten
    pd.testing.assert_frame_equal(_log(serial_run), _log(out))


def test_a_different_seed_changes_the_log(serial_run, tmp_path):
    out = tmp_path / "other"
    run_experiment(RunConfig(ENV, seed=4), ("markov",), 1, out, progress=False)
    a, b = _log(serial_run, ("markov",), 1), _log(out, ("markov",), 1)
    assert not (len(a) == len(b) and a.drop(columns=["seed", "heap"]).equals(b.drop(columns=["seed", "heap"])))


def test_run_directory_refuses_other_settings(serial_run):
    with pytest.raises(UserInputError, match="radius"):
        run_experiment(RunConfig(ENV, seed=3, radius=0.03), POLICIES, 1, serial_run, progress=False)


def test_cache_equals_cluster_under_oracle_perception(tmp_path):
    out = tmp_path / "cc"
    run_experiment(RunConfig("type", seed=1), ("cluster", "cache"), 1, out, progress=False)
    df = _log(out, ("cluster", "cache"))
    a = df[df.policy == "cluster"].drop(columns="policy").reset_index(drop=True)
    b = df[df.policy == "cache"].drop(columns="policy").reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b)


def test_a_trial_that_raises_is_recorded_and_the_run_goes_on(tmp_path, monkeypatch):
    import sfo_repro.runner as runner

    real = runner.make_policy

    def flaky(name, **kw):
        if name == "swap":
            raise RuntimeError("boom")
        return real(name, **kw)

    monkeypatch.setattr(runner, "make_policy", flaky)
    out = tmp_path / "err"
    summary = run_experiment(RunConfig(ENV, seed=3), POLICIES, 1, out, progress=False)
    assert set(summary.errors) == {("swap", 0)} and "boom" in summary.errors[("swap", 0)]
    assert (out / "log" / "markov" / "trial-00000.parquet").exists()
    assert json.loads((out / "done" / "swap" / "trial-00000.json").read_text())["error"]
    monkeypatch.setattr(runner, "make_policy", real)
    again = run_experiment(RunConfig(ENV, seed=3), POLICIES, 1, out, progress=False)
    assert not again.errors and again.n_reused == 1  # only the failed trial is re-run


def test_bad_arguments_are_user_errors(tmp_path):
    with pytest.raises(UserInputError):
        RunConfig("nowhere")
    with pytest.raises(UserInputError):
        RunConfig(ENV, seed=-1)
    with pytest.raises(UserInputError):
        run_experiment(RunConfig(ENV), ("greedy",), 1, tmp_path, progress=False)
