"""The learned policy's results (notebook 10): the learning-curve figure,
the verdicts on "does ``learned`` beat swap?", and their prose.

The verdicts are **this package's own questions, not the paper's claims**
(the paper ends on the question; it reports no learned policy), so they are
kept in their own table (``learned_claims``), in the claims table's spirit:
a direction with a 95 % paired bootstrap interval over the same held-out
heaps, read as

* ``learned better``: the interval of learned minus swap lies wholly on the
  better side (SFR below 0, MPPH above 0);
* ``swap better``: wholly on the other side;
* ``inconclusive``: the interval contains 0.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

#: Which way is better, per metric (SFR: fewer sequential failures; MPPH, POSP: more).
BETTER = {"sfr": -1, "mpph": +1, "posp": +1}
LABELS = {"mpph": "MPPH", "sfr": "SFR", "posp": "POSP"}
SOURCE = "this package's question (not a claim of the paper)"


def direction(diff: float, low: float, high: float, better: int) -> str:
    """The verdict of an interval of a difference (learned minus swap)."""
    if not (np.isfinite(low) and np.isfinite(high)):
        return "not estimable"
    if better * low > 0 and better * high > 0:
        return "learned better"
    if better * low < 0 and better * high < 0:
        return "swap better"
    return "inconclusive"


def learned_claims(versus_swap: pd.DataFrame, training_heaps: int | None = None) -> pd.DataFrame:
    """One row per environment and metric (SFR, MPPH) at ``training_heaps``
    (``None``: the largest size): ``claim``, ``question``, the difference with
    its interval and permutation p, the swap and learned means, ``verdict``, ``source``."""
    vs = versus_swap
    if not len(vs):
        return pd.DataFrame(columns=["claim", "env", "training_heaps", "metric", "question", "learned", "swap",
                                     "difference", "low", "high", "p", "n_pairs", "verdict", "source"])
    size = int(vs["training_heaps"].max()) if training_heaps is None else int(training_heaps)
    rows = []
    for _, r in vs[vs["training_heaps"] == size].iterrows():
        for metric in ("sfr", "mpph"):
            better = BETTER[metric]
            rows.append({
                "claim": f"own-learned-vs-swap-{metric}-{r['env']}", "env": r["env"], "training_heaps": size,
                "metric": metric,
                "question": f"does learned ({size} training heaps) {'lower' if better < 0 else 'raise'} "
                            f"{LABELS[metric]} against swap in {r['env']}?",
                "learned": r[f"{metric}_policy"], "swap": r[f"{metric}_baseline"], "difference": r[f"{metric}_diff"],
                "low": r[f"{metric}_diff_low"], "high": r[f"{metric}_diff_high"], "p": r[f"p_{metric}"],
                "n_pairs": int(r["n_pairs"]),
                "verdict": direction(r[f"{metric}_diff"], r[f"{metric}_diff_low"], r[f"{metric}_diff_high"], better),
                "source": SOURCE,
            })
    return pd.DataFrame(rows)


def learning_curve_figure(curve: pd.DataFrame, metrics=("mpph", "sfr", "posp")) -> plt.Figure:
    """Metric (rows) against training heaps (columns per environment): the
    learned policy's means with 95 % intervals, Markov's and swap's on the
    same heaps as bands. The x axis is the sizes' rank, labelled with the size."""
    envs = list(dict.fromkeys(curve["env"]))
    fig, axes = plt.subplots(len(metrics), len(envs), figsize=(2.6 * len(envs) + 0.6, 2.2 * len(metrics) + 0.6),
                             squeeze=False)
    colours = {"markov": "0.45", "swap": "tab:orange"}
    for j, env in enumerate(envs):
        sub = curve[curve["env"] == env]
        learned = sub[sub["policy"] == "learned"]
        sizes = sorted(int(s) for s in learned["training_heaps"].dropna().unique())
        x = np.arange(len(sizes))
        for i, metric in enumerate(metrics):
            ax = axes[i][j]
            for policy, colour in colours.items():
                row = sub[(sub["policy"] == policy) & (sub["metric"] == metric)]
                if len(row):
                    r = row.iloc[0]
                    ax.axhline(r["estimate"], color=colour, lw=1.2, label=policy)
                    if np.isfinite(r["low"]) and np.isfinite(r["high"]):
                        ax.axhspan(r["low"], r["high"], color=colour, alpha=0.15, lw=0)
            m = learned[learned["metric"] == metric].set_index("training_heaps").reindex(sizes)
            est = m["estimate"].to_numpy(np.float64)
            err = np.vstack([est - m["low"].to_numpy(np.float64), m["high"].to_numpy(np.float64) - est])
            ax.errorbar(x, est, yerr=np.where(np.isfinite(err), err, 0), color="tab:blue", marker="o", ms=4,
                        capsize=2, lw=1.2, label="learned")
            ax.set_xticks(x, [str(s) for s in sizes])
            if i == 0:
                ax.set_title(env)
            if j == 0:
                ax.set_ylabel(LABELS[metric])
            if i == len(metrics) - 1:
                ax.set_xlabel("training heaps")
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle("Learned policy against training heaps (95 % intervals; bands: Markov and swap, same heaps)",
                 fontsize=9)
    fig.tight_layout()
    return fig


def verdicts_markdown(claims: pd.DataFrame) -> str:
    """One line per environment: the SFR and MPPH verdicts with their intervals."""
    if not len(claims):
        return "No learned-policy comparison was run."
    lines = []
    for env, g in claims.groupby("env", sort=False):
        parts = []
        for _, r in g.iterrows():
            parts.append(f"{LABELS[r['metric']]} {r['learned']:.3g} against swap's {r['swap']:.3g}, difference "
                         f"{r['difference']:+.3g} [{r['low']:+.3g}, {r['high']:+.3g}] (p {r['p']:.3g}): "
                         f"**{r['verdict']}**")
        lines.append(f"- **{env}** ({int(g['training_heaps'].iloc[0])} training heaps, {int(g['n_pairs'].iloc[0])} "
                     f"paired heaps): " + "; ".join(parts))
    return "\n".join(lines)


def causes_markdown(causes: pd.DataFrame) -> str:
    """Whether depth carries each failure cause: the correction's AUC per cause (all objects)."""
    if not len(causes):
        return "No failures of a coded cause among the held-out attempts."
    lines = []
    for _, r in causes[causes["objects"] == "all"].iterrows():
        lines.append(f"- **{r['env']} / {r['cause']}** ({r['n_failures']} failures, {r['n_successes']} successes): "
                     f"AUC of the correction {r['auc_correction']:.3f} [{r['auc_correction_low']:.3f}, "
                     f"{r['auc_correction_high']:.3f}], of the corrected probability {r['auc_corrected']:.3f}, "
                     f"of the planner's quality {r['auc_planner']:.3f}")
    return "\n".join(lines)
