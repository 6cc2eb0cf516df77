"""Trials and runs.

A **trial** is one policy clearing one heap. It ends when (a) every object is
picked, (b) no grasp can be computed, or (c) ``max_failures`` (20) attempts in
a row fail -- the paper's three rules.

A **run** is a set of trials of several policies in one environment under one
root seed. Trial ``i`` of every policy starts from the same heap (same
objects, coding and settled poses), and every policy draws its planning and
execution noise from the same per-trial streams: comparisons are paired
(common random numbers). Per-trial generators come from the root seed and the
trial index only (:func:`sfo_repro.rng.trial_rng`), so the log does not
depend on the number of workers, their order, or the executor.

On disk (``out_dir``)::

    run.json                          what determines the numbers (checked on reuse)
    heaps/trial-00007.json            the settled heap of trial 7 (shared by policies)
    log/<policy>/trial-00007.parquet  attempt rows of one trial
    done/<policy>/trial-00007.json    completion record (end reason, or the error)

Every file is written atomically (temporary file, then rename) as each trial
finishes: an interrupted run loses only the trials in flight, and running the
same command again reuses what is done.
"""

from __future__ import annotations

import json
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from sfo_repro import SIM_VERSION
from sfo_repro.environments import EnvSpec, get_env
from sfo_repro.errors import UserInputError
from sfo_repro.paths import atomic_write_text, writable_dir
from sfo_repro.perception import make_perception
from sfo_repro.policies import POLICIES, make_policy
from sfo_repro.policies.base import Policy
from sfo_repro.rng import trial_rng
from sfo_repro.timing import TimingModel

#: The paper's rule (c): a trial ends after this many failures in a row.
MAX_FAILURES = 20


@dataclass(frozen=True)
class RunConfig:
    """Everything that determines a run's numbers (except which policies and
    how many trials: those only select *which* trials exist).

    env : environment name.  seed : root seed (>= 0).
    radius, min_radius : circle/swap disc radius r and swap's floor r' (metres).
    perception : ``"oracle"`` (the paper's simulation) or ``"estimated"`` (depth only).
    max_failures : rule (c).
    """

    env: str
    seed: int = 0
    radius: float = 0.015
    min_radius: float | None = None
    perception: str = "oracle"
    max_failures: int = MAX_FAILURES
    timing: TimingModel = field(default_factory=TimingModel)
    sim_version: str = SIM_VERSION

    def __post_init__(self):
        get_env(self.env)
        if self.seed < 0:
            raise UserInputError(f"seed must be >= 0, got {self.seed}")
        if not self.radius > 0:
            raise UserInputError(f"radius must be > 0 metres, got {self.radius}")
        if self.min_radius is not None and not 0 < self.min_radius <= self.radius:
            raise UserInputError(f"min radius must lie in (0, radius], got {self.min_radius}")
        make_perception(self.perception)
        if self.max_failures < 1:
            raise UserInputError("max_failures must be >= 1")

    @property
    def spec(self) -> EnvSpec:
        return get_env(self.env)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["timing"] = asdict(self.timing)
        return d


@dataclass(frozen=True)
class Attempt:
    """One row of the attempt log (see :mod:`sfo_repro.attempt_log` for the
    column meanings). Positions are the *planned* grasp, metres."""

    env: str
    policy: str
    trial: int
    attempt: int
    seed: int
    heap: str
    n_objects: int
    gripper: str
    success: bool
    failure_mode: str | None
    object: int
    object_id: int
    quality: float
    x: float
    y: float
    z: float
    pixel_row: int
    pixel_col: int
    n_candidates: int
    plan_s: float
    exec_s: float
    duration_s: float
    wall_s: float
    perception: str
    radius: float
    min_radius: float | None
    sim_version: str
    end_reason: str | None = None


#: Columns that hold measured wall time: the only ones allowed to differ
#: between two runs with the same seed.
WALL_TIME_COLUMNS = ("wall_s",)
ATTEMPT_COLUMNS = tuple(f.name for f in fields(Attempt))


# --------------------------------------------------------------------- trials


