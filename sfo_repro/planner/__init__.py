"""The grasp planner: a Dex-Net 4.0 stand-in that sees only the observation.

Public entry point: :func:`plan_grasps` (implemented in
:mod:`sfo_repro.planner.core`); :func:`prepare` + :func:`plan` split the
per-observation work from the per-mask work.
"""

from sfo_repro.planner.cem import CemSettings
from sfo_repro.planner.core import PlannerScene, PlannerSettings, SegmentStats, plan, plan_grasps, prepare
from sfo_repro.planner.jaw import JawSettings
from sfo_repro.planner.suction import SuctionSettings

__all__ = [
    "CemSettings", "JawSettings", "PlannerScene", "PlannerSettings", "SegmentStats", "SuctionSettings",
    "plan", "plan_grasps", "prepare",
]
