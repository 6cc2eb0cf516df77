"""The five picking policies of the paper (section V).

========  =======================================================  ==================
name      rule                                                     memory
========  =======================================================  ==================
markov    best predicted grasp over all grippers                   none
cluster   mask a whole object from the gripper that failed on it   object ids per gripper
cache     cluster's rule on persistent identities (failure cache)  identities per gripper
circle    mask a disc of radius r around the failed grasp point    discs per gripper
swap      retry near the failure with another gripper; then discs  discs + pending swap
learned   Markov on predicted probabilities corrected from rewards  look-alike attempts + a network
========  =======================================================  ==================

The first five are the paper's; ``learned`` is this package's answer to the
paper's future work (Sec. VIII), :mod:`sfo_repro.policies.learned`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sfo_repro.errors import UserInputError
from sfo_repro.policies.base import Policy, StepView, best_grasp
from sfo_repro.policies.circle import DEFAULT_RADIUS, CirclePolicy, SwapPolicy
from sfo_repro.policies.cluster import CachePolicy, ClusterPolicy
from sfo_repro.policies.learned import LearnedPolicy, LearnedSettings, resolve_model
from sfo_repro.policies.markov import MarkovPolicy

POLICIES = {"markov": MarkovPolicy, "cluster": ClusterPolicy, "cache": CachePolicy, "circle": CirclePolicy, "swap": SwapPolicy,
            "learned": LearnedPolicy}
#: The policies of the paper's simulation (Table II); cache is physical-only there.
SIM_POLICIES = ("markov", "cluster", "circle", "swap")
#: The paper's policies, in its order.
PAPER_POLICIES = ("markov", "cluster", "cache", "circle", "swap")
#: Every registered policy, in the registry's order (the paper's, then this package's own).
ALL_POLICIES = tuple(POLICIES)


@dataclass(frozen=True)
class PolicySettings:
    """The policies' constants that the paper leaves open, beyond the disc
    radius r and swap's floor r' (fields of the run description themselves).

    near_radius : swap's "near the failure point", metres: the disc the next
        gripper must grasp in; ``None`` = 2 r (environment.md, "Policies").
    learned : the learned policy's settings
        (:class:`~sfo_repro.policies.learned.LearnedSettings`); ``None`` in a
        run without that policy, and then left out of the run description, so
        the paper's runs keep their digests. A run that includes ``learned``
        gets its settings by :meth:`~sfo_repro.run.spec.RunConfig.for_policies`
        (the defaults: both memories, shipped weights), and its description
        then names the weights' digest.
    """

    near_radius: float | None = None
    learned: LearnedSettings | None = field(default=None, metadata={"settings": LearnedSettings})

    def __post_init__(self):
        if self.near_radius is not None and not self.near_radius > 0:
            raise UserInputError(f"near_radius must be None or > 0 metres, got {self.near_radius!r}")


def make_policy(name: str, *, radius: float = DEFAULT_RADIUS, min_radius: float | None = None,
                near_radius: float | None = None, matcher=None, persist: bool = False,
                learned: LearnedSettings | None = None, env: str | None = None) -> Policy:
    """A fresh policy by name; ``radius``/``min_radius`` apply to circle and
    swap, ``near_radius`` to swap, ``matcher`` (the perception's embedding
    matcher, or None) and ``persist`` to cache, ``learned`` (its settings)
    and ``env`` (whose weights it loads) to learned."""
    if name not in POLICIES:
        raise UserInputError(f"unknown policy {name!r} (choose from {', '.join(POLICIES)})")
    if name == "learned":
        if learned is None or env is None:
            raise UserInputError("the learned policy needs its settings and environment: build the run "
                                 "description with RunConfig.for_policies([..., 'learned'])")
        return LearnedPolicy(learned, resolve_model(learned, env))
    if name == "circle":
        return CirclePolicy(radius)
    if name == "swap":
        return SwapPolicy(radius, min_radius, near_radius)
    if name == "cache":
        return CachePolicy(persist=persist, matcher=matcher)
    return POLICIES[name]()


__all__ = ["ALL_POLICIES", "DEFAULT_RADIUS", "PAPER_POLICIES", "POLICIES", "LearnedPolicy", "LearnedSettings", "SIM_POLICIES", "Policy", "PolicySettings", "StepView", "best_grasp", "make_policy",
           "MarkovPolicy", "ClusterPolicy", "CachePolicy", "CirclePolicy", "SwapPolicy"]
