"""The learned policy in the simulator: its training heaps carry the
evaluation's coded objects in new heaps, its runs repeat exactly, and what it
remembers lines up with what it did."""

import numpy as np
import pytest

from sfo_repro.objects.sets import load_object_set
from sfo_repro.run import RunConfig, make_heap
from sfo_repro.sim import Simulator
from sfo_repro.sim.coding import placement_patch
from sfo_repro.studies import learned as S


@pytest.fixture(scope="module")
def sim():
    with Simulator() as s:
        yield s


def test_training_heaps_are_new_heaps_of_the_evaluations_coded_objects(sim):
    config = RunConfig(env="placement", seed=S.LEARN_SEED)
    objects = load_object_set("sfo")
    train = make_heap(sim, config, 0, objects, coding_seed=0)
    own = make_heap(sim, config, 0, objects)
    evaluation = make_heap(sim, RunConfig(env="placement", seed=0), 0, objects)
    assert train.object_ids == own.object_ids and train.object_ids != evaluation.object_ids  # another heap
    by_id = {o.id: o for o in objects.objects}
    differs = 0
    for slot, oid in enumerate(train.object_ids):
        for g in config.spec.gripper_names:
            # the evaluation's patch (root seed 0) on every object, whatever heap it lies in
            assert train.hidden[slot].bad_faces[g] == placement_patch(by_id[oid], g, root_seed=0)
            differs += own.hidden[slot].bad_faces[g] != train.hidden[slot].bad_faces[g]
    assert differs > 0


def _rows_without_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


@pytest.mark.parametrize("env", ["type", "physical"])
def test_two_runs_are_equal_and_the_experience_lines_up_with_the_log(env):
    config = S.learned_config(env, 0)
    a = S.collect(config, range(2), workers=1, progress=False, cache=False)
    b = S.collect(config, range(2), workers=1, progress=False, cache=False)
    assert _rows_without_wall(a.rows) == _rows_without_wall(b.rows)
    assert a.experience.keys() == b.experience.keys()
    for k in a.experience:
        np.testing.assert_array_equal(a.experience[k], b.experience[k])
    rows = [r for r in a.rows if r["attempt"] > 0]
    assert len(rows) == len(a.experience["reward"])
    np.testing.assert_array_equal([float(r["success"]) for r in rows], a.experience["reward"])
    np.testing.assert_array_equal([r["trial"] for r in rows], a.experience["trial"])
    # what it chose is what the log says it executed: the planner's quality, unchanged
    np.testing.assert_allclose(a.experience["logit_q"],
                               np.log(np.clip([r["quality"] for r in rows], 1e-3, 1 - 1e-3))
                               - np.log1p(-np.clip([r["quality"] for r in rows], 1e-3, 1 - 1e-3)), rtol=1e-12)
    assert set(a.objects) == {0, 1} and all(len(v) == 12 for v in a.objects.values())
