"""Every command the README shows ("Using it", "Add your own trials") runs,
at a tiny size, so the README cannot rot.

:data:`TINY` maps each README command, exactly as printed, to the commands
that run it at a tiny size (fewer trials, a scratch folder, no browser).
The first test fails when the README and :data:`TINY` disagree, so a new
command in the README needs its tiny version here. The commands run in
README order in one scratch folder (the ``metrics`` command reads the run the
``simulate`` before it made) with the physical-trial folder redirected there,
so nothing in the repository is written.
"""

from __future__ import annotations

import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

import pytest

from sfo_repro.paths import REPO_ROOT

README = REPO_ROOT / "README.md"
#: The README sections whose code blocks are run.
SECTIONS = ("## Using it", "## Add your own trials")

SFO = "sfo-repro"
#: README command -> the tiny commands run for it ({tmp} is the scratch folder).
TINY: dict[str, list[str]] = {
    "sfo-repro --help": [f"{SFO} --help"],
    "sfo-repro simulate --env both --policy markov,cluster,circle,swap --trials 50 --workers 2 --out runs/both":
        [f"{SFO} simulate --env both --policy markov,cluster,circle,swap --trials 2 --workers 2 --out runs/both"],
    "sfo-repro metrics runs/both --json": [f"{SFO} metrics runs/both --json"],
    "sfo-repro simulate --env physical --policy cache,cluster --perception estimated --trials 20 --out runs/est":
        [f"{SFO} simulate --env physical --policy cache,cluster --perception estimated --trials 1 --out runs/est"],
    "sfo-repro simulate --env type --policy cache --trials 50 --persist-cache --out runs/p":
        [f"{SFO} simulate --env type --policy cache --trials 2 --persist-cache --out runs/p"],
    "sfo-repro simulate --env both --policy markov,swap --trials 50 --set sim.outcome.exec_position_std=0.004 --out runs/noise4":
        [f"{SFO} simulate --env both --policy markov,swap --trials 1 --set sim.outcome.exec_position_std=0.004 --out runs/noise4"],
    "sfo-repro train-embedding --out /tmp/weights":
        [f"{SFO} train-embedding --out {{tmp}}/weights --objects 12 --epochs 1 --views 2 --quiet"],
    "sfo-repro calibrate-planner --out /tmp/calibration.json":
        [f"{SFO} calibrate-planner --out {{tmp}}/calibration.json --heaps 1 --draws 1"],
    "sfo-repro train-gqcnn --out /tmp/gqcnn":
        [f"{SFO} train-gqcnn --out {{tmp}}/gqcnn --heaps 1 --heldout-heaps 1 --egad-heaps 0 --epochs 1 --quiet"],
    "sfo-repro simulate --env placement --policy learned,swap --trials 50 --workers 2 --out runs/learned":
        [f"{SFO} simulate --env placement --policy learned,swap --trials 1 --out runs/learned"],
    "sfo-repro train-learned --env placement --heaps 300 --out /tmp/learned":
        [f"{SFO} train-learned --env placement --heaps 2 --out {{tmp}}/learned --quiet"],
    "sfo-repro learning-curve --env placement --heldout-heaps 100 --workers 2 --out /tmp/curve":
        [f"{SFO} learning-curve --env placement --sizes 0,2 --heldout-heaps 1 --resamples 100 --out {{tmp}}/curve --quiet"],
    "sfo-repro render --env both --seed 3 --out heap.png": [f"{SFO} render --env both --seed 3 --out heap.png"],
    "sfo-repro objects info --set egad --json": [f"{SFO} objects info --set egad --json"],
    # the full quick reproduction is run once, by tests/test_notebooks.py's quick_run fixture,
    # with exactly this command line (QUICK_REPRODUCE); here it is only checked to be that
    "sfo-repro reproduce --quick --out /tmp/figs": [],
    "sfo-repro reproduce --only table2": [f"{SFO} reproduce --only table2 --quick --out {{tmp}}/figs-table2"],
    "sfo-repro shift old_table2.csv paper_figures/table2.csv":
        [f"cp {REPO_ROOT}/paper_figures/table2.csv old_table2.csv",
         f"{SFO} shift old_table2.csv {REPO_ROOT}/paper_figures/table2.csv"],
    "sfo-repro crosscheck --out /tmp/xcheck":
        [f"{SFO} crosscheck --out {{tmp}}/xcheck --trials 1 --envs type --resamples 100 --workers 1"],
    "make lab": [],  # started and stopped by test_make_lab_serves
    "make bench": [f"make -C {REPO_ROOT} bench BENCH_ARGS='--json --trials 1 --repeat 1 --envs egad --policies markov "
                   "--scaling-trials 0 --memory-trials 0 --bootstrap-trials 100 --bootstrap-resamples 100 --no-progress'"],
    "sfo-repro physical template --out my_trials.csv": [f"{SFO} physical template --out my_trials.csv"],
    "sfo-repro physical add my_trials.csv": ["FILL my_trials.csv", f"{SFO} physical add my_trials.csv"],
    "sfo-repro reproduce --only physical --only significance --only claims":
        [f"{SFO} reproduce --only physical --only significance --only claims --quick --out {{tmp}}/figs-own"],
}

