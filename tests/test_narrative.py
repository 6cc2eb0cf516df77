"""The generated prose: hand-made tables give hand-written sentences; every
claim id the committed claims table has maps to a notebook that exists."""

import math

import pandas as pd
import pytest

from sfo_repro.report import narrative
from sfo_repro.report.claims import CLAIM_COLUMNS


def _claim(cid, direction, magnitude, paper, ours, low, high, claim="type: cluster beats Markov in SFR (lower)"):
    row = dict.fromkeys(CLAIM_COLUMNS, float("nan"))
    row.update(id=cid, claim=claim, direction=direction, magnitude=magnitude, paper_value=paper, ours=ours,
               ci_low=low, ci_high=high)
    return row


def test_numbers_are_three_significant_figures():
    assert narrative.number(3.149122) == "3.15"
    assert narrative.number(761.449) == "761"
    assert narrative.number(1177.92) == "1,178"
    assert narrative.number(-0.962) == "-0.962"
    assert narrative.number(-0.0) == "0"
    assert narrative.number(100.0, 2) == "100" and narrative.number(0.0001234) == "0.000123"
    assert narrative.number(float("nan")) == "n/a" and narrative.number(None) == "n/a"
    assert narrative.number(float("-inf")) == "-inf"
    assert narrative.interval(1, float("nan")) == "(no interval)"
    assert narrative.interval(-3.1296, -2.3264) == "[-3.13, -2.33]"


def test_ours_vs_paper_marks_a_paper_value_inside_the_interval():
    t = pd.DataFrame([
        dict(env="type", policy="markov", sfr=2.0, sfr_low=1.0, sfr_high=3.0, sfr_paper=2.5,
             reliability=0.27, reliability_low=0.26, reliability_high=0.29, reliability_paper="< 0.50"),
        dict(env="type", policy="swap", sfr=2.0, sfr_low=1.0, sfr_high=3.0, sfr_paper=4.0,
             reliability=0.3, reliability_low=0.2, reliability_high=0.4, reliability_paper="< 0.50"),
    ])
    view = narrative.ours_vs_paper(t, keys=("env", "policy"))
    assert list(view.columns) == ["SFR", "reliability"] and list(view.index.names) == ["env", "policy"]
    assert view.index.tolist() == [("type", "markov"), ("type", "swap")]
    assert view["SFR"].tolist() == ["2 [1, 3] | paper 2.5 (in)", "2 [1, 3] | paper 4"]
    assert view["reliability"].iloc[0] == "0.27 [0.26, 0.29] | paper < 0.50"  # a bound: never "(in)"
    # a metric without an interval (Fig. 5's MSL) shows the estimate alone
    msl = narrative.ours_vs_paper(pd.DataFrame([dict(policy="markov", msl=20.0, msl_paper=4.0)]), keys=("policy",))
    assert msl["MSL"].tolist() == ["20 | paper 4"]


def test_claim_sentences_and_their_count():
    t = pd.DataFrame([
        _claim("II-type-sfr-cluster", "reproduced", "not reproduced", -0.962, -2.7155, -3.1296, -2.3264),
        _claim("II-type-sfr-swap", "inconclusive", "inconclusive", -0.963, -1.5, -3.0, 0.2,
               claim="type: swap beats Markov in SFR (lower)"),
        _claim("VII-best-mpph", "not testable (simulated example data)", "not testable (simulated example data)",
               float("nan"), 5.0, 1.0, 9.0, claim="physical: swap is best in MPPH"),
    ])
    assert narrative.claim_sentence(t.iloc[0]) == (
        "**II-type-sfr-cluster** (type: cluster beats Markov in SFR (lower)): paper -0.962, ours -2.72 "
        "[-3.13, -2.33]; direction reproduced, magnitude not reproduced.")
    assert narrative.claim_sentence(t.iloc[2]).endswith(
        "the paper gives no number, ours 5 [1, 9]; not testable (simulated example data).")
    text = narrative.claims_markdown(t, pattern=r"^II-")
    assert text.startswith("Of these 2 claims the direction verdict is: 1 reproduced, 1 inconclusive.")
    assert narrative.verdict_summary(t.iloc[:1]).startswith("This claim's direction verdict is: 1 ")
    assert text.count("\n- ") == 2 and "VII-best-mpph" not in text
    assert text._repr_markdown_() == str(text)
    assert narrative.claims_markdown(t, pattern="^nothing") == "No claim of the paper rests on this result."


