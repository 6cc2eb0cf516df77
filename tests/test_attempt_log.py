import os

import numpy as np
import pandas as pd
import pytest

from sfo_repro.attempt_log import (
    COLUMNS, REQUIRED_COLUMNS, column_table_markdown, load_logs, read_attempt_log, template_csv,
    validate_files, write_parquet, write_template,
)
from sfo_repro.cli import main
from sfo_repro.errors import LogFormatError, UserInputError

HEADER = "policy,trial,attempt,success"


@pytest.fixture
def csv_file(tmp_path):
    def make(text, name="log.csv"):
        path = tmp_path / name
        path.write_bytes(text.encode("utf-8"))
        return path

    return make


def problems(path):
    return validate_files([path])


def test_valid_file_reads_typed(csv_file):
    f = csv_file(f"{HEADER},n_objects,extra\nmarkov,0,1,No,12,a\nmarkov,0,2,TRUE,12,b\nswap,3,1,yes,12,\n")
    assert problems(f) == []
    df = read_attempt_log(f)
    assert df["success"].tolist() == [False, True, True]
    assert df["trial"].dtype == np.int64 and df["attempt"].dtype == np.int64
    assert df["env"].tolist() == ["", "", ""]
    assert df["extra"].tolist() == ["a", "b", ""]  # unknown columns kept as read


def test_empty_file(csv_file):
    f = csv_file("")
    assert problems(f) == [
        f"{f}:1: column 'policy': the file is empty (0 bytes); the header must name "
        "policy, trial, attempt, success (got '')"]


def test_header_only(csv_file):
    f = csv_file(HEADER + "\n")
    assert problems(f) == [f"{f}:1: column 'policy': the header has no attempt rows after it (got '{HEADER}')"]


def test_missing_required_column_is_line_1(csv_file):
    f = csv_file("policy,trial,attempt\nmarkov,0,1\n")
    assert problems(f) == [
        f"{f}:1: column 'success': required column missing from the header (got 'policy,trial,attempt')"]


def test_semicolon_separated_file_gets_a_hint(csv_file):
    f = csv_file("policy;trial;attempt;success\nmarkov;0;1;1\n")
    assert all("';'-separated" in p for p in problems(f)) and len(problems(f)) == 4


def test_too_few_and_too_many_fields(csv_file):
    f = csv_file(f"{HEADER}\nmarkov,0,1\nmarkov,0,1,1,oops\n")
    assert problems(f) == [
        f"{f}:2: column 'success': the row has 3 fields but the header has 4 (got 'markov,0,1')",
        f"{f}:3: column '#5': the row has 5 fields but the header has 4 (got 'oops')",
    ]


@pytest.mark.parametrize("cells, expected", [
    ("markov, ,1,1", "column 'trial': empty; every row needs a value (a label such as 0 or h01) (got ' ')"),
    ("markov,0,-1,1", "column 'attempt': must be >= 0 (got '-1')"),
    ("markov,0,0,1", "column 'success': must be empty on attempt 0 (a trial with no attempts) (got '1')"),
    ("markov,0,1.5,1", "column 'attempt': not a whole number (got '1.5')"),
    ("markov,0,1,maybe", "column 'success': not a yes/no value; use 1/0, true/false or yes/no (got 'maybe')"),
    ("markov,0,1,", "column 'success': empty; every attempt needs a value (only an attempt-0 row, a trial "
                    "with no attempts, leaves it empty) (got '')"),
    (" ,0,1,1", "column 'policy': empty; every row needs a value (got ' ')"),
])
def test_bad_required_cells(csv_file, cells, expected):
    f = csv_file(f"{HEADER}\n{cells}\n")
    assert problems(f) == [f"{f}:2: {expected}"]


@pytest.mark.parametrize("value, expected", [
    ("0", "column 'duration_s': must be > 0 (got '0')"),
    ("fast", "column 'duration_s': not a finite number (got 'fast')"),
    ("inf", "column 'duration_s': not a finite number (got 'inf')"),
])
def test_bad_duration(csv_file, value, expected):
    f = csv_file(f"{HEADER},duration_s\nmarkov,0,1,1,{value}\nmarkov,0,2,1,12\n")
    assert problems(f) == [f"{f}:2: {expected}"]


