"""Trials and runs: end rules, common random numbers, determinism across
executors, resuming, and failure handling."""

import json

import numpy as np
import pandas as pd
import pytest

from sfo_repro.errors import UserInputError
from sfo_repro.run import WALL_TIME_COLUMNS, RunConfig, read_run, run_experiment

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
        if list(t.attempt) == [0]:  # no grasp at the first step: one attempt-0 row
            assert t.end_reason.iloc[0] == "no_grasp" and t.success.isna().all()
            continue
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
    df = df[df.attempt > 0]  # an attempt-0 row (a trial with no attempt) takes no time
    assert np.allclose(df.duration_s, df.plan_s + df.exec_s)
    assert np.allclose(df.duration_s, 1.6)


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
    import sfo_repro.run.trial as runner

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


def test_heap_cache_gives_the_same_log_and_is_shared_across_environments(serial_run, tmp_path, monkeypatch):
    import sfo_repro.run.trial as runner

    cache = tmp_path / "heaps"
    run_experiment(RunConfig(ENV, seed=3), POLICIES, 3, tmp_path / "fill", heap_cache=cache, progress=False)
    assert len(list(cache.glob("*.json"))) == len(list(cache.glob("coded/*.json"))) == 3
    pd.testing.assert_frame_equal(_log(serial_run), _log(tmp_path / "fill"))

    def no_generation(*a, **k):
        raise AssertionError("a cached placement was generated again")

    fresh = tmp_path / "placement-fresh"
    run_experiment(RunConfig("placement", seed=3), ("markov",), 1, fresh, progress=False)  # no cache
    monkeypatch.setattr(runner, "make_heap", no_generation)
    out = tmp_path / "cached"
    assert not run_experiment(RunConfig(ENV, seed=3), POLICIES, 3, out, heap_cache=cache, progress=False).errors
    pd.testing.assert_frame_equal(_log(serial_run), _log(out))
    other = tmp_path / "placement-cached"  # another coding of the same placements
    assert not run_experiment(RunConfig("placement", seed=3), ("markov",), 1, other, heap_cache=cache,
                              progress=False).errors
    assert len(list(cache.glob("*.json"))) == 3 and len(list(cache.glob("coded/*.json"))) == 4
    import sfo_repro.sim.heap as heap_module

    monkeypatch.setattr(heap_module, "code_heap", no_generation)  # a coded heap is not coded again
    again = tmp_path / "placement-radius"
    assert not run_experiment(RunConfig("placement", seed=3, radius=0.03), ("markov",), 1, again, heap_cache=cache,
                              progress=False).errors
    assert json.loads((again / "heaps" / "trial-00000.json").read_text()) == \
        json.loads((other / "heaps" / "trial-00000.json").read_text())
    pd.testing.assert_frame_equal(_log(fresh, ("markov",)), _log(other, ("markov",)))
    assert json.loads((fresh / "heaps" / "trial-00000.json").read_text()) == \
        json.loads((other / "heaps" / "trial-00000.json").read_text())


def test_corrupt_cache_and_heap_files_are_regenerated(serial_run, tmp_path):
    cache = tmp_path / "heaps"
    out = tmp_path / "run"
    run_experiment(RunConfig(ENV, seed=3), ("markov",), 1, out, heap_cache=cache, progress=False)
    entry, coded = next(cache.glob("*.json")), next(cache.glob("coded/*.json"))
    good, good_coded = entry.read_text(), coded.read_text()
    entry.write_text(good[:40])  # a partial write
    coded.write_text(good_coded.replace('"poses"', '"pose"'))  # not a heap
    (out / "heaps" / "trial-00000.json").write_text("{")
    for p in ("log", "done"):
        for f in (out / p).rglob("*.*"):
            f.unlink()
    assert not run_experiment(RunConfig(ENV, seed=3), ("markov",), 1, out, heap_cache=cache, progress=False).errors
    assert entry.read_text() == good and coded.read_text() == good_coded
    pd.testing.assert_frame_equal(_log(serial_run, ("markov",), 1), _log(out, ("markov",)))


def test_chunks_cover_the_tasks_in_order():
    from sfo_repro.run.parallel import MAX_CHUNK, chunk_tasks

    tasks = list(range(100))
    for workers, size in ((1, 1), (2, MAX_CHUNK), (4, 7), (16, 2)):
        chunks = chunk_tasks(tasks, workers)
        assert [t for c in chunks for t in c] == tasks
        assert max(len(c) for c in chunks) == size
        sizes = [len(c) for c in chunks]
        assert sizes == sorted(sizes, reverse=True)  # guided: chunks shrink towards the end
        if workers > 1:  # the last chunks are single tasks, so no worker waits long at the end
            assert sizes[-workers:] == [1] * workers
    # hand-computed for 2 workers: ceil(remaining / 8) capped at 8
    assert [len(c) for c in chunk_tasks(list(range(20)), 2)] == [3, 3, 2, 2, 2] + [1] * 8
    assert chunk_tasks([], 2) == []


def test_cli_simulate_uses_the_shared_heap_cache_unless_told_not_to(tmp_path, monkeypatch):
    import sfo_repro.run as runner
    from sfo_repro.cli import main
    from sfo_repro.experiments import heap_cache_dir

    seen = []

    def fake(config, policies, n_trials, out_dir, **kw):
        seen.append(kw["heap_cache"])
        return runner.RunSummary(tmp_path, 0, 0, 0, {}, 0.0)

    monkeypatch.setattr(runner, "run_experiment", fake)
    args = ["simulate", "--env", ENV, "--policy", "markov", "--trials", "1", "--out", str(tmp_path), "--no-progress"]
    assert main(args) == 0 and main(args + ["--no-heap-cache"]) == 0
    assert seen == [heap_cache_dir(), None]


