"""How good the best of a planner's candidate list is on fresh heaps (``sfo-repro ceiling``).

A ranking can only pick from the list it is given: if no candidate of a heap
succeeds, no ranking (analytic, learned or perfect) will. This study measures
that ceiling of the candidate *set*, apart from the ranking:

* for each of ``n_heaps`` heaps of ``env`` under root ``seed`` (trials ``0 ..
  n_heaps - 1``), the first state (the heap as generated, oracle perception,
  the segments Markov would plan with) is planned once with ``limit``
  candidates per gripper (the run's planner settings, e.g. ``--set
  planner.jaw.sampler=antipodal_depth``);
* every candidate is executed ``draws`` times with the world's execution
  noise without changing the world
  (:func:`~sfo_repro.studies.gqcnn_labels.world_successes`, generator
  ``ceiling/<gripper index>`` of the trial: :func:`sfo_repro.rng.trial_rng`,
  one root seed and the heap index through a SeedSequence);
* per gripper (:meth:`Ceiling.summary`): the mean list length, the share of
  heaps with no candidate, the planner's top-1 success (the list's first), the
  best-in-hindsight candidate's success (the ceiling), and the share of heaps
  whose best candidate reaches 0.5 and 0.9. A heap without a candidate counts
  0 in the success columns (that gripper cannot pick there).

:func:`sfo_repro.studies.train_gqcnn.top_choice` reports a best-in-hindsight
figure too, but over the network's pool of 30 analytic candidates in every
heap state Markov visits, on the training record's 4 draws; this study takes
fresh heaps only, any planner settings and list length, and counts the heaps
a gripper has no candidate for.

Default seed :data:`CEILING_SEED`, which no evaluation uses (they use 0, 1,
3, 5, 7, 21; the calibration 7 340 033, the physical selection 1515, the
network's labels 5 242 883 and 5 242 889).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Root seed of the ceiling study's heaps (no evaluation or other study uses it).
CEILING_SEED = 5_242_897


@dataclass
class Ceiling:
    """Per gripper, per heap: the success rate of each candidate of the list,
    in the planner's order (``rates[gripper][heap]``, (n,) float, empty when
    the gripper had no candidate)."""

    env: str
    seed: int
    heaps: int
    draws: int
    limit: int
    variant: str | None = None
    rates: dict[str, list[np.ndarray]] = field(default_factory=dict)
    #: wall seconds of the planning calls of heaps 1 .. n - 1 (heap 0's may compile kernels)
    plan_seconds: float = 0.0

    def summary(self, gripper: str) -> dict:
        """``length`` (mean list length), ``empty`` (share of heaps without a
        candidate), ``top1`` and ``best`` (mean over heaps of the first and of
        the best candidate's success, 0 for an empty list), ``best_ge_0.5`` and
        ``best_ge_0.9`` (share of heaps whose best candidate reaches that)."""
        lists = self.rates[gripper]
        n = len(lists)
        best = np.array([r.max() if r.size else 0.0 for r in lists])
        top1 = np.array([r[0] if r.size else 0.0 for r in lists])
        return {"heaps": n, "length": float(np.mean([r.size for r in lists])),
                "empty": float(np.mean([r.size == 0 for r in lists])),
                "top1": float(top1.mean()), "best": float(best.mean()),
                "best_ge_0.5": float(np.mean(best >= 0.5)), "best_ge_0.9": float(np.mean(best >= 0.9))}

    def lines(self) -> list[str]:
        label = f", variant {self.variant}" if self.variant else ""
        out = [f"{self.env}, first state of {self.heaps} heaps of seed {self.seed}{label}: up to {self.limit} "
               f"candidates per gripper, each executed {self.draws} times",
               f"  {'gripper':8s} {'length':>7s} {'empty':>6s} {'top-1':>6s} {'best':>6s} {'best>=.5':>9s} "
               f"{'best>=.9':>9s}"]
        for g in self.rates:
            s = self.summary(g)
            out.append(f"  {g:8s} {s['length']:7.1f} {s['empty']:6.2f} {s['top1']:6.3f} {s['best']:6.3f} "
                       f"{s['best_ge_0.5']:9.2f} {s['best_ge_0.9']:9.2f}")
        if self.heaps > 1:
            out.append(f"  planning: {self.plan_seconds / (self.heaps - 1) * 1000:.1f} ms per heap, wall (all grippers, "
                       f"up to {self.limit} candidates, heaps 1..{self.heaps - 1})")
        return out


def candidate_ceiling(config, n_heaps: int, *, draws: int = 8, limit: int = 50, progress: bool = True) -> Ceiling:
    """Plan the first state of heaps ``0 .. n_heaps - 1`` of ``config`` (a
    :class:`~sfo_repro.run.spec.RunConfig`: environment, root seed, planner and
    world settings) with ``limit`` candidates per gripper and execute each
    candidate ``draws`` times (see the module docstring)."""
    import time

    from sfo_repro.episode import Episode
    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.perception import make_perception
    from sfo_repro.planner import plan
    from sfo_repro.progress import tqdm
    from sfo_repro.rng import trial_rng
    from sfo_repro.run import make_heap
    from sfo_repro.sim import Simulator
    from sfo_repro.studies.gqcnn_labels import world_successes

    if n_heaps < 1 or draws < 1 or limit < 1:
        raise ValueError(f"heaps, draws and limit must be >= 1, got {n_heaps}, {draws}, {limit}")
    spec = config.spec
    objects = load_object_set(spec.object_set, progress=progress)
    out = Ceiling(env=config.env, seed=config.seed, heaps=n_heaps, draws=draws, limit=limit, variant=config.variant,
                  rates={g.name: [] for g in spec.grippers})
    with Simulator(config.sim) as sim:
        episode = Episode(sim, spec, objects.objects, perception=make_perception("oracle"), planner=config.planner,
                          max_failures=config.max_failures)
        for trial in tqdm(range(n_heaps), desc=f"candidate ceiling, {config.env}", unit="heap", disable=not progress):
            view = episode.reset(make_heap(sim, config, trial, objects), config.seed, trial)
            t0 = time.perf_counter()
            lists = plan(view.scene, spec.grippers, None, segments=view.segments, limit=limit)
            if trial > 0:  # the first call compiles whatever kernels are not cached yet
                out.plan_seconds += time.perf_counter() - t0
            for gi, g in enumerate(spec.grippers):
                rng = trial_rng(config.seed, trial, f"ceiling/{gi}")
                out.rates[g.name].append(np.array([world_successes(sim, c, g, rng, draws) / draws
                                                   for c in lists[g.name]], np.float64))
    return out
