"""Bakes in materials (``link`` / ``unlink``, ``addon/blender/materials.py``) on the demo pool.

The pool (``examples/pool_scene.py``) is baked on the CPU (64², frames 1-2) and linked with the
``link`` command; the tests read the saved file back, link it a second time, render it with
Cycles from a top camera and compare the floor's pixels with R·E/(π·η²) computed here from the
bake's own EXR (bilinear at each pixel's UV, the floor's UV map fitted from its vertices), then
unlink it. Materials the receivers already had (shared, texture-fed, empty slots) are checked in
this process.
"""

import math
import shutil

import numpy as np
import pytest
from test_bake_cli import read_exr

from conftest import REPO_ROOT, run_blender

pytestmark = pytest.mark.blender

IOR = 1.333
ALBEDO = 0.8  # a new Principled BSDF's base colour
RECEIVERS = ("PoolFloor", "WallNorth", "WallSouth", "WallEast", "WallWest", "Sphere", "Box")
OURS = {"NodeFrame", "ShaderNodeUVMap", "ShaderNodeTexImage", "ShaderNodeVectorMath", "ShaderNodeEmission",
        "ShaderNodeAddShader"}
WIDTH, HEIGHT = 96, 72


def cli(*args):
    result = run_blender("--command", "caustic_volumes", *args)
    assert result.returncode == 0, result.stdout + result.stderr
    return result


@pytest.fixture(scope="module")
def pool(tmp_path_factory):
    """(pool.blend, bake folder, linked.blend, the link command's output)."""
    folder = tmp_path_factory.mktemp("pool")
    scene, bake_dir, linked = folder / "pool.blend", folder / "bake", folder / "linked.blend"
    built = run_blender("-b", "--python", REPO_ROOT / "examples/pool_scene.py", "--", "--out", scene)
    assert built.returncode == 0, built.stderr
    cli("bake", scene, "--frames", "1-2", "--out", bake_dir, "--backend", "cpu", "--resolution", "64",
        "--no-previews")
    result = cli("link", scene, "--bake", bake_dir, "--save-as", linked)
    return scene, bake_dir, linked, result.stdout


def open_file(path):
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(path))
    return bpy.context.scene


def ours(tree):
    return [node for node in tree.nodes if node.get("caustic_volumes")]


def link_structure(tree):
    return sorted((link.from_node.name, link.from_socket.identifier, link.to_node.name, link.to_socket.identifier)
                  for link in tree.links)


def test_link_adds_one_framed_node_group_per_receiver(pool):
    """Each receiver (none had a material) gets one new Principled material with one "Caustic Volumes"
    frame: UV Map → image sequence (Non-Color, frames 1-2 at scene frames 1-2) → × albedo → Emission of
    strength 1/(π·η²) (the camera is above the water) → Add Shader with the Principled BSDF → Output."""
    _scene, bake_dir, linked, output = pool
    assert "emission strength 0.179139 = 1/(π·η²), η = 1.333" in output
    assert "does not record the UV map" not in output  # bake.json's uv_maps says which was baked
    scene = open_file(linked)
    for name in RECEIVERS:
        obj = scene.objects[name]
        (slot,) = obj.material_slots
        tree = slot.material.node_tree
        assert slot.material.get("caustic_volumes")["created"] == "appended"
        added = ours(tree)
        assert sorted(n.bl_idname for n in added) == sorted(OURS)
        (frame,) = [n for n in added if n.bl_idname == "NodeFrame"]
        assert frame.label == "Caustic Volumes" and all(n.parent == frame for n in added if n is not frame)
        nodes = {n.bl_idname: n for n in added}
        image = nodes["ShaderNodeTexImage"].image
        assert image.source == "SEQUENCE" and image.colorspace_settings.name == "Non-Color"
        assert image.filepath == str(bake_dir / name / "0001.exr")
        sequence = nodes["ShaderNodeTexImage"].image_user
        assert (sequence.frame_start, sequence.frame_duration, sequence.frame_offset) == (1, 2, 0)
        assert sequence.use_auto_refresh
        assert nodes["ShaderNodeUVMap"].uv_map == "UVMap"
        assert nodes["ShaderNodeEmission"].inputs["Strength"].default_value == pytest.approx(1 / (math.pi * IOR**2))
        assert tuple(nodes["ShaderNodeVectorMath"].inputs[1].default_value) == pytest.approx((ALBEDO,) * 3)
        output_node = tree.get_output_node("ALL")
        add = nodes["ShaderNodeAddShader"]
        assert output_node.inputs["Surface"].links[0].from_node == add
        assert add.inputs[0].links[0].from_node.bl_idname == "ShaderNodeBsdfPrincipled"
        assert add.inputs[1].links[0].from_node == nodes["ShaderNodeEmission"]


