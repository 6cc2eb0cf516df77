"""sfo_repro: a reproduction of Sanders et al., "Non-Markov Policies to Reduce
Sequential Failures in Robot Bin Picking" (IEEE CASE 2020).

Layout (one concept per module):

- ``sfo_repro.objects``   -- the object sets (``sfo``, ``egad``), generated, cached, hashed
- ``sfo_repro.sim``       -- the pybullet world: bin, heap, depth camera, grasp outcomes
- ``sfo_repro.planner``   -- the Dex-Net 4.0 stand-in: grasp candidates from depth alone
- ``sfo_repro.policies``  -- markov, cluster, cache, circle, swap
- ``sfo_repro.runner``    -- trials, seeds, parallel and resumable runs
- ``sfo_repro.metrics``   -- SFR, MSL, MPPH, POSP on attempt logs (simulated or physical)
- ``sfo_repro.stats``     -- bootstrap intervals, permutation tests, power
"""

__version__ = "0.1.0"

#: Version of the simulator's behaviour. Bump it whenever a change can alter
#: any simulated number: cached runs made under another version are not reused.
SIM_VERSION = "4"
