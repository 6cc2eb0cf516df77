"""The prose an executed notebook shows beside its results, generated from the data.

A notebook's markdown cells say what a result is and what to look for; the
sentence *after* a result (the paper's value, ours with its interval, the
verdict, the claim id) and the closing "What this notebook found" cell are
built here from the tables, never typed by hand, so they cannot drift from
the numbers.

- :func:`ours_vs_paper` -- a compact view of a Table II / III / Fig. 5 table:
  one cell per metric, ``ours [low, high] | paper X``, before the full table.
- :func:`claims_markdown` -- one sentence per claim of a claims table
  (:func:`sfo_repro.report.claims.build_claims`), with a count of verdicts.
- :func:`findings` -- the closing cell: verdict counts and a few facts.
- :func:`claim_links` -- notebook 09's map from each claim to the notebook
  that shows it (:data:`CLAIM_NOTEBOOKS`).
- :func:`table1_markdown`, :func:`significance_markdown`,
  :func:`robustness_markdown` -- the sentences of the results that are not
  claims.

Every function returns :class:`Prose` (a ``str`` that Jupyter renders as
Markdown), or a DataFrame; nothing here computes a statistic.
"""

from __future__ import annotations

import math
import re

import pandas as pd

#: Metrics of :func:`ours_vs_paper`, in the paper's column order, with their labels.
METRIC_LABELS = {"sfr": "SFR", "msl": "MSL", "mpph": "MPPH", "posp": "POSP", "reliability": "reliability"}

#: Which notebook shows each claim: (regular expression on the claim id, notebook file stem), first match wins.
CLAIM_NOTEBOOKS = (
    (r"^II-", "02_table2_simulation"),
    (r"^VI-.*-reliability-", "02_table2_simulation"),
    (r"^III-", "03_table3_circle_radius"),
    (r"^VII-", "04_fig5_physical"),
    (r"^VI-.*-posp-deficit", "07_perception"),
    (r"^I-plain-", "02_table2_simulation"),
)


class Prose(str):
    """Generated Markdown: a ``str`` that a notebook displays rendered."""

    def _repr_markdown_(self) -> str:
        return str(self)


def number(value, digits: int = 3) -> str:
    """``value`` to ``digits`` significant figures (whole numbers from 1,000 on); "n/a" for NaN or None."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if isinstance(value, str):
        return value
    v = float(value)
    if math.isinf(v):
        return "-inf" if v < 0 else "inf"
    if abs(v) >= 1000:
        return f"{v:,.0f}"
    text = f"{v:.{digits}g}"
    if "e" in text and abs(v) >= 1:  # 100 to 2 figures: "100", not "1e+02"
        text = f"{v:.0f}"
    return "0" if text == "-0" else text


def interval(low, high) -> str:
    """``[low, high]``, or "(no interval)" when either bound is missing."""
    if any(b is None or (isinstance(b, float) and math.isnan(b)) for b in (low, high)):
        return "(no interval)"
    return f"[{number(low)}, {number(high)}]"


def _inside(paper, low, high) -> bool | None:
    try:
        p, lo, hi = float(paper), float(low), float(high)
    except (TypeError, ValueError):
        return None  # a bound printed as text ("< 0.50") or nothing
    if any(math.isnan(x) for x in (p, lo, hi)):
        return None
    return lo <= p <= hi


def ours_vs_paper(table: pd.DataFrame, keys: tuple[str, ...], metrics: tuple[str, ...] | None = None) -> pd.DataFrame:
    """One row per ``keys`` (e.g. env and policy), one column per metric:
    ``ours [low, high] | paper X``, marked ``(in)`` when the paper's value
    lies inside our interval. ``metrics``: those of :data:`METRIC_LABELS`
    that the table has (``<m>`` and ``<m>_paper`` columns). The ``keys`` are
    the index, so a notebook shows them as row labels, not beside a row
    number that means nothing."""
    metrics = metrics or tuple(m for m in METRIC_LABELS if m in table and f"{m}_paper" in table)
    rows = []
    for _, r in table.iterrows():
        row = {k: r[k] for k in keys}
        for m in metrics:
            low, high = r.get(f"{m}_low", float("nan")), r.get(f"{m}_high", float("nan"))
            paper = r[f"{m}_paper"]
            inside = _inside(paper, low, high)
            mark = " (in)" if inside else ""
            ours = f"{number(r[m])} {interval(low, high)}" if f"{m}_low" in table else number(r[m])
            row[METRIC_LABELS[m]] = f"{ours} | paper {number(paper)}{mark}"
        rows.append(row)
    return pd.DataFrame(rows).set_index(list(keys))


def _verdict(row) -> str:
    d, m = row["direction"], row["magnitude"]
    if d == m and d.startswith("not testable"):
        return d
    return f"direction {d}, magnitude {m}"


def claim_sentence(row) -> str:
    """One claim as a sentence: id, statement, the paper's value, ours with its interval, the verdicts."""
    paper = row["paper_value"]
    paper_text = "the paper gives no number" if paper is None or (isinstance(paper, float) and math.isnan(paper)) \
        else f"paper {number(paper)}"
    return (f"**{row['id']}** ({row['claim']}): {paper_text}, ours {number(row['ours'])} "
            f"{interval(row['ci_low'], row['ci_high'])}; {_verdict(row)}.")


