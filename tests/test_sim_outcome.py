"""Ground-truth grasp outcomes: one built scene per failure label, the
priority order, and determinism of execute()."""

import numpy as np
import pytest
import trimesh

from sfo_repro.grippers import ParallelJaw, SuctionGripper
from sfo_repro.objects.model import make_object
from sfo_repro.records import FAILURE_MODES, Grasp, HiddenProperties
from sfo_repro.sim import Heap, SimSettings, Simulator
from sfo_repro.sim.settings import settings_with
from sfo_repro.sim.outcome import JAW_PRIORITY, SUCTION_PRIORITY, FaceLocator, contacted_faces

MARGIN = 0.001  # Bullet's collision margin around convex hulls: bodies rest this high
UP = (0.0, 0.0, 0.0, 1.0)
CUP = SuctionGripper("suction_a")
JAW = ParallelJaw("jaw")


def box(i, ext, mass=0.1, friction=0.5):
    m = trimesh.creation.box(ext)
    return make_object(i, f"box{i}", "trimesh:box", [(m.vertices, m.faces)], mass, friction)


def on_floor(ext, x=0.0, y=0.0):
    return (x, y, ext[2] / 2 + MARGIN)


def load(sim, items, env="test"):
    """items: (model, position, hidden) resting with identity orientation;
    ``env="physical"`` makes it a robot-world heap."""
    models = [m for m, _, _ in items]
    heap = Heap(
        env=env, object_ids=tuple(m.id for m in models),
        poses=tuple((tuple(float(v) for v in pos), UP) for _, pos, _ in items),
        hidden=tuple(h or HiddenProperties() for _, _, h in items),
    )
    sim.load(heap, models)
    return heap


def suction(x, y, z, approach=(0.0, 0.0, -1.0), name="suction_a"):
    return Grasp(gripper=name, position=(x, y, z), approach=approach, quality=1.0, pixel=(0, 0))


def jaw(x, y, z, axis=(1.0, 0.0, 0.0), width=None):
    return Grasp(gripper="jaw", position=(x, y, z), approach=(0.0, 0.0, -1.0), quality=1.0, pixel=(0, 0),
                 axis=axis, width=width)


@pytest.fixture(scope="module")
def sim():
    with Simulator(settings_with(exec_position_std=0.0, exec_angle_std=0.0)) as s:
        yield s


RNG = np.random.default_rng(0)

# --------------------------------------------------------------------- suction


def test_priority_orders_are_documented_labels():
    assert set(SUCTION_PRIORITY) <= set(FAILURE_MODES) and set(JAW_PRIORITY) <= set(FAILURE_MODES)
    assert SUCTION_PRIORITY[0] == JAW_PRIORITY[0] == "missed_object"


def test_suction_success_removes_object(sim):
    ext = (0.06, 0.06, 0.04)
    load(sim, [(box(0, ext), on_floor(ext), None), (box(1, ext), on_floor(ext, x=0.12), None)])
    v = sim.version
    out = sim.execute(suction(0.0, 0.0, 0.04), CUP, RNG)
    assert out.success and out.failure_mode is None and out.object_id == 0
    assert sim.remaining == (1,) and sim.version > v
    assert (sim.observe().segmentation != 0).all()


def test_pick_of_a_body_nothing_touches_skips_the_resettle(sim):
    """Removing a body no other object touches changes no force on the rest:
    no step is simulated and the others keep their poses bit for bit."""
    ext = (0.06, 0.06, 0.04)
    load(sim, [(box(0, ext), on_floor(ext), None), (box(1, ext), on_floor(ext, x=0.12), None)])
    before = sim.pose(1)[0].tobytes(), sim.pose(1)[1].tobytes()
    sim.perf = {}
    try:
        assert sim.execute(suction(0.0, 0.0, 0.04), CUP, RNG).success
        assert sim.perf["settle_steps"] == 0
    finally:
        sim.perf = None
    assert (sim.pose(1)[0].tobytes(), sim.pose(1)[1].tobytes()) == before