def test_empty_optional_cell_is_allowed(csv_file):
    f = csv_file(f"{HEADER},duration_s,n_objects\nmarkov,0,1,1,,\n")
    assert problems(f) == []
    assert pd.isna(read_attempt_log(f)["duration_s"].iloc[0])


def test_duplicate_attempt_names_both_lines(csv_file):
    f = csv_file(f"{HEADER}\nmarkov,0,1,0\nmarkov,0,2,0\nmarkov,0,2,1\n")
    assert problems(f) == [
        f"{f}:4: column 'attempt': attempt 2 of trial (policy 'markov', trial 0) appears twice, "
        "on lines 3 and 4 (got '2')"]


def test_same_attempt_in_two_envs_is_not_a_duplicate(csv_file):
    f = csv_file(f"{HEADER},env\nmarkov,0,1,0,type\nmarkov,0,1,0,egad\n")
    assert problems(f) == []


def test_gap_in_attempt_numbering(csv_file):
    f = csv_file(f"{HEADER}\nmarkov,0,1,0\nmarkov,0,4,1\n")
    assert problems(f) == [
        f"{f}:3: column 'attempt': attempt 2..3 of trial (policy 'markov', trial 0) missing "
        "(jumps from 1 to 4) (got '4')"]


def test_numbering_must_start_at_1(csv_file):
    f = csv_file(f"{HEADER},env\nswap,2,2,1,type\n")
    assert problems(f) == [
        f"{f}:2: column 'attempt': numbering of trial (env 'type', policy 'swap', trial 2) starts at 2, "
        "not 1 (got '2')"]


def test_unsorted_rows_are_fine(csv_file):
    f = csv_file(f"{HEADER}\nmarkov,0,2,1\nmarkov,1,1,1\nmarkov,0,1,0\n")
    assert problems(f) == []


def test_more_successes_than_objects(csv_file):
    f = csv_file(f"{HEADER},n_objects\nmarkov,0,1,1,2\nmarkov,0,2,1,2\nmarkov,0,3,0,2\nmarkov,0,4,1,2\n")
    assert problems(f) == [
        f"{f}:5: column 'success': trial (policy 'markov', trial 0) has 3 successes, "
        "more than n_objects = 2 (got '1')"]


def test_n_objects_varying_within_a_trial(csv_file):
    f = csv_file(f"{HEADER},n_objects\nmarkov,0,1,0,12\nmarkov,0,2,1,11\nmarkov,0,3,1,\nmarkov,1,1,1,3\n")
    assert problems(f) == [
        f"{f}:3: column 'n_objects': varies within trial (policy 'markov', trial 0): 12 on line 2 (got '11')",
        f"{f}:4: column 'n_objects': varies within trial (policy 'markov', trial 0): 12 on line 2 (got '')",
    ]


def test_failure_mode_on_a_success(csv_file):
    f = csv_file(f"{HEADER},failure_mode\nmarkov,0,1,0,edge_contact\nmarkov,0,2,1,porous_surface\n")
    assert problems(f) == [
        f"{f}:3: column 'failure_mode': set on a successful attempt (leave it empty) (got 'porous_surface')"]


def test_quoted_newlines_keep_line_numbers(csv_file):
    f = csv_file(f'{HEADER},notes\nmarkov,0,1,0,"two\nlines"\nmarkov,0,2,x,\n\nmarkov,0,3,"a\nb\nc",\n')
    # line 2-3: first row, line 4: bad success, line 5 blank, line 6-8: a row starting on line 6
    assert problems(f) == [
        f"{f}:4: column 'success': not a yes/no value; use 1/0, true/false or yes/no (got 'x')",
        f"{f}:6: column 'success': not a yes/no value; use 1/0, true/false or yes/no (got 'a\\nb\\nc')",
    ]


