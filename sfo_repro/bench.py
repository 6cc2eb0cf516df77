"""``sfo-repro bench``: how fast the simulated experiments run, and why.

Four measurements, all in one process run so that their ratios are free of
the machine's drift between runs:

1. **Per environment, optimised vs naive.** For each environment, ``trials``
   heaps (trial indices ``0 .. trials - 1`` of root seed ``seed``), each
   generated once per mode and cleared by every policy of
   :attr:`BenchSettings.policies` (4 trials per heap, as in Table II). The
   *optimised* mode is the package's normal code path; the *naive* mode is the
   same code with its speed-ups switched off by flags (one implementation):
   a fixed ``resettle_max_steps`` after every pick instead of stopping at
   rest (:attr:`Simulator.settle_to_rest`), a fresh render on every
   observation (:attr:`Simulator.cache_render`), a rebuild on every load of
   a heap even when the world is still as loaded (:attr:`Simulator.reuse_load`),
   the planner's scene and the
   perception view rebuilt every attempt (``Episode(reuse_scene=False)``)
   and no disc-mask cache (:attr:`CirclePolicy.cache_masks`). The time is
   split into heap generation, world loading, settling after picks,
   rendering, planning (perception, masks, planning, choice) and outcome
   evaluation (``perf`` accumulators: off, they cost one ``is None`` test).
   Both modes see the same heaps; after the first pick the naive mode's
   longer settling moves objects differently, so its trials are the same
   *kind* of work, not the same attempts. Figures are medians over
   ``repeat`` repetitions; the ratio is naive seconds per trial over
   optimised seconds per trial.
2. **Scaling.** :func:`sfo_repro.run.execute.run_experiment` on
   ``scaling_trials`` heaps of ``scaling_env`` with 1 and with 2 worker
   processes (start-up included), into temporary directories, with the CPU
   seconds each run used (this process and its workers) and the load
   average: on a shared machine ``cpus_used_2w`` below 2 says the 2-worker
   run was not given two cores.
3. **Memory.** Resident memory (``/proc/self/statm``) sampled while one
   simulator runs ``memory_trials`` trials (heap ``i // 4``, policy ``i % 4``).
4. **Statistics.** :func:`sfo_repro.stats.bootstrap_compare` on two
   synthetic paired samples of ``bootstrap_trials`` trials with
   ``bootstrap_resamples`` resamples (median of ``repeat`` timings).

Before any timing, :func:`warm_up` runs one untimed trial per environment,
so the compiled planner kernels (:mod:`sfo_repro.jit`) are loaded, or
compiled on a fresh clone, outside the figures.

Peak memory is ``getrusage(RUSAGE_SELF).ru_maxrss`` of the bench process
(its children for the scaling runs are not included).
"""

from __future__ import annotations

import os
import platform
import resource
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

#: Phases of the time split, in report order.
PHASES = ("heap", "load", "settle", "render", "planning", "outcome", "other")
MODES = ("optimised", "naive")


@dataclass(frozen=True)
class BenchSettings:
    """What ``sfo-repro bench`` measures.

    envs : environments timed in both modes (Table II's four by default;
        ``physical`` optional).
    policies : policies run on every heap (Table II's four).
    trials : heaps per environment, mode and repetition (each heap gives
        ``len(policies)`` trials).
    repeat : repetitions; every reported figure is the median.
    scaling_env, scaling_trials : the 1-vs-2-worker run (0 skips it).
    memory_env, memory_trials : the long single-worker memory run (0 skips).
    memory_samples : resident-memory samples along it.
    bootstrap_trials, bootstrap_resamples : the statistics timing (0 skips).
    seed : root seed of every run.
    """

    envs: tuple[str, ...] = ("type", "placement", "both", "egad")
    policies: tuple[str, ...] = ("markov", "cluster", "circle", "swap")
    trials: int = 3
    repeat: int = 3
    scaling_env: str = "both"
    scaling_trials: int = 6
    memory_env: str = "both"
    memory_trials: int = 40
    memory_samples: int = 20
    bootstrap_trials: int = 8400  # Tables II + III at paper scale (experiments.PAPER: 8,000 + 400)
    bootstrap_resamples: int = 10_000
    seed: int = 0


def _rss_mib() -> float:
    """Current resident set size of this process, MiB."""
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