def test_pick_of_a_body_another_leans_on_resettles(sim):
    """A neighbour within ``resettle_contact_distance`` (here: side by side,
    1 mm apart) makes the pick settle the heap again."""
    ext = (0.06, 0.06, 0.04)
    gap = 0.001
    assert gap < sim.settings.heap.resettle_contact_distance
    load(sim, [(box(0, ext), on_floor(ext), None), (box(1, ext), on_floor(ext, x=0.06 + gap + 2 * MARGIN), None)])
    sim.perf = {}
    try:
        assert sim.execute(suction(0.0, 0.0, 0.04), CUP, RNG).success
        assert sim.perf["settle_steps"] >= sim.settings.heap.settle_check_every
    finally:
        sim.perf = None
    assert sim.heap_at_rest()


def test_failure_leaves_world_unchanged(sim):
    ext = (0.06, 0.06, 0.04)
    load(sim, [(box(0, ext), on_floor(ext), HiddenProperties(porous=True))])
    v, before = sim.version, sim.observe().depth
    out = sim.execute(suction(0.0, 0.0, 0.04), CUP, RNG)
    assert out.failure_mode == "porous_surface" and out.object_id == 0
    assert sim.version == v and sim.remaining == (0,)
    np.testing.assert_array_equal(sim.observe().depth, before)


def test_suction_missed_object(sim):
    ext = (0.06, 0.06, 0.04)
    load(sim, [(box(0, ext), on_floor(ext), None)])
    out = sim.execute(suction(0.1, 0.1, 0.0), CUP, RNG)
    assert (out.success, out.failure_mode, out.object_id) == (False, "missed_object", None)


def test_suction_edge_contact(sim):
    ext = (0.06, 0.06, 0.04)
    load(sim, [(box(0, ext), on_floor(ext), None)])
    # centre 5 mm inside the edge, ring (r = 10 mm) overhangs by 5 mm
    out = sim.execute(suction(0.025, 0.0, 0.04), CUP, RNG)
    assert out.failure_mode == "edge_contact" and out.object_id == 0
    # 12 mm inside: the whole ring is on the top face
    load(sim, [(box(0, ext), on_floor(ext), None)])
    assert sim.execute(suction(0.018, 0.0, 0.04), CUP, RNG).success


def test_suction_grasp_interference(sim):
    low, tall = (0.06, 0.06, 0.02), (0.04, 0.06, 0.06)
    items = [(box(0, low), on_floor(low), None), (box(1, tall), on_floor(tall, x=0.051), None)]
    load(sim, items)
    out = sim.execute(suction(0.025, 0.0, 0.02), CUP, RNG)  # ring reaches x = 0.035: the tall box's top
    assert out.failure_mode == "grasp_interference" and out.object_id == 0


def test_suction_porous_surface(sim):
    ext = (0.06, 0.06, 0.04)
    load(sim, [(box(0, ext), on_floor(ext), HiddenProperties(porous=True, ungraspable_by=frozenset({"suction_a"})))])
    # porous objects are also ungraspable_by the suction gripper: porosity is the label
    assert sim.execute(suction(0.0, 0.0, 0.04), CUP, RNG).failure_mode == "porous_surface"


def test_suction_gripper_type_only_for_that_gripper(sim):
    ext = (0.06, 0.06, 0.04)
    hidden = HiddenProperties(ungraspable_by=frozenset({"suction_a"}))
    load(sim, [(box(0, ext), on_floor(ext), hidden)])
    assert sim.execute(suction(0.0, 0.0, 0.04), CUP, RNG).failure_mode == "gripper_type"
    out = sim.execute(suction(0.0, 0.0, 0.04, name="suction_b"), SuctionGripper("suction_b"), RNG)
    assert out.success


def _faces_with_normal(model, n):
    m = trimesh.Trimesh(model.vertices, model.faces, process=False)
    return frozenset(int(i) for i in np.flatnonzero(m.face_normals @ np.asarray(n, float) > 0.99))


def test_suction_gripper_placement_on_bad_faces_only(sim):
    ext = (0.06, 0.06, 0.04)
    model = box(0, ext)
    top = _faces_with_normal(model, (0, 0, 1))
    assert len(top) == 2
    load(sim, [(model, on_floor(ext), HiddenProperties(bad_faces={"suction_a": top}))])
    assert sim.execute(suction(0.0, 0.0, 0.04), CUP, RNG).failure_mode == "gripper_placement"
    side = _faces_with_normal(model, (1, 0, 0))
    load(sim, [(model, on_floor(ext), HiddenProperties(bad_faces={"suction_a": side}))])
    assert sim.execute(suction(0.0, 0.0, 0.04), CUP, RNG).success


