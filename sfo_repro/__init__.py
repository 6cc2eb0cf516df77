"""sfo_repro: a reproduction of Sanders et al., "Non-Markov Policies to Reduce
Sequential Failures in Robot Bin Picking" (IEEE CASE 2020).

Layout (one concept per module):

- ``sfo_repro.objects``   -- the object sets (``sfo``, ``egad``), generated, cached, hashed
- ``sfo_repro.sim``       -- the pybullet world: bin, heap, depth camera, grasp outcomes
- ``sfo_repro.planner``   -- the Dex-Net 4.0 stand-in: grasp candidates from depth alone
- ``sfo_repro.policies``  -- markov, cluster, cache, circle, swap
- ``sfo_repro.episode``   -- one heap picked by one policy: reset -> view, step -> feedback
- ``sfo_repro.run``       -- the run description, trials, seeds, run folders, parallel and resumable runs
- ``sfo_repro.studies``   -- what runs the simulator to make a shipped input (calibration, set selection, training)
- ``sfo_repro.variants``  -- modelling variants (``--set PATH=VALUE``, named variants)
- ``sfo_repro.metrics``   -- SFR, MSL, MPPH, POSP on attempt logs (simulated or physical)
- ``sfo_repro.stats``     -- bootstrap intervals, permutation tests, power
"""

__version__ = "0.1.0"

#: Version of the simulator's *code*. Bump it whenever a code change can alter
#: any simulated number: cached runs made under another version are not reused.
#: (Settings need no bump: every setting is part of the run description's digest.)
#: 5 (2026-12-17): deterministic planner on one probability scale, fair gripper
#: ties, robot depth noise and contact, the rule-chosen physical set, CPPN EGAD objects.
SIM_VERSION = "5"
