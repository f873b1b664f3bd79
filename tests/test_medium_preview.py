"""Light shafts in the live preview (issue 23), through the snapshot operator users press, in-process.

Scene: flat water (4 m, z = 0), a sun of 2 W/m² 30° from vertical, a wall receiver at x = −1.5
facing +x, the water's material a Principled Volume (white, density σ_s: σ_a = 0, g = 0) and an
orthographic camera 0.5 m under the water looking along −x at the wall from x = 1.9 (the scene of
tests/test_medium_cli.py). Reference: PHYSICS.md's single scattering along a horizontal view ray,
L = σ_s·p·E⊥·e^{−σ_t·h/cos θₜ}·(e^{−σ_t·s₀} − e^{−σ_t·s₁})/σ_t per pixel row (depth h), the lit
water starting h·tan θₜ in from the water's edge x = 2, the ray ending at the wall (s₁ = 3.4 m).
"""

import importlib
import math

import numpy as np
import pytest
from test_bake_cli import read_exr
from test_optics import fresnel_angles

from conftest import flat_board_scene

pytestmark = pytest.mark.blender

STRENGTH, TILT, IOR = 2.0, math.radians(30.0), 1.333
N = 24  # pixels a side
ORTHO, EYE_X, DEPTH, WALL_X, EDGE_X = 0.2, 1.9, 0.5, -1.5, 2.0


def ext(name):
    return importlib.import_module(f"caustic_volumes.{name}")


