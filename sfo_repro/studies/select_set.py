"""The procedure that chose the physical set: Markov clears calibration heaps.

The rule, its settings and the shipped result are
:mod:`sfo_repro.objects.physical_set` (which the simulator's coding reads);
this module runs the simulator, the planner and the Markov policy on the
calibration heaps (steps 2-3 of the procedure there) and applies the rule.
It is what ``sfo-repro select-set`` calls.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict

from sfo_repro.objects.physical_set import (
    ROLES, CandidateStats, PhysicalSet, SelectionSettings, _stats, calibration_heaps, candidate_pool, choose)


def calibration_heap(sim, env, objects, ids_by_role: dict[str, Sequence[int]], trial: int,
                     settings: SelectionSettings):
    """Drop and code calibration heap ``trial`` (porous candidates porous,
    placement candidates with both grippers' patches)."""
    import dataclasses

    from sfo_repro.records import HiddenProperties
    from sfo_repro.rng import trial_rng
    from sfo_repro.sim.coding import placement_patch
    from sfo_repro.sim.heap import generate_heap

    ids = tuple(ids_by_role["porous"]) + tuple(ids_by_role["placement"])
    heap = generate_heap(sim, env, objects, ids, trial_rng(settings.seed, trial, "heap"),
                         coding_rng=trial_rng(settings.seed, trial, "coding"), root_seed=settings.patch_seed)
    porous = set(ids_by_role["porous"])
    suction = frozenset(g.name for g in env.grippers if g.kind == "suction")
    by_id = {o.id: o for o in objects}
    hidden = tuple(
        HiddenProperties(ungraspable_by=suction, porous=True) if oid in porous
        else HiddenProperties(bad_faces={g: placement_patch(by_id[oid], g, settings.patch_seed) for g in env.gripper_names})
        for oid in heap.object_ids
    )
    return dataclasses.replace(heap, hidden=hidden)


def calibrate(settings: SelectionSettings = SelectionSettings(), *, progress: bool = True) -> tuple[list[CandidateStats], dict]:
    """Steps 1-3: Markov clears the calibration heaps of the candidates.

    Returns (per-candidate counts sorted by id, a JSON-safe record of the
    pools, the heaps and the totals). Only the Markov policy runs. Batches
    of new candidates are calibrated until each role has ``per_role``
    eligible candidates (or ``max_batches``; :func:`choose` then says what
    is missing).
    """
    from sfo_repro.environments import get_env
    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.sim import Simulator

    env = get_env("physical")
    object_set = load_object_set(settings.object_set)
    role_of: dict[int, str] = {}
    counts: dict[int, dict] = {}
    pools: list[dict] = []
    heaps: list[dict] = []
    n_attempts = n_success = 0
    with Simulator() as sim:
        for batch in range(settings.max_batches):
            eligible = {role: sum(1 for c in _stats(counts, role_of) if c.role == role and c.eligible)
                        for role in ROLES}
            if batch and all(n >= settings.per_role for n in eligible.values()):
                break
            pool = candidate_pool(settings, len(object_set), batch)
            pools.append(pool)
            for role in ROLES:
                for oid in pool[role]:
                    role_of[oid] = role
                    counts[oid] = {"heaps": 0, "attempts": 0, "successes": 0, "by_gripper": {},
                                   "other_attempts": 0, "other_successes": 0}
            batch_heaps = calibration_heaps(settings, pool, batch)
            first = len(heaps)
            heaps.extend(batch_heaps)
            n_attempts, n_success = _calibrate_heaps(sim, env, object_set, batch_heaps, first, settings, counts,
                                                     n_attempts, n_success, progress)
    stats = _stats(counts, role_of)
    record = {
        "pool": [{role: list(pool[role]) for role in ROLES} for pool in pools],
        "heaps": [{role: list(h[role]) for role in ROLES} for h in heaps],
        "markov_calibration": {"attempts": n_attempts, "successes": n_success},
    }
    return stats, record


def other_gripper_env(env):
    """``env`` with its jaw alone: the robot that tests "graspable by the other
    gripper" (the gripper that does not fail on a porous object)."""
    import dataclasses

    return dataclasses.replace(env, grippers=tuple(g for g in env.grippers if g.kind == "jaw"))


def _calibrate_heaps(sim, env, object_set, heaps, first: int, settings: SelectionSettings, counts: dict,
                     n_attempts: int, n_success: int, progress: bool) -> tuple[int, int]:
    from sfo_repro.progress import tqdm

    from sfo_repro.perception import make_perception
    from sfo_repro.policies import make_policy
    from sfo_repro.episode import Episode
    from sfo_repro.run import run_trial
    from sfo_repro.timing import TimingModel

    """Markov clears calibration heaps ``first``, ``first + 1``, ...; adds to ``counts``.
    Each heap is cleared twice from its settled state: by Markov with both
    grippers (the reliability) and by Markov with the jaw alone (graspability
    by the other gripper)."""
    jaw_env = other_gripper_env(env)
    for trial, ids in enumerate(tqdm(heaps, desc="calibration heaps", disable=not progress, leave=False), start=first):
        heap = calibration_heap(sim, env, object_set.objects, ids, trial, settings)
        for oid in heap.object_ids:
            counts[oid]["heaps"] += 1
        other, _ = run_trial(Episode(sim, jaw_env, object_set.objects, perception=make_perception("oracle"),
                                     max_failures=settings.max_failures),
                             heap, make_policy("markov"), seed=settings.seed, trial=trial, timing=TimingModel())
        for r in other:
            if r.object_id in counts:
                counts[r.object_id]["other_attempts"] += 1
                counts[r.object_id]["other_successes"] += int(r.success)
        rows, _ = run_trial(Episode(sim, env, object_set.objects, perception=make_perception("oracle"),
                                    max_failures=settings.max_failures),
                            heap, make_policy("markov"), seed=settings.seed, trial=trial, timing=TimingModel())
        for r in rows:
            n_attempts += 1
            n_success += int(r.success)
            if r.object_id in counts:
                c = counts[r.object_id]
                c["attempts"] += 1
                if r.success:
                    c["successes"] += 1
                    c["by_gripper"][r.gripper] = c["by_gripper"].get(r.gripper, 0) + 1
    return n_attempts, n_success


def select_physical_set(settings: SelectionSettings = SelectionSettings(), *, progress: bool = True,
                        code_commit: str | None = None) -> PhysicalSet:
    """Run the procedure (Markov only, calibration heaps only) and return the chosen set."""
    from sfo_repro import SIM_VERSION
    from sfo_repro.provenance import machine

    stats, record = calibrate(settings, progress=progress)
    chosen = choose(stats, settings.per_role)
    procedure = {
        "settings": asdict(settings),
        "sim_version": SIM_VERSION,
        "code_commit": code_commit,
        "machine": machine(),  # the choice depends on floating point: environment.md, "Physical emulation"
        **record,
        "candidates": [{**asdict(c), "reliability": None if c.attempts == 0 else round(c.reliability, 6),
                        "chosen": c.object_id in chosen[c.role]} for c in stats],
    }
    return PhysicalSet(chosen["porous"] + chosen["placement"], frozenset(chosen["porous"]), procedure)
