"""The compiled parallel-jaw evaluation and antipodal seeding against their
numpy specification (tests/reference_jaw.py).

On scenes seen by a straight-down camera (the simulator's, and the synthetic
test camera's) the two agree bit for bit: the kernels repeat the numpy
expressions operation for operation, and the transcendental functions whose
numpy (SIMD) results libm does not reproduce (``arctan2``, ``arccos``) stay
numpy calls. With a tilted camera the rotation's products are summed in a
different order than numpy's matmul (BLAS may fuse them), so floats agree to
~1e-12 and the decisions are the same.
"""

import dataclasses

import numpy as np
import reference_jaw as ref
from scenes import Cylinder, border_boxes, box_on_floor, camera, render, with_holes

from sfo_repro.environments import get_env
from sfo_repro.grippers import ParallelJaw
from sfo_repro.planner import JawSettings, prepare
from sfo_repro.planner import jaw as kernel_jaw
from sfo_repro.planner.core import segment_stats

FIELDS = [f.name for f in dataclasses.fields(kernel_jaw.JawEval)]
JAW = ParallelJaw("jaw")
EGAD_JAWS = get_env("egad").grippers  # jaw_a (Dex-Net's) and jaw_b (wider, grippier, 15 mm fingers)


def candidates(scene, gripper, g):
    """(centres, phi): antipodal seeds, jittered object pixels (some on exact half
    pixels, where rounding ties), centres near the image border and off it, NaN and
    infinite centres."""
    H, W = scene.shape
    seeds, phi_s = kernel_jaw.antipodal_seeds(scene, gripper, 150, g)
    on = np.argwhere(scene.object).astype(float)
    obj = on[g.integers(0, len(on), 300)] + g.uniform(-0.5, 0.5, (300, 2))
    halves = on[g.integers(0, len(on), 40)] + 0.5
    edge = np.concatenate([np.stack([g.uniform(-0.6, 2.5, 30), g.uniform(0, W - 1, 30)], axis=1),
                           np.stack([g.uniform(H - 3.5, H - 0.4, 30), g.uniform(0, W - 1, 30)], axis=1),
                           np.stack([g.uniform(0, H - 1, 30), g.uniform(-0.6, 2.5, 30)], axis=1),
                           np.stack([g.uniform(0, H - 1, 30), g.uniform(W - 3.5, W - 0.4, 30)], axis=1)])
    off = np.array([[-3.0, 40.0], [H + 2.0, 10.0], [20.0, -0.6], [30.0, W - 0.4], [1e6, -1e6],
                    [np.nan, 10.0], [10.0, np.inf]])
    centres = np.concatenate([seeds, obj, halves, edge, off])
    phi = np.concatenate([phi_s, g.uniform(0, 2 * np.pi, len(centres) - len(seeds))])
    phi[len(seeds) + 5] = np.nan
    # and, as the cross-entropy rounds do, candidates around those that reach the friction
    # cone (1 px, 4 deg): near the thresholds of every check
    stats = segment_stats(scene, None)
    with np.errstate(invalid="ignore"):  # the casts of NaN centres to pixels
        ev = kernel_jaw.evaluate_jaw(scene, stats, scene.object, gripper, centres, phi)
    near = np.flatnonzero(np.isfinite(ev.angle))
    if near.size:
        pick = near[g.integers(0, near.size, 250)]
        centres = np.concatenate([centres, centres[pick] + g.normal(0.0, 1.0, (250, 2))])
        phi = np.concatenate([phi, phi[pick] + g.normal(0.0, np.radians(4.0), 250)])
    return centres, phi


def evaluate_both(scene, gripper, centres, phi, settings=JawSettings(), allowed=None, segments=None):
    stats = segment_stats(scene, segments)
    allowed = scene.object if allowed is None else allowed
    with np.errstate(invalid="ignore"):  # the reference's casts of NaN centres
        want = ref.evaluate_jaw(scene, stats, allowed, gripper, centres, phi, settings)
        got = kernel_jaw.evaluate_jaw(scene, stats, allowed, gripper, centres, phi, settings)
    return want, got


