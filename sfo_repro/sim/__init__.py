"""The simulated world (pybullet DIRECT): bin, heap, depth camera, grasp
outcomes with the failure taxonomy, and the SFO coding.

pybullet is imported only inside this package.

- :mod:`~sfo_repro.sim.settings` -- :class:`SimSettings`, every constant
- :mod:`~sfo_repro.sim.world`    -- :class:`Simulator` (one client, bin, bodies, execute)
- :mod:`~sfo_repro.sim.heap`     -- :class:`Heap`, :func:`generate_heap`, :func:`choose_objects`
- :mod:`~sfo_repro.sim.camera`   -- intrinsics, camera pose, rendering an Observation
- :mod:`~sfo_repro.sim.outcome`  -- ground-truth grasp outcome and its priority order
- :mod:`~sfo_repro.sim.coding`   -- hidden properties per environment
"""

from sfo_repro.sim.coding import PHYSICAL_OBJECT_IDS, PHYSICAL_POROUS_IDS, code_heap, placement_patch
from sfo_repro.sim.heap import Heap, choose_objects, generate_heap
from sfo_repro.sim.settings import SimSettings
from sfo_repro.sim.world import Simulator

__all__ = [
    "Heap", "PHYSICAL_OBJECT_IDS", "PHYSICAL_POROUS_IDS", "SimSettings", "Simulator",
    "choose_objects", "code_heap", "generate_heap", "placement_patch",
]
