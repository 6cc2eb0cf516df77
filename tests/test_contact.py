import dataclasses

import numpy as np
import pytest

from sfo_repro import contact
from sfo_repro.contact import perpendicular_basis, ring_offsets, suction_stretch
from sfo_repro.grippers import ParallelJaw, SuctionGripper

CUP = SuctionGripper("cup")  # 20 mm, 16 ring points, cone height 1 x diameter
DOWN = np.array([0.0, 0.0, -1.0])
R, H, N = 0.010, 0.020, 16


def ring_on(surface_z):
    """Ring of a vertical approach through the origin, projected vertically on z = f(x, y)."""
    ring = ring_offsets(DOWN, CUP)
    ring[:, 2] = surface_z(ring[:, 0], ring[:, 1])
    return ring


def test_shared_constants_have_documented_defaults():
    assert (CUP.ring_points, CUP.cone_height_ratio) == (16, 1.0)
    jaw = ParallelJaw("j")
    assert (jaw.finger_thickness, jaw.pre_open_gap) == (0.006, 0.004)


def test_ring_geometry():
    off = ring_offsets(DOWN, CUP)
    assert off.shape == (N, 3)
    np.testing.assert_allclose(np.linalg.norm(off, axis=1), R, rtol=1e-12)
    np.testing.assert_allclose(off @ DOWN, 0.0, atol=1e-15)
    u, v = perpendicular_basis(DOWN)
    np.testing.assert_allclose(np.cross(u, v), DOWN, atol=1e-15)
    # batched == one by one, including an approach near the x axis (other helper)
    A = np.array([DOWN, [0.95, 0.0, -np.sqrt(1 - 0.95**2)]])
    np.testing.assert_allclose(ring_offsets(A, CUP)[1], ring_offsets(A[1], CUP), atol=1e-15)


def test_flat_surface_has_zero_stretch():
    ring = ring_on(lambda x, y: np.zeros_like(x))
    assert float(suction_stretch(np.zeros(3), ring, DOWN, CUP)) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("deg", [5.0, 10.0, 13.5, 14.5, 20.0])
def test_tilted_plane_under_vertical_approach_matches_analytic(deg):
    t = np.tan(np.radians(deg))
    ring = ring_on(lambda x, y: t * x)
    cone = np.sqrt(R**2 + (H + R * t) ** 2) / np.hypot(R, H) - 1  # the ring point lowest on the slope
    perim = np.sqrt(1 + t**2 * np.cos(np.pi / N) ** 2) - 1  # chord most nearly along the slope
    got = float(suction_stretch(np.zeros(3), ring, DOWN, CUP))
    assert got == pytest.approx(max(cone, perim), rel=1e-9)
    assert (got > CUP.seal_tolerance) == (deg > 14.0)  # the cup's ~14 deg limit


@pytest.mark.parametrize("step", [0.001, 0.003])
def test_step_under_half_the_ring(step):
    # the half x > 0 lies `step` lower; the ring points on x = 0 stay on the upper side
    ring = ring_on(lambda x, y: np.where(x > 1e-9, -step, 0.0))
    L0 = 2 * R * np.sin(np.pi / N)
    perim = np.sqrt(1 + (step / L0) ** 2) - 1  # the two chords that cross the step
    cone = np.sqrt(R**2 + (H + step) ** 2) / np.hypot(R, H) - 1
    got = float(suction_stretch(np.zeros(3), ring, DOWN, CUP))
    assert got == pytest.approx(max(perim, cone), rel=1e-9)


def test_batched_stretch_equals_single_and_nan_propagates():
    t = np.tan(np.radians(10.0))
    rings = np.stack([ring_on(lambda x, y: np.zeros_like(x)), ring_on(lambda x, y: t * x)])
    got = suction_stretch(np.zeros((2, 3)), rings, np.stack([DOWN, DOWN]), CUP)
    assert got.shape == (2,)
    assert got[1] == pytest.approx(float(suction_stretch(np.zeros(3), rings[1], DOWN, CUP)), rel=1e-15)
    rings[0, 3, 2] = np.nan
    assert np.isnan(suction_stretch(np.zeros((2, 3)), rings, np.stack([DOWN, DOWN]), CUP)[0])


def test_cone_height_is_the_grippers():
    tall = dataclasses.replace(CUP, cone_height_ratio=2.0)
    ring = ring_on(lambda x, y: np.where(x > 1e-9, -0.003, 0.0))
    cone_tall = np.sqrt(R**2 + (0.040 + 0.003) ** 2) / np.hypot(R, 0.040) - 1
    perim = np.sqrt(1 + (0.003 / (2 * R * np.sin(np.pi / N))) ** 2) - 1
    assert float(suction_stretch(np.zeros(3), ring, DOWN, tall)) == pytest.approx(max(cone_tall, perim), rel=1e-9)


def test_simulator_uses_the_shared_model():
    from sfo_repro.sim import SimSettings, outcome

    assert outcome.suction_stretch is contact.suction_stretch
    assert outcome.ring_offsets is contact.ring_offsets
    names = {f.name for f in dataclasses.fields(SimSettings)}
    assert not names & {"suction_ring_points", "suction_cone_height_ratio", "jaw_finger_thickness", "jaw_pre_open_gap"}
