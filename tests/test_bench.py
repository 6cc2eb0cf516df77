"""The benchmark at tiny scale: structure and step counts, never timing; and
the speed-ups are exact (switching them off gives the same attempt log)."""

import json
from dataclasses import asdict

import pytest

from sfo_repro.bench import MODES, PHASES, BenchSettings, format_report, run_bench
from sfo_repro.cli import main
from sfo_repro.objects.sets import load_object_set
from sfo_repro.perception import make_perception
from sfo_repro.policies import make_policy
from sfo_repro.run import RunConfig, make_episode, make_heap, run_trial
from sfo_repro.sim import Simulator
from sfo_repro.sim.settings import SimSettings

TINY = BenchSettings(envs=("both",), policies=("swap",), trials=1, repeat=1, scaling_trials=0,
                     memory_trials=3, memory_samples=3, bootstrap_trials=300, bootstrap_resamples=50)


@pytest.fixture(scope="module")
def tiny():
    return run_bench(TINY, progress=False)


def test_bench_reports_every_figure_for_both_modes(tiny):
    assert tiny["settings"] == asdict(TINY)
    both = tiny["envs"]["both"]
    for mode in MODES:
        r = both[mode]
        assert r["trials"] == 1  # 1 heap x 1 policy
        assert set(r["split_s_per_trial"]) == set(PHASES)
        assert all(v >= 0 for v in r["split_s_per_trial"].values())
        # the phases (bar "other", the remainder) never exceed the total
        assert sum(r["split_s_per_trial"][p] for p in PHASES if p != "other") <= r["s_per_trial"] * (1 + 1e-9)
        assert r["trials_per_s"] == pytest.approx(1 / r["s_per_trial"])
        assert r["attempts"] >= r["picks"] >= 1
        assert 0 < r["heap_coding_s_per_trial"] < r["split_s_per_trial"]["heap"]
    assert both["naive_over_optimised"] > 0
    mem = tiny["memory"]
    assert mem["trials"] == 3 and [s["trials"] for s in mem["samples"]] == [0, 1, 2, 3]
    assert tiny["bootstrap"]["trials"] == 300 and tiny["bootstrap"]["resamples"] == 50
    assert "scaling" not in tiny
    assert tiny["projection"]["trials"] == 8400 and tiny["projection"]["speedup_used"] == 2.0
    json.dumps(tiny)  # JSON-safe
    text = format_report(tiny)
    assert "naive / optimised" in text and "bootstrap" in text


def test_naive_settles_a_fixed_length_and_optimised_stops_at_rest(tiny):
    cap = SimSettings().heap.resettle_max_steps
    naive, opt = tiny["envs"]["both"]["naive"], tiny["envs"]["both"]["optimised"]
    assert naive["settle_steps"] == naive["picks"] * cap
    assert 0 < opt["settle_steps"] < opt["picks"] * cap


def test_cli_bench_json_passes_the_options(tiny, capsys, monkeypatch):
    import sfo_repro.bench

    seen = {}

    def fake(settings, progress):
        seen["settings"], seen["progress"] = settings, progress
        return tiny

    monkeypatch.setattr(sfo_repro.bench, "run_bench", fake)
    code = main(["bench", "--json", "--no-progress", "--trials", "2", "--repeat", "5", "--envs", "type,egad",
                 "--physical", "--policies", "markov", "--scaling-trials", "0", "--memory-trials", "2000",
                 "--bootstrap-trials", "0", "--seed", "7"])
    assert code == 0
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(tiny))
    assert seen["settings"] == BenchSettings(envs=("type", "egad", "physical"), policies=("markov",), trials=2,
                                             repeat=5, scaling_trials=0, memory_trials=2000, bootstrap_trials=0,
                                             seed=7)
    assert seen["progress"] is False


def test_cli_bench_rejects_unknown_environment(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--envs", "nope"])
    assert exc.value.code == 2


def test_speedups_off_give_the_same_attempt_log():
    """Render cache, load-render reuse, skipped reloads, scene reuse and the
    disc-mask cache change nothing: with them off (settling to rest kept, the physics being
    the same) the swap policy's rows are identical, wall time aside."""
    config = RunConfig("both", seed=5)
    env = config.spec
    objects = load_object_set(env.object_set)
    logs = []
    for fast in (True, False):
        with Simulator(cache_render=fast, reuse_load=fast) as sim:
            heap = make_heap(sim, config, 0, objects)
            rows = []
            for _ in range(2):  # the second load of the same heap reuses its first render when caching
                policy = make_policy("swap")
                policy.cache_masks = fast
                episode = make_episode(sim, config, objects.objects, make_perception("oracle"), reuse_scene=fast)
                r, end = run_trial(episode, heap, policy, seed=config.seed, trial=0, timing=config.timing)
                rows.append(([{**asdict(a), "wall_s": 0.0} for a in r], end))
            assert rows[0] == rows[1]
            logs.append(rows[0])
    assert logs[0] == logs[1]
    assert len(logs[0][0]) >= 2


def test_projection_counts_each_object_sets_heaps_once():
    """1 s per trial, of which 0.25 s heap generation (0.05 s of it coding),
    in all four environments: Table II = 2000 x (4 x 0.80 (a trial on a
    cached placement) + 0.20 (SFO placements, shared by type, placement and
    both) + 0.20 (egad)) = 7200 s; Table III = 300 new trials on cached
    coded heaps x 0.75 = 225 s."""
    from sfo_repro.bench import project

    envs = {e: {"optimised": {"s_per_trial": 1.0, "split_s_per_trial": {"heap": 0.25}, "heap_coding_s_per_trial": 0.05}}
            for e in ("type", "placement", "both", "egad")}
    pr = project({"envs": envs})
    assert pr["table2_worker_seconds"] == pytest.approx(7200.0)
    assert pr["table3_worker_seconds"] == pytest.approx(225.0)
    assert pr["paper_scale_estimate_min"] == pytest.approx(7425.0 / 2 / 60)
    scaled = project({"envs": envs, "scaling": {"speedup_2w": 1.7}})
    assert scaled["wall_seconds_2w"] == pytest.approx(7425.0 / 1.7) and scaled["speedup_used"] == 1.7
    # only 'both' measured: the others take its figures
    assert project({"envs": {"both": envs["both"]}})["worker_seconds"] == pytest.approx(7425.0)
    assert project({"envs": {}}) == {}


def test_scaling_reports_wall_and_cpu_seconds():
    from sfo_repro.bench import time_scaling

    sc = time_scaling(BenchSettings(policies=("markov",), scaling_trials=1))
    assert sc["trials"] == 1 and sc["heaps"] == 1
    for w in (1, 2):
        assert sc[f"seconds_{w}w"] > 0 and sc[f"cpu_seconds_{w}w"] > 0
    assert sc["speedup_2w"] == pytest.approx(sc["seconds_1w"] / sc["seconds_2w"])
    assert sc["cpus_used_2w"] == pytest.approx(sc["cpu_seconds_2w"] / sc["seconds_2w"])
    assert sc["load_average_before"] >= 0 and sc["load_average_after"] >= 0
