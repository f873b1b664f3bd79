"""Reflected caustics seen from a camera: ``render`` (the GPU screen passes, the reflected state drawn
through the mirrored view), the preview's snapshot operator, the CPU evaluation of a view's points
(``pipeline.view_irradiance``) and the reflected beams' frustum culling by their own hierarchy.

Scene (as tests/test_reflection_cli.py): flat water (a 4 m grid at z = 0), a 2 m wall at x = −2.05
facing +x from z = −0.5 to 1.5, crossing the water line; a sun of ``STRENGTH`` 60° from vertical,
its light toward −x. An orthographic camera ``Side`` looks at the wall along −x (2.4 m square, its
centre at z = 0.5), so pixel (row j, column i) of a W×W render sees the wall point
y = −1.2 + (i + ½)·2.4/W, z = −0.7 + (j + ½)·2.4/W (rows bottom first). References: PHYSICS.md's closed
forms, S·R(θᵢ)·(n·(−r)) above the water, S·cos θᵢ·T·(n·(−d))/|d.z| below it
(``test_reflection_pipeline.closed_forms``), past the dark bands the wall's 5 cm gap leaves.
"""

import math

import numpy as np
import pytest
from fuzz.contract import read_exr
from test_reflection_pipeline import IOR, STRENGTH, TILT, WALL_SCENE, closed_forms, wall_scene  # noqa: F401 (a fixture)

from conftest import run_blender

pytestmark = pytest.mark.blender

PIXELS = 64
ALBEDO = 0.8  # a receiver without a material

SCENE = WALL_SCENE + f"""
import sys
camera = bpy.data.objects.new("Side", bpy.data.cameras.new("Side"))
camera.data.type = "ORTHO"
camera.data.ortho_scale = 2.4
camera.location = (1.0, 0.0, 0.5)
camera.rotation_euler = (math.radians(90.0), 0.0, math.radians(90.0))  # looks along −x, up +z
bpy.context.scene.collection.objects.link(camera)
bpy.context.scene.camera = camera
bpy.context.scene.render.resolution_x = bpy.context.scene.render.resolution_y = {PIXELS}
bpy.context.scene.render.resolution_percentage = 100
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[sys.argv.index('--') + 1])
"""


def pixel_points(pixels=PIXELS):
    """(y, z) (pixels, pixels) of the wall point each pixel of the camera ``Side`` sees (rows bottom first)."""
    centres = (np.arange(pixels) + 0.5) * 2.4 / pixels
    y, z = np.meshgrid(centres - 1.2, centres - 0.7)
    return y, z


def sides(pixels=PIXELS):
    """(pixels on the wall above the water past the band its 5 cm gap leaves dark, pixels below it)."""
    y, z = pixel_points(pixels)
    on_wall = (np.abs(y) < 0.99) & (z > -0.49) & (z < 1.49)
    above = on_wall & (z > 0.05 / math.tan(TILT) + 1e-3)
    below = on_wall & (z < -0.05 / math.tan(math.asin(math.sin(TILT) / IOR)) - 1e-3)
    return above, below


@pytest.fixture(scope="module")
def wall_blend(tmp_path_factory):
    blend = tmp_path_factory.mktemp("reflection_views") / "wall.blend"
    made = run_blender("-b", "--python-expr", SCENE, "--", blend)
    assert made.returncode == 0, made.stderr
    return blend


def render(blend, out, *extra):
    result = run_blender("--command", "caustic_volumes", "render", blend, "--camera", "Side", "--frame", "1",
                         "--out", out, "--normals", "mesh", "--ior", str(IOR), "--water", "Water",
                         "--receivers", "Wall", "--light", "Sun", *extra)
    assert result.returncode == 0, result.stdout + result.stderr
    return read_exr(out)[..., 0], result.stdout