def test_several_problems_reported_at_once_in_line_order(csv_file):
    f = csv_file(f"{HEADER},n_objects,failure_mode\n"
                 "markov,0,1,0,2,edge\n"     # 2 ok
                 "markov,0,3,1,2,x\n"        # 3 gap + failure_mode on success
                 "markov,0,3,1,3,\n"         # 4 duplicate + n_objects varies
                 ", ,1,1,1,\n"               # 5 empty policy, empty trial
                 "swap,0,1,1\n")             # 6 too few fields
    with pytest.raises(LogFormatError) as err:
        read_attempt_log(f)
    got = err.value.problems
    assert got == problems(f)
    assert [p.split(":")[1] for p in got] == ["3", "3", "4", "4", "5", "5", "6"]
    assert got[0].endswith("attempt 2 of trial (policy 'markov', trial 0) missing (jumps from 1 to 3) (got '3')")
    assert got[1].endswith("column 'failure_mode': set on a successful attempt (leave it empty) (got 'x')")
    assert "appears twice, on lines 3 and 4" in got[2] and "column 'n_objects': varies" in got[3]
    assert "column 'policy': empty" in got[4] and "column 'trial': empty" in got[5]
    assert got[6] == f"{f}:6: column 'n_objects': the row has 4 fields but the header has 6 (got 'swap,0,1,1')"


def test_blank_and_spreadsheet_empty_rows_are_skipped(csv_file):
    f = csv_file(f"{HEADER},notes,\r\nmarkov,0,1,1,,\r\n,,,,,\r\n\r\nmarkov,0,2,0,,\r\n")
    assert problems(f) == []
    assert len(read_attempt_log(f)) == 2


def test_bom_and_header_whitespace(csv_file):
    f = csv_file("\ufeff policy , trial,attempt ,success\nmarkov,0,1,1\n")
    assert problems(f) == []


def test_user_file_is_never_modified(csv_file):
    f = csv_file(f"{HEADER}\nmarkov,0,2,1\n")
    before, mtime = f.read_bytes(), os.stat(f).st_mtime_ns
    validate_files([f])
    with pytest.raises(LogFormatError):
        read_attempt_log(f)
    assert f.read_bytes() == before and os.stat(f).st_mtime_ns == mtime


def test_missing_path_is_user_input_error(tmp_path):
    with pytest.raises(UserInputError):
        validate_files([tmp_path / "nope.csv"])


# -- Parquet ----------------------------------------------------------------


def sim_frame(env="type", policy="markov", trials=2, attempts=3):
    rows = [dict(env=env, policy=policy, trial=t, attempt=a, success=a == attempts, duration_s=1.5,
                 n_objects=12, quality=0.5)
            for t in range(trials) for a in range(1, attempts + 1)]
    return pd.DataFrame(rows)


def test_write_parquet_round_trip_atomic_and_no_overwrite(tmp_path):
    path = write_parquet(sim_frame(), tmp_path / "run" / "part-0.parquet")
    assert sorted(p.name for p in path.parent.iterdir()) == ["part-0.parquet"]  # no temp left
    back = read_attempt_log(path)
    assert back["success"].tolist() == [False, False, True] * 2
    with pytest.raises(UserInputError, match="already exists"):
        write_parquet(sim_frame(), path)
    write_parquet(sim_frame(trials=3), path, overwrite=True)
    assert len(read_attempt_log(path)) == 9


def test_write_parquet_refuses_an_invalid_log(tmp_path):
    bad = sim_frame()
    bad.loc[4, "attempt"] = 7
    path = tmp_path / "bad.parquet"
    with pytest.raises(LogFormatError) as err:
        write_parquet(bad, path)
    assert not path.exists() and list(tmp_path.iterdir()) == []
    # Parquet rows: index + 2 stands in for the line (attempts of trial 1 are 1, 7, 3)
    trial = "trial (env 'type', policy 'markov', trial 1)"
    assert err.value.problems == [
        f"{path}:6: column 'attempt': attempt 4..6 of {trial} missing (jumps from 3 to 7) (got '7')",
        f"{path}:7: column 'attempt': attempt 2 of {trial} missing (jumps from 1 to 3) (got '3')",
    ]


