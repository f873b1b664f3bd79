"""The live viewport preview (issue 8), in-process with the extension registered.

References: ``render --pass shaded`` (the camera passes, written separately) for the image;
PHYSICS.md's flat-water floor S·cos θᵢ·T for absolute values, seen through perspective and
orthographic views of any size; monkeypatched ``build_beams`` for cache hits and misses; the
handler lists Blender itself keeps and a scan of every Python object for GPU objects for the
lifecycle; the files on disk for the modal bake.
"""

import gc
import importlib
import json
import math

import numpy as np
import pytest
from test_bake_cli import read_exr

from addon.core.light.hierarchy import look_at_matrix
from conftest import flat_board_scene

pytestmark = pytest.mark.blender

SUN_STRENGTH, SUN_TILT, IOR = 2.0, math.radians(30.0), 1.333
ALBEDO = 0.8  # receivers without a material
W, H = 96, 72


def ext(name):
    """A module of the registered extension (the copy whose operators Blender runs)."""
    return importlib.import_module(f"caustic_volumes.{name}")


def flat_floor_irradiance():
    """S·cos θᵢ·T(θᵢ) under flat water (PHYSICS.md), W/m²."""
    cos_i = math.cos(SUN_TILT)
    cos_t = math.sqrt(1 - (math.sin(SUN_TILT) / IOR) ** 2)
    rs = (cos_i - IOR * cos_t) / (cos_i + IOR * cos_t)
    rp = (cos_t - IOR * cos_i) / (cos_t + IOR * cos_i)
    return SUN_STRENGTH * cos_i * (1 - 0.5 * (rs * rs + rp * rp))


look_at = look_at_matrix  # world → camera view matrix (OpenGL: the camera looks along its −z)


