"""`bake --volume` and `link` through the command line (issue 23), on tests/scenes' flat water (a sun of
2 W/m² 30° from vertical, colour (1, 0.9, 0.8), floor 1 m down, a wall at x = −1.5 facing +x).

References: the grid read back with Blender's own ``openvdb`` module against the analytic fluence
E⊥·colour·e^{−σ_t·depth/cos θₜ} (PHYSICS.md), its ``scatter`` grid against σ_s/(4π) times it; the
linked Volume object rendered by Cycles from a camera 0.5 m under the water looking along −x at
the wall against the closed form k·σ_s/(4π)·E⊥·e^{−σ_t·h/cos θₜ}·(s₁ − s₀) (an emission-only
volume: Cycles attenuates nothing here); and the refusal when ``openvdb`` is missing."""

import json
import math

import numpy as np
import pytest
from test_bake_cli import scenes  # noqa: F401
from test_optics import fresnel_angles

from conftest import run_blender
from helpers import IOR

pytestmark = pytest.mark.blender

STRENGTH, TILT, COLOUR = 2.0, math.radians(30.0), np.array([1.0, 0.9, 0.8])
SIGMA_A, SIGMA_S = np.array([0.45, 0.07, 0.02]), 0.05
VOXEL = 0.1


def cli(*args):
    return run_blender("--command", "caustic_volumes", *map(str, args), timeout=600)


def e_normal():
    t, theta_t = fresnel_angles(TILT, IOR)
    return STRENGTH * math.cos(TILT) * t / math.cos(theta_t), theta_t


def openvdb():
    from addon.blender.vdb import openvdb_module

    module = openvdb_module()
    assert module is not None, "Blender's openvdb module is missing"
    return module


@pytest.fixture(scope="module")
def volume_bake(scenes, tmp_path_factory):  # noqa: F811
    out = tmp_path_factory.mktemp("volume")
    result = cli("bake", scenes / "flat.blend", "--frames", "1-2", "--out", out, "--resolution", "8",
                 "--backend", "cpu", "--volume", "--volume-voxel", VOXEL, "--absorption", "0.45,0.07,0.02",
                 "--scattering", SIGMA_S)
    assert result.returncode == 0, result.stdout + result.stderr
    return out


def test_bake_volume_grid_is_the_analytic_fluence(volume_bake):
    """`bake --volume`: bake.json records frame 1's file; read back with openvdb, every voxel in the
    lit water away from its edges, the wall and the floor is the analytic fluence per channel within
    1e-5 (float32), none exceeds it, ``scatter`` is σ_s/(4π) × ``fluence``, and the wall shadows the
    water behind it (the beams' corners fade across a beam, so the mean, not every voxel, is dark);
    frame 2 (the same inputs) links frame 1's file under its own name."""
    vdb = openvdb()
    record = json.loads((volume_bake / "bake.json").read_text())
    entry = record["frames"][0]["volume"]
    assert entry["grids"] == ["fluence", "scatter"] and entry["voxel_m"] == VOXEL
    assert record["frames"][1]["volume"]["vdb"].endswith("0002.vdb") and (volume_bake / "volume/0002.vdb").is_file()
    path = str(volume_bake / "volume" / "0001.vdb")
    shape = tuple(entry["shape"])
    grids = {}
    for name in ("fluence", "scatter"):
        grid = vdb.read(path, name)
        values = np.zeros((*shape, 3), np.float32)
        grid.copyToArray(values, ijk=(0, 0, 0))
        grids[name] = values.astype(np.float64).reshape(-1, 3)
    ii, jj, kk = (a.ravel() for a in np.meshgrid(*map(np.arange, shape), indexing="ij"))
    centres = np.array([grid.transform.indexToWorld((int(i), int(j), int(k))) for i, j, k in zip(ii, jj, kk)])
    e, theta_t = e_normal()
    depth = -centres[:, 2]
    x_surface = centres[:, 0] + depth * math.tan(theta_t)  # where the light at the voxel entered the water
    inner = ((np.abs(x_surface) < 1.85) & (np.abs(centres[:, 1]) < 1.85) & (centres[:, 0] > -1.0)
             & (depth > 0.02) & (depth < 0.95))
    assert inner.sum() > 2000
    expected = e * COLOUR[None, :] * np.exp(-np.outer(depth, SIGMA_A + SIGMA_S) / math.cos(theta_t))
    fluence = grids["fluence"]
    assert np.allclose(fluence[inner], expected[inner], rtol=1e-5)
    assert np.all(fluence <= np.where(depth[:, None] > 0, expected, 0.0) * (1 + 1e-5) + 1e-7)
    assert np.allclose(grids["scatter"], fluence * SIGMA_S / (4 * math.pi), rtol=1e-5, atol=1e-9)
    # the wall's shadow: voxels whose light crossed the wall's plane x = −1.5 in the middle of it
    crossing = depth - (-1.5 - centres[:, 0]) / math.tan(theta_t)
    behind_wall = (centres[:, 0] < -1.55) & (np.abs(centres[:, 1]) < 0.25) & (crossing > 0.3) & (crossing < 0.7)
    ratio = fluence[behind_wall, 0] / expected[behind_wall, 0]
    assert behind_wall.sum() > 5 and ratio.mean() < 0.25 and ratio.min() == 0.0  # measured 0.10 and 0 (30 voxels)