def assert_bit_identical(want, got):
    for name in FIELDS:
        a, b = getattr(want, name), getattr(got, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert np.array_equal(a, b, equal_nan=True), name


def _cases(simulated, heap):
    g = np.random.default_rng(2)
    yield "synthetic heap", heap, JAW
    yield "border boxes", border_boxes(), JAW
    # contacts on a 20 deg box's pixel staircase lie at the edge of the 0.5 friction cone
    yield "staircase box", render([box_on_floor((0.03, 0.08, 0.04), yaw=np.radians(20.0))]), JAW
    yield "synthetic heap with holes", with_holes(heap, g), JAW
    for name, obs in simulated.items():
        for gripper in (EGAD_JAWS if name.startswith("egad") else (JAW,)):
            yield f"{name} {gripper.name}", obs, gripper
    yield "egad-full with holes", with_holes(simulated["egad-full"], g), EGAD_JAWS[1]


def test_kernel_equals_the_reference_bit_for_bit(simulated, heap):
    g = np.random.default_rng(7)
    counts = np.zeros(4, np.int64)
    for name, obs, gripper in _cases(simulated, heap):
        scene = prepare(obs)
        centres, phi = candidates(scene, gripper, g)
        want, got = evaluate_both(scene, gripper, centres, phi)
        assert_bit_identical(want, got)
        # masked pixels (``allowed`` False) and the oracle's segments
        mask = np.zeros(scene.shape, bool)
        mask[g.integers(0, scene.shape[0], 40), :] = True
        segments = np.where(obs.segmentation >= 0, obs.segmentation, -1)
        m_want, m_got = evaluate_both(scene, gripper, centres, phi, allowed=scene.object & ~mask, segments=segments)
        assert_bit_identical(m_want, m_got)
        for ev in (want, m_want):
            reached = np.isfinite(ev.angle)
            counts += [(~np.isfinite(ev.planned_width)).sum(), (np.isfinite(ev.planned_width) & ~reached).sum(),
                       (reached & (ev.quality == 0)).sum(), (ev.quality > 0).sum()]
    # every stage rejects some candidates (before the contacts, at the contacts or finger
    # strips, at the friction cone) and many pass
    assert (counts > 200).all(), counts


def test_kernel_equals_the_reference_for_other_settings(simulated, heap):
    # the packed constants: a finer line (4 samples a pixel inward), other contour offset,
    # palm margin, depth rule and a grippier, wider jaw
    g = np.random.default_rng(8)
    settings = JawSettings(line_step=0.25, contour_offset=2.5, palm_margin=0.006, depth_fraction=0.3,
                           jump_tolerance=0.004, width_margin=0.002, assumed_object_friction=0.9)
    wide = ParallelJaw("wide", max_opening=0.07, finger_width=0.02, finger_depth=0.04, friction=1.0,
                       finger_thickness=0.008, pre_open_gap=0.002)
    accepted = []
    for obs in (simulated["egad-full"], heap, border_boxes()):
        scene = prepare(obs)
        for gripper in (JAW, wide):
            centres, phi = candidates(scene, gripper, g)
            want, got = evaluate_both(scene, gripper, centres, phi, settings)
            assert_bit_identical(want, got)
            accepted.append(int((want.quality > 0).sum()))
    assert sum(accepted) > 100, accepted


def test_tilted_camera_agrees_to_rounding():
    # a camera turned 12 deg about world x and 5 deg about y: the rotation's products are
    # summed in another order than numpy's matmul, so floats agree to rounding only
    intr, pose = camera()
    a, b = np.radians(12.0), np.radians(5.0)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0.0, np.sin(b)], [0.0, 1.0, 0.0], [-np.sin(b), 0.0, np.cos(b)]])
    pose = pose.copy()
    pose[:3, :3] = rx @ ry @ pose[:3, :3]
    obs = render([box_on_floor((0.03, 0.05, 0.04), yaw=0.3), box_on_floor((0.04, 0.03, 0.02), xy=(0.08, 0.05)),
                  Cylinder((-0.07, -0.03), 0.02, 0.05)], intr=intr, pose=pose)
    scene = prepare(obs)
    centres, phi = candidates(scene, JAW, np.random.default_rng(9))
    want, got = evaluate_both(scene, JAW, centres, phi)
    assert np.array_equal(want.quality > 0, got.quality > 0)
    assert (want.quality > 0).sum() > 20
    assert np.array_equal(want.pixel, got.pixel)
    for name in ("position", "axis", "width", "clearance", "planned_width"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-12, atol=1e-15, err_msg=name)
    # the angle is an arccos: near 0 an ulp of its cosine moves it by ~1e-16 / sin(angle)
    # (1e-13 at 1 mrad), so its cosine is what agrees to 1e-12; the quality, linear in the
    # angle, to 1e-12 absolute
    np.testing.assert_allclose(np.cos(got.angle), np.cos(want.angle), rtol=1e-12)
    np.testing.assert_allclose(got.angle, want.angle, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.quality, want.quality, rtol=0, atol=1e-12)


def test_kernel_runs_are_bit_identical_and_rows_independent(simulated):
    scene = prepare(simulated["egad-full"])
    stats = segment_stats(scene, None)
    centres, phi = candidates(scene, EGAD_JAWS[0], np.random.default_rng(10))
    with np.errstate(invalid="ignore"):
        first = kernel_jaw.evaluate_jaw(scene, stats, scene.object, EGAD_JAWS[0], centres, phi)
        again = kernel_jaw.evaluate_jaw(scene, stats, scene.object, EGAD_JAWS[0], centres, phi)
        part = kernel_jaw.evaluate_jaw(scene, stats, scene.object, EGAD_JAWS[0], centres[::-7], phi[::-7])
        alone = kernel_jaw.evaluate_jaw(scene, stats, scene.object, EGAD_JAWS[0], centres[3:4], phi[3:4])
    assert_bit_identical(first, again)
    assert_bit_identical(dataclasses.replace(first, **{k: getattr(first, k)[::-7] for k in FIELDS}), part)
    assert_bit_identical(dataclasses.replace(first, **{k: getattr(first, k)[3:4] for k in FIELDS}), alone)
    empty = kernel_jaw.evaluate_jaw(scene, stats, scene.object, JAW, np.zeros((0, 2)), np.zeros(0))
    assert all(getattr(empty, k).shape[0] == 0 for k in FIELDS)


def test_antipodal_seeds_equal_the_reference_and_draw_the_same_stream(simulated):
    cases = [(prepare(obs), gripper) for obs in (simulated["egad-full"], simulated["plain-picked"])
             for gripper in (EGAD_JAWS[1], JAW)]
    cases.append((prepare(border_boxes()), JAW))
    cases.append((prepare(render([])), JAW))  # no edges: no draw
    for scene, gripper in cases:
        for n in (1, 250, 20_000):  # 20,000 > the edge pixels: drawn with replacement
            a, b = np.random.default_rng(n), np.random.default_rng(n)
            want, got = ref.antipodal_seeds(scene, gripper, n, a), kernel_jaw.antipodal_seeds(scene, gripper, n, b)
            assert np.array_equal(want[0], got[0]) and np.array_equal(want[1], got[1])
            assert a.bit_generator.state == b.bit_generator.state
            assert a.random() == b.random()
        if scene.edge.any():
            assert len(got[0]) > 0
