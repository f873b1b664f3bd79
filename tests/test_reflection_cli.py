"""Reflected caustics through the ``bake`` command: PHYSICS.md's closed forms on flat water, sun 60°
from vertical (light toward −x): a wall crossing the water facing +x gets S·R(θᵢ)·(n·(−r)) above it
and S·cos θᵢ·T·(n·(−d))/|d.z| below; a canopy wholly above the water facing down, S·R(θᵢ)·cos θᵢ.
The canopy is named (a mesh wholly above the water is a receiver only when named or given the role);
``--no-reflections`` leaves the wall's light under the water untouched (the same bits) and the
canopy, not named, is an occluder."""

import json
import math

import numpy as np
import pytest
from fuzz.contract import read_exr
from test_reflection_pipeline import IOR, SIZE, STRENGTH, TILT, WALL_SCENE, closed_forms

from conftest import run_blender

pytestmark = pytest.mark.blender

SCENE = WALL_SCENE + """
import sys
bpy.ops.mesh.primitive_plane_add(size=0.6, location=(-1.0, 1.6, 1.0), rotation=(math.pi, 0.0, 0.0))
bpy.context.active_object.name = "Canopy"
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[sys.argv.index('--') + 1])
"""


def wall_heights():
    """(SIZE, SIZE, 2): the lowest and highest world height over each texel of the wall (Blender's
    plane UVs: v runs along the plane's local y, the wall's height from 1.5 m down to −0.5 m)."""
    edges = np.linspace(0.0, 1.0, SIZE + 1)
    top = 1.5 - 2.0 * edges[:-1]  # u along local x = world −z after the 90° turn about y
    low, high = np.minimum(top, top - 2.0 / SIZE), np.maximum(top, top - 2.0 / SIZE)
    return np.broadcast_to(low[None, :], (SIZE, SIZE)), np.broadcast_to(high[None, :], (SIZE, SIZE))


@pytest.fixture(scope="module")
def bakes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reflection_cli")
    blend = folder / "wall.blend"
    made = run_blender("-b", "--python-expr", SCENE, "--", blend)
    assert made.returncode == 0, made.stderr
    out = {}
    for name, extra in (("on", ("--receivers", "Wall,Canopy")), ("off", ("--no-reflections",))):
        out[name] = folder / name
        baked = run_blender("--command", "caustic_volumes", "bake", blend, "--frames", "1", "--out", out[name],
                            "--resolution", str(SIZE), "--backend", "cpu", "--normals", "mesh", "--ior", str(IOR),
                            *extra)
        assert baked.returncode == 0, baked.stdout + baked.stderr
    return out


def _sides(image):
    """(texels wholly above the water past the dark band the wall's 5 cm gap leaves, wholly below)."""
    low, high = wall_heights()
    above = low > 0.05 / math.tan(TILT) + 1e-3
    below = high < -0.05 / math.tan(math.asin(math.sin(TILT) / IOR)) - 1e-3
    assert above.sum() > 0.3 * image[..., 0].size and below.sum() > 0.1 * image[..., 0].size
    return above, below


def test_bake_lights_the_wall_above_the_water_with_reflected_light(bakes):
    e_above, e_below = closed_forms()
    wall = read_exr(bakes["on"] / "Wall" / "0001.exr")[..., 0]
    above, below = _sides(wall)
    assert np.allclose(wall[above], e_above, rtol=0.01)
    assert np.allclose(wall[below], e_below, rtol=0.01)
    canopy = read_exr(bakes["on"] / "Canopy" / "0001.exr")[..., 0]
    reflected_share = e_above / (STRENGTH * math.sin(TILT))  # R(θᵢ)
    lit = canopy > 0.5 * canopy.max()
    assert lit.mean() > 0.5
    assert np.allclose(canopy[lit], STRENGTH * reflected_share * math.cos(TILT), rtol=0.01)
    record = json.loads((bakes["on"] / "bake.json").read_text())["frames"][0]
    assert record["passes"]["reflections"].startswith("receivers above the water: ")


def test_no_reflections_keeps_the_light_under_the_water_bit_for_bit(bakes):
    on = read_exr(bakes["on"] / "Wall" / "0001.exr")
    off = read_exr(bakes["off"] / "Wall" / "0001.exr")
    above, below = _sides(off[..., 0])
    assert np.array_equal(on[below], off[below])
    assert not off[above].any()
    report = json.loads((bakes["off"] / "bake.json").read_text())
    assert report["receivers"] == ["Wall"] and report["frames"][0]["passes"]["reflections"] == \
        "skipped: reflections are off"
