"""Compile the planner's kernels once, before any trial needs them.

The planner's inner loops are numba kernels (:mod:`sfo_repro.jit`) whose
machine code is cached on disk; on a fresh clone nothing is cached, and
every worker process of a run would compile all of them at once (about a
second of CPU per kernel and type signature, 39 of them). :func:`compile_kernels`
plans on a small synthetic heap with every gripper kind the environments use
(and once with the optional antipodal jaw sampler, whose kernel is its own),
which calls every kernel of :mod:`~sfo_repro.planner.cem`,
:mod:`~sfo_repro.planner.suction`, :mod:`~sfo_repro.planner.jaw` and
:func:`sfo_repro.jit.pairwise_sum` with the types a trial calls them with,
under one file lock: the first process compiles and writes the cache, the
others wait, then load it. Each worker of a run calls it as it starts
(:func:`sfo_repro.run.parallel._worker_init`), so a cold run compiles once.

The synthetic heap never enters a result: planning is a pure function of the
image, and the warm-up's candidates are thrown away.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sfo_repro.grippers import ParallelJaw, SuctionGripper
from sfo_repro.paths import cache_dir, file_lock
from sfo_repro.planner.core import plan
from sfo_repro.planner.scene import prepare
from sfo_repro.planner.settings import PlannerSettings
from sfo_repro.records import CameraIntrinsics, Observation

__all__ = ["compile_kernels", "kernel_dispatchers", "synthetic_observation"]

#: Boxes of the synthetic heap: (centre x, centre y, half x, half y, top height), metres.
_BOXES = ((-0.06, -0.03, 0.03, 0.02, 0.04), (0.05, 0.02, 0.015, 0.04, 0.06),
          (0.0, 0.07, 0.025, 0.025, 0.03), (0.07, -0.07, 0.02, 0.012, 0.025))


def synthetic_observation(settings: PlannerSettings = PlannerSettings(), width: int = 160,
                          height: int = 120, camera_height: float = 0.5, fov_y_deg: float = 50.0) -> Observation:
    """A depth image of four boxes on the bin floor, seen from straight above
    as the simulator's camera sees a heap (float32 depth, int32 segments)."""
    f = (height / 2) / np.tan(np.radians(fov_y_deg) / 2)
    intr = CameraIntrinsics(width=width, height=height, fx=f, fy=f, cx=width / 2.0, cy=height / 2.0 - 1.0)
    pose = np.diag([1.0, -1.0, -1.0, 1.0])
    pose[2, 3] = settings.floor_z + camera_height
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float64)
    depth = np.full((height, width), camera_height)
    seg = np.full((height, width), -1, np.int32)
    for i, (x, y, hx, hy, top) in enumerate(_BOXES):
        d = camera_height - top
        wx, wy = (cols - intr.cx) * d / f, -(rows - intr.cy) * d / f
        inside = (np.abs(wx - x) <= hx) & (np.abs(wy - y) <= hy) & (d < depth)
        depth[inside] = d
        seg[inside] = i
    return Observation(depth=depth.astype(np.float32), intrinsics=intr, camera_pose=pose, segmentation=seg)


def kernel_dispatchers() -> list:
    """Every compiled kernel a trial's planning calls."""
    import numba.core.registry

    from sfo_repro import jit
    from sfo_repro.planner import cem, jaw, suction

    return [v for mod in (jit, cem, suction, jaw) for v in vars(mod).values()
            if isinstance(v, numba.core.registry.CPUDispatcher)]


def _misses() -> int:
    return sum(sum(d.stats.cache_misses.values()) for d in kernel_dispatchers())


def compile_kernels() -> int:
    """Load or compile every planner kernel, one process at a time; returns
    how many kernel signatures this call compiled (0 when all were cached,
    or compiled earlier in this process)."""
    before = _misses()
    with file_lock(cache_dir() / "locks" / "numba-kernels.lock"):
        settings = PlannerSettings()
        obs = synthetic_observation(settings)
        scene = prepare(obs, settings)
        grippers = (SuctionGripper("suction"), ParallelJaw("jaw_a", max_opening=0.05, friction=0.5),
                    ParallelJaw("jaw_b", max_opening=0.08, friction=0.8, finger_width=0.015))
        masks = {"jaw_b": obs.segmentation == 0}
        plan(scene, grippers, None, masks=masks, segments=obs.segmentation)
        plan(scene, grippers, None)
        # the jaw sampler of the option planner.jaw.sampler (not the default) has a kernel of its own
        antipodal = dataclasses.replace(settings, jaw=dataclasses.replace(settings.jaw, sampler="antipodal_depth"))
        plan(prepare(obs, antipodal), grippers[1:], None, segments=obs.segmentation)
    return _misses() - before
