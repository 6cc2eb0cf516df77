"""``sfo-repro physical add / template / list`` (run against a temporary
folder through ``--dir``; the repository's data/physical/ is never touched)."""

from pathlib import Path

import pytest

from sfo_repro.attempt_log import template_csv
from sfo_repro.cli import main

GOOD = "policy,trial,attempt,success,duration_s\nmarkov,0,1,0,12\nmarkov,0,2,1,12\nswap,0,1,1,12\n"
BAD = "policy,trial,attempt,success\nmarkov,0,1,maybe\nmarkov,0,3,1\n"


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_add_valid_copies_byte_for_byte(tmp_path, capsys):
    src = _write(tmp_path / "lab.csv", GOOD)
    dest_dir = tmp_path / "physical"
    assert main(["physical", "--dir", str(dest_dir), "add", str(src)]) == 0
    assert (dest_dir / "lab.csv").read_bytes() == src.read_bytes()
    assert "2 trials, 3 attempts" in capsys.readouterr().err
    assert main(["physical", "--dir", str(dest_dir), "add", str(src), "--name", "second"]) == 0
    assert (dest_dir / "second.csv").read_bytes() == src.read_bytes()
    assert sorted(p.name for p in dest_dir.iterdir()) == ["lab.csv", "second.csv"]  # no temporary left


def test_add_invalid_reports_every_problem_and_copies_nothing(tmp_path, capsys):
    src = _write(tmp_path / "bad.csv", BAD)
    dest_dir = tmp_path / "physical"
    assert main(["physical", "--dir", str(dest_dir), "add", str(src)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err[0] == f"{src}:2: column 'success': not a yes/no value; use 1/0, true/false or yes/no (got 'maybe')"
    assert err[1].startswith(f"{src}:3: column 'attempt': attempt 2 of ")
    assert err[-1] == "sfo-repro physical: 2 problem(s) found"
    assert not dest_dir.exists() or not any(dest_dir.iterdir())


def test_add_refuses_an_existing_name(tmp_path, capsys):
    dest_dir = tmp_path / "physical"
    dest_dir.mkdir()
    existing = _write(dest_dir / "lab.csv", "keep me")
    src = _write(tmp_path / "lab.csv", GOOD)
    assert main(["physical", "--dir", str(dest_dir), "add", str(src)]) == 2
    err = capsys.readouterr().err
    assert str(existing) in err and "not overwriting" in err
    assert existing.read_text() == "keep me"
    assert sorted(p.name for p in dest_dir.iterdir()) == ["lab.csv"]


def test_add_refuses_non_csv_and_path_names(tmp_path, capsys):
    src = _write(tmp_path / "lab.txt", GOOD)
    assert main(["physical", "--dir", str(tmp_path / "p"), "add", str(src)]) == 2
    good = _write(tmp_path / "lab.csv", GOOD)
    assert main(["physical", "--dir", str(tmp_path / "p"), "add", str(good), "--name", "../x.csv"]) == 2
    assert "plain file name" in capsys.readouterr().err


def test_template_writes_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "t.csv"
    assert main(["physical", "template", "--out", str(out)]) == 0
    assert out.read_text() == template_csv()
    out.write_text("mine")
    assert main(["physical", "template", "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert out.read_text() == "mine"


def test_list_shows_status_of_each_file(tmp_path, capsys):
    d = tmp_path / "physical"
    d.mkdir()
    _write(d / "template.csv", template_csv())
    _write(d / "example_simulated.csv", GOOD)
    _write(d / "lab.csv", GOOD)
    _write(d / "broken.csv", BAD)
    assert main(["physical", "--dir", str(d), "list"]) == 0
    lines = dict(line.split("\t", 1) for line in capsys.readouterr().out.splitlines())
    assert lines["template.csv"] == "template (not analysed)"
    assert lines["lab.csv"] == "trials: 2 trials, 3 attempts\tanalysed"
    assert lines["example_simulated.csv"].startswith("SIMULATED example: 2 trials")
    assert lines["example_simulated.csv"].endswith("not analysed (real trials present)")
    assert lines["broken.csv"].startswith("INVALID (2 problem(s)")


def test_help_of_every_action():
    for argv in (["physical", "--help"], ["physical", "add", "--help"], ["physical", "template", "--help"],
                 ["physical", "list", "--help"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0