def test_second_link_after_reload_adds_nothing(pool, tmp_path):
    """link on the saved, linked file (in place) leaves every material's nodes and links as they were,
    and adds no material or image."""
    _scene, bake_dir, linked, _ = pool
    again = tmp_path / "again.blend"
    shutil.copy(linked, again)

    def inventory(path):
        import bpy

        scene = open_file(path)
        trees = {o.name: [(n.bl_idname, n.label) for n in o.material_slots[0].material.node_tree.nodes]
                 for o in scene.objects if o.name in RECEIVERS}
        links = {o.name: len(o.material_slots[0].material.node_tree.links)
                 for o in scene.objects if o.name in RECEIVERS}
        return trees, links, sorted(m.name for m in bpy.data.materials), sorted(i.name for i in bpy.data.images)

    before = inventory(again)
    cli("link", again, "--bake", bake_dir)
    after = inventory(again)
    assert after == before
    assert sum(len(nodes) for nodes in after[0].values()) == len(RECEIVERS) * (len(OURS) + 2)


def bilinear(texture, uv):
    """``texture`` (H, W, 3) at UVs (…, 2) with texel (i, j) centred at ((i+½)/W, (j+½)/H), clamped at the edges."""
    height, width, _ = texture.shape
    x = np.clip(uv[..., 0] * width - 0.5, 0, width - 1)
    y = np.clip(uv[..., 1] * height - 0.5, 0, height - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, width - 1), np.minimum(y0 + 1, height - 1)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    return ((texture[y0, x0] * (1 - fx) + texture[y0, x1] * fx) * (1 - fy)
            + (texture[y1, x0] * (1 - fx) + texture[y1, x1] * fx) * fy)


def floor_uv_of_pixels(scene):
    """UVs (H, W, 2) of the floor point at each pixel centre of the top orthographic camera."""
    floor = scene.objects["PoolFloor"]
    mesh = floor.data
    xy = np.array([(floor.matrix_world @ mesh.vertices[loop.vertex_index].co).xy for loop in mesh.loops])
    uv = np.array([mesh.uv_layers.active.data[loop.index].uv[:] for loop in mesh.loops])
    affine, *_ = np.linalg.lstsq(np.c_[xy, np.ones(len(xy))], uv, rcond=None)  # a plane's UVs are affine in xy
    half_width, half_height = 2.0, 2.0 * HEIGHT / WIDTH  # ortho_scale 4 spans the width
    i, j = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    x = -half_width + (i + 0.5) * 2 * half_width / WIDTH
    y = -half_height + (j + 0.5) * 2 * half_height / HEIGHT
    return np.stack([x, y, np.ones_like(x)], axis=-1) @ affine


def render_floor(path, out, frame, floor_only=False):
    """Cycles (CPU, 16 samples, direct light only) of ``path`` at ``frame`` from a top orthographic camera
    seeing only the floor (everything else still renders: it lights and shadows the floor, but is
    hidden from camera rays). ``floor_only``: everything else hidden, and every pixel sampled at its
    centre (pixel filter 0.01 px). Returns (pixels, floor UVs)."""
    import bpy

    scene = open_file(path)
    camera = bpy.data.objects.new("TopCamera", bpy.data.cameras.new("TopCamera"))
    camera.data.type, camera.data.ortho_scale = "ORTHO", 4.0
    camera.location = (0.0, 0.0, 3.0)
    scene.collection.objects.link(camera)
    scene.camera = camera
    for obj in scene.objects:
        if obj.name not in ("PoolFloor", camera.name):
            obj.visible_camera = False
            obj.hide_render = floor_only
    scene.render.engine = "CYCLES"
    scene.cycles.device, scene.cycles.samples, scene.cycles.use_denoising = "CPU", 16, False
    scene.cycles.max_bounces = 0
    if floor_only:
        scene.cycles.filter_width = 0.01
    return render_still(scene, out, frame)


def render_still(scene, out, frame):
    """Render ``frame`` of ``scene`` (its engine set up) at WIDTH × HEIGHT into the float32 EXR ``out``;
    returns (pixels, each pixel's floor UV)."""
    import bpy

    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = WIDTH, HEIGHT, 100
    scene.render.image_settings.file_format, scene.render.image_settings.color_depth = "OPEN_EXR", "32"
    scene.render.filepath = str(out)
    scene.frame_set(frame)
    bpy.ops.render.render(write_still=True)
    return read_exr(out), floor_uv_of_pixels(scene)