def verdict_summary(table: pd.DataFrame) -> str:
    """"Of N claims, the direction is reproduced for a, ..." from the ``direction`` column."""
    counts = table["direction"].value_counts()
    parts = [f"{n} {v}" for v, n in counts.items()]
    if len(table) == 1:
        return f"This claim's direction verdict is: {', '.join(parts)}."
    return f"Of these {len(table)} claims the direction verdict is: {', '.join(parts)}."


def claims_markdown(table: pd.DataFrame, *, pattern: str | None = None, note: str | None = None) -> Prose:
    """The generated sentences after a result: a verdict count, then one
    line per claim (those whose id matches ``pattern``, a regular
    expression; all when None). ``note`` is appended (e.g. which data)."""
    sel = table if pattern is None else table[table["id"].str.contains(pattern, regex=True)]
    if not len(sel):
        return Prose("No claim of the paper rests on this result.")
    lines = [verdict_summary(sel), ""] + [f"- {claim_sentence(r)}" for _, r in sel.iterrows()]
    if note:
        lines += ["", note]
    return Prose("\n".join(lines))


def findings(notebook: str, claims: pd.DataFrame | None = None, facts: tuple[str, ...] | list[str] = (), *,
             of_record: bool = False) -> Prose:
    """The closing "What this notebook found" cell: the verdicts of the
    notebook's claims (direction x magnitude counts) and ``facts`` (each a
    generated sentence), ending with where the claims table of record is
    (not said when ``of_record``: the notebook that writes it)."""
    lines = ["## What this notebook found", ""]
    if claims is not None and len(claims):
        counts = claims.groupby(["direction", "magnitude"]).size().sort_values(ascending=False)
        lines.append(f"{len(claims)} claims of the paper are tested here:")
        lines += [f"- direction {d}, magnitude {m}: {n}" for (d, m), n in counts.items()]
        lines.append("")
    lines += [f if f.lstrip().startswith("- ") else f"- {f}" for f in facts]  # a list stays one list
    if claims is not None and len(claims) and not of_record:
        lines += ["", "The claims table of record, with Holm-adjusted p-values over every claim and the "
                      "sensitivity study's robustness, is `claims.md` (notebook `09_claims`); this notebook's "
                      "intervals come from its own resamples, so their last digit can differ."]
    if notebook:
        lines += ["", f"(generated from the data by `sfo_repro.report.narrative` in `{notebook}`)"]
    return Prose("\n".join(lines))


def notebook_of(claim_id: str) -> str | None:
    """The file stem of the notebook that shows ``claim_id`` (:data:`CLAIM_NOTEBOOKS`), None if none does."""
    for pattern, stem in CLAIM_NOTEBOOKS:
        if re.search(pattern, claim_id):
            return stem
    return None


def claim_links(table: pd.DataFrame) -> pd.DataFrame:
    """Notebook 09's index: id, claim, both verdicts and ``shown in``, a
    Markdown link to the executed notebook (and its HTML rendering) beside
    this one in ``notebooks/``."""
    def link(cid):
        stem = notebook_of(cid)
        return "" if stem is None else f"[{stem}]({stem}.ipynb) ([html]({stem}.html))"

    out = table[["id", "claim", "direction", "magnitude"]].copy()
    out["shown in"] = [link(c) for c in out["id"]]
    return out


def links_markdown(table: pd.DataFrame) -> Prose:
    """:func:`claim_links` as a Markdown table (links stay clickable in Jupyter and in the HTML)."""
    links = claim_links(table)
    head = "| " + " | ".join(links.columns) + " |\n|" + "---|" * len(links.columns) + "\n"
    body = "\n".join("| " + " | ".join(str(v).replace("|", "/") for v in r) + " |" for r in links.itertuples(index=False))
    return Prose(head + body)