def test_suction_uneven_surface_tilt_and_curvature(sim):
    ext = (0.1, 0.1, 0.04)
    load(sim, [(box(0, ext), on_floor(ext), None)])
    tilt = np.radians(30)  # perimeter springs stretch by 1 / cos 30 - 1 = 15 % > 10 %
    out = sim.execute(suction(0.0, 0.0, 0.04, approach=(np.sin(tilt), 0.0, -np.cos(tilt))), CUP, RNG)
    assert out.failure_mode == "uneven_surface"
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.02)
    model = make_object(0, "ball", "icosphere", [(ball.vertices, ball.faces)], 0.05, 0.5)
    load(sim, [(model, (0.0, 0.0, 0.02 + MARGIN), None)])
    assert sim.execute(suction(0.0, 0.0, 0.04), CUP, RNG).failure_mode == "uneven_surface"


def test_suction_broken_seal_weight_and_torque(sim):
    ext = (0.06, 0.06, 0.04)
    load(sim, [(box(0, ext, mass=2.0), on_floor(ext), None)])  # 19.6 N > 15 N
    assert sim.execute(suction(0.0, 0.0, 0.04), CUP, RNG).failure_mode == "broken_seal"
    bar = (0.20, 0.04, 0.03)
    load(sim, [(box(0, bar, mass=0.3), on_floor(bar), None)])
    # 0.3 kg * 9.81 * 0.08 m = 0.235 N m > 0.06 N m; at the centre the lever is 0
    assert sim.execute(suction(0.08, 0.0, 0.03), CUP, RNG).failure_mode == "broken_seal"
    load(sim, [(box(0, bar, mass=0.3), on_floor(bar), None)])
    assert sim.execute(suction(0.0, 0.0, 0.03), CUP, RNG).success


def test_suction_priority_interference_over_type_over_edge(sim):
    low, tall = (0.06, 0.06, 0.02), (0.04, 0.06, 0.06)
    coded = HiddenProperties(ungraspable_by=frozenset({"suction_a"}))
    load(sim, [(box(0, low), on_floor(low), coded), (box(1, tall), on_floor(tall, x=0.051), None)])
    assert sim.execute(suction(0.025, 0.0, 0.02), CUP, RNG).failure_mode == "grasp_interference"
    ext = (0.06, 0.06, 0.04)
    load(sim, [(box(0, ext), on_floor(ext), coded)])
    assert sim.execute(suction(0.025, 0.0, 0.04), CUP, RNG).failure_mode == "gripper_type"  # also an edge


# ------------------------------------------------------------------ parallel jaw


def test_jaw_success(sim):
    ext = (0.03, 0.03, 0.04)
    load(sim, [(box(0, ext), on_floor(ext), None)])
    out = sim.execute(jaw(0.0, 0.0, 0.02), JAW, RNG)
    assert out.success and out.object_id == 0 and sim.remaining == ()


def test_jaw_missed_object(sim):
    ext = (0.03, 0.03, 0.04)
    load(sim, [(box(0, ext), on_floor(ext), None)])
    assert sim.execute(jaw(0.1, 0.1, 0.02), JAW, RNG).failure_mode == "missed_object"
    # above the object: the axis ray finds it, but the closing line misses it
    out = sim.execute(jaw(0.0, 0.0, 0.046), JAW, RNG)
    assert out.failure_mode == "missed_object" and out.object_id == 0


def test_jaw_width_exceeded(sim):
    ext = (0.07, 0.03, 0.04)
    load(sim, [(box(0, ext), on_floor(ext), None)])
    assert sim.execute(jaw(0.0, 0.0, 0.02), JAW, RNG).failure_mode == "width_exceeded"
    assert sim.execute(jaw(0.0, 0.0, 0.02, axis=(0.0, 1.0, 0.0)), JAW, RNG).success  # 3 cm across


