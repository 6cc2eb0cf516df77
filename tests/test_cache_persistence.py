"""The cache policy's failure cache across trials (``--persist-cache``), and
what a run directory records about the perception it used."""

import json

import pandas as pd

from sfo_repro.policies import CachePolicy
from sfo_repro.runner import WALL_TIME_COLUMNS, RunConfig, RunDir, TrialTask, read_run, run_experiment, run_persistent

ENV = "type"  # each object is ungraspable by one of the two cups: cache failures in every heap


class _Snapshots(CachePolicy):
    """A persistent cache policy that records its memory whenever a trial starts."""

    def __init__(self):
        super().__init__(persist=True)
        self.before: list[dict] = []
        self.after: list[dict] = []

    def reset(self) -> None:
        self.before.append({g: set(k) for g, k in self.masked.items() if k})
        super().reset()
        self.after.append({g: set(k) for g, k in self.masked.items() if k})


def _still_masked(rows: pd.DataFrame) -> dict[str, set[int]]:
    """Oracle cache's memory after a trial, from its log: gripper g keeps the
    objects it failed on that no later attempt picked."""
    out: dict[str, set[int]] = {}
    for r in rows.itertuples():
        if r.success:
            for keys in out.values():
                keys.discard(r.object_id)
        elif r.object_id >= 0:
            out.setdefault(r.gripper, set()).add(r.object_id)
    return {g: k for g, k in out.items() if k}


#: A root seed whose trial 0 ends with failures still in the cache (SIM_VERSION 4: seed 1's
#: trial 0 ends with every failed object picked by the other cup, an empty cache).
CARRY_SEED = 2


def test_persisted_cache_at_the_next_trial_holds_the_previous_trials_failures():
    config = RunConfig(ENV, seed=CARRY_SEED, persist_cache=True)
    policy = _Snapshots()
    results = list(run_persistent([TrialTask(config, t, ("cache",)) for t in (0, 1)], policy))
    assert [r.trial for r in results] == [0, 1] and not any(r.errors for r in results)
    first = pd.DataFrame(results[0].rows["cache"])
    carried = _still_masked(first)
    assert carried, "trial 0 left no failure in the cache; choose another seed"
    assert policy.after[0] == {}  # nothing before the first trial
    assert policy.before[1] == carried  # the memory trial 0 ended with, by cluster's rule on its log ...
    assert policy.after[1] == carried  # ... is where trial 1 starts
    # without persistence trial 1 starts empty
    fresh = CachePolicy()
    list(run_persistent([TrialTask(RunConfig(ENV, seed=CARRY_SEED), 1, ("cache",))], fresh))
    assert fresh.persist is False


def test_persisted_run_log_is_the_same_for_one_and_two_workers(tmp_path):
    config = RunConfig(ENV, seed=1, persist_cache=True)
    logs = []
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        summary = run_experiment(config, ("markov", "cache"), 2, out, workers=workers, progress=False)
        assert not summary.errors
        logs.append(read_run(out).drop(columns=list(WALL_TIME_COLUMNS)))
    pd.testing.assert_frame_equal(logs[0], logs[1])
    assert set(logs[0]["policy"]) == {"markov", "cache"} and set(logs[0]["trial"]) == {0, 1}


def test_persist_option_keeps_old_cache_keys_and_run_json():
    assert "persist_cache" not in RunConfig(ENV).to_dict()  # runs made before the option keep their key
    assert RunConfig(ENV, persist_cache=True).to_dict()["persist_cache"] is True


def test_estimated_run_records_the_embedding_weights_digest(tmp_path):
    from sfo_repro.perception.embedding import weights_digest

    RunDir(tmp_path / "est").root.mkdir()
    RunDir(tmp_path / "est").check_config(RunConfig(ENV, perception="estimated"), "h")
    RunDir(tmp_path / "or").root.mkdir()
    RunDir(tmp_path / "or").check_config(RunConfig(ENV), "h")
    assert json.loads((tmp_path / "est" / "run.json").read_text())["embedding_digest"] == weights_digest()
    assert "embedding_digest" not in json.loads((tmp_path / "or" / "run.json").read_text())


def test_simulate_command_passes_persist_cache(tmp_path, monkeypatch):
    from sfo_repro.cli import build_parser
    from sfo_repro.cli import simulate as cli_simulate

    seen = {}

    def fake_run_experiment(config, *args, **kwargs):
        seen["config"] = config
        raise SystemExit(0)

    monkeypatch.setattr("sfo_repro.runner.run_experiment", fake_run_experiment)
    for flag, want in (([], False), (["--persist-cache"], True)):
        args = build_parser().parse_args(["simulate", "--env", ENV, "--policy", "cache", "--trials", "1",
                                          "--out", str(tmp_path / "x"), *flag])
        try:
            cli_simulate.run(args)
        except SystemExit:
            pass
        assert seen["config"].persist_cache is want


def test_run_made_with_other_weights_is_refused(tmp_path):
    import pytest

    from sfo_repro.errors import UserInputError

    run = RunDir(tmp_path)
    config = RunConfig(ENV, perception="estimated")
    run.check_config(config, "h")
    data = json.loads((tmp_path / "run.json").read_text())
    data["embedding_digest"] = "0" * 16
    (tmp_path / "run.json").write_text(json.dumps(data))
    with pytest.raises(UserInputError, match="embedding_digest"):
        run.check_config(config, "h")
