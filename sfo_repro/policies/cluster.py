"""Cluster and cache policies (paper, section V-A): they target gripper-type
failures by masking a whole object from the gripper that failed on it.

In simulation the paper gave cluster "optimal segmentation and tracking", so
segment ids here come from the perception in use (the oracle's are heap slots,
stable across steps). The cache policy keys its memory on the object's
persistent identity instead, so it can carry the failure cache across heaps;
with oracle perception and ``persist=False`` it behaves exactly like cluster,
as the paper says ("functionally the same").
"""

from __future__ import annotations

import numpy as np

from sfo_repro.policies.base import Policy, StepView
from sfo_repro.policies.masks import segment_mask
from sfo_repro.records import Grasp, Outcome


class ClusterPolicy(Policy):
    """After gripper ``g`` fails on object ``s``, ``s`` is masked from ``g``
    until another gripper picks it (a pick removes it from every mask).

    State: ``masked[g]`` = the set of segment ids blocked for ``g``.
    """

    name = "cluster"

    def __init__(self):
        self.masked: dict[str, set[int]] = {}

    def reset(self) -> None:
        self.masked = {}

    def _key(self, segment: int, view: StepView) -> int:
        return segment

    def _segments_of(self, keys: set[int], view: StepView) -> list[int]:
        return list(keys)

    def masks(self, view: StepView) -> dict[str, np.ndarray]:
        return {g: segment_mask(view.segments, self._segments_of(keys, view)) for g, keys in self.masked.items() if keys}

    def update(self, grasp: Grasp, outcome: Outcome, view: StepView) -> None:
        if grasp.segment is None or grasp.segment < 0:
            return
        key = self._key(grasp.segment, view)
        if outcome.success:
            for keys in self.masked.values():
                keys.discard(key)
        else:
            self.masked.setdefault(grasp.gripper, set()).add(key)

    def state(self) -> dict:
        return {"masked": {g: sorted(k) for g, k in self.masked.items()}}


class CachePolicy(ClusterPolicy):
    """Cluster's rule keyed on persistent object identity (the failure cache).

    persist : keep the cache across heaps (the paper notes the cache policy
        can, since it does not use relative position). Off by default so that
        trials stay independent for the statistics.
    """

    name = "cache"

    def __init__(self, persist: bool = False):
        super().__init__()
        self.persist = persist

    def reset(self) -> None:
        if not self.persist:
            self.masked = {}

    def _key(self, segment: int, view: StepView) -> int:
        return view.identities.get(segment, -1 - segment)

    def _segments_of(self, keys: set[int], view: StepView) -> list[int]:
        return [s for s, ident in view.identities.items() if ident in keys]

    def params(self) -> dict:
        return {"persist": self.persist}
