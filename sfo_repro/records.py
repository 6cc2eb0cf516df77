"""Records that cross module boundaries. Frozen dataclasses, never dicts or
tuples. Units: metres, seconds, radians; world frame is z-up with the bin floor
at z = 0 and the bin centred on the origin.

Image conventions: ``pixel = (row, col)``; depth images are ``(H, W)`` float32,
metres along the camera's optical axis; segmentation images are ``(H, W)``
int32 holding an object id, ``-1`` for the bin and background.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from typing import Any

import numpy as np

#: Failure labels (the paper's Table I taxonomy plus the coded SFO failures).
SUCTION_FAILURES = ("edge_contact", "uneven_surface", "porous_surface", "broken_seal", "grasp_interference")
JAW_FAILURES = ("insufficient_friction", "width_exceeded", "grasp_interference")
CODED_FAILURES = ("gripper_type", "gripper_placement")
#: A grasp that touches no object at all (it can only come from execution noise
#: or a planner error on background pixels).
MISS = "missed_object"
FAILURE_MODES = tuple(dict.fromkeys(SUCTION_FAILURES + JAW_FAILURES + CODED_FAILURES + (MISS,)))


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics, pixels. ``fx, fy`` focal lengths, ``cx, cy`` the
    principal point (column, row)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def deproject(self, depth: np.ndarray) -> np.ndarray:
        """Camera-frame points of a depth image.

        depth : (H, W) float, metres along +z of the camera (x right, y down).
        Returns (H, W, 3) float64, metres.
        """
        rows, cols = np.indices(depth.shape, dtype=np.float64)
        z = depth.astype(np.float64)
        x = (cols - self.cx) * z / self.fx
        y = (rows - self.cy) * z / self.fy
        return np.stack([x, y, z], axis=-1)

    def project(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) camera-frame points -> (n, 2) float (row, col) pixels."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        col = self.fx * pts[:, 0] / pts[:, 2] + self.cx
        row = self.fy * pts[:, 1] / pts[:, 2] + self.cy
        return np.stack([row, col], axis=-1)


@dataclass(frozen=True, eq=False)
class Observation:
    """What the robot sees at one step.

    depth : (H, W) float32, metres along the optical axis (possibly noisy).
    camera_pose : (4, 4) float64, camera-to-world transform (camera x right,
        y down, z forward = looking down at the bin).
    segmentation : (H, W) int32 ground-truth object ids, ``-1`` elsewhere.
        This is the paper's "optimal segmentation and tracking"; only the
        oracle perception may read it.
    """

    depth: np.ndarray
    intrinsics: CameraIntrinsics
    camera_pose: np.ndarray
    segmentation: np.ndarray | None = None

    def world_points(self) -> np.ndarray:
        """(H, W, 3) float64 world-frame points of every pixel, metres."""
        cam = self.intrinsics.deproject(self.depth)
        R, t = self.camera_pose[:3, :3], self.camera_pose[:3, 3]
        return cam @ R.T + t


@dataclass(frozen=True)
class Grasp:
    """One grasp candidate, as planned from an observation.

    gripper : name of the gripper that executes it.
    position : (3,) world point, metres. Suction: the contact point on the
        surface. Parallel jaw: the centre between the fingertips.
    approach : (3,) unit vector, world frame, the direction the gripper moves
        along to reach the object (pointing into it; ``(0, 0, -1)`` is straight
        down).
    axis : (3,) unit closing axis of a parallel jaw (``None`` for suction).
    width : finger opening the grasp needs, metres (``None`` for suction).
    quality : predicted quality in [0, 1] (the planner's, not the truth).
    pixel : (row, col) of ``position`` in the observation.
    segment : perception's segment id at ``pixel`` (``None`` if unknown).
    """

    gripper: str
    position: tuple[float, float, float]
    approach: tuple[float, float, float]
    quality: float
    pixel: tuple[int, int]
    axis: tuple[float, float, float] | None = None
    width: float | None = None
    segment: int | None = None


@dataclass(frozen=True)
class Outcome:
    """Ground truth of one executed grasp.

    success : the object was lifted out of the bin.
    failure_mode : one of :data:`FAILURE_MODES` when ``success`` is False.
    object_id : the object the gripper contacted (``None`` if none).
    executed : the grasp as executed, after execution noise.
    """

    success: bool
    failure_mode: str | None
    object_id: int | None
    executed: Grasp | None = None

    def __post_init__(self):
        if self.success and self.failure_mode is not None:
            raise ValueError("a successful outcome has no failure mode")
        if not self.success and self.failure_mode not in FAILURE_MODES:
            raise ValueError(f"unknown failure mode {self.failure_mode!r}")


@dataclass(frozen=True)
class HiddenProperties:
    """What the planner never sees about one object in one heap.

    ungraspable_by : grippers that always fail on this object
        (``gripper_type`` coding, or a porous surface for suction).
    bad_faces : gripper name -> face indices (of the object's mesh) that give
        reward 0 on contact (``gripper_placement`` coding).
    porous : the surface cannot hold a vacuum (physical-emulation objects).
    """

    ungraspable_by: frozenset[str] = frozenset()
    bad_faces: dict[str, frozenset[int]] = field(default_factory=dict)
    porous: bool = False


@dataclass(frozen=True, eq=False)
class StepView:
    """What a policy may look at in one step.

    observation : the camera's observation.
    segments : (H, W) int segment ids from the perception in use (the oracle:
        ground-truth heap slots), ``-1`` = no object.
    world_points : (H, W, 3) float64 world points of the pixels, metres.
    identities : segment id -> persistent object identity (the oracle: the
        object's id in its set), used by the cache policy across heaps.
    grippers : the robot's gripper names in their fixed order.
    embeddings : segment id -> (D,) float32 unit embedding of the segment's
        depth crop (:mod:`sfo_repro.perception.embedding`), or None when the
        perception gives none (the oracle); the cache policy matches on them.
    scene : the planner's preparation of the same observation
        (:class:`~sfo_repro.planner.PlannerScene`), set by the episode; what
        the agent plans on.
    """

    observation: Observation
    segments: np.ndarray
    world_points: np.ndarray
    identities: dict[int, int]
    grippers: tuple[str, ...]
    embeddings: dict[int, np.ndarray] | None = None
    scene: Any = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.segments.shape

@dataclass(frozen=True, eq=False)
class Feedback:
    """What the robot learns from one attempt, and all a policy is told.

    grasp : the grasp it executed, as planned (the robot does not know its
        own execution error).
    success : the object was lifted out of the bin (a vacuum or finger
        sensor tells a real robot as much).
    view : the :class:`StepView` the grasp was planned on.

    Deliberately absent: the simulator's failure label and which object the
    gripper touched (:class:`Outcome`), which a robot does not know; they go
    to the attempt log only.
    """

    grasp: Grasp
    success: bool
    view: StepView