@pytest.mark.gpu
def test_render_shows_the_reflected_light_above_the_water(wall_blend, tmp_path):
    """`render` (irradiance): the wall above the water within 1% of S·R(60°)·sin 60°, below within 1% of
    the transmitted closed form; the log counts the reflected beams drawn. `--no-reflections` leaves the
    pixels under the water bit-identical and the wall above it dark; the shaded pass is albedo·(K_a + E)/π
    with K_a counted once; through absorbing water only the transmitted light is dimmed."""
    e_above, e_below = closed_forms()
    above, below = sides()
    assert above.sum() > 0.3 * PIXELS ** 2 and below.sum() > 0.1 * PIXELS ** 2
    image, log = render(wall_blend, tmp_path / "on.exr")
    assert np.allclose(image[above], e_above, rtol=0.01)
    assert np.allclose(image[below], e_below, rtol=0.01)
    assert "reflected beams drawn after hierarchical culling" in log, log
    off, log_off = render(wall_blend, tmp_path / "off.exr", "--no-reflections")
    assert np.array_equal(off[below], image[below]) and not off[above].any()
    assert "reflected" not in log_off
    shaded, _ = render(wall_blend, tmp_path / "shaded.exr", "--pass", "shaded", "--ambient", "0.5")
    assert np.allclose(shaded[above], ALBEDO * (0.5 + e_above) / np.pi, rtol=0.01)
    # absorbing water (σ = 0.5/m): the transmitted light dimmed by exp(−σ·|z|/cos θₜ) along its path,
    # the reflected light (never in the water) as it was
    murky, _ = render(wall_blend, tmp_path / "murky.exr", "--absorption", "0.5,0.5,0.5")
    cos_t = math.sqrt(1.0 - (math.sin(TILT) / IOR) ** 2)
    _, z = pixel_points()
    assert np.allclose(murky[above], e_above, rtol=0.01)
    assert np.allclose(murky[below], e_below * np.exp(-0.5 * np.abs(z[below]) / cos_t), rtol=0.01)


SNAPSHOT = """
import bpy, sys
args = sys.argv[sys.argv.index('--') + 1:]
bpy.ops.wm.open_mainfile(filepath=args[0])
props = bpy.context.scene.caustic_volumes
bpy.data.objects["Water"].caustic_volumes.role = "WATER"
bpy.data.objects["Wall"].caustic_volumes.role = "RECEIVER"
props.light = bpy.data.objects["Sun"]
props.ior, props.normals, props.ambient, props.reflections = 1.333, "mesh", 0.0, args[2] == "on"
print('RESULT', bpy.ops.caustics.preview_snapshot(filepath=args[1]))
"""


@pytest.mark.gpu
def test_preview_snapshot_shows_the_reflected_light(wall_blend, tmp_path):
    """The preview's snapshot operator from the camera Side (R·(K_a + E)/π, R = 0.8, K_a = 0): E above the
    water within 1% of the reflected closed form; with the panel's Reflections off, dark there and the
    same pixels under the water."""
    e_above, e_below = closed_forms()
    above, below = sides()
    images = {}
    for toggle in ("on", "off"):
        out = tmp_path / f"snapshot_{toggle}.exr"
        taken = run_blender("-b", "--python-expr", SNAPSHOT, "--", wall_blend, out, toggle)
        assert "RESULT {'FINISHED'}" in taken.stdout, taken.stdout + taken.stderr
        images[toggle] = read_exr(out)[..., 0] * np.pi / ALBEDO
    assert np.allclose(images["on"][above], e_above, rtol=0.01)
    assert np.allclose(images["on"][below], e_below, rtol=0.01)
    assert not images["off"][above].any() and np.array_equal(images["off"][below], images["on"][below])


