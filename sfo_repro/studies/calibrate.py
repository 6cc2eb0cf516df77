"""Refit the planner's probability scale: label grasps on ``plain`` heaps in
the simulator and write ``calibration.json`` (see
:mod:`sfo_repro.planner.calibration` for the model and the protocol)::

    .venv/bin/python -m sfo_repro.planner.calibrate --heaps 30
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sfo_repro.planner.calibration import CALIBRATION_ENV, CALIBRATION_FILE, CALIBRATION_SEED, fit_calibration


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

    from sfo_repro.perception import make_perception
    from sfo_repro.planner.core import plan
    from sfo_repro.planner.scene import prepare
    from sfo_repro.planner.settings import PlannerSettings
    from sfo_repro.policies import make_policy
    from sfo_repro.rng import trial_rng
    from sfo_repro.runner import RunConfig, _state, make_heap
    from sfo_repro.sim.outcome import evaluate

    base = PlannerSettings() if settings is None else settings
    base = dataclasses.replace(base, ranking="analytic")
    cfg = RunConfig(env=env_name, seed=seed)
    env = cfg.spec
    state = _state()
    objects = state.objects(env.object_set)
    sim = state.simulator()
    out: dict[str, tuple[list, list]] = {}
    for trial in range(n_heaps):
        heap = make_heap(sim, cfg, trial, objects)
        sim.load(heap, objects.objects)
        policy = make_policy("markov")
        perception = make_perception("oracle")
        exec_rng = trial_rng(seed, trial, "exec")
        n_state, streak, attempt = 0, 0, 0
        scene = None
        while sim.remaining and streak < cfg.max_failures:
            attempt += 1
            if scene is None:
                obs = sim.observe()
                scene = prepare(obs, base)
                view = perception.view(obs, heap.object_ids, env.gripper_names, scene=scene)
                candidates = plan(scene, env.grippers, trial_rng(seed, trial, f"plan/{attempt}"),
                                  segments=view.segments)
                noise = trial_rng(seed, trial, f"calibration/{n_state}")
                n_state += 1
                for g in env.grippers:
                    qs, ys = out.setdefault(g.kind, ([], []))
                    for c in candidates[g.name]:
                        for _ in range(draws):
                            qs.append(c.quality)
                            ys.append(bool(evaluate(sim, sim.perturb(c, noise), g).success))
            grasp = policy.choose(candidates, env.gripper_names, trial_rng(seed, trial, f"plan/{attempt}"))
            if grasp is None:
                break
            outcome = sim.execute(grasp, env.gripper(grasp.gripper), exec_rng)
            if outcome.success:
                scene, streak = None, 0
            else:
                streak += 1
    return {k: (np.asarray(q, np.float64), np.asarray(y, bool)) for k, (q, y) in out.items()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="Refit the planner's per-gripper success-probability map on plain heaps.")
    ap.add_argument("--heaps", type=int, default=30, help="calibration heaps (trials 0..N-1 of the calibration seed)")
    ap.add_argument("--draws", type=int, default=4, help="noisy executions per candidate")
    ap.add_argument("--seed", type=int, default=CALIBRATION_SEED)
    ap.add_argument("--out", default=str(CALIBRATION_FILE))
    args = ap.parse_args(argv)
    labels = label_grasps(args.heaps, seed=args.seed, draws=args.draws)
    from sfo_repro import SIM_VERSION

    record = fit_calibration(labels, {"env": CALIBRATION_ENV, "seed": args.seed, "heaps": args.heaps,
                                      "draws": args.draws, "sim_version": SIM_VERSION,
                                      "model": "platt: p = 1 / (1 + exp(-(a + b q)))"})
    Path(args.out).write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    print(json.dumps({k: {kk: v[kk] for kk in ("a", "b", "n", "success_rate")} for k, v in record["maps"].items()}))


if __name__ == "__main__":
    main()
