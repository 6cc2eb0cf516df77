"""Heaps: the record of one settled heap and how it is generated.

Generation follows sd-maskrcnn's recipe: objects are dropped one after the
other from ``drop_height`` (0.2 m) at a uniform position over the bin (shrunk
by ``drop_margin``) and a uniformly random orientation, ``drop_interval_steps``
apart; then the heap settles until every object's linear speed is below
``settle_linear_speed`` (0.005 m/s) and its angular speed below
``settle_angular_speed`` (0.1 rad/s), or ``settle_max_steps``.

Objects outside the bin (centre of mass not over the inner floor, or at or
above the wall tops) are dropped again at a fresh random pose, up to
``max_redrops`` (3) times each, then left out of the heap: their ids go to
``Heap.left_out`` and the heap has fewer slots. If no object stays,
:class:`~sfo_repro.errors.PlacementError` is raised.

A :class:`HeapCache` stores settled placements on disk by what determines
them (object set, root seed, trial, simulator version and settings), so every
run that starts from the same placement -- Table II's policies and its three
SFO environments, Table III's radii, the perception runs -- settles it once;
:func:`code_placement` codes it for an environment.

Drop poses and the per-heap coding draws (:func:`~sfo_repro.sim.coding.code_heap`)
come from separate streams -- ``coding_rng`` if given, else ``rng`` split
with ``rng.spawn(2)`` -- so the coding does not depend on how many re-drops
happened.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sfo_repro import SIM_VERSION
from sfo_repro.environments import HEAP_SIZE, EnvSpec
from sfo_repro.errors import PlacementError
from sfo_repro.objects.model import ObjectModel
from sfo_repro.records import HiddenProperties
from sfo_repro.sim.coding import CODING, PHYSICAL_OBJECT_IDS, code_heap
from sfo_repro.sim.settings import CodingSettings, SimSettings

Pose = tuple[tuple[float, float, float], tuple[float, float, float, float]]


@dataclass(frozen=True)
class Heap:
    """One settled heap.

    env : environment name.
    object_ids : (n,) set ids of the objects, one per heap slot 0..n-1.
    poses : per slot, ``(position (3,) metres, quaternion x, y, z, w (4,))``
        as tuples of floats, the settled pose of the object frame (centre of
        mass).
    hidden : per slot, the coded :class:`HiddenProperties`.
    left_out : ids that could not be placed inside the bin.
    settings_digest : :meth:`SimSettings.digest` of the generating world.
    sim_version : :data:`sfo_repro.SIM_VERSION` at generation.
    """

    env: str
    object_ids: tuple[int, ...]
    poses: tuple[Pose, ...]
    hidden: tuple[HiddenProperties, ...]
    left_out: tuple[int, ...] = ()
    settings_digest: str = ""
    sim_version: str = SIM_VERSION

    def __post_init__(self):
        if not len(self.object_ids) == len(self.poses) == len(self.hidden):
            raise ValueError("object_ids, poses and hidden must have one entry per slot")

    @property
    def n_objects(self) -> int:
        return len(self.object_ids)

    def to_dict(self) -> dict:
        """JSON-safe dict (floats survive a JSON round trip exactly)."""
        return {
            "env": self.env,
            "object_ids": [int(i) for i in self.object_ids],
            "poses": [[list(pos), list(orn)] for pos, orn in self.poses],
            "hidden": [
                {
                    "ungraspable_by": sorted(h.ungraspable_by),
                    "bad_faces": {g: sorted(int(f) for f in faces) for g, faces in sorted(h.bad_faces.items())},
                    "porous": bool(h.porous),
                }
                for h in self.hidden
            ],
            "left_out": [int(i) for i in self.left_out],
            "n_objects": self.n_objects,
            "settings_digest": self.settings_digest,
            "sim_version": self.sim_version,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Heap":
        return cls(
            env=str(d["env"]),
            object_ids=tuple(int(i) for i in d["object_ids"]),
            poses=_poses(d["poses"]),
            hidden=tuple(
                HiddenProperties(
                    ungraspable_by=frozenset(h["ungraspable_by"]),
                    bad_faces={g: frozenset(int(f) for f in faces) for g, faces in h["bad_faces"].items()},
                    porous=bool(h["porous"]),
                )
                for h in d["hidden"]
            ),
            left_out=tuple(int(i) for i in d["left_out"]),
            settings_digest=str(d.get("settings_digest", "")),
            sim_version=str(d.get("sim_version", "")),
        )


def placement_of(heap: dict) -> dict:
    """The physical part of a heap (``Heap.to_dict()`` form): which objects
    lie where, and which were left out -- everything but the coding."""
    return {k: heap[k] for k in ("object_ids", "poses", "left_out", "settings_digest", "sim_version")}


@dataclass(frozen=True)
class HeapCache:
    """Settled heaps on disk, named by what determines them.

    The settled poses do not depend on the environment's coding: the
    objects (:func:`choose_objects`: only ``fixed_objects`` and the object
    set matter), the drop poses (stream ``heap``) and the physics are the
    same in ``type``, ``placement`` and ``both``. The cache therefore holds
    two kinds of entry:

    - a *placement* (:func:`placement_of`), ``<root>/<key>.json``, keyed by
      a hash of :meth:`inputs` -- object set content hash, ``fixed_objects``,
      root seed, trial, heap size, :data:`SIM_VERSION` and
      :meth:`SimSettings.digest`; an environment's heap is that placement
      coded (:func:`code_placement`);
    - a *coded heap* (``Heap.to_dict()``), ``<root>/coded/<key>.json``, keyed
      additionally by the environment's full spec and the coding settings,
      so runs of one environment that differ only in radius or perception
      (Table III) do not even code it again.

    JSON round trips floats exactly, so a heap from the cache equals the
    generated one and the logs are identical with or without the cache.
    Each file holds ``{"key", "inputs", "placement" | "heap"}``, written
    atomically; an entry that cannot be read, or whose stored key, version or
    settings do not match, counts as missing (the caller regenerates and
    overwrites it).
    """

    root: Path
    settings: SimSettings = SimSettings()

    def inputs(self, env: EnvSpec, object_set_hash: str | None, seed: int, trial: int, coded: bool = False) -> dict:
        """Everything the placement (``coded``: the heap) of ``(env, seed, trial)`` depends on (JSON-safe)."""
        d = {"object_set": env.object_set, "object_set_hash": object_set_hash,
             "fixed_objects": bool(env.fixed_objects), "seed": int(seed), "trial": int(trial),
             "heap_size": HEAP_SIZE, "sim_version": SIM_VERSION, "settings_digest": self.settings.digest()}
        if coded:
            d.update(env=repr(env), coding=repr(self.settings.coding))
        return d

    def path(self, env: EnvSpec, object_set_hash: str | None, seed: int, trial: int,
             coded: bool = False) -> tuple[Path, str]:
        """(file, key) of one placement's (``coded``: heap's) entry."""
        text = json.dumps(self.inputs(env, object_set_hash, seed, trial, coded), sort_keys=True)
        key = hashlib.sha256(text.encode()).hexdigest()[:24]
        return Path(self.root) / ("coded" if coded else "") / f"{key}.json", key

    def get(self, env: EnvSpec, object_set_hash: str | None, seed: int, trial: int) -> dict | None:
        """The cached placement, or ``None`` if absent or unreadable."""
        path, key = self.path(env, object_set_hash, seed, trial)
        try:
            entry = json.loads(path.read_text())
            placement = entry["placement"]
            ok = (entry["key"] == key and placement["sim_version"] == SIM_VERSION
                  and placement["settings_digest"] == self.settings.digest()
                  and len(placement["object_ids"]) == len(placement["poses"]))
            _poses(placement["poses"])
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            ok = False
        return placement if ok else _damaged(path)

    def get_heap(self, env: EnvSpec, object_set_hash: str | None, seed: int, trial: int) -> dict | None:
        """The cached heap of ``env`` (``Heap.to_dict()`` form), or ``None`` if absent or unreadable."""
        path, key = self.path(env, object_set_hash, seed, trial, coded=True)
        try:
            entry = json.loads(path.read_text())
            heap = entry["heap"] if entry["key"] == key else None
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError):
            heap = None
        return heap if heap is not None and _valid_heap_dict(heap, self.settings) else _damaged(path)

    def put(self, env: EnvSpec, object_set_hash: str | None, seed: int, trial: int, heap: dict) -> None:
        """Store a heap of ``env`` (``Heap.to_dict()`` form) and its placement, replacing entries atomically."""
        from sfo_repro.paths import atomic_write_text

        for coded, field in ((False, "placement"), (True, "heap")):
            path, key = self.path(env, object_set_hash, seed, trial, coded)
            entry = {"key": key, "inputs": self.inputs(env, object_set_hash, seed, trial, coded),
                     field: heap if coded else placement_of(heap)}
            atomic_write_text(path, json.dumps(entry, sort_keys=True) + "\n")


def _damaged(path: Path) -> None:
    """A heap-cache entry that exists but cannot be used: say so (the caller regenerates and rewrites it)."""
    print(f"sfo-repro: regenerating damaged heap-cache entry {path}", file=sys.stderr)


def read_heap_dict(path: Path, settings: SimSettings = SimSettings()) -> dict | None:
    """A heap file's ``Heap.to_dict()`` form, or ``None`` when the file is
    missing, truncated, not a heap, or made by another simulator version or
    settings (the caller regenerates it)."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return d if _valid_heap_dict(d, settings) else None


