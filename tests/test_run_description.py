"""The run description is the cache key: every setting that decides a trial
is in :meth:`RunConfig.describe` by value, so changing any one field of any
settings class gives another digest (a cache miss) and changing nothing gives
the same one (a hit); named variants and ``--set`` overrides change the
description and are recorded."""

import dataclasses
import json

import pytest

from sfo_repro.errors import UserInputError
from sfo_repro.experiments import run_dir_for
from sfo_repro.planner import PlannerSettings
from sfo_repro.run import RunConfig, RunDir
from sfo_repro.sim.settings import SimSettings
from sfo_repro.timing import TimingModel
from sfo_repro.variants import ROOTS, apply_overrides, apply_variant, parse_assignment, variant_label

H = "object-set-hash"


def _changed(value):
    """A different value of the same type (valid for the settings' checks)."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    if isinstance(value, float):
        return value * 1.01 + 1e-6 if value else 1e-3
    if isinstance(value, tuple):
        return tuple(_changed(v) for v in value)
    if value is None:
        return 0.001
    if isinstance(value, str):
        return value + "x"
    raise TypeError(type(value))


def _leaf_fields(obj, prefix):
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None and "settings" in f.metadata:  # an optional group (policy.learned): its fields
            value = f.metadata["settings"]()
        if dataclasses.is_dataclass(value):
            yield from _leaf_fields(value, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", value


def _settable(config, path, value):
    try:
        return apply_overrides(config, {path: value})
    except UserInputError:
        return None  # the settings' own checks refuse this value (e.g. a camera that no longer sees the bin)


BASE = RunConfig("both", seed=3)
#: Every settable leaf of every settings group (``--set``'s roots): a group added to the run
#: description and to ROOTS is checked here the day it is added.
LEAVES = [p for root in ROOTS for p in _leaf_fields(getattr(BASE, root), f"{root}.")]


def test_same_description_same_digest():
    assert RunConfig("both", seed=3).digest(H) == BASE.digest(H)
    assert RunConfig("both", seed=3).describe(H) == BASE.describe(H)
    json.dumps(BASE.describe(H))  # JSON-safe


#: Fields whose values are names from a fixed list: another valid name.
CHOICES = {"sim.robot.depth_noise_model": "gqcnn_gp", "sim.robot.robot_envs": ("physical", "both"),
           "sim.outcome.geometry": "mesh", "planner.jaw.sampler": "antipodal_depth"}
#: Groups read only under another setting: their fields are checked with it on.
READ_UNDER = {"planner.jaw.antipodal.": {"planner.jaw.sampler": "antipodal_depth"}}


@pytest.mark.parametrize("path,value", LEAVES, ids=[p for p, _ in LEAVES])
def test_every_settings_field_changes_the_digest(path, value):
    base = BASE
    for prefix, on in READ_UNDER.items():
        if path.startswith(prefix):
            base = apply_overrides(BASE, on)
    changed = _settable(base, path, CHOICES.get(path, _changed(value)))
    if changed is None:  # try the other direction once
        changed = _settable(base, path, value * 0.99 if isinstance(value, float) else value)
    if changed is None or changed == base:
        pytest.skip(f"no valid other value of {path} found")
    assert changed.digest(H) != base.digest(H), path


def test_the_jaw_sampler_enters_the_description_only_when_selected():
    """The default sampler's description is the one from before the option
    (no ``sampler`` or ``antipodal`` key), so every earlier digest and cache
    key stays; the other sampler's constants decide nothing until it is
    selected, and then they are in the description."""
    jaw = BASE.describe(H)["config"]["planner"]["jaw"]
    assert "sampler" not in jaw and "antipodal" not in jaw
    idle = apply_overrides(BASE, {"planner.jaw.antipodal.samples": 7})
    assert idle.digest(H) == BASE.digest(H)
    on = apply_overrides(BASE, {"planner.jaw.sampler": "antipodal_depth"})
    assert on.describe(H)["config"]["planner"]["jaw"]["antipodal"]["samples"] == PlannerSettings().jaw.antipodal.samples
    with pytest.raises(UserInputError, match="sampler"):
        apply_overrides(BASE, {"planner.jaw.sampler": "no_such_sampler"})


@pytest.mark.parametrize("field,value", [("env", "type"), ("seed", 4), ("radius", 0.03), ("min_radius", 0.01),
                                         ("perception", "estimated"), ("max_failures", 19), ("persist_cache", True),
                                         ("variant", "x")])
def test_every_run_field_changes_the_digest(field, value):
    assert dataclasses.replace(BASE, **{field: value}).digest(H) != BASE.digest(H)


def test_object_set_and_environment_contents_change_the_digest(monkeypatch):
    assert BASE.digest("other-hash") != BASE.digest(H)
    import sfo_repro.environments as envs

    before = BASE.digest(H)
    spec = envs.ENVIRONMENTS["both"]
    monkeypatch.setitem(envs.ENVIRONMENTS, "both", dataclasses.replace(spec, t_pick=12.0))
    assert BASE.digest(H) != before  # same name, other contents: another run


def test_run_folders_of_two_variants_differ_and_record_the_variant(tmp_path, monkeypatch):
    monkeypatch.setenv("SFO_REPRO_CACHE", str(tmp_path))
    noisy = apply_variant(BASE, ["sim.outcome.exec_position_std=0.004"])
    assert noisy.sim.outcome.exec_position_std == 0.004 and noisy.variant == "set:sim.outcome.exec_position_std=0.004"
    monkeypatch.setattr("sfo_repro.run.spec._object_set_hash", lambda name: H)
    assert run_dir_for(noisy) != run_dir_for(BASE)
    run = RunDir(tmp_path / "r")
    run.root.mkdir()
    run.check_config(noisy, H)
    recorded = json.loads((run.root / "run.json").read_text())
    assert recorded["config"]["variant"] == noisy.variant
    assert recorded["config"]["sim"]["outcome"]["exec_position_std"] == 0.004
    assert recorded["digest"] == noisy.digest(H)
    with pytest.raises(UserInputError, match="exec_position_std"):
        run.check_config(BASE, H)  # a run folder never mixes variants


def test_assignments_parse_json_values_and_check_types():
    assert parse_assignment("planner.cem.n_seed_samples=500") == ("planner.cem.n_seed_samples", 500)
    assert parse_assignment("sim.outcome.placement_ring_contacts=true") == ("sim.outcome.placement_ring_contacts", True)
    assert apply_overrides(BASE, {"sim.outcome.exec_position_std": 0}).sim.outcome.exec_position_std == 0.0  # int -> float
    for bad in ("sim.no_such_field=1", "world.x=1", "sim.outcome.exec_position_std", "sim.physics.solver_iterations=1.5",
                "planner.cem=3"):
        with pytest.raises(UserInputError):
            apply_variant(BASE, [bad])
    with pytest.raises(UserInputError, match="unknown variant"):
        apply_variant(BASE, None, "no-such-variant")
    assert apply_variant(BASE, None, None) is BASE
    assert variant_label(["sim.camera.near=0.2", "timing.exec_s=2"]) == variant_label(["timing.exec_s=2", "sim.camera.near=0.2"])


def test_defaults_are_the_settings_classes_defaults():
    assert BASE.sim == SimSettings() and BASE.planner == PlannerSettings() and BASE.timing == TimingModel()


def test_every_settings_group_of_the_description_is_settable():
    """No group of settings sits outside ``--set`` (a setting out of reach of
    the variants is one the sensitivity study cannot vary)."""
    groups = {f.name for f in dataclasses.fields(RunConfig) if dataclasses.is_dataclass(getattr(BASE, f.name))}
    assert groups == set(ROOTS)
    assert {"policy", "segmentation", "tracking"} <= groups and dataclasses.is_dataclass(BASE.sim.coding)


def test_the_run_hands_its_policy_and_perception_settings_on(monkeypatch):
    """What the digest holds is what the trial uses: swap's near radius and
    the estimated perception's settings reach the objects run_task makes."""
    import sfo_repro.run.trial as trial

    seen = {}
    real_perception = trial.make_perception

    def policy(name, **kw):
        seen["policy"] = kw
        raise RuntimeError("stop here")

    def perception(name, **kw):
        seen["perception"] = kw
        return real_perception(name, **kw)

    monkeypatch.setattr(trial, "make_policy", policy)
    monkeypatch.setattr(trial, "make_perception", perception)
    config = apply_variant(RunConfig("plain", seed=3, perception="estimated"),
                           ["policy.near_radius=0.04", "segmentation.min_pixels=12", "tracking.max_missed=3"])
    result = trial.run_task(trial.TrialTask(config, 0, ("swap",)))
    assert "stop here" in result.errors["swap"]
    assert seen["policy"]["near_radius"] == 0.04
    assert seen["perception"]["segmentation"].min_pixels == 12 and seen["perception"]["tracking"].max_missed == 3


def test_every_named_variant_applies_and_no_two_share_a_cache_folder(monkeypatch):
    """The sensitivity study's variants are valid run descriptions, each its
    own cache key: two variants never share a cached trial."""
    from sfo_repro.report.sensitivity import EGAD_SET_VARIANT, SENSITIVITY_VARIANTS
    from sfo_repro.variants import VARIANTS

    monkeypatch.setattr("sfo_repro.run.spec._object_set_hash", lambda name: H)
    assert set(SENSITIVITY_VARIANTS) - {EGAD_SET_VARIANT} <= set(VARIANTS)
    folders = {"default": run_dir_for(BASE)}
    for name in VARIANTS:
        config = apply_variant(BASE, None, name)
        assert config.variant == name and config != BASE
        folders[name] = run_dir_for(config)
    assert len(set(folders.values())) == len(folders)


def test_portable_lists_the_avx512_targets_among_the_dispatched_ones():
    from sfo_repro.portable import avx512_features, dispatched_features

    every, wide = dispatched_features(), avx512_features()
    assert set(wide) <= set(every) and all(f == "X86_V4" or f.startswith("AVX512") for f in wide)
    assert "X86_V3" not in wide