def run_trial(sim, env: EnvSpec, heap, objects, policy: Policy, *, seed: int, trial: int,
              perception, timing: TimingModel, max_failures: int = MAX_FAILURES,
              radius: float = 0.015, min_radius: float | None = None,
              perception_name: str = "oracle", reuse_scene: bool = True,
              perf: dict | None = None) -> tuple[list[Attempt], str]:
    """Run one policy on one heap; returns (attempt rows, end reason).

    End reasons: ``"cleared"`` (a), ``"no_grasp"`` (b), ``"max_failures"`` (c).

    The planner's cross-entropy sampling draws from stream ``plan/<n>`` for
    attempt ``n`` (re-plans after :meth:`Policy.relax` continue that stream),
    so it is stochastic from attempt to attempt, as Dex-Net's CEM policy is,
    while attempt ``n`` of every policy on a heap uses the same numbers
    (common random numbers). Execution noise comes from stream ``exec``.
    The planner's per-observation work is done once per heap state
    (``reuse_scene``; False re-observes and re-prepares every attempt, the
    naive mode of ``sfo-repro bench``, with the same rows).

    perf : ``None``, or a dict accumulating wall seconds under ``"load"``
        (rebuilding the heap's world) and ``"planning"`` (observation,
        perception, masks, planning and choice, rendering included: the
        simulator's own ``perf`` splits rendering out).
    """
    from sfo_repro.planner import plan, prepare

    exec_rng = trial_rng(seed, trial, "exec")
    t_load = time.perf_counter() if perf is not None else 0.0
    sim.load(heap, objects)
    if perf is not None:
        perf["load"] = perf.get("load", 0.0) + time.perf_counter() - t_load
    policy.reset()
    perception.reset()
    names = env.gripper_names
    plan_s, exec_s = timing.attempt(env)
    heap_id = f"{env.name}:{seed}:{trial}"
    rows: list[Attempt] = []
    streak = 0
    end = "cleared"
    scene = view = None
    while sim.remaining:
        t0 = time.perf_counter()
        if scene is None or not reuse_scene:  # the world changed (or first step): observe and prepare once
            obs = sim.observe()
            view = perception.view(obs, heap.object_ids, names)
            scene = prepare(obs)
        plan_rng = trial_rng(seed, trial, f"plan/{len(rows) + 1}")
        while True:
            candidates = plan(scene, env.grippers, plan_rng, masks=policy.masks(view), segments=view.segments)
            if any(candidates.values()) or not policy.relax():
                break
        grasp = policy.choose(candidates, names)
        if perf is not None:
            perf["planning"] = perf.get("planning", 0.0) + time.perf_counter() - t0
        if grasp is None:
            end = "no_grasp"
            break
        outcome = sim.execute(grasp, env.gripper(grasp.gripper), exec_rng)
        policy.update(grasp, outcome, view)
        if outcome.success:
            scene = None
        slot = -1 if outcome.object_id is None else int(outcome.object_id)
        rows.append(Attempt(
            env=env.name, policy=policy.name, trial=trial, attempt=len(rows) + 1, seed=seed, heap=heap_id,
            n_objects=heap.n_objects, gripper=grasp.gripper, success=bool(outcome.success),
            failure_mode=outcome.failure_mode, object=slot,
            object_id=int(heap.object_ids[slot]) if slot >= 0 else -1,
            quality=float(grasp.quality), x=float(grasp.position[0]), y=float(grasp.position[1]),
            z=float(grasp.position[2]), pixel_row=int(grasp.pixel[0]), pixel_col=int(grasp.pixel[1]),
            n_candidates=sum(len(c) for c in candidates.values()), plan_s=plan_s, exec_s=exec_s,
            duration_s=plan_s + exec_s, wall_s=time.perf_counter() - t0, perception=perception_name,
            radius=radius, min_radius=min_radius, sim_version=SIM_VERSION,
        ))
        streak = 0 if outcome.success else streak + 1
        if streak >= max_failures:
            end = "max_failures"
            break
    if rows:
        rows[-1] = Attempt(**{**asdict(rows[-1]), "end_reason": end})
    return rows, end


# ------------------------------------------------------------- worker side


@dataclass(frozen=True)
class TrialTask:
    """One heap and the policies still to run on it (picklable)."""

    config: RunConfig
    trial: int
    policies: tuple[str, ...]
    heap: dict | None = None  # cached heap, or None to generate it


@dataclass(frozen=True)
class TrialResult:
    trial: int
    heap: dict | None
    rows: dict[str, list[dict]]
    ends: dict[str, str]
    errors: dict[str, str]
    seconds: float


class _WorkerState:
    """One per process: its simulator (one pybullet client, created here and
    never pickled) and the object sets it has loaded."""

    def __init__(self):
        self.sim = None
        self.sets = {}

    def simulator(self):
        if self.sim is None:
            from sfo_repro.sim import Simulator

            self.sim = Simulator()
        return self.sim

    def objects(self, name: str):
        if name not in self.sets:
            from sfo_repro.objects.sets import load_object_set

            self.sets[name] = load_object_set(name)
        return self.sets[name]