def test_jaw_grasp_interference_neighbour_and_palm(sim):
    ext = (0.03, 0.03, 0.04)
    # neighbour 5 mm away: the fully open finger (at x = 0.025 .. 0.031) lands on it
    load(sim, [(box(0, ext), on_floor(ext), None), (box(1, ext), on_floor(ext, x=0.035), None)])
    assert sim.execute(jaw(0.0, 0.0, 0.02), JAW, RNG).failure_mode == "grasp_interference"
    # neighbour 12 mm away: fully open the finger hits it; pre-opened to the planned
    # width + 2 x 4 mm (finger at 0.019 .. 0.025) it clears
    load(sim, [(box(0, ext), on_floor(ext), None), (box(1, ext), on_floor(ext, x=0.042), None)])
    assert sim.execute(jaw(0.0, 0.0, 0.02), JAW, RNG).failure_mode == "grasp_interference"
    assert sim.execute(jaw(0.0, 0.0, 0.02, width=0.03), JAW, RNG).success
    # a planned width too small lands the pre-opened fingers on the target itself
    load(sim, [(box(0, ext), on_floor(ext), None)])
    assert sim.execute(jaw(0.0, 0.0, 0.02, width=0.02), JAW, RNG).failure_mode == "grasp_interference"
    tall = (0.03, 0.03, 0.10)  # top 8 cm above grasp height > 3 cm finger length: the palm hits
    load(sim, [(box(0, tall), on_floor(tall), None)])
    assert sim.execute(jaw(0.0, 0.0, 0.02), JAW, RNG).failure_mode == "grasp_interference"
    # exactly one finger length below the top (the planner's deepest grasp): no palm contact
    load(sim, [(box(0, tall), on_floor(tall), None)])
    assert sim.execute(jaw(0.0, 0.0, 0.10 - JAW.finger_depth), JAW, RNG).success


def test_jaw_gripper_type_and_placement(sim):
    ext = (0.03, 0.03, 0.04)
    model = box(0, ext)
    load(sim, [(model, on_floor(ext), HiddenProperties(ungraspable_by=frozenset({"jaw"})))])
    assert sim.execute(jaw(0.0, 0.0, 0.02), JAW, RNG).failure_mode == "gripper_type"
    side = _faces_with_normal(model, (1, 0, 0))
    load(sim, [(model, on_floor(ext), HiddenProperties(bad_faces={"jaw": side}))])
    assert sim.execute(jaw(0.0, 0.0, 0.02), JAW, RNG).failure_mode == "gripper_placement"
    # closing along y touches the +-y faces, which are not coded
    load(sim, [(model, on_floor(ext), HiddenProperties(bad_faces={"jaw": side}))])
    assert sim.execute(jaw(0.0, 0.0, 0.02, axis=(0.0, 1.0, 0.0)), JAW, RNG).success


def _prism(i, bottom, top, height, depth=0.03, friction=0.5):
    """Trapezoid prism: faces slanted by atan((bottom - top) / 2 / height)."""
    pts = [(sx * w / 2, sy * depth / 2, z) for w, z in ((bottom, 0.0), (top, height)) for sx in (-1, 1) for sy in (-1, 1)]
    hull = trimesh.convex.convex_hull(np.array(pts))
    return make_object(i, "prism", "hull", [(hull.vertices, hull.faces)], 0.1, friction)


def test_jaw_insufficient_friction(sim):
    model = _prism(0, 0.048, 0.004, 0.025)  # sides 41 deg off the closing line > atan(0.5) = 26.6 deg
    zmin = float(model.vertices[:, 2].min())
    load(sim, [(model, (0.0, 0.0, -zmin + MARGIN), None)])
    z = 0.012
    assert sim.execute(jaw(0.0, 0.0, z), JAW, RNG).failure_mode == "insufficient_friction"
    # along y the faces are parallel: inside the cone
    assert sim.execute(jaw(0.0, 0.0, z, axis=(0.0, 1.0, 0.0)), JAW, RNG).success


def test_jaw_priority_width_over_type(sim):
    ext = (0.07, 0.03, 0.04)
    load(sim, [(box(0, ext), on_floor(ext), HiddenProperties(ungraspable_by=frozenset({"jaw"})))])
    assert sim.execute(jaw(0.0, 0.0, 0.02), JAW, RNG).failure_mode == "width_exceeded"