def perspective(width, height, fov_degrees=50.0, near=0.05, far=50.0):
    t = 1 / math.tan(math.radians(fov_degrees) / 2)
    proj = np.zeros((4, 4))
    proj[0, 0], proj[1, 1] = t * height / width, t
    proj[2, 2], proj[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    proj[3, 2] = -1
    return proj


def orthographic(half_width, half_height, near=0.1, far=20.0):
    proj = np.eye(4)
    proj[0, 0], proj[1, 1] = 1 / half_width, 1 / half_height
    proj[2, 2], proj[2, 3] = -2 / (far - near), -(far + near) / (far - near)
    return proj


@pytest.fixture
def flat(extension):
    """Flat water (10×10 grid, 4 m) at z = 0, a 2 m floor at z = −1 with UVs, a 0.4 m board above
    the water (no UVs: an occluder), a sun 30° from vertical."""
    import bpy

    scene = flat_board_scene()
    assert scene.objects["Sun"].data.energy == SUN_STRENGTH
    assert scene.objects["Sun"].rotation_euler[1] == pytest.approx(SUN_TILT)
    bpy.context.scene.caustic_volumes.ior = IOR
    yield bpy.context.scene
    ext("addon.ui.viewport").controller.stop()


@pytest.fixture
def pool(extension):
    """The demo pool at 40² water (animated), its frame 2; the diving board set to Ignore (the
    camera passes of ``render`` have no occluders; the preview's are tested on ``flat``)."""
    import bpy

    scene = ext("examples.pool_scene").build(40)
    scene.objects["DivingBoard"].caustic_volumes.role = "IGNORE"
    scene.frame_set(2)
    yield scene
    bpy.context.scene.caustic_volumes.preview_strength = 1.0
    ext("addon.ui.viewport").controller.stop()


def draw(scene, view_matrix, projection, width, height, renderer=None, **options):
    """The preview's draw function run offscreen: (RGBA image (H, W, 4), DrawStats)."""
    import bpy

    viewport = ext("addon.ui.viewport")
    resources = ext("addon.gpu_backend.resources")
    ext("addon.gpu_backend").require_gpu()
    own = renderer is None
    renderer = renderer or viewport.PreviewRenderer()
    offscreen = resources.offscreen(width, height)
    try:
        stats = viewport.draw_offscreen(offscreen, scene, bpy.context.evaluated_depsgraph_get(), view_matrix,
                                        projection, renderer, **options)
        return viewport.read_offscreen(offscreen).astype(np.float64), stats
    finally:
        offscreen.free()
        if own:
            renderer.free()


def shaded_render(scene, ambient, width=W, height=H):
    """``render --pass shaded`` of the scene camera at the scene's current frame."""
    import bpy

    render_view = ext("addon.commands.render")
    settings = ext("addon.blender.settings").RenderSettings(camera=scene.camera.name, frame=scene.frame_current,
                                                    out=str(_tmp_exr()), width=width, height=height,
                                                    render_pass="shaded", ambient=ambient, ior=IOR)
    return render_view.render(bpy.context, settings, log=lambda line: None).image.astype(np.float64)


def _tmp_exr():
    import tempfile

    return tempfile.mktemp(suffix=".exr")


def rel_l1(values, reference):
    return float(np.abs(values - reference).sum() / np.abs(reference).sum())


@pytest.mark.gpu
def test_offscreen_preview_equals_the_shaded_render(pool):
    """From the scene camera at frame 2 of the animated pool: the preview's draw function (full
    quality, K_a = 0.5 W/m², strength 1) equals ``render --pass shaded`` within rel-L1 1e-3, on
    an image whose caustics vary (the test could not pass on a flat or empty picture)."""
    import bpy

    viewport = ext("addon.ui.viewport")
    pool.caustic_volumes.ambient = 0.5
    reference = shaded_render(pool, ambient=0.5)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    view_matrix, projection = viewport.camera_matrices(pool.camera, depsgraph, W, H)
    image, stats = draw(pool, view_matrix, projection, W, H, ambient=0.5)
    assert stats.path == viewport.SCREEN and stats.quality == viewport.FULL
    covered = reference[:, :, 0] > 0
    assert covered.mean() > 0.3
    lit = reference[covered][:, 0]
    assert lit.max() > 3 * np.percentile(lit, 10)  # bright caustic lines over a darker floor
    assert rel_l1(image[:, :, :3], reference) <= 1e-3
    assert np.array_equal(image[:, :, 3] > 0, covered)  # alpha: a receiver is seen
    # strength scales the caustic term only: image(2) − image(1) = image(1) − ambient term
    pool.caustic_volumes.preview_strength = 2.0
    doubled, _ = draw(pool, view_matrix, projection, W, H, ambient=0.0)
    pool.caustic_volumes.preview_strength = 1.0
    single, _ = draw(pool, view_matrix, projection, W, H, ambient=0.0)
    assert rel_l1(doubled[:, :, :3], 2 * single[:, :, :3]) <= 1e-6


@pytest.mark.gpu
def test_snapshot_operator_writes_the_preview_image(pool, tmp_path):
    """``caustics.preview_snapshot`` writes the preview from the scene camera into an EXR that
    equals ``render --pass shaded`` (K_a from the panel) within rel-L1 1e-3."""
    import bpy

    pool.caustic_volumes.ambient = 0.25
    path = tmp_path / "snapshot.exr"
    assert bpy.ops.caustics.preview_snapshot(filepath=str(path), width=W, height=H) == {"FINISHED"}
    written = read_exr(path)
    assert written.shape == (H, W, 3)
    assert rel_l1(written, shaded_render(pool, ambient=0.25)) <= 1e-3


@pytest.mark.gpu
def test_floor_is_analytic_from_perspective_orthographic_and_odd_sizes_and_occluders_hide_it(flat):
    """Under flat water every floor pixel is albedo·S·cos θᵢ·T/π (PHYSICS.md), seen from a perspective
    view through the water (which hides nothing), a top-down orthographic view and an odd 37×23
    view; the board above the water hides the floor behind it (0 there, lit in the render). Its
    shadow is switched off here (tests/test_shadows_pipeline.py measures shadows)."""
    flat.caustic_volumes.shadows = False
    expected = ALBEDO * flat_floor_irradiance() / math.pi
    views = [(look_at((0.3, -2.2, 2.5), (0, 0, -1)), perspective(W, H), W, H),
             (look_at((0, 0, 5), (0, 0, -1)), orthographic(1.3, 1.3 * H / W), W, H),
             (look_at((-0.3, 0.4, 0.6), (0.1, 0, -1)), perspective(37, 23, 70.0), 37, 23)]
    for view_matrix, projection, width, height in views:
        image, stats = draw(flat, view_matrix, projection, width, height)
        assert stats.path != ext("addon.ui.viewport").NOTHING, stats.status
        floor = image[:, :, 3] > 0
        assert floor.mean() > 0.1
        assert np.allclose(image[floor][:, :3], expected, rtol=2e-4)
    top, _ = draw(flat, *views[1])
    x = (np.arange(W) + 0.5) / W * 2.6 - 1.3  # world x, y of each pixel of the orthographic view
    y = (np.arange(H) + 0.5) / H * 2.6 * H / W - 1.3 * H / W
    under_board = (np.abs(x[None, :] - 0.5) < 0.15) & (np.abs(y[:, None] - 0.5) < 0.15)
    on_floor = (np.abs(x[None, :]) < 0.95) & (np.abs(y[:, None]) < 0.95) & ~((np.abs(x[None, :] - 0.5) < 0.25)
                                                                             & (np.abs(y[:, None] - 0.5) < 0.25))
    assert under_board.sum() > 10 and np.all(top[under_board] == 0.0)
    assert np.allclose(top[on_floor][:, :3], expected, rtol=2e-4)


@pytest.mark.gpu
def test_fast_paths_show_the_full_picture(pool):
    """While things move the preview draws the receivers' UV-space textures (orbit) or the beams at
    the preview scale (playback): the same picture as the full image (8×8-pixel blocks within a
    bounded rel-L1, the same light in all within 1%)."""
    import bpy

    viewport = ext("addon.ui.viewport")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    view_matrix, projection = viewport.camera_matrices(pool.camera, depsgraph, 192, 144)
    pool.caustic_volumes.preview_scale = 0.5
    # Mesh normals: the cubic fit's sharper caustics alias more at the 96×72 playback scale (0.156)
    pool.caustic_volumes.normals = "mesh"
    renderer = viewport.PreviewRenderer()
    try:
        full, _ = draw(pool, view_matrix, projection, 192, 144, renderer, quality=viewport.FULL, target="full")
        uv, stats = draw(pool, view_matrix, projection, 192, 144, renderer, quality=viewport.INTERACTIVE,
                         interactive="uv", target="uv")
        assert stats.path == viewport.UV
        screen, stats = draw(pool, view_matrix, projection, 192, 144, renderer, quality=viewport.INTERACTIVE,
                             interactive="screen", target="screen")
        assert stats.path == viewport.SCREEN and stats.quality == viewport.INTERACTIVE
        assert not renderer.uv_missing(pool)
        pool.caustic_volumes.mode = "intensity"  # other textures: made again, at rest (prefetch)
        assert renderer.uv_missing(pool) and renderer.prefetch_uv(pool)["UV gather"] > 0
        _, stats = draw(pool, view_matrix, projection, 192, 144, renderer, quality=viewport.INTERACTIVE,
                        target="new viewport")
        assert stats.path == viewport.UV and "UV gather" not in stats.timing  # used as they are
        pool.caustic_volumes.mode = "vector"
    finally:
        renderer.free()
        pool.caustic_volumes.preview_scale = 0.25
        pool.caustic_volumes.normals = "auto"
    def blocks(image, k=8):  # the picture at 8×8-pixel blocks (sharp caustics alias pixel by pixel)
        return image[:, :, :3].reshape(144 // k, k, 192 // k, k, 3).mean(axis=(1, 3))

    assert rel_l1(blocks(uv), blocks(full)) < 0.05  # 256² texels per receiver (512 × scale)
    assert rel_l1(blocks(screen), blocks(full)) < 0.1  # 96×72 pixels of beams, bilinear
    # The same light in all: the UV textures within 1%; the 96×72 beams within 2% (with the pool's
    # underwater shadows its mean is 1.7% and the 192×144 one's 0.4% above the 1536×1152 mean:
    # pixel sampling of the 40² water's caustics; 1.0% and 1.2% without them)
    for fast, bound in ((uv, 0.01), (screen, 0.02)):
        assert abs(fast[:, :, :3].sum() / full[:, :, :3].sum() - 1) < bound



@pytest.mark.gpu
def test_uv_textures_are_the_bakes_own_draw_uv(pool):
    """The preview's UV-space textures come from ``pipeline.draw_uv`` (point samples on the GPU,
    the candidate box clamped to the hierarchy's depth), not a copy of it: on every covered texel
    each receiver's texture holds bit for bit what ``draw_uv`` gives for the same state."""
    import bpy

    viewport = ext("addon.ui.viewport")
    pipeline = ext("addon.pipeline")
    preview = ext("addon.ui.preview_gpu")
    renderer = viewport.PreviewRenderer()
    try:
        state = renderer.frame_state(pool, bpy.context.evaluated_depsgraph_get())
        captured = []
        original = preview.dilate

        def keep(image, covered, steps):
            captured.append((image.copy(), covered.copy()))
            return original(image, covered, steps)

        preview.dilate = keep
        try:
            preview.UVCaustics(state, 64, "vector")
        finally:
            preview.dilate = original
        assert len(captured) == len(state.receivers)
        for index, (image, covered) in enumerate(captured):
            baked = pipeline.draw_uv(state, index, 64, 1, "vector", "gpu", "points").image
            assert covered.any()
            np.testing.assert_array_equal(image[covered], baked[covered])
    finally:
        renderer.free()

@pytest.mark.gpu
def test_viewport_handler_adds_its_light_to_the_viewport_and_sharpens_at_rest(flat, monkeypatch):
    """The draw handler, run on a stand-in for a viewport's context with an offscreen buffer bound as
    the viewport: it adds strength·R·E/π to what is there and leaves alpha alone (0), first at the
    preview scale with a full-resolution redraw due, then, once at rest, exactly the offscreen image
    (and the UV textures for an orbit are due)."""
    import types

    import bpy
    import gpu

    viewport = ext("addon.ui.viewport")
    resources = ext("addon.gpu_backend.resources")
    handlers = ext("addon.ui.handlers")
    view_matrix, projection = look_at((0.3, -2.2, 2.5), (0, 0, -1)), perspective(W, H)
    reference, _ = draw(flat, view_matrix, projection, W, H)  # opaque, K_a = 0
    bpy.ops.caustics.preview(action="START")
    region = types.SimpleNamespace(width=W, height=H, as_pointer=lambda: 12345)
    stand_in = types.SimpleNamespace(
        scene=flat, view_layer=bpy.context.view_layer, screen=None, region=region,
        space_data=types.SimpleNamespace(shading=types.SimpleNamespace(type="SOLID")),
        region_data=types.SimpleNamespace(view_matrix=view_matrix, window_matrix=projection),
        evaluated_depsgraph_get=bpy.context.evaluated_depsgraph_get, window_manager=bpy.context.window_manager)
    monkeypatch.setattr(viewport, "_visible_receivers", lambda *args: None)  # needs a real SpaceView3D
    background = np.array([0.2, 0.1, 0.05, 0.0])
    offscreen = resources.offscreen(W, H)
    try:
        images = []
        for rest in (False, True):
            if rest:
                monkeypatch.setattr(viewport, "REST_SECONDS", 0.0)
            with offscreen.bind():
                gpu.state.active_framebuffer_get().clear(color=tuple(background), depth=1.0)
                monkeypatch.setattr(bpy, "context", stand_in)
                viewport._draw_viewport()
                monkeypatch.undo()
                monkeypatch.setattr(viewport, "_visible_receivers", lambda *args: None)
            images.append(viewport.read_offscreen(offscreen).astype(np.float64))
            last = viewport.controller.renderer.last
            assert last.quality == (viewport.FULL if rest else viewport.INTERACTIVE)
            timers = {f for kind, f in handlers.added() if kind == handlers.TIMER}
            assert (viewport._prefetch_tick in timers) == rest  # rest: UV textures for an orbit next
            assert viewport._rest_tick in timers  # the first draw asked for a redraw at rest
    finally:
        offscreen.free()
    low, exact = images
    assert np.all(low[:, :, 3] == 0.0) and np.all(exact[:, :, 3] == 0.0)  # alpha untouched
    added = exact[:, :, :3] - background[:3]
    assert np.allclose(added, reference[:, :, :3], atol=1e-6)
    assert rel_l1(low[:, :, :3] - background[:3], reference[:, :, :3]) < 0.05  # flat water: smooth


def count_builds(monkeypatch):
    frame_state = ext("addon.core.frame_state")
    builds = []
    original = frame_state.build_beams
    monkeypatch.setattr(frame_state, "build_beams", lambda *a, **k: builds.append(1) or original(*a, **k))
    return builds


def test_frame_state_is_cached_until_the_water_moves_or_the_frame_changes(flat, monkeypatch):
    """Count beam builds: none for a second look, a selection change, a moved unrelated empty or a
    renamed receiver; one when the water moves (a depsgraph update of it), one per new frame."""
    import bpy

    builds = count_builds(monkeypatch)
    controller = ext("addon.ui.viewport").controller
    assert bpy.ops.caustics.preview(action="START") == {"FINISHED"}
    renderer = controller.renderer

    def look():
        return renderer.frame_state(flat, bpy.context.evaluated_depsgraph_get())

    assert look() is not None and len(builds) == 1
    assert look() is not None and len(builds) == 1
    flat.objects["Water"].select_set(True)
    empty = bpy.data.objects.new("Empty", None)
    flat.collection.objects.link(empty)  # a new object: the roles are resolved again
    bpy.context.view_layer.update()
    look()
    assert len(builds) == 2
    empty.location.x += 1.0
    flat.objects["Floor"].name = "Tiles"
    bpy.context.view_layer.update()
    look()
    assert len(builds) == 2  # nothing the caustics depend on
    flat.objects["Water"].location.z += 0.05
    bpy.context.view_layer.update()
    state = look()
    assert len(builds) == 3 and np.isclose(state.scene.space.origin[2], 0.05)
    flat.frame_set(flat.frame_current + 1)
    look()
    assert len(builds) == 4
    flat.caustic_volumes.light_scale = 2.5  # physics settings are part of the key
    assert np.isclose(look().beams.total_flux.sum(), 2.5 * state.beams.total_flux.sum()) and len(builds) == 5


def test_light_scale_multiplies_the_baked_irradiance(flat):
    """Light Scale multiplies every irradiance: the floor under flat water is 2.5·S·cos θᵢ·T; a
    negative scale is refused."""
    import bpy

    pipeline = ext("addon.pipeline")
    settings = ext("addon.blender.settings")
    scene_setup = pipeline.setup(flat, settings.SceneSettings(ior=IOR, light_scale=2.5, shadows=False))
    state = pipeline.prepare(bpy.context.evaluated_depsgraph_get(), scene_setup, flat.frame_current)
    image = pipeline.draw_uv(state, 0, 16).image
    assert np.allclose(image, 2.5 * flat_floor_irradiance(), rtol=1e-7, atol=0.0)  # float32 transforms
    with pytest.raises(ValueError, match="light scale"):
        pipeline.setup(flat, settings.SceneSettings(light_scale=-1.0))


@pytest.mark.gpu
def test_redrawing_an_unchanged_view_builds_nothing_and_creates_no_gpu_object(flat, monkeypatch):
    """The second draw of the same view copies the kept image: no beam build, no GPU object made."""
    viewport = ext("addon.ui.viewport")
    resources = ext("addon.gpu_backend.resources")
    builds = count_builds(monkeypatch)
    renderer = viewport.PreviewRenderer()
    view = (look_at((0.3, -2.2, 2.5), (0, 0, -1)), perspective(W, H), W, H)
    try:
        first, stats = draw(flat, *view, renderer, quality=viewport.FULL, target="v")
        offscreen_made = resources.created["offscreen"]
        created = dict(resources.created)
        again, stats = draw(flat, *view, renderer, target="v")
        assert stats.path == viewport.CACHED and len(builds) == 1
        assert dict(resources.created) == {**created, "offscreen": offscreen_made + 1}  # the test's own buffer
        assert np.array_equal(again, first)
    finally:
        renderer.free()


def preview_entries():
    handlers = ext("addon.ui.handlers")
    return [entry for entry in handlers.added()]


def blender_handler_count():
    import bpy

    viewport = ext("addon.ui.viewport")
    functions = {viewport._on_frame_change, viewport._on_depsgraph_update, viewport._on_undo_redo}
    return sum(f in functions for kind in dir(bpy.app.handlers)
               if isinstance(getattr(bpy.app.handlers, kind), list) for f in getattr(bpy.app.handlers, kind))


def test_start_stop_toggle_leave_no_handler_behind(flat):
    """START adds the draw, frame-change, depsgraph, undo/redo and load handlers; STOP and TOGGLE
    take every one off again: Blender's own lists hold none, and the draw handle is gone (Blender
    refuses to remove it twice). ``preview_active`` follows."""
    import bpy

    handlers = ext("addon.ui.handlers")
    props = flat.caustic_volumes
    assert handlers.added() == [] and blender_handler_count() == 0 and not props.preview_active
    for start, stop in (("START", "STOP"), ("TOGGLE", "TOGGLE")):
        assert bpy.ops.caustics.preview(action=start) == {"FINISHED"}
        kinds = sorted(kind for kind, _ in handlers.added())
        assert kinds == ["depsgraph_update_post", "draw", "frame_change_post", "load_pre", "redo_post", "undo_post"]
        assert blender_handler_count() == 4 and props.preview_active
        draw_handle = next(f for kind, f in handlers.added() if kind == "draw")
        assert bpy.ops.caustics.preview(action=stop) == {"FINISHED"}
        assert handlers.added() == [] and blender_handler_count() == 0 and not props.preview_active
        with pytest.raises(ValueError):
            bpy.types.SpaceView3D.draw_handler_remove(draw_handle, "WINDOW")
    assert bpy.ops.caustics.preview(action="STOP") == {"FINISHED"}  # stopping a stopped preview is fine


def test_loading_a_file_while_previewing_stops_it_and_skips_no_other_handler(flat):
    """A file load stops the preview (no handler left, the panel says why) and every other
    ``load_pre`` handler still runs."""
    import bpy

    handlers = ext("addon.ui.handlers")
    viewport = ext("addon.ui.viewport")
    called = []

    @bpy.app.handlers.persistent
    def sentinel(*_args):
        called.append(1)

    bpy.ops.caustics.preview(action="START")
    bpy.app.handlers.load_pre.append(sentinel)
    try:
        bpy.ops.wm.read_factory_settings(use_empty=True)
    finally:
        bpy.app.handlers.load_pre.remove(sentinel)
    assert called == [1]
    assert not viewport.controller.active and handlers.added() == [] and blender_handler_count() == 0
    assert "another file was loaded" in viewport.controller.status()
    assert not bpy.context.scene.caustic_volumes.preview_active


def live_gpu_objects():
    """GPU objects reachable from any Python object (module globals, instances, caches)."""
    import gpu

    kinds = tuple(getattr(gpu.types, name) for name in ("GPUTexture", "GPUFrameBuffer", "GPUBatch", "GPUShader",
                                                        "GPUOffScreen", "GPUVertBuf", "GPUIndexBuf")
                  if hasattr(gpu.types, name))
    gc.collect()
    return len({id(ref) for obj in gc.get_objects() for ref in gc.get_referents(obj) if isinstance(ref, kinds)})


@pytest.mark.gpu
def test_stop_and_unregister_leave_no_gpu_object_and_no_handler(flat, extension):
    """After drawing the preview, STOP and then unregistering the extension while it runs leave as
    many GPU objects alive as before it started, and no handler."""
    import bpy

    viewport = ext("addon.ui.viewport")
    handlers = ext("addon.ui.handlers")
    view = (look_at((0.3, -2.2, 2.5), (0, 0, -1)), perspective(W, H), W, H)
    ext("addon.gpu_backend").free()
    before = live_gpu_objects()
    try:
        for finish in ("stop", "unregister"):
            bpy.ops.caustics.preview(action="START")
            image, stats = draw(flat, *view, viewport.controller.renderer)
            assert stats.path == viewport.SCREEN and image.max() > 0
            assert live_gpu_objects() > before
            if finish == "stop":
                bpy.ops.caustics.preview(action="STOP")
            else:
                extension.unregister()
            del image, stats
            assert live_gpu_objects() == before
            assert handlers.added() == [] and blender_handler_count() == 0
            if finish == "unregister":
                assert not any(f is handlers._on_load_pre for f in bpy.app.handlers.load_pre)
    finally:
        if not hasattr(bpy.types.Scene, "caustic_volumes"):
            extension.register()


def test_deleting_the_water_or_a_receiver_while_previewing(flat):
    """No traceback: deleting a receiver goes on with the others; deleting the water leaves the
    preview running and says why; a new water brings the caustics back."""
    import bpy

    controller = ext("addon.ui.viewport").controller
    bpy.ops.caustics.preview(action="START")

    def look():
        return controller.renderer.frame_state(flat, bpy.context.evaluated_depsgraph_get())

    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(0, 0, -0.8))
    bpy.context.active_object.name = "Step"
    bpy.context.view_layer.update()
    assert [r.name for r in look().receivers] == ["Floor", "Step"]
    bpy.data.objects.remove(flat.objects["Step"])
    bpy.context.view_layer.update()
    assert [r.name for r in look().receivers] == ["Floor"]
    bpy.data.objects.remove(flat.objects["Water"])
    bpy.context.view_layer.update()
    assert look() is None and "no water found" in controller.status() and controller.active
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=4, y_subdivisions=4, size=4.0)
    bpy.context.active_object.name = "Water"
    bpy.context.view_layer.update()
    assert look() is not None and "water" not in controller.status()


