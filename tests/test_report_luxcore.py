"""LuxCoreRender's light tracer beside the extension (``addon/commands/report_luxcore.py``), where ``pyluxcore``
is importable (it is optional: ``pip install pyluxcore``; the extension never needs it).

Checked against closed forms: under flat water a white floor receives S·cos θᵢ·T(θᵢ) (Fresnel from
the angle forms, ``test_optics.fresnel_angles``) where the refracted light reaches it and nothing
where the water's edge, shifted by depth·tan θₜ, leaves it dark; the error of LuxCore's image
falls as its samples grow (sample counts, not seconds, so the test does not depend on the
machine's speed).
"""

import math

import numpy as np
import pytest
from test_optics import fresnel_angles

from addon.commands import report_luxcore

pytestmark = pytest.mark.skipif(not report_luxcore.available(), reason="pyluxcore is not installed")

THETA, IOR, S, DEPTH = math.radians(30.0), 1.333, 2.0, 1.0


def water_patch(x0, x1, y0, y1, n=13):
    """A flat water grid over [x0, x1] × [y0, y1] at z = 0 (normals up)."""
    x, y = (a.ravel() for a in np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n)))
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    triangles = np.concatenate([np.stack([a, a + 1, a + n + 1], 1), np.stack([a, a + n + 1, a + n], 1)])
    vertices = np.column_stack([x, y, np.zeros_like(x)])
    return dict(vertices=vertices, triangles=triangles, normals=np.tile([0.0, 0.0, 1.0], (len(vertices), 1)),
                to_light=np.array([math.sin(THETA), 0.0, math.cos(THETA)]), strength=S, ior=IOR,
                floor_z=-DEPTH, centre=(0.0, 0.0), half=1.0, resolution=32)


def flat_irradiance():
    t, _ = fresnel_angles(THETA, IOR)
    return S * math.cos(THETA) * t


def test_flat_water_floor_and_the_water_edge():
    """Red-tinted clear water over x ≥ −0.5, y ≥ 0 (the floor spans ±1 m, 1 m down, the sun 30° from
    vertical toward −x): where the refracted light lands (x ≥ −0.5 − tan θₜ, y ≥ 0) red is
    S·cos θᵢ·T within 1.5% on average and green is dark (< 2%: the glass passes red only); beyond
    the y edge the sun lights the floor directly, green = S·cos θᵢ within 3%; beyond the shifted x
    edge no light comes through the water (red < 2%). This also fixes the image's orientation:
    x along columns, y along rows, row 0 at the lowest y."""
    image, _ = report_luxcore.floor_irradiance(samples=1024, water_tint=(1.0, 0.0, 0.0),
                                               **water_patch(-0.5, 3.0, 0.0, 3.0))
    centres = -1.0 + (np.arange(32) + 0.5) * (2.0 / 32)
    x, y = np.meshgrid(centres, centres)  # x along columns, y along rows
    edge_x = -0.5 - DEPTH * math.tan(math.asin(math.sin(THETA) / IOR))
    pixel = 2.0 / 32
    under = (x > edge_x + pixel) & (y > pixel)
    beyond_y = y < -pixel
    beyond_x = (x < edge_x - pixel) & (y > pixel)
    assert under.sum() > 300 and beyond_y.sum() > 300 and beyond_x.sum() >= 10
    assert image[under, 0].mean() == pytest.approx(flat_irradiance(), rel=0.015)
    assert image[under, 1].max() < 0.02 * flat_irradiance()
    assert image[beyond_y, 1].mean() == pytest.approx(S * math.cos(THETA), rel=0.03)
    assert image[beyond_x, 0].max() < 0.02 * flat_irradiance()
    # the y edge falls on a pixel boundary (y = 0 between rows 15 and 16): the row just beside the
    # water is lit directly and the row just under it is not, at the exact row (LuxCore's light
    # tracer splats one row off, which report_luxcore undoes: a shift of one row left a 50% error
    # on waves whose caustics vary along y)
    inner = slice(12, 20)  # columns well inside the refracted patch
    assert image[15, inner, 1].mean() == pytest.approx(S * math.cos(THETA), rel=0.05)
    # (only the sun's penumbra, depth·tan 0.265° = 4.6 mm of the row's 62.5 mm, half lit on average)
    assert image[16, inner, 1].mean() < 0.04 * S * math.cos(THETA)
    assert image[16, inner, 0].mean() == pytest.approx(flat_irradiance(), rel=0.05)


def test_light_tracer_error_falls_with_its_samples():
    """The curve the report draws for LuxCore: rel-L1 against the closed form under flat water
    falls with the light tracer's samples per pixel (noise ∝ 1/√N: 16× the samples, 4× less error;
    at least 2.5× asked, as LuxCore stops a little past the samples asked, at its own pace: from
    256 samples on, where that overshoot no longer matters on one thread), and
    every point carries its run time."""
    scene = water_patch(-3.0, 3.0, -3.0, 3.0)
    reference = np.full((32, 32, 3), flat_irradiance())
    curve = report_luxcore.error_curve(reference, [256, 1024, 4096], **scene)
    errors = [error for _, _, error in curve]
    assert [samples for samples, _, _ in curve] == [256, 1024, 4096]
    assert all(seconds > 0.0 for _, seconds, _ in curve)
    assert errors[0] > errors[1] > errors[2] and errors[2] < errors[0] / 2.5
    assert errors[2] < 0.15


def plate_mesh(x0, x1, y0, y1, z):
    """A horizontal rectangle's (vertices, triangles)."""
    vertices = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=np.float64)
    return vertices, np.array([[0, 1, 2], [0, 2, 3]])