def correlation(a, b):
    """Pearson correlation of two images' channel sums over the inner pixels (0 for a constant image)."""
    a, b = a[1:-1, 1:-1].sum(-1).ravel(), b[1:-1, 1:-1].sum(-1).ravel()
    if a.std() == 0.0 or b.std() == 0.0:
        return 0.0
    return float(np.corrcoef(a, b)[0, 1])


def test_cycles_render_shows_the_caustics_where_the_bake_has_them(pool, tmp_path):
    """At each frame, the rendered floor correlates with that frame's bake (r ≥ 0.95) and less with the
    other frame's (by ≥ 0.1: the sequence's frame offset is right); alone and sampled at pixel centres,
    the floor's radiance is R·E/(π·η²) at each pixel's UV (mean within 1%, rel-L1 ≤ 2%).
    The same render without link: a black floor (Cycles renders no caustics through the water), r = 0."""
    scene_path, bake_dir, linked, _ = pool
    expected = {f: ALBEDO * read_exr(bake_dir / "PoolFloor" / f"{f:04d}.exr") / (math.pi * IOR**2) for f in (1, 2)}
    scores = {}
    for frame, other in ((1, 2), (2, 1)):
        pixels, uv = render_floor(linked, tmp_path / f"linked{frame}.exr", frame)
        scores[frame] = tuple(correlation(pixels, bilinear(expected[f], uv)) for f in (frame, other))
    print("correlation (own frame, other frame):", scores)
    for own, other in scores.values():
        assert own >= 0.95 and own - other >= 0.1, scores
    alone, uv = render_floor(linked, tmp_path / "alone.exr", 2, floor_only=True)
    reference = bilinear(expected[2], uv)[1:-1, 1:-1]
    print("floor alone: mean ratio", alone[1:-1, 1:-1].mean() / reference.mean(),
          "rel-L1", np.abs(alone[1:-1, 1:-1] - reference).mean() / reference.mean())
    assert alone[1:-1, 1:-1].mean() / reference.mean() == pytest.approx(1.0, abs=0.01)
    assert np.abs(alone[1:-1, 1:-1] - reference).mean() / reference.mean() <= 0.02
    plain, uv = render_floor(scene_path, tmp_path / "plain.exr", 2)
    assert plain.max() < 1e-3 * reference.mean() and correlation(plain, bilinear(expected[2], uv)) < 0.2


def test_unlink_restores_the_scene(pool, tmp_path):
    """unlink (CLI) removes every node, material and image link added: the pool is as built."""
    import bpy

    _scene, _bake_dir, linked, _ = pool
    restored = tmp_path / "restored.blend"
    result = cli("unlink", linked, "--save-as", restored)
    assert "removed the bakes from 7 material(s)" in result.stdout
    scene = open_file(restored)
    assert all(not scene.objects[name].material_slots for name in RECEIVERS)
    water = {m.name for m in scene.objects["Water"].data.materials}  # the pool's own glass water
    assert not [m for m in bpy.data.materials if m.users and m.name not in water]
    assert not [i for i in bpy.data.images if i.users]