def test_findings_counts_the_verdict_pairs():
    t = pd.DataFrame([_claim(f"II-{i}", "reproduced", m, 1.0, 1.0, 0.5, 1.5)
                      for i, m in enumerate(["reproduced", "reproduced", "inconclusive"])])
    text = narrative.findings("02_table2_simulation", t, facts=["a fact."])
    assert text.startswith("## What this notebook found\n\n3 claims of the paper are tested here:")
    assert "- direction reproduced, magnitude reproduced: 2\n- direction reproduced, magnitude inconclusive: 1" in text
    assert "- a fact." in text and "claims table of record" in text and "`02_table2_simulation`" in text
    assert "table of record" not in narrative.findings("09_claims", t, of_record=True)
    listed = narrative.findings("05_significance", facts=["- one\n- two", "three."])
    assert "\n- one\n- two\n- three.\n" in listed and "- - one" not in listed  # a list of facts stays one list


def test_table1_sim_sentence_skips_a_gripper_that_never_failed():
    t = pd.DataFrame([
        dict(section="gripper", failure_type="parallel_jaw", count=0, percent=0.0, denominator=4, paper_percent=33.0),
        dict(section="gripper", failure_type="suction", count=4, percent=100.0, denominator=4, paper_percent=67.0),
        dict(section="suction", failure_type="porous_surface", count=3, percent=75.0, denominator=4, paper_percent=0.0),
        dict(section="suction", failure_type="edge_contact", count=1, percent=25.0, denominator=4, paper_percent=13.0),
        dict(section="parallel_jaw", failure_type="insufficient_friction", count=0, percent=float("nan"),
             denominator=0, paper_percent=100.0),
    ])
    assert narrative.table1_sim_markdown(t) == (
        "Our Markov runs failed 4 times: parallel_jaw 0 % (paper 33 %), suction 100 % (paper 67 %). Most frequent "
        "label per section: suction: porous_surface (75 % of 4); parallel_jaw: none. These shares describe our "
        "emulation, not a test of the paper.")


def test_every_committed_claim_links_to_a_notebook_that_exists():
    from sfo_repro.paths import REPO_ROOT
    from sfo_repro.reproduce import NOTEBOOKS

    stems = {spec.stem for spec in NOTEBOOKS}
    assert {stem for _, stem in narrative.CLAIM_NOTEBOOKS} <= stems
    committed = pd.read_csv(REPO_ROOT / "paper_figures" / "claims.csv")
    shown = {cid: narrative.notebook_of(cid) for cid in committed["id"]}
    assert all(shown.values()), [c for c, s in shown.items() if not s]
    assert shown["II-type-sfr-cluster"] == "02_table2_simulation" and shown["III-radius-sfr"] == "03_table3_circle_radius"
    assert shown["VI-egad-reliability-swap"] == "02_table2_simulation"
    assert shown["VI-both-posp-deficit-estimated"] == "07_perception" and shown["VII-gain-107"] == "04_fig5_physical"
    text = narrative.links_markdown(committed)
    lines = text.splitlines()
    assert len(lines) == len(committed) + 2 and lines[0] == "| id | claim | direction | magnitude | shown in |"
    assert "[02_table2_simulation](02_table2_simulation.ipynb) ([html](02_table2_simulation.html))" in lines[2]


