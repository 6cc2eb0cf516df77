"""Estimated perception measured: segmentation against the simulator's
ground truth, the embedding's retrieval on held-out objects, and what depth-only
perception does to the policies (notebook ``07_perception``).

Segmentation quality (:func:`segmentation_quality`, :func:`segmentation_table`)
------------------------------------------------------------------------------
Heap ``i`` of an environment is trial ``i``'s heap of the runs
(:func:`sfo_repro.run.trial.make_heap`); ``type``, ``placement`` and ``both``
share their heaps, so ``both`` stands for the three (:data:`SEGMENTATION_ENVS`). It is scored as generated (``picks``
= 0) and again after Markov (oracle perception) has picked ``after_picks``
objects from it (fewer if it stops first), when the heap is sparser and
objects have tumbled. Those picks are trial ``i`` of the Markov policy as the
runs make it (:func:`sfo_repro.run.trial.run_trial` with ``stop_after_picks``:
the same streams, so the same attempts as that trial's first ones). Each view's estimated segments
(:func:`~sfo_repro.perception.estimated.segment_depth`) are compared with the
ground-truth objects (the simulator's segmentation, every visible object
pixel) by :func:`~sfo_repro.perception.segmentation.label_segments`:

- **IoU** of a ground-truth object = the largest |S ∩ G| / |S ∪ G| over
  estimated segments S; **mean IoU** = the mean over all ground-truth objects
  of all views pooled (an object no segment touches counts 0);
- **over-segmentation rate** = ground-truth objects split across >= 2
  estimated segments that each cover >= 10 % of the object's pixels, over all
  ground-truth objects;
- **under-segmentation rate** = estimated segments covering >= 10 % of the
  pixels of each of >= 2 ground-truth objects, over all estimated segments.

All three are ratios of sums over heaps; their 95 % intervals resample heaps
(:func:`sfo_repro.stats.bootstrap_ratio_of_sums`).

Retrieval (:func:`retrieval_table`)
-----------------------------------
The shipped weights' held-out objects (:func:`~sfo_repro.studies.train_embedding.held_out_objects`,
never trained on nor used to choose epsilon) are rendered in fresh heaps
(a generator independent of training's) and scored by
:func:`~sfo_repro.studies.train_embedding.evaluate`: top-1 / top-5 retrieval
among the other crops, pair AUC of the learned distance, and the true / false
match rates at epsilon, beside the metrics recorded at training time.
``chance_top1`` is the top-1 a random ranking would get.

Policies (:func:`policy_table`, :func:`posp_deficit`, :func:`physical_ranking`)
-------------------------------------------------------------------------------
Table II's environments with cluster and cache under ``estimated`` beside
Markov and cluster under ``oracle`` (Table II's own cached runs: trial ``i``
is the same whatever the trial count, so their first heaps are reused; cache
under oracle *is* cluster, by construction and test). The paper's prediction
(Sec. VI-B): cluster's low POSP "is not an issue in a physical environment
where segmentation techniques are not as exact". Its **POSP deficit** is
``POSP(cluster) - POSP(Markov, oracle)`` per heap; the **change** of the deficit
under estimated perception is ``deficit(estimated) - deficit(oracle)`` =
``POSP(cluster, estimated) - POSP(cluster, oracle)`` on the same heaps (the
Markov term cancels), with a paired bootstrap interval. The deficit
*shrinks* when the change's interval lies above 0. The physical environment
runs all five policies under ``estimated``, ranked by MPPH beside the
paper's Fig. 5 ranking.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from sfo_repro import paper
from sfo_repro.environments import TABLE_II_ENVS
from sfo_repro.metrics import per_trial_table
from sfo_repro.rng import as_generator
from sfo_repro.stats import SETTINGS as STATS_SETTINGS, bootstrap_compare, bootstrap_ratio_of_sums, paired_values

#: Environments whose segmentation is scored: ``both`` stands for the three
#: SFO environments, whose heap ``i`` is the same heap (the same objects and
#: settled poses; the coding changes only hidden outcomes), ``egad`` and
#: ``physical`` have their own object sets.
SEGMENTATION_ENVS = ("both", "egad", "physical")
#: Policies run under each perception in Table II's environments.
ORACLE_POLICIES = ("markov", "cluster")
ESTIMATED_POLICIES = ("cluster", "cache")
#: The physical environment's policies (all five, under estimated perception).
PHYSICAL_POLICIES = ("markov", "cluster", "cache", "circle", "swap")


#: Joins policy and perception into one metrics name (:func:`label`).
LABEL_SEPARATOR = "/"


def label(policy: str, perception: str) -> str:
    """``cluster/estimated``: one name per (policy, perception) for the metrics."""
    return f"{policy}{LABEL_SEPARATOR}{perception}"


# ---------------------------------------------------------------------------
# segmentation


def _score(sim, obs) -> dict:
    from sfo_repro.perception.segmentation import segment_depth
    from sfo_repro.perception.segmentation import label_segments

    # the IoU threshold only labels segments for training crops; the rates do not use it
    _, stats = label_segments(segment_depth(obs), obs.segmentation, 0.5)
    return dict(n_objects=stats["n_objects"], n_segments=stats["n_segments"], iou_sum=float(np.sum(stats["ious"])),
                n_over=stats["over"], n_under=stats["under"])


def segmentation_quality(envs: Sequence[str], n_heaps: int, *, seed: int = 0, after_picks: int = 4,
                         progress: bool = False) -> pd.DataFrame:
    """Per heap view: ``env, heap, picks, n_objects, n_segments, iou_sum,
    n_over, n_under`` (module docstring), two views per heap (0 and
    ``after_picks`` objects picked). One process, about 1-3 s per heap."""
    from sfo_repro.progress import tqdm

    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.perception import OraclePerception
    from sfo_repro.policies import MarkovPolicy
    from sfo_repro.run import RunConfig, make_episode, make_heap, run_trial
    from sfo_repro.sim import Simulator

    rows = []
    with Simulator() as sim:
        for env_name in envs:
            config = RunConfig(env=env_name, seed=seed)
            env = config.spec
            objects = load_object_set(env.object_set)
            for i in tqdm(range(n_heaps), desc=f"{env_name}: segmentation", disable=not progress, leave=False):
                heap = make_heap(sim, config, i, objects)
                sim.load(heap, objects.objects)
                rows.append(dict(env=env_name, heap=i, picks=0, **_score(sim, sim.observe())))
                # Markov with exact segments thins the heap out: trial i's own streams (the runner's)
                episode = make_episode(sim, config, objects.objects, OraclePerception())
                log, _ = run_trial(episode, heap, MarkovPolicy(), seed=seed, trial=i, timing=config.timing,
                                   stop_after_picks=after_picks)
                picked = sum(a.success for a in log)
                if picked and sim.remaining:
                    rows.append(dict(env=env_name, heap=i, picks=picked, **_score(sim, sim.observe())))
    return pd.DataFrame(rows, columns=["env", "heap", "picks", "n_objects", "n_segments", "iou_sum", "n_over", "n_under"])


SEGMENTATION_COLUMNS = ("env", "stage", "n_heaps", "n_objects", "n_segments", "segments_per_object",
                        "mean_iou", "mean_iou_low", "mean_iou_high", "over_rate", "over_rate_low", "over_rate_high",
                        "under_rate", "under_rate_low", "under_rate_high", "n_resamples")


def segmentation_table(views: pd.DataFrame, rng: np.random.Generator, *,
                       n_resamples: int = STATS_SETTINGS.n_resamples) -> pd.DataFrame:
    """Per environment and stage (``fresh heap`` = 0 picks, ``after picks``
    = the later view): mean IoU, over- and under-segmentation rates with 95 %
    intervals over heaps (:data:`SEGMENTATION_COLUMNS`)."""
    rng = as_generator(rng)
    rows = []
    for env in dict.fromkeys(views["env"]):
        for stage, sel in (("fresh heap", views["picks"] == 0), ("after picks", views["picks"] > 0)):
            v = views[(views["env"] == env) & sel]
            if not len(v):
                continue
            row = dict(env=env, stage=stage, n_heaps=len(v), n_objects=int(v["n_objects"].sum()),
                       n_segments=int(v["n_segments"].sum()))
            row["segments_per_object"] = row["n_segments"] / max(row["n_objects"], 1)
            for name, num, den in (("mean_iou", "iou_sum", "n_objects"), ("over_rate", "n_over", "n_objects"),
                                   ("under_rate", "n_under", "n_segments")):
                est, lo, hi = bootstrap_ratio_of_sums(v[num].to_numpy(np.float64), v[den].to_numpy(np.float64),
                                                      rng.spawn(1)[0], n_resamples=n_resamples)
                row.update({name: est, f"{name}_low": lo, f"{name}_high": hi})
            row["n_resamples"] = n_resamples
            rows.append(row)
    return pd.DataFrame(rows, columns=list(SEGMENTATION_COLUMNS))


# ---------------------------------------------------------------------------
# retrieval


RETRIEVAL_COLUMNS = ("source", "split", "n_crops", "n_objects", "top1", "top5", "chance_top1", "auc",
                     "true_match_rate", "false_match_rate")


def chance_top1(labels: np.ndarray) -> float:
    """Expected top-1 of a random ranking: the mean, over crops whose object
    has another crop, of (other crops of its object) / (other crops)."""
    labels = np.asarray(labels)
    if len(labels) < 2:
        return float("nan")
    same = np.array([(labels == g).sum() - 1 for g in labels])
    has = same > 0
    return float(np.mean(same[has] / (len(labels) - 1))) if has.any() else float("nan")


def retrieval_table(n_heaps: int, *, seed: int = 0, progress: bool = False) -> pd.DataFrame:
    """The shipped embedding's retrieval on freshly rendered heaps of its
    held-out objects (generator ``default_rng([seed, 2, training seed])``, independent of
    training's), beside the metrics recorded in ``embedding.json``
    (:data:`RETRIEVAL_COLUMNS`; the training record has no top-5 and no
    chance level)."""
    import json

    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.perception import embedding as E
    from sfo_repro.studies import train_embedding as T

    record = json.loads((E.weights_dir() / E.CONFIG_FILE).read_text())
    config = E.load_train_config()
    held = T.held_out_objects(config, len(load_object_set("sfo", progress=progress).objects))
    crops, labels, heaps, _ = T.render_crops(held, n_heaps, np.random.default_rng([seed, 2, config.seed]), config,
                                             progress=progress)
    rows = [dict(source="embedding.json (training time)", split=split, chance_top1=float("nan"),
                 top5=float("nan"), **{k: m.get(k, float("nan")) for k in RETRIEVAL_COLUMNS[2:] if k not in ("top5", "chance_top1")})
            for split, m in record["metrics"].items()]
    emb = E.default_embedder().embed(crops)
    m = T.evaluate(emb, labels, heaps, E.default_matcher())
    rows.append(dict(source=f"fresh render ({n_heaps} heaps, seed {seed})", split="held_out",
                     chance_top1=chance_top1(labels), **m))
    return pd.DataFrame(rows)[list(RETRIEVAL_COLUMNS)]


# ---------------------------------------------------------------------------
# runs


def table2_perception_runs(n_trials: int, execution=None, *, envs: Sequence[str] = TABLE_II_ENVS) -> pd.DataFrame:
    """Attempt log of Table II's environments: :data:`ORACLE_POLICIES` under
    oracle perception (a prefix of Table II's cached runs) and
    :data:`ESTIMATED_POLICIES` under estimated perception, ``n_trials``
    heaps each (the same heaps). The ``perception`` column tells them apart."""
    from sfo_repro.experiments import Execution, simulate

    ex = Execution() if execution is None else execution
    return pd.concat([simulate(env, list(ORACLE_POLICIES), n_trials, ex) for env in envs]
                     + [simulate(env, list(ESTIMATED_POLICIES), n_trials, ex, perception="estimated") for env in envs],
                     ignore_index=True)


def physical_perception_runs(n_trials: int, execution=None) -> pd.DataFrame:
    """Attempt log of all five policies in the ``physical`` environment under
    estimated perception, ``n_trials`` heaps each."""
    from sfo_repro.experiments import Execution, simulate

    return simulate("physical", list(PHYSICAL_POLICIES), n_trials, Execution() if execution is None else execution,
                    perception="estimated")


# ---------------------------------------------------------------------------
# tables


POLICY_METRICS = ("reliability", "sfr", "mpph", "posp")
POLICY_COLUMNS = ("env", "policy", "perception", "n_trials",
                  *[c for m in POLICY_METRICS for c in (m, f"{m}_low", f"{m}_high")], "n_resamples")


def policy_table(log: pd.DataFrame, rng: np.random.Generator, *,
                 n_resamples: int = STATS_SETTINGS.n_resamples) -> pd.DataFrame:
    """One row per (env, policy, perception) of ``log``: reliability, SFR,
    MPPH, POSP with 95 % bootstrap intervals over trials
    (:func:`sfo_repro.report.tables.summarise`)."""
    from sfo_repro.report.tables import summarise

    rng = as_generator(rng)
    rows = []
    for (env, policy, perception), sub in log.groupby(["env", "policy", "perception"], sort=False):
        row = summarise(sub, rng.spawn(1)[0], n_resamples=n_resamples)
        rows.append({**row, "env": env, "policy": policy, "perception": perception, "n_resamples": n_resamples})
    out = pd.DataFrame(rows, columns=list(POLICY_COLUMNS))
    order = {e: i for i, e in enumerate((*TABLE_II_ENVS, "physical"))}
    pol = {p: i for i, p in enumerate(PHYSICAL_POLICIES)}
    key = out["env"].map(order).fillna(99) * 100 + out["perception"].map({"oracle": 0, "estimated": 1}) * 10 \
        + out["policy"].map(pol).fillna(9)
    return out.iloc[np.argsort(key.to_numpy(), kind="stable")].reset_index(drop=True)


def labelled_trials(log: pd.DataFrame) -> pd.DataFrame:
    """:func:`~sfo_repro.metrics.per_trial_table` with ``policy`` renamed
    ``policy/perception`` (:func:`label`), so runs of one policy under two
    perceptions stay apart."""
    return per_trial_table(log.assign(policy=log["policy"].astype(str) + LABEL_SEPARATOR + log["perception"].astype(str)))


DEFICIT_COLUMNS = ("env", "policy", "n_pairs", "posp_markov_oracle", "deficit_oracle", "deficit_oracle_low",
                   "deficit_oracle_high", "deficit_estimated", "deficit_estimated_low", "deficit_estimated_high",
                   "change", "change_low", "change_high", "paper_deficit", "answer", "n_resamples")


#: Every answer :func:`_answer` gives.
DEFICIT_ANSWERS = ("shrinks", "grows", "surplus shrinks", "surplus grows", "no detectable change", "undetermined")


def _answer(low: float, high: float, deficit_oracle: float = -1.0) -> str:
    """What the change does to cluster's gap to Markov, in the paper's sign
    convention (cluster - Markov): a deficit (below 0) ``shrinks`` when the
    change is above 0; a surplus (our oracle cluster picking *more*) is
    reported as ``surplus shrinks`` / ``surplus grows``, never as a deficit."""
    if not (np.isfinite(low) and np.isfinite(high)):
        return "undetermined"
    if low <= 0 <= high:
        return "no detectable change"
    if deficit_oracle < 0:
        return "shrinks" if low > 0 else "grows"
    return "surplus grows" if low > 0 else "surplus shrinks"


def posp_deficit(log: pd.DataFrame, rng: np.random.Generator, *, policies: Sequence[str] = ESTIMATED_POLICIES,
                 n_resamples: int = STATS_SETTINGS.n_resamples) -> pd.DataFrame:
    """Per Table II environment and policy (cluster, cache): the POSP deficit
    vs Markov (oracle) under each perception and its change (module
    docstring), paired on shared heaps, with 95 % intervals
    (:data:`DEFICIT_COLUMNS`). Cache under oracle is cluster under oracle.
    ``answer``: ``shrinks`` (change interval above 0), ``grows`` (below),
    ``no detectable change``; when the oracle gap is a surplus (cluster
    above Markov) ``surplus shrinks`` / ``surplus grows`` instead."""
    rng = as_generator(rng)
    trials = labelled_trials(log)
    base, ref = label("markov", "oracle"), label("cluster", "oracle")
    rows = []
    for env in [e for e in TABLE_II_ENVS if e in set(trials["env"])]:
        have = set(trials.loc[trials["env"] == env, "policy"])
        for policy in policies:
            est = label(policy, "estimated")
            if not {base, ref, est} <= have:
                continue
            g = rng.spawn(3)
            kw = dict(paired=True, statistic="difference", n_resamples=n_resamples)
            a, b, tr = paired_values(trials, "posp", env, base, ref)
            d_or = bootstrap_compare(a, b, g[0], **kw)
            a, c, _ = paired_values(trials, "posp", env, base, est)
            d_est = bootstrap_compare(a, c, g[1], **kw)
            b, c, _ = paired_values(trials, "posp", env, ref, est)
            ch = bootstrap_compare(b, c, g[2], **kw)
            try:
                pv = paper.table_ii(env, "cluster")["posp"] - paper.table_ii(env, "markov")["posp"]
            except KeyError:
                pv = float("nan")
            rows.append(dict(env=env, policy=policy, n_pairs=len(tr), posp_markov_oracle=float(np.mean(a)),
                             deficit_oracle=d_or.estimate, deficit_oracle_low=d_or.low, deficit_oracle_high=d_or.high,
                             deficit_estimated=d_est.estimate, deficit_estimated_low=d_est.low,
                             deficit_estimated_high=d_est.high, change=ch.estimate, change_low=ch.low,
                             change_high=ch.high, paper_deficit=pv, answer=_answer(ch.low, ch.high, d_or.estimate),
                             n_resamples=n_resamples))
    return pd.DataFrame(rows, columns=list(DEFICIT_COLUMNS))


RANKING_COLUMNS = ("rank", "policy", "n_trials", "mpph", "mpph_low", "mpph_high", "gap_to_next", "gap_low",
                   "gap_high", "sfr", "sfr_low", "sfr_high", "posp", "reliability", "mpph_paper", "rank_paper",
                   "n_resamples")


def physical_ranking(log: pd.DataFrame, rng: np.random.Generator, *,
                     n_resamples: int = STATS_SETTINGS.n_resamples) -> pd.DataFrame:
    """The physical environment's policies ranked by MPPH (highest first)
    with 95 % intervals, beside Fig. 5's values and ranking
    (:data:`RANKING_COLUMNS`). ``gap_to_next`` = MPPH(this) - MPPH(next
    ranked), paired on shared heaps: an interval containing 0 means the two
    ranks are not told apart."""
    from sfo_repro.report.tables import summarise

    rng = as_generator(rng)
    fig5 = paper.paper_values()["fig5"]
    paper_rank = {p: i + 1 for i, p in enumerate(sorted(fig5, key=lambda p: -fig5[p]["mpph"]))}
    rows = []
    for policy, sub in log.groupby("policy", sort=False):
        rows.append({**summarise(sub, rng.spawn(1)[0], n_resamples=n_resamples), "policy": policy})
    out = pd.DataFrame(rows).sort_values("mpph", ascending=False, kind="stable").reset_index(drop=True)
    out["rank"] = np.arange(1, len(out) + 1)
    trials = per_trial_table(log)
    gaps = []
    for i in range(len(out)):
        if i + 1 < len(out):
            a, b, _ = paired_values(trials, "mpph", str(out.loc[i, "env"]), out.loc[i + 1, "policy"], out.loc[i, "policy"])
            r = bootstrap_compare(a, b, rng.spawn(1)[0], paired=True, n_resamples=n_resamples)
            gaps.append((r.estimate, r.low, r.high))
        else:
            gaps.append((float("nan"),) * 3)
    out["gap_to_next"], out["gap_low"], out["gap_high"] = zip(*gaps)
    out["mpph_paper"] = [fig5.get(p, {}).get("mpph", float("nan")) for p in out["policy"]]
    out["rank_paper"] = [paper_rank.get(p, 0) for p in out["policy"]]
    out["n_resamples"] = n_resamples
    return out[list(RANKING_COLUMNS)]


def ranking_summary(ranking: pd.DataFrame) -> str:
    """``swap > circle > ...`` with ``≈`` between ranks whose gap interval
    contains 0, and the paper's order beside it."""
    ours = str(ranking["policy"].iloc[0])
    for i in range(1, len(ranking)):
        tied = ranking["gap_low"].iloc[i - 1] <= 0 <= ranking["gap_high"].iloc[i - 1]
        ours += (" ≈ " if tied else " > ") + str(ranking["policy"].iloc[i])
    return f"ours (estimated perception): {ours}; paper (Fig. 5): swap > circle > cache ≈ cluster > markov"