def _valid_heap_dict(d, settings: SimSettings) -> bool:
    try:
        heap = Heap.from_dict(d)
    except (ValueError, KeyError, TypeError, AttributeError):
        return False
    return heap.sim_version == SIM_VERSION and heap.settings_digest == settings.digest()


def _poses(poses) -> tuple[Pose, ...]:
    return tuple((tuple(float(x) for x in pos), tuple(float(x) for x in orn)) for pos, orn in poses)


def choose_objects(env: EnvSpec, n_available: int, rng: np.random.Generator | None = None, count: int = HEAP_SIZE) -> tuple[int, ...]:
    """Set ids of the objects of one heap, in drop order.

    ``fixed_objects`` environments (``physical``) always use
    :data:`~sfo_repro.sim.coding.PHYSICAL_OBJECT_IDS` (the shipped selection, no rng);
    the others draw ``count`` distinct ids uniformly from ``rng``.
    """
    if env.fixed_objects:
        ids = PHYSICAL_OBJECT_IDS[:count]
        if max(ids) >= n_available:
            raise ValueError(f"the fixed objects need {max(ids) + 1} objects, the set has {n_available}")
        return ids
    if n_available < count:
        raise ValueError(f"need {count} objects, the set has {n_available}")
    if rng is None:
        raise ValueError("choosing objects at random needs an rng")
    return tuple(int(i) for i in rng.choice(n_available, size=count, replace=False))


