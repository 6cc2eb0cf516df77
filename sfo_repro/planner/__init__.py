"""The grasp planner: a Dex-Net 4.0 stand-in that sees only the observation.

Public entry point: :func:`plan_grasps` (implemented in
:mod:`sfo_repro.planner.core`); :func:`prepare` + :func:`plan` split the
per-observation work from the per-mask work.

Modules, leaves first: :mod:`~sfo_repro.planner.cem` (the cross-entropy
search), :mod:`~sfo_repro.planner.settings` (every constant),
:mod:`~sfo_repro.planner.scene` (:func:`prepare`, segment statistics),
:mod:`~sfo_repro.planner.suction` and :mod:`~sfo_repro.planner.jaw` (the
qualities), :mod:`~sfo_repro.planner.calibration` (the probability scale),
:mod:`~sfo_repro.planner.gqcnn` (the grasp-quality network, not the default),
:mod:`~sfo_repro.planner.core` (:func:`plan`), :mod:`~sfo_repro.planner.warmup`
(compiling the kernels before a run's workers plan), :mod:`~sfo_repro.studies.calibrate`
(refitting the scale in the simulator). No module imports
one later in that list, not even for types.
"""

from sfo_repro.planner.cem import CemSettings
from sfo_repro.planner.core import plan, plan_grasps
from sfo_repro.planner.scene import PlannerScene, SegmentStats, prepare
from sfo_repro.planner.settings import JawSettings, PlannerSettings, SuctionSettings

__all__ = [
    "CemSettings", "JawSettings", "PlannerScene", "PlannerSettings", "SegmentStats", "SuctionSettings",
    "plan", "plan_grasps", "prepare",
]


def planner_data_digest(settings: PlannerSettings) -> str | None:
    """Digest of the data files the planner reads under ``settings`` (a
    shipped calibration, say), or ``None`` when it reads none. It enters every
    run's description (:meth:`sfo_repro.run.spec.RunConfig.describe`), so new
    data gets a fresh cache folder. The calibrated ranking reads the shipped
    calibration (:func:`~sfo_repro.planner.calibration.calibration_digest`);
    the network ranking (not the default) its weights and their record
    (:func:`~sfo_repro.planner.gqcnn.gqcnn_digest`)."""
    if settings.ranking == "calibrated":
        from sfo_repro.planner.calibration import calibration_digest

        return calibration_digest()
    if settings.ranking == "gqcnn":
        from sfo_repro.planner.gqcnn import gqcnn_digest

        return gqcnn_digest()
    return None