def test_modal_bake_cancels_cleanly(flat, tmp_path):
    """The modal bake's work: one frame per tick, then Esc. The frame done is kept, bake.json says
    cancelled with that one frame, the scene's frame is restored, the progress is cleared."""
    import bpy

    bake_ops = ext("operators.bake")
    settings = ext("addon.blender.settings").BakeSettings(frames=(1, 2, 3), out_dir=str(tmp_path), resolution=16,
                                                  backend="cpu", ior=IOR, shadows=False)  # the floor: analytic
    flat.frame_set(7)
    modal = bake_ops.ModalBake(bpy.context, settings)
    progress = bpy.context.window_manager.caustic_volumes_bake
    assert progress.running and progress.total == 3
    assert modal.tick(bpy.context) is None and progress.done == 1
    assert modal.cancel(bpy.context) == "CANCELLED"
    record = json.loads((tmp_path / "bake.json").read_text())
    assert record["status"] == "cancelled" and [f["frame"] for f in record["frames"]] == [1]
    assert (tmp_path / "Floor" / "0001.exr").is_file() and not (tmp_path / "Floor" / "0002.exr").exists()
    assert np.allclose(read_exr(tmp_path / "Floor" / "0001.exr"), flat_floor_irradiance(), rtol=1e-6)
    assert flat.frame_current == 7 and not progress.running and "cancelled after 1 of 3" in progress.message