# ---------------------------------------------------------------- determinism


def test_execute_same_rng_state_same_outcome():
    settings = SimSettings()  # with execution noise
    ext = (0.06, 0.06, 0.04)
    small = (box(1, (0.03, 0.03, 0.03)), (0.0, 0.0, 0.04 + 0.015 + 2 * MARGIN), None)  # stacked on top
    items = [(box(0, ext), on_floor(ext), None), small]
    results = []
    with Simulator(settings) as a:
        for _ in range(2):
            load(a, items)
            out = a.execute(suction(0.0, 0.0, 0.055), CUP, np.random.default_rng(7))
            results.append((out, a.remaining, a.observe().depth, a.pose(0)[0].tobytes()))
    assert results[0][0] == results[1][0]
    assert results[0][0].executed.position != (0.0, 0.0, 0.055)  # noise was applied
    assert results[0][1] == results[1][1]
    np.testing.assert_array_equal(results[0][2], results[1][2])
    assert results[0][3] == results[1][3]


def test_face_locator_is_exact_on_a_box():
    model = box(0, (0.06, 0.04, 0.02))
    loc = FaceLocator(model.vertices, model.faces)
    m = trimesh.Trimesh(model.vertices, model.faces, process=False)
    pts, fid = trimesh.sample.sample_surface(m, 200, seed=1)
    found = loc.nearest(pts)
    # a sampled point lies on its face: the found face is at distance 0 too
    d = trimesh.triangles.closest_point(m.triangles[found], pts)
    np.testing.assert_allclose(np.linalg.norm(d - pts, axis=1), 0.0, atol=1e-12)
    normals_agree = (m.face_normals[found] * m.face_normals[fid]).sum(1) > 0.99
    assert normals_agree.mean() > 0.95  # only points on edges may pick the neighbour


def test_contacted_faces_follow_the_pose(sim):
    ext = (0.06, 0.04, 0.02)
    model = box(0, ext)
    angle = np.pi / 2  # rotated 90 deg about x: the object's +y face looks up
    q = (np.sin(angle / 2), 0.0, 0.0, np.cos(angle / 2))
    heap = Heap(env="test", object_ids=(0,), poses=(((0.0, 0.0, 0.021), q),), hidden=(HiddenProperties(),))
    sim.load(heap, [model])
    f = contacted_faces(sim, 0, np.array([[0.0, 0.0, 0.041]]))
    m = trimesh.Trimesh(model.vertices, model.faces, process=False)
    np.testing.assert_allclose(m.face_normals[f[0]], (0, 1, 0), atol=1e-9)


# ------------------------------------------------- contact on a failed grasp (physical emulation)


def load_robot(sim, items):
    """As :func:`load`, in a robot-world heap (env "physical")."""
    return load(sim, items, env="physical")


def poses(sim):
    return [tuple(np.concatenate(sim.pose(k))) for k in sim.remaining]


NO_NOISE = dict(exec_position_std=0.0, exec_angle_std=0.0)


def test_failed_jaw_closing_moves_the_object_it_touches():
    ext = (0.02, 0.04, 0.04)
    coded = HiddenProperties(ungraspable_by=frozenset({"jaw"}))
    with Simulator(settings_with(**NO_NOISE)) as sim:
        assert sim.settings.robot.contact_disturbance
        load_robot(sim, [(box(0, ext), on_floor(ext, x=0.012), coded)])
        v = sim.version
        out = sim.execute(jaw(0.0, 0.0, 0.025, width=0.04), JAW, RNG)
        assert out.failure_mode == "gripper_type"
        (x, y, z), _ = sim.pose(0)
        # the finger on +x closes first and pushes the box towards the grasp centre
        assert x < 0.012 - 0.005 and abs(y) < 0.005
        assert sim.version > v and sim.heap_at_rest()


def lying_cylinder(i, radius=0.02, length=0.08, mass=0.1):
    """A cylinder lying on the floor with its axis along world y."""
    m = trimesh.creation.cylinder(radius=radius, height=length, sections=32)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
    return make_object(i, f"cyl{i}", "trimesh:cylinder", [(m.vertices, m.faces)], mass, 0.5)


