"""Refit the planner's probability scale: label grasps on ``plain`` heaps in
the simulator and write ``calibration.json`` (see
:mod:`sfo_repro.planner.calibration` for the model and the protocol)::

    sfo-repro calibrate-planner --heaps 30 --out sfo_repro/planner/calibration.json --force
"""

from __future__ import annotations

import numpy as np

from sfo_repro.planner.calibration import CALIBRATION_ENV, CALIBRATION_SEED, fit_calibration


def label_grasps(n_heaps: int, *, seed: int = CALIBRATION_SEED, draws: int = 4, env_name: str = CALIBRATION_ENV,
                 settings=None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Labelled grasps per gripper kind: ``kind -> (quality (n,), success (n,) bool)``.

    Markov with the analytic ranking runs each heap (trials ``0..n_heaps-1``
    of root ``seed``); at every new heap state each candidate of each gripper
    is executed ``draws`` times (noise from stream ``calibration/<state>``),
    the world unchanged. ``settings`` : the planner's settings (analytic
    ranking is forced).
    """
    import dataclasses

    from sfo_repro.agent import Agent, run_episode
    from sfo_repro.episode import Episode
    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.perception import make_perception
    from sfo_repro.planner.settings import PlannerSettings
    from sfo_repro.policies import make_policy
    from sfo_repro.rng import trial_rng
    from sfo_repro.run import RunConfig, make_heap
    from sfo_repro.sim import Simulator
    from sfo_repro.sim.outcome import evaluate

    base = PlannerSettings() if settings is None else settings
    base = dataclasses.replace(base, ranking="analytic")
    cfg = RunConfig(env=env_name, seed=seed)
    env = cfg.spec
    objects = load_object_set(env.object_set)
    out: dict[str, tuple[list, list]] = {}
    with Simulator() as sim:
        for trial in range(n_heaps):
            heap = make_heap(sim, cfg, trial, objects)
            seen = {"scene": None, "n_state": 0}

            def label(episode, agent, grasp):
                """At every new heap state, before the chosen grasp runs: each
                candidate of each gripper executed ``draws`` times, the world unchanged."""
                if episode.scene is seen["scene"]:
                    return
                seen["scene"] = episode.scene
                noise = trial_rng(seed, trial, f"calibration/{seen['n_state']}")
                seen["n_state"] += 1
                for g in env.grippers:
                    qs, ys = out.setdefault(g.kind, ([], []))
                    for c in agent.candidates[g.name]:
                        for _ in range(draws):
                            qs.append(c.quality)
                            ys.append(bool(evaluate(sim, sim.perturb(c, noise), g).success))

            episode = Episode(sim, env, objects.objects, perception=make_perception("oracle"), planner=base,
                              max_failures=cfg.max_failures)
            run_episode(episode, Agent(make_policy("markov"), env.grippers), heap, seed=seed, trial=trial,
                        on_act=label)
    return {k: (np.asarray(q, np.float64), np.asarray(y, bool)) for k, (q, y) in out.items()}


def refit(n_heaps: int, *, seed: int = CALIBRATION_SEED, draws: int = 4) -> dict:
    """The calibration record :func:`label_grasps` and
    :func:`~sfo_repro.planner.calibration.fit_calibration` make (the content
    of ``calibration.json``)."""
    from sfo_repro import SIM_VERSION

    labels = label_grasps(n_heaps, seed=seed, draws=draws)
    return fit_calibration(labels, {"env": CALIBRATION_ENV, "seed": seed, "heaps": n_heaps, "draws": draws,
                                    "sim_version": SIM_VERSION, "model": "platt: p = 1 / (1 + exp(-(a + b q)))"})
