"""One trial: a policy clears one heap (the agent loop), and the worker side
that runs a heap's trials (its simulator, object sets and tasks).

A **trial** is one policy clearing one heap. It ends when (a) every object is
picked, (b) no grasp can be computed, or (c) ``max_failures`` (20) attempts in
a row fail -- the paper's three rules. Per-trial generators come from the
root seed and the trial index only (:func:`sfo_repro.rng.trial_rng`), so the
log does not depend on the number of workers, their order, or the executor.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

from sfo_repro import SIM_VERSION
from sfo_repro.environments import EnvSpec
from sfo_repro.episode import Episode
from sfo_repro.perception import make_perception
from sfo_repro.policies import DEFAULT_RADIUS, make_policy
from sfo_repro.policies.base import Policy
from sfo_repro.rng import trial_rng
from sfo_repro.run.spec import RunConfig
from sfo_repro.sim.settings import SimSettings
from sfo_repro.timing import TimingModel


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


def run_trial(episode: Episode, heap, policy: Policy, *, seed: int, trial: int, timing: TimingModel,
              radius: float = DEFAULT_RADIUS, perf: dict | None = None,
              stop_after_picks: int | None = None) -> tuple[list[Attempt], str]:
    """One trial: ``policy`` picks ``heap`` through ``episode`` as trial
    ``trial`` of root ``seed`` (the agent loop,
    :func:`sfo_repro.agent.run_episode`); returns (attempt rows, end reason).

    End reasons: ``"cleared"`` (a), ``"no_grasp"`` (b), ``"max_failures"`` (c,
    :attr:`Episode.max_failures`), and ``"stopped"`` when ``stop_after_picks``
    objects have been picked (``None``: never; for callers that look at the
    heap part-way, such as
    :func:`sfo_repro.report.perception.segmentation_quality`; the world is
    left as the last pick left it, so ``episode.sim.observe()`` shows that state).

    Planning is deterministic, as Dex-Net 4.0's (``PlannerSettings.deterministic``:
    a fixed seed at every planning call, so one image gives one grasp); the
    attempt's stream ``plan/<n>`` gives the policy's tie coin between equal
    grippers (one draw per choice), so attempt ``n`` of every policy on a heap
    uses the same numbers (common random numbers). Execution noise is the
    episode's (stream ``exec``).

    radius : recorded in every row (the run's disc radius; swap's floor comes
        from the policy's own parameters, the perception's name from the episode).
    perf : as :func:`~sfo_repro.agent.run_episode`'s.
    """
    from sfo_repro.agent import Agent, run_episode

    env = episode.env
    plan_s, exec_s = timing.attempt(env)
    heap_id = f"{env.name}:{seed}:{trial}"
    min_radius = policy.params().get("min_radius")
    rows: list[Attempt] = []

    def record(episode, agent, grasp, feedback, t0):
        outcome = episode.outcome  # the simulator's truth: for the log, never for the policy
        slot = -1 if outcome.object_id is None else int(outcome.object_id)
        rows.append(Attempt(
            env=env.name, policy=policy.name, trial=trial, attempt=len(rows) + 1, seed=seed,
            heap=heap_id, n_objects=heap.n_objects, gripper=grasp.gripper, success=bool(outcome.success),
            failure_mode=outcome.failure_mode, object=slot,
            object_id=int(heap.object_ids[slot]) if slot >= 0 else -1,
            quality=float(grasp.quality), x=float(grasp.position[0]), y=float(grasp.position[1]),
            z=float(grasp.position[2]), pixel_row=int(grasp.pixel[0]), pixel_col=int(grasp.pixel[1]),
            n_candidates=sum(len(c) for c in agent.candidates.values()), plan_s=plan_s, exec_s=exec_s,
            duration_s=plan_s + exec_s, wall_s=time.perf_counter() - t0, perception=episode.perception.name,
            radius=radius, min_radius=min_radius, sim_version=SIM_VERSION,
        ))

    end = run_episode(episode, Agent(policy, env.grippers), heap, seed=seed, trial=trial, on_step=record,
                      stop_after_picks=stop_after_picks, perf=perf)
    if rows:
        rows[-1] = Attempt(**{**asdict(rows[-1]), "end_reason": end})
    return rows, end


def make_episode(sim, config: RunConfig, objects, perception, **kwargs) -> Episode:
    """The episode of a trial of ``config`` (its environment, planner and rule (c);
    ``kwargs`` go to :class:`~sfo_repro.episode.Episode` and win)."""
    return Episode(sim, config.spec, objects, **{"perception": perception, "planner": config.planner,
                                                 "max_failures": config.max_failures, **kwargs})


def no_attempt_row(env: EnvSpec, policy: str, heap, *, seed: int, trial: int, perception_name: str,
                   radius: float, min_radius: float | None) -> dict:
    """The log row of a trial that ended before its first attempt (rule (b)
    at step one): ``attempt = 0``, ``success`` and every per-attempt field
    empty (:mod:`sfo_repro.attempt_log`), so the trial still counts, with
    r = 0 (:mod:`sfo_repro.metrics`)."""
    row = {name: None for name in ATTEMPT_COLUMNS}
    row.update(env=env.name, policy=policy, trial=trial, attempt=0, seed=seed, heap=f"{env.name}:{seed}:{trial}",
               n_objects=heap.n_objects, object=-1, object_id=-1, n_candidates=0, plan_s=0.0, exec_s=0.0,
               duration_s=None, wall_s=0.0, perception=perception_name, radius=radius, min_radius=min_radius,
               sim_version=SIM_VERSION, end_reason="no_grasp")
    return row


def make_heap(sim, config: RunConfig, trial: int, object_set, coding_seed: int | None = None):
    """The heap of trial ``trial``: drawn from the "heap" stream, coded from
    the "coding" stream (placement patches from the root seed and object id).

    coding_seed : the root seed of the heap-independent placement patches
        (``None``: the run's own seed, as every run). The learning study
        (:mod:`sfo_repro.studies.learned`) draws new heaps under a seed of
        its own with the evaluation's patches: the same coded objects
        ("the same set of SFOs"), never an evaluation heap."""
    from sfo_repro.sim.heap import choose_objects, generate_heap

    env = config.spec
    ids = choose_objects(env, len(object_set), trial_rng(config.seed, trial, "heap/objects"))
    return generate_heap(sim, env, object_set.objects, ids, trial_rng(config.seed, trial, "heap"),
                         coding_rng=trial_rng(config.seed, trial, "coding"),
                         root_seed=config.seed if coding_seed is None else coding_seed)


def code_cached_heap(config: RunConfig, trial: int, object_set, placement: dict):
    """The heap :func:`make_heap` would make, from its cached placement
    (:class:`~sfo_repro.sim.heap.HeapCache`): coded from the same "coding" stream."""
    from sfo_repro.sim.heap import code_placement

    return code_placement(config.spec, object_set.objects, placement, trial_rng(config.seed, trial, "coding"),
                          root_seed=config.seed, settings=config.sim.coding)


@dataclass(frozen=True)
class TrialTask:
    """One heap and the policies still to run on it (picklable)."""

    config: RunConfig
    trial: int
    policies: tuple[str, ...]
    heap: dict | None = None  # this run's heap of the trial, or None to make it
    placement: dict | None = None  # a cached placement to code (HeapCache), or None to generate it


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
    never pickled; rebuilt only when a task asks for other world settings)
    and the object sets it has loaded. It outlives the runs of one process,
    so a notebook's successive runs pay the start-up once."""

    def __init__(self):
        self.sim = None
        self.sets = {}

    def simulator(self, settings: SimSettings | None = None):
        settings = SimSettings() if settings is None else settings
        if self.sim is None or self.sim.settings != settings:
            from sfo_repro.sim import Simulator

            if self.sim is not None:
                self.sim.close()
            self.sim = Simulator(settings)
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


def warm_up(object_set: str, settings: SimSettings) -> None:
    """Worker entry point run when a pool starts: load the object set and
    build the simulator a run's tasks will need (no result)."""
    state = _state()
    state.objects(object_set)
    state.simulator(settings)


def run_chunk(tasks: Sequence[TrialTask]) -> list[TrialResult]:
    """Worker entry point: :func:`run_task` on each task of a chunk, in order."""
    return [run_task(t) for t in tasks]


def run_task(task: TrialTask, instances: dict[str, Policy] | None = None) -> TrialResult:
    """Worker entry point: build (or reuse) the heap, run each policy on it.
    ``instances`` : policy objects to use instead of fresh ones, by name."""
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
        sim = state.simulator(config.sim)
        if heap_dict is not None:
            heap = Heap.from_dict(heap_dict)
        elif task.placement is not None:
            heap = code_cached_heap(config, task.trial, object_set, task.placement)
        else:
            heap = make_heap(sim, config, task.trial, object_set)
        heap_dict = heap.to_dict()
    except Exception:  # the heap itself failed: every policy of this trial fails
        err = traceback.format_exc()
        return TrialResult(task.trial, None, {}, {}, {p: err for p in task.policies}, time.perf_counter() - t0)
    perception = make_perception(config.perception, planner=config.planner, segmentation=config.segmentation,
                                 tracking=config.tracking)
    for name in task.policies:
        try:
            policy = (instances or {}).get(name) or make_policy(
                name, radius=config.radius, min_radius=config.min_radius, near_radius=config.policy.near_radius,
                matcher=getattr(perception, "matcher", None), learned=config.policy.learned, env=config.env)
            episode = make_episode(sim, config, object_set.objects, perception)
            trial_rows, end = run_trial(episode, heap, policy, seed=config.seed, trial=task.trial,
                                        timing=config.timing, radius=config.radius)
            rows[name] = [asdict(r) for r in trial_rows] or [no_attempt_row(
                env, name, heap, seed=config.seed, trial=task.trial, perception_name=config.perception,
                radius=config.radius, min_radius=policy.params().get("min_radius"))]
            ends[name] = end
        except Exception:
            errors[name] = traceback.format_exc()
    return TrialResult(task.trial, heap_dict, rows, ends, errors, time.perf_counter() - t0)