def table1_markdown(t1: pd.DataFrame) -> Prose:
    """Table I recomputed: the total by gripper, and every printed percentage the counts contradict."""
    grip = t1[t1["section"] == "gripper"]
    total = int(grip["count"].sum())
    parts = ", ".join(f"{r.failure_type} {int(r['count'])} ({number(r.percent)} %, paper {number(r.paper_percent)} %)"
                      for _, r in grip.iterrows())
    flagged = t1[t1["flag"].fillna("").astype(str).str.len() > 0]
    slips = "; ".join(f"{r.section} {r.failure_type}: {r.flag}" for _, r in flagged.iterrows())
    text = f"The counts give {total} failures: {parts}. "
    text += (f"{len(flagged)} printed percentages do not follow from the counts: {slips}."
             if len(flagged) else "Every printed percentage follows from the counts.")
    return Prose(text)


def table1_sim_markdown(t1_sim: pd.DataFrame) -> Prose:
    """Our simulator's failure breakdown: how many failures, and the most frequent label of each section."""
    grip = t1_sim[t1_sim["section"] == "gripper"]
    total = int(grip["count"].sum())
    parts = []
    for section, g in t1_sim[t1_sim["section"] != "gripper"].groupby("section", sort=False):
        g = g[g["count"] > 0]
        if not len(g):
            parts.append(f"{section}: none")
            continue
        top = g.sort_values("count", ascending=False).iloc[0]
        parts.append(f"{section}: {top.failure_type} ({number(top.percent)} % of {int(top.denominator)})")
    by_gripper = ", ".join(f"{r.failure_type} {number(r.percent)} % (paper {number(r.paper_percent)} %)"
                           for _, r in grip.iterrows())
    return Prose(f"Our Markov runs failed {total} times: {by_gripper}. Most frequent label per section: "
                 + "; ".join(parts) + ". These shares describe our emulation, not a test of the paper.")


def significance_markdown(sig: pd.DataFrame, alpha: float = 0.05) -> Prose:
    """How many comparisons with Markov are significant after Holm's adjustment, per data set and metric,
    and the physical MPPH gains beside the paper's."""
    lines = []
    for data, g in sig.groupby("data", sort=False):
        for metric in ("mpph", "sfr"):
            p = g[f"p_{metric}_holm"].dropna()
            lines.append(f"- {data}: {int((p < alpha).sum())} of {len(p)} {METRIC_LABELS[metric]} comparisons "
                         f"with Markov have a Holm-adjusted p below {alpha}.")
    phys = sig[sig["design"] == "independent"]
    for _, r in phys.iterrows():
        paper_gain = (r["mpph_ratio_paper"] - 1) * 100 if pd.notna(r["mpph_ratio_paper"]) else float("nan")
        lines.append(f"- {r['data']}, {r['policy']}: MPPH gain over Markov {number(r['mpph_gain_pct'])} % "
                     f"{interval(r['mpph_gain_pct_low'], r['mpph_gain_pct_high'])}, paper {number(paper_gain)} %.")
    return Prose("\n".join(lines))


def robustness_markdown(robust: pd.DataFrame) -> Prose:
    """How many claims keep their direction verdict under every variant, and which variants flip most."""
    n, k = len(robust), int(robust["robust"].sum())
    flips = pd.Series([f.split(" (")[0] for s in robust["flips_under"] for f in s.split("; ") if f]).value_counts()
    text = f"{k} of {n} Table II claims keep their direction verdict under every variant."
    if len(flips):
        top = ", ".join(f"{v} ({c} claims)" for v, c in flips.head(3).items())
        text += f" The variants that change a verdict most often: {top}."
    return Prose(text)


def end_reasons_markdown(ends: pd.DataFrame, policy: str = "markov") -> Prose:
    """Per environment, how ``policy``'s trials ended (share of each end reason)."""
    sel = ends[ends["policy"] == policy]
    if not len(sel):
        return Prose(f"No {policy} trials in this table.")
    parts = []
    for env, g in sel.groupby("env", sort=False):
        shares = ", ".join(f"{r.end_reason.replace('_', ' ')} {number(100 * r.share, 2)} %" for r in g.itertuples())
        parts.append(f"{env}: {shares}")
    return Prose(f"How {policy}'s trials ended: " + "; ".join(parts) + ".")


def power_markdown(power: pd.DataFrame) -> Prose:
    """Heaps per policy each comparison needs for its target power, beside the data's own heap count."""
    lines = [f"- {r.policy} vs {r.baseline}: {int(r.heaps_per_policy)} heaps per policy for "
             f"{number(100 * r.target_power, 2)} % power at alpha {r.alpha} (the data have {int(r.n_policy)})"
             for r in power.itertuples() if pd.notna(r.heaps_per_policy)]
    return Prose("\n".join(lines) if lines else "No comparison has a finite heap count for its target power.")


def saved_markdown(files) -> Prose:
    """The files a notebook wrote (names only), e.g. :attr:`sfo_repro.provenance.Artefacts.written`."""
    names = [str(getattr(f, "name", f)) for f in files]
    return Prose(f"This notebook wrote {len(names)} files: " + ", ".join(f"`{n}`" for n in names) + ".")
