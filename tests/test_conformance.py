"""Conformance, as Gymnasium's ``check_env``: every registered environment x
every policy, so a new one is checked the day it is added.

- one trial run twice on the same heap gives equal attempt rows;
- the rows pass the attempt-log validator;
- ``reset()`` clears ``state()``; ``params()`` is JSON-safe; Markov's state
  is always empty;
- the episode tells the policy nothing the robot could not know.

Every notebook writes exactly its declared artefacts (the quick reproduction
of tests/test_notebooks.py).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pandas as pd
import pytest

from sfo_repro.attempt_log import validate_files
from sfo_repro.environments import ENVIRONMENTS
from sfo_repro.perception import make_perception
from sfo_repro.policies import POLICIES, make_policy
from sfo_repro.records import Feedback
from sfo_repro.run import WALL_TIME_COLUMNS, RunConfig, make_episode, make_heap, run_trial

CASES = [(env, policy) for env in ENVIRONMENTS for policy in POLICIES]  # the registries themselves


@pytest.fixture(scope="module")
def worlds():
    """One simulator and the trial-0 heap of every environment (seed 2)."""
    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.sim import Simulator

    sim = Simulator()
    heaps = {}
    for env in ENVIRONMENTS:
        config = RunConfig(env, seed=2)
        objects = load_object_set(config.spec.object_set)
        heaps[env] = (config, objects, make_heap(sim, config, 0, objects))
    yield sim, heaps
    sim.close()


class _Recorder:
    """Wraps a policy and keeps every Feedback it is given."""

    def __init__(self, policy):
        self.policy = policy
        self.seen: list[Feedback] = []

    def __getattr__(self, name):
        return getattr(self.policy, name)

    def update(self, feedback):
        self.seen.append(feedback)
        self.policy.update(feedback)


def _policy(name: str, config: RunConfig):
    """A fresh policy as a run makes it; the learned one with its shipped network
    where the environment has one, else with the within-heap memory alone."""
    if name != "learned":
        return make_policy(name)
    from sfo_repro.policies import LearnedSettings
    from sfo_repro.policies.learned import shipped_dir

    shipped = (shipped_dir() / f"{config.env}.npz").exists()
    return make_policy(name, learned=LearnedSettings() if shipped else LearnedSettings(across=False), env=config.env)


def _trial(worlds, env, policy_name):
    sim, heaps = worlds
    config, objects, heap = heaps[env]
    policy = _Recorder(_policy(policy_name, config))
    episode = make_episode(sim, config, objects.objects, make_perception("oracle"), max_failures=6)
    rows, end = run_trial(episode, heap, policy, seed=config.seed, trial=0, timing=config.timing)
    return [{**dataclasses.asdict(r), **{c: 0.0 for c in WALL_TIME_COLUMNS}} for r in rows], end, policy


@pytest.mark.parametrize("env,policy", CASES, ids=[f"{e}-{p}" for e, p in CASES])
def test_environment_policy_conformance(worlds, env, policy, tmp_path):
    first, end1, recorded = _trial(worlds, env, policy)
    second, end2, _ = _trial(worlds, env, policy)
    assert first == second and end1 == end2  # deterministic
    assert end1 in ("cleared", "no_grasp", "max_failures")
    if first:
        path = tmp_path / "rows.csv"
        pd.DataFrame(first).to_csv(path, index=False)
        assert validate_files([path]) == []
        assert [r["attempt"] for r in first] == list(range(1, len(first) + 1))
    pol = recorded.policy
    json.dumps(pol.params())
    json.dumps(pol.state())
    pol.reset()
    assert pol.state() in ({}, {"masked": {}}, {"discs": []}, {"discs": [], "pending": None}, {"memory": {}})
    if policy == "markov":
        assert pol.state() == {}
    # what the policy was told: success, the grasp and the view, nothing of the simulator's truth
    for fb in recorded.seen:
        assert set(f.name for f in dataclasses.fields(fb)) == {"grasp", "success", "view"}
    assert [fb.success for fb in recorded.seen] == [r["success"] for r in first]


def test_markov_state_stays_empty_through_a_trial(worlds):
    _, _, recorded = _trial(worlds, "both", "markov")
    assert recorded.seen and recorded.policy.state() == {}


def test_every_notebook_writes_exactly_its_declared_artefacts(quick_run):
    from sfo_repro.paths import HEAP_RESULTS
    from sfo_repro.reproduce import NOTEBOOKS

    out, manifest = quick_run
    declared = {a for spec in NOTEBOOKS for a in spec.artefacts}
    written = {p.name for p in out.iterdir() if p.is_file() and not p.name.endswith(".provenance.json")
               and p.name != "MANIFEST.json"}
    # every notebook's own artefacts, and the per-heap results the run of every notebook ends with
    assert written == declared | {HEAP_RESULTS}
    listed = {a["path"] for a in manifest["artefacts"]}
    executed = {f"notebooks/{spec.file}" for spec in NOTEBOOKS}
    html = {f"notebooks/{Path(spec.file).with_suffix('.html').name}" for spec in NOTEBOOKS}
    assert listed == declared | executed | html | {HEAP_RESULTS}
    assert all((out / p).is_file() for p in executed | html)
