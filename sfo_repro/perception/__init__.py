"""Perception: from an observation to the segments (and identities) a
policy may use.

- ``oracle`` (:mod:`~sfo_repro.perception.oracle`): the simulator's ground
  truth, the paper's "optimal segmentation and tracking".
"""

from __future__ import annotations

from sfo_repro.errors import UserInputError
from sfo_repro.perception.oracle import OraclePerception

PERCEPTIONS = ("oracle",)


def make_perception(name: str):
    """A fresh perception by name; unknown names raise :class:`UserInputError`."""
    if name == "oracle":
        return OraclePerception()
    raise UserInputError(f"unknown perception {name!r} (choose from {', '.join(PERCEPTIONS)})")


__all__ = ["PERCEPTIONS", "OraclePerception", "make_perception"]
