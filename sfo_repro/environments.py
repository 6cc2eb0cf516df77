"""The paper's simulated environments, as data.

An environment says which object set a heap is drawn from, which grippers the
robot has, how the heap's objects are coded with sequential failures, and how
time per attempt is counted. The coding itself (what is hidden from the
planner) lives in :mod:`sfo_repro.sim.coding`.

==========  ==========  ==============================  =======================================
name        object set  grippers                        coding
==========  ==========  ==============================  =======================================
type        sfo         suction_a, suction_b (same)     each object ungraspable by one gripper,
                                                        6 per gripper
placement   sfo         suction_a, suction_b (same)     30 % of faces (one adjacent patch) give
                                                        reward 0, per gripper
both        sfo         suction_a, suction_b (same)     6 as ``type`` (3 per gripper) + 6 as
                                                        ``placement``
egad        egad        jaw_a, jaw_b (different)        none
physical    sfo (fixed  suction, jaw                    6 porous (suction fails) + 6 placement;
            12, chosen                                  T_pick = 12 s per attempt; the robot's
            by rule)                                    world: a failed grasp moves what it
                                                        touches (``SimSettings.robot.robot_envs``)
plain       sfo         suction, jaw                    none (base reliability)
==========  ==========  ==============================  =======================================
"""

from __future__ import annotations

from dataclasses import dataclass

from sfo_repro.errors import UserInputError
from sfo_repro.grippers import Gripper, ParallelJaw, SuctionGripper

#: Objects per heap (the paper's physical and simulated heaps).
HEAP_SIZE = 12


@dataclass(frozen=True)
class EnvSpec:
    """One environment.

    name : registry key.
    object_set : ``"sfo"`` or ``"egad"``.
    grippers : the robot's grippers, in a fixed order (ties in predicted
        quality go to the earlier one).
    coding : ``"type"``, ``"placement"``, ``"both"``, ``"physical"`` or ``"none"``.
    t_pick : seconds per attempt when fixed (the physical protocol's
        T_pick = 12 s); ``None`` means the simulator's timing model.
    fixed_objects : the physical emulation uses one fixed set of 12 objects
        for every heap; ``False`` draws 12 at random per heap.
    """

    name: str
    object_set: str
    grippers: tuple[Gripper, ...]
    coding: str
    t_pick: float | None = None
    fixed_objects: bool = False
    description: str = ""

    def gripper(self, name: str) -> Gripper:
        for g in self.grippers:
            if g.name == name:
                return g
        raise KeyError(name)

    @property
    def gripper_names(self) -> tuple[str, ...]:
        return tuple(g.name for g in self.grippers)


_TWO_SUCTION = (SuctionGripper("suction_a"), SuctionGripper("suction_b"))
# EGAD: "two different parallel jaw grippers" -- the paper gives no dimensions.
# jaw_a is Dex-Net's configuration (0.05 m opening, friction 0.5); jaw_b a wider,
# grippier jaw so that the two differ in what they can hold.
_TWO_JAWS = (
    ParallelJaw("jaw_a", max_opening=0.05, friction=0.5),
    ParallelJaw("jaw_b", max_opening=0.08, friction=0.8, finger_width=0.015),
)
_SUCTION_AND_JAW = (SuctionGripper("suction"), ParallelJaw("jaw"))

ENVIRONMENTS: dict[str, EnvSpec] = {
    e.name: e
    for e in (
        EnvSpec("type", "sfo", _TWO_SUCTION, "type", description="SFO objects: gripper type failures only"),
        EnvSpec("placement", "sfo", _TWO_SUCTION, "placement", description="SFO objects: gripper placement failures only"),
        EnvSpec("both", "sfo", _TWO_SUCTION, "both", description="SFO objects: both failure types"),
        EnvSpec("egad", "egad", _TWO_JAWS, "none", description="EGAD-method adversarial objects (CPPN genomes)"),
        EnvSpec("egad_prisms", "egad_prisms", _TWO_JAWS, "none", description="the earlier EGAD-style prism unions (sensitivity)"),
        EnvSpec(
            "physical", "sfo", _SUCTION_AND_JAW, "physical", t_pick=12.0, fixed_objects=True,
            description="emulation of the paper's physical 12-SFO set, chosen by its rule (not the paper's data)",
        ),
        EnvSpec("plain", "sfo", _SUCTION_AND_JAW, "none", description="uncoded SFO objects (base reliability)"),
    )
}

#: The four environments of Table II, in the paper's order.
TABLE_II_ENVS = ("type", "placement", "both", "egad")


def get_env(name: str) -> EnvSpec:
    """Look up an environment; unknown names raise :class:`UserInputError`."""
    try:
        return ENVIRONMENTS[name]
    except KeyError:
        raise UserInputError(f"unknown environment {name!r} (choose from {', '.join(ENVIRONMENTS)})") from None