@pytest.fixture
def side_state(wall_scene):  # noqa: F811 (the fixture imported above)
    """(frame state with its reflected state, the camera Side's view in water space, its pixels' wall
    points in water space (N, 3), their normals, the pixel mask they fill) of tests/test_reflection_
    pipeline's wall scene with the camera added, reflections on (the default)."""
    import bpy

    from addon.blender.settings import SceneSettings
    from addon.commands.render import camera_view, water_space_view
    from addon.pipeline import prepare, setup

    camera = bpy.data.objects.new("Side", bpy.data.cameras.new("Side"))
    camera.data.type, camera.data.ortho_scale = "ORTHO", 2.4
    camera.location, camera.rotation_euler = (1.0, 0.0, 0.5), (math.radians(90.0), 0.0, math.radians(90.0))
    wall_scene.collection.objects.link(camera)
    bpy.context.view_layer.update()
    depsgraph = wall_scene.view_layers[0].depsgraph
    settings = SceneSettings(water="Water", receivers=["Wall"], light="Sun", ior=IOR, normals="mesh")
    state = prepare(depsgraph, setup(wall_scene, settings, views=True), 1)
    view = water_space_view(state.scene.space, camera_view(camera, depsgraph, PIXELS, PIXELS))
    y, z = pixel_points()
    world = np.stack([np.full(y.size, -2.05), y.ravel(), z.ravel()], axis=1)
    points = state.scene.space.points_to_local(world)
    normals = np.broadcast_to(state.scene.space.rotation @ np.array([1.0, 0.0, 0.0]), points.shape)
    return state, view, points, normals


def test_cpu_view_irradiance_adds_the_reflected_light(side_state):
    """``pipeline.view_irradiance`` (the CPU evaluation of a view's G-buffer points) at the wall points the
    camera Side's pixels see: above the water within 1% of S·R(60°)·sin 60°, below of the transmitted
    closed form; without the reflected state the pixels under the water are the same bits and above dark."""
    from addon.pipeline import view_irradiance

    state, _, points, normals = side_state
    assert state.reflected is not None
    e_above, e_below = closed_forms()
    above, below = (mask.ravel() for mask in sides())
    ids = np.zeros(len(points), np.int64)
    both = view_irradiance(state, points, normals, ids)[:, 0]
    assert np.allclose(both[above], e_above, rtol=0.01) and np.allclose(both[below], e_below, rtol=0.01)
    alone = view_irradiance(state, points, normals, ids, reflected=False)[:, 0]
    assert np.array_equal(alone[below], both[below]) and not alone[above].any()


def test_reflected_beams_are_culled_to_the_view_by_their_hierarchy(side_state):
    """The camera pass's culling of the reflected state (``screen.cull_view`` through ``mirrored_view``):
    hierarchical and flat (each beam on its own) keep the same beams with the same spans; a view of the
    wall's middle (a 0.6 m orthographic camera) keeps a small part of them, and every beam it drops
    brings nothing to the points that view sees (the CPU kernel over all beams and over the kept ones)."""
    from addon.core.receivers.cpu_irradiance import irradiance_at_points
    from addon.gpu_backend.screen import View, cull_view, mirrored_view

    state, view, points, normals = side_state
    reflected = state.reflected
    narrow = View(np.diag([2.4 / 0.6, 2.4 / 0.6, 1.0, 1.0]) @ view.view_proj, view.eye, PIXELS, PIXELS)
    for seen in (view, narrow):
        hierarchical = cull_view(reflected, mirrored_view(seen).view_proj, "hierarchical")
        flat = cull_view(reflected, mirrored_view(seen).view_proj, "flat")
        order_h, order_f = np.argsort(hierarchical.rows), np.argsort(flat.rows)
        assert np.array_equal(hierarchical.rows[order_h], flat.rows[order_f])
        assert np.array_equal(hierarchical.z_lo[order_h], flat.z_lo[order_f])
        assert np.array_equal(hierarchical.z_hi[order_h], flat.z_hi[order_f])
    assert len(hierarchical.rows) < 0.35 * len(reflected.beams) and hierarchical.stats["nodes_outside"] > 0
    y, z = pixel_points()
    seen = (np.abs(y.ravel()) < 0.29) & (np.abs(z.ravel() - 0.5) < 0.29) & (z.ravel() > 0.05)
    mirrored_p, mirrored_n = points[seen] * (1.0, 1.0, -1.0), normals[seen] * (1.0, 1.0, -1.0)
    every = irradiance_at_points(reflected.beams, mirrored_p, mirrored_n)
    kept = irradiance_at_points(reflected.beams.subset(np.sort(hierarchical.rows)), mirrored_p, mirrored_n)
    assert every[:, 0].min() > 0.9 * closed_forms()[0]
    assert np.allclose(kept, every, rtol=1e-12, atol=0.0)