def test_table1_sentence_names_the_misprints():
    from sfo_repro.report import tables

    t1 = tables.table1()
    text = narrative.table1_markdown(t1)
    flagged = int((t1["flag"].fillna("").astype(str) != "").sum())
    assert flagged >= 1
    assert text.startswith("The counts give 76 failures: parallel_jaw 25 (32.9 %, paper 33 %), suction 51 (67.1 %, paper 67 %).")
    assert f"{flagged} printed percentages do not follow from the counts" in text and "misprint" in text


def test_robustness_and_significance_sentences():
    robust = pd.DataFrame([
        dict(id="a", robust=True, flips_under=""),
        dict(id="b", robust=False, flips_under="depth_noise_on (inconclusive)"),
        dict(id="c", robust=False, flips_under="depth_noise_on (inconclusive); seal_5pct (not reproduced)"),
    ])
    assert narrative.robustness_markdown(robust) == (
        "1 of 3 Table II claims keep their direction verdict under every variant. The variants that change a "
        "verdict most often: depth_noise_on (2 claims), seal_5pct (1 claims).")
    sig = pd.DataFrame([
        dict(data="simulation", design="paired", policy="swap", p_mpph_holm=0.01, p_sfr_holm=0.2,
             mpph_gain_pct=50.0, mpph_gain_pct_low=40.0, mpph_gain_pct_high=60.0, mpph_ratio_paper=1.2),
        dict(data="physical", design="independent", policy="swap", p_mpph_holm=0.04, p_sfr_holm=math.nan,
             mpph_gain_pct=150.0, mpph_gain_pct_low=90.0, mpph_gain_pct_high=250.0, mpph_ratio_paper=2.0675),
    ])
    text = narrative.significance_markdown(sig)
    assert "- simulation: 1 of 1 MPPH comparisons with Markov have a Holm-adjusted p below 0.05." in text
    assert "- simulation: 0 of 1 SFR comparisons" in text and "- physical: 0 of 0 SFR comparisons" in text
    assert "- physical, swap: MPPH gain over Markov 150 % [90, 250], paper 107 %." in text


def test_end_reasons_sentence():
    ends = pd.DataFrame([dict(env="type", policy="markov", end_reason="cleared", trials=1, share=0.25, left=0.0),
                         dict(env="type", policy="markov", end_reason="max_failures", trials=3, share=0.75, left=4.0),
                         dict(env="egad", policy="markov", end_reason="max_failures", trials=4, share=1.0, left=9.0),
                         dict(env="type", policy="swap", end_reason="cleared", trials=4, share=1.0, left=0.0)])
    assert narrative.end_reasons_markdown(ends) == (
        "How markov's trials ended: type: cleared 25 %, max failures 75 %; egad: max failures 100 %.")


def test_a_saved_figure_shows_as_its_png_and_its_file_names(tmp_path):
    from sfo_repro.provenance import Saved

    png = tmp_path / "fig.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\nrest")
    saved = Saved([png, tmp_path / "fig.pdf"])
    assert repr(saved) == "saved: fig.png, fig.pdf" and str(tmp_path) not in repr(saved)
    assert saved._repr_png_() == png.read_bytes() and saved == [png, tmp_path / "fig.pdf"]
    assert Saved([tmp_path / "t.csv"])._repr_png_() is None
    assert narrative.saved_markdown(saved) == "This notebook wrote 2 files: `fig.png`, `fig.pdf`."


@pytest.mark.parametrize("value", ["0", " 0 "])
def test_progress_bars_are_off_when_asked(monkeypatch, value):
    from sfo_repro import progress

    monkeypatch.setenv(progress.ENV, value)
    assert not progress.enabled() and progress.tqdm(range(3)).disable
    monkeypatch.setenv(progress.ENV, "1")
    assert progress.enabled() and not progress.tqdm(range(3), file=open("/dev/null", "w")).disable
    from tqdm.std import tqdm as text_bar

    assert issubclass(progress.bar_class(), text_bar)  # outside a kernel: the terminal's bar
