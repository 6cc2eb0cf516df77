"""The learned policy (``learned``): its features, its two memories by hand,
its weights' files, its place in the run description, and its study's
training and heaps."""

import dataclasses
import json

import numpy as np
import pytest
from scenes import Cylinder, box_on_floor, render

from sfo_repro.errors import UserInputError
from sfo_repro.grippers import ParallelJaw, SuctionGripper
from sfo_repro.planner import plan, prepare
from sfo_repro.policies import LearnedSettings, best_grasp, make_policy
from sfo_repro.policies import learned as L
from sfo_repro.records import Feedback, StepView
from sfo_repro.run import RunConfig
from sfo_repro.studies import learned as S

GRIPPERS = (SuctionGripper("suction"), ParallelJaw("jaw"))
NAMES = tuple(g.name for g in GRIPPERS)


@pytest.fixture(scope="module")
def view():
    obs = render([box_on_floor((0.030, 0.080, 0.040), xy=(-0.05, 0.0)), Cylinder((0.05, 0.03), 0.015, 0.05),
                  box_on_floor((0.025, 0.060, 0.03), xy=(0.05, -0.05), yaw=np.radians(30))])
    scene = prepare(obs)
    seg = np.full(scene.shape, -1, np.int32)
    return StepView(observation=obs, segments=seg, world_points=scene.points, identities={}, grippers=NAMES,
                    scene=scene)


@pytest.fixture(scope="module")
def candidates(view):
    cands = plan(view.scene, GRIPPERS, None, segments=view.segments)
    assert cands["suction"] and cands["jaw"]
    return cands


def _zero_model(n_features: int) -> L.CorrectionModel:
    H = 4
    arrays = {"mean": np.zeros(n_features), "std": np.ones(n_features), "w1": np.ones((n_features, H)),
              "b1": np.zeros(H), "w2": np.zeros(H), "b2": np.float64(0.0)}
    return L.make_model(arrays, {"format": L.LEARNED_FORMAT, "env": "plain", "grippers": list(NAMES)})


