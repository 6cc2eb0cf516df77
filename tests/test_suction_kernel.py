"""The compiled suction evaluation against its numpy specification
(tests/reference_suction.py), and the planner's suction loop against the old
one.

On scenes seen by a straight-down camera (the simulator's and the synthetic
test camera's) the two evaluations agree bit for bit: the kernel repeats the
numpy expressions operation for operation, sums in numpy's pairwise order,
calls the same LAPACK ``syevd`` per disc, and leaves ``arccos`` (whose numpy
SIMD result libm does not reproduce) to numpy. With a tilted camera the
rotation's products are summed in another order than numpy's matmul (BLAS
may fuse them), so floats agree to ~1e-12 and the decisions are the same.
"""

import dataclasses

import numpy as np
import pytest
import reference_suction as ref
from scenes import Cylinder, border_boxes, box_on_floor, camera, render, rot_x, rot_z, with_holes

from sfo_repro.contact import ring_offsets, suction_stretch
from sfo_repro.environments import get_env
from sfo_repro.grippers import SuctionGripper
from sfo_repro.planner import PlannerSettings, SuctionSettings, plan, prepare
from sfo_repro.planner import core
from sfo_repro.planner import suction as ks
from sfo_repro.jit import pairwise_sum
from sfo_repro.planner.core import segment_stats

FIELDS = [f.name for f in dataclasses.fields(ks.SuctionEval)]
CUP = SuctionGripper("cup")
TWO_CUPS = get_env("both").grippers  # suction_a, suction_b


def candidates(scene, g):
    """(n, 2) int pixels: every object pixel, some floor pixels and pixels without
    depth, the whole image border, and pixels counted from the image's end."""
    H, W = scene.shape
    border = np.concatenate([[(0, c) for c in range(W)], [(H - 1, c) for c in range(W)],
                             [(r, 0) for r in range(H)], [(r, W - 1) for r in range(H)]])
    floor = np.argwhere(~scene.object)
    negative = np.argwhere(scene.object)[g.integers(0, scene.object.sum(), 40)] - (H, W)
    return np.concatenate([np.argwhere(scene.object), floor[g.integers(0, len(floor), 200)], border, negative,
                           [[-1, 5], [5, -1], [-H, -W]]])


def evaluate_both(scene, pixels, gripper=CUP, settings=SuctionSettings(), segments=None):
    stats = segment_stats(scene, segments)
    return (ref.evaluate_suction(scene, stats, gripper, pixels, settings),
            ks.evaluate_suction(scene, stats, gripper, pixels, settings))


def assert_bit_identical(want, got):
    """Every array field of two evaluations equal, dtypes and NaNs included."""
    pairs = [(f.name, getattr(want, f.name), getattr(got, f.name)) for f in dataclasses.fields(want)]
    assert all(a.dtype == b.dtype and a.shape == b.shape for _, a, b in pairs)
    assert [name for name, a, b in pairs if not np.array_equal(a, b, equal_nan=True)] == []


def _cases(simulated, heap):
    g = np.random.default_rng(2)
    yield "synthetic heap", heap
    yield "border boxes", border_boxes()
    yield "synthetic heap with holes", with_holes(heap, g)
    yield from simulated.items()
    yield "plain-full with holes", with_holes(simulated["plain-full"], g)


def test_kernel_equals_the_reference_bit_for_bit(simulated, heap):
    g = np.random.default_rng(7)
    counts = np.zeros(5, np.int64)
    for name, obs in _cases(simulated, heap):
        scene = prepare(obs)
        pixels = candidates(scene, g)
        segments = np.where(obs.segmentation >= 0, obs.segmentation, -1)
        for seg in (None, segments):
            want, got = evaluate_both(scene, pixels, segments=seg)
            assert_bit_identical(want, got)
            fit, ring = np.isfinite(want.rms), np.isfinite(want.stretch)
            counts += [(~fit).sum(), (fit & ~ring).sum(), (ring & (want.stretch > CUP.seal_tolerance)).sum(),
                       ((want.stretch <= CUP.seal_tolerance) & (want.quality == 0)).sum(), (want.quality > 0).sum()]
    # every stage rejects candidates (the disc, a hole in the ring, the seal, a zero
    # factor: the disc's centroid or angle) and many pass
    assert (counts[[0, 1, 2, 4]] > 300).all() and counts[3] > 0, counts


