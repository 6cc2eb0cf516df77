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

Drop poses and the per-heap coding draws (:func:`~sfo_repro.sim.coding.code_heap`)
come from separate streams -- ``coding_rng`` if given, else ``rng`` split
with ``rng.spawn(2)`` -- so the coding does not depend on how many re-drops
happened.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sfo_repro import SIM_VERSION
from sfo_repro.environments import HEAP_SIZE, EnvSpec
from sfo_repro.errors import PlacementError
from sfo_repro.objects.model import ObjectModel
from sfo_repro.records import HiddenProperties
from sfo_repro.sim.coding import PHYSICAL_OBJECT_IDS, code_heap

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
            poses=tuple((tuple(float(x) for x in pos), tuple(float(x) for x in orn)) for pos, orn in d["poses"]),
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


def choose_objects(env: EnvSpec, n_available: int, rng: np.random.Generator | None = None, count: int = HEAP_SIZE) -> tuple[int, ...]:
    """Set ids of the objects of one heap, in drop order.

    ``fixed_objects`` environments (``physical``) always use
    :data:`~sfo_repro.sim.coding.PHYSICAL_OBJECT_IDS` (ids 0..11, no rng);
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
    hx, hy = s.bin_inner_x / 2 - s.drop_margin, s.bin_inner_y / 2 - s.drop_margin
    pos = np.array([rng.uniform(-hx, hx), rng.uniform(-hy, hy), s.drop_height])
    return pos, random_quaternion(rng)


def _drop(sim, model: ObjectModel, bit: int, others: list[int], rng: np.random.Generator) -> int:
    pos, orn = _drop_pose(sim, rng)
    uid = sim.spawn(model, pos, orn, group_bit=bit)
    for _ in range(sim.settings.drop_lift_tries):
        if not sim.overlapping(uid, others):
            break
        pos = pos + np.array([0.0, 0.0, sim.settings.drop_lift_step])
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

    sim : a :class:`~sfo_repro.sim.world.Simulator` (its world is reset).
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
        sim.step(s.drop_interval_steps)
    sim.settle(uids, s.settle_max_steps)
    alive = [True] * len(models)
    for _ in range(s.max_redrops):
        out = [k for k in range(len(models)) if alive[k] and not sim.inside_bin(uids[k])]
        if not out:
            break
        for k in out:
            sim.despawn(uids[k])
            others = [u for j, u in enumerate(uids) if alive[j] and j != k]
            uids[k] = _drop(sim, models[k], k + 1, others, place_rng)
            sim.step(s.drop_interval_steps)
        sim.settle([u for j, u in enumerate(uids) if alive[j]], s.settle_max_steps)
    for k in range(len(models)):
        if alive[k] and not sim.inside_bin(uids[k]):
            alive[k] = False
            sim.despawn(uids[k])
    kept = [k for k in range(len(models)) if alive[k]]
    if not kept:
        raise PlacementError(f"no object of {list(object_ids)} stayed inside the bin")
    poses = tuple(sim.body_pose(uids[k]) for k in kept)
    placed = [models[k] for k in kept]
    heap = Heap(
        env=env.name,
        object_ids=tuple(int(m.id) for m in placed),
        poses=poses,
        hidden=code_heap(env, placed, code_rng, root_seed=root_seed),
        left_out=tuple(int(models[k].id) for k in range(len(models)) if not alive[k]),
        settings_digest=s.digest(),
    )
    sim.load(heap, placed)
    return heap