class _Worlds:
    """One simulator per mode (two pybullet clients in this process)."""

    def __init__(self):
        from sfo_repro.sim import Simulator

        self.sims = {"optimised": Simulator(), "naive": Simulator(settle_to_rest=False, cache_render=False, reuse_load=False)}
        self.sets = {}

    def objects(self, name: str):
        if name not in self.sets:
            from sfo_repro.objects.sets import load_object_set

            self.sets[name] = load_object_set(name)
        return self.sets[name]

    def close(self):
        for s in self.sims.values():
            s.close()


def _policy(name: str, config, naive: bool):
    from sfo_repro.policies import make_policy

    pol = make_policy(name, radius=config.radius, min_radius=config.min_radius, near_radius=config.policy.near_radius,
                      learned=config.policy.learned, env=config.env)
    if naive and hasattr(pol, "cache_masks"):
        pol.cache_masks = False
    return pol


def time_env(worlds: _Worlds, env_name: str, mode: str, settings: BenchSettings,
             tick: Callable[[], None] = lambda: None) -> dict:
    """Seconds per phase, trials and attempts of one environment in one mode."""
    from sfo_repro.perception import make_perception
    from sfo_repro.run import RunConfig, make_episode, make_heap, run_trial

    naive = mode == "naive"
    config = RunConfig(env=env_name, seed=settings.seed).for_policies(settings.policies)
    env = config.spec
    sim = worlds.sims[mode]
    object_set = worlds.objects(env.object_set)
    perception = make_perception(config.perception)
    sim_perf: dict = {}
    run_perf: dict = {}
    heap_perf: dict = {}  # the coding's share of heap generation
    heap_s = 0.0
    n_trials = n_attempts = n_picks = 0
    t_start = time.perf_counter()
    for trial in range(settings.trials):
        t0 = time.perf_counter()
        sim.perf = heap_perf
        try:
            heap = make_heap(sim, config, trial, object_set)
        finally:
            sim.perf = None
        heap_s += time.perf_counter() - t0
        sim.perf = sim_perf
        try:
            for name in settings.policies:
                episode = make_episode(sim, config, object_set.objects, perception, reuse_scene=not naive)
                rows, _ = run_trial(episode, heap, _policy(name, config, naive), seed=config.seed, trial=trial,
                                    timing=config.timing, radius=config.radius, perf=run_perf)
                n_trials += 1
                n_attempts += len(rows)
                n_picks += sum(r.success for r in rows)
        finally:
            sim.perf = None
        tick()
    total = time.perf_counter() - t_start
    split = {
        "heap": heap_s,
        "load": run_perf.get("load", 0.0),
        "settle": sim_perf.get("settle", 0.0),
        "render": sim_perf.get("render", 0.0),
        "planning": run_perf.get("planning", 0.0) - sim_perf.get("render", 0.0),
        "outcome": sim_perf.get("outcome", 0.0),
    }
    split["other"] = max(0.0, total - sum(split.values()))
    return {"seconds": total, "trials": n_trials, "attempts": n_attempts, "picks": n_picks,
            "settle_steps": int(sim_perf.get("settle_steps", 0)), "split_s": split,
            "heap_coding_s": heap_perf.get("coding", 0.0)}


def warm_up(worlds: _Worlds, settings: BenchSettings) -> float:
    """One untimed trial per environment (heap 0, the first policy, a seed no
    timed run uses), so that the compiled planner kernels are loaded from
    numba's cache (or compiled, on a fresh clone) before any timing starts,
    and no environment's figures carry that one-off cost. Returns its
    seconds."""
    t0 = time.perf_counter()
    for env_name in dict.fromkeys(settings.envs):
        time_env(worlds, env_name, "optimised",
                 BenchSettings(envs=(env_name,), policies=settings.policies[:1], trials=1, seed=settings.seed + 1))
    return time.perf_counter() - t0


def _median_runs(runs: list[dict]) -> dict:
    """Median over repetitions of each figure of :func:`time_env`."""
    med = statistics.median
    seconds = med(r["seconds"] for r in runs)
    trials = runs[0]["trials"]
    out = {
        "seconds": seconds,
        "trials": trials,
        "attempts": int(med(r["attempts"] for r in runs)),
        "picks": int(med(r["picks"] for r in runs)),
        "settle_steps": int(med(r["settle_steps"] for r in runs)),
        "trials_per_s": med(r["trials"] / r["seconds"] for r in runs),
        "s_per_trial": med(r["seconds"] / r["trials"] for r in runs),
        "s_per_attempt": med(r["seconds"] / max(r["attempts"], 1) for r in runs),
        "split_s_per_trial": {k: med(r["split_s"][k] / r["trials"] for r in runs) for k in PHASES},
        # part of "heap": what a heap made from a cached placement still costs
        "heap_coding_s_per_trial": med(r["heap_coding_s"] / r["trials"] for r in runs),
    }
    out["split_fraction"] = {k: med(r["split_s"][k] / r["seconds"] for r in runs) for k in PHASES}
    return out


