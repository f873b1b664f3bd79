"""The report's reference with the reflected light (issue #22): ``core.reference.photon_mesh``'s
photons also carry the part the water mirrors, R = 1 − T, onto receivers above the water.

Checked against closed forms on flat water (no Blender needed): a wall above the water facing the
mirrored sun gets S·R(θᵢ)·sin θᵢ (R from the angle forms of ``test_optics.fresnel_angles``, not
the tracer's cosine forms), the floor under it keeps S·cos θᵢ·T, the flux launched is all the
light on the water (T + R = 1), an occluder over the mirrored path shades the wall, and without
``reflections`` the wall gets nothing. The report's own use (its masks above the water, the
extension's error against it) is checked where users enter, in ``test_report.py``'s command test.
"""

import math

import numpy as np
import pytest
from test_optics import fresnel_angles

from addon.core.light.lights import SUN, Light
from addon.core.reference.photon_mesh import MeshPhotonTracer
from addon.core.scene_data import OccluderMesh, ReceiverMesh

THETA, IOR, S = math.radians(30.0), 1.333, 2.0
SIZE = 8


def rectangle(name, corner, along_u, along_v, facing):
    c, eu, ev = (np.asarray(a, dtype=np.float64) for a in (corner, along_u, along_v))
    points = np.array([c, c + eu, c + eu + ev, c + ev])
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    faces = [[0, 1, 2], [0, 2, 3]] if np.dot(np.cross(eu, ev), facing) > 0 else [[0, 2, 1], [0, 3, 2]]
    return ReceiverMesh(name, uv[faces], points[faces], np.tile(np.asarray(facing, dtype=np.float64), (2, 3, 1)))


def flat_water(half=2.0, n=9):
    x, y = (a.ravel() for a in np.meshgrid(np.linspace(-half, half, n), np.linspace(-half, half, n)))
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    triangles = np.concatenate([np.stack([a, a + 1, a + n + 1], 1), np.stack([a, a + n + 1, a + n], 1)])
    vertices = np.column_stack([x, y, np.zeros_like(x)])
    return vertices, triangles, np.tile([0.0, 0.0, 1.0], (len(vertices), 1))


def scene(reflections, occluders=()):
    """Flat water over 4×4 m at z = 0, a sun 30° from vertical shining along +x, a floor 1 m
    down and a wall above the water at x = 1.9 (y ±1, z 0.05…1.05) facing −x, where the mirrored
    light (going up along +x) lands."""
    vertices, triangles, normals = flat_water()
    floor = rectangle("Floor", [-2, -2, -1], [4, 0, 0], [0, 4, 0], [0, 0, 1])
    wall = rectangle("Wall", [1.9, -1, 0.05], [0, 2, 0], [0, 0, 1], [-1, 0, 0])
    light = Light(SUN, np.ones(3), S, direction=np.array([math.sin(THETA), 0.0, -math.cos(THETA)]))
    return MeshPhotonTracer(vertices, triangles, normals, [floor, wall], list(occluders), light, IOR, SIZE,
                            reflections=reflections)


def test_reflected_photons_match_flat_water_closed_forms():
    transmittance, _ = fresnel_angles(THETA, IOR)
    tracer = scene(True)
    run = tracer.trace(250_000, seed=3)
    floor, wall = (image.reshape(SIZE, SIZE) for image in tracer.irradiance(run))
    # the wall: every texel is reached by mirrored light from water 0…1.05·tan 30° m before it
    assert wall.mean() == pytest.approx(S * (1.0 - transmittance) * math.sin(THETA), rel=0.02)
    assert wall.min() > 0.8 * wall.mean()
    # the floor, away from the water's edges shifted by the refraction
    assert floor[2:-2, 3:-2].mean() == pytest.approx(S * math.cos(THETA) * transmittance, rel=0.01)
    # T + R = 1: the flux launched is all the light on the water
    assert run.launched == pytest.approx(S * math.cos(THETA) * 16.0, rel=1e-3)
    balance = run.landed + run.shadowed + run.absorbed + run.escaped + run.off_image
    assert balance == pytest.approx(run.launched, rel=1e-9)
    without = scene(False)
    plain = without.trace(100_000, seed=3)
    assert without.irradiance(plain)[1].max() == 0.0
    assert plain.launched == pytest.approx(S * math.cos(THETA) * 16.0 * transmittance, rel=1e-3)


def test_an_occluder_over_the_mirrored_path_shades_the_wall():
    """A black plate at z = 0.55 over x 1.617…1.817, y 0…1 meets the mirrored light from the water
    at x 1.3…1.5, bound for the wall between z 0.69 and 1.04 at y > 0 (and shades no water the
    wall's light comes from: its shadow falls on x > 1.93); the rest of the wall stays lit."""
    transmittance, _ = fresnel_angles(THETA, IOR)
    z, x0, x1 = 0.55, 1.3 + 0.55 * math.tan(THETA), 1.5 + 0.55 * math.tan(THETA)
    plate = OccluderMesh("Plate", np.array([[x0, 0.0, z], [x1, 0.0, z], [x1, 1.0, z], [x0, 1.0, z]]),
                         np.array([[0, 1, 2], [0, 2, 3]]))
    tracer = scene(True, [plate])
    wall = tracer.irradiance(tracer.trace(250_000, seed=4))[1].reshape(SIZE, SIZE)  # u along +y, v up
    lit = S * (1.0 - transmittance) * math.sin(THETA)
    assert wall[6:, 5:].max() < 0.15 * lit  # z 0.80…1.05, y > 0.25 (the top 1 cm of row 7 is lit)
    assert wall[:4, :].mean() == pytest.approx(lit, rel=0.03)  # z < 0.55: below the plate's reach
    assert wall[6:, :3].mean() == pytest.approx(lit, rel=0.05)  # y < −0.25