def test_kernel_equals_the_reference_for_other_cups_and_settings(simulated, heap):
    g = np.random.default_rng(8)
    cups = (SuctionGripper("wide", cup_diameter=0.032, seal_tolerance=0.2, ring_points=12, cone_height_ratio=0.5),
            SuctionGripper("small", cup_diameter=0.012, seal_tolerance=0.05, ring_points=24))
    settings = (SuctionSettings(planarity_scale=0.004, max_approach_angle=0.5, min_disc_points=20, seal_iterations=1),
                SuctionSettings(seal_iterations=6, min_disc_points=1))
    accepted = np.zeros((len(cups), len(settings)), np.int64)
    for obs in (simulated["plain-full"], heap, border_boxes()):
        scene = prepare(obs)
        pixels = candidates(scene, g)
        for i, cup in enumerate(cups):
            for j, s in enumerate(settings):
                want, got = evaluate_both(scene, pixels, cup, s)
                assert_bit_identical(want, got)
                accepted[i, j] += (want.quality > 0).sum()
    assert (accepted > 20).all(), accepted


def test_tilted_camera_agrees_to_rounding():
    # a camera turned 10 deg about world x and 7 deg about the vertical: the rotation's
    # products are summed in another order than numpy's matmul, so floats agree to rounding
    intr, pose = camera()
    pose = pose.copy()
    pose[:3, :3] = rot_x(np.radians(10.0)) @ rot_z(np.radians(7.0)) @ pose[:3, :3]
    obs = render([box_on_floor((0.05, 0.04, 0.03), xy=(0.03, -0.02), yaw=0.4), Cylinder((-0.06, 0.04), 0.02, 0.05),
                  box_on_floor((0.06, 0.05, 0.02), xy=(-0.02, -0.06), tilt=0.3)], intr=intr, pose=pose, noise=0.0003,
                 rng=np.random.default_rng(3))
    scene = prepare(obs)
    want, got = evaluate_both(scene, candidates(scene, np.random.default_rng(9)))
    assert np.array_equal(want.quality > 0, got.quality > 0) and (want.quality > 0).sum() > 100
    assert np.array_equal(want.pixel, got.pixel)
    for name in ("quality", "position", "approach", "rms", "angle", "stretch"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-12, atol=1e-15, err_msg=name)


def test_two_runs_are_bit_identical_and_rows_do_not_depend_on_the_batch(simulated):
    obs = simulated["plain-picked"]
    scene = prepare(obs)
    stats = segment_stats(scene, None)
    pixels = candidates(scene, np.random.default_rng(4))
    first = ks.evaluate_suction(scene, stats, CUP, pixels)
    assert_bit_identical(first, ks.evaluate_suction(scene, stats, CUP, pixels))
    fresh = prepare(obs)
    assert_bit_identical(first, ks.evaluate_suction(fresh, segment_stats(fresh, None), CUP, pixels))
    part = ks.evaluate_suction(scene, stats, CUP, pixels[::-7])
    for name in FIELDS:
        assert np.array_equal(getattr(first, name)[::-7], getattr(part, name), equal_nan=True), name
    empty = ks.evaluate_suction(scene, stats, CUP, np.zeros((0, 2), np.int64))
    assert all(getattr(empty, name).shape[0] == 0 for name in FIELDS)