def test_modal_bake_operator_handles_timer_escape_and_other_events(flat, tmp_path):
    """The operator's modal(): a timer event bakes a frame and keeps running, another event passes
    through, Esc cancels (there is no window headless, so it is called with its own state)."""
    import types

    import bpy

    bake_ops = ext("operators.bake")
    settings = ext("addon.blender.settings").BakeSettings(frames=(1, 2, 3), out_dir=str(tmp_path), resolution=16,
                                                  backend="cpu", ior=IOR)
    operator = types.SimpleNamespace(_bake=bake_ops.ModalBake(bpy.context, settings), _timer=None,
                                     reports=[])
    operator.report = lambda level, message: operator.reports.append((level, message))
    for name in ("_finish", "_remove_timer"):
        setattr(operator, name, getattr(bake_ops.CAUSTICS_OT_bake, name).__get__(operator))

    def modal(kind, value="NOTHING"):
        return bake_ops.CAUSTICS_OT_bake.modal(operator, bpy.context, types.SimpleNamespace(type=kind, value=value))

    assert modal("TIMER") == {"RUNNING_MODAL"} and operator._bake.job.done == 1
    assert modal("MOUSEMOVE") == {"PASS_THROUGH"} and operator._bake.job.done == 1
    assert modal("ESC", "PRESS") == {"CANCELLED"}
    assert operator.reports == [({"WARNING"}, operator._bake.message)] and "after 1 of 3" in operator._bake.message
    assert json.loads((tmp_path / "bake.json").read_text())["status"] == "cancelled"