@pytest.mark.gpu
def test_preview_fast_paths_show_the_reflected_light(side_state, wall_scene):  # noqa: F811
    """The live preview's draw (offscreen, K_a = 0) from the camera Side, each of its paths: the exact
    screen beams at full size, the receivers' UV-space textures (``draw_uv`` of the frame state, 128²
    texels at Preview Scale 0.25) and the screen beams at half size: E above the water within 1% of
    S·R(60°)·sin 60° (past a 10 cm band over the water line that the bilinear reads blur)."""
    import importlib

    import bpy

    viewport = importlib.import_module("caustic_volumes.addon.ui.viewport")
    props = wall_scene.caustic_volumes
    wall_scene.objects["Water"].caustic_volumes.role = "WATER"
    wall_scene.objects["Wall"].caustic_volumes.role = "RECEIVER"
    props.light, props.ior, props.normals, props.preview_scale = wall_scene.objects["Sun"], IOR, "mesh", 0.5
    camera = wall_scene.objects["Side"]
    depsgraph = bpy.context.evaluated_depsgraph_get()
    view_matrix, projection = viewport.camera_matrices(camera, depsgraph, PIXELS, PIXELS)
    resources = importlib.import_module("caustic_volumes.addon.gpu_backend.resources")
    renderer, offscreen = viewport.PreviewRenderer(), resources.offscreen(PIXELS, PIXELS)
    e_above = closed_forms()[0]
    y, z = pixel_points()
    above = (np.abs(y) < 0.95) & (z > 0.1) & (z < 1.45)
    try:
        for quality, path, extra in ((viewport.FULL, viewport.SCREEN, {}),
                                     (viewport.INTERACTIVE, viewport.UV, {"interactive": "uv"}),
                                     (viewport.INTERACTIVE, viewport.SCREEN, {"interactive": "screen"})):
            stats = viewport.draw_offscreen(offscreen, wall_scene, depsgraph, view_matrix, projection, renderer,
                                            quality=quality, target=(quality, path), **extra)
            assert stats.path == path, stats
            irradiance = viewport.read_offscreen(offscreen)[..., 0].astype(np.float64) * np.pi / ALBEDO
            assert np.allclose(irradiance[above], e_above, rtol=0.01), (path, quality)
    finally:
        offscreen.free()
        renderer.free()
        viewport.controller.stop()


@pytest.mark.gpu
def test_gpu_view_matches_the_cpu_view_and_a_redraw_creates_nothing(side_state):
    """The screen passes with the reflected state (``ScreenRenderer.render``) against the CPU evaluation
    at their own G-buffer points (``pipeline.view_irradiance``, float64) within 1e-4 of the peak; a
    redraw of the same view allocates no GPU object (the mirror renderer's targets, the reflected beams'
    textures and its draw list are kept) and gives the same bits; a view that no reflected beam reaches
    draws none of them and gives the transmitted image's bits."""
    from addon.gpu_backend import require_gpu, resources
    from addon.gpu_backend.screen import ScreenRenderer, View
    from addon.pipeline import view_irradiance

    require_gpu()
    state, view, _, _ = side_state
    renderer = ScreenRenderer()
    try:
        first = renderer.render(state, view, keep_gbuffer=True)
        created = dict(resources.created)
        again = renderer.render(state, view)
        assert dict(resources.created) == created and np.array_equal(again.image, first.image)
        assert first.reflected is not None and first.reflected.drawn > 0
        # a view of the wall under the water only (z from −0.5 to −0.2 m): no reflected beam is left in
        # its frustum, so the reflected passes are not run and the image is the transmitted state's alone
        low = np.diag([8.0, 8.0, 1.0, 1.0]) @ np.array([[1, 0, 0, 0], [0, 1, 0, 0.708], [0, 0, 1, 0], [0, 0, 0, 1]])
        under = View(low @ view.view_proj, view.eye, PIXELS, PIXELS)
        seen = renderer.render(state, under)
        reflected, state.reflected = state.reflected, None
        try:
            alone = renderer.render(state, under)
        finally:
            state.reflected = reflected
        assert seen.reflected.drawn == 0 and seen.reflected.texture is None
        assert np.array_equal(seen.image, alone.image) and seen.image.max() > 0.5 * closed_forms()[1]
    finally:
        renderer.free()
    covered = first.covered
    cpu = view_irradiance(state, first.positions[covered], first.normals[covered], np.zeros(covered.sum(), int))
    peak = cpu.max()
    assert peak > 0.5 * closed_forms()[1] and np.abs(first.image[covered] - cpu).max() <= 1e-4 * peak


