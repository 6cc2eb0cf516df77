"""How much each simulation verdict hangs on the choices the paper leaves open.

Each *variant* (:data:`sfo_repro.variants.VARIANTS`, the list fixed in
:data:`SENSITIVITY_VARIANTS` before any of it was run) changes one open
choice from the default model and nothing else. Table II's runs are repeated
under each variant on the *same heaps* (the same root seed and trial
indices: common random numbers; a variant that changes the world re-settles
them from the same drops), and every Table II claim
(:func:`sfo_repro.report.claims.simulation_claims`) is recomputed: direction
verdict, magnitude verdict and effect ratio per claim and variant.

A claim is **robust** when its direction verdict is the same under every
variant as under the default; otherwise the variants under which it flips
are named. The default here is the default model at the sensitivity scale
(fewer heaps than Table II), so the comparison is like for like.

The EGAD-set variant (``egad_prisms``) swaps the ``egad`` environment for
``egad_prisms`` (the earlier prism set) and keeps every other environment;
its rows are relabelled ``egad`` so that the claims line up.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from sfo_repro.report.claims import robustness  # one owner: claims.csv and sensitivity.csv state one robustness
from sfo_repro.rng import as_generator
from sfo_repro.stats import SETTINGS as STATS_SETTINGS

#: The variants of the study, in display order (names in sfo_repro.variants.VARIANTS,
#: plus the environment-level ``egad_prisms``). Fixed before any was run; the ranges
#: and their sources are in environment.md ("Sensitivity").
SENSITIVITY_VARIANTS: tuple[str, ...] = (
    "exec_noise_0", "exec_noise_4", "friction_minus_0.1", "friction_plus_0.1", "seal_5pct", "seal_15pct",
    "depth_noise_on", "contact_on", "budget_half", "budget_double", "ranking_analytic", "geometry_mesh",
    "egad_prisms",
)

#: The pseudo-variant that swaps the EGAD object set.
EGAD_SET_VARIANT = "egad_prisms"

#: Columns of the long table.
COLUMNS = ("id", "claim", "variant", "direction", "magnitude", "effect_ratio", "ours", "ci_low", "ci_high",
           "paper_value", "n_trials")


def sensitivity_runs(n_trials: int, variants: Sequence[str] = SENSITIVITY_VARIANTS,
                     execution=None) -> dict[str, pd.DataFrame]:
    """Table II's attempt log at ``n_trials`` heaps per cell under the
    default model (key ``"default"``) and under each variant (cached runs).
    ``execution`` : seed, workers, scheduler, progress; its variant is not
    used (the study sets each variant itself)."""
    import dataclasses

    from sfo_repro.experiments import Execution
    from sfo_repro.report import runs

    ex = dataclasses.replace(Execution() if execution is None else execution, variant=None)
    out = {"default": runs.table2_runs(n_trials, ex)}
    for name in variants:
        if name == EGAD_SET_VARIANT:
            envs = tuple("egad_prisms" if e == "egad" else e for e in runs.PAPER.table2_envs)
            log = runs.table2_runs(n_trials, ex, envs=envs)
            log = log.assign(env=log["env"].replace({"egad_prisms": "egad"}))
        else:
            log = runs.table2_runs(n_trials, dataclasses.replace(ex, variant=name))
        out[name] = log
    return out


def sensitivity_table(logs: dict[str, pd.DataFrame], rng: np.random.Generator, *,
                      n_resamples: int = STATS_SETTINGS.n_resamples) -> pd.DataFrame:
    """One row per (claim, variant): :data:`COLUMNS`. ``logs`` as
    :func:`sensitivity_runs` returns them, ``"default"`` first."""
    from sfo_repro.metrics import per_trial_table
    from sfo_repro.report.claims import simulation_claims

    rng = as_generator(rng)
    rows = []
    for name, log in logs.items():
        n = int(per_trial_table(log).groupby(["env", "policy"]).size().min()) if len(log) else 0
        for r in simulation_claims(log, rng.spawn(1)[0], n_resamples=n_resamples, n_permutations=100):
            rows.append({**{k: r.get(k) for k in COLUMNS if k in r}, "variant": name, "n_trials": n})
    return pd.DataFrame(rows, columns=list(COLUMNS))


def wide_table(table: pd.DataFrame) -> pd.DataFrame:
    """Claim x variant: ``direction / magnitude (ratio)`` per cell, and the robustness columns."""
    cell = table.assign(cell=[f"{d} / {m}" + (f" ({r:.2g}x)" if isinstance(r, float) and np.isfinite(r) else "")
                              for d, m, r in zip(table["direction"], table["magnitude"], table["effect_ratio"])])
    order = list(dict.fromkeys(table["variant"]))
    wide = cell.pivot(index="id", columns="variant", values="cell")[order]
    wide = wide.reindex(list(dict.fromkeys(table["id"])))
    rob = robustness(table).set_index("id")
    return wide.join(rob[["robust", "flips_under"]]).reset_index()


_CODE = {"reproduced": 1.0, "inconclusive": 0.0, "not reproduced": -1.0}


def sensitivity_heatmap(table: pd.DataFrame):
    """Claims (rows) x variants (columns), coloured by direction verdict
    (green reproduced, grey inconclusive, red not reproduced); a dot marks
    cells whose magnitude verdict matches the paper."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    ids = list(dict.fromkeys(table["id"]))
    variants = list(dict.fromkeys(table["variant"]))
    grid = np.full((len(ids), len(variants)), np.nan)
    dots = []
    for r in table.itertuples(index=False):
        i, j = ids.index(r.id), variants.index(r.variant)
        grid[i, j] = _CODE.get(r.direction, np.nan)
        if r.magnitude == "reproduced":
            dots.append((j, i))
    fig, ax = plt.subplots(figsize=(1.0 + 0.55 * len(variants), 1.0 + 0.22 * len(ids)))
    ax.imshow(grid, cmap=ListedColormap(["#d9534f", "#cccccc", "#5cb85c"]), vmin=-1, vmax=1, aspect="auto")
    if dots:
        ax.scatter(*zip(*dots), s=6, c="k")
    ax.set_xticks(range(len(variants)), variants, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(len(ids)), ids, fontsize=6)
    ax.set_title("direction verdict per claim and variant (green reproduced, grey inconclusive, red not;\n"
                 "dot: the paper's value inside our interval or within the magnitude factor)", fontsize=8)
    fig.tight_layout()
    return fig