def quad(name, corner, along_u, along_v, inward):
    """A rectangle receiver (two triangles, UVs 0–1: u along ``along_u``, v along ``along_v``)
    wound so that its geometric normal is ``inward``."""
    from addon.core.scene_data import ReceiverMesh

    c, eu, ev = (np.asarray(a, dtype=np.float64) for a in (corner, along_u, along_v))
    points = np.array([c, c + eu, c + eu + ev, c + ev])
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    faces = [[0, 1, 2], [0, 2, 3]] if np.dot(np.cross(eu, ev), inward) > 0 else [[0, 2, 1], [0, 3, 2]]
    return ReceiverMesh(name, uv[faces], points[faces], np.tile(np.asarray(inward, dtype=np.float64), (2, 3, 1)))


def test_planar_receivers_of_a_flat_pool_in_their_uv_layout():
    """A 4×4 m pool 1.5 m deep under flat water (walls 0.1 m above it), a sun 30° from vertical
    shining along +x, the light tracer filmed onto each receiver and binned into its UV layout:
    the floor (u = x) is S·cos θᵢ·T where the refracted light reaches it and dark in the west
    wall's shadow (x < −2 + 0.1·tan θᵢ + 1.5·tan θₜ), edge texels included (pixel edges on texel
    edges); the east wall (u = y, v = up, texels 2.5× as wide as tall) gets S·cos θᵢ·T·tan θₜ
    under the water except in a plate's shadow, whose place fixes u's and v's orientation, and
    nothing above the water (not filmed); the north wall, parallel to the light, gets none. A
    receiver that is not planar is refused with a reason."""
    from addon.core.light.lights import SUN, Light
    from addon.core.scene_data import OccluderMesh, ReceiverMesh

    rng = np.random.default_rng(0)
    grid = water_patch(-2.0, 2.0, -2.0, 2.0, n=9)
    top, depth, half = 0.1, 1.5, 2.0
    floor = quad("Floor", [-half, -half, -depth], [2 * half, 0, 0], [0, 2 * half, 0], [0, 0, 1])
    east = quad("WallEast", [half, -half, -depth], [0, 2 * half, 0], [0, 0, depth + top], [-1, 0, 0])
    west = quad("WallWest", [-half, -half, -depth], [0, 2 * half, 0], [0, 0, depth + top], [1, 0, 0])
    north = quad("WallNorth", [-half, half, -depth], [2 * half, 0, 0], [0, 0, depth + top], [0, -1, 0])
    south = quad("WallSouth", [-half, -half, -depth], [2 * half, 0, 0], [0, 0, depth + top], [0, 1, 0])
    receivers = [floor, east, west, north, south]
    light = Light(SUN, np.ones(3), S, direction=np.array([math.sin(THETA), 0.0, -math.cos(THETA)]))
    water = (grid["vertices"], grid["triangles"], grid["normals"])
    size = 16
    theta_t = math.asin(math.sin(THETA) / IOR)
    centres = (np.arange(size) + 0.5) / size
    u, v = np.meshgrid(centres, centres)  # u along columns, v along rows
    floor_image, seconds = report_luxcore.receiver_irradiance(water, receivers, [], light, IOR, 0, size,
                                                              samples=64)
    assert seconds > 0.0
    x = -half + 2 * half * u
    shadow_edge = -half + top * math.tan(THETA) + depth * math.tan(theta_t)
    e = floor_image.mean(axis=2)
    assert e[x > shadow_edge + 0.3].mean() == pytest.approx(flat_irradiance(), rel=0.03)
    assert e[x < shadow_edge - 0.3].max() < 0.03 * flat_irradiance()
    # a black plate under the water beside the east wall (x 1.8…2, y < 0, 0.5 m down) shades the
    # wall's u < ½ (y < 0) from 0.5 m down to 0.5 + 0.2 / tan θₜ m down
    plate = OccluderMesh("Plate", *plate_mesh(1.8, 2.0, -2.0, 0.0, -0.5))
    east_image, _ = report_luxcore.receiver_irradiance(water, receivers, [plate], light, IOR, 1, size, samples=64)
    z = -depth + (depth + top) * v
    e = east_image.mean(axis=2)
    lit_wall = flat_irradiance() * math.tan(theta_t)
    low = -0.5 - 0.2 / math.tan(theta_t)
    shaded = (u < 0.5 - 1 / size) & (z < -0.5 - 0.1) & (z > low + 0.1)
    lit = ((u > 0.5 + 1 / size) | (z < low - 0.1)) & (z < -0.1)
    assert shaded.sum() >= 8 and lit.sum() >= 40
    assert e[lit].mean() == pytest.approx(lit_wall, rel=0.03)
    assert e[shaded].max() < 0.03 * lit_wall
    assert e[z > 0.0].max() == 0.0  # above the water: not filmed
    north_image, _ = report_luxcore.receiver_irradiance(water, receivers, [], light, IOR, 3, size, samples=16)
    assert north_image.mean() < 0.01 * flat_irradiance()  # (the sun's 0.265° disc grazes it: a stray path)
    corners = rng.normal(size=(20, 3, 3))
    lumpy = ReceiverMesh("Lumpy", rng.random((20, 3, 2)), corners - 5.0, np.tile([0.0, 0.0, 1.0], (20, 3, 1)))
    with pytest.raises(ValueError, match="not planar"):
        report_luxcore.planar_layout(lumpy, size, 0.0)
