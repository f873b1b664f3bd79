"""The water as a medium through the commands users run, on tests/scenes' flat water (a sun of
2 W/m² 30° from vertical, colour (1, 0.9, 0.8), floor 1 m down, a wall at x = −1.5 facing +x).
References: PHYSICS.md's closed forms — absorption exp(−σ_a·L) with L = depth/cos θₜ per channel,
and single scattering along a horizontal view ray, L = σ_s·p·E⊥·e^{−σ_t·h/cos θₜ}·∫ e^{−σ_t·s} ds."""

import math

import numpy as np
import pytest
from fuzz.contract import read_exr
from test_bake_cli import scenes  # noqa: F401
from test_optics import fresnel_angles

from conftest import run_blender
from helpers import IOR

pytestmark = pytest.mark.blender

STRENGTH, TILT, COLOUR = 2.0, math.radians(30.0), np.array([1.0, 0.9, 0.8])
SIGMA = np.array([0.45, 0.07, 0.02])  # 1/m, pure water


def cli(*args):
    return run_blender("--command", "caustic_volumes", *map(str, args), timeout=600)


def floor_clear():
    t, theta_t = fresnel_angles(TILT, IOR)
    return STRENGTH * math.cos(TILT) * t * COLOUR, theta_t


def test_bake_absorption_per_channel(scenes, tmp_path):  # noqa: F811
    """`bake --absorption 0.45,0.07,0.02`: every floor texel, per channel, within 0.5% of the clear
    value × exp(−σ·1 m/cos θₜ), with both integrations."""
    clear, theta_t = floor_clear()
    expected = clear * np.exp(-SIGMA / math.cos(theta_t))
    for integration in ("exact", "points"):
        out = tmp_path / integration
        result = cli("bake", scenes / "flat.blend", "--frames", "1", "--out", out, "--resolution", "8",
                     "--backend", "cpu", "--integration", integration, "--absorption", "0.45,0.07,0.02")
        assert result.returncode == 0, result.stdout + result.stderr
        floor = read_exr(out / "Floor" / "0001.exr")
        assert np.allclose(floor, expected, rtol=5e-3), (integration, floor[0, 0], expected)


MATERIAL = """
import bpy, sys
args = sys.argv[sys.argv.index('--') + 1:]
bpy.ops.wm.open_mainfile(filepath=args[0])
material = bpy.data.materials.new('Murky')
if bpy.app.version < (5, 0, 0):
    material.use_nodes = True
tree = material.node_tree
volume = tree.nodes.new('ShaderNodeVolumeAbsorption')
volume.inputs['Color'].default_value = (0.6, 0.9, 0.97, 1.0)
volume.inputs['Density'].default_value = 1.0
output = next(n for n in tree.nodes if n.type == 'OUTPUT_MATERIAL')
tree.links.new(volume.outputs[0], output.inputs['Volume'])
bpy.data.objects['Water'].data.materials.append(material)
camera = bpy.data.cameras.new('Side')
camera.type, camera.ortho_scale, camera.clip_start, camera.clip_end = 'ORTHO', 0.2, 0.01, 20.0
obj = bpy.data.objects.new('Side', camera)
bpy.context.scene.collection.objects.link(obj)
obj.location, obj.rotation_euler = (1.9, 0.0, -0.5), (1.5707963267948966, 0.0, 1.5707963267948966)
scene = bpy.context.scene
scene.render.resolution_x = scene.render.resolution_y = 16
scene.render.resolution_percentage = 100
bpy.ops.wm.save_as_mainfile(filepath=args[1])
"""


@pytest.fixture(scope="module")
def murky(scenes, tmp_path_factory):  # noqa: F811
    """flat.blend with a Volume Absorption (colour (0.6, 0.9, 0.97), density 1: σ_a = 0.4, 0.1, 0.03
    1/m) on the water's material, and an orthographic camera 0.5 m under the water looking along −x."""
    path = tmp_path_factory.mktemp("murky") / "murky.blend"
    made = run_blender("-b", "--python-expr", MATERIAL, "--", scenes / "flat.blend", path)
    assert made.returncode == 0, made.stderr
    return path


def test_the_water_material_drives_the_absorption(murky, tmp_path):
    """No flag: the water material's Volume Absorption is read (σ_a = ρ·(1 − colour)), the floor is
    the closed form within 0.5% per channel."""
    clear, theta_t = floor_clear()
    expected = clear * np.exp(-np.array([0.4, 0.1, 0.03]) / math.cos(theta_t))
    result = cli("bake", murky, "--frames", "1", "--out", tmp_path, "--resolution", "8", "--backend", "cpu")
    assert result.returncode == 0, result.stdout + result.stderr
    assert np.allclose(read_exr(tmp_path / "Floor" / "0001.exr"), expected, rtol=5e-3)


@pytest.mark.gpu
def test_render_light_shafts_against_single_scattering(murky, tmp_path):
    """`render --pass shafts --absorption 0 --scattering 0.05` from the camera 0.5 m down looking along
    −x at the wall 3.4 m away, σ_s 0.01, 0.02, 0.05 /m: the mean pixel within 3% of the closed form
    (the lit water starts 0.5·tan θₜ in from the water's edge at x = 2), and doubling a small σ_s
    doubles it, less the extra out-scattering (the closed form's ratio within 1%)."""
    t, theta_t = fresnel_angles(TILT, IOR)
    e_normal = STRENGTH * math.cos(TILT) * t / math.cos(theta_t)  # flux density across the beams, W/m²
    depth, s0, s1 = 0.5, 1.9 - (2.0 - 0.5 * math.tan(theta_t)), 1.9 + 1.5
    images, expectations = [], []
    for sigma in (0.01, 0.02, 0.05):
        out = tmp_path / f"shafts{sigma}.exr"
        result = cli("render", murky, "--camera", "Side", "--frame", "1", "--out", out, "--pass", "shafts",
                     "--absorption", "0", "--scattering", str(sigma))
        assert result.returncode == 0, result.stdout + result.stderr
        images.append(read_exr(out))
        along = (math.exp(-sigma * s0) - math.exp(-sigma * s1)) / sigma
        expected = sigma / (4 * math.pi) * e_normal * math.exp(-sigma * depth / math.cos(theta_t)) * along * COLOUR
        expectations.append(expected)
        assert np.allclose(images[-1].mean(axis=(0, 1)), expected, rtol=0.03), (images[-1].mean(axis=(0, 1)),
                                                                               expected)
    ratio = images[1].mean() / images[0].mean()
    assert abs(ratio / (expectations[1].mean() / expectations[0].mean()) - 1.0) < 0.01 and 1.9 < ratio < 2.0
