"""Every constant of the simulated world, in one frozen record.

The paper gives none of these numbers beyond the sensor (a Photoneo PhoXi S,
384-520 mm working range), the suction cup (20 mm) and the heap size (12);
each value below is a choice, documented with its reason. Changing any of
them changes simulated numbers: :meth:`SimSettings.digest` goes into every
:class:`~sfo_repro.sim.heap.Heap`, so cached heaps made under other settings
are recognised as stale.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass, field

from sfo_repro.workcell import BIN_INNER_X, BIN_INNER_Y


#: The least friction an object gets in the world when
#: :attr:`SimSettings.object_friction_shift` lowers it (a Coulomb coefficient
#: of 0 would make every jaw grasp slip, which no real object does).
MIN_OBJECT_FRICTION = 0.05

#: Values of :attr:`SimSettings.depth_noise_model`.
DEPTH_NOISE_MODELS = ("none", "gqcnn_gp", "gqcnn")


@dataclass(frozen=True)
class CodingSettings:
    """How the SFO coding of :mod:`sfo_repro.sim.coding` codes a heap.

    placement_fraction : share of an object's faces (by count) in each
        placement patch (the paper's 30 %).
    merge_decimals : vertices are merged for adjacency after rounding to
        this many decimals of a metre (0.1 micrometre)."""

    placement_fraction: float = 0.30
    merge_decimals: int = 7

    def __post_init__(self):
        if not 0 < self.placement_fraction < 1:
            raise ValueError(f"placement_fraction must be in (0, 1), got {self.placement_fraction!r}")


@dataclass(frozen=True)
class PhysicsSettings:
    """The physics engine's constants.

    time_step : s. 1/240 s is pybullet's default and the step its contact
        solver is tuned for.
    solver_iterations : contact-solver iterations per step (20; pybullet's
        default is 50). Measured on 8 `both` heaps (SIM_VERSION 4): 20
        iterations keep a settled heap as still as 50 do (median drift over
        one further second 0.57 mm vs 0.43 mm, max 2.5 vs 5.0 mm) at about
        60 % of the cost per step, while 10 iterations let heaps creep
        (1.95 mm median) and need more steps to come to rest. A speed
        choice (SIM_VERSION 4, commit 8c8f331); Table II was regenerated with
        it and compared with the 50-iteration tables (environment.md, "Speed").
    gravity : m/s^2, along world -z.
    bin_friction : Coulomb coefficient of the bin and table (cardboard-ish 0.5).
    linear_damping, angular_damping : pybullet's defaults (0.04); they bleed
        off the slow rocking that would otherwise delay settling.
    """

    time_step: float = 1.0 / 240.0
    solver_iterations: int = 20
    gravity: float = 9.81
    bin_friction: float = 0.5
    linear_damping: float = 0.04
    angular_damping: float = 0.04


@dataclass(frozen=True)
class BinSettings:
    """The bin and the table under it.

    bin_inner_x, bin_inner_y : inner size, metres (0.40 x 0.30: holds 12
        objects of <= 0.1 m in one or two layers, and fits the camera view).
    bin_wall_height : metres above the floor top (0.12).
    bin_wall_thickness : metres (0.01).
    table_x, table_y : the floor box extends under and around the walls as a
        table, so every pixel outside the bin sees a surface at floor depth
        (0.5 m) instead of the far plane. Metres.
    table_thickness : metres (the table's top is the bin floor, z = 0).
    """

    bin_inner_x: float = BIN_INNER_X  # one source with the planner's calibration (sfo_repro.workcell)
    bin_inner_y: float = BIN_INNER_Y
    bin_wall_height: float = 0.12
    bin_wall_thickness: float = 0.01
    table_x: float = 0.80
    table_y: float = 0.60
    table_thickness: float = 0.02


@dataclass(frozen=True)
class CameraSettings:
    """The depth camera.

    camera_height : metres above the floor (0.50, inside PhoXi S's 384-520 mm).
    image_width, image_height : pixels (160 x 120, the PhoXi S's 4:3).
    fov_y_deg : vertical field of view, degrees. 50 deg shows the whole bin
        including the wall tops (needs tan(fov_y/2) > 0.16 / 0.38 = 0.42) at
        3.9 mm per pixel on the floor.
    near, far : clipping planes, metres, for pybullet's z-buffer.
    depth_noise_std : metres, iid Gaussian depth noise per pixel; 0 = exact
        depth (the paper's simulation renders exact depth).
    """

    camera_height: float = 0.50
    image_width: int = 160
    image_height: int = 120
    fov_y_deg: float = 50.0
    near: float = 0.10
    far: float = 1.00
    depth_noise_std: float = 0.0

    def __post_init__(self):
        if self.depth_noise_std < 0:
            raise ValueError("noise levels must be >= 0")

    @property
    def fy(self) -> float:
        """Vertical focal length, pixels."""
        return (self.image_height / 2) / math.tan(math.radians(self.fov_y_deg) / 2)


@dataclass(frozen=True)
class HeapSettings:
    """Dropping and settling a heap.

    drop_height : metres, the centre of mass of a dropped object starts this
        high above the floor (0.20).
    drop_margin : metres; drop positions are uniform in the inner bin shrunk
        by this much on every side, so objects fall inside.
    drop_lift_step, drop_lift_tries : when a new object would overlap one
        still falling, it is raised by ``drop_lift_step`` up to
        ``drop_lift_tries`` times (an overlap would eject it violently).
    drop_interval_steps : steps simulated between two drops (40 = 0.17 s,
        enough for the previous object to fall ~0.14 m out of the way).
    settle_linear_speed : m/s; at rest when every object is slower (0.005,
        sd-maskrcnn's threshold).
    settle_angular_speed : rad/s; 0.1 rad/s moves a point 5 cm from the
        centre at 5 mm/s, the same as the linear threshold.
    settle_check_every : steps between two rest checks.
    settle_max_steps : cap on the settling steps of heap generation (10 s).
    resettle_max_steps : cap on the settling after a pick (5 s).
    resettle_contact_distance : metres; after a pick the heap is settled
        again only if some object lay within this distance of the picked
        body (``getClosestPoints``, collision margins included). Otherwise
        nothing rested on or leaned against it, removing it changes no force
        on the rest, and no step is simulated (2 mm: twice Bullet's 1 mm
        margin, so resting contacts always count).
    max_redrops : an object that ends outside the bin is dropped again at a
        new random pose up to this many times, then left out of the heap and
        recorded in ``Heap.left_out``.
    """

    drop_height: float = 0.20
    drop_margin: float = 0.05
    drop_lift_step: float = 0.05
    drop_lift_tries: int = 8
    drop_interval_steps: int = 40
    settle_linear_speed: float = 0.005
    settle_angular_speed: float = 0.1
    settle_check_every: int = 10
    settle_max_steps: int = 2400
    resettle_max_steps: int = 1200
    resettle_contact_distance: float = 0.002
    max_redrops: int = 3


#: :attr:`OutcomeSettings.geometry` values.
GEOMETRIES = ("parts", "mesh")

#: (group, field) -> the value at which a field added after SIM_VERSION 5 leaves the world exactly as
#: it was; :meth:`SimSettings.to_dict` (so every digest) omits the field while it holds that value.
NEUTRAL_DEFAULTS = {("outcome", "geometry"): "parts"}


@dataclass(frozen=True)
class OutcomeSettings:
    """Executing a grasp: its noise and the outcome model.

    Execution noise
    ---------------
    exec_position_std : metres, iid per world axis (2 mm: a YuMi's
        repeatability plus camera-to-robot calibration error).
    exec_angle_std : rad, a rotation vector drawn iid per axis with this
        std, applied to the approach and closing axes (~2 deg).

    Outcome model
    -------------
    (The cup's ring and cone springs and the fingers' thickness and pre-open
    gap are properties of the grippers: :class:`sfo_repro.grippers.SuctionGripper`
    and :class:`~sfo_repro.grippers.ParallelJaw`, read by the planner too.)
    ray_standoff : metres; rays start this far before the grasp point along
        the approach (above everything in the bin) and run this far past it.
    interference_clearance : metres; another body hit by the cup's (or a
        finger's) descent more than this above the contact blocks the
        descent (grasp interference); hits lower than that mean the cup
        overhangs the target's edge (edge contact). 3 mm ~ one collision
        margin plus rounding of a resting contact.
    jaw_target_depth : metres; the jaw's target is the first object the
        approach ray through the grasp centre meets no deeper than this
        below the centre.
    jaw_probe_half_span : metres; the target-only closing rays that measure
        width and contact normals start this far out on either side (more
        than any object's size).
    placement_ring_contacts : if True the suction placement coding checks
        the faces under the whole contact ring, else only the face under the
        grasp point (default; the point the planner chose).
    object_friction_shift : added to every object's Coulomb friction in the
        world (pybullet's contacts and the jaw's friction-cone check), never
        in the planner's model of it; the result is floored at
        :data:`MIN_OBJECT_FRICTION`. 0 (default): the object set's own values.
        The sensitivity study shifts it by +-0.1 and by +-0.32, the sigma of
        Dex-Net's robust-metric friction (its config's 0.1 is a variance;
        environment.md, "Sensitivity").
    seal_tolerance : the *world's* suction seal tolerance (relative stretch
        of the contact ring) in the ``uneven_surface`` check; ``None``
        (default): the cup's own :attr:`~sfo_repro.grippers.SuctionGripper.seal_tolerance`
        (10 %), the value the planner also uses. A number makes the world
        stricter or laxer than the planner believes (sensitivity study: 5 %
        and 15 %).
    geometry : what an object *is* to the outcome model and the camera.
        ``"parts"`` (SIM_VERSION 5's default): the convex parts pybullet
        collides. Rays cast on them hit Bullet's 1 mm collision margin
        outside the faces (the camera renders the faces), and on ``egad``
        the parts' hulls add a median 6 % of volume outside the mesh (up to
        81 %). ``"mesh"``: the object's own mesh (:attr:`ObjectModel.vertices`,
        ``faces``) at its body's pose, in a second pybullet client that only
        casts rays (:class:`~sfo_repro.sim.world.MeshRays`); the camera
        renders the mesh too, and the parts stay for the dynamics only
        (Dex-Net labels grasps on the true mesh). Not the default: it
        changes every simulated number (environment.md, "The outcome's
        geometry"; ``sfo-repro geometry-check`` measures the change).
    """

    # execution noise
    exec_position_std: float = 0.002
    exec_angle_std: float = math.radians(2.0)
    # outcome model
    ray_standoff: float = 0.30
    interference_clearance: float = 0.003
    jaw_target_depth: float = 0.010
    jaw_probe_half_span: float = 0.15
    placement_ring_contacts: bool = False
    object_friction_shift: float = 0.0
    seal_tolerance: float | None = None
    geometry: str = "parts"

    def __post_init__(self):
        if self.geometry not in GEOMETRIES:
            raise ValueError(f"geometry must be one of {GEOMETRIES}, got {self.geometry!r}")
        if self.exec_position_std < 0 or self.exec_angle_std < 0:
            raise ValueError("noise levels must be >= 0")
        if self.seal_tolerance is not None and not 0 < self.seal_tolerance < 1:
            raise ValueError(f"seal_tolerance must be None or in (0, 1), got {self.seal_tolerance!r}")
        if not -1 < self.object_friction_shift < 1:
            raise ValueError(f"object_friction_shift must be in (-1, 1), got {self.object_friction_shift!r}")


@dataclass(frozen=True)
class RobotSettings:
    """The physical emulation's effects: which worlds are robot worlds, their depth noise and contact.

    robot_envs : environments whose world emulates the paper's *robot* (the
        effects below apply only to heaps of these environments). The
        simulated environments emulate the paper's *simulation*, whose Markov
        MSL of 20 says a retry there saw the same image of the same heap, so
        they keep exact depth and a failure that changes nothing.
    depth_noise_model : depth noise of the camera, drawn per observation from
        the caller's generator (the runner's ``depth/<attempt>`` stream):
        ``"none"`` (default: the paper's own account, "as the sensor input is
        consistent, the system retries the same grasp", environment.md);
        ``"gqcnn_gp"`` -- Dex-Net 2.0's training noise
        (gqcnn ``cfg/train_dex-net_2.0.yaml``, ``gqcnn/training/tf/trainer_tf.py``)
        without its per-image depth scale: a Gaussian field of std
        ``depth_noise_gp_sigma`` on a grid ``depth_noise_gp_scaling`` times
        coarser than the image, upsampled bicubically, on every frame;
        ``"gqcnn"`` -- the published augmentation whole: a Gamma(shape
        ``depth_noise_gamma_shape``, scale 1 / shape) factor on the whole
        image, then the field with probability ``depth_noise_gp_rate``.
    depth_noise_gamma_shape : Gamma shape (1000: std 3.2 % of the depth).
    depth_noise_gp_sigma : metres (0.005).
    depth_noise_gp_scaling : the field's grid is this many times coarser than
        the image, per axis (4).
    depth_noise_gp_rate : probability of the field in ``"gqcnn"`` (0.5).
    contact_disturbance : a failed attempt moves what the gripper touches: the
        cup (or the two fingers) is created as pybullet bodies, driven along
        the executed approach onto its contact point (the fingers then close),
        removed, and the heap re-settles (``resettle_max_steps``).
    contact_approach_distance : metres; the motion starts this far before the
        contact along the approach (5 cm: the last straight segment of a
        pick; bodies above it are not in the gripper's path).
    contact_speed : m/s along the path and of each closing finger (0.10).
    contact_max_force : N, the most a driven gripper body pushes with (20 N,
        the YuMi gripper's rated grip force; the arm's push is given the same
        bound).
    contact_body_length : metres, length of the cup's and each finger's body
        along the approach (0.04).
    contact_dwell : s the gripper holds its end pose before it is removed
        (0.1 s: the vacuum or grip check; it also lets the force-limited
        bodies catch up with their path).
    """

    robot_envs: tuple[str, ...] = ("physical",)
    depth_noise_model: str = "none"
    depth_noise_gamma_shape: float = 1000.0
    depth_noise_gp_sigma: float = 0.005
    depth_noise_gp_scaling: float = 4.0
    depth_noise_gp_rate: float = 0.5
    contact_disturbance: bool = True
    contact_approach_distance: float = 0.05
    contact_speed: float = 0.10
    contact_max_force: float = 20.0
    contact_body_length: float = 0.04
    contact_dwell: float = 0.1

    def __post_init__(self):
        if self.depth_noise_model not in DEPTH_NOISE_MODELS:
            raise ValueError(f"depth_noise_model must be one of {', '.join(DEPTH_NOISE_MODELS)}, got {self.depth_noise_model!r}")
        if not (self.depth_noise_gamma_shape > 0 and self.depth_noise_gp_sigma >= 0 and self.depth_noise_gp_scaling >= 1
                and 0 <= self.depth_noise_gp_rate <= 1):
            raise ValueError("depth noise parameters out of range")
        if not (self.contact_approach_distance > 0 and self.contact_speed > 0 and self.contact_max_force > 0
                and self.contact_body_length > 0 and self.contact_dwell >= 0):
            raise ValueError("contact parameters must be > 0")
        if isinstance(self.robot_envs, str):
            object.__setattr__(self, "robot_envs", tuple(e for e in self.robot_envs.split(",") if e))
        else:
            object.__setattr__(self, "robot_envs", tuple(self.robot_envs))


@dataclass(frozen=True)
class SimSettings:
    """Every constant of the simulated world, in groups: ``physics``, ``bin``,
    ``camera``, ``heap`` (generation and settling), ``outcome`` (execution
    noise and the outcome model), ``robot`` (the physical emulation's
    effects) and ``coding`` (the SFO coding). A setting's path is its group
    and name, as ``--set`` takes it: ``sim.outcome.exec_position_std``. Each
    group's docstring gives every value with its reason."""

    physics: PhysicsSettings = field(default_factory=PhysicsSettings)
    bin: BinSettings = field(default_factory=BinSettings)
    camera: CameraSettings = field(default_factory=CameraSettings)
    heap: HeapSettings = field(default_factory=HeapSettings)
    outcome: OutcomeSettings = field(default_factory=OutcomeSettings)
    robot: RobotSettings = field(default_factory=RobotSettings)
    coding: CodingSettings = field(default_factory=CodingSettings)

    def __post_init__(self):  # the checks that span groups: the camera must see the bin
        c, b = self.camera, self.bin
        tan_half = math.tan(math.radians(c.fov_y_deg) / 2)
        if not 0 < c.near < c.camera_height - b.bin_wall_height:
            raise ValueError("near plane must lie between the camera and the wall tops")
        if c.far <= c.camera_height + b.table_thickness:
            raise ValueError("far plane must lie beyond the floor")
        if tan_half * (c.camera_height - b.bin_wall_height) <= b.bin_inner_y / 2 + b.bin_wall_thickness:
            raise ValueError("field of view too narrow to see the whole bin")

    def object_friction(self, friction: float) -> float:
        """An object's friction in the world: its model's value plus
        :attr:`OutcomeSettings.object_friction_shift`, at least :data:`MIN_OBJECT_FRICTION`."""
        return max(float(friction) + self.outcome.object_friction_shift, MIN_OBJECT_FRICTION)

    def seal_limit(self, cup_tolerance: float) -> float:
        """The world's seal tolerance for a cup whose own is ``cup_tolerance``."""
        tol = self.outcome.seal_tolerance
        return float(cup_tolerance) if tol is None else float(tol)

    def robot_world(self, env: str) -> bool:
        """Whether heaps of environment ``env`` get the physical emulation's
        effects (``env`` in :attr:`RobotSettings.robot_envs`)."""
        return env in self.robot.robot_envs

    @property
    def fy(self) -> float:
        """Vertical focal length, pixels."""
        return self.camera.fy

    def to_dict(self) -> dict:
        """Every field by group (``asdict``), less the fields of
        :data:`NEUTRAL_DEFAULTS` while they hold their neutral value: a field
        added later whose default leaves the world as it was keeps every
        description, digest and cache key of the runs made before it."""
        d = asdict(self)
        for (group, name), value in NEUTRAL_DEFAULTS.items():
            if d[group].get(name, value) == value:
                d[group].pop(name, None)
        return d

    def digest(self) -> str:
        """Short stable hash of every field (changes whenever a number does;
        see :meth:`to_dict` for the neutral defaults left out)."""
        text = repr(sorted(self.to_dict().items()))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def settings_with(base: SimSettings | None = None, **fields) -> SimSettings:
    """``base`` (default settings when ``None``) with fields replaced, each
    named alone: every field name belongs to one group, so
    ``settings_with(exec_position_std=0.0)`` sets ``outcome.exec_position_std``.
    For tests and scripts; a run's variants use dotted paths (``--set``)."""
    import dataclasses

    base = SimSettings() if base is None else base
    groups: dict[str, dict] = {}
    for name, value in fields.items():
        owner = [g.name for g in dataclasses.fields(base) if name in {f.name for f in dataclasses.fields(getattr(base, g.name))}]
        if not owner:
            raise TypeError(f"SimSettings has no field {name!r}")
        groups.setdefault(owner[0], {})[name] = value
    return dataclasses.replace(base, **{g: dataclasses.replace(getattr(base, g), **v) for g, v in groups.items()})
