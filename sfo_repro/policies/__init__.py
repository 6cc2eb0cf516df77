"""The five picking policies of the paper (section V).

========  =======================================================  ==================
name      rule                                                     memory
========  =======================================================  ==================
markov    best predicted grasp over all grippers                   none
cluster   mask a whole object from the gripper that failed on it   object ids per gripper
cache     cluster's rule on persistent identities (failure cache)  identities per gripper
circle    mask a disc of radius r around the failed grasp point    discs per gripper
swap      retry near the failure with another gripper; then discs  discs + pending swap
========  =======================================================  ==================
"""

from __future__ import annotations

from dataclasses import dataclass

from sfo_repro.errors import UserInputError
from sfo_repro.policies.base import Policy, StepView, best_grasp
from sfo_repro.policies.circle import DEFAULT_RADIUS, CirclePolicy, SwapPolicy
from sfo_repro.policies.cluster import CachePolicy, ClusterPolicy
from sfo_repro.policies.markov import MarkovPolicy

POLICIES = {"markov": MarkovPolicy, "cluster": ClusterPolicy, "cache": CachePolicy, "circle": CirclePolicy, "swap": SwapPolicy}
#: The policies of the paper's simulation (Table II); cache is physical-only there.
SIM_POLICIES = ("markov", "cluster", "circle", "swap")
#: Every registered policy, in the paper's order (the registry's).
ALL_POLICIES = tuple(POLICIES)


@dataclass(frozen=True)
class PolicySettings:
    """The policies' constants that the paper leaves open, beyond the disc
    radius r and swap's floor r' (fields of the run description themselves).

    near_radius : swap's "near the failure point", metres: the disc the next
        gripper must grasp in; ``None`` = 2 r (environment.md, "Policies").
    """

    near_radius: float | None = None

    def __post_init__(self):
        if self.near_radius is not None and not self.near_radius > 0:
            raise UserInputError(f"near_radius must be None or > 0 metres, got {self.near_radius!r}")


def make_policy(name: str, *, radius: float = DEFAULT_RADIUS, min_radius: float | None = None,
                near_radius: float | None = None, matcher=None, persist: bool = False) -> Policy:
    """A fresh policy by name; ``radius``/``min_radius`` apply to circle and
    swap, ``near_radius`` to swap, ``matcher`` (the perception's embedding
    matcher, or None) and ``persist`` to cache."""
    if name not in POLICIES:
        raise UserInputError(f"unknown policy {name!r} (choose from {', '.join(POLICIES)})")
    if name == "circle":
        return CirclePolicy(radius)
    if name == "swap":
        return SwapPolicy(radius, min_radius, near_radius)
    if name == "cache":
        return CachePolicy(persist=persist, matcher=matcher)
    return POLICIES[name]()


__all__ = ["ALL_POLICIES", "DEFAULT_RADIUS", "POLICIES", "SIM_POLICIES", "Policy", "PolicySettings", "StepView", "best_grasp", "make_policy",
           "MarkovPolicy", "ClusterPolicy", "CachePolicy", "CirclePolicy", "SwapPolicy"]
