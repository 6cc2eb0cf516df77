"""What judging grasps on the objects' own meshes changes (``sfo-repro geometry-check``).

The world's outcome rays hit the convex parts pybullet collides
(:attr:`~sfo_repro.sim.settings.OutcomeSettings.geometry` ``"parts"``,
SIM_VERSION 5) or the object's own mesh (``"mesh"``). This study takes the
grasps a world of parts would execute and judges each both ways in the same
state, so the share of verdicts that change is measured on identical grasps:

* Markov (oracle perception, the default planner) visits the heap states of
  ``n_heaps`` heaps of ``env`` under root ``seed``, in a parts world;
* at each new state the planner's ``top`` best candidates per gripper are
  executed ``draws`` times each with the world's execution noise
  (:meth:`Simulator.perturb`, generator ``geometry/<state>/<gripper>`` of the
  trial), and every executed grasp is judged by
  :func:`~sfo_repro.sim.outcome.evaluate` on the parts and, through
  :class:`~sfo_repro.sim.world.MeshRays` attached to the same world, on the
  meshes. Nothing is changed in the world.

The camera sees the parts here (the grasps are the parts world's); a mesh
world would plan on the mesh's image too, which this study does not measure.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field


@dataclass
class GeometryCheck:
    """Verdicts of identical executed grasps on the parts and on the meshes.

    n : executed grasps judged, per gripper kind.
    changed : of those, how many changed success (True <-> False).
    modes : ``Counter`` of (parts label, mesh label) pairs whose labels differ
        (``"success"`` or the failure label), all kinds.
    """

    env: str
    seed: int
    heaps: int
    n: Counter = field(default_factory=Counter)
    changed: Counter = field(default_factory=Counter)
    success_parts: Counter = field(default_factory=Counter)
    success_mesh: Counter = field(default_factory=Counter)
    modes: Counter = field(default_factory=Counter)

    def share(self, kind: str | None = None) -> float:
        """Share of executed grasps whose success changed (all kinds when ``kind`` is None)."""
        n = sum(self.n.values()) if kind is None else self.n[kind]
        c = sum(self.changed.values()) if kind is None else self.changed[kind]
        return c / n if n else float("nan")

    def lines(self) -> list[str]:
        out = [f"{self.env}, {self.heaps} heaps of seed {self.seed}: executed grasps judged on the parts and on the meshes"]
        for kind in sorted(self.n):
            out.append(f"  {kind:8s} n={self.n[kind]:5d}  success parts {self.success_parts[kind] / self.n[kind]:.3f}"
                       f"  mesh {self.success_mesh[kind] / self.n[kind]:.3f}  changed {self.changed[kind]:4d}"
                       f" ({self.share(kind):.1%})")
        out.append(f"  all      n={sum(self.n.values()):5d}  changed {sum(self.changed.values())} ({self.share():.1%})")
        for (a, b), k in self.modes.most_common(8):
            out.append(f"    {a} -> {b}: {k}")
        return out


class _MeshScene:
    """The parts world as the outcome model reads it, with rays on the meshes."""

    def __init__(self, sim, rays):
        self._sim, self._rays = sim, rays

    def cast_rays(self, starts, ends, slot=None):
        return self._rays.cast(starts, ends, slot)

    def __getattr__(self, name):
        return getattr(self._sim, name)


def _label(outcome) -> str:
    return "success" if outcome.success else str(outcome.failure_mode)


def verdict_changes(env: str, n_heaps: int, *, seed: int = 0, top: int = 5, draws: int = 4,
                    progress: bool = True) -> GeometryCheck:
    """Judge the executed grasps of ``n_heaps`` heaps both ways (see the module docstring)."""
    from sfo_repro.progress import tqdm

    from sfo_repro.agent import Agent, run_episode
    from sfo_repro.episode import Episode
    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.perception import make_perception
    from sfo_repro.planner import plan
    from sfo_repro.policies import make_policy
    from sfo_repro.rng import trial_rng
    from sfo_repro.run import RunConfig, make_heap
    from sfo_repro.sim import Simulator
    from sfo_repro.sim.outcome import evaluate
    from sfo_repro.sim.world import MeshRays

    cfg = RunConfig(env=env, seed=seed)
    spec = cfg.spec
    objects = load_object_set(spec.object_set, progress=progress)
    check = GeometryCheck(env=env, seed=seed, heaps=n_heaps)
    with Simulator(cfg.sim) as sim:
        rays = MeshRays(sim)
        mesh_scene = _MeshScene(sim, rays)
        for trial in tqdm(range(n_heaps), desc=f"geometry check, {env}", unit="heap", disable=not progress):
            heap = make_heap(sim, cfg, trial, objects)
            seen = {"scene": None, "state": 0}

            def judge(episode, agent, grasp, trial=trial, seen=seen):
                view = episode.view
                if view.scene is seen["scene"]:
                    return
                seen["scene"] = view.scene
                state = seen["state"]
                seen["state"] += 1
                pool = plan(view.scene, spec.grippers, None, segments=view.segments, limit=top)
                for gi, g in enumerate(spec.grippers):
                    rng = trial_rng(seed, trial, f"geometry/{state}/{gi}")
                    for c in pool[g.name]:
                        for _ in range(draws):
                            executed = sim.perturb(c, rng)
                            a, b = evaluate(sim, executed, g), evaluate(mesh_scene, executed, g)
                            check.n[g.kind] += 1
                            check.success_parts[g.kind] += bool(a.success)
                            check.success_mesh[g.kind] += bool(b.success)
                            if bool(a.success) != bool(b.success):
                                check.changed[g.kind] += 1
                            if _label(a) != _label(b):
                                check.modes[(_label(a), _label(b))] += 1

            episode = Episode(sim, spec, objects.objects, perception=make_perception("oracle"), planner=cfg.planner,
                              max_failures=cfg.max_failures)
            run_episode(episode, Agent(make_policy("markov"), spec.grippers), heap, seed=seed, trial=trial,
                        on_act=judge)
        rays.close()
    return check
