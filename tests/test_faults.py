"""Runs that survive faults: a signal mid-run, damaged files of a run folder
and of the caches, two runs on one folder, a shared input built once.

Each test damages what a lab machine damages (a scheduler's SIGTERM, a file
truncated by a full disk, two terminals on one folder) and demands the log
of an undisturbed run, exactly (but ``wall_s``), with one line on stderr per
repaired file and no traceback.
"""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from sfo_repro.paths import REPO_ROOT, cache_dir
from sfo_repro.run import WALL_TIME_COLUMNS, RunConfig, read_run, run_experiment

ENV = "both"
POLICIES = ("markov", "swap")
SEED = 77
N = 3


def _log(out, policies=POLICIES, n=None):
    return read_run(out, policies, n).drop(columns=list(WALL_TIME_COLUMNS))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An undisturbed serial run of N heaps."""
    out = tmp_path_factory.mktemp("reference")
    assert not run_experiment(RunConfig(ENV, seed=SEED), POLICIES, N, out, progress=False).errors
    return out


def _simulate_cmd(out, workers=2, trials=N):
    return [sys.executable, "-m", "sfo_repro", "simulate", "--env", ENV, "--policy", ",".join(POLICIES),
            "--trials", str(trials), "--seed", str(SEED), "--workers", str(workers), "--out", str(out),
            "--no-progress"]


def _env():
    # this checkout first, the test session's cache (object sets already built)
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO_ROOT), os.environ.get("PYTHONPATH", "")]),
            "SFO_REPRO_CACHE": str(cache_dir())}


def _descendants(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (psutil if installed, else /proc)."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        try:
            return {c.pid for c in psutil.Process(pid).children(recursive=True)}
        except psutil.NoSuchProcess:
            return set()
    parent = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    out, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - out
        out |= frontier
    return out


def _alive(pid: int) -> bool:
    """Running (not gone, not a zombie waiting for its reaper)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def _wait_for(predicate, timeout, what):
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _stop_mid_run(out, signum):
    """Start a 2-worker simulate, send ``signum`` once a trial is finished;
    (exit code, stderr, the pids of its children at the signal)."""
    proc = subprocess.Popen(_simulate_cmd(out), env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: any((out / "done").glob("*/*.json")) or proc.poll() is not None, 300, "a finished trial")
        children = _descendants(proc.pid)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err, children


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="counts processes through /proc")
def test_sigterm_mid_run_stops_every_child_and_the_resume_gives_the_same_log(reference, tmp_path):
    out = tmp_path / "run"
    rc, err, children = _stop_mid_run(out, signal.SIGTERM)
    assert len(children) >= 2  # the two workers (and the resource tracker) were running
    assert rc == 128 + signal.SIGTERM
    lines = err.strip().splitlines()
    assert "Traceback" not in err
    assert lines[-1].startswith("sfo-repro simulate: stopped by SIGTERM; ")
    assert lines[-1].endswith(f"kept in {out}: run the same command again to resume")
    _wait_for(lambda: not any(_alive(p) for p in children), 10, "the children to exit")
    n_done = len(list((out / "done").glob("*/*.json")))
    assert 0 < n_done < N * len(POLICIES)  # stopped mid-run, something was kept
    done = subprocess.run(_simulate_cmd(out, workers=1), env=_env(), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"reused {n_done} finished trials" in done.stderr
    pd.testing.assert_frame_equal(_log(reference), _log(out))


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="counts processes through /proc")
def test_ctrl_c_while_the_workers_start_stops_every_child(tmp_path):
    proc = subprocess.Popen(_simulate_cmd(tmp_path / "run"), env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: len(_descendants(proc.pid)) >= 3 or proc.poll() is not None, 120, "the workers")
        children = _descendants(proc.pid)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGINT
    assert "Traceback" not in err and "stopped by SIGINT" in err.strip().splitlines()[-1]
    _wait_for(lambda: not any(_alive(p) for p in children), 10, "the children to exit")