def test_pixels_off_the_image_raise_as_in_the_reference():
    scene = prepare(border_boxes())
    stats = segment_stats(scene, None)
    H, W = scene.shape
    for bad in ([H, 3], [3, W], [-H - 1, 3], [3, -W - 1]):
        pixels = np.array([[H // 2, W // 2], bad])
        with pytest.raises(IndexError):
            ref.evaluate_suction(scene, stats, CUP, pixels)
        with pytest.raises(IndexError):
            ks.evaluate_suction(scene, stats, CUP, pixels)


# --- the kernel's pieces against contact.py and SegmentStats -----------------------------------


def _unit_approaches(g, n):
    """Unit vectors: random, near the x axis (``perpendicular_basis``'s other
    helper), exactly vertical, and mostly downward tilted ones."""
    a = g.normal(size=(n, 3))
    a[: n // 4, 0] = np.sign(a[: n // 4, 0]) * g.uniform(3.0, 30.0, n // 4)
    a[n // 4: n // 2, 2] = -np.abs(a[n // 4: n // 2, 2]) - 3.0
    a[-2:] = [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]
    return a / np.linalg.norm(a, axis=1, keepdims=True)


@pytest.mark.parametrize("cup", [CUP, SuctionGripper("b", cup_diameter=0.03, ring_points=7, cone_height_ratio=0.4)])
def test_ring_and_stretch_equal_the_simulators_spring_model(cup, heap):
    # the planner shares the simulator's ring placement and springs (sfo_repro.contact)
    g = np.random.default_rng(11)
    constants = ks._cup_constants(prepare(heap), cup, SuctionSettings())
    kcup, ring_cs = constants[0], constants[2]
    a = _unit_approaches(g, 400)
    c = g.uniform(-0.2, 0.2, (400, 3))
    want = ring_offsets(a, cup) + c[:, None, :]
    assert (np.abs(a[:, 0]) >= 0.9).sum() >= 100
    ring = np.empty((cup.ring_points, 3))
    for i in range(len(a)):
        ks._ring_points(*c[i], *a[i], ring_cs, kcup.radius, ring)
        np.testing.assert_allclose(ring, want[i], rtol=1e-12, atol=1e-15)
        # contacts off the ring's plane (a tilted, bumpy surface), a NaN contact
        bumpy = want[i] + g.normal(0.0, 10.0 ** g.uniform(-6, -2), want[i].shape)
        if i % 50 == 0:
            bumpy[i % cup.ring_points, 1] = np.nan
        with np.errstate(invalid="ignore"):
            sig = float(suction_stretch(c[i], bumpy, a[i], cup))
        got = ks._ring_stretch(*c[i], *a[i], bumpy, kcup)
        if np.isnan(sig):
            assert got == np.inf
        else:
            assert got == pytest.approx(sig, rel=1e-12, abs=1e-15)


def test_centroid_factor_equals_the_segment_term(simulated):
    obs = simulated["plain-full"]
    scene = prepare(obs)
    for segments in (None, np.where(obs.segmentation % 3 == 0, -1, obs.segmentation)):
        stats = segment_stats(scene, segments)
        pixels = np.argwhere(np.ones(scene.shape, bool))[::3]  # labelled and unlabelled pixels
        xy = scene.points[pixels[:, 0], pixels[:, 1], :2]
        with np.errstate(invalid="ignore"):
            want = stats.centroid_term(pixels, xy)
        labels = stats.labels[pixels[:, 0], pixels[:, 1]]
        got = np.array([ks._centroid_factor(x, y, lab, stats.centroid, stats.size) for (x, y), lab in zip(xy, labels)])
        assert np.array_equal(want, got)
        assert (got > 0).sum() > 1000 and (got == 0).sum() > 1000


def test_pairwise_sum_is_numpys_summation():
    # the plane fit's covariance has numpy's bits only if the sums run in numpy's order
    g = np.random.default_rng(12)
    for m in (1, 5, 7, 8, 9, 16, 49, 81, 127, 128, 129, 200, 257, 1000):
        a = g.normal(size=m) * 10.0 ** g.integers(-8, 8, m)
        b = g.normal(size=m)
        assert pairwise_sum(a, np.ones(m), m) == a.sum()
        assert pairwise_sum(a, b, m) == (a * b).sum()


def test_bilinear_equals_the_reference(heap):
    scene = prepare(with_holes(heap, np.random.default_rng(13)))  # NaN and 0 depths
    H, W = scene.shape
    g = np.random.default_rng(14)
    rows = np.concatenate([g.uniform(-3, H + 2, 3000), np.arange(-2, H + 2) + 0.0, [np.nan, np.inf, -np.inf, 1e300, 0.5]])
    cols = np.concatenate([g.uniform(-3, W + 2, 3000), np.full(H + 4, W - 1.0), [3.0, 3.0, 3.0, 3.0, np.nan]])
    with np.errstate(invalid="ignore"):  # inf - inf
        want = ref._bilinear(scene.depth, rows, cols)
    pad = scene.padded("depth", np.nan, 1)
    got = np.array([ks._bilinear(pad, r, c) for r, c in zip(rows, cols)])
    assert np.array_equal(want, got, equal_nan=True)
    assert np.isfinite(want).sum() > 2000 and np.isnan(want).sum() > 300


# --- the planner's suction loop ----------------------------------------------------------------


def _old_loop(scene, stats, allowed, gripper, rng, limit):
    """The reference loop, kept verbatim, lists ``max_candidates``: the limit
    ``plan`` passes under the default ranking."""
    assert limit == scene.settings.max_candidates
    return ref._plan_suction(scene, stats, allowed, gripper, rng)


def _plan_both_ways(monkeypatch, obs, grippers, calls):
    """``plan`` on one scene with the new suction loop and, on another, with the old
    one (tests/reference_suction.py), for the same ``calls`` (seed, masks,
    segments) in turn; returns both results and generator states."""
    out = []
    for loop in (core._plan_suction, _old_loop):
        with monkeypatch.context() as m:
            m.setattr(core, "_plan_suction", loop)
            scene = prepare(obs)
            results = []
            for seed, masks, segments in calls:
                g = np.random.default_rng(seed)
                results.append((plan(scene, grippers, g, masks=masks, segments=segments), g.bit_generator.state))
            out.append(results)
    return out


def test_planner_loop_returns_and_draws_as_the_old_one(simulated, monkeypatch):
    # the same grasps and the same generator stream, over re-plans of one scene (the memo
    # is reused) with masks, segments and a cup pair sharing the memo
    for name, obs in simulated.items():
        H, W = obs.depth.shape
        mask = np.zeros((H, W), bool)
        mask[H // 3: H // 2, :] = True
        segments = np.where(obs.segmentation >= 0, obs.segmentation, -1)
        grippers = TWO_CUPS if name.endswith("full") else get_env("plain").grippers  # a cup and a jaw
        first = grippers[0].name
        calls = [(1, None, None), (2, {first: mask}, None), (3, None, segments), (4, {first: mask}, segments),
                 (1, None, None)]
        new, old = _plan_both_ways(monkeypatch, obs, grippers, calls)
        assert new == old, name
        assert all(r[grippers[0].name] for r, _ in new)


def test_memo_holds_only_pixels_that_may_score_and_their_exact_rows(simulated):
    obs = simulated["plain-full"]
    scene = prepare(obs)
    mask = np.zeros(scene.shape, bool)
    mask[:, : scene.shape[1] // 2] = True
    plan(scene, TWO_CUPS, np.random.default_rng(5), masks={"suction_a": mask, "suction_b": mask})
    stats = core._scene_segment_stats(scene, None)
    _, done, store = core._suction_memo(scene, stats, TWO_CUPS[0])
    allowed = (scene.object & ~mask).ravel()
    assert done.sum() > 100 and not (done & ~allowed).any()
    rows = np.flatnonzero(done)
    fresh = prepare(obs)
    direct = ks.evaluate_suction(fresh, segment_stats(fresh, None), TWO_CUPS[1],
                                 np.stack(np.divmod(rows, scene.shape[1]), axis=1), PlannerSettings().suction)
    for name in FIELDS:
        assert np.array_equal(getattr(store, name)[rows], getattr(direct, name), equal_nan=True), name
