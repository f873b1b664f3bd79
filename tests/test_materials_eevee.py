"""Bakes linked into materials render in EEVEE as in Cycles (``link``, ``addon/blender/materials.py``).

The demo pool is baked (CPU, 64², frames 1-2) and linked by the ``link`` command (the ``pool``
fixture of ``test_materials.py``); EEVEE renders the floor alone (every other object and the sun
hidden, so the floor shows only what ``link`` added) from a top orthographic camera, and its pixels
are compared with R·E/(π·η²) computed from the bake's own EXR at each pixel's UV.
"""

import math

import numpy as np
import pytest
from test_bake_cli import read_exr
from test_materials import ALBEDO, IOR, bilinear, correlation, open_file, pool, render_still

pytestmark = [pytest.mark.blender, pytest.mark.gpu]  # EEVEE draws with Blender's GPU module
__all__ = ["pool"]  # the fixture, shared with test_materials.py


def render_floor_eevee(path, out, frame):
    """EEVEE of ``path`` at ``frame``: the floor alone from a top orthographic camera (4 m wide), no
    bloom or other post effects, Standard view transform. Returns (pixels, floor UVs)."""
    import bpy

    scene = open_file(path)
    camera = bpy.data.objects.new("TopCamera", bpy.data.cameras.new("TopCamera"))
    camera.data.type, camera.data.ortho_scale = "ORTHO", 4.0
    camera.location = (0.0, 0.0, 3.0)
    scene.collection.objects.link(camera)
    scene.camera = camera
    for obj in scene.objects:
        if obj.name not in ("PoolFloor", camera.name):
            obj.hide_render = True
    engines = {item.identifier for item in scene.render.bl_rna.properties["engine"].enum_items}
    scene.render.engine = "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in engines else "BLENDER_EEVEE"
    scene.eevee.taa_render_samples = 4
    scene.view_settings.view_transform = "Standard"
    scene.render.filter_size = 0.01
    return render_still(scene, out, frame)


def test_eevee_render_shows_the_bake(pool, tmp_path):
    """EEVEE's floor, frame 2: radiance R·E/(π·η²) at each pixel's UV, mean within 1% (measured
    0.04%), correlation ≥ 0.95 with frame 2's bake (0.988) and at least 0.1 less with frame 1's
    (0.837), rel-L1 ≤ 12% (8.0%: EEVEE samples the texture through the GPU's filtering, which
    softens the caustics' sharp lines, where Cycles' exact lookups give 2%)."""
    _scene, bake_dir, linked, _ = pool
    expected = {f: ALBEDO * read_exr(bake_dir / "PoolFloor" / f"{f:04d}.exr") / (math.pi * IOR**2) for f in (1, 2)}
    pixels, uv = render_floor_eevee(linked, tmp_path / "eevee.exr", 2)
    own = bilinear(expected[2], uv)[1:-1, 1:-1]
    inner = pixels[1:-1, 1:-1]
    print("EEVEE floor: mean ratio", inner.mean() / own.mean(), "rel-L1", np.abs(inner - own).mean() / own.mean(),
          "r", correlation(pixels, bilinear(expected[2], uv)), correlation(pixels, bilinear(expected[1], uv)))
    assert inner.mean() / own.mean() == pytest.approx(1.0, abs=0.01)
    assert np.abs(inner - own).mean() / own.mean() <= 0.12
    r_own, r_other = correlation(pixels, bilinear(expected[2], uv)), correlation(pixels, bilinear(expected[1], uv))
    assert r_own >= 0.95 and r_own - r_other >= 0.1