def test_a_worker_exits_when_its_parent_is_killed(tmp_path):
    """SIGKILL cannot be caught: the workers notice their parent is gone."""
    code = ("from sfo_repro.run.parallel import worker_pool; import time; pool = worker_pool(2); "
            "[f.result() for f in [pool.submit(time.sleep, 0) for _ in range(4)]]; print('up', flush=True); "
            "time.sleep(600)")
    proc = subprocess.Popen([sys.executable, "-c", code], env=_env(), stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "up"
        children = _descendants(proc.pid)
        assert len(children) >= 2
        proc.kill()
        proc.wait()
        _wait_for(lambda: not any(_alive(p) for p in children), 10, "the orphaned workers to exit")
    finally:
        if proc.poll() is None:
            proc.kill()


def _copy_run(reference, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    (out / ".lock").unlink(missing_ok=True)
    return out


@pytest.mark.parametrize("damage", ["truncated", "missing", "marker"])
def test_a_damaged_finished_trial_is_rerun_with_one_line(reference, tmp_path, capsys, damage):
    out = _copy_run(reference, tmp_path)
    log, marker = out / "log" / "swap" / "trial-00002.parquet", out / "done" / "swap" / "trial-00002.json"
    if damage == "truncated":  # a full disk, a copy cut short
        log.write_bytes(log.read_bytes()[: log.stat().st_size // 2])
    elif damage == "missing":
        log.unlink()
    else:
        marker.write_text(marker.read_text()[:10])
    capsys.readouterr()
    summary = run_experiment(RunConfig(ENV, seed=SEED), POLICIES, N, out, progress=False)
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("sfo-repro:")]
    assert len(lines) == 1 and lines[0].startswith("sfo-repro: re-running trial 2 of swap: ")
    assert str(marker if damage == "marker" else log) in lines[0]
    assert (summary.n_run, summary.n_reused) == (1, N * len(POLICIES) - 1)
    pd.testing.assert_frame_equal(_log(reference), _log(out))


def test_a_damaged_trial_file_is_one_line_for_metrics_and_validate(reference, tmp_path, capsys):
    from sfo_repro.cli import main
    from sfo_repro.errors import UserInputError

    out = _copy_run(reference, tmp_path)
    log = out / "log" / "markov" / "trial-00001.parquet"
    log.write_bytes(log.read_bytes()[:100])
    for command in ("metrics", "validate"):
        capsys.readouterr()
        assert main([command, str(out)]) != 0
        err = capsys.readouterr().err
        assert "Traceback" not in err and str(log) in err.splitlines()[0]
    with pytest.raises(UserInputError, match=f"{log}: damaged trial file"):  # read_run without the repair
        read_run(out)


def test_a_truncated_heap_cache_entry_is_regenerated_with_one_line(reference, tmp_path, capsys):
    cache = tmp_path / "heaps"
    run_experiment(RunConfig(ENV, seed=SEED), ("markov",), 1, tmp_path / "first", heap_cache=cache, progress=False)
    entries = sorted(cache.rglob("*.json"))
    assert len(entries) == 2  # the placement and the coded heap of trial 0
    good = [e.read_text() for e in entries]
    for e in entries:
        e.write_text(e.read_text()[:40])
    capsys.readouterr()
    out = tmp_path / "second"
    assert not run_experiment(RunConfig(ENV, seed=SEED), ("markov",), 1, out, heap_cache=cache, progress=False).errors
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("sfo-repro:")]
    assert sorted(lines) == sorted(f"sfo-repro: regenerating damaged heap-cache entry {e}" for e in entries)
    assert [e.read_text() for e in entries] == good
    pd.testing.assert_frame_equal(_log(reference, ("markov",), 1), _log(out, ("markov",)))


def test_a_damaged_run_json_of_a_cached_run_folder_is_rewritten(reference, tmp_path, capsys):
    from sfo_repro.errors import UserInputError

    out = _copy_run(reference, tmp_path)
    good = (out / "run.json").read_text()
    (out / "run.json").write_text(good[:30])
    with pytest.raises(UserInputError, match="not readable JSON"):  # a user's --out: refused, never guessed
        run_experiment(RunConfig(ENV, seed=SEED), POLICIES, N, out, progress=False)
    summary = run_experiment(RunConfig(ENV, seed=SEED), POLICIES, N, out, progress=False, keyed=True)
    assert f"rewriting damaged {out / 'run.json'}" in capsys.readouterr().err
    assert (out / "run.json").read_text() == good and summary.n_run == 0


def test_two_simulates_on_one_folder_run_each_trial_once(reference, tmp_path):
    out = tmp_path / "run"
    procs = [subprocess.Popen(_simulate_cmd(out, workers=1, trials=1), env=_env(), stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    errs = [p.communicate(timeout=600)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errs
    # one waited for the other and reused all its trials
    ran = sorted(int(e.split(": ran ")[1].split()[0]) for e in errs)
    assert ran == [0, 1]
    assert sum("waiting for another run on" in e for e in errs) == 1
    pd.testing.assert_frame_equal(_log(reference, POLICIES, 1), _log(out))


def test_a_truncated_object_set_is_rebuilt_with_one_line(tmp_path, monkeypatch, capsys):
    from sfo_repro.objects import sets

    # a three-object set built from the cached sfo one: the rebuild path without a 2-minute build
    small = sets.make_set("small", sets.load_object_set("sfo").objects[:3])
    monkeypatch.setitem(sets.BUILDERS, "small", lambda progress=True: small)
    monkeypatch.setattr(sets, "SET_NAMES", (*sets.SET_NAMES, "small"))
    monkeypatch.setenv("SFO_REPRO_CACHE", str(tmp_path))
    monkeypatch.setattr(sets, "_MEMO", {})
    path = sets.cache_path("small")
    sets.load_object_set("small", progress=False)
    assert sets.read_object_set(path).hash == small.hash
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])  # a full disk
    monkeypatch.setattr(sets, "_MEMO", {})
    capsys.readouterr()
    again = sets.load_object_set("small", progress=False)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"sfo-repro: rebuilding object set 'small': {path} is damaged")
    assert again.hash == small.hash and sets.read_object_set(path).hash == small.hash


def test_an_object_set_is_built_by_one_process_while_the_others_wait(tmp_path):
    """A second process finds the builder's lock held, waits, and reads the
    builder's file instead of building the set again."""
    from sfo_repro.objects import sets
    from sfo_repro.paths import file_lock

    cache = tmp_path / "cache"
    env = {**_env(), "SFO_REPRO_CACHE": str(cache)}
    target = cache / "objects" / sets.cache_path("sfo").name
    lock = target.with_name(f".{target.name}.lock")
    lock.parent.mkdir(parents=True)
    code = "from sfo_repro.objects.sets import load_object_set as l; print(l('sfo').hash)"
    with file_lock(lock):  # this test is the builder
        proc = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        line = proc.stderr.readline()
        assert line.strip() == "sfo-repro: waiting for another process to build object set 'sfo'"
        shutil.copy(sets.cache_path("sfo"), target)  # the build's result, written atomically by a builder
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert out.strip() == sets.load_object_set("sfo").hash
    assert "building" not in err  # no build of its own


def test_a_cold_kernel_cache_is_compiled_by_one_worker_while_the_other_waits(tmp_path):
    """With no compiled planner kernel on disk, 2 workers of one run compile
    each kernel signature once (the first worker under the lock, the second
    loads its files), and the warm-up reaches every kernel a trial calls:
    numba reports each cache file saved exactly once."""
    from sfo_repro.planner.warmup import kernel_dispatchers

    env = {**_env(), "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "NUMBA_DEBUG_CACHE": "1"}
    cmd = _simulate_cmd(tmp_path / "run", workers=2, trials=2)
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    saved = [line.split("data saved to ", 1)[1] for line in proc.stdout.splitlines() if "data saved to " in line]
    assert saved and len(saved) == len(set(saved)), sorted(saved)
    kernels = {d.py_func.__name__ for d in kernel_dispatchers()}
    compiled = {Path(s.strip("'")).name.split(".")[1].split("-")[0] for s in saved}
    assert compiled == kernels


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="counts processes through /proc")
def test_sigterm_during_reproduce_ends_its_kernel_and_workers_without_a_traceback(tmp_path):
    """``reproduce`` stopped while a notebook's kernel runs its workers: the
    kernel is ended at the signal (before papermill closes its sockets, which
    made the kernel log a ZMQ traceback), its workers follow, one line says
    how to resume, exit 143."""
    cmd = [sys.executable, "-m", "sfo_repro", "reproduce", "--quick", "--out", str(tmp_path / "figures")]
    env = {**_env(), "SFO_REPRO_CACHE": str(tmp_path / "cache")}
    shutil.copytree(cache_dir() / "objects", tmp_path / "cache" / "objects")  # built already: start simulating at once
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:  # the kernel, its pool's 2 workers and their resource tracker
        _wait_for(lambda: len(_descendants(proc.pid)) >= 4 or proc.poll() is not None, 300, "the kernel's workers")
        children = _descendants(proc.pid)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err and "stopped by SIGTERM" in err.strip().splitlines()[-1], err
    _wait_for(lambda: not any(_alive(p) for p in children), 10, "the kernel and its workers to exit")