def test_parquet_line_is_row_index_plus_2(tmp_path):
    df = sim_frame()
    df.loc[3, "duration_s"] = -1.0
    path = tmp_path / "x.parquet"
    write_parquet(df, path, validate=False)
    assert validate_files([path]) == [f"{path}:5: column 'duration_s': must be > 0 (got '-1.0')"]


def test_empty_parquet_file(tmp_path):
    path = tmp_path / "x.parquet"
    path.write_bytes(b"")
    assert validate_files([path]) == [f"{path}:1: column 'policy': the file is empty (0 bytes) (got '')"]
    path.write_bytes(b"not parquet at all")
    (msg,) = validate_files([path])
    assert msg.startswith(f"{path}:1: column '(file)': not a readable Parquet file")


# -- load_logs --------------------------------------------------------------


def test_load_logs_directory_csv_and_sorting(tmp_path, csv_file):
    run = tmp_path / "run"
    write_parquet(sim_frame(policy="swap").iloc[::-1], run / "a" / "swap.parquet")
    write_parquet(sim_frame(policy="markov"), run / "markov.parquet")
    (run / ".hidden.parquet").write_bytes(b"junk")
    (run / "partial.parquet.tmp").write_bytes(b"junk")
    f = csv_file(f"{HEADER}\nmarkov,0,2,1\nmarkov,0,1,0\n", name="phys.csv")
    df = load_logs([f, run])
    assert list(df.columns[:6]) == ["source", "env", "policy", "trial", "attempt", "success"]
    assert df["success"].dtype == bool and df.index.tolist() == list(range(len(df)))
    assert set(df["source"]) == {str(f), str(run)}
    phys = df[df["source"] == str(f)]
    assert phys["attempt"].tolist() == [1, 2] and phys["env"].tolist() == ["", ""]
    sim = df[df["source"] == str(run)]
    assert len(sim) == 12
    keys = list(zip(sim["env"], sim["policy"], sim["trial"], sim["attempt"]))
    assert keys == sorted(keys)


def test_load_logs_same_trial_in_two_files_of_a_directory(tmp_path):
    run = tmp_path / "run"
    write_parquet(sim_frame(trials=1), run / "a.parquet")
    write_parquet(sim_frame(trials=1), run / "b.parquet")
    with pytest.raises(LogFormatError) as err:
        load_logs([run])
    assert len(err.value.problems) == 3
    assert err.value.problems[0] == (
        f"{run / 'b.parquet'}:2: column 'attempt': attempt 1 of trial (env 'type', policy 'markov', trial 0) "
        f"is also on {run / 'a.parquet'}:2 (got '1')")


def test_load_logs_collects_problems_of_every_file(csv_file):
    a = csv_file(f"{HEADER}\nmarkov,0,1,x\n", name="a.csv")
    b = csv_file("", name="b.csv")
    with pytest.raises(LogFormatError) as err:
        load_logs([a, b])
    assert [p.split(":")[0] for p in err.value.problems] == [str(a), str(b)]


def test_empty_directory_is_user_error(tmp_path):
    with pytest.raises(UserInputError, match="no .parquet"):
        load_logs([tmp_path])


# -- the column table is the one source ------------------------------------


def test_column_table_and_template_derive_from_columns(tmp_path):
    table = column_table_markdown()
    for c in COLUMNS:
        assert f"| `{c.name}` | {c.type_text} | {'yes' if c.required else 'no'} |" in table
    assert REQUIRED_COLUMNS == ("policy", "trial", "attempt", "success")
    header = template_csv().splitlines()[0].split(",")
    assert header[:4] == list(REQUIRED_COLUMNS)
    assert header == [c.name for c in COLUMNS if c.group != "sim"]
    path = write_template(tmp_path / "template.csv")
    assert validate_files([path]) == []
    with pytest.raises(UserInputError):
        write_template(path)
    df = read_attempt_log(path)
    assert df["success"].tolist() == [False, False, True, True, False]
    assert df["attempt"].tolist() == [1, 2, 3, 1, 0]  # the last: a trial with no attempts
    assert df["trial"].tolist() == ["h01", "h01", "h01", "h01", "h02"]