def test_features_hold_the_crop_the_log_odds_and_the_gripper(view, candidates):
    flat = candidates["suction"][:2] + candidates["jaw"][:2]
    X, U = L.candidate_features(view.scene, flat, NAMES)
    n_crop = L.POOLED * L.POOLED
    assert X.shape == (4, n_crop + len(L.SCALARS) + 2) and U.shape == (4, n_crop)
    np.testing.assert_array_equal(X[:, n_crop], L.logit([g.quality for g in flat]))
    np.testing.assert_array_equal(X[:, -2:], [[1, 0], [1, 0], [0, 1], [0, 1]])
    assert (X[:2, n_crop + 3] == 0).all() and (X[2:, n_crop + 3] > 0).all()  # width: 0 for suction, the jaw's opening
    np.testing.assert_allclose(np.linalg.norm(U, axis=1), 1.0)
    # the crop part is the 32-px gqcnn crop, pooled 2 x 2 (one owner of crops: sfo_repro.crops)
    from sfo_repro.crops import CLIP, DEPTH_SCALE, background_depth, crop_depth, grasp_geometry

    g = flat[2]
    centre, angle, z = grasp_geometry(view.scene, g)
    crop = np.clip((crop_depth(view.scene.depth, centre, angle, 32, background_depth(view.scene)) - z) / DEPTH_SCALE,
                   -CLIP, CLIP)
    np.testing.assert_array_equal(X[2, :n_crop], crop.reshape(16, 2, 16, 2).mean(axis=(1, 3)).ravel())
    # the crop is relative to the grasp depth: the centre pixels read about 0
    assert abs(X[2, n_crop // 2 + 8]) < 0.5


def test_with_both_memories_off_it_chooses_as_markov(view, candidates):
    pol = L.LearnedPolicy(LearnedSettings(within=False, across=False))
    for seed in range(5):
        pol.masks(view)
        a = pol.choose(candidates, NAMES, np.random.default_rng(seed))
        b = best_grasp(candidates, NAMES, np.random.default_rng(seed))
        assert a is b


def test_within_heap_memory_by_hand(view, candidates):
    """One failure of the same-looking grasp halves a one-pseudo-attempt prior;
    another grasp counts by exp((u.u_i - 1) / bandwidth); another gripper's
    evidence does not count."""
    pol = L.LearnedPolicy(LearnedSettings(across=False, prior=1.0, bandwidth=0.1))
    pol.masks(view)
    chosen = pol.choose(candidates, NAMES, np.random.default_rng(0))
    pol.update(Feedback(grasp=chosen, success=False, view=view))
    flat = [c for g in NAMES for c in candidates[g]]
    c = pol.corrected(view, flat)
    q = np.clip([g.quality for g in flat], L.EPS, 1 - L.EPS)
    _, u0 = L.candidate_features(view.scene, [chosen], NAMES)
    same = np.array([g.gripper == chosen.gripper for g in flat])
    w = np.exp((c["U"] @ u0[0] - 1.0) / 0.1) * same
    np.testing.assert_allclose(c["p"], (q + 0.0 * w) / (1.0 + w), rtol=1e-12)
    i = flat.index(chosen)
    assert c["p"][i] == pytest.approx(q[i] / 2, rel=1e-12)
    np.testing.assert_array_equal(c["p"][~same], q[~same])
    assert pol.state() == {"memory": {str(NAMES.index(chosen.gripper)): {"failures": 1, "successes": 0}}}
    # after the failure the same grasp is no longer the choice when another is close behind
    again = pol.choose(candidates, NAMES, np.random.default_rng(0))
    assert pol.experience[0]["reward"] == 0.0 and len(pol.experience) == 1
    p_again = pol.corrected(view, [again])["p"][0]
    assert p_again >= c["p"][i]
    pol.reset()
    assert pol.memory == [] and pol.experience == []


def test_an_untrained_network_corrects_nothing(view, candidates):
    flat = [c for g in NAMES for c in candidates[g]]
    X, _ = L.candidate_features(view.scene, flat, NAMES)
    pol = L.LearnedPolicy(LearnedSettings(within=False), _zero_model(X.shape[1]))
    c = pol.corrected(view, flat)
    np.testing.assert_array_equal(c["offset"], 0.0)
    np.testing.assert_allclose(c["p_across"], np.clip([g.quality for g in flat], L.EPS, 1 - L.EPS), rtol=1e-12)


def test_weights_round_trip_and_refuse_changed_files(tmp_path):
    m = _zero_model(5)
    npz, rec = L.save_model(tmp_path / "w", m)
    back = L.load_model(tmp_path / "w")
    assert back.digest == m.digest and json.loads(rec.read_text())["digest"] == m.digest
    with np.load(npz, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["b1"] = arrays["b1"] + 1
    np.savez(npz, **arrays)
    with pytest.raises(UserInputError, match="do not match the digest"):
        L.load_model(tmp_path / "w")
    rec.write_text(json.dumps({**json.loads(rec.read_text()), "format": 99}))
    with pytest.raises(UserInputError, match="format 99"):
        L.load_model(tmp_path / "w")


def test_runs_without_the_policy_keep_their_description_and_with_it_name_its_settings():
    base = RunConfig(env="egad")
    assert "learned" not in base.to_dict()["policy"]
    assert base.for_policies(["markov", "swap"]) == base
    within = dataclasses.replace(base, policy=dataclasses.replace(base.policy, learned=LearnedSettings(across=False)))
    assert within.to_dict()["policy"]["learned"]["within"] is True
    assert within.digest() != base.digest()
    from sfo_repro.variants import apply_variant

    set_off = apply_variant(base, ["policy.learned.across=false"])  # an optional group set from its defaults
    assert set_off.policy.learned == LearnedSettings(across=False)
    with pytest.raises(UserInputError, match="group of settings; set one of its fields"):
        apply_variant(base, ["policy.learned=1"])
    with pytest.raises(UserInputError, match="learned policy needs its settings"):
        make_policy("learned")
    from sfo_repro.run import run_experiment

    with pytest.raises(UserInputError, match="config.for_policies"):
        run_experiment(base, ["learned"], 1, "unused-out-dir")
    with pytest.raises(UserInputError, match="weights must be 'shipped' or a 16-hex"):
        LearnedSettings(weights="../x")
    with pytest.raises(UserInputError, match="no learned-policy weights with digest"):
        L.resolve_model(LearnedSettings(weights="0" * 16), "type")


def test_auc_and_causes_by_hand():
    assert S.auc([0.1, 0.4, 0.35, 0.8], [0, 0, 1, 1]) == 0.75
    assert S.auc([1, 1, 1], [0, 1, 1]) == 0.5  # ties count half
    assert np.isnan(S.auc([1, 2], [1, 1]))
    assert [S.cause_of(m) for m in (None, "porous_surface", "gripper_placement", "gripper_type", "edge_contact")] == \
        [None, "porous", "placement", "type", "geometric"]


def _experience(n_heaps: int, per_heap: int, seed: int = 0) -> dict:
    """Attempts whose reward follows the first feature: a correction can learn it."""
    rng = np.random.default_rng(seed)
    n = n_heaps * per_heap
    X = rng.normal(size=(n, 6))
    lq = np.zeros(n)
    reward = (X[:, 0] + 0.3 * rng.normal(size=n) > 0).astype(float)
    return {"X": X, "logit_q": lq, "reward": reward, "trial": np.repeat(np.arange(n_heaps), per_heap)}


def test_training_is_deterministic_holds_heaps_out_and_learns_a_visible_signal():
    exp = _experience(10, 30)
    a = S.train_correction(exp, env="plain", grippers=NAMES, n_heaps=10)
    b = S.train_correction(exp, env="plain", grippers=NAMES, n_heaps=10)
    assert a.digest == b.digest
    assert a.record["held_out_heaps"] == 2 and a.record["held_out_samples"] == 60  # heaps 4 and 9
    assert a.record["held_out_auc_corrected"] > 0.8 and a.record["held_out_auc_planner"] == 0.5
    # rewards unrelated to the features: early stopping keeps (nearly) no correction
    noise = dict(exp, reward=np.random.default_rng(1).integers(0, 2, len(exp["reward"])).astype(float))
    c = S.train_correction(noise, env="plain", grippers=NAMES, n_heaps=10)
    assert c.record["steps_kept"] < a.record["steps_kept"]


def test_learned_claims_verdicts_by_hand():
    import pandas as pd

    from sfo_repro.report.learned import direction, learned_claims

    assert direction(-1.0, -2.0, -0.5, -1) == "learned better"
    assert direction(1.0, 0.5, 2.0, -1) == "swap better"
    assert direction(0.1, -0.5, 0.7, +1) == "inconclusive"
    vs = pd.DataFrame([{"env": "type", "training_heaps": 300, "n_pairs": 100, "mpph_baseline": 500.0,
                        "mpph_policy": 550.0, "mpph_diff": 50.0, "mpph_diff_low": 10.0, "mpph_diff_high": 90.0,
                        "sfr_baseline": 1.0, "sfr_policy": 1.2, "sfr_diff": 0.2, "sfr_diff_low": -0.1,
                        "sfr_diff_high": 0.5, "p_mpph": 0.01, "p_sfr": 0.3}])
    t = learned_claims(vs)
    assert list(t["verdict"]) == ["inconclusive", "learned better"] and t["robust"].isna().all()
    assert list(t["claim"]) == ["own-learned-vs-swap-sfr-type", "own-learned-vs-swap-mpph-type"]
    assert (t["source"].str.contains("not a claim of the paper")).all()


def test_robustness_names_the_variants_that_change_a_verdict():
    import pandas as pd

    from sfo_repro.report.learned import robustness_of

    sens = pd.DataFrame([
        {"variant": "default", "env": "type", "metric": "sfr", "verdict": "learned better"},
        {"variant": "seal_5pct", "env": "type", "metric": "sfr", "verdict": "learned better"},
        {"variant": "exec_noise_0", "env": "type", "metric": "sfr", "verdict": "inconclusive"},
        {"variant": "default", "env": "type", "metric": "mpph", "verdict": "swap better"},
        {"variant": "seal_5pct", "env": "type", "metric": "mpph", "verdict": "swap better"},
    ])
    rob = robustness_of(sens).set_index("metric")
    assert rob.loc["sfr", "robust"] is False or not rob.loc["sfr", "robust"]
    assert rob.loc["sfr", "differs_under"] == "exec_noise_0" and rob.loc["sfr", "variants"] == 2
    assert bool(rob.loc["mpph", "robust"]) and rob.loc["mpph", "default_verdict"] == "swap better"


def test_from_results_leaves_the_learned_notebook_out_and_refuses_it_by_name(tmp_path):
    from sfo_repro.reproduce import NOTEBOOKS, reproduce

    assert [s.name for s in NOTEBOOKS if s.simulates] == ["learned"]  # its runs are in no per-heap results
    with pytest.raises(UserInputError, match="cannot run --from-results: it trains and simulates"):
        reproduce(tmp_path / "figs", only=["learned"], from_results=True, progress=False)
