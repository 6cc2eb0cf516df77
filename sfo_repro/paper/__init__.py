"""The paper's printed numbers, in one place (``values.json``): Tables II and
III from the LaTeX source, Fig. 5's bar labels from the published PDF, and the
reliability figures the text quotes. Every "paper" column of every table we
produce reads from here."""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources


@lru_cache(maxsize=1)
def paper_values() -> dict:
    """The parsed ``values.json`` (do not mutate)."""
    return json.loads(resources.files(__package__).joinpath("values.json").read_text())


def table_ii(env: str, policy: str) -> dict[str, float]:
    """The paper's Table II cell: {"sfr", "msl", "mpph", "posp"}."""
    v = paper_values()
    return dict(zip(v["table_ii_columns"], v["table_ii"][env][policy]))


def table_iii(radius: float) -> dict[str, float]:
    """The paper's Table III row for a radius in metres."""
    v = paper_values()
    return dict(zip(v["table_ii_columns"], v["table_iii"][f"{radius:.3f}"]))


def fig5(policy: str) -> dict[str, float]:
    return dict(paper_values()["fig5"][policy])