def random_quaternion(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """Uniform random rotation as a quaternion x, y, z, w."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return tuple(float(x) for x in q)


def _drop_pose(sim, rng: np.random.Generator) -> tuple[np.ndarray, tuple]:
    s = sim.settings
    hx, hy = s.bin.bin_inner_x / 2 - s.heap.drop_margin, s.bin.bin_inner_y / 2 - s.heap.drop_margin
    pos = np.array([rng.uniform(-hx, hx), rng.uniform(-hy, hy), s.heap.drop_height])
    return pos, random_quaternion(rng)


def _drop(sim, model: ObjectModel, bit: int, others: list[int], rng: np.random.Generator) -> int:
    pos, orn = _drop_pose(sim, rng)
    uid = sim.spawn(model, pos, orn, group_bit=bit)
    for _ in range(sim.settings.heap.drop_lift_tries):
        if not sim.overlapping(uid, others):
            break
        pos = pos + np.array([0.0, 0.0, sim.settings.heap.drop_lift_step])
        sim.despawn(uid)
        uid = sim.spawn(model, pos, orn, group_bit=bit)
    return uid


def generate_heap(
    sim,
    env: EnvSpec,
    objects: Sequence[ObjectModel],
    object_ids: Sequence[int],
    rng: np.random.Generator,
    *,
    coding_rng: np.random.Generator | None = None,
    root_seed: int = 0,
) -> Heap:
    """Drop, settle and code one heap; leaves ``sim`` loaded with it.

    sim : a :class:`~sfo_repro.sim.world.Simulator` (its world is reset);
        with ``sim.perf`` set, the coding's wall seconds go to ``"coding"``.
    objects : the models to draw from, matched by ``ObjectModel.id``.
    object_ids : set ids to drop, in order (see :func:`choose_objects`).
    rng : this heap's generator: drop poses, and the coding too unless
        ``coding_rng`` is given (then ``rng`` is split with ``spawn(2)``).
    coding_rng : generator of the per-heap coding draws (which objects are
        type-coded, for which gripper).
    root_seed : run-level seed of the heap-independent placement patches.
    """
    by_id = {o.id: o for o in objects}
    missing = [int(i) for i in object_ids if int(i) not in by_id]
    if missing:
        raise ValueError(f"objects with ids {missing} are not in the given sequence")
    models = [by_id[int(i)] for i in object_ids]
    if coding_rng is None:
        place_rng, code_rng = rng.spawn(2)
    else:
        place_rng, code_rng = rng, coding_rng
    s = sim.settings
    sim.reset_world()
    uids: list[int] = []
    for k, model in enumerate(models):
        uids.append(_drop(sim, model, k + 1, uids, place_rng))
        sim.step(s.heap.drop_interval_steps)
    sim.settle(uids, s.heap.settle_max_steps)
    alive = [True] * len(models)
    for _ in range(s.heap.max_redrops):
        out = [k for k in range(len(models)) if alive[k] and not sim.inside_bin(uids[k])]
        if not out:
            break
        for k in out:
            sim.despawn(uids[k])
            others = [u for j, u in enumerate(uids) if alive[j] and j != k]
            uids[k] = _drop(sim, models[k], k + 1, others, place_rng)
            sim.step(s.heap.drop_interval_steps)
        sim.settle([u for j, u in enumerate(uids) if alive[j]], s.heap.settle_max_steps)
    for k in range(len(models)):
        if alive[k] and not sim.inside_bin(uids[k]):
            alive[k] = False
            sim.despawn(uids[k])
    kept = [k for k in range(len(models)) if alive[k]]
    if not kept:
        raise PlacementError(f"no object of {list(object_ids)} stayed inside the bin")
    placement = {
        "object_ids": [int(models[k].id) for k in kept],
        "poses": [sim.body_pose(uids[k]) for k in kept],
        "left_out": [int(models[k].id) for k in range(len(models)) if not alive[k]],
        "settings_digest": s.digest(),
        "sim_version": SIM_VERSION,
    }
    perf = sim.perf
    t0 = time.perf_counter() if perf is not None else 0.0
    heap = code_placement(env, objects, placement, code_rng, root_seed=root_seed, settings=sim.settings.coding)
    if perf is not None:
        perf["coding"] = perf.get("coding", 0.0) + time.perf_counter() - t0
    sim.load(heap, objects)
    return heap


def code_placement(env: EnvSpec, objects: Sequence[ObjectModel], placement: dict, coding_rng: np.random.Generator,
                   *, root_seed: int = 0, settings: CodingSettings = CODING) -> Heap:
    """The heap of ``env`` on a settled placement (:func:`placement_of`
    form): the placement's objects and poses, coded with ``coding_rng``
    under the coding ``settings`` (the world's ``SimSettings.coding``).
    :func:`generate_heap` ends with this call, so coding a cached placement
    gives exactly the heap generation gives."""
    by_id = {o.id: o for o in objects}
    placed = [by_id[int(i)] for i in placement["object_ids"]]
    return Heap(
        env=env.name,
        object_ids=tuple(int(m.id) for m in placed),
        poses=_poses(placement["poses"]),
        hidden=code_heap(env, placed, coding_rng, root_seed=root_seed, settings=settings),
        left_out=tuple(int(i) for i in placement["left_out"]),
        settings_digest=str(placement["settings_digest"]),
        sim_version=str(placement["sim_version"]),
    )
