"""The transcribed paper numbers agree with the cross-checks the text makes."""

import pytest

from sfo_repro.paper import fig5, paper_values, table_ii, table_iii


def test_physical_gain_cross_checks():
    # "increased MPPH over the Dex-Net Markov policy by 107 %"
    assert fig5("swap")["mpph"] / fig5("markov")["mpph"] - 1 == pytest.approx(1.07, abs=0.005)
    # "the circle policy only achieves a MPPH that is 7.1 % higher than the cluster and cache policies"
    assert fig5("circle")["mpph"] / fig5("cache")["mpph"] - 1 == pytest.approx(0.071, abs=0.001)


def test_conclusion_numbers_match_fig5():
    # Conclusions: SFR 2.42 -> 0.38, MSL 4.00 -> 2.0, MPPH 81.4 -> 168.3
    assert (fig5("markov")["sfr"], fig5("swap")["sfr"]) == (2.42, 0.38)
    assert (fig5("markov")["msl"], fig5("swap")["msl"]) == (4.0, 2.0)


TITLES = {"SFO Objects: Gripper Type Failures Only": "type", "SFO Objects: Gripper Placement Failures Only": "placement",
          "SFO Objects: Both Failure Types": "both", "EGAD Object Tests": "egad", "Circle Sensitivity Experiments": "radius"}


def _latex_tables() -> dict:
    """{block: {row label: ([sfr, msl, mpph, posp], [bold flags])}} from the
    verbatim LaTeX rows in tests/data/paper_tables.tex (not from values.json)."""
    import re
    from pathlib import Path

    blocks, current = {}, None
    for line in (Path(__file__).parent / "data" / "paper_tables.tex").read_text().splitlines():
        title = re.search(r"\\multicolumn\{5\}\{c\}\{\\textbf\{(.+?)\}\}", line)
        if title:
            current = blocks.setdefault(TITLES[title.group(1)], {})
            continue
        cells = [c.strip() for c in line.replace("\\\\", "").split("&")]
        if current is None or len(cells) != 5 or cells[0].startswith("\\textbf"):
            continue
        bold = [c.startswith("\\textbf") for c in cells[1:]]
        values = [float(re.sub(r"\\textbf\{(.+)\}", r"\1", c)) for c in cells[1:]]
        current[cells[0].lower()] = (values, bold)
    return blocks


def test_values_json_equals_the_latex_source_cell_by_cell():
    blocks = _latex_tables()
    assert set(blocks) == {"type", "placement", "both", "egad", "radius"}
    for env in ("type", "placement", "both", "egad"):
        assert set(blocks[env]) == set(paper_values()["table_ii"][env])
        for policy, (values, _) in blocks[env].items():
            assert list(table_ii(env, policy).values()) == values, (env, policy)
    for radius, (values, _) in blocks["radius"].items():
        assert list(table_iii(float(radius)).values()) == values, radius
    assert len(paper_values()["table_ii"]) == 4


def test_the_papers_bold_marks_the_best_value_of_each_column():
    # the paper bolds the best policy per column (SFR, MSL lowest; MPPH highest; POSP highest): a
    # transcription that swapped two cells would move the best away from the bold one
    better = (-1, -1, 1, 1)
    for env in ("type", "placement", "both", "egad"):
        rows = _latex_tables()[env]
        for j, sign in enumerate(better):
            best = max(sign * table_ii(env, p)[k] for p in rows for k in [("sfr", "msl", "mpph", "posp")[j]])
            for policy, (_, bold) in rows.items():
                is_best = sign * list(table_ii(env, policy).values())[j] == best
                if bold[j]:
                    assert is_best, (env, policy, j)