def test_cached_estimated_runs_are_keyed_by_the_embedding_weights(monkeypatch, tmp_path):
    import sfo_repro.perception.embedding as embedding
    from sfo_repro.experiments import run_dir_for

    monkeypatch.setenv("SFO_REPRO_CACHE", str(tmp_path))
    est, ora = RunConfig(env="both", perception="estimated"), RunConfig(env="both")
    before = run_dir_for(est), run_dir_for(ora)
    monkeypatch.setattr(embedding, "weights_digest", lambda directory=None: "0" * 16)
    after = run_dir_for(est), run_dir_for(ora)
    assert before[0] != after[0]  # new weights: a fresh folder for estimated runs
    assert before[1] == after[1]  # oracle runs do not depend on the weights


def test_stop_after_picks_gives_the_first_attempts_of_the_full_trial(serial_run):
    """The hook segmentation scoring uses: the same streams, so the rows are a
    prefix of the trial's rows, ending on the k-th pick with reason 'stopped'."""
    from dataclasses import asdict

    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.perception import OraclePerception
    from sfo_repro.policies import MarkovPolicy
    from sfo_repro.run import make_episode, make_heap, run_trial
    from sfo_repro.sim import Simulator

    config = RunConfig(ENV, seed=3)
    log = read_run(serial_run, ["markov"])
    picks = log.groupby("trial")["success"].sum()
    trial = int(picks.idxmax())  # a trial that picks at least two objects (found, not assumed)
    k = min(2, int(picks.max()) - 1)
    assert k >= 1, picks.to_dict()
    full = log.query("trial == @trial").drop(columns=list(WALL_TIME_COLUMNS) + ["end_reason"])
    objects = load_object_set(config.spec.object_set)
    with Simulator() as sim:
        heap = make_heap(sim, config, trial, objects)
        episode = make_episode(sim, config, objects.objects, OraclePerception())
        rows, end = run_trial(episode, heap, MarkovPolicy(), seed=config.seed, trial=trial, timing=config.timing,
                              stop_after_picks=k)
        assert len(sim.remaining) == heap.n_objects - k
    part = pd.DataFrame([asdict(r) for r in rows])
    assert end == "stopped" and part.end_reason.iloc[-1] == "stopped"
    assert part.success.sum() == k and bool(part.success.iloc[-1])
    part = part.drop(columns=list(WALL_TIME_COLUMNS) + ["end_reason"])[list(full.columns)]
    # the rows as read_run types them (an empty min_radius is NaN there, None in the rows)
    part = part.astype(full.dtypes.to_dict())
    pd.testing.assert_frame_equal(part.reset_index(drop=True), full.iloc[:len(part)].reset_index(drop=True))


def _per_file_log(out):
    """The specification of read_run: every trial file read by pandas, the
    non-empty ones concatenated, sorted."""
    frames = [f for f in (pd.read_parquet(p) for p in sorted(out.glob("log/*/trial-*.parquet"))) if len(f)]
    df = pd.concat(frames, ignore_index=True)
    return df.sort_values(["policy", "trial", "attempt"], kind="stable").reset_index(drop=True)


def test_read_run_snapshot_equals_the_per_file_log_and_follows_every_change(serial_run, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(serial_run, out)
    (out / "log.parquet").unlink(missing_ok=True)
    first = read_run(out)
    assert (out / "log.parquet").exists()
    spec = _per_file_log(out)
    pd.testing.assert_frame_equal(spec.astype(first.dtypes), first, check_exact=True)
    pd.testing.assert_frame_equal(read_run(out), first, check_exact=True)  # from the snapshot
    # a trial removed: the snapshot's listing no longer matches, so it is rebuilt
    gone = sorted(out.glob("log/swap/trial-*.parquet"))[-1]
    gone.unlink()
    after = read_run(out)
    trial = int(gone.stem.split("-")[1])
    assert not ((after.policy == "swap") & (after.trial == trial)).any()
    assert len(after) == len(first) - int(((first.policy == "swap") & (first.trial == trial)).sum())
    # a corrupt snapshot is rebuilt, not trusted
    (out / "log.parquet").write_bytes(b"not parquet")
    pd.testing.assert_frame_equal(read_run(out), after, check_exact=True)
    # filters give the rows of the full log
    sub = read_run(out, ["markov"], 2)
    ref = after[(after.policy == "markov") & (after.trial < 2)].reset_index(drop=True)
    pd.testing.assert_frame_equal(sub, ref, check_exact=True)


def test_worker_pool_is_kept_across_runs_of_one_process(serial_run, tmp_path):
    """Two workers give the serial log exactly, from a fresh pool and from a
    kept one; start-up is paid once per process: a second run reuses the
    first's worker processes (their loaded object sets and kernels)."""
    from sfo_repro.run import parallel as runner

    runner.close_pool()
    first = tmp_path / "a"
    run_experiment(RunConfig(ENV, seed=3), ("markov",), 1, first, workers=2, progress=False)
    pool = runner._POOL["pool"]
    pids = set(pool._processes)
    # a freshly started pool gives the serial log exactly
    pd.testing.assert_frame_equal(_log(serial_run, ("markov",), 1), _log(first, ("markov",)))
    out = tmp_path / "b"
    run_experiment(RunConfig(ENV, seed=3), POLICIES, 3, out, workers=2, progress=False)
    assert runner._POOL["pool"] is pool and set(pool._processes) == pids
    # two workers (a kept pool) give the serial log exactly: the run test_two_workers_give_the_serial_log_exactly
    # made with the same arguments, now asserted here only
    pd.testing.assert_frame_equal(_log(serial_run), _log(out))
    runner.close_pool()
    assert "pool" not in runner._POOL