def test_existing_materials_are_kept_and_restored(pool):
    """A material of the receiver's own is edited in place (a texture-fed base colour feeds the product),
    a material shared by two walls is copied for one so that each has its own, an empty slot gets a new
    material, a Diffuse BSDF's colour is the albedo; unlink restores every link, slot and material."""
    import bpy

    from addon.blender.materials import link_bakes, unlink_bakes

    scene_path, bake_dir, _linked, _ = pool
    scene = open_file(scene_path)
    tiles = bpy.data.materials.new("Tiles")
    if tiles.node_tree is None:
        tiles.use_nodes = True
    principled = tiles.node_tree.nodes["Principled BSDF"]
    colour = tiles.node_tree.nodes.new("ShaderNodeRGB")
    tiles.node_tree.links.new(colour.outputs[0], principled.inputs["Base Color"])
    scene.objects["Sphere"].data.materials.append(tiles)
    paint = bpy.data.materials.new("Paint")
    if paint.node_tree is None:
        paint.use_nodes = True
    diffuse = paint.node_tree.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (0.2, 0.4, 0.6, 1.0)
    paint.node_tree.links.new(diffuse.outputs[0], paint.node_tree.get_output_node("ALL").inputs["Surface"])
    for wall in ("WallNorth", "WallSouth"):
        scene.objects[wall].data.materials.append(paint)
    scene.objects["WallEast"].data.materials.append(None)
    before = {m.name: link_structure(m.node_tree) for m in (tiles, paint)}

    report = link_bakes(scene, str(bake_dir), through_water=False)
    assert report.strength == pytest.approx(1 / math.pi) and not report.through_water
    assert scene.objects["Sphere"].material_slots[0].material == tiles
    product = next(n for n in ours(tiles.node_tree) if n.bl_idname == "ShaderNodeVectorMath")
    assert product.inputs[1].links[0].from_node == colour
    north, south = (scene.objects[w].material_slots[0].material for w in ("WallNorth", "WallSouth"))
    assert north.name == "Paint (WallNorth)" and north.get("caustic_volumes")["copy_of"] == paint
    assert south == paint  # once North has its copy, Paint is South's alone: edited in place
    for material, wall in ((north, "WallNorth"), (south, "WallSouth")):
        nodes = {n.bl_idname: n for n in ours(material.node_tree)}
        assert tuple(nodes["ShaderNodeVectorMath"].inputs[1].default_value) == pytest.approx((0.2, 0.4, 0.6))
        assert nodes["ShaderNodeTexImage"].image.filepath == str(bake_dir / wall / "0001.exr")
    filled = scene.objects["WallEast"].material_slots[0].material
    assert filled.get("caustic_volumes")["created"] == "filled"
    filled_name = filled.name

    unlink_bakes(scene)
    assert {m.name: link_structure(m.node_tree) for m in (tiles, paint)} == before
    assert ours(tiles.node_tree) == [] and "caustic_volumes" not in tiles
    assert [scene.objects[w].material_slots[0].material for w in ("WallNorth", "WallSouth")] == [paint, paint]
    assert scene.objects["WallEast"].material_slots[0].material is None
    assert ours(paint.node_tree) == [] and "caustic_volumes" not in paint
    assert "Paint (WallNorth)" not in bpy.data.materials and filled_name not in bpy.data.materials


OPERATOR_SCRIPT = """
import bpy, sys
bake, scene_file = sys.argv[sys.argv.index('--') + 1:]
bpy.ops.wm.open_mainfile(filepath=scene_file)
scene = bpy.context.scene
scene.caustic_volumes.output_dir = bake
print('LINK', bpy.ops.caustics.link_bakes(), sum(1 for m in bpy.data.materials if m.get('caustic_volumes')))
print('UNLINK', bpy.ops.caustics.unlink_bakes(),
      sum(1 for o in scene.objects if o.material_slots and o.name != 'Water'))
scene.caustic_volumes.output_dir = bake + '/nothing-here'
try:
    bpy.ops.caustics.link_bakes()
except RuntimeError as error:
    print('MISSING', error)
"""


def test_operators_link_and_unlink(pool):
    """The panel's operators: link the bake in the output folder (7 materials made), unlink them all,
    and report a folder without a bake as an error."""
    _scene, bake_dir, _linked, _ = pool
    result = run_blender("-b", "--python-expr", OPERATOR_SCRIPT, "--", bake_dir, pool[0])
    assert result.returncode == 0, result.stdout + result.stderr
    assert "LINK {'FINISHED'} 7" in result.stdout and "UNLINK {'FINISHED'} 0" in result.stdout
    assert "MISSING Error: no bake in" in result.stdout and "bake.json is missing" in result.stdout


@pytest.mark.parametrize("damage, message", [
    ("no bake", "bake.json is missing"),
    ("no image", "PoolFloor: its baked image"),
])
def test_link_refuses_a_missing_bake(pool, tmp_path, damage, message):
    """A folder without bake.json, or a bake missing a receiver's image: exit 1 with one line naming
    the problem, and the scene file is not rewritten."""
    scene_path, bake_dir = pool[0], tmp_path / "bake"
    if damage == "no image":
        shutil.copytree(pool[1], bake_dir)
        (bake_dir / "PoolFloor" / "0001.exr").unlink()
    else:
        bake_dir.mkdir()
    stamp = scene_path.stat().st_mtime_ns
    result = run_blender("--command", "caustic_volumes", "link", scene_path, "--bake", bake_dir)
    assert result.returncode == 1 and message in result.stderr and "Traceback" not in result.stderr
    assert scene_path.stat().st_mtime_ns == stamp