def test_modal_bake_runs_to_the_end_like_bake(flat, tmp_path):
    """Ticking until done gives bake()'s files: every frame, status ``complete``."""
    import bpy

    bake_ops = ext("operators.bake")
    settings = ext("addon.blender.settings").BakeSettings(frames=(1, 2), out_dir=str(tmp_path), resolution=16,
                                                  backend="cpu", ior=IOR)
    modal = bake_ops.ModalBake(bpy.context, settings)
    outcomes = [modal.tick(bpy.context) for _ in range(2)]
    assert outcomes == [None, "FINISHED"]
    record = json.loads((tmp_path / "bake.json").read_text())
    assert record["status"] == "complete" and [f["frame"] for f in record["frames"]] == [1, 2]


def test_auto_detect_sets_roles_and_says_what_is_wrong(flat):
    """Auto-detect on the flat scene: water, sun, floor, board found and their roles set, the IOR
    read from the Glass BSDF plugged into the water material's output; then two water candidates,
    a receiver without UVs and a sun below the horizon are each listed with their reason."""
    import bpy

    water = flat.objects["Water"]
    material = bpy.data.materials.new("Glass")
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    tree = material.node_tree
    glass = tree.nodes.new("ShaderNodeBsdfGlass")
    glass.inputs["IOR"].default_value = 1.31
    output = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    tree.links.new(glass.outputs["BSDF"], output.inputs["Surface"])  # the material's Principled BSDF stays
    water.data.materials.append(material)
    assert bpy.ops.caustics.auto_detect() == {"FINISHED"}
    props = flat.caustic_volumes
    found = {(f.role, f.object_name): f for f in props.findings}
    assert found["Water", "Water"].level == "OK" and "1.310 from its material" in found["Water", "Water"].reason
    assert math.isclose(props.ior, 1.31, rel_tol=1e-6)
    assert found["Light", "Sun"].level == "OK" and "30° from vertical" in found["Light", "Sun"].reason
    assert found["Receiver", "Floor"].level == "OK" and found["Occluder", "Board"].level == "OK"
    assert (water.caustic_volumes.role, flat.objects["Floor"].caustic_volumes.role,
            flat.objects["Board"].caustic_volumes.role) == ("WATER", "RECEIVER", "OCCLUDER")
    assert props.light == flat.objects["Sun"]

    water.caustic_volumes.role = "AUTO"
    bpy.ops.mesh.primitive_grid_add(size=1.0, location=(3, 0, 0))
    bpy.context.active_object.name = "Water.001"
    bpy.context.active_object.data.materials.append(material)  # a second glass surface: ambiguous
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0, 0, -0.6))
    bpy.context.active_object.name = "Pebble"
    bpy.context.active_object.data.uv_layers.remove(bpy.context.active_object.data.uv_layers[0])
    flat.objects["Sun"].rotation_euler = (0.0, math.radians(100.0), 0.0)
    assert bpy.ops.caustics.auto_detect() == {"FINISHED"}
    found = {(f.role, f.object_name): f for f in flat.caustic_volumes.findings}
    assert found["Water", "Water"].level == "ERROR" and "2 water candidates" in found["Water", "Water"].reason
    assert found["Light", "Sun"].level == "WARNING" and "below the horizon" in found["Light", "Sun"].reason
    assert water.caustic_volumes.role == "AUTO"  # nothing ambiguous is assigned
    water.caustic_volumes.role = "WATER"
    flat.objects["Floor"].caustic_volumes.role = "AUTO"
    assert bpy.ops.caustics.auto_detect() == {"FINISHED"}
    found = {(f.role, f.object_name): f for f in flat.caustic_volumes.findings}
    # as the bake treats it: an occluder (it casts underwater shadows), flagged for its missing UV map
    assert found["Occluder", "Pebble"].level == "WARNING" and "no UV map" in found["Occluder", "Pebble"].reason


def test_add_example_pool_keeps_the_file_and_is_ready_to_preview(extension):
    """Add Example Pool into a file that has objects: they stay, the pool arrives in its own
    collection with its roles, the status list is clean, and its frame state is prepared."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add(location=(10, 0, 5))  # above the pool's water: an occluder
    bpy.context.active_object.name = "Suzanne"
    assert bpy.ops.caustics.add_example_pool(grid=16) == {"FINISHED"}
    scene = bpy.context.scene
    assert "Suzanne" in scene.objects and "Example Pool" in bpy.data.collections
    assert {f.level for f in scene.caustic_volumes.findings} == {"OK"}
    assert scene.objects["Water"].caustic_volumes.role == "WATER" and scene.camera.name == "Camera"
    assert scene.caustic_volumes.ior == pytest.approx(1.333)
    renderer = ext("addon.ui.viewport").PreviewRenderer()
    state = renderer.frame_state(scene, bpy.context.evaluated_depsgraph_get())
    assert state is not None and len(state.receivers) == 7 and len(state.beams) > 400  # 450 water triangles
    assert sorted(o.name for o in state.scene.occluders) == ["DivingBoard", "Suzanne"]