#: The quick reproduction's command line as the README prints it (run by tests/test_notebooks.py).
QUICK_REPRODUCE = "sfo-repro reproduce --quick --out /tmp/figs"


def readme_commands() -> list[str]:
    """The commands of the README's :data:`SECTIONS` code blocks, in order,
    without comments, ``.venv/bin/`` prefixes or trailing blanks."""
    text = README.read_text()
    out = []
    for title in SECTIONS:
        start = text.index(title)
        nxt = text.find("\n## ", start + len(title))
        section = text[start:nxt if nxt >= 0 else None]
        for block in re.findall(r"```[a-z]*\n(.*?)```", section, flags=re.S):
            for line in block.splitlines():
                cmd = line.split("#", 1)[0].strip()
                if cmd:
                    out.append(cmd.removeprefix(".venv/bin/"))
    return out


def test_readme_shows_exactly_the_commands_tested():
    shown = readme_commands()
    assert len(shown) == len(set(shown)), "a README command is shown twice"
    assert set(shown) == set(TINY), (f"README only: {sorted(set(shown) - set(TINY))}; "
                                     f"tested only: {sorted(set(TINY) - set(shown))}")
    assert QUICK_REPRODUCE in shown


def _fill(path):
    """Replace the template's rows by two policies' trials, one heap
    labelled as a lab sheet would (the template's header is kept)."""
    header = path.read_text().splitlines()[0]
    cols = header.split(",")
    rows = []
    for policy, outcomes in (("markov", "0010110"), ("swap", "01111")):
        for trial in ("h01", "h02"):
            for k, ch in enumerate(outcomes, start=1):
                values = {"policy": policy, "trial": trial, "attempt": str(k), "success": ch, "n_objects": "4"}
                rows.append(",".join(values.get(c, "") for c in cols))
    path.write_text("\n".join([header, *rows]) + "\n")


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("readme")
    (tmp / "physical").mkdir()
    return tmp


def _env(tmp):
    env = dict(os.environ)
    env["SFO_REPRO_PHYSICAL_DIR"] = str(tmp / "physical")
    env["PATH"] = f"{os.path.dirname(sys.executable)}{os.pathsep}{env.get('PATH', '')}"
    return env


