"""Per-heap results (sfo_repro/run/results.py): what they keep, that the
statistics computed from them are the statistics computed from the run
cache, that a stale file is refused, and the lab's path on a fresh clone:
``physical add`` then the statistics notebooks, simulating nothing (the same
at quick scale from a quick run's results: tests/test_readme.py, on its run of
the README's two commands)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from sfo_repro import SIM_VERSION
from sfo_repro.errors import SfoReproError, UserInputError
from sfo_repro.experiments import Execution, heap_results_of, recording, simulate
from sfo_repro.metrics import per_trial_table
from sfo_repro.paths import HEAP_RESULTS, REPO_ROOT, cache_dir
from sfo_repro.run.results import COLUMNS, REGENERATE, attempt_log, heap_results, read_results, write_results

SFO = os.path.join(os.path.dirname(sys.executable), "sfo-repro")
#: The object sets of the cache the tests run with (built once, shared read-only).
OBJECTS = cache_dir() / "objects"


def _log(outcomes: dict[tuple[str, int], str], end: dict[tuple[str, int], str]) -> pd.DataFrame:
    """A hand-made attempt log: ``outcomes[(policy, trial)]`` one S/F per attempt ('' = no attempt)."""
    rows = []
    for (policy, trial), seq in outcomes.items():
        base = dict(env="type", policy=policy, trial=trial, seed=0, heap=f"type:0:{trial}", n_objects=12,
                    perception="oracle", radius=0.015, min_radius=None, sim_version=SIM_VERSION)
        if not seq:
            rows.append({**base, "attempt": 0, "gripper": None, "success": None, "failure_mode": None,
                         "duration_s": None, "end_reason": "no_grasp"})
        for k, ch in enumerate(seq, start=1):
            rows.append({**base, "attempt": k, "gripper": "suction", "success": ch == "S",
                         "failure_mode": None if ch == "S" else "seal", "duration_s": 1.6,
                         "end_reason": end[(policy, trial)] if k == len(seq) else None})
    return pd.DataFrame(rows)


HAND = {("markov", 0): "SFFSFFF", ("markov", 1): "", ("swap", 0): "FSFFFFS", ("swap", 1): "SS"}
ENDS = {("markov", 0): "max_failures", ("swap", 0): "cleared", ("swap", 1): "cleared"}


def test_a_heap_row_keeps_the_counts_and_sequences_worked_by_hand():
    rows = heap_results(_log(HAND, ENDS), digest="d" * 16, variant=None, object_set="sfo-v2", object_set_hash="h")
    assert list(rows.columns) == list(COLUMNS)
    got = {(r.policy, r.trial): r for r in rows.itertuples()}
    m0, m1, s0 = got[("markov", 0)], got[("markov", 1)], got[("swap", 0)]
    assert (m0.successes, m0.attempts, list(m0.sequences), m0.outcomes, m0.end_reason) == (2, 7, [2, 3], "SFFSFFF",
                                                                                            "max_failures")
    assert m0.duration_s == pytest.approx(7 * 1.6) and m0.attempt_s == 1.6
    assert (m1.successes, m1.attempts, list(m1.sequences), m1.end_reason) == (0, 0, [], "no_grasp")
    assert np.isnan(m1.attempt_s)
    assert (s0.successes, list(s0.sequences)) == (2, [4])
    assert list(s0.failure_modes) == ["seal", None, "seal", "seal", "seal", "seal", None]
    assert rows["variant"].eq("").all() and rows["digest"].eq("d" * 16).all()


def test_the_expanded_log_gives_the_same_per_trial_table():
    log = _log(HAND, ENDS)
    back = attempt_log(heap_results(log, digest="d", variant=None, object_set="k", object_set_hash="h"))
    pd.testing.assert_frame_equal(per_trial_table(back), per_trial_table(log))
    assert back["attempt"].tolist() == log.sort_values(["policy", "trial", "attempt"])["attempt"].tolist()


def test_heaps_whose_attempts_take_different_times_are_refused():
    log = _log({("markov", 0): "SF"}, {("markov", 0): "cleared"})
    log.loc[1, "duration_s"] = 2.0
    with pytest.raises(UserInputError, match="different durations"):
        heap_results(log, digest="d", variant=None, object_set="k", object_set_hash="h")


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """Two policies x 3 heaps in ``egad`` (the fastest environment), simulated into a cache of its own,
    and the per-heap results file of that run."""
    cache = tmp_path_factory.mktemp("cache")
    OBJECTS.mkdir(parents=True, exist_ok=True)
    (cache / "objects").symlink_to(OBJECTS)
    mp = pytest.MonkeyPatch()
    mp.setenv("SFO_REPRO_CACHE", str(cache))
    with recording() as rec:
        log = simulate("egad", ["markov", "swap"], 3, Execution())
    path = write_results(heap_results_of(rec), cache / HEAP_RESULTS)
    mp.undo()
    return log, path, cache


def _cold(monkeypatch, tmp_path, results, name="cold"):
    cold = tmp_path / name
    cold.mkdir()
    (cold / "objects").symlink_to(OBJECTS)
    monkeypatch.setenv("SFO_REPRO_CACHE", str(cold))
    monkeypatch.setenv("SFO_REPRO_RESULTS", str(results))
    return cold


def test_the_paired_bootstrap_is_the_same_from_the_cache_and_from_the_file(tiny_run, monkeypatch, tmp_path):
    from sfo_repro import stats

    warm, path, _ = tiny_run
    cold = _cold(monkeypatch, tmp_path, path)
    from_file = simulate("egad", ["markov", "swap"], 3, Execution(runs_from="results"))
    assert not (cold / "runs").exists() and not (cold / "heaps").exists()  # nothing simulated
    pt_warm, pt_file = per_trial_table(warm), per_trial_table(from_file)
    pd.testing.assert_frame_equal(pt_file, pt_warm)
    for metric in ("mpph", "posp"):
        a, b, _ = stats.paired_values(pt_warm, metric, "egad", "markov", "swap")
        c, d, _ = stats.paired_values(pt_file, metric, "egad", "markov", "swap")
        x = stats.bootstrap_compare(a, b, np.random.default_rng(1), paired=True, n_resamples=500)
        y = stats.bootstrap_compare(c, d, np.random.default_rng(1), paired=True, n_resamples=500)
        assert (x.estimate, x.low, x.high) == (y.estimate, y.low, y.high)
    ta = stats.comparison_table(pt_warm, rng=np.random.default_rng(2), n_resamples=300)
    tb = stats.comparison_table(pt_file, rng=np.random.default_rng(2), n_resamples=300)
    pd.testing.assert_frame_equal(ta, tb)
    # a prefix of the file serves fewer heaps
    two = simulate("egad", ["swap"], 2, Execution(runs_from="results"))
    assert sorted(set(two["trial"])) == [0, 1] and set(two["policy"]) == {"swap"}


def test_a_stale_file_is_refused_in_one_line_naming_the_command(tiny_run, monkeypatch, tmp_path):
    _, path, _ = tiny_run
    old = read_results(path).assign(sim_version="4")
    stale = write_results(old, tmp_path / HEAP_RESULTS)
    _cold(monkeypatch, tmp_path, stale)
    with pytest.raises(SfoReproError) as err:
        simulate("egad", ["markov", "swap"], 3, Execution(runs_from="results"))
    msg = str(err.value)
    assert "\n" not in msg and f"`{REGENERATE}`" in msg and f"SIM_VERSION 4, this is {SIM_VERSION}" in msg
    # more heaps than the file holds: refused too, never simulated
    _cold(monkeypatch, tmp_path, path, "cold2")
    with pytest.raises(SfoReproError, match="make reproduce"):
        simulate("egad", ["markov", "swap"], 4, Execution(runs_from="results"))


def test_the_warm_cache_wins_over_the_file(tiny_run, monkeypatch):
    warm, _, cache = tiny_run
    monkeypatch.setenv("SFO_REPRO_CACHE", str(cache))
    monkeypatch.setenv("SFO_REPRO_RESULTS", str(cache / "absent.parquet"))
    got = simulate("egad", ["markov", "swap"], 3, Execution(runs_from="results"))
    pd.testing.assert_frame_equal(got, warm)


def _lab_csv(path):
    rows = ["policy,trial,attempt,success,n_objects"]
    for policy, seqs in (("markov", ("1001", "0011", "10")), ("swap", ("111", "1101", "11"))):
        for t, seq in enumerate(seqs):
            rows += [f"{policy},h{t},{k},{ch},4" for k, ch in enumerate(seq, start=1)]
    path.write_text("\n".join(rows) + "\n")


def test_the_per_heap_results_name_the_commit_that_wrote_them(quick_run):
    """Like every artefact, the per-heap results carry a provenance record and
    the manifest names its commit (the file had none, so its entry's commit was
    null)."""
    import json

    out, manifest = quick_run
    record = json.loads((out / "heap_results.provenance.json").read_text())
    entry = next(a for a in manifest["artefacts"] if a["path"] == HEAP_RESULTS)
    assert record["git"]["commit"] and entry["git"]["commit"] == record["git"]["commit"]
    assert record["full_scale"] is False and entry["git"]["full_scale"] is False  # the quick run


def test_statistics_from_the_results_are_the_statistics_of_the_simulation(quick_run, tmp_path):
    """--from-results on a cold cache rebuilds the quick run's tables byte for byte."""
    out, _ = quick_run
    cold = tmp_path / "cold"
    cold.mkdir()
    figs = tmp_path / "figs"
    env = {**os.environ, "SFO_REPRO_CACHE": str(cold), "SFO_REPRO_RESULTS": str(out / HEAP_RESULTS)}
    res = subprocess.run([SFO, "reproduce", "--from-results", "--quick", "--out", str(figs), "--no-progress",
                          "--only", "table2", "--only", "table3", "--only", "significance", "--only", "sensitivity",
                          "--only", "claims"],
                         env=env, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "[IPKernelApp]" not in res.stderr  # the kernels' own log (TCP warning) stays off the terminal
    assert not (cold / "runs").exists()
    # claims read notebook 08's sensitivity_long.csv (robustness): 08 runs from the results too
    for name in ("table2.csv", "table2_end_reasons.csv", "table3.csv", "table3_correlation.csv",
                 "significance.csv", "power.csv", "sensitivity_long.csv", "claims.csv"):
        assert (figs / name).read_bytes() == (out / name).read_bytes(), name


@pytest.mark.skipif(not (REPO_ROOT / "paper_figures" / HEAP_RESULTS).exists(),
                    reason=f"paper_figures/{HEAP_RESULTS} is written by `{REGENERATE}`")
def test_the_labs_two_commands_on_a_fresh_clone(tmp_path):
    """The README's commands exactly, in a fresh clone with a cold cache (no
    object sets, no runs): Fig. 5, significance and claims from the committed
    per-heap results, nothing simulated."""
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(REPO_ROOT), str(clone)], check=True, timeout=300)
    if not (clone / "paper_figures" / HEAP_RESULTS).exists():
        pytest.skip(f"paper_figures/{HEAP_RESULTS} is not committed")
    cold = tmp_path / "cold"
    cold.mkdir()
    env = {**os.environ, "SFO_REPRO_CACHE": str(cold), "PYTHONPATH": str(clone)}
    env.pop("SFO_REPRO_RESULTS", None)
    env.pop("SFO_REPRO_PHYSICAL_DIR", None)
    _lab_csv(clone / "lab_trials.csv")
    from sfo_repro.cli.physical import NEXT_COMMAND

    add = subprocess.run([SFO, "physical", "add", "lab_trials.csv"], cwd=clone, env=env, capture_output=True,
                         text=True, timeout=120)
    assert add.returncode == 0 and add.stderr.strip().endswith(NEXT_COMMAND), add.stderr
    res = subprocess.run(NEXT_COMMAND.replace("sfo-repro", SFO, 1).split(), cwd=clone, env=env,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    assert not (cold / "runs").exists() and not (cold / "heaps").exists() and not (cold / "objects").exists()


def test_the_readme_documents_every_column():
    text = (REPO_ROOT / "paper_figures" / "README.md").read_text()
    documented = [line.split("|")[1].strip().strip("`") for line in text.splitlines()
                  if line.startswith("| `")]
    assert documented == list(COLUMNS)
