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


def test_table_lookups():
    assert table_ii("egad", "markov") == {"sfr": 0.74, "msl": 20.0, "mpph": 711, "posp": 0.86}
    assert table_iii(0.03)["mpph"] == 560
    assert len(paper_values()["table_ii"]) == 4