@pytest.mark.parametrize("command", list(TINY))
def test_readme_command_runs(command, workspace, request):
    """Each command exits 0. The last two are the lab's path (``physical add``,
    then :data:`~sfo_repro.cli.physical.NEXT_COMMAND`); the second runs on a
    cold cache from the quick run's per-heap results, as on a fresh clone, and
    simulates nothing (one run of the lab's commands serves this test and that
    property)."""
    from sfo_repro.cli.physical import NEXT_COMMAND
    from sfo_repro.paths import HEAP_RESULTS

    env = _env(workspace)
    if command == NEXT_COMMAND:
        out, _ = request.getfixturevalue("quick_run")
        cold = workspace / "cold"
        cold.mkdir()
        env.update(SFO_REPRO_CACHE=str(cold), SFO_REPRO_RESULTS=str(out / HEAP_RESULTS))
    for line in TINY[command]:
        line = line.format(tmp=workspace)
        if line.startswith("FILL "):
            _fill(workspace / line.split(" ", 1)[1])
            continue
        res = subprocess.run(line, shell=True, cwd=workspace, env=env, capture_output=True, text=True,
                             timeout=900)
        assert res.returncode == 0, f"{line}\n{res.stdout[-2000:]}\n{res.stderr[-3000:]}"
        if " metrics " in line and "--json" in line:
            out = json.loads(res.stdout)
            rows = out if isinstance(out, list) else out.get("rows", out)
            assert rows, res.stdout
    if command.startswith("sfo-repro physical add"):
        assert (workspace / "physical" / "my_trials.csv").exists()
        assert res.stderr.strip().endswith(f"now run: {NEXT_COMMAND}")
        assert NEXT_COMMAND in TINY
    if command == NEXT_COMMAND:
        # a simulation creates its run folder and caches its heaps before its first trial
        assert not (cold / "runs").exists() and not (cold / "heaps").exists()
        import pandas as pd

        claims = pd.read_csv(workspace / "figs-own" / "claims.csv")
        assert claims["data"].astype(str).str.contains("my_trials.csv").any()


def test_make_lab_serves(workspace):
    """`make lab` starts JupyterLab (here without a browser, on a free port) and is stopped."""
    cmd = ["make", "-C", str(REPO_ROOT), "lab",
           "LAB_ARGS=--no-browser --ServerApp.port=0 --IdentityProvider.token=readme-test --ServerApp.root_dir="
           + str(REPO_ROOT)]
    proc = subprocess.Popen(cmd, env=_env(workspace), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(ln) for ln in proc.stdout] + [lines.put(None)], daemon=True).start()
    seen = []
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            try:
                line = lines.get(timeout=max(0.1, deadline - time.time()))
            except queue.Empty:
                break
            if line is None:
                break
            seen.append(line)
            # Jupyter Server prints the URL with the token masked ("token=...") when the token was given
            if "http://" in line and "/lab" in line:
                break
        assert any("http://" in ln and "/lab" in ln for ln in seen), "".join(seen[-30:])
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
    shutil.rmtree(workspace / "lab", ignore_errors=True)


def test_results_block_is_generated_from_the_committed_artefacts():
    """Every count and range of the README's results block is what
    paper_figures/claims.csv and sensitivity_long.csv give (regenerate it with
    ``python -m sfo_repro.report.readme`` after regenerating the artefacts)."""
    from sfo_repro.report import readme

    assert readme.current_block(README) == readme.artefact_block(REPO_ROOT / "paper_figures"), (
        "README.md's results block is stale: run python -m sfo_repro.report.readme")


def test_results_block_counts_and_flips_hand_computed():
    import pandas as pd

    from sfo_repro.report import readme

    claims = pd.DataFrame({"id": ["II-type-sfr-swap", "II-type-mpph-swap", "VI-egad-reliability-swap"],
                           "direction": ["reproduced", "reproduced", "not reproduced"],
                           "magnitude": ["inconclusive", "not reproduced", "not applicable"],
                           "ours": [-1.0, 200.0, 0.2], "ci_low": [-1.5, 150.0, 0.1], "ci_high": [-0.5, 250.0, 0.3],
                           "paper_value": [-0.963, 65.0, 0.85], "effect_ratio": [1.04, 3.08, float("nan")]})
    long = pd.DataFrame({"id": ["II-type-sfr-swap"] * 3 + ["II-type-mpph-swap"] * 3,
                         "claim": ["a"] * 3 + ["b"] * 3,
                         "variant": ["default", "depth_noise_on", "seal_5pct"] * 2,
                         "direction": ["reproduced", "not reproduced", "reproduced",
                                       "reproduced", "inconclusive", "reproduced"],
                         "n_trials": 50})
    block = readme.results_block(claims, long)
    assert "| reproduced | inconclusive | 1 |" in block and "| not reproduced | not applicable | 1 |" in block
    assert "3 claims in all." in block
    assert "our MPPH gain over Markov is 3.08x the paper's, our SFR gain 1.04x" in block
    assert "- **Direction not reproduced** (1): `VI-egad-reliability-swap`." in block
    assert "0 of 2 claims keep their direction verdict" in block
    assert "`depth_noise_on`: 2 claims change their direction verdict (1 to inconclusive, 1 to not reproduced)" in block
    assert "`seal_5pct`: no claim changes its direction verdict." in block


