"""The simulated world: one pybullet client, the bin, the heap's bodies.

A :class:`Simulator` owns exactly one pybullet DIRECT client (never a
module-global one), so several simulators in one process do not interfere.

Bodies. Each object is one rigid body whose collision shape is a compound
of the object's convex ``parts`` and whose visual shape is the same parts,
both loaded from one Wavefront OBJ (one ``o`` group per part) written once
per object into the simulator's private temporary folder. What the camera
sees, what collides and what the outcome model ray-casts are therefore the
same geometry -- up to Bullet's collision margin (1 mm around convex
hulls): bodies rest and rays hit 1 mm outside the rendered surface.

The bin is one static body: a table box whose top is the bin floor (z = 0)
and four wall boxes (:class:`~sfo_repro.sim.settings.SimSettings`). Every
body gets its own collision-filter group bit (bin: bit 0, slot ``k``: bit
``k + 1``) and collides with everything; the bits let the outcome model cast
rays that see only one object.

Memory. ``resetSimulation`` frees every shape and body: resident memory
stays flat over repeated :meth:`Simulator.load` cycles of the same heaps. What
grew with every *new* object was caching: pybullet keeps every parsed OBJ file
for the life of the process (its file cache, switched off here with
``enableFileCaching=0``: each load re-reads the ~12 small files, a few ms, and
builds the same shapes) and the simulator kept one face locator per object
ever seen (now an LRU of :data:`LOCATOR_CACHE_SIZE`). Both grew until the
object set (1,929 objects) was exhausted, about 0.5 MiB per heap.

Speed. Settling after a pick is skipped when no object touched the picked
body (``resettle_contact_distance``) and otherwise stops as soon as the heap
is at rest (``settle_to_rest``), observations are rendered only when the world changed
since the last render (``cache_render``; a :meth:`load` of the heap loaded
last reuses that heap's first render, the world being identical), and
``perf`` -- ``None`` unless a benchmark sets it to a dict -- accumulates
wall seconds per phase (``settle``, ``render``, ``outcome``). Both flags off
is the *naive* simulator of ``sfo-repro bench``: a fixed
``resettle_max_steps`` after every pick and a fresh render per observation.

Physical emulation. Heaps of the environments in ``settings.robot.robot_envs``
(``physical``) get the robot's two effects (environment.md, "Physical
emulation"): :meth:`observe` adds the camera's depth noise
(:func:`~sfo_repro.sim.camera.noisy_depth`) drawn from the caller's
generator, and a failed :meth:`execute` drives the gripper's bodies onto
their contacts (:meth:`disturb`) and lets the heap re-settle. The outcome
is decided first, on the true geometry of the unchanged heap.

Determinism. :meth:`Simulator.load` calls ``resetSimulation`` and rebuilds
the same bodies in the same order with ``deterministicOverlappingPairs``, so
loading a heap gives the same world (bit-identical observations, identical
outcomes for the same ``rng`` state) whatever ran before in the client.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
import tempfile
import time
import weakref
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np
from sfo_repro.sim._bullet import connect_direct, disconnect, p

from sfo_repro.contact import perpendicular_basis, ring_offsets
from sfo_repro.grippers import Gripper, ParallelJaw, SuctionGripper
from sfo_repro.objects.model import ObjectModel
from sfo_repro.records import Grasp, HiddenProperties, Observation, Outcome
from sfo_repro.sim import camera
from sfo_repro.sim.outcome import BIN, NOTHING, FaceLocator, RayHits, evaluate, rotate
from sfo_repro.sim.settings import SimSettings

#: Collision-filter group bits are per slot; one 32-bit mask holds 30 objects.
MAX_SLOTS = 30

#: Face locators kept per simulator (least recently used go first): two
#: heaps' worth, so the four policies on a heap never rebuild one.
LOCATOR_CACHE_SIZE = 2 * MAX_SLOTS


def _obj_text(parts) -> str:
    """Wavefront OBJ text of ``parts`` (``(vertices, faces)`` pairs), one ``o`` object each."""
    lines = []
    offset = 1
    for k, (verts, faces) in enumerate(parts):
        lines.append(f"o part{k}")
        lines.extend(f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in np.asarray(verts, dtype=np.float64))
        lines.extend(f"f {i + offset} {j + offset} {m + offset}" for i, j, m in np.asarray(faces, dtype=np.int64))
        offset += len(verts)
    return "\n".join(lines) + "\n"


class Simulator:
    """The world of one worker: bin, heap bodies, camera, grasp execution.

    Attributes
    ----------
    settings : the world's constants.
    version : int, increases whenever the world changes (load, pick,
        world-building calls); observations are cached per version.
    settle_to_rest : after a successful pick, step only until the heap is at
        rest (True, the default) or always ``resettle_max_steps`` (naive).
        Heap generation always settles to rest.
    cache_render : render only when the world changed (True) or on every
        :meth:`observe` (naive). Same images either way.
    reuse_load : :meth:`load` of the heap loaded last, with nothing stepped,
        spawned or removed since, keeps the world as it is (True) instead of
        rebuilding the identical world (naive). Heap generation ends with a
        load, so the first policy on a fresh heap starts without a rebuild.
    perf : ``None``, or a dict that accumulates wall seconds under
        ``"settle"``, ``"render"``, ``"outcome"`` (and step counts under
        ``"settle_steps"``); off costs one ``is None`` test per call.
    """

    def __init__(self, settings: SimSettings = SimSettings(), *, settle_to_rest: bool = True,
                 cache_render: bool = True, reuse_load: bool = True):
        self.settings = settings
        self.settle_to_rest = bool(settle_to_rest)
        self.cache_render = bool(cache_render)
        self.reuse_load = bool(reuse_load)
        self.perf: dict[str, float] | None = None
        # (heap, version right after its load, observation): the first render of the heap loaded last
        self._load_render: tuple[object, int, Observation] | None = None
        self._client = connect_direct()
        self._tmp = tempfile.mkdtemp(prefix="sfo_sim_")
        # the outcome's own world (``settings.outcome.geometry == "mesh"``): each object's mesh as a static
        # triangle mesh at its body's pose, for rays only
        self._mesh_truth = settings.outcome.geometry == "mesh"
        self._finalizer = weakref.finalize(self, _cleanup, self._client, self._tmp)
        self._mesh_files: "weakref.WeakKeyDictionary[ObjectModel, str]" = weakref.WeakKeyDictionary()
        self._mesh_rays: MeshRays | None = None
        # per model (by identity; entries go with the model): its OBJ file (named by a content hash)
        self._obj_files: "weakref.WeakKeyDictionary[ObjectModel, str]" = weakref.WeakKeyDictionary()
        # face locators of the models used last (bounded: an object set has thousands of models)
        self._locators: "OrderedDict[ObjectModel, FaceLocator]" = OrderedDict()
        self.version = 0
        self._heap = None
        self._slot_uid: dict[int, int] = {}
        self._uid_slot: dict[int, int] = {}
        self._slot_model: dict[int, ObjectModel] = {}
        self._slot_hidden: dict[int, HiddenProperties] = {}
        self._bin_uid = -1
        self._robot = False  # the loaded heap's environment emulates the robot (settings.robot.robot_envs)
        self._obs_cache: tuple[int, Observation] | None = None
        self.reset_world()

    # ------------------------------------------------------------------ life
    def close(self) -> None:
        """Disconnect the client(s) and delete the temporary files."""
        if self._mesh_rays is not None:
            self._mesh_rays.close()
        self._finalizer()

    def __enter__(self) -> "Simulator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def client(self) -> int:
        """The pybullet client id (for this package's modules only)."""
        return self._client

    # ----------------------------------------------------- world primitives
    def reset_world(self) -> None:
        """Empty world with the bin only (``resetSimulation``)."""
        s, c = self.settings, self._client
        p.resetSimulation(physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=s.physics.time_step, numSolverIterations=s.physics.solver_iterations,
            deterministicOverlappingPairs=1, enableFileCaching=0, physicsClientId=c,
        )
        p.setGravity(0, 0, -s.physics.gravity, physicsClientId=c)
        self._slot_uid.clear()
        self._uid_slot.clear()
        self._slot_model.clear()
        self._slot_hidden.clear()
        self._heap = None
        self._robot = False
        self._bin_uid = self._build_bin()
        self._touch()

    def _build_bin(self, client: int | None = None) -> int:
        s = self.settings
        c = self._client if client is None else client
        hx, hy = s.bin.bin_inner_x / 2, s.bin.bin_inner_y / 2
        t, h = s.bin.bin_wall_thickness, s.bin.bin_wall_height
        boxes = [  # (half extents, centre)
            ((s.bin.table_x / 2, s.bin.table_y / 2, s.bin.table_thickness / 2), (0.0, 0.0, -s.bin.table_thickness / 2)),
            ((hx + t, t / 2, h / 2), (0.0, hy + t / 2, h / 2)),
            ((hx + t, t / 2, h / 2), (0.0, -hy - t / 2, h / 2)),
            ((t / 2, hy, h / 2), (hx + t / 2, 0.0, h / 2)),
            ((t / 2, hy, h / 2), (-hx - t / 2, 0.0, h / 2)),
        ]
        n = len(boxes)
        col = p.createCollisionShapeArray(
            [p.GEOM_BOX] * n, halfExtents=[list(e) for e, _ in boxes],
            collisionFramePositions=[list(o) for _, o in boxes], physicsClientId=c,
        )
        vis = p.createVisualShapeArray(
            [p.GEOM_BOX] * n, halfExtents=[list(e) for e, _ in boxes],
            visualFramePositions=[list(o) for _, o in boxes], physicsClientId=c,
        )
        uid = p.createMultiBody(0, col, vis, physicsClientId=c)
        p.changeDynamics(uid, -1, lateralFriction=s.physics.bin_friction, physicsClientId=c)
        p.setCollisionFilterGroupMask(uid, -1, 1, -1, physicsClientId=c)
        return uid

    def _obj_file(self, model: ObjectModel) -> str:
        """An OBJ file of ``model``'s convex parts (one object per part: pybullet's compound)."""
        return self._written(self._obj_files, model, model.parts, "")

    def _mesh_file(self, model: ObjectModel) -> str:
        """An OBJ file of ``model``'s own mesh (``vertices``, ``faces``)."""
        return self._written(self._mesh_files, model, [(model.vertices, model.faces)], "mesh-")

    def _written(self, files, model: ObjectModel, parts, prefix: str) -> str:
        """The OBJ file of ``parts``, written once per content (named by its hash) and remembered per model."""
        path = files.get(model)
        if path is None:
            text = _obj_text(parts)
            path = f"{self._tmp}/{prefix}{hashlib.sha1(text.encode()).hexdigest()}.obj"
            if not os.path.exists(path):
                with open(path, "w") as fh:
                    fh.write(text)
            files[model] = path
        return path

    def spawn(self, model: ObjectModel, position, orientation, group_bit: int) -> int:
        """Create ``model``'s body at rest at a pose; returns its body uid.

        position : (3,) metres; orientation : (4,) quaternion x, y, z, w.
        group_bit : collision-filter group bit (1 .. MAX_SLOTS).
        """
        s, c = self.settings, self._client
        path = self._obj_file(model)
        col = p.createCollisionShape(p.GEOM_MESH, fileName=path, physicsClientId=c)
        # what the camera sees is what the outcome judges: the parts, or the object's own mesh
        vis = p.createVisualShape(p.GEOM_MESH, fileName=self._mesh_file(model) if self._mesh_truth else path,
                                  physicsClientId=c)
        uid = p.createMultiBody(
            model.mass, col, vis, basePosition=[float(x) for x in position],
            baseOrientation=[float(x) for x in orientation], physicsClientId=c,
        )
        p.changeDynamics(
            uid, -1, lateralFriction=s.object_friction(model.friction), linearDamping=s.physics.linear_damping,
            angularDamping=s.physics.angular_damping, physicsClientId=c,
        )
        p.setCollisionFilterGroupMask(uid, -1, 1 << group_bit, -1, physicsClientId=c)
        self._touch()
        return uid

    def despawn(self, uid: int) -> None:
        """Remove a body."""
        p.removeBody(uid, physicsClientId=self._client)
        self._touch()

    def near(self, uid: int, uids: Sequence[int], distance: float) -> bool:
        """Whether body ``uid`` lies within ``distance`` metres of any of
        ``uids`` (collision margins included; 0 = touching or penetrating)."""
        c = self._client
        return any(p.getClosestPoints(uid, other, distance, physicsClientId=c) for other in uids if other != uid)

    def overlapping(self, uid: int, uids: Sequence[int]) -> bool:
        """Whether body ``uid`` penetrates any of ``uids`` or the bin."""
        return self.near(uid, list(uids) + [self._bin_uid], 0.0)

    def step(self, n: int = 1) -> None:
        for _ in range(int(n)):
            p.stepSimulation(physicsClientId=self._client)
        self._touch()

    def at_rest(self, uids: Sequence[int]) -> bool:
        """Every body slower than the settle thresholds."""
        s, c = self.settings, self._client
        for uid in uids:
            lin, ang = p.getBaseVelocity(uid, physicsClientId=c)
            if np.linalg.norm(lin) >= s.heap.settle_linear_speed or np.linalg.norm(ang) >= s.heap.settle_angular_speed:
                return False
        return True

    def settle(self, uids: Sequence[int], max_steps: int) -> tuple[bool, int]:
        """Step until ``uids`` are at rest (checked every
        ``settle_check_every`` steps) or ``max_steps``; returns (at rest, steps)."""
        k = self.settings.heap.settle_check_every
        steps = 0
        while steps < max_steps:
            n = min(k, max_steps - steps)
            self.step(n)
            steps += n
            if self.at_rest(uids):
                return True, steps
        return self.at_rest(uids), steps

    def body_pose(self, uid: int) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        """Position (3,) and quaternion x, y, z, w (4,) of a body, as floats."""
        pos, orn = p.getBasePositionAndOrientation(uid, physicsClientId=self._client)
        return tuple(float(x) for x in pos), tuple(float(x) for x in orn)

    def inside_bin(self, uid: int) -> bool:
        """The body's centre of mass lies over the inner floor and below the
        wall tops (an object resting on a wall top or outside counts as out)."""
        s = self.settings
        (x, y, z), _ = self.body_pose(uid)
        return abs(x) < s.bin.bin_inner_x / 2 and abs(y) < s.bin.bin_inner_y / 2 and -0.01 < z < s.bin.bin_wall_height

    def _touch(self) -> None:
        self.version += 1

    # ------------------------------------------------------------- the heap
    def load(self, heap, objects: Sequence[ObjectModel]) -> None:
        """Rebuild the world with ``heap``'s objects at their settled poses
        (zero velocity). ``objects`` holds at least the heap's objects; they
        are matched by ``ObjectModel.id``."""
        by_id = {o.id: o for o in objects}
        missing = [i for i in heap.object_ids if i not in by_id]
        if missing:
            raise ValueError(f"objects with ids {missing} are not in the given sequence")
        if heap.n_objects > MAX_SLOTS:
            raise ValueError(f"at most {MAX_SLOTS} objects per heap")
        lr = self._load_render
        if (self.reuse_load and lr is not None and lr[0] is heap and lr[1] == self.version
                and len(self._slot_model) == heap.n_objects
                and all(self._slot_model[k] is by_id[oid] for k, oid in enumerate(heap.object_ids))):
            return  # the world is exactly as loading this heap left it: a rebuild would give the same
        self.reset_world()
        for slot, (oid, (pos, orn), hidden) in enumerate(zip(heap.object_ids, heap.poses, heap.hidden)):
            model = by_id[oid]
            uid = self.spawn(model, pos, orn, group_bit=slot + 1)
            self._slot_uid[slot] = uid
            self._uid_slot[uid] = slot
            self._slot_model[slot] = model
            self._slot_hidden[slot] = hidden
        self._heap = heap
        self._robot = self.settings.robot_world(heap.env)
        self._touch()
        lr = self._load_render
        if self.cache_render and lr is not None and lr[0] is heap and lr[2] is not None:
            # loading rebuilds an identical world, so it looks exactly as it did after the last load
            self._obs_cache = (self.version, lr[2])
            self._load_render = (heap, self.version, lr[2])
        else:
            self._load_render = (heap, self.version, None)

    @property
    def heap(self):
        """The heap last loaded (``None`` after a bare reset)."""
        return self._heap

    @property
    def remaining(self) -> tuple[int, ...]:
        """Heap slots still in the bin, ascending."""
        return tuple(sorted(self._slot_uid))

    @property
    def robot_world(self) -> bool:
        """The loaded heap's environment emulates the robot (its effects are on)."""
        return self._robot

    @property
    def noisy(self) -> bool:
        """:meth:`observe` with a generator returns a fresh noisy image each call."""
        return self._robot and self.settings.robot.depth_noise_model != "none"

    @property
    def disturbing(self) -> bool:
        """A failed :meth:`execute` moves what the gripper touches."""
        return self._robot and self.settings.robot.contact_disturbance

    def heap_at_rest(self) -> bool:
        """Every object still in the bin is below the settle thresholds."""
        return self.at_rest(list(self._slot_uid.values()))

    def model(self, slot: int) -> ObjectModel:
        return self._slot_model[slot]

    def hidden(self, slot: int) -> HiddenProperties:
        return self._slot_hidden[slot]

    def pose(self, slot: int) -> tuple[np.ndarray, np.ndarray]:
        """Current position (3,) and quaternion x, y, z, w (4,) of a slot."""
        pos, orn = self.body_pose(self._slot_uid[slot])
        return np.array(pos), np.array(orn)

    def face_locator(self, slot: int) -> FaceLocator:
        model = self._slot_model[slot]
        loc = self._locators.get(model)
        if loc is None:
            loc = FaceLocator(model.vertices, model.faces)
            self._locators[model] = loc
            if len(self._locators) > LOCATOR_CACHE_SIZE:
                self._locators.popitem(last=False)
        else:
            self._locators.move_to_end(model)
        return loc

    # ------------------------------------------------------------ sensing
    def _uid_lookup(self) -> np.ndarray:
        top = max([self._bin_uid, *self._uid_slot]) + 1
        lookup = np.full(top, -1, dtype=np.int32)
        for uid, slot in self._uid_slot.items():
            lookup[uid] = slot
        return lookup

    def observe(self, rng: np.random.Generator | None = None) -> Observation:
        """Depth, intrinsics, camera pose and ground-truth segmentation.

        Rendering is cached per :attr:`version`; the arrays returned are
        fresh copies. When :attr:`noisy` (a robot-world heap and
        ``settings.robot.depth_noise_model`` not ``"none"``) and ``rng`` is given,
        the depth carries the camera's noise drawn from ``rng``; without
        ``rng`` it is exact (figures and scores that look at the true scene).
        The segmentation is always the true one. With
        ``settings.camera.depth_noise_std > 0`` iid Gaussian noise is added too and
        ``rng`` is required.
        """
        if not self.cache_render or self._obs_cache is None or self._obs_cache[0] != self.version:
            perf = self.perf
            t0 = time.perf_counter() if perf is not None else 0.0
            self._obs_cache = (self.version, camera.render(self._client, self.settings, self._uid_lookup()))
            if perf is not None:
                perf["render"] = perf.get("render", 0.0) + time.perf_counter() - t0
            lr = self._load_render
            if lr is not None and lr[1] == self.version and lr[2] is None:
                self._load_render = (lr[0], lr[1], self._obs_cache[1])
        obs = self._obs_cache[1]
        depth = obs.depth.copy()
        if self.noisy and rng is not None:
            depth = camera.noisy_depth(depth, self.settings, rng)
        if self.settings.camera.depth_noise_std > 0:
            if rng is None:
                raise ValueError("depth noise is on (depth_noise_std > 0): observe() needs an rng")
            depth = (depth + rng.normal(0.0, self.settings.camera.depth_noise_std, depth.shape)).astype(np.float32)
        return Observation(depth=depth, intrinsics=obs.intrinsics, camera_pose=obs.camera_pose.copy(), segmentation=obs.segmentation.copy())

    def cast_rays(self, starts: np.ndarray, ends: np.ndarray, slot: int | None = None) -> RayHits:
        """First hit of each ray from ``starts`` to ``ends`` ((n, 3) metres);
        ``slot`` restricts the rays to that object."""
        if self._mesh_truth:
            if self._mesh_rays is None:
                self._mesh_rays = MeshRays(self)
            return self._mesh_rays.cast(starts, ends, slot)
        starts = np.asarray(starts, dtype=np.float64).reshape(-1, 3)
        ends = np.asarray(ends, dtype=np.float64).reshape(-1, 3)
        mask = -1 if slot is None else 1 << (slot + 1)
        res = p.rayTestBatch(starts.tolist(), ends.tolist(), collisionFilterMask=mask, physicsClientId=self._client)
        return _ray_hits(res, ends, self._uid_slot)

    # ------------------------------------------------------------ acting
    def perturb(self, grasp: Grasp, rng: np.random.Generator) -> Grasp:
        """The grasp as executed: position + N(0, exec_position_std) per axis,
        approach (and closing axis) rotated by a rotation vector drawn
        N(0, exec_angle_std) per axis. Always draws 6 numbers."""
        s = self.settings
        dp = rng.normal(0.0, s.outcome.exec_position_std, 3)
        rv = rng.normal(0.0, s.outcome.exec_angle_std, 3)
        pos = np.asarray(grasp.position, dtype=np.float64) + dp
        app = rotate(rv, np.asarray(grasp.approach, dtype=np.float64))
        axis = None if grasp.axis is None else tuple(float(x) for x in rotate(rv, np.asarray(grasp.axis, dtype=np.float64)))
        return dataclasses.replace(
            grasp, position=tuple(float(x) for x in pos), approach=tuple(float(x) for x in app), axis=axis,
        )

    def execute(self, grasp: Grasp, gripper: Gripper, rng: np.random.Generator) -> Outcome:
        """Execute a grasp: noise, ground-truth outcome, and on success the
        object leaves the bin and the heap re-settles (until at rest, at most
        ``resettle_max_steps``; not at all when no object lay within
        ``resettle_contact_distance`` of it). A failure leaves the world
        unchanged, except in a robot world with ``contact_disturbance``
        (:attr:`disturbing`): then :meth:`disturb` moves what the executed
        gripper touches and the heap re-settles (after the outcome is
        decided)."""
        perf = self.perf
        t0 = time.perf_counter() if perf is not None else 0.0
        executed = self.perturb(grasp, rng)
        outcome = evaluate(self, executed, gripper)
        t1 = time.perf_counter() if perf is not None else 0.0
        if perf is not None:
            perf["outcome"] = perf.get("outcome", 0.0) + t1 - t0
        if outcome.success:
            slot = outcome.object_id
            uid = self._slot_uid.pop(slot)
            del self._uid_slot[uid]
            rest = list(self._slot_uid.values())
            supported = self.settle_to_rest and self.near(uid, rest, self.settings.heap.resettle_contact_distance)
            self.despawn(uid)
            n_max = self.settings.heap.resettle_max_steps
            if self.settle_to_rest:
                # nothing rested on or leaned against the picked body: removing it changes no force
                _, steps = self.settle(rest, n_max) if supported else (True, 0)
            else:
                self.step(n_max)
                steps = n_max
            if perf is not None:
                perf["settle"] = perf.get("settle", 0.0) + time.perf_counter() - t1
                perf["settle_steps"] = perf.get("settle_steps", 0) + steps
        elif self.disturbing:
            steps = self.disturb(outcome.executed, gripper)
            if perf is not None:
                perf["contact"] = perf.get("contact", 0.0) + time.perf_counter() - t1
                perf["contact_steps"] = perf.get("contact_steps", 0) + steps
        return outcome

    # ------------------------------------------------------------ contact
    def disturb(self, grasp: Grasp, gripper: Gripper) -> int:
        """What a failed attempt does to the heap: the gripper's motion,
        simulated with the gripper as bodies, then re-settling. Returns the
        steps simulated.

        grasp : the *executed* grasp (execution noise applied).

        Suction: the cup is a cylinder of the cup's diameter and
        ``contact_body_length`` along the approach ``a``. Its tip starts
        ``contact_approach_distance`` before the contact point ``c`` (the
        first body the axis ray through the grasp point meets, bin included;
        the grasp point if it meets none) and moves along ``a`` onto ``c``.
        Parallel jaw: two finger boxes (``finger_thickness`` along the
        closing axis ``b``, ``finger_width`` across, ``contact_body_length``
        along ``a``), pre-opened as in the outcome model, descend along ``a``
        until the fingertips reach the grasp centre's height, then close
        along ``b`` until their inner faces meet at the centre.

        Bodies have the jaw's pad friction (``ParallelJaw.friction``) or, for
        the cup, the bin's (``bin_friction``; Bullet multiplies the two
        coefficients of a contact). Each body is dynamic (``GRIPPER_BODY_MASS``) and pulled along its
        path by a fixed constraint of at most ``contact_max_force`` N moving
        at ``contact_speed``, so what blocks it stops it and what it meets is
        pushed; the motion ends with ``contact_dwell`` s at the end pose.
        The part of the path before anything is met moves nothing and is
        skipped: rays over the body's footprint (the cup's axis and ring
        points; 3 x 3 points per fingertip) find the first body along the path,
        and the motion starts :data:`CONTACT_LEAD` before it. A start pose
        that would penetrate something is moved back along the approach in
        1 cm steps (up to ``ray_standoff``). Then the bodies are
        removed and the heap settles until at rest (at most
        ``resettle_max_steps``; always that many when not ``settle_to_rest``).
        """
        s = self.settings
        dt = s.physics.time_step
        a = _unit(grasp.approach)
        p0 = np.asarray(grasp.position, dtype=np.float64)
        heap_uids = list(self._slot_uid.values())
        if isinstance(gripper, SuctionGripper):
            hit = self.cast_rays((p0 - a * s.outcome.ray_standoff)[None], (p0 + a * s.outcome.ray_standoff)[None])
            c = hit.point[0] if hit.slot[0] != NOTHING else p0
            u, v = perpendicular_basis(a)
            orn = _matrix_to_quat(np.column_stack([u, -v, -a]))
            r = 0.5 * gripper.cup_diameter
            half = [r, r, 0.5 * s.robot.contact_body_length]
            shapes = [(p.GEOM_CYLINDER, half, c)]
            footprint = np.vstack([c, c + ring_offsets(a, gripper)])
            closing = []
        elif isinstance(gripper, ParallelJaw):
            if grasp.axis is None:
                raise ValueError("a parallel-jaw grasp needs a closing axis")
            b = np.asarray(grasp.axis, dtype=np.float64)
            b = _unit(b - np.dot(b, a) * a)
            w = np.cross(a, b)
            orn = _matrix_to_quat(np.column_stack([b, -w, -a]))
            opening = gripper.max_opening if grasp.width is None else min(
                gripper.max_opening, grasp.width + 2 * gripper.pre_open_gap)
            t = gripper.finger_thickness
            half = [0.5 * t, 0.5 * gripper.finger_width, 0.5 * s.robot.contact_body_length]
            shapes = [(p.GEOM_BOX, half, p0 + sign * b * (0.5 * opening + 0.5 * t)) for sign in (1.0, -1.0)]
            fw = gripper.finger_width
            footprint = np.array([tip + x * b + y * w for _, _, tip in shapes
                                  for x in (-0.5 * t, 0.0, 0.5 * t) for y in (-0.5 * fw, 0.0, 0.5 * fw)])
            closing = [-sign * b * (0.5 * opening) for sign in (1.0, -1.0)]
        else:
            raise ValueError(f"unknown gripper kind {gripper.kind!r}")
        # the jaw's pads have the jaw's friction; the cup, which the model gives none, the bin's
        friction = gripper.friction if isinstance(gripper, ParallelJaw) else s.physics.bin_friction
        # a body's frame is its centre, half a body length behind its tip (tip = the path's end point)
        back = -a * (0.5 * s.robot.contact_body_length)
        distance = s.robot.contact_approach_distance
        # the free part of the path moves nothing: start CONTACT_LEAD before the first body it meets
        hits = self.cast_rays(footprint - a * distance, footprint)
        met = hits.slot != NOTHING
        if met.any():
            distance -= max(0.0, float(hits.fraction[met].min()) * distance - CONTACT_LEAD)
        else:
            distance = min(distance, CONTACT_LEAD)
        while True:
            bodies = [self._gripper_body(kind, half, tip + back - a * distance, orn, friction)
                      for kind, half, tip in shapes]
            clear = not any(self.near(uid, heap_uids + [self._bin_uid], 0.0) for uid in bodies)
            if clear or distance >= s.outcome.ray_standoff:
                break
            for uid in bodies:
                p.removeBody(uid, physicsClientId=self._client)
            distance += 0.01
        cids = [p.createConstraint(uid, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                                   (tip + back - a * distance).tolist(), childFrameOrientation=orn,
                                   physicsClientId=self._client)
                for uid, (_, _, tip) in zip(bodies, shapes)]
        step_len = s.robot.contact_speed * dt
        steps = 0
        starts = [tip + back - a * distance for _, _, tip in shapes]
        n = int(np.ceil(distance / step_len))
        for k in range(1, n + 1):
            d = min(distance, k * step_len)
            steps += self._drive(cids, [x + a * d for x in starts], orn)
        ends = [x + a * distance for x in starts]
        if closing:
            span = float(np.linalg.norm(closing[0]))
            n = int(np.ceil(span / step_len))
            for k in range(1, n + 1):
                f = min(1.0, k * step_len / span)
                steps += self._drive(cids, [e + f * m for e, m in zip(ends, closing)], orn)
            ends = [e + m for e, m in zip(ends, closing)]
        for _ in range(int(round(s.robot.contact_dwell / dt))):
            steps += self._drive(cids, ends, orn)
        for cid in cids:
            p.removeConstraint(cid, physicsClientId=self._client)
        for uid in bodies:
            p.removeBody(uid, physicsClientId=self._client)
        self._touch()
        rest = list(self._slot_uid.values())
        if self.settle_to_rest:
            _, settled = self.settle(rest, s.heap.resettle_max_steps)
        else:
            self.step(s.heap.resettle_max_steps)
            settled = s.heap.resettle_max_steps
        return steps + settled

    def _gripper_body(self, kind: int, half, centre, orn, friction: float) -> int:
        c = self._client
        if kind == p.GEOM_CYLINDER:
            col = p.createCollisionShape(kind, radius=half[0], height=2 * half[2], physicsClientId=c)
        else:
            col = p.createCollisionShape(kind, halfExtents=list(half), physicsClientId=c)
        uid = p.createMultiBody(GRIPPER_BODY_MASS, col, -1, basePosition=[float(x) for x in centre],
                                baseOrientation=list(orn), physicsClientId=c)
        p.changeDynamics(uid, -1, lateralFriction=friction, physicsClientId=c)
        # group bit 0 (the bin's): the rays of the outcome model never run while a gripper body exists
        p.setCollisionFilterGroupMask(uid, -1, 1, -1, physicsClientId=c)
        return uid

    def _drive(self, cids: Sequence[int], centres, orn) -> int:
        c, force = self._client, self.settings.robot.contact_max_force
        for cid, x in zip(cids, centres):
            p.changeConstraint(cid, jointChildPivot=[float(v) for v in x], jointChildFrameOrientation=list(orn),
                               maxForce=force, physicsClientId=c)
        p.stepSimulation(physicsClientId=c)
        return 1


#: metres; a gripper body starts this far before the first body its path
#: meets (footprint rays along the approach), skipping the free part of the path.
CONTACT_LEAD = 0.005

#: kg, each driven gripper body (the cup, one finger). Light, so that its own
#: weight (0.98 N) takes little of the constraint's ``contact_max_force``.
GRIPPER_BODY_MASS = 0.1


def _ray_hits(res, ends: np.ndarray, uid_slot: dict[int, int]) -> RayHits:
    """``rayTestBatch``'s tuples as :class:`RayHits` (body uids mapped to slots, others to ``BIN``)."""
    n = len(res)
    out_slot = np.full(n, NOTHING, dtype=np.int64)
    frac = np.ones(n)
    pts = ends.copy()
    nrm = np.zeros((n, 3))
    for i, (uid, _link, f, pos, normal) in enumerate(res):
        if uid < 0:
            continue
        out_slot[i] = uid_slot.get(uid, BIN)
        frac[i] = f
        pts[i] = pos
        nrm[i] = normal
    return RayHits(slot=out_slot, fraction=frac, point=pts, normal=nrm)


class MeshRays:
    """Rays on the objects' own meshes (:attr:`OutcomeSettings.geometry` ``"mesh"``).

    A second DIRECT pybullet client that never steps: the bin, and one static
    triangle mesh (``GEOM_FORCE_CONCAVE_TRIMESH``, Bullet's BVH mesh) per
    object in ``sim``'s bin, built from :attr:`ObjectModel.vertices` /
    ``faces`` and placed at its dynamic body's current pose before each
    cast (bodies of picked objects removed). Collision groups are the
    simulator's (bin 1, slot ``k`` ``1 << (k + 1)``), so ``slot`` masks
    alike. Bullet reports a triangle hit from either side, with the normal
    turned toward the ray's start, as a convex part hit from outside does.
    Owned by a mesh-geometry :class:`Simulator`; a study may attach one to a
    parts simulator to judge the same grasp both ways.
    """

    def __init__(self, sim: "Simulator"):
        self._sim = sim
        self._client = connect_direct()
        self._finalizer = weakref.finalize(self, _disconnect, self._client)
        self._shapes: "weakref.WeakKeyDictionary[ObjectModel, int]" = weakref.WeakKeyDictionary()
        self._body: dict[tuple[int, ObjectModel], int] = {}  # (slot, model) -> body uid here
        self._slot: dict[int, int] = {}  # body uid here -> slot
        self._synced: int | None = None  # sim.version the bodies here were last placed at
        sim._build_bin(self._client)

    def close(self) -> None:
        self._finalizer()

    def _sync(self) -> None:
        sim, c = self._sim, self._client
        if self._synced == sim.version:
            return  # nothing moved, spawned or left since (every world change bumps the version)
        live = {(k, sim._slot_model[k]): uid for k, uid in sim._slot_uid.items()}
        for key in [k for k in self._body if k not in live]:
            uid = self._body.pop(key)
            del self._slot[uid]
            p.removeBody(uid, physicsClientId=c)
        for key, dyn_uid in live.items():
            pos, orn = p.getBasePositionAndOrientation(dyn_uid, physicsClientId=sim._client)
            uid = self._body.get(key)
            if uid is not None:
                p.resetBasePositionAndOrientation(uid, pos, orn, physicsClientId=c)
                continue
            slot, model = key
            shape = self._shapes.get(model)
            if shape is None:
                shape = p.createCollisionShape(p.GEOM_MESH, fileName=sim._mesh_file(model),
                                               flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=c)
                self._shapes[model] = shape
            uid = p.createMultiBody(0, shape, basePosition=pos, baseOrientation=orn, physicsClientId=c)
            p.setCollisionFilterGroupMask(uid, -1, 1 << (slot + 1), -1, physicsClientId=c)
            self._body[key] = uid
            self._slot[uid] = slot
        self._synced = sim.version

    def cast(self, starts: np.ndarray, ends: np.ndarray, slot: int | None = None) -> RayHits:
        """As :meth:`Simulator.cast_rays`, on the meshes."""
        starts = np.asarray(starts, dtype=np.float64).reshape(-1, 3)
        ends = np.asarray(ends, dtype=np.float64).reshape(-1, 3)
        self._sync()
        mask = -1 if slot is None else 1 << (slot + 1)
        res = p.rayTestBatch(starts.tolist(), ends.tolist(), collisionFilterMask=mask, physicsClientId=self._client)
        return _ray_hits(res, ends, self._slot)


def _disconnect(client: int) -> None:
    try:
        disconnect(client)
    except p.error:
        pass


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _matrix_to_quat(R: np.ndarray) -> list[float]:
    """(3, 3) rotation matrix -> quaternion x, y, z, w (Shepperd's method)."""
    m = np.asarray(R, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        k = 2.0 * np.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / k, (m[0, 2] - m[2, 0]) / k, (m[1, 0] - m[0, 1]) / k, 0.25 * k]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        k = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * k, (m[0, 1] + m[1, 0]) / k, (m[0, 2] + m[2, 0]) / k, (m[2, 1] - m[1, 2]) / k]
    elif m[1, 1] > m[2, 2]:
        k = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / k, 0.25 * k, (m[1, 2] + m[2, 1]) / k, (m[0, 2] - m[2, 0]) / k]
    else:
        k = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / k, (m[1, 2] + m[2, 1]) / k, 0.25 * k, (m[1, 0] - m[0, 1]) / k]
    q = np.asarray(q) / np.linalg.norm(q)
    return [float(x) for x in q]


def _cleanup(client: int, tmp: str) -> None:
    _disconnect(client)
    shutil.rmtree(tmp, ignore_errors=True)
