"""Old-vs-new table comparison (sfo_repro.report.shift, `sfo-repro shift`)."""

import math

import pandas as pd
import pytest

from sfo_repro.cli import main
from sfo_repro.errors import UserInputError
from sfo_repro.report.shift import shift_summary, table_shift


def table(rows):
    return pd.DataFrame(rows, columns=["env", "policy", "sfr", "sfr_low", "sfr_high", "msl", "msl_low", "msl_high"])


OLD = table([("both", "markov", 3.0, 2.0, 4.0, 5.0, 5.0, 5.0), ("both", "swap", 1.0, 0.8, 1.2, 3.0, 3.0, 3.0)])
NEW = table([("both", "markov", 4.0, 3.0, 5.0, 5.0, 5.0, 5.0), ("both", "swap", 1.5, 1.3, 1.7, 4.0, 4.0, 4.0),
             ("egad", "swap", 1.0, 0.5, 1.5, 2.0, 2.0, 2.0)])


def test_hand_computed_difference_interval():
    s = table_shift(OLD, NEW, metrics=["sfr", "msl"]).set_index(["policy", "metric"])
    # markov sfr: se = 2 / (2 z) on both sides, half-width z * sqrt(2) * se = sqrt(2)
    r = s.loc[("markov", "sfr")]
    assert r["diff"] == pytest.approx(1.0)
    assert r["diff_high"] - r["diff"] == pytest.approx(math.sqrt(2.0))
    assert not r["shifted"]  # 1.0 - 1.414 < 0 < 1.0 + 1.414
    # swap sfr: half-width sqrt(2) * 0.2 = 0.283 < 0.5: shifted
    assert s.loc[("swap", "sfr")]["shifted"]
    # degenerate intervals: compared on equality
    assert not s.loc[("markov", "msl")]["shifted"] and s.loc[("swap", "msl")]["shifted"]
    assert ("egad" not in set(s.reset_index()["env"]))  # rows in only one table are not compared
    assert shift_summary(s) == "2 of 4 cells shifted beyond their 95 % intervals (about 0.2 expected by chance alone)"


def test_refuses_tables_without_common_ground():
    with pytest.raises(UserInputError, match="no metric"):
        table_shift(OLD, NEW, metrics=["posp"])
    with pytest.raises(UserInputError, match="no row"):
        table_shift(OLD, NEW.assign(env="plain"))


def test_cli_prints_and_never_overwrites(tmp_path, capsys):
    old, new, out = tmp_path / "old.csv", tmp_path / "new.csv", tmp_path / "shift.csv"
    OLD.to_csv(old, index=False)
    NEW.to_csv(new, index=False)
    assert main(["shift", str(old), str(new), "--metrics", "sfr,msl", "--csv", str(out)]) == 0
    assert "2 of 4 cells shifted" in capsys.readouterr().out
    assert len(pd.read_csv(out)) == 4
    assert main(["shift", str(old), str(new), "--csv", str(out)]) == 2
    assert "not overwritten" in capsys.readouterr().err
    assert main(["shift", str(old), str(tmp_path / "missing.csv")]) == 2
