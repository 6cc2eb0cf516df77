"""Gripper descriptions (pure data; the simulator and the planner both read them).

The paper's simulation used two *identical suction* grippers for the SFO
environments (the coded failures make them differ) and two *different
parallel jaws* for EGAD; the physical robot had one 20 mm suction cup and one
parallel jaw. All of these are instances of the two classes below.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SuctionGripper:
    """A vacuum suction cup.

    cup_diameter : metres (paper, physical robot: 20 mm).
    vacuum_force : N, the pull of the cup at a perfect seal.
    seal_tolerance : fraction; the contact ring, projected on the surface along
        the approach axis, may stretch by at most this much (Dex-Net 3.0's
        "within about 10 % of its rest shape").
    torque_limit : N m, the largest gravity torque about the contact the seal
        resists before it peels ("broken seal").
    ring_points : points on the cup's contact ring, the perimeter of Dex-Net
        3.0's spring model (16 = 3.9 mm spacing on a 20 mm cup). Read by the
        simulator's ring rays and the planner's observed ring alike.
    cone_height_ratio : apex height of the model's cone springs above the
        contact, as a fraction of ``cup_diameter`` (1.0). With it a cup
        tolerates a ~14 deg tilt of the surface against the approach and a
        sphere of radius above ~2 cm at 10 % (see
        :func:`sfo_repro.contact.suction_stretch`).
    """

    name: str
    cup_diameter: float = 0.020
    vacuum_force: float = 15.0
    seal_tolerance: float = 0.10
    torque_limit: float = 0.06
    kind: str = "suction"
    ring_points: int = 16
    cone_height_ratio: float = 1.0


@dataclass(frozen=True)
class ParallelJaw:
    """A parallel-jaw gripper.

    max_opening : metres (Dex-Net's configuration: 0.05 m).
    finger_width : metres, finger size along the jaw axis' normal.
    finger_depth : metres, how far below the grasp point a finger may reach.
    friction : Coulomb coefficient of the finger pads.
    finger_thickness : metres, finger size along the closing axis (6 mm).
        The simulator's finger rays and the planner's finger strips both
        cover ``finger_thickness`` x ``finger_width`` outside the opening.
    pre_open_gap : metres; the jaw pre-opens to the grasp's planned width plus
        this on each side, capped at ``max_opening`` (4 mm: about one pixel
        of the 160 x 120 camera at the heap, plus execution noise).
    """

    name: str
    max_opening: float = 0.05
    finger_width: float = 0.010
    finger_depth: float = 0.030
    friction: float = 0.5
    kind: str = "jaw"
    finger_thickness: float = 0.006
    pre_open_gap: float = 0.004


Gripper = SuctionGripper | ParallelJaw
