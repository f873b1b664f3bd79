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
    at least 2.5× asked, as LuxCore stops a little past the samples asked, at its own pace), and
    every point carries its run time."""
    scene = water_patch(-3.0, 3.0, -3.0, 3.0)
    reference = np.full((32, 32, 3), flat_irradiance())
    curve = report_luxcore.error_curve(reference, [64, 256, 1024], **scene)
    errors = [error for _, _, error in curve]
    assert [samples for samples, _, _ in curve] == [64, 256, 1024]
    assert all(seconds > 0.0 for _, seconds, _ in curve)
    assert errors[0] > errors[1] > errors[2] and errors[2] < errors[0] / 2.5
    assert errors[2] < 0.15
