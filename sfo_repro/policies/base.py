"""What every policy shares: the per-step view it is given and the interface
the trial runner calls.

A step of a trial::

    masks = policy.masks(view)               # what each gripper may not grasp now
    candidates = planner(view, masks)        # ranked grasps per gripper
    if no candidate at all and policy.relax(): re-plan with the relaxed masks
    grasp = policy.choose(candidates)        # None -> the trial ends ("no grasp")
    outcome = world.execute(grasp)
    policy.update(grasp, outcome, view)      # the only place memory changes

A policy's memory is its visible state (:meth:`Policy.state`); the Markov
policy's state is always empty.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sfo_repro.records import Grasp, Observation, Outcome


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
    """

    observation: Observation
    segments: np.ndarray
    world_points: np.ndarray
    identities: dict[int, int]
    grippers: tuple[str, ...]
    embeddings: dict[int, np.ndarray] | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.segments.shape


def best_grasp(candidates: dict[str, list[Grasp]], grippers: tuple[str, ...]) -> Grasp | None:
    """Highest predicted quality over all grippers; ties go to the gripper
    listed first (then to the planner's own ranking)."""
    best: Grasp | None = None
    for name in grippers:
        for g in candidates.get(name, ()):
            if best is None or g.quality > best.quality:
                best = g
    return best


class Policy:
    """Base class. Subclasses override what they remember."""

    name = "base"

    def reset(self) -> None:
        """Start a new heap (trial). Per-heap memory is cleared here."""

    def masks(self, view: StepView) -> dict[str, np.ndarray]:
        """Blocked pixels per gripper (absent key = nothing blocked)."""
        return {}

    def relax(self) -> bool:
        """Called when the masks leave no grasp at all. Return True if the
        policy loosened its masks and the step should be planned again."""
        return False

    def choose(self, candidates: dict[str, list[Grasp]], grippers: tuple[str, ...]) -> Grasp | None:
        return best_grasp(candidates, grippers)

    def update(self, grasp: Grasp, outcome: Outcome, view: StepView) -> None:
        """Learn from the attempt just made."""

    def state(self) -> dict:
        """The policy's memory, as plain data (for logs and figures)."""
        return {}

    def params(self) -> dict:
        """The policy's constants, recorded in every log row."""
        return {}