@pytest.mark.gpu
def test_camera_pass_casts_the_reflected_shadow_of_a_board(extension):
    """A board 0.6 m over flat water between it and a wall above the water (tests/test_reflection.py's
    scene) seen by a perspective camera: the screen passes with the reflected state's shadows (its reach
    on the GPU, per pixel's receiver) leave the wall dark where the board's mirror image cuts the rays
    (the closed-form band, less a margin), lit elsewhere within 1% of S·R(60°)·sin 60°, and agree with
    the CPU at their G-buffer points (all but the band's edge pixels within 1e-4 of the peak)."""
    from test_gpu import look_at
    from test_reflection import TILT as TILT_DEGREES
    from test_reflection import plane_receiver, water_scene

    from addon.core.frame_state import FrameOptions, build_frame_state
    from addon.core.light.reflection import reflected_frame_state
    from addon.core.scene_data import OccluderMesh
    from addon.gpu_backend import require_gpu
    from addon.gpu_backend.screen import ScreenRenderer, View
    from addon.pipeline import view_irradiance
    from helpers import sun, sun_to_light
    from reference.height_fields import WaveField
    from reference.photon_tracer import Plane
    from reference.reflected_photons import fresnel_reflectance

    require_gpu()
    wall = Plane.vertical_x(-1.5, -0.5, 0.5, 0.0, 1.5, 8, 8, facing=1)
    board = np.array([[-1.45, -2.0, 0.6], [-1.2, -2.0, 0.6], [-1.2, 2.0, 0.6], [-1.45, 2.0, 0.6]])
    occluder = OccluderMesh("board", board, np.array([[0, 1, 2], [0, 2, 3]]))
    data = water_scene(WaveField.flat(), 65, sun(sun_to_light(TILT_DEGREES)), [plane_receiver("wall", wall)],
                       [occluder])
    state = build_frame_state(data, FrameOptions(normals="mesh"), 1)
    state.reflected = reflected_frame_state(data, mesh=state.mesh)
    assert state.reflected.reach is not None  # the board lies between the water and the wall
    eye = np.array([0.6, 0.0, 0.8])
    view = View(look_at(eye, np.array([-1.5, 0.0, 0.8]), PIXELS, PIXELS), eye, PIXELS, PIXELS)
    renderer = ScreenRenderer()
    try:
        result = renderer.render(state, view, keep_gbuffer=True)
    finally:
        renderer.free()
    covered = result.covered
    z = result.positions[..., 2]
    cot = 1.0 / math.tan(TILT)
    margin = 0.02
    band = covered & (z > 0.6 + 0.05 * cot + margin) & (z < 0.6 + 0.3 * cot - margin)
    # the water (x ∈ [−1, 1]) reaches the wall (x = −1.5) from 0.5·cot 60° to 2.5·cot 60° up
    lit = covered & (np.abs(result.positions[..., 1]) < 0.45) & (z > 0.5 * cot + margin) & (z < 1.45) & (
        (z < 0.6 + 0.05 * cot - margin) | (z > 0.6 + 0.3 * cot + margin))
    e_above = fresnel_reflectance(math.cos(TILT), IOR) * math.sin(TILT)
    assert band.sum() > 50 and lit.sum() > 200
    assert np.all(result.image[band] == 0.0)
    assert np.allclose(result.image[lit][:, 0], e_above, rtol=0.01)
    cpu = view_irradiance(state, result.positions[covered], result.normals[covered], np.zeros(covered.sum(), int))
    close = np.abs(result.image[covered] - cpu).max(axis=1) <= 1e-4 * cpu.max()
    assert close.mean() > 0.99
