"""Perception: from an observation to the segments (and identities) a
policy may use.

- ``oracle`` (:mod:`~sfo_repro.perception.oracle`): the simulator's ground
  truth, the paper's "optimal segmentation and tracking".
- ``estimated`` (:mod:`~sfo_repro.perception.estimated`): Euclidean
  clustering of the depth image's point cloud, tracked across steps by size,
  position and a learned embedding (:mod:`~sfo_repro.perception.embedding`,
  torch, imported on the first view). Keeps per-trial state: call
  ``reset()`` at the start of every trial.
"""

from __future__ import annotations

from sfo_repro.errors import UserInputError
from sfo_repro.perception.estimated import EstimatedPerception
from sfo_repro.perception.oracle import OraclePerception

PERCEPTIONS = ("oracle", "estimated")


def make_perception(name: str, *, planner=None, segmentation=None, tracking=None):
    """A fresh perception by name; unknown names raise :class:`UserInputError`.
    ``planner`` : the run's :class:`~sfo_repro.planner.PlannerSettings`
    (estimated perception prepares depth with them); ``segmentation``,
    ``tracking`` : the estimated perception's settings. ``None``: the defaults.
    The oracle uses none of them."""
    if name == "oracle":
        return OraclePerception()
    if name == "estimated":
        given = {k: v for k, v in (("planner", planner), ("segmentation", segmentation), ("tracking", tracking))
                 if v is not None}
        return EstimatedPerception(**given)
    raise UserInputError(f"unknown perception {name!r} (choose from {', '.join(PERCEPTIONS)})")


__all__ = ["PERCEPTIONS", "EstimatedPerception", "OraclePerception", "make_perception"]