RENDER = """
import bpy, sys, math
args = sys.argv[sys.argv.index('--') + 1:]
bpy.ops.wm.open_mainfile(filepath=args[0])
scene = bpy.context.scene
volume = bpy.data.objects['Caustic Volume']
volume.data.grids.load()
print('GRIDS', sorted(g.name for g in volume.data.grids), volume.data.filepath)
camera = bpy.data.cameras.new('Side')
camera.type, camera.ortho_scale, camera.clip_start, camera.clip_end = 'ORTHO', 0.2, 0.01, 20.0
obj = bpy.data.objects.new('Side', camera)
scene.collection.objects.link(obj)
obj.location, obj.rotation_euler = (1.9, 0.0, -0.5), (math.pi / 2, 0.0, math.pi / 2)
scene.camera = obj
for name in ('Water', 'Floor', 'Wall'):
    bpy.data.objects[name].hide_render = name != 'Wall'
wall = bpy.data.objects['Wall']
black = bpy.data.materials.new('Black')
if bpy.app.version < (5, 0, 0):
    black.use_nodes = True
tree = black.node_tree
diffuse = tree.nodes.new('ShaderNodeBsdfDiffuse')
diffuse.inputs['Color'].default_value = (0, 0, 0, 1)
tree.links.new(diffuse.outputs[0], next(n for n in tree.nodes if n.type == 'OUTPUT_MATERIAL').inputs['Surface'])
wall.data.materials.clear()
wall.data.materials.append(black)
scene.world = bpy.data.worlds.new('Black')
scene.world.color = (0, 0, 0)
bpy.data.objects['Sun'].hide_render = True
scene.render.engine = 'CYCLES'
scene.cycles.device = 'CPU'
scene.cycles.samples = 32
scene.cycles.use_denoising = False
scene.cycles.volume_step_rate = 0.25
scene.render.resolution_x = scene.render.resolution_y = 48
scene.render.resolution_percentage = 100
scene.render.image_settings.file_format = 'OPEN_EXR'
scene.render.image_settings.color_depth = '32'
scene.view_settings.view_transform = 'Standard'
scene.render.filepath = args[1]
scene.frame_set(1)
bpy.ops.render.render(write_still=True)
"""