def test_failed_suction_pushes_a_curved_surface_aside():
    r = 0.02
    porous = HiddenProperties(porous=True)
    with Simulator(settings_with(**NO_NOISE)) as sim:
        load_robot(sim, [(lying_cylinder(0, r), (0.0, 0.0, r + MARGIN), porous)])
        (x0, _, _), _ = sim.pose(0)
        # the cup comes down near the side: its rim meets the curved surface where the
        # normal leans ~27 deg from vertical, outside the contact's friction cone
        # (Bullet: 0.5 x 0.5 = 0.25, 14 deg), so the cylinder is squeezed out sideways
        out = sim.execute(suction(0.019, 0.0, 0.03), CUP, RNG)
        assert out.failure_mode == "porous_surface"
        (x1, _, _), _ = sim.pose(0)
        assert x1 < x0 - 0.001  # rolled away from the cup, towards -x
        assert sim.heap_at_rest()


def test_failed_suction_on_a_flat_top_moves_nothing():
    """The cup stops at its contact point: pressed straight down onto a box
    resting on the floor, it pushes nothing aside."""
    ext = (0.06, 0.06, 0.02)
    with Simulator(settings_with(**NO_NOISE)) as sim:
        load_robot(sim, [(box(0, ext), on_floor(ext), HiddenProperties(porous=True))])
        before = poses(sim)
        assert sim.execute(suction(0.0, 0.0, 0.02), CUP, RNG).failure_mode == "porous_surface"
        assert max(abs(a - b) for a, b in zip(before[0], poses(sim)[0])) < 1e-4


def test_contact_off_leaves_the_heap_unchanged_bit_for_bit():
    ext = (0.02, 0.04, 0.04)
    coded = HiddenProperties(ungraspable_by=frozenset({"jaw"}))
    with Simulator(settings_with(contact_disturbance=False, **NO_NOISE)) as sim:
        load_robot(sim, [(box(0, ext), on_floor(ext, x=0.012), coded)])
        v, before, depth = sim.version, poses(sim), sim.observe().depth
        out = sim.execute(jaw(0.0, 0.0, 0.025, width=0.04), JAW, RNG)
        assert out.failure_mode == "gripper_type"
        assert sim.version == v and poses(sim) == before
        np.testing.assert_array_equal(sim.observe().depth, depth)


def test_outcome_is_decided_before_the_contact():
    """The same grasp on the same heap gives the same outcome with contact on and off."""
    ext = (0.02, 0.04, 0.04)
    coded = HiddenProperties(ungraspable_by=frozenset({"jaw"}))
    outs = []
    for on in (True, False):
        with Simulator(settings_with(contact_disturbance=on, **NO_NOISE)) as sim:
            load_robot(sim, [(box(0, ext), on_floor(ext, x=0.012), coded)])
            outs.append(sim.execute(jaw(0.0, 0.0, 0.025, width=0.04), JAW, np.random.default_rng(3)))
    assert outs[0] == outs[1]


def test_failed_grasps_in_real_heaps_move_what_they_touch_and_are_deterministic():
    """Search seeds for a failed planned grasp in a physical heap that moves some
    object; the same heap and grasp replayed give the same poses bit for bit."""
    from sfo_repro.environments import get_env
    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.planner import plan, prepare
    from sfo_repro.run import RunConfig, make_heap

    env = get_env("physical")
    objects = load_object_set("sfo")
    found = False
    with Simulator() as sim:
        for trial in range(6):
            heap = make_heap(sim, RunConfig("physical", seed=3), trial, objects)
            sim.load(heap, objects.objects)
            cands = plan(prepare(sim.observe()), env.grippers, np.random.default_rng(trial))
            for g in env.gripper_names:
                if not cands[g]:
                    continue
                sim.load(heap, objects.objects)
                before = poses(sim)
                out = sim.execute(cands[g][0], env.gripper(g), np.random.default_rng(trial))
                if out.success:
                    continue
                after = poses(sim)
                moved = max(max(abs(a - b) for a, b in zip(p, q)) for p, q in zip(before, after))
                if moved > 1e-3:
                    sim.load(heap, objects.objects)
                    again = sim.execute(cands[g][0], env.gripper(g), np.random.default_rng(trial))
                    assert again == out and poses(sim) == after
                    found = True
                    break
            if found:
                break
    assert found, "no failed grasp in 6 heaps moved an object by more than 1 mm"


