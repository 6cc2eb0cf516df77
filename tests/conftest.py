"""Fixtures shared by the planner tests (session-scoped: each is built once
per test run).

heap : a synthetic heap (tests/scenes.py): boxes, some tilted, and
    cylinders, with depth noise.
box_and_cylinder : the scene test_candidates_are_pinned pins.
simulated : observations of real simulator heaps, for the kernel-vs-reference
    tests.
"""

import numpy as np
import pytest

from scenes import Cylinder, box_on_floor, render


@pytest.fixture(scope="session")
def heap():
    g = np.random.default_rng(5)
    prims = []
    for i in range(10):
        xy = tuple(g.uniform([-0.15, -0.1], [0.15, 0.1]))
        if i % 3 == 0:
            prims.append(Cylinder(xy, g.uniform(0.01, 0.03), g.uniform(0.02, 0.08)))
        else:
            prims.append(box_on_floor(tuple(g.uniform(0.02, 0.07, 3)), xy, yaw=g.uniform(0, np.pi), tilt=g.uniform(0, 0.3)))
    return render(prims, noise=0.0005, rng=g)


@pytest.fixture(scope="session")
def box_and_cylinder():
    """A 5 x 4 x 3 cm box turned 0.4 rad and a 2 cm radius, 5 cm cylinder."""
    return render([box_on_floor((0.05, 0.04, 0.03), xy=(0.03, -0.02), yaw=0.4), Cylinder((-0.06, 0.04), 0.02, 0.05)])


@pytest.fixture(scope="session")
def simulated():
    """Observations of real simulator heaps: EGAD and SFO ("plain": SFO objects, a
    jaw), each as generated and after two picks."""
    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.perception import make_perception
    from sfo_repro.policies import make_policy
    from sfo_repro.run import RunConfig, make_episode, make_heap, run_trial
    from sfo_repro.sim import Simulator

    out = {}
    with Simulator() as sim:
        for env_name in ("egad", "plain"):
            config = RunConfig(env_name, seed=0)
            objects = load_object_set(config.spec.object_set)
            heap = make_heap(sim, config, 0, objects)
            sim.load(heap, objects.objects)
            out[f"{env_name}-full"] = sim.observe()
            episode = make_episode(sim, config, objects.objects, make_perception("oracle"))
            run_trial(episode, heap, make_policy("markov"), seed=config.seed, trial=0, timing=config.timing,
                      stop_after_picks=2)
            out[f"{env_name}-picked"] = sim.observe()
    return out


@pytest.fixture(scope="session")
def quick_run(tmp_path_factory):
    """The README's quick reproduction, run once per test session: (out folder, manifest)."""
    import json
    import os
    import subprocess
    import sys

    from test_readme import QUICK_REPRODUCE

    out = tmp_path_factory.mktemp("quick_figures")
    args = QUICK_REPRODUCE.replace("/tmp/figs", str(out)).split()[1:]
    sfo = os.path.join(os.path.dirname(sys.executable), "sfo-repro")
    res = subprocess.run([sfo, *args, "--no-progress"], capture_output=True, text=True, timeout=1800)
    assert res.returncode == 0, res.stderr[-3000:]
    return out, json.loads((out / "MANIFEST.json").read_text())