def wall_scene(sigma_s):
    """The scene of the module docstring, σ_s = ``sigma_s`` 1/m (0: no volume on the water)."""
    import bpy

    scene = flat_board_scene()
    bpy.data.objects.remove(scene.objects["Board"])
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(WALL_X, 0.0, -0.5), rotation=(0.0, math.pi / 2, 0.0))
    wall = bpy.context.active_object
    wall.name, wall.scale = "Wall", (0.5, 1.0, 1.0)  # z from −1 to 0, normal +x
    if sigma_s:
        material = bpy.data.materials.new("Hazy")
        if bpy.app.version < (5, 0, 0):
            material.use_nodes = True
        tree = material.node_tree
        volume = tree.nodes.new("ShaderNodeVolumePrincipled")
        volume.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        volume.inputs["Density"].default_value = sigma_s
        volume.inputs["Absorption Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        output = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
        tree.links.new(volume.outputs[0], output.inputs["Volume"])
        scene.objects["Water"].data.materials.append(material)
    camera = bpy.data.objects.new("Side", bpy.data.cameras.new("Side"))
    camera.data.type, camera.data.ortho_scale = "ORTHO", ORTHO
    camera.data.clip_start, camera.data.clip_end = 0.01, 20.0
    camera.location, camera.rotation_euler = (EYE_X, 0.0, -DEPTH), (math.pi / 2, 0.0, math.pi / 2)
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.caustic_volumes.ior = IOR
    scene.caustic_volumes.reflections = False
    bpy.context.view_layer.update()
    return scene


def closed_form(sigma):
    """(N,) the shafts' radiance of each pixel row (bottom row first), W·m⁻²·sr⁻¹."""
    t, theta_t = fresnel_angles(TILT, IOR)
    e_normal = STRENGTH * math.cos(TILT) * t / math.cos(theta_t)  # flux density across the beams, W/m²
    depth = DEPTH + ORTHO * ((np.arange(N) + 0.5) / N - 0.5) * -1.0  # row 0 is the lowest: deepest
    s0 = EYE_X - (EDGE_X - depth * math.tan(theta_t))
    s1 = EYE_X - WALL_X
    along = (np.exp(-sigma * s0) - np.exp(-sigma * s1)) / sigma
    return sigma / (4 * math.pi) * e_normal * np.exp(-sigma * depth / math.cos(theta_t)) * along


def snapshot(path):
    import bpy

    assert bpy.ops.caustics.preview_snapshot(filepath=str(path), width=N, height=N) == {"FINISHED"}
    return read_exr(path).astype(np.float64)


@pytest.fixture
def stop_preview(extension):
    yield
    ext("addon.ui.viewport").controller.stop()


@pytest.mark.gpu
def test_snapshot_shafts_against_single_scattering_and_toggle_off_is_todays_image(stop_preview, tmp_path,
                                                                                  monkeypatch):
    """The snapshot operator with Light Shafts on minus off is, per pixel, the closed form within 0.2%
    (σ_s 0.05 /m); Shaft Strength 2 doubles it; off, the shaft pass never runs and the image is the
    clear water's to the byte (the preview's receivers are not dimmed by the medium: the screen
    pass has none, docs/medium.md), the wall's caustics unchanged."""
    sigma = 0.05
    wall_scene(0.0)
    clear = snapshot(tmp_path / "clear.exr")
    scene = wall_scene(sigma)
    props = scene.caustic_volumes
    assert props.preview_shafts and props.shaft_strength == 1.0  # on by default
    on = snapshot(tmp_path / "on.exr")
    props.shaft_strength = 2.0
    doubled = snapshot(tmp_path / "doubled.exr")
    props.shaft_strength = 1.0
    props.preview_shafts = False
    shafts = ext("addon.gpu_backend.shafts")

    def refuse(*_args, **_kwargs):
        raise AssertionError("the shaft pass ran with Light Shafts off")

    monkeypatch.setattr(shafts.ShaftPass, "render", refuse)
    off = snapshot(tmp_path / "off.exr")
    assert np.array_equal(off, clear)
    assert clear.min() > 0.0  # every pixel sees the lit wall
    expected = closed_form(sigma)
    shaft = on - off
    # measured 5e-4: the rays are counted from the near plane, 1 cm (clip start) in front of the camera
    assert np.allclose(shaft, expected[:, None, None], rtol=2e-3), (shaft[:, N // 2, 0], expected)
    assert np.allclose(doubled - off, 2 * shaft, rtol=1e-5, atol=1e-9)


@pytest.mark.gpu
def test_interactive_shafts_at_the_preview_scale(stop_preview):
    """While the view moves the shafts are drawn at the preview scale and upsampled (bilinear): the
    mean within 0.1% of the full-resolution shafts, a linear-in-depth picture within 0.5% per pixel
    (measured 2e-7 and 8e-4)."""
    import bpy

    viewport = ext("addon.ui.viewport")
    resources = ext("addon.gpu_backend.resources")
    scene = wall_scene(0.05)
    scene.caustic_volumes.preview_scale = 0.5
    depsgraph = bpy.context.evaluated_depsgraph_get()
    view_matrix, projection = viewport.camera_matrices(scene.camera, depsgraph, N, N)
    images = {}
    for quality in (viewport.FULL, viewport.INTERACTIVE):
        for toggle in (True, False):
            scene.caustic_volumes.preview_shafts = toggle
            renderer = viewport.PreviewRenderer()
            offscreen = resources.offscreen(N, N)
            try:
                stats = viewport.draw_offscreen(offscreen, scene, depsgraph, view_matrix, projection, renderer,
                                                quality=quality)
                images[quality, toggle] = viewport.read_offscreen(offscreen)[:, :, :3].astype(np.float64)
            finally:
                offscreen.free()
                renderer.free()
            assert ("shafts" in stats.timing) == toggle and stats.quality == quality
    full = images[viewport.FULL, True] - images[viewport.FULL, False]
    fast = images[viewport.INTERACTIVE, True] - images[viewport.INTERACTIVE, False]
    assert abs(fast.mean() / full.mean() - 1.0) < 1e-3
    assert np.allclose(fast, full, rtol=5e-3)


def test_shaft_rows_are_the_panels_and_keep_the_water_lit(stop_preview):
    """CPU (both legs): Light Shafts and Shaft Strength are panel rows no command takes; with them on
    in a scattering water the preview's frame state keeps the beams that reach no receiver (they
    light the water the shafts are seen in), off (or in clear water) it is today's state."""
    schema = ext("addon.blender.settings_schema")
    rows = {row.name: row for row in schema.FIELDS}
    for name in ("preview_shafts", "shaft_strength"):
        assert rows[name].panel is not None and rows[name].commands == () and rows[name].flag is None
        assert all(name not in (r.name for r in schema.fields_of(c)) for c in (*schema.COMMANDS, "scene"))
    import bpy

    viewport = ext("addon.ui.viewport")
    counts = {}
    for sigma in (0.0, 0.05):
        scene = wall_scene(sigma)
        for toggle in (True, False):
            scene.caustic_volumes.preview_shafts = toggle
            renderer = viewport.PreviewRenderer()
            state = renderer.frame_state(scene, bpy.context.evaluated_depsgraph_get())
            assert state is not None, renderer.status
            counts[sigma, toggle] = len(state.beams)
            renderer.free()
    assert counts[0.05, True] > counts[0.05, False] == counts[0.0, True] == counts[0.0, False] > 0


@pytest.mark.gpu
def test_stopping_the_preview_frees_the_shaft_pass(stop_preview):
    """The live preview drawing shafts (a scattering water), then STOP: as many GPU objects alive as
    before it started (the shaft pass's targets, its ends' G-buffer and batch, the blit's program)."""
    import bpy
    from test_viewport import live_gpu_objects

    viewport = ext("addon.ui.viewport")
    resources = ext("addon.gpu_backend.resources")
    scene = wall_scene(0.05)
    ext("addon.gpu_backend").free()
    before = live_gpu_objects()
    bpy.ops.caustics.preview(action="START")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    view_matrix, projection = viewport.camera_matrices(scene.camera, depsgraph, N, N)
    offscreen = resources.offscreen(N, N)
    try:
        stats = viewport.draw_offscreen(offscreen, scene, depsgraph, view_matrix, projection,
                                        viewport.controller.renderer)
        assert "shafts" in stats.timing and viewport.read_offscreen(offscreen).max() > 0
    finally:
        offscreen.free()
    assert live_gpu_objects() > before
    bpy.ops.caustics.preview(action="STOP")
    del stats
    assert live_gpu_objects() == before