def time_scaling(settings: BenchSettings) -> dict:
    """Wall seconds of ``run_experiment`` with 1 and 2 workers (same trials)."""
    from sfo_repro.run import RunConfig, run_experiment

    config = RunConfig(env=settings.scaling_env, seed=settings.seed).for_policies(settings.policies)
    out = {"env": settings.scaling_env, "heaps": settings.scaling_trials,
           "trials": settings.scaling_trials * len(settings.policies), "load_average_before": os.getloadavg()[0]}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory(prefix="sfo_bench_") as tmp:
            cpu0 = _cpu_seconds()
            t0 = time.perf_counter()
            summary = run_experiment(config, settings.policies, settings.scaling_trials, tmp, workers=workers,
                                     progress=False)
            out[f"seconds_{workers}w"] = time.perf_counter() - t0
            out[f"cpu_seconds_{workers}w"] = _cpu_seconds() - cpu0
            if summary.errors:
                raise RuntimeError(f"scaling run with {workers} workers had errors: {sorted(summary.errors)}")
    out["load_average_after"] = os.getloadavg()[0]
    out["speedup_2w"] = out["seconds_1w"] / out["seconds_2w"]
    # CPU the 2-worker run got per wall second: < 2 means the machine did not give it two cores
    out["cpus_used_2w"] = out["cpu_seconds_2w"] / out["seconds_2w"]
    out["trials_per_s_2w"] = out["trials"] / out["seconds_2w"]
    return out


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process and its reaped children."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def time_memory(worlds: _Worlds, settings: BenchSettings, tick: Callable[[], None] = lambda: None) -> dict:
    """Resident memory while one simulator runs ``memory_trials`` trials."""
    from sfo_repro.perception import make_perception
    from sfo_repro.run import RunConfig, make_episode, make_heap, run_trial

    config = RunConfig(env=settings.memory_env, seed=settings.seed + 1).for_policies(settings.policies)
    env = config.spec
    sim = worlds.sims["optimised"]
    object_set = worlds.objects(env.object_set)
    perception = make_perception(config.perception)
    n = settings.memory_trials
    every = max(1, n // max(1, settings.memory_samples))
    samples: list[tuple[int, float]] = [(0, _rss_mib())]
    heap = None
    t0 = time.perf_counter()
    n_pol = len(settings.policies)
    for i in range(n):
        trial, k = divmod(i, n_pol)
        if k == 0:
            heap = make_heap(sim, config, trial, object_set)
        run_trial(make_episode(sim, config, object_set.objects, perception), heap,
                  _policy(settings.policies[k], config, False), seed=config.seed, trial=trial,
                  timing=config.timing, radius=config.radius)
        if (i + 1) % every == 0 or i + 1 == n:
            samples.append((i + 1, _rss_mib()))
        tick()
    rss = [r for _, r in samples]
    # growth over the second half: start-up allocations (object set, caches) are over by then
    half = [s for s in samples if s[0] >= n / 2] or samples
    slope = ((half[-1][1] - half[0][1]) / (half[-1][0] - half[0][0]) * 1000.0) if half[-1][0] > half[0][0] else 0.0
    return {"env": settings.memory_env, "trials": n, "seconds": time.perf_counter() - t0, "rss_start_mib": rss[0],
            "rss_end_mib": rss[-1], "rss_max_mib": max(rss), "growth_mib_per_1000_trials_second_half": slope,
            "samples": [{"trials": t, "rss_mib": r} for t, r in samples]}


def time_bootstrap(settings: BenchSettings) -> dict:
    """Median seconds of one paired bootstrap comparison over synthetic trials."""
    from sfo_repro.stats import bootstrap_compare

    rng = np.random.default_rng(settings.seed)
    n = settings.bootstrap_trials
    a = rng.gamma(2.0, 2.0, n)
    b = a * rng.uniform(0.3, 1.1, n)
    times = []
    for r in range(settings.repeat):
        t0 = time.perf_counter()
        bootstrap_compare(a, b, np.random.default_rng(r), paired=True, n_resamples=settings.bootstrap_resamples)
        times.append(time.perf_counter() - t0)
    return {"trials": n, "resamples": settings.bootstrap_resamples, "seconds": statistics.median(times),
            "seconds_all": times}


def run_bench(settings: BenchSettings = BenchSettings(), *, progress: bool = True) -> dict:
    """Run every measurement of :class:`BenchSettings`; returns a JSON-safe dict."""
    from sfo_repro.progress import tqdm

    from sfo_repro.environments import get_env
    from sfo_repro.errors import UserInputError

    for e in settings.envs + (settings.scaling_env, settings.memory_env):
        get_env(e)
    if settings.trials < 1 or settings.repeat < 1:
        raise UserInputError("--trials and --repeat must be >= 1")
    steps = (settings.repeat * len(settings.envs) * len(MODES) * settings.trials + settings.memory_trials
             + (2 if settings.scaling_trials else 0) + (1 if settings.bootstrap_trials else 0))
    bar = tqdm(total=steps, desc="bench", unit="step", disable=not progress, leave=False)
    tick = lambda: bar.update(1)  # noqa: E731
    t_all = time.perf_counter()
    result: dict = {"settings": asdict(settings), "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                                               "platform": platform.platform()}}
    worlds = _Worlds()
    try:
        bar.set_postfix_str("warm-up")
        result["warm_up_s"] = warm_up(worlds, settings)
        envs = {}
        for env_name in settings.envs:
            runs = {m: [] for m in MODES}
            for _ in range(settings.repeat):
                for mode in MODES:  # interleaved, so drift hits both modes alike
                    bar.set_postfix_str(f"{env_name} {mode}")
                    runs[mode].append(time_env(worlds, env_name, mode, settings, tick))
            med = {m: _median_runs(runs[m]) for m in MODES}
            ratio = statistics.median(n["seconds"] / n["trials"] / (o["seconds"] / o["trials"])
                                      for o, n in zip(runs["optimised"], runs["naive"]))
            envs[env_name] = {**med, "naive_over_optimised": ratio}
        result["envs"] = envs
        if settings.memory_trials:
            bar.set_postfix_str("memory")
            result["memory"] = time_memory(worlds, settings, tick)
    finally:
        worlds.close()
    if settings.scaling_trials:
        bar.set_postfix_str("1 vs 2 workers")
        result["scaling"] = time_scaling(settings)
        bar.update(2)
    if settings.bootstrap_trials:
        bar.set_postfix_str("bootstrap")
        result["bootstrap"] = time_bootstrap(settings)
        bar.update(1)
    bar.close()
    result["peak_rss_mib"] = _peak_rss_mib()
    result["seconds"] = time.perf_counter() - t_all
    result["projection"] = project(result)
    return result


def project(result: dict) -> dict:
    """Wall time of Tables II and III at paper scale from the optimised
    per-trial times, on 2 workers at the measured speed-up (2x when scaling
    was not measured). Environments not measured take the mean of those
    measured.

    The plan is the paper's (:data:`sfo_repro.experiments.PAPER`).
    Table II: 4 environments x 4 policies x 500 trials. Environments with
    the same object set start from the same placements (the heap cache
    settles each once, :class:`~sfo_repro.sim.heap.HeapCache`), so dropping
    and settling is counted once per object set (``type``, ``placement`` and
    ``both`` share SFO's; ``egad`` has its own) and every environment pays
    its coding (``heap_coding_s_per_trial``). Table III: 4 radii x 100
    circle trials on ``placement``; r = 0.015 m is Table II's run, so 300
    new trials, all on cached coded heaps. 8,400 trials in all, 8,300 simulated.
    """
    from sfo_repro.environments import get_env
    from sfo_repro.experiments import PAPER

    TABLE_II_ENVS, TABLE_III_ENV = PAPER.table2_envs, PAPER.table3_env

    envs = result.get("envs", {})
    per = {e: v["optimised"]["s_per_trial"] for e, v in envs.items()}
    if not per:
        return {}
    coding = {e: v["optimised"].get("heap_coding_s_per_trial", 0.0) for e, v in envs.items()}
    settle = {e: v["optimised"]["split_s_per_trial"]["heap"] - coding[e] for e, v in envs.items()}  # drop + settle
    mean, mean_settle = float(np.mean(list(per.values()))), float(np.mean(list(settle.values())))
    mean_coding = float(np.mean(list(coding.values())))
    # a trial on a cached placement: everything but dropping and settling
    work = {e: per.get(e, mean) - settle.get(e, mean_settle) for e in (*TABLE_II_ENVS, TABLE_III_ENV)}
    groups: dict[tuple, list[float]] = {}
    for e in TABLE_II_ENVS:
        spec = get_env(e)
        groups.setdefault((spec.object_set, spec.fixed_objects), []).append(settle.get(e, mean_settle))
    heaps_once = sum(float(np.mean(h)) for h in groups.values())
    table2 = PAPER.table2_trials * len(PAPER.table2_policies) * (sum(work[e] for e in TABLE_II_ENVS) + heaps_once)
    # the radius runs find Table II's coded heaps: no coding either
    table3 = PAPER.table3_new * (work[TABLE_III_ENV] - coding.get(TABLE_III_ENV, mean_coding))
    speedup = result.get("scaling", {}).get("speedup_2w", 2.0)
    one = table2 + table3
    total = PAPER.table2_total + PAPER.table3_total
    return {"trials": total, "trials_simulated": PAPER.table2_total + PAPER.table3_new, "worker_seconds": one,
            "table2_worker_seconds": table2,
            "table3_worker_seconds": table3, "wall_seconds_2w": one / speedup, "speedup_used": speedup,
            "paper_scale_estimate_min": one / speedup / 60.0}


def format_report(result: dict) -> str:
    """Human-readable tables of :func:`run_bench`'s result."""
    lines = []
    s = result["settings"]
    lines.append(f"sfo-repro bench: {s['trials']} heaps x {len(s['policies'])} policies per environment and mode, "
                 f"median of {s['repeat']} repeats ({result['machine']['cpus']} CPUs)")
    hdr = f"{'env':10s} {'mode':9s} {'trials/s':>8s} {'s/trial':>8s} " + " ".join(f"{p:>8s}" for p in PHASES)
    if "warm_up_s" in result:
        lines.append(f"warm-up (untimed; loads or compiles the planner kernels): {result['warm_up_s']:.1f} s")
    lines += ["", "per worker; seconds per trial by phase", hdr, "-" * len(hdr)]
    for e, v in result.get("envs", {}).items():
        for m in MODES:
            r = v[m]
            lines.append(f"{e:10s} {m:9s} {r['trials_per_s']:8.2f} {r['s_per_trial']:8.3f} "
                         + " ".join(f"{r['split_s_per_trial'][p]:8.3f}" for p in PHASES))
        lines.append(f"{'':10s} naive / optimised = {v['naive_over_optimised']:.2f}x")
    if "scaling" in result:
        sc = result["scaling"]
        lines += ["", f"scaling ({sc['env']}, {sc['trials']} trials): 1 worker {sc['seconds_1w']:.1f} s, "
                      f"2 workers {sc['seconds_2w']:.1f} s, speed-up {sc['speedup_2w']:.2f}x "
                      f"({sc['cpus_used_2w']:.2f} CPUs busy; load average {sc['load_average_before']:.1f})"]
    if "memory" in result:
        mm = result["memory"]
        lines += ["", f"memory ({mm['env']}, {mm['trials']} trials in one worker): RSS {mm['rss_start_mib']:.0f} -> "
                      f"{mm['rss_end_mib']:.0f} MiB (max {mm['rss_max_mib']:.0f}); second-half growth "
                      f"{mm['growth_mib_per_1000_trials_second_half']:.1f} MiB per 1000 trials"]
    if "bootstrap" in result:
        b = result["bootstrap"]
        lines += ["", f"bootstrap: {b['resamples']} paired resamples over {b['trials']} trials in {b['seconds']:.2f} s"]
    pr = result.get("projection")
    if pr:
        lines += ["", f"projection, Tables II + III at paper scale ({pr['trials']} trials): {pr['worker_seconds'] / 60:.1f} "
                      f"worker-minutes, {pr['paper_scale_estimate_min']:.1f} min wall on 2 workers "
                      f"(speed-up {pr['speedup_used']:.2f}x)"]
    lines += ["", f"peak RSS {result['peak_rss_mib']:.0f} MiB; bench took {result['seconds']:.0f} s"]
    return "\n".join(lines)