# -- trial labels, any row order, trials with no attempts --------------------


def test_trial_labels_are_text_or_whole_numbers(csv_file):
    text = csv_file(f"{HEADER}\nmarkov,h01,2,1\nmarkov,2020-06-01-3,1,1\nmarkov,h01,1,0\n")
    assert problems(text) == []
    df = read_attempt_log(text)
    assert df["trial"].tolist() == ["h01", "2020-06-01-3", "h01"] and df["trial"].dtype == object
    numbers = csv_file(f"{HEADER}\nmarkov,10,1,1\nmarkov,2,1,1\n", name="n.csv")
    assert read_attempt_log(numbers)["trial"].dtype == np.int64
    # "007" is not written as a whole number: the file's labels stay text, 007 and 7 two heaps
    zeros = csv_file(f"{HEADER}\nmarkov,007,1,1\nmarkov,7,1,1\n", name="z.csv")
    assert read_attempt_log(zeros)["trial"].tolist() == ["007", "7"]
    # loaded together with an integer-labelled file, every label becomes text
    both = load_logs([text, numbers])
    assert set(both["trial"]) == {"h01", "2020-06-01-3", "10", "2"}
    assert both[both["trial"] == "h01"]["attempt"].tolist() == [1, 2]  # attempt order, whatever the row order


def test_text_labelled_trial_gaps_still_reported(csv_file):
    f = csv_file(f"{HEADER}\nmarkov,h01,3,1\nmarkov,h01,1,0\n")
    assert problems(f) == [f"{f}:2: column 'attempt': attempt 2 of trial (policy 'markov', trial h01) missing "
                           "(jumps from 1 to 3) (got '3')"]


def test_attempt_zero_is_a_trial_with_no_attempts(csv_file, capsys):
    f = csv_file(f"{HEADER},n_objects\nmarkov,h01,1,1,12\nmarkov,h02,0,,12\n")
    assert problems(f) == []
    assert main(["validate", str(f)]) == 0
    assert capsys.readouterr().out == f"{f}: OK (2 trials, 1 attempts)\n"
    df = read_attempt_log(f)
    assert df["attempt"].tolist() == [1, 0] and df["success"].tolist() == [True, False]
    bad = csv_file(f"{HEADER}\n"
                   "markov,h01,0,\n"   # 2 attempt 0 in a trial that has attempts
                   "markov,h01,1,1\n"  # 3
                   "markov,h02,0,0\n"  # 4 success given on attempt 0
                   "markov,h03,1,\n",  # 5 success empty on a real attempt
                   name="bad.csv")
    assert problems(bad) == [
        f"{bad}:2: column 'attempt': attempt 0 marks a trial with no attempts, but trial (policy 'markov', "
        "trial h01) has other rows (an attempt is on line 3) (got '0')",
        f"{bad}:4: column 'success': must be empty on attempt 0 (a trial with no attempts) (got '0')",
        f"{bad}:5: column 'success': empty; every attempt needs a value (only an attempt-0 row, a trial with no "
        "attempts, leaves it empty) (got '')",
    ]


def test_run_directory_is_read_once_with_or_without_its_snapshot(tmp_path):
    run = tmp_path / "R"
    (run / "log" / "circle").mkdir(parents=True)
    (run / "run.json").write_text("{}")
    write_parquet(sim_frame(), run / "log" / "circle" / "trial-00000.parquet")
    n = len(load_logs([run]))
    write_parquet(sim_frame(), run / "log.parquet")  # the runner's cache of the same rows
    assert len(load_logs([run])) == n and validate_files([run]) == []
    # the runner's row of a trial with no attempts: attempt 0, success and per-attempt cells null
    empty = pd.DataFrame([dict(env="type", policy="circle", trial=7, attempt=0, success=None, duration_s=None,
                               n_objects=12, quality=None)])
    write_parquet(empty, run / "log" / "circle" / "trial-00007.parquet")
    df = load_logs([run])
    assert len(df) == n + 1 and df.loc[df["trial"] == 7, "success"].tolist() == [False]