_STATE: _WorkerState | None = None


def _state() -> _WorkerState:
    global _STATE
    if _STATE is None:
        _STATE = _WorkerState()
    return _STATE


def make_heap(sim, config: RunConfig, trial: int, object_set):
    """The heap of trial ``trial``: drawn from the "heap" stream, coded from
    the "coding" stream (placement patches from the root seed and object id)."""
    from sfo_repro.sim.heap import choose_objects, generate_heap

    env = config.spec
    ids = choose_objects(env, len(object_set), trial_rng(config.seed, trial, "heap/objects"))
    return generate_heap(sim, env, object_set.objects, ids, trial_rng(config.seed, trial, "heap"),
                         coding_rng=trial_rng(config.seed, trial, "coding"), root_seed=config.seed)


def run_task(task: TrialTask) -> TrialResult:
    """Worker entry point: build (or reuse) the heap, run each policy on it."""
    from sfo_repro.sim.heap import Heap

    t0 = time.perf_counter()
    state = _state()
    config = task.config
    env = config.spec
    rows: dict[str, list[dict]] = {}
    ends: dict[str, str] = {}
    errors: dict[str, str] = {}
    heap_dict = task.heap
    try:
        object_set = state.objects(env.object_set)
        sim = state.simulator()
        heap = Heap.from_dict(heap_dict) if heap_dict is not None else make_heap(sim, config, task.trial, object_set)
        heap_dict = heap.to_dict()
    except Exception:  # the heap itself failed: every policy of this trial fails
        err = traceback.format_exc()
        return TrialResult(task.trial, None, {}, {}, {p: err for p in task.policies}, time.perf_counter() - t0)
    perception = make_perception(config.perception)
    for name in task.policies:
        try:
            policy = make_policy(name, radius=config.radius, min_radius=config.min_radius)
            trial_rows, end = run_trial(
                sim, env, heap, object_set.objects, policy, seed=config.seed, trial=task.trial,
                perception=perception, timing=config.timing, max_failures=config.max_failures,
                radius=config.radius, min_radius=policy.params().get("min_radius"),
                perception_name=config.perception,
            )
            rows[name] = [asdict(r) for r in trial_rows]
            ends[name] = end
        except Exception:
            errors[name] = traceback.format_exc()
    return TrialResult(task.trial, heap_dict, rows, ends, errors, time.perf_counter() - t0)


# -------------------------------------------------------------- run side


def _atomic_write_json(path: Path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, sort_keys=True) + "\n")


def _write_rows(path: Path, rows: list[dict]) -> None:
    import pandas as pd

    from sfo_repro.attempt_log import write_parquet

    # our own rows: validated by the tests, not on every write (the hot path)
    write_parquet(pd.DataFrame(rows, columns=list(ATTEMPT_COLUMNS)), path, overwrite=True, validate=False)


@dataclass
class RunDir:
    """The on-disk layout of one run (see the module docstring)."""

    root: Path

    def heap(self, trial: int) -> Path:
        return self.root / "heaps" / f"trial-{trial:05d}.json"

    def log(self, policy: str, trial: int) -> Path:
        return self.root / "log" / policy / f"trial-{trial:05d}.parquet"

    def done(self, policy: str, trial: int) -> Path:
        return self.root / "done" / policy / f"trial-{trial:05d}.json"

    def is_done(self, policy: str, trial: int) -> bool:
        p = self.done(policy, trial)
        if not p.exists():
            return False
        return json.loads(p.read_text()).get("error") is None

    def check_config(self, config: RunConfig, object_set_hash: str | None) -> None:
        """Write ``run.json`` or check that the existing one matches: a run
        directory never mixes trials made under different settings."""
        want = {"config": config.to_dict(), "object_set_hash": object_set_hash}
        path = self.root / "run.json"
        if path.exists():
            have = json.loads(path.read_text())
            if have != want:
                diff = [k for k in sorted(set(have["config"]) | set(want["config"]))
                        if have["config"].get(k) != want["config"].get(k)]
                if have.get("object_set_hash") != object_set_hash:
                    diff.append("object_set_hash")
                raise UserInputError(
                    f"{self.root} holds a run made with other settings ({', '.join(diff)}); "
                    "choose another --out directory")
        else:
            _atomic_write_json(path, want)


@dataclass(frozen=True)
class RunSummary:
    out_dir: Path
    n_tasks: int
    n_reused: int
    n_run: int
    errors: dict[tuple[str, int], str]
    seconds: float