def test_link_adds_the_volume_and_cycles_renders_its_shafts(volume_bake, scenes, tmp_path):  # noqa: F811
    """`link` adds the Volume object (the bake's volume/0001.vdb, grids fluence and scatter) and says so;
    Cycles renders it from the camera 0.5 m down looking along −x at a black wall 3.4 m away (the
    water, floor and sun hidden): the mean pixel within 5% of k·σ_s/(4π)·E⊥·e^{−σ_t·h/cos θₜ}·(s₁ − s₀)
    per channel, k = 1 (a camera in the water), s₀ where the lit water starts (measured 0.13%; Cycles
    samples the volume's emission stochastically: 48² pixels × 32 samples leave a 1.2% standard
    error of the mean); `unlink` removes it."""
    from fuzz.contract import read_exr

    linked = tmp_path / "linked.blend"
    result = cli("link", scenes / "flat.blend", "--bake", volume_bake, "--save-as", linked, "--no-through-water")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "its volume as the object 'Caustic Volume'" in result.stdout
    image = tmp_path / "render.exr"
    rendered = run_blender("-b", "--python-expr", RENDER, "--", linked, image, timeout=600)
    assert rendered.returncode == 0, rendered.stdout + rendered.stderr
    assert "GRIDS ['fluence', 'scatter']" in rendered.stdout
    pixels = read_exr(image)[..., :3]
    e, theta_t = e_normal()
    s0, s1 = 1.9 - (2.0 - 0.5 * math.tan(theta_t)), 1.9 + 1.5
    expected = SIGMA_S / (4 * math.pi) * e * COLOUR * np.exp(-(SIGMA_A + SIGMA_S) * 0.5 / math.cos(theta_t)) * (s1 - s0)
    assert np.allclose(pixels.mean(axis=(0, 1)), expected, rtol=0.05), (pixels.mean(axis=(0, 1)), expected)
    unlinked = run_blender("--command", "caustic_volumes", "unlink", linked, "--save-as", tmp_path / "unlinked.blend")
    assert unlinked.returncode == 0, unlinked.stdout + unlinked.stderr
    check = run_blender("-b", tmp_path / "unlinked.blend", "--python-expr",
                        "import bpy; print('LEFT', [o.name for o in bpy.data.objects if o.type == 'VOLUME'], "
                        "len(bpy.data.volumes))")
    assert "LEFT [] 0" in check.stdout, check.stdout + check.stderr


MISSING = """
import sys
sys.modules['openvdb'] = None  # an import of it fails, as in a Blender built without it
args = sys.argv[sys.argv.index('--') + 1:]
cli = next(m for n, m in list(sys.modules.items()) if n.endswith('caustic_volumes.addon.commands.cli'))
print('EXIT', cli.main(['bake', args[0], '--frames', '1', '--out', args[1], '--volume', '--backend', 'cpu']))
"""


def test_bake_volume_refused_without_openvdb(scenes, tmp_path):  # noqa: F811
    """Without Blender's openvdb module (its import made to fail), `bake --volume` is refused before any
    file is written, with one line naming --volume; exit code 1."""
    out = tmp_path / "out"
    result = cli_without_openvdb(scenes / "flat.blend", out)
    assert "EXIT 1" in result.stdout, result.stdout + result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("caustic_volumes: error:")]
    assert len(lines) == 1 and "--volume needs Blender's openvdb Python module" in lines[0], result.stderr
    assert not out.exists() or not any(out.iterdir())


def cli_without_openvdb(blend, out):
    return run_blender("-b", "--python-expr", MISSING, "--", blend, out)


def test_bake_volume_voxel_out_of_range_is_refused_naming_it(scenes, tmp_path):  # noqa: F811
    """`--volume-voxel 0` is refused before the first frame with one line naming the setting."""
    out = tmp_path / "out"
    result = cli("bake", scenes / "flat.blend", "--frames", "1", "--out", out, "--volume", "--volume-voxel", "0")
    assert result.returncode == 1, result.stdout + result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("caustic_volumes: error:")]
    assert len(lines) == 1 and "volume voxel must be a finite number" in lines[0], result.stderr
    assert not out.exists() or not any(out.iterdir())