def test_cli_validate_exit_codes(csv_file, capsys):
    good = csv_file(f"{HEADER},env\nmarkov,0,1,1,a\nmarkov,1,1,1,a\nmarkov,1,1,1,b\n", name="good.csv")
    assert main(["validate", str(good)]) == 0
    assert capsys.readouterr().out == f"{good}: OK (3 trials, 3 attempts)\n"
    bad = csv_file(f"{HEADER}\nmarkov,0,1,x\nmarkov,0,3,1\n", name="bad.csv")
    assert main(["validate", str(good), str(bad)]) == 1
    captured = capsys.readouterr()
    err_lines = captured.err.splitlines()
    assert err_lines[:2] == [
        f"{bad}:2: column 'success': not a yes/no value; use 1/0, true/false or yes/no (got 'x')",
        f"{bad}:3: column 'attempt': attempt 2 of trial (policy 'markov', trial 0) missing (jumps from 1 to 3) "
        "(got '3')",
    ]
    assert "2 problem(s)" in err_lines[2]
    assert main(["validate", str(csv_file("", name="empty.csv"))]) == 1
    assert main(["validate", str(good.parent / "missing.csv")]) == 2


def test_runner_row_of_a_trial_with_no_attempts_is_valid_and_counts(tmp_path):
    from types import SimpleNamespace

    from sfo_repro.environments import get_env
    from sfo_repro.metrics import compute_metrics
    from sfo_repro.run import ATTEMPT_COLUMNS, no_attempt_row

    row = no_attempt_row(get_env("egad"), "swap", SimpleNamespace(n_objects=12), seed=0, trial=3,
                         perception_name="oracle", radius=0.015, min_radius=None)
    assert (row["attempt"], row["success"], row["n_objects"], row["end_reason"]) == (0, None, 12, "no_grasp")
    path = write_parquet(pd.DataFrame([row], columns=list(ATTEMPT_COLUMNS)), tmp_path / "trial-00003.parquet")
    other = write_parquet(sim_frame(env="egad", policy="swap", trials=1), tmp_path / "trial-00000.parquet")
    m = compute_metrics(load_logs([other, path])).iloc[0]
    # trial 0: S on its 3rd attempt of 12 objects; trial 3: nothing
    assert (m["n_trials"], m["n_attempts"], m["n_no_pick"]) == (2, 3, 1)
    assert m["posp"] == pytest.approx((1 / 12 + 0) / 2)


def test_every_simulated_column_is_documented_once():
    """The simulator's row (:class:`~sfo_repro.run.Attempt`) writes only
    documented columns, of the documented type, and every column documented as
    the simulator's is written: the column table stays the one source."""
    import dataclasses

    from sfo_repro.attempt_log import COLUMN_BY_NAME, COLUMNS
    from sfo_repro.run import Attempt

    kinds = {"bool": {"bool"}, "int": {"int", "label", "str"}, "float": {"float"}, "str": {"str", "label"}}
    written = {f.name: str(f.type).split(" ")[0] for f in dataclasses.fields(Attempt)}
    undocumented = sorted(set(written) - set(COLUMN_BY_NAME))
    assert not undocumented, f"Attempt writes undocumented columns {undocumented}"
    wrong = {n: (t, COLUMN_BY_NAME[n].type) for n, t in written.items() if COLUMN_BY_NAME[n].type not in kinds[t]}
    assert not wrong, wrong
    unwritten = sorted(c.name for c in COLUMNS if c.group == "sim" and c.name not in written)
    assert not unwritten, f"documented as the simulator's but never written: {unwritten}"