def _executor_map(tasks: list[TrialTask], workers: int, scheduler: str | None) -> Iterable[TrialResult]:
    """Yield results as they finish (serial, local processes, or dask)."""
    if scheduler is not None:
        from distributed import Client, LocalCluster, as_completed

        if scheduler == "local":
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=40)
            client = Client(cluster)
        else:
            cluster = None
            client = Client(scheduler)
        try:
            futures = client.map(run_task, tasks, pure=False)
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
        return
    if workers <= 1:
        for t in tasks:
            yield run_task(t)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed as cf_completed

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = [pool.submit(run_task, t) for t in tasks]
        for fut in cf_completed(futures):
            yield fut.result()


def run_experiment(config: RunConfig, policies: Sequence[str], n_trials: int, out_dir: Path | str, *,
                   workers: int = 1, scheduler: str | None = None, progress: bool = True,
                   on_result: Callable[[TrialResult], None] | None = None) -> RunSummary:
    """Run (or finish) ``n_trials`` trials of each policy into ``out_dir``.

    Finished trials found in ``out_dir`` are reused; missing and failed ones
    are run. Trials that raise are recorded with their traceback under
    ``done/`` and reported in :attr:`RunSummary.errors`; the others go on.
    """
    from tqdm.auto import tqdm

    policies = tuple(dict.fromkeys(policies))
    for p in policies:
        if p not in POLICIES:
            raise UserInputError(f"unknown policy {p!r} (choose from {', '.join(POLICIES)})")
    if n_trials < 1:
        raise UserInputError(f"--trials must be >= 1, got {n_trials}")
    if workers < 1:
        raise UserInputError(f"--workers must be >= 1, got {workers}")
    out = RunDir(writable_dir(out_dir))
    object_set_hash = _object_set_hash(config.spec.object_set)
    out.check_config(config, object_set_hash)

    t0 = time.perf_counter()
    tasks = []
    n_reused = 0
    for trial in range(n_trials):
        todo = tuple(p for p in policies if not out.is_done(p, trial))
        n_reused += len(policies) - len(todo)
        if todo:
            hp = out.heap(trial)
            heap = json.loads(hp.read_text()) if hp.exists() else None
            tasks.append(TrialTask(config, trial, todo, heap))
    errors: dict[tuple[str, int], str] = {}
    bar = tqdm(total=len(tasks), desc=f"{config.env}: {len(tasks)} heaps", unit="heap", disable=not progress or not tasks,
               leave=False)
    for res in _executor_map(tasks, workers, scheduler):
        if res.heap is not None and not out.heap(res.trial).exists():
            _atomic_write_json(out.heap(res.trial), res.heap)
        for p, rows in res.rows.items():
            _write_rows(out.log(p, res.trial), rows)
            _atomic_write_json(out.done(p, res.trial), {"end_reason": res.ends[p], "n_attempts": len(rows), "error": None})
        for p, err in res.errors.items():
            errors[(p, res.trial)] = err
            _atomic_write_json(out.done(p, res.trial), {"end_reason": None, "n_attempts": 0, "error": err})
        if on_result is not None:
            on_result(res)
        bar.update(1)
    bar.close()
    return RunSummary(out.root, len(tasks), n_reused, len(tasks), errors, time.perf_counter() - t0)


def _object_set_hash(name: str) -> str | None:
    from sfo_repro.objects.sets import load_object_set

    return load_object_set(name).hash


def read_run(out_dir: Path | str, policies: Sequence[str] | None = None, n_trials: int | None = None):
    """The attempt log of a run directory as one DataFrame (rows sorted by
    policy, trial, attempt), optionally restricted to some policies and to
    trials ``< n_trials``.

    A trial that ended before its first attempt (rule (b) at step one)
    contributes no rows: the attempt log cannot represent it, so the metrics
    do not count it; ``done/<policy>/trial-*.json`` records it with
    ``n_attempts = 0``.
    """
    import pandas as pd

    out = RunDir(Path(out_dir))
    frames = []
    for path in sorted((out.root / "log").glob("*/trial-*.parquet")):
        policy = path.parent.name
        trial = int(path.stem.split("-")[1])
        if (policies is None or policy in policies) and (n_trials is None or trial < n_trials):
            frame = pd.read_parquet(path)
            if len(frame):  # a trial with no attempt (no grasp at its first step) has no rows
                frames.append(frame)
    if not frames:
        return pd.DataFrame(columns=list(ATTEMPT_COLUMNS))
    df = pd.concat(frames, ignore_index=True)
    return df.sort_values(["policy", "trial", "attempt"], kind="stable").reset_index(drop=True)

