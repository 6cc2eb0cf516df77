"""The cache policy's failure cache across trials (``--persist-cache``), and
what a run directory records about the perception it used."""

import json

import pandas as pd

from sfo_repro.policies import CachePolicy
from sfo_repro.run import WALL_TIME_COLUMNS, RunConfig, RunDir, TrialTask, read_run, run_experiment, run_persistent

ENV = "type"  # each object is ungraspable by one of the two cups: cache failures in every heap


class _Snapshots(CachePolicy):
    """A persistent cache policy that records its memory whenever a trial
    starts, and after every update (so the memory a trial ends with is known
    from the policy itself, not reconstructed from the log)."""

    def __init__(self):
        super().__init__(persist=True)
        self.before: list[dict] = []
        self.after: list[dict] = []
        self.last: dict = {}

    def reset(self) -> None:
        self.before.append(_memory(self))
        super().reset()
        self.after.append(_memory(self))

    def update(self, feedback) -> None:
        super().update(feedback)
        self.last = _memory(self)


def _memory(policy: CachePolicy) -> dict[str, set[int]]:
    return {g: set(k) for g, k in policy.masked.items() if k}


def _carrying_seed() -> tuple[int, _Snapshots, list]:
    """A root seed whose trial 0 ends with failures still in the cache, found
    by trying seeds (which seed does depends on the simulator and the CPU)."""
    for seed in range(12):
        policy = _Snapshots()
        config = RunConfig(ENV, seed=seed, persist_cache=True)
        first = list(run_persistent([TrialTask(config, 0, ("cache",))], policy))
        if policy.last and not first[0].errors:
            return seed, policy, first
    raise AssertionError("no seed in 0-11 leaves a failure in the cache after trial 0")


def test_persisted_cache_at_the_next_trial_holds_the_previous_trials_failures():
    seed, policy, first = _carrying_seed()
    carried = policy.last  # the memory trial 0 ended with
    failed = pd.DataFrame(first[0].rows["cache"])
    assert not failed["success"].all()  # a memory comes from failures
    assert policy.after[0] == {}  # nothing before the first trial
    config = RunConfig(ENV, seed=seed, persist_cache=True)
    second = list(run_persistent([TrialTask(config, 1, ("cache",))], policy))
    assert [r.trial for r in second] == [1] and not second[0].errors
    assert policy.before[1] == carried  # the memory trial 0 ended with ...
    assert policy.after[1] == carried  # ... is where trial 1 starts
    # without persistence trial 1 starts empty
    fresh = _Snapshots()
    fresh.persist = False
    list(run_persistent([TrialTask(RunConfig(ENV, seed=seed), 1, ("cache",))], fresh))
    assert fresh.after == [{}]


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


def test_persist_option_is_part_of_the_run_description():
    assert RunConfig(ENV).to_dict()["persist_cache"] is False
    assert RunConfig(ENV, persist_cache=True).to_dict()["persist_cache"] is True
    assert RunConfig(ENV).digest("h") != RunConfig(ENV, persist_cache=True).digest("h")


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

    monkeypatch.setattr("sfo_repro.run.run_experiment", fake_run_experiment)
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
