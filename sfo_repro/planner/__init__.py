"""The grasp planner: a Dex-Net 4.0 stand-in that sees only the observation.

Public entry point: :func:`plan_grasps` (implemented in
:mod:`sfo_repro.planner.core`).
"""
