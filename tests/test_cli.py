"""Every command: `--help` explains, and bad input gives one line on stderr,
a non-zero exit and no traceback."""

import argparse
import subprocess
import sys

import pytest

from sfo_repro.cli import COMMAND_MODULES, build_parser


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "sfo_repro", *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def test_every_command_module_is_registered_with_help():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    registered = set(sub.choices)
    built = {m.replace("_", "-") for m in COMMAND_MODULES} | set(COMMAND_MODULES)
    assert registered <= built
    for name, p in sub.choices.items():
        assert p.description, name
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):  # nested actions: each must say what it does
                assert all(c.help for c in action._choices_actions), name
            elif action.dest != "help":
                assert action.help, f"{name} {action.option_strings or action.dest} has no help text"


BAD_INPUTS = [
    ("simulate", "--env", "nowhere", "--policy", "markov", "--trials", "1", "--out", "x"),
    ("simulate", "--env", "both", "--policy", "greedy", "--trials", "1", "--out", "x"),
    ("simulate", "--env", "both", "--policy", "markov", "--trials", "1", "--seed", "-3", "--out", "x"),
    ("simulate", "--env", "both", "--policy", "markov", "--trials", "0", "--out", "x"),
    ("simulate", "--env", "both", "--policy", "markov", "--trials", "1", "--out", "/proc/no/such/dir"),
    ("render", "--env", "nowhere", "--seed", "1", "--out", "x.png"),
    ("render", "--env", "both", "--seed", "-1", "--out", "x.png"),
    ("render", "--env", "both", "--seed", "1", "--out", "/proc/no/such/dir/x.png"),
    ("objects", "info", "--set", "nothing"),
    ("objects", "export", "--set", "nothing", "--out", "x"),
    ("metrics", "/no/such/file.csv"),
    ("validate", "/no/such/file.csv"),
    ("reproduce", "--only", "table9", "--out", "x"),
    ("physical", "add", "/no/such/file.csv"),
    ("nonsense-command",),
]

#: Runs every BAD_INPUTS case in a child forked from one interpreter that has
#: imported what the parser needs, each child then doing what
#: ``python -m sfo_repro ARGS`` does (``sys.exit(main())``, an uncaught exception
#: printing its traceback, atexit handlers run) with its own cwd and stderr file.
#: What starting the interpreter and importing prints to stderr is the parent's
#: stderr, held to be empty for every case.
_DRIVER = """
import json, os, sys
cases = json.loads(sys.argv[1])
from sfo_repro.cli import build_parser, main
build_parser()
sys.stderr.flush()
for args, cwd in cases:
    pid = os.fork()
    if pid == 0:
        os.chdir(cwd)
        err = os.open(os.path.join(cwd, "stderr.txt"), os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.dup2(err, 2)
        os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
        sys.exit(main(args))
    _, status = os.waitpid(pid, 0)
    with open(os.path.join(cwd, "returncode.txt"), "w") as f:
        f.write(str(os.waitstatus_to_exitcode(status)))
"""


@pytest.fixture(scope="module")
def bad_input_runs(tmp_path_factory):
    """args -> (exit code, stderr) of every BAD_INPUTS case, from one interpreter start
    (15 starts of `python -m sfo_repro` cost ~2 s each, mostly the parser's imports)."""
    import json

    dirs = [tmp_path_factory.mktemp("bad") for _ in BAD_INPUTS]
    driver = subprocess.run([sys.executable, "-c", _DRIVER, json.dumps([[list(a), str(d)] for a, d in
                                                                         zip(BAD_INPUTS, dirs)])],
                            capture_output=True, text=True, timeout=600)
    assert driver.returncode == 0 and driver.stderr == "", driver.stderr
    return {a: (int((d / "returncode.txt").read_text()), (d / "stderr.txt").read_text())
            for a, d in zip(BAD_INPUTS, dirs)}


@pytest.mark.parametrize("args", BAD_INPUTS)
def test_bad_input_is_one_line_no_traceback(args, bad_input_runs):
    returncode, stderr = bad_input_runs[args]
    assert returncode != 0
    assert "Traceback" not in stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert "error" in lines[0]


def test_top_level_help_lists_commands():
    res = run("--help")
    assert res.returncode == 0
    for cmd in ("simulate", "metrics", "validate", "reproduce", "physical", "objects", "render"):
        assert cmd in res.stdout


def test_simulate_exports_a_valid_csv_and_never_overwrites(tmp_path):
    out, csv = tmp_path / "run", tmp_path / "log.csv"
    res = run("simulate", "--env", "both", "--policy", "markov", "--trials", "1", "--out", str(out),
              "--csv", str(csv), "--no-progress")
    assert res.returncode == 0, res.stderr
    from sfo_repro.attempt_log import read_attempt_log
    from sfo_repro.run import read_run

    log = read_attempt_log(csv)
    assert len(log) == len(read_run(out)) > 0
    before = csv.read_bytes()
    again = run("simulate", "--env", "both", "--policy", "markov", "--trials", "1", "--out", str(out),
                "--csv", str(csv), "--no-progress")
    assert again.returncode == 2 and "exists" in again.stderr and csv.read_bytes() == before


def test_writable_dir_creates_and_refuses_files(tmp_path):
    from sfo_repro.errors import UserInputError
    from sfo_repro.paths import writable_dir

    assert writable_dir(tmp_path / "a" / "b").is_dir()
    assert list((tmp_path / "a" / "b").iterdir()) == []  # the probe is gone
    (tmp_path / "f").write_text("x")
    with pytest.raises(UserInputError, match="not a folder"):
        writable_dir(tmp_path / "f")
    with pytest.raises(UserInputError, match="cannot write"):
        writable_dir("/proc/no/such/dir")


def test_metrics_reads_a_run_directory_once(tmp_path):
    # the repro of the double count: simulate, then metrics on the run directory; read_run has
    # written the log.parquet cache by then, and its rows must not add to the per-trial files'
    import json

    import pandas as pd

    from sfo_repro.metrics import compute_metrics
    from sfo_repro.run import read_run

    out = tmp_path / "R"
    res = run("simulate", "--env", "placement", "--policy", "circle", "--trials", "2", "--seed", "4",
              "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    log = read_run(out)  # writes (or refreshes) R/log.parquet
    assert (out / "log.parquet").exists()
    got = run("metrics", str(out), "--json")
    assert got.returncode == 0, got.stderr
    (rec,) = json.loads(got.stdout)
    expected = compute_metrics(log.assign(source=str(out)))
    assert rec["n_trials"] == 2 and rec["n_attempts"] == int(expected["n_attempts"].iloc[0])
    assert rec["n_attempts"] == int((pd.to_numeric(log["attempt"]) > 0).sum())
