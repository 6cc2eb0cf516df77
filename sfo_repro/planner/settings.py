"""The planner's settings: everything it is told besides the observation.

A leaf module (numpy and the cross-entropy settings only), so the scene, the
suction and jaw qualities and the entry point all read one definition.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from sfo_repro.planner.cem import CemSettings
from sfo_repro.workcell import BIN_INNER_X, BIN_INNER_Y, FLOOR_Z


@dataclass(frozen=True)
class SuctionSettings:
    """Constants of the suction quality.

    planarity_scale : metres; a disc whose plane-fit RMS residual reaches this
        scores 0 on planarity (2 mm: across the seam of a 5 mm step the 20 mm
        cup's plane fit leaves about 1.2 mm RMS, planarity 0.4, and a 1 cm step
        about 2 mm, planarity ~0; a 3 cm radius cylinder leaves about
        a^2 / (8 R) = 0.4 mm, planarity 0.8; depth noise of 0.5 mm costs 0.25).
    max_approach_angle : radians; approach angle from vertical that scores 0
        (45 deg: the wrist of a top-down picker cannot tilt much further, and
        a cup on a 45 deg face tends to slide off).
    min_disc_points : a disc with fewer valid points has no reliable plane.
    seal_iterations : fixed-point steps of the ring's projection along the
        approach (3; see the module docstring).
    """

    planarity_scale: float = 0.002
    max_approach_angle: float = float(np.deg2rad(45.0))
    min_disc_points: int = 6
    seal_iterations: int = 3


@dataclass(frozen=True)
class AntipodalSamplerSettings:
    """Constants of gqcnn's antipodal depth-image grasp sampler
    (``AntipodalDepthImageGraspSampler``, ``gqcnn/grasping/image_grasp_sampler.py``
    of BerkeleyAutomation/gqcnn), values of its Dex-Net 4.0 parallel-jaw policy
    (``cfg/examples/replication/dex-net_4.0_pj.yaml``, also
    ``cfg/examples/gqcnn_pj.yaml``), read by
    :func:`sfo_repro.planner.jaw.antipodal_depth_grasps` when
    ``JawSettings.sampler == "antipodal_depth"``.

    friction_coef : the 2-D friction cone of the pairing (1.0, the 4.0 configs';
        ``antipodal_grasp_sampling.yaml`` has 0.5). Only the pairing uses it;
        the analytic quality keeps its own cone (``assumed_object_friction``).
    depth_grad_thresh : metres per pixel; a pixel whose smoothed depth's
        gradient magnitude (``np.gradient``) exceeds this is a depth edge
        (0.0025). gqcnn thresholds after downsampling its 640 x 480 image by
        ``downsample_rate`` 4, i.e. on 160 x 120 pixels; our camera's image is
        160 x 120 already, so edges are found on it as it is.
    gradient_sigma : pixels, Gaussian smoothing of the depth image before
        the gradients (``depth_grad_gaussian_sigma`` 1.0).
    max_rejection_samples : antipodal pairs drawn (without replacement) to
        make the grasps from (4000).
    samples : grasps returned per call at most (gqcnn's ``num_samples``; its
        policy asks for ``num_seed_samples``, 128 in the 4.0 config, and ranks
        them with the network). 4000: on 20 fresh ``plain`` heaps (ceiling
        seed, 8 draws) the jaw's best-of-list success was 0.74 with 250, 0.89
        with 1000, 0.97 with 4000 and 0.94 with 12000 (the list's length
        stops growing at ~13 distinct candidates); environment.md, "Jaw
        candidates that cover the heap".
    depth_samples_per_grasp : depths drawn per pair (3).
    min_depth_offset, max_depth_offset : metres; each depth is drawn
        uniformly this far below the centre's top surface (0.015, 0.05 in the
        4.0 configs), the top of the range capped at the fingers' reach
        (``finger_depth - palm_margin``; deeper, the palm would sit on the
        object and the planner raises the grasp anyway).
    """

    friction_coef: float = 1.0
    depth_grad_thresh: float = 0.0025
    gradient_sigma: float = 1.0
    max_rejection_samples: int = 4000
    samples: int = 4000
    depth_samples_per_grasp: int = 3
    min_depth_offset: float = 0.015
    max_depth_offset: float = 0.05


#: Jaw samplers: ``"edges"`` (the default and the planner before the option:
#: antipodal marches from depth edges plus uniform surface seeds) and
#: ``"antipodal_depth"`` (gqcnn's antipodal depth-image sampler seeds the search).
JAW_SAMPLERS = ("edges", "antipodal_depth")


@dataclass(frozen=True)
class JawSettings:
    """Constants of the parallel-jaw quality.

    depth_fraction : grasp depth as a fraction of the object's height (0.5:
        squeeze at mid-height, where a box's sides are sure to be).
    min_depth_offset, max_depth_offset : metres, Dex-Net's depth-offset range
        [0.015, 0.05].
    floor_margin : metres; the fingertips stay this far above the floor.
    palm_margin : metres; the planner keeps the highest observed point under
        the palm at least this far below the palm (``finger_depth`` above the
        fingertips). The simulator allows 3 mm above the palm
        (``SimSettings.outcome.interference_clearance``) for Bullet's margin; the
        executed grasp's height is off by N(0, 2 mm) and a 2 deg tilt moves
        the palm's ends by ~1 mm, so 3 mm here keeps a palm collision below
        ~1 % of executions of a grasp planned at the limit. (Finger
        thickness and the pre-open gap are the gripper's:
        :class:`sfo_repro.grippers.ParallelJaw`.)
    width_margin : metres added to each side of the measured width in the
        planned ``Grasp.width`` (the jaw pre-opens to it plus
        ``pre_open_gap``). The contacts are known to about half a pixel
        (1.7 mm at the heap) and the executed grasp is off by N(0, 2 mm)
        along the closing axis; with the gripper's 4 mm gap alone a finger
        landed on the target in about a quarter of executions. 3 mm puts the
        fingers' inner faces 7 mm (2.6 sigma after the pixel error) out.
    clearance_scale : metres of finger clearance (z_g above the highest point
        under the fingers) that scores 1.
    jump_tolerance : metres; at a contact, a height drop from the last pixel
        above the grasp height to the next larger than twice the rise one
        pixel further in plus this is a wall the camera does not resolve
        (read as vertical); smaller drops are a visible slope whose tilt
        counts against the friction cone (2 mm: above the pixel-to-pixel
        height change of a flat top seen at an angle).
    contour_offset : pixels; the outline's tangent at a contact comes from the
        contacts on two lines this far either side of the closing line (1.5
        px, about half the 10 mm finger pad at the heap: the Gaussian-smoothed
        gradient alone put normals off by 10-35 deg near corners and on small
        round outlines).
    edge_step : metres; a height drop larger than this between neighbouring
        pixels is a depth edge (seed sampling).
    line_step : pixels between samples along the closing line.
    angle_scale : pixels per unit of the (cos 2 phi, sin 2 phi) embedding of the
        axis angle in the cross-entropy search space (6 px: a 90 deg turn of
        the axis weighs like a 12 px shift of the centre).
    gradient_sigma : pixels, Gaussian smoothing of the height map before its
        Sobel gradient (2 px: on a box turned 10-80 deg the best grasp's axis
        is then within about 2.5 deg of the true edge normal; raw Sobel
        normals snap to the pixel lattice and were off by up to 12 deg).
    position_floor, angle_floor : variance floors of the mixture, px^2 and
        embedding units^2 (before ``angle_scale``).
    assumed_object_friction : the object's friction coefficient the planner
        assumes (it cannot see it); the cone uses ``min(pads, this)``. 0.5:
        Dex-Net's nominal coefficient. Before, the planner used the pads'
        own 0.8 for EGAD's ``jaw_b`` while the simulator used min(0.8, 0.5),
        and 28-31 deg contacts it accepted slipped.
    surface_seed_fraction : share of the jaw's seed samples drawn uniformly
        over the unmasked object pixels with a uniform closing angle in
        [0, pi); the rest are antipodal seeds from depth edges. Dex-Net
        samples grasps on every visible surface; with edge seeds alone (0.0,
        the version before) the remaining objects of 3 ``plain`` heaps that
        ended "no grasp" (seed 21) had no jaw candidate although 84 of their
        (pixel, 12 angles) centres scored > 0: 203 of 250 edge seeds were
        rejected before their contacts. 0.5 (environment.md, "Planner").
    robust_samples, robust_pool, robust_position_std, robust_angle_std :
        Dex-Net's labels are *robust* qualities (expected quality under pose
        uncertainty). After the cross-entropy search the ``robust_pool`` (40)
        best distinct pixels are re-scored as the mean quality of the nominal
        grasp and ``robust_samples`` (8) perturbed copies: centre N(0,
        ``robust_position_std``) per horizontal axis, closing direction N(0,
        ``robust_angle_std``), the robot's execution error (2 mm, 2 deg,
        :class:`sfo_repro.sim.settings.SimSettings`). Re-ranks, never removes
        a candidate. 0 samples = nominal quality only.
    sampler : where the cross-entropy search's seed round comes from (one of
        :data:`JAW_SAMPLERS`): ``"edges"`` (default): ``antipodal_seeds`` and
        ``surface_seed_fraction`` as above, every sample at the depth rule's
        height; ``"antipodal_depth"`` (not the default): gqcnn's antipodal
        depth-image pairs, each at its own sampled depth offset
        (``antipodal``; environment.md, "Jaw candidates that cover the
        heap"). The refinement rounds are the same either way.
    antipodal : that sampler's constants (read only when it is selected).
    """

    depth_fraction: float = 0.5
    min_depth_offset: float = 0.015
    max_depth_offset: float = 0.05
    floor_margin: float = 0.005
    palm_margin: float = 0.003
    width_margin: float = 0.003
    jump_tolerance: float = 0.002
    contour_offset: float = 1.5
    clearance_scale: float = 0.01
    edge_step: float = 0.005
    line_step: float = 0.5
    angle_scale: float = 6.0
    gradient_sigma: float = 2.0
    position_floor: float = 1.0
    angle_floor: float = 0.01
    assumed_object_friction: float = 0.5
    robust_samples: int = 8
    robust_pool: int = 40
    robust_position_std: float = 0.002
    robust_angle_std: float = float(np.deg2rad(2.0))
    surface_seed_fraction: float = 0.5
    sampler: str = "edges"
    antipodal: AntipodalSamplerSettings = field(default_factory=AntipodalSamplerSettings)

    def __post_init__(self):
        if self.sampler not in JAW_SAMPLERS:
            raise ValueError(f"jaw sampler must be one of {', '.join(JAW_SAMPLERS)}, got {self.sampler!r}")


@dataclass(frozen=True)
class PlannerSettings:
    """Everything the planner is told besides the observation.

    floor_z : metres, world height of the bin floor (robot calibration;
        default :data:`sfo_repro.workcell.FLOOR_Z`).
    bin_half_extent : metres, half inner size of the bin footprint along world
        x and y, centred on the origin (default: half of
        :data:`sfo_repro.workcell.BIN_INNER_X` / ``BIN_INNER_Y``, the numbers
        the simulator builds its bin from).
    wall_margin : metres; an object pixel lies at least this far inside the
        bin footprint (2 mm). The walls' inner faces lie *on* the footprint's
        boundary (float32 depth puts their points within 1e-7 m of it), so
        with no margin (the version before) they counted as object pixels: in
        a ``plain`` heap (seed 21, trial 2) that ended "no grasp" with 3
        objects left, 1477 of its 1878 object pixels were wall faces, where
        uniform suction seeds and jaw seeds were spent; no pixel of an object
        lay within 5 mm of the boundary.
    object_threshold : metres above the floor for a pixel to count as object
        (5 mm: above depth noise and the floor's own unevenness, below the
        thinnest object the sets contain).
    max_candidates : candidates returned per gripper at most.
    dedup_radius : pixels; no two returned candidates of one gripper are this
        close or closer (3 px, about 9 mm, about a suction cup's radius).
    segment_size_scale : the centroid term's size ``k r_seg``: ``k`` times the
        segment's RMS horizontal radius (2: a rectangle's corner scores about
        0.13, its centre 1).
    min_segment_radius : metres, floor of ``r_seg`` (tiny segments).
    deterministic : True (default): every planning call seeds each gripper's
        search afresh with ``seed``, as Dex-Net 4.0's cross-entropy policy
        does with ``deterministic: 1`` (gqcnn's
        ``cfg/examples/replication/dex-net_4.0_*.yaml``; the policy hands
        ``GeneralConstants.SEED`` of ``gqcnn/utils/enums.py`` to its grasp
        sampler, which reseeds numpy, ``gqcnn/grasping/image_grasp_sampler.py``),
        so one image and mask give exactly one ranking; the generator passed
        to :func:`~sfo_repro.planner.plan` is then not read. False: each
        gripper's search draws from its own child of that generator
        (:meth:`numpy.random.SeedSequence.spawn`, in gripper order), which
        leaves the passed generator's own stream untouched.
    seed : the fixed seed of deterministic planning (gqcnn's constant's value;
        any fixed value gives the same property).
    ranking : ``"calibrated"`` (default): a candidate's ``quality`` is its
        gripper kind's calibrated success probability of the analytic score
        (:mod:`sfo_repro.planner.calibration`), so grippers are compared on
        one probability scale, as Dex-Net 4.0 compares its GQ-CNNs'
        predictions; ``"analytic"``: the analytic score itself (the version
        before; the two scores are not on one scale). The map is monotone
        per kind, so a gripper's own ranking is the same either way.
        ``"gqcnn"`` (not the default): the shipped grasp-quality network's
        success probability re-ranks the analytic search's candidates
        (:mod:`sfo_repro.planner.gqcnn`; environment.md, "Grasp-quality
        network (not the default)").
    suction, jaw, cem : the sub-modules' settings.
    """

    floor_z: float = FLOOR_Z
    bin_half_extent: tuple[float, float] = (BIN_INNER_X / 2, BIN_INNER_Y / 2)
    wall_margin: float = 0.002
    object_threshold: float = 0.005
    max_candidates: int = 10
    dedup_radius: float = 3.0
    segment_size_scale: float = 2.0
    min_segment_radius: float = 0.005
    deterministic: bool = True
    seed: int = 3472134
    ranking: str = "calibrated"
    suction: SuctionSettings = field(default_factory=SuctionSettings)
    jaw: JawSettings = field(default_factory=JawSettings)
    cem: CemSettings = field(default_factory=CemSettings)

    def to_dict(self) -> dict:
        """Every field (``asdict``), less the jaw sampler's while the default
        sampler is selected: the option was added later, and with
        ``jaw.sampler == "edges"`` neither it nor the other sampler's constants
        change a plan, so every description and digest of the runs made
        before it stays the same."""
        d = asdict(self)
        if self.jaw.sampler == "edges":
            del d["jaw"]["sampler"], d["jaw"]["antipodal"]
        return d