# ------------------------------------------- the world's open constants (sensitivity variants)


def test_world_seal_tolerance_overrides_the_cups_own():
    """``SimSettings.outcome.seal_tolerance`` changes the world's seal check, not the cup:
    a flat face tilted by 10 deg stretches the cup's springs by 7.1 % (its
    cone springs most), inside the cup's 10 % but outside 5 %; 20 deg
    (14.8 %) is outside 10 % and inside 20 %."""
    ext = (0.1, 0.1, 0.04)

    def outcome(settings, deg):
        with Simulator(settings) as s:
            load(s, [(box(0, ext), on_floor(ext), None)])
            t = np.radians(deg)
            return s.execute(suction(0.0, 0.0, 0.04, approach=(np.sin(t), 0.0, -np.cos(t))), CUP, RNG)

    still = dict(exec_position_std=0.0, exec_angle_std=0.0)
    assert outcome(settings_with(**still), 10).success
    assert outcome(settings_with(**still, seal_tolerance=0.05), 10).failure_mode == "uneven_surface"
    assert outcome(settings_with(**still), 20).failure_mode == "uneven_surface"
    assert outcome(settings_with(**still, seal_tolerance=0.20), 20).success
    assert CUP.seal_tolerance == 0.10 and SimSettings().seal_limit(CUP.seal_tolerance) == 0.10
    with pytest.raises(ValueError):
        settings_with(seal_tolerance=0.0)


def test_object_friction_shift_reaches_pybullet_and_the_friction_cone():
    """Sides 24 deg off the closing line: inside atan(0.5) = 26.6 deg, outside
    atan(0.4) = 21.8 deg. A shift of -0.1 makes the jaw slip; the body's
    pybullet friction is the shifted one; the floor keeps the least friction."""
    import pybullet as p

    from sfo_repro.sim.settings import MIN_OBJECT_FRICTION

    top = 0.040 - 2 * 0.025 * np.tan(np.radians(24))
    model = _prism(0, 0.040, top, 0.025)
    zmin = float(model.vertices[:, 2].min())
    results = {}
    for shift in (0.0, -0.1):
        with Simulator(settings_with(exec_position_std=0.0, exec_angle_std=0.0, object_friction_shift=shift)) as s:
            load(s, [(model, (0.0, 0.0, -zmin + MARGIN), None)])
            uid = s._slot_uid[0]
            assert p.getDynamicsInfo(uid, -1, physicsClientId=s._client)[1] == pytest.approx(0.5 + shift)
            results[shift] = s.execute(jaw(0.0, 0.0, 0.012), JAW, RNG)
    assert results[0.0].success
    assert results[-0.1].failure_mode == "insufficient_friction"
    assert settings_with(object_friction_shift=-0.6).object_friction(0.5) == MIN_OBJECT_FRICTION
    assert SimSettings().object_friction(0.37) == 0.37


# ------------------------------------------------------------ the true geometry (outcome.geometry)


def _parts_wider_than_mesh(i=0):
    """A 3 x 3 x 4 cm box mesh whose single convex part is 7 cm long in x: the
    shape on which the parts and the mesh disagree."""
    outer = trimesh.creation.box((0.07, 0.03, 0.04))
    inner = trimesh.creation.box((0.03, 0.03, 0.04))
    m = make_object(i, f"wide{i}", "test:wide-part", [(outer.vertices, outer.faces)], 0.1, 0.5)
    import dataclasses

    return dataclasses.replace(m, vertices=np.asarray(inner.vertices, float), faces=np.asarray(inner.faces, np.int64))


@pytest.fixture(scope="module")
def mesh_sim():
    with Simulator(settings_with(exec_position_std=0.0, exec_angle_std=0.0, geometry="mesh")) as s:
        yield s