def test_physical_and_perception_bullets_hand_computed():
    import pandas as pd

    from sfo_repro.report import readme

    fig5 = pd.DataFrame({"policy": ["markov", "cluster", "cache", "swap"], "n_trials": [10, 10, 10, 10],
                         "n_no_pick": [7, 0, 0, 1], "mpph": [3.0, 90.0, 90.0, 40.0], "reliability": [0.05, 0.3, 0.3, 0.2]})
    claims = pd.DataFrame({"id": ["VII-reliability-markov"], "ci_low": [0.01], "ci_high": [0.09],
                           "paper_value": [0.27]})
    (line,) = readme.physical_lines(fig5, claims)
    assert "Markov reliability 0.050 [0.010, 0.090] against the paper's 27%, picking in 3 of 10 heaps" in line
    assert "best in MPPH: cluster and cache (90.0); swap 40.0" in line
    seg = pd.DataFrame({"env": ["type", "egad", "physical", "type"], "stage": ["fresh heap"] * 3 + ["after picks"],
                        "mean_iou": [0.80, 0.90, 0.60, 0.10], "over_rate": [0.10, 0.30, 0.50, 0.99]})
    ret = pd.DataFrame({"split": ["held_out", "train"], "top1": [0.25, 0.9]})
    deficit = pd.DataFrame({"env": ["type"], "policy": ["cluster"], "deficit_oracle": [-0.05],
                            "deficit_oracle_low": [-0.08], "deficit_oracle_high": [-0.02], "paper_deficit": [-0.11],
                            "answer": ["deficit shrinks"]})
    (line,) = readme.perception_lines(seg, ret, deficit)
    # the after-picks row and the physical set stay out of the simulated range
    assert "mean IoU of 0.80-0.90 on fresh type, egad heaps (0.60 on the physical set)" in line
    assert "over-segmenting 10-30 % of objects" in line and "first 25 % of the time" in line
    assert "type -0.050 [-0.080, -0.020] (the paper's Table II: -0.11 to -0.11)" in line
    assert line.endswith("with estimated segmentation instead: deficit shrinks.")


def test_readme_states_no_claims_count_outside_the_generated_block():
    """The results section's prose outside the block types no verdict count
    (the counts live in the generated block only)."""
    from sfo_repro.report import readme

    text = README.read_text()
    section = text[text.index("## Results"):text.index("## How long it takes")]
    outside = section.replace(readme.current_block(README), "")
    assert not re.search(r"\b\d+ (of \d+ )?claims\b", outside), re.findall(r"[^.]*\b\d+ (?:of \d+ )?claims\b", outside)


def test_learned_bullet_hand_computed():
    import pandas as pd

    from sfo_repro.report import readme

    own = pd.DataFrame({"training_heaps": [300] * 4, "metric": ["sfr", "mpph", "sfr", "mpph"],
                        "env": ["type", "type", "egad", "egad"],
                        "verdict": ["inconclusive", "swap better", "learned better", "swap better"]})
    causes = pd.DataFrame({"objects": ["all", "all", "seen", "all"], "cause": ["placement", "placement", "placement", "geometric"],
                           "auc_correction": [0.51, 0.56, 0.99, 0.7]})
    (line,) = readme.learned_lines(own, causes)
    assert "after 300 training heaps" in line and "not a claim of the paper" in line
    assert "SFR: inconclusive in 1 (type), learned better in 1 (egad); MPPH: swap better in 2 (type, egad)." in line
    assert "by cause: geometric 0.70, placement 0.51-0.56 (0.5" in line  # the 'seen' split stays out
