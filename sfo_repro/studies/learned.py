"""The learned policy's data, training and learning study (``sfo-repro
train-learned``, ``sfo-repro learning-curve``; notebook 10).

The paper's question (Sec. VIII): can a policy with many grasp attempts and
their rewards on the same set of SFOs learn to correct the predicted grasp
qualities, or is there no significant correlation between the failures an
SFO causes and its depth image? This module answers it in simulation with
the ``learned`` policy (:mod:`sfo_repro.policies.learned`).

Heaps
-----
* **Training heaps** are trials ``0 .. n - 1`` under :data:`LEARN_SEED`,
  which no evaluation and no other study uses, coded with the evaluation's
  placement patches (``coding_seed`` = the evaluation's root seed,
  :func:`sfo_repro.run.make_heap`): the same coded objects -- "the same set
  of SFOs" -- in heaps no evaluation ever sees. (``type`` coding is drawn
  per heap, so there the objects' failures never repeat across heaps; EGAD
  has no coding and the physical emulation's porous objects are porous in
  every heap.)
* **Held-out heaps** are trials ``0 .. N - 1`` of the evaluation's root seed
  (0): Table II's heaps, so Markov and swap come from the same cached runs
  and every comparison is paired by heap.

Training data are the attempts of the learned policy with its within-heap
memory only (no network yet) on the training heaps: what the robot saw
(features of the grasp it executed) and its reward. The network
(:func:`train_correction`) is fit to those by log-loss on the corrected
log-odds ``logit q + f(x)``, full batch, seeded, torch on CPU.

Results (:func:`learning_curve`)
---------------------------------
* ``curve``: MPPH, SFR, POSP and reliability with bootstrap intervals per
  environment and number of training heaps (0 = within-heap memory only),
  beside Markov and swap on the same heaps;
* ``versus_swap``: learned minus swap in MPPH and SFR, paired bootstrap
  intervals and permutation p-values, per environment and size;
* ``causes``: on the held-out attempts of the largest size, the AUC of each
  score for telling a failure of one cause from a success -- the network's
  correction alone, the corrected probability, and the planner's quality --
  per failure cause (porous, coded placement, coded type, geometric), and
  split by whether the attempted object occurred in a training heap.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Root seed of the training heaps (no evaluation uses it: they use 0, 1, 3, 5, 7, 21).
LEARN_SEED = 6_291_469
#: Training heaps of the learning curve (0 = the within-heap memory alone).
TRAINING_SIZES = (0, 10, 30, 100, 300)
#: Environments of the learning curve.
CURVE_ENVS = ("type", "placement", "both", "egad", "physical")
#: Failure causes of the per-cause AUC, by the simulator's failure label (never shown to the policy).
CAUSES = {"porous": ("porous_surface",), "placement": ("gripper_placement",), "type": ("gripper_type",)}
GEOMETRIC = "geometric"


@dataclass(frozen=True)
class TrainSettings:
    """The correction network's training (fixed before any comparison).

    hidden : units of the hidden layer.  steps : most full-batch Adam steps.
    lr : Adam's step size.  weight_decay : L2 penalty on the weights (Adam's).
    validation_every : every this-many-th training heap (heaps ``k, 2k, ...``
        counted from 1) is held out, and the weights kept are those of the
        step with the least held-out log-loss (checked every ``check_every``
        steps; step 0, the uncorrected planner, included): early stopping,
        so that a few heaps' network corrects little rather than memorise
        them. With fewer than ``validation_every`` heaps nothing is held out
        and all ``steps`` are taken.
    seed : torch's seed (initial weights).
    """

    hidden: int = 32
    steps: int = 400
    lr: float = 3e-3
    weight_decay: float = 1e-2
    validation_every: int = 5
    check_every: int = 10
    seed: int = 0


# ------------------------------------------------------------------ collection


@dataclass(frozen=True)
class HeapJob:
    """One heap for the learned policy: run ``config`` (its ``policy.learned``
    set) on trial ``trial``, heaps coded with ``coding_seed`` (None: the run's)."""

    config: object
    trial: int
    coding_seed: int | None = None


@dataclass
class Collected:
    """Attempts of the learned policy on a set of heaps: the attempt log
    (``rows``, the trial runner's columns), the policy's experience arrays
    (:func:`~sfo_repro.policies.learned.experience_arrays`, one row per
    attempt, in log order) with ``trial`` per row, and each heap's object ids."""

    rows: list
    experience: dict
    objects: dict
    seconds: float = float("nan")  # wall seconds the collection took when it ran (NaN: not recorded)

    @property
    def attempt_seconds(self) -> float:
        """Seconds the workers spent in the attempts (the log's ``wall_s``,
        summed): the collection's simulation cost without heap generation,
        whatever the worker count, and known for a cached collection too."""
        return float(sum(float(r["wall_s"] or 0.0) for r in self.rows))

    def frame(self):
        """The attempt log as a DataFrame (built once; callers must not modify it)."""
        if getattr(self, "_frame", None) is None:
            import pandas as pd

            from sfo_repro.run.trial import ATTEMPT_COLUMNS

            self._frame = pd.DataFrame(self.rows, columns=list(ATTEMPT_COLUMNS)).convert_dtypes(
                convert_integer=False, convert_boolean=False)
        return self._frame

    def upto(self, n_heaps: int) -> dict:
        """Experience of trials ``< n_heaps``."""
        keep = self.experience["trial"] < n_heaps
        return {k: v[keep] for k, v in self.experience.items()}


def _run_job(job: HeapJob):
    import traceback

    from sfo_repro.perception import make_perception
    from sfo_repro.policies import make_policy
    from sfo_repro.policies.learned import experience_arrays
    from sfo_repro.run.trial import _state, make_episode, make_heap, no_attempt_row, run_trial

    config = job.config
    try:
        state = _state()
        objects = state.objects(config.spec.object_set)
        sim = state.simulator(config.sim)
        heap = make_heap(sim, config, job.trial, objects, coding_seed=job.coding_seed)
        perception = make_perception(config.perception)
        policy = make_policy("learned", learned=config.policy.learned, env=config.env)
        episode = make_episode(sim, config, objects.objects, perception)
        rows, _ = run_trial(episode, heap, policy, seed=config.seed, trial=job.trial, timing=config.timing,
                            radius=config.radius)
        rows = [dataclasses.asdict(r) for r in rows] or [no_attempt_row(
            config.spec, "learned", heap, seed=config.seed, trial=job.trial, perception_name=config.perception,
            radius=config.radius, min_radius=None)]
        return job.trial, rows, experience_arrays(policy.experience), [int(i) for i in heap.object_ids], None
    except Exception:  # noqa: BLE001 - reported with the trial by the caller
        return job.trial, [], {}, [], traceback.format_exc()


def _run_jobs(jobs):
    """Worker entry point: one chunk of heap jobs."""
    return [_run_job(j) for j in jobs]


def _collect_key(config, trials: range, coding_seed: int | None) -> str:
    from sfo_repro import SIM_VERSION
    from sfo_repro.run.spec import canonical_digest

    return canonical_digest({"run": config.digest(), "first": trials.start, "stop": trials.stop,
                             "coding_seed": coding_seed, "sim_version": SIM_VERSION, "format": 1})


def collect(config, trials: range, *, coding_seed: int | None = None, workers: int = 1, progress: bool = True,
            desc: str | None = None, cache: bool = True) -> Collected:
    """The learned policy of ``config`` (``policy.learned`` set) on ``trials``;
    cached under ``<cache>/learned/runs/`` by the run's digest, the trials
    and the coding seed (``cache=False``: always run)."""
    import pandas as pd

    from sfo_repro.errors import SfoReproError
    from sfo_repro.paths import cache_dir
    from sfo_repro.progress import tqdm
    from sfo_repro.run.parallel import chunk_tasks, map_chunks

    if config.policy.learned is None:
        raise ValueError("collect needs a run description with policy.learned set (RunConfig.for_policies)")
    key = _collect_key(config, trials, coding_seed)
    root = cache_dir() / "learned" / "runs"
    log_path, exp_path, obj_path = (root / f"{key}.{ext}" for ext in ("parquet", "npz", "json"))
    if cache and log_path.exists() and exp_path.exists() and obj_path.exists():
        try:
            with np.load(exp_path, allow_pickle=False) as z:
                exp = {k: z[k] for k in z.files}
            rows = pd.read_parquet(log_path).to_dict("records")
            meta = json.loads(obj_path.read_text())
            raw, seconds = (meta["objects"], float(meta.get("seconds", "nan"))) if "objects" in meta else (meta, float("nan"))
            objs = {int(k): v for k, v in raw.items()}
            return Collected(rows, exp, objs, seconds)
        except (OSError, ValueError, KeyError):
            pass  # damaged: run again and rewrite
    t_start = time.perf_counter()
    jobs = [HeapJob(config, t, coding_seed) for t in trials]
    results = {}
    bar = tqdm(total=len(jobs), desc=desc or f"learned: {config.env}", unit="heap", disable=not progress, leave=False)
    try:
        for chunk in map_chunks(_run_jobs, chunk_tasks(jobs, workers), workers):
            for res in chunk:
                results[res[0]] = res
                bar.update(1)
    finally:
        bar.close()
    failed = [(t, r[4]) for t, r in sorted(results.items()) if r[4] is not None]
    if failed:
        t, err = failed[0]
        raise SfoReproError(f"{len(failed)} heap(s) of the learned policy failed in {config.env}; first: trial {t}: "
                            f"{err.strip().splitlines()[-1]}")
    rows, parts, objs = [], [], {}
    for t in trials:
        _, r, e, o, _ = results[t]
        rows.extend(r)
        objs[t] = o
        if e:
            parts.append({**e, "trial": np.full(len(e["reward"]), t, np.int64)})
    exp = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]} if parts else {}
    out = Collected(rows, exp, objs, time.perf_counter() - t_start)
    if cache:
        from sfo_repro.paths import atomic_write_text

        root.mkdir(parents=True, exist_ok=True)
        out.frame().to_parquet(log_path.with_suffix(".tmp.parquet"), index=False)
        log_path.with_suffix(".tmp.parquet").replace(log_path)
        np.savez(exp_path.with_suffix(".tmp.npz"), **exp)
        exp_path.with_suffix(".tmp.npz").replace(exp_path)
        atomic_write_text(obj_path, json.dumps({"objects": {str(k): v for k, v in objs.items()},
                                                "seconds": out.seconds}))
    return out


