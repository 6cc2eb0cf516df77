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


def learned_claims(versus_swap: pd.DataFrame, training_heaps: int | None = None,
                   robustness: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per environment and metric (SFR, MPPH) at ``training_heaps``
    (``None``: the largest size): ``claim``, ``question``, the difference with
    its interval and permutation p, the swap and learned means, ``verdict``,
    ``source``; with ``robustness`` (:func:`robustness_of`) also ``robust`` and
    ``differs_under`` (empty for an environment the sensitivity study does not run)."""
    vs = versus_swap
    if not len(vs):
        return pd.DataFrame(columns=["claim", "env", "training_heaps", "metric", "question", "learned", "swap",
                                     "difference", "low", "high", "p", "n_pairs", "verdict", "robust",
                                     "differs_under", "source"])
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
                "robust": None, "differs_under": None, "source": SOURCE,
            })
    out = pd.DataFrame(rows)
    if robustness is not None and len(robustness):
        rob = robustness.set_index(["env", "metric"])
        for i, r in out.iterrows():
            if (r["env"], r["metric"]) in rob.index:
                out.at[i, "robust"] = bool(rob.loc[(r["env"], r["metric"]), "robust"])
                out.at[i, "differs_under"] = rob.loc[(r["env"], r["metric"]), "differs_under"]
    return out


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


def verdict_tally(claims: pd.DataFrame, metric: str) -> str:
    """``"swap better in 2 (type, egad), inconclusive in 1 (both)"``: the
    verdicts of one metric's rows, most frequent first, with their environments."""
    sub = claims[claims["metric"] == metric]
    return ", ".join(f"{v} in {n} ({', '.join(sub.loc[sub['verdict'] == v, 'env'])})"
                     for v, n in sub["verdict"].value_counts().items())


def findings_facts(claims: pd.DataFrame, causes: pd.DataFrame) -> list[str]:
    """The closing cell's sentences: the verdicts counted, and per cause the
    correction's AUC (all objects), from the tables themselves."""
    facts = []
    if len(claims):
        size = int(claims["training_heaps"].iloc[0])
        for metric in ("sfr", "mpph"):
            n_envs = int((claims["metric"] == metric).sum())
            facts.append(f"{LABELS[metric]}, learned ({size} training heaps) against swap over {n_envs} environments: "
                         + verdict_tally(claims, metric) + ".")
    if len(causes):
        for cause, g in causes[causes["objects"] == "all"].groupby("cause", sort=True):
            facts.append(f"Failures by {cause}: AUC of the learned correction "
                         + ", ".join(f"{r['auc_correction']:.2f} in {r['env']}" for _, r in g.iterrows())
                         + " (0.5: the depth image does not tell them from successes).")
    return facts


def learned_sensitivity(n_trials: int, execution=None, variants=None, *, rng=None, n_resamples: int = 2000,
                        n_permutations: int = 2000) -> pd.DataFrame:
    """Learned (its shipped network, trained in the default world) against swap
    under each variant of the sensitivity study (:data:`sfo_repro.report.sensitivity.SENSITIVITY_VARIANTS`),
    in Table II's environments, on ``n_trials`` paired heaps (cached runs; swap's
    are the sensitivity study's own). The network is not re-trained per
    variant: the question is whether its verdict survives a world that differs
    from the one it learned in. ``egad_prisms`` runs that set with egad's
    network. One row per (variant, env, metric): learned, swap, difference,
    interval, p, verdict (:func:`direction`), ``n_pairs``."""
    import dataclasses

    from sfo_repro.experiments import Execution, simulate
    from sfo_repro.metrics import per_trial_table
    from sfo_repro.policies.learned import LearnedSettings, resolve_model
    from sfo_repro.report.runs import PAPER
    from sfo_repro.report.sensitivity import EGAD_SET_VARIANT, SENSITIVITY_VARIANTS
    from sfo_repro.rng import as_generator
    from sfo_repro.stats import comparison_table

    rng = as_generator(rng)
    ex = dataclasses.replace(Execution() if execution is None else execution, variant=None)
    variants = SENSITIVITY_VARIANTS if variants is None else tuple(variants)
    rows = []
    for variant in ("default",) + tuple(variants):
        for env in PAPER.table2_envs:
            overrides = None
            run_env, vex = env, dataclasses.replace(ex, variant=None if variant in ("default", EGAD_SET_VARIANT) else variant)
            if variant == EGAD_SET_VARIANT:
                if env != "egad":
                    continue
                run_env = "egad_prisms"
                overrides = [f"policy.learned.weights={resolve_model(LearnedSettings(), 'egad').digest}"]
            learned = simulate(run_env, ["learned"], n_trials, vex, overrides=overrides)
            swap = simulate(run_env, ["swap"], n_trials, vex)
            pt = per_trial_table(pd.concat([learned, swap], ignore_index=True))
            cmp = comparison_table(pt, rng=rng.spawn(1)[0], baseline="swap", n_resamples=n_resamples,
                                   n_permutations=n_permutations)
            for _, r in cmp.iterrows():
                for metric in ("sfr", "mpph"):
                    rows.append({"variant": variant, "env": env, "metric": metric,
                                 "learned": r[f"{metric}_policy"], "swap": r[f"{metric}_baseline"],
                                 "difference": r[f"{metric}_diff"], "low": r[f"{metric}_diff_low"],
                                 "high": r[f"{metric}_diff_high"], "p": r[f"p_{metric}"], "n_pairs": int(r["n_pairs"]),
                                 "verdict": direction(r[f"{metric}_diff"], r[f"{metric}_diff_low"],
                                                      r[f"{metric}_diff_high"], BETTER[metric])})
    return pd.DataFrame(rows)


def robustness_of(sensitivity: pd.DataFrame) -> pd.DataFrame:
    """Per (env, metric): the verdict under the default model at the sensitivity
    scale, whether every variant gives the same (``robust``), and the variants that differ."""
    rows = []
    for (env, metric), g in sensitivity.groupby(["env", "metric"], sort=False):
        base = g.loc[g["variant"] == "default", "verdict"]
        base = base.iloc[0] if len(base) else None
        flips = [v for v, d in zip(g["variant"], g["verdict"]) if v != "default" and d != base]
        rows.append({"env": env, "metric": metric, "default_verdict": base, "variants": int((g["variant"] != "default").sum()),
                     "robust": not flips, "differs_under": ", ".join(flips)})
    return pd.DataFrame(rows)