def test_a_jaw_closing_where_parts_and_mesh_differ_gets_the_mesh_verdict(sim, mesh_sim):
    model, ext = _parts_wider_than_mesh(), (0.07, 0.03, 0.04)
    load(sim, [(model, on_floor(ext), None)])
    load(mesh_sim, [(model, on_floor(ext), None)])
    # across x the part is 7 cm (wider than the 5 cm opening), the mesh 3 cm
    assert sim.execute(jaw(0.0, 0.0, 0.02), JAW, RNG).failure_mode == "width_exceeded"
    out = mesh_sim.execute(jaw(0.0, 0.0, 0.02), JAW, RNG)
    assert out.success and out.object_id == 0 and mesh_sim.remaining == ()


def test_suction_where_only_the_part_is_misses_on_the_mesh(sim, mesh_sim):
    model, ext = _parts_wider_than_mesh(), (0.07, 0.03, 0.04)
    for s in (sim, mesh_sim):
        load(s, [(model, on_floor(ext), None)])
    # 2.5 cm off centre: on the part's top face, beside the mesh
    parts_out = sim.execute(suction(0.025, 0.0, 0.04), CUP, RNG)
    mesh_out = mesh_sim.execute(suction(0.025, 0.0, 0.04), CUP, RNG)
    assert parts_out.failure_mode != "missed_object" and parts_out.object_id == 0
    assert mesh_out.failure_mode == "missed_object"


def test_the_mesh_world_follows_picks_and_poses(mesh_sim):
    ext = (0.03, 0.03, 0.04)
    load(mesh_sim, [(box(0, ext), on_floor(ext), None), (box(1, ext), on_floor(ext, x=0.08), None)])
    assert mesh_sim.execute(jaw(0.0, 0.0, 0.02), JAW, RNG).success
    # the picked body's mesh is gone from the rays; its neighbour's is where its body is
    hits = mesh_sim.cast_rays(np.array([[0.0, 0.0, 0.3], [0.08, 0.0, 0.3]]), np.array([[0.0, 0.0, -0.01], [0.08, 0.0, -0.01]]))
    assert hits.slot[0] != 0 and hits.slot[1] == 1
    assert abs(hits.point[1, 2] - (ext[2] + MARGIN)) < 1e-4
    # a reload rebuilds the heap the rays see
    load(mesh_sim, [(box(0, ext), on_floor(ext, x=-0.05), None)])
    hits = mesh_sim.cast_rays(np.array([[-0.05, 0.0, 0.3]]), np.array([[-0.05, 0.0, -0.01]]))
    assert hits.slot[0] == 0


def test_the_camera_renders_the_mesh_in_the_mesh_world(sim, mesh_sim):
    model, ext = _parts_wider_than_mesh(), (0.07, 0.03, 0.04)
    seen = {}
    for name, s in (("parts", sim), ("mesh", mesh_sim)):
        load(s, [(model, on_floor(ext), None)])
        seen[name] = (s.observe().segmentation == 0).sum()
    # the object covers the 7 cm part's pixels under parts, the 3 cm mesh's (7/3 fewer) under mesh
    assert seen["parts"] > 1.8 * seen["mesh"] > 0


def test_geometry_parts_keeps_every_digest():
    """The field came after SIM_VERSION 5: at "parts" it is left out of every description."""
    default = SimSettings()
    assert "geometry" not in default.to_dict()["outcome"]
    mesh = settings_with(geometry="mesh")
    assert mesh.to_dict()["outcome"]["geometry"] == "mesh" and mesh.digest() != default.digest()
    with pytest.raises(ValueError, match="geometry"):
        settings_with(geometry="hull")


def test_geometry_check_counts_are_consistent_and_repeat():
    from sfo_repro.studies.geometry_check import verdict_changes

    a = verdict_changes("egad", 1, top=1, draws=1, progress=False)
    b = verdict_changes("egad", 1, top=1, draws=1, progress=False)
    assert a == b and sum(a.n.values()) > 0
    flips = sum(k for (x, y), k in a.modes.items() if (x == "success") != (y == "success"))
    assert flips == sum(a.changed.values()) <= sum(a.n.values())
    for kind in a.n:
        assert a.success_parts[kind] - a.success_mesh[kind] == (
            sum(k for (x, y), k in a.modes.items() if x == "success" and y != "success")
            - sum(k for (x, y), k in a.modes.items() if y == "success" and x != "success"))