def learned_config(env: str, seed: int, settings=None):
    """The run description of the learned policy in ``env`` under root ``seed``
    (``settings``: its :class:`~sfo_repro.policies.learned.LearnedSettings`;
    ``None``: the within-heap memory alone, the training heaps' policy)."""
    from sfo_repro.policies import LearnedSettings
    from sfo_repro.run import RunConfig

    settings = LearnedSettings(across=False) if settings is None else settings
    base = RunConfig(env=env, seed=seed)
    return dataclasses.replace(base, policy=dataclasses.replace(base.policy, learned=settings))


# -------------------------------------------------------------------- training


def auc(score: np.ndarray, positive: np.ndarray) -> float:
    """Area under the ROC curve of ``score`` for ``positive`` (ties count half;
    NaN without both classes): the Mann-Whitney statistic from average ranks."""
    from scipy.stats import rankdata

    score = np.asarray(score, np.float64)
    positive = np.asarray(positive, bool)
    n1, n0 = int(positive.sum()), int((~positive).sum())
    if n1 == 0 or n0 == 0:
        return float("nan")
    ranks = rankdata(score)
    return float((ranks[positive].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def train_correction(experience: dict, *, env: str, grippers: tuple[str, ...], n_heaps: int,
                     settings: TrainSettings = TrainSettings(), extra: dict | None = None):
    """The across-heap network fit to ``experience`` (features ``X``, log-odds
    ``logit_q``, ``reward``, ``trial``): minimises the mean log-loss of
    ``sigmoid(logit q + f(x))`` plus Adam's L2 penalty, full batch, with
    early stopping on held-out heaps (:class:`TrainSettings`), one CPU
    thread (deterministic on one machine). The last layer starts at zero,
    so an untrained network corrects nothing."""
    import torch

    from sfo_repro.policies.learned import LEARNED_FORMAT, make_model

    X = np.asarray(experience["X"], np.float64)
    y = np.asarray(experience["reward"], np.float64)
    lq = np.asarray(experience["logit_q"], np.float64)
    trial = np.asarray(experience["trial"], np.int64)
    if len(y) == 0:
        raise ValueError("no attempts to train the correction on")
    heaps = np.unique(trial)
    k = settings.validation_every
    held = set(heaps[k - 1::k].tolist()) if len(heaps) >= k else set()
    val = np.isin(trial, sorted(held))
    fit = ~val
    mean = X[fit].mean(axis=0)
    std = np.maximum(X[fit].std(axis=0), 1e-3)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(settings.seed)
        F = X.shape[1]
        l1 = torch.nn.Linear(F, settings.hidden)
        l2 = torch.nn.Linear(settings.hidden, 1)
        torch.nn.init.zeros_(l2.weight)
        torch.nn.init.zeros_(l2.bias)
        params = list(l1.parameters()) + list(l2.parameters())
        opt = torch.optim.Adam(params, lr=settings.lr, weight_decay=settings.weight_decay)
        Z = torch.tensor((X - mean) / std, dtype=torch.float32)
        T = torch.tensor(y, dtype=torch.float32)
        L = torch.tensor(lq, dtype=torch.float32)
        fit_t, val_t = torch.tensor(fit), torch.tensor(val)
        lossf = torch.nn.BCEWithLogitsLoss()

        def snapshot():
            return {"mean": mean, "std": std, "w1": l1.weight.detach().numpy().T.copy(),
                    "b1": l1.bias.detach().numpy().copy(), "w2": l2.weight.detach().numpy()[0].copy(),
                    "b2": np.float64(l2.bias.detach().numpy()[0])}

        def held_loss():
            with torch.no_grad():
                out = l2(torch.relu(l1(Z[val_t]))).squeeze(1)
                return float(lossf(L[val_t] + out, T[val_t]))

        best = (held_loss(), 0, snapshot()) if held else None
        for step in range(1, settings.steps + 1):
            opt.zero_grad()
            out = l2(torch.relu(l1(Z[fit_t]))).squeeze(1)
            loss = lossf(L[fit_t] + out, T[fit_t])
            loss.backward()
            opt.step()
            if held and step % settings.check_every == 0:
                v = held_loss()
                if v < best[0]:
                    best = (v, step, snapshot())
        arrays = best[2] if held else snapshot()
        best_step = best[1] if held else settings.steps
    finally:
        torch.set_num_threads(threads)
    record = {"format": LEARNED_FORMAT, "env": env, "grippers": list(grippers), "heaps": int(n_heaps),
              "samples": int(len(y)), "successes": int(y.sum()), "held_out_heaps": len(held),
              "held_out_samples": int(val.sum()), "steps_kept": int(best_step), "train": dataclasses.asdict(settings),
              "features": int(X.shape[1]), **(extra or {})}
    model = make_model(arrays, record)
    corrected = model.offset(X) + lq
    record["fit_auc_corrected"] = auc(corrected[fit], y[fit] > 0.5)
    record["fit_auc_planner"] = auc(lq[fit], y[fit] > 0.5)
    record["held_out_auc_corrected"] = auc(corrected[val], y[val] > 0.5) if held else float("nan")
    record["held_out_auc_planner"] = auc(lq[val], y[val] > 0.5) if held else float("nan")
    return make_model(arrays, record)


def train_env(env: str, n_heaps: int, *, eval_seed: int = 0, seed: int = LEARN_SEED, workers: int = 1,
              progress: bool = True, settings: TrainSettings = TrainSettings(), extra: dict | None = None):
    """Collect ``n_heaps`` training heaps of ``env`` and fit the network
    (returns (model, collected)); ``extra`` joins its record."""
    config = learned_config(env, seed)
    data = collect(config, range(n_heaps), coding_seed=eval_seed, workers=workers, progress=progress,
                   desc=f"training heaps: {env}")
    model = train_correction(data.upto(n_heaps), env=env, grippers=config.spec.gripper_names, n_heaps=n_heaps,
                             settings=settings, extra={"seed": seed, "coding_seed": eval_seed, **(extra or {})})
    return model, data


# ------------------------------------------------------------------ the study


def cause_of(failure_mode) -> str | None:
    """The per-cause AUC's cause of a failure label (None: a success)."""
    import pandas as pd

    if failure_mode is None or pd.isna(failure_mode):
        return None
    for cause, labels in CAUSES.items():
        if failure_mode in labels:
            return cause
    return GEOMETRIC


@dataclass
class LearningCurve:
    """The learning study's tables (pandas DataFrames) and its timings."""

    curve: object
    versus_swap: object
    causes: object
    training: object
    per_trial: object


def learning_curve(envs=CURVE_ENVS, sizes=TRAINING_SIZES, eval_heaps: int = 100, *, eval_seed: int = 0,
                   seed: int = LEARN_SEED, workers: int = 1, progress: bool = True, n_resamples: int = 2000,
                   n_permutations: int = 2000, settings: TrainSettings = TrainSettings()) -> LearningCurve:
    """The study of the module docstring: one network per environment and
    training size (saved by digest in the cache), the learned policy on the
    ``eval_heaps`` held-out heaps, Markov and swap on the same heaps."""
    import pandas as pd

    from sfo_repro.experiments import Execution, simulate
    from sfo_repro.metrics import compute_metrics, per_trial_table
    from sfo_repro.policies import LearnedSettings
    from sfo_repro.policies.learned import cache_weights_dir, save_model
    from sfo_repro.rng import trial_rng
    from sfo_repro.stats import bootstrap_mean, comparison_table

    sizes = tuple(sorted(set(int(s) for s in sizes)))
    curve_rows, vs_rows, cause_rows, train_rows, per_trials = [], [], [], [], []
    for ei, env in enumerate(envs):
        big = max(sizes)
        train = collect(learned_config(env, seed), range(big), coding_seed=eval_seed, workers=workers,
                        progress=progress, desc=f"{env}: {big} training heaps") if big > 0 else None
        base = simulate(env, ["markov", "swap"], eval_heaps, Execution(seed=eval_seed, workers=workers,
                                                                       progress=progress))
        base_pt = per_trial_table(base)
        per_trials.append(base_pt.assign(training_heaps=-1))
        # (policy, training heaps, per-trial table, attempt log) of each point of the curve
        points = [(p, None, base_pt[base_pt["policy"] == p], base[base["policy"] == p]) for p in ("markov", "swap")]
        seen_objects = set()
        for size in sizes:
            t1 = time.perf_counter()
            if size == 0:
                learned = LearnedSettings(across=False)
                model = None
            else:
                model = train_correction(train.upto(size), env=env, grippers=learned_config(env, seed).spec.gripper_names,
                                         n_heaps=size, settings=settings, extra={"seed": seed, "coding_seed": eval_seed})
                save_model(cache_weights_dir() / model.digest, model)
                learned = LearnedSettings(weights=model.digest)
            train_s = time.perf_counter() - t1
            ev = collect(learned_config(env, eval_seed, learned), range(eval_heaps), workers=workers,
                         progress=progress, desc=f"{env}: learned after {size} heaps")
            pt = per_trial_table(ev.frame()).assign(training_heaps=size)
            per_trials.append(pt)
            points.append(("learned", size, pt, ev.frame()))
            train_rows.append({"env": env, "training_heaps": size, "samples": 0 if model is None else model.record["samples"],
                               "weights": None if model is None else model.digest,
                               **{f"{k}": np.nan if model is None else model.record[k] for k in (
                                   "steps_kept", "held_out_auc_corrected", "held_out_auc_planner")},
                               "collect_wall_s": train.seconds if size == big and train is not None else np.nan,
                               "collect_attempt_s": train.attempt_seconds if size == big and train is not None else np.nan,
                               "train_s": train_s})
            both = pd.concat([pt, base_pt[base_pt["policy"] == "swap"]], ignore_index=True)
            cmp = comparison_table(both, rng=trial_rng(eval_seed, ei * 1000 + size, "learned/versus-swap"),
                                   baseline="swap", n_resamples=n_resamples, n_permutations=n_permutations)
            for _, r in cmp.iterrows():
                vs_rows.append({"env": env, "training_heaps": size, **{k: r[k] for k in (
                    "n_pairs", "mpph_baseline", "mpph_policy", "mpph_diff", "mpph_diff_low", "mpph_diff_high",
                    "sfr_baseline", "sfr_policy", "sfr_diff", "sfr_diff_low", "sfr_diff_high", "p_mpph", "p_sfr")}})
            if size == big and size > 0:
                seen_objects = {o for t in range(big) for o in train.objects.get(t, [])}
                cause_rows.extend(_cause_table(env, size, ev, seen_objects, trial_rng(eval_seed, ei, "learned/auc"),
                                               n_resamples))
        for policy, size, frame, log in points:
            for metric in ("mpph", "sfr", "posp"):
                vals = frame[metric].to_numpy(np.float64)
                res = bootstrap_mean(vals, trial_rng(eval_seed, ei, f"learned/curve/{metric}/{size}"),
                                     n_resamples=n_resamples)
                curve_rows.append({"env": env, "policy": policy, "training_heaps": size,
                                   "metric": metric, "estimate": res.estimate, "low": res.low, "high": res.high,
                                   "n_trials": len(vals)})
            curve_rows.append({"env": env, "policy": policy, "training_heaps": size, "metric": "reliability",
                               "estimate": float(compute_metrics(log)["reliability"].iloc[0]),  # the one definition
                               "low": np.nan, "high": np.nan, "n_trials": len(frame)})
    return LearningCurve(pd.DataFrame(curve_rows), pd.DataFrame(vs_rows), pd.DataFrame(cause_rows),
                         pd.DataFrame(train_rows), pd.concat(per_trials, ignore_index=True))


def _cause_table(env: str, size: int, ev: Collected, seen: set, rng, n_resamples: int) -> list[dict]:
    """Per-cause AUC rows of one environment's held-out attempts."""
    from sfo_repro.stats import percentile_interval

    df = ev.frame()
    df = df[df["attempt"] > 0].reset_index(drop=True)
    exp = ev.experience
    if not len(df) or not exp:
        return []
    if len(df) != len(exp["reward"]) or not np.array_equal(df["success"].to_numpy(bool), exp["reward"] > 0.5):
        raise AssertionError("the learned policy's experience does not line up with its attempt log")
    cause = np.array([cause_of(m) for m in df["failure_mode"].tolist()], dtype=object)
    success = df["success"].to_numpy(bool)
    obj_seen = np.array([int(o) in seen for o in df["object_id"].tolist()])
    scores = {"correction": -exp["offset"], "corrected": -exp["p_across"], "planner": -exp["logit_q"],
              "policy": -exp["p"]}
    rows = []
    for c in sorted({x for x in cause if x is not None}):
        for split, keep in (("all", np.ones(len(df), bool)), ("seen", obj_seen), ("unseen", ~obj_seen)):
            sel = keep & ((cause == c) | success)
            pos = (cause[sel] == c)
            if pos.sum() == 0 or (~pos).sum() == 0:
                continue
            row = {"env": env, "training_heaps": size, "cause": c, "objects": split,
                   "n_failures": int(pos.sum()), "n_successes": int((~pos).sum())}
            idx = np.flatnonzero(sel)
            for name, s in scores.items():
                row[f"auc_{name}"] = auc(s[idx], pos)
            # interval of the correction's AUC: attempts resampled (a heap's attempts are not independent;
            # read it as a guide)
            boot = []
            for _ in range(max(n_resamples // 10, 50)):
                b = rng.integers(0, len(idx), len(idx))
                boot.append(auc(scores["correction"][idx][b], pos[b]))
            ci = percentile_interval(np.asarray(boot), 0.95)
            row["auc_correction_low"], row["auc_correction_high"] = float(ci[0]), float(ci[1])
            rows.append(row)
    return rows


def write_weights(model, out_dir: Path | None = None) -> tuple[Path, Path]:
    """Ship ``model`` as ``<out_dir>/<env>.npz`` + ``.json`` (``out_dir``:
    ``sfo_repro/weights/learned/``)."""
    from sfo_repro.policies.learned import save_model, shipped_dir

    out_dir = shipped_dir() if out_dir is None else Path(out_dir)
    return save_model(out_dir / model.record["env"], model)
