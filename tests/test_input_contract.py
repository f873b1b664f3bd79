"""Issue 11: every unusual input gets a clear outcome, one test per example of the issue.

Through the ``bake``/``render`` commands on scenes of ``tests/scenes/build_scenes.py``: exit
code 0 with a warning naming the object at fault, or 1 with one line naming it; never a
traceback, a file outside ``--out``, an inf in an EXR or an all-zero bake without a warning.
The in-process tests check what the bake loop relies on (``bake_frame`` records each file as it
is written; float32 overflow names the light) and the bounded memory of banded UV bakes.
"""

import json
import math

import numpy as np
import pytest
from fuzz.contract import read_exr
from test_optics import fresnel_angles

from conftest import REPO_ROOT, run_blender

SUN_STRENGTH, SUN_TILT, SUN_COLOUR = 2.0, math.radians(30.0), np.array([1.0, 0.9, 0.8])
IOR = 1.333


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    if not __import__("conftest").HAS_BPY:
        pytest.skip("bpy is not installed in this Python")
    out = tmp_path_factory.mktemp("scenes")
    result = run_blender("-b", "--python", REPO_ROOT / "tests/scenes/build_scenes.py", "--", out)
    assert result.returncode == 0, result.stdout + result.stderr
    return out


def bake(scenes, scene, out, *extra, frames="1", backend="cpu"):
    return run_blender("--command", "caustic_volumes", "bake", scenes / f"{scene}.blend", "--frames", frames,
                       "--out", out, "--resolution", "32", "--backend", backend, *extra)


def render(scenes, scene, out, camera="Cam", *extra):
    return run_blender("--command", "caustic_volumes", "render", scenes / f"{scene}.blend", "--camera", camera,
                       "--frame", "1", "--out", out, "--width", "32", "--height", "24", *extra)


def errors(result):
    """stderr lines that are ours (Mesa's EGL lines are harmless)."""
    return [line for line in result.stderr.splitlines() if not line.startswith("EGL Error")]


def assert_refused(result, message, out=None):
    """Exit 1, one line naming the object and the problem, no traceback, no file under ``out``."""
    assert result.returncode == 1, result.stdout + result.stderr
    lines = errors(result)
    assert len(lines) == 1 and lines[0].startswith("caustic_volumes: error: ") and message in lines[0], lines
    assert "Traceback" not in result.stdout + result.stderr
    if out is not None and out.exists():
        assert not [p for p in out.rglob("*") if p.is_file()]


def assert_baked(result, out):
    """Exit 0, no traceback; returns bake.json. Every EXR under ``out`` is listed there and finite,
    and every all-zero one has a warning naming its receiver at its frame."""
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    report = json.loads((out / "bake.json").read_text())
    listed = {r["exr"] for f in report["frames"] for r in f["receivers"].values()}
    assert {str(p) for p in out.rglob("*.exr")} == listed
    for record in report["frames"]:
        for name, receiver in record["receivers"].items():
            image = read_exr(receiver["exr"])
            assert np.all(np.isfinite(image)) and image.min() >= 0.0
            if image.max() == 0.0:
                assert any(f"frame {record['frame']}: {name}: " in w for w in report["warnings"]), (name, report)
    return report


def flat_floor():
    t, _ = fresnel_angles(SUN_TILT, IOR)
    return SUN_STRENGTH * math.cos(SUN_TILT) * t * SUN_COLOUR


# --- UVs that cover no texel centre ---

UV_CASES = [("uv_collapsed", "points"), ("uv_outside", "points"), ("uv_tiny_island", "points"),
            ("uv_collapsed", "exact"), ("uv_outside", "exact")]


@pytest.mark.blender
@pytest.mark.parametrize("scene, integration", UV_CASES)
def test_uvs_covering_no_texel_give_a_warning_and_an_empty_bake(scenes, tmp_path, scene, integration):
    """Point samples: no texel centre covered; exact texel integration: no texel area covered."""
    report = assert_baked(bake(scenes, scene, tmp_path, "--integration", integration), tmp_path)
    assert read_exr(tmp_path / "Floor" / "0001.exr").max() == 0.0
    assert read_exr(tmp_path / "Wall" / "0001.exr").max() > 0.0  # the wall still baked
    what = "texel centre" if integration == "points" else "texel"
    assert any(f"Floor: its bake is all zero: its UV map covers no {what} at 32×32" in w for w in report["warnings"])
    assert report["frames"][0]["receivers"]["Floor"]["samples"] == 0


@pytest.mark.blender
def test_a_uv_island_smaller_than_a_texel_is_integrated_exactly(scenes, tmp_path):
    """With exact texel integration (the default) the tiny island is not lost: the texel holding it
    gets its mean irradiance over the texel's area, the island's share of S·cos θᵢ·T."""
    assert_baked(bake(scenes, "uv_tiny_island", tmp_path), tmp_path)
    floor = read_exr(tmp_path / "Floor" / "0001.exr")
    assert floor.max() > 0.0 and np.count_nonzero(floor[..., 0]) <= 4


@pytest.mark.blender
def test_uv_warp_moving_uvs_out_at_a_later_frame(scenes, tmp_path):
    """Frame 1 bakes the analytic floor; frame 2 (UVs moved out by a UV Warp) is empty, with a
    warning for that frame; the bake succeeds (``failed`` stays null because nothing failed)."""
    report = assert_baked(bake(scenes, "uv_warp_later", tmp_path, "--integration", "points", frames="1-2"), tmp_path)
    assert np.allclose(read_exr(tmp_path / "Floor" / "0001.exr"), flat_floor(), rtol=5e-3)
    assert read_exr(tmp_path / "Floor" / "0002.exr").max() == 0.0
    assert any(w.startswith("frame 2: Floor: its bake is all zero: its UV map covers no texel centre")
               for w in report["warnings"])
    assert not report["failed"] and [f["frame"] for f in report["frames"]] == [1, 2]


# --- receiver names and the file system ---

@pytest.mark.blender
def test_receivers_named_dot_and_dot_dot_stay_inside_the_output_folder(scenes, tmp_path):
    out = tmp_path / "out"
    report = assert_baked(bake(scenes, "receivers_dot_names", out), out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # nothing beside --out
    assert (out / "__" / "0001.exr").is_file() and (out / "_" / "0001.exr").is_file()
    assert not (out / "0001.exr").exists()
    assert sorted(report["receivers"]) == [".", ".."]


@pytest.mark.blender
def test_receiver_named_like_the_report_is_refused_before_the_first_frame(scenes, tmp_path):
    assert_refused(bake(scenes, "receiver_bake_json", tmp_path / "out"),
                   "bake.json: its output folder would be 'bake.json', a name reserved for the bake report",
                   tmp_path / "out")


def test_folder_names_are_safe_and_clashes_found():
    """Pure: hostile names map to safe folders; clashes (case, Unicode form) and reserved names raise."""
    from addon.blender.settings import folder_name, receiver_folders
    from addon.core.errors import CausticInputError

    assert [folder_name(n) for n in ("..", ".", " .x. ", "a/b", "c\\d", "e:f", "tab\there", "é", "")] == [
        "__", "_", "__x__", "a_b", "c_d", "e_f", "tab_here", "é", "_"]
    assert len(folder_name("ü" * 200).encode()) <= 200
    for names in (["Floor", "floor"], ["Tile/A", "Tile_A"], ["\u00e9", "e\u0301"], ["..", "__"]):
        with pytest.raises(CausticInputError, match="would be the same as"):
            receiver_folders(names)
    for name in ("bake.json", "BAKE.JSON", "CON", "nul.txt", "Com1"):
        with pytest.raises(CausticInputError, match="reserved"):
            receiver_folders([name])


# --- a light too strong for float32 ---

@pytest.mark.blender
@pytest.mark.parametrize("backend", ["cpu", pytest.param("gpu", marks=pytest.mark.gpu)])
def test_a_light_too_strong_for_float32_is_refused_naming_it(scenes, tmp_path, backend):
    assert_refused(bake(scenes, "strong_light", tmp_path / "out", backend=backend),
                   "frame 1: Sun: its light is too strong for float32", tmp_path / "out")


@pytest.mark.gpu
def test_render_with_a_light_too_strong_for_float32_names_it(scenes, tmp_path):
    assert_refused(render(scenes, "strong_light", tmp_path / "x.exr"), "Sun: its light is too strong for float32")
    assert not (tmp_path / "x.exr").exists()


def _overlapping_state(strength, copies=10, receivers=("Floor",)):
    """A frame state from arrays: flat water (2 triangles, sun at 30°) whose beams are each
    repeated ``copies`` times, over a 1 m² floor 1 m down (UVs 0–1)."""
    from addon.core.frame_state import FrameState
    from addon.core.light.beams import build_beams
    from addon.core.light.lights import Light
    from addon.core.scene_data import ReceiverMesh, SceneData, WaterMesh
    from addon.core.water.water_space import WaterSpace

    light = Light("SUN", np.ones(3), strength, direction=np.array([-math.sin(SUN_TILT), 0.0, -math.cos(SUN_TILT)]))
    vertices = np.array([[-3, -3, 0], [3, -3, 0], [3, 3, 0], [-3, 3, 0]], dtype=float)
    triangles = np.array([[0, 1, 2], [0, 2, 3]])
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    beams = build_beams(vertices, triangles, normals, light, IOR)
    beams = beams.subset(np.tile(np.arange(len(beams)), copies))
    corners = np.array([[[-0.5, -0.5, -1], [0.5, -0.5, -1], [0.5, 0.5, -1]],
                        [[-0.5, -0.5, -1], [0.5, 0.5, -1], [-0.5, 0.5, -1]]])
    uv = corners[:, :, :2] + 0.5
    meshes = [ReceiverMesh(name, uv, corners, np.tile([0.0, 0.0, 1.0], (2, 3, 1))) for name in receivers]
    data = SceneData(WaterSpace(np.zeros(3), np.eye(3)), WaterMesh("Water", vertices, triangles, normals),
                     meshes, light, IOR, light_name="Sun")
    return FrameState.from_arrays(beams, meshes, frame=4, scene=data)


@pytest.mark.blender
@pytest.mark.parametrize("backend", ["cpu", pytest.param("gpu", marks=pytest.mark.gpu)])
def test_irradiance_beyond_float32_after_the_cast_names_the_light(tmp_path, backend, extension):
    """50 overlapping beams of 0.85e37 W/m² each (each fits float32): their sum, 4.2e38, fits
    float64 but not float32 (on the GPU its float32 sums overflow): ``CausticInputError`` naming
    the light, no EXR written; at 1e36 the same bake succeeds."""
    from addon.blender.settings import BakeSettings
    from addon.commands.bake import bake_frame
    from addon.core.errors import CausticInputError

    state = _overlapping_state(1e37, copies=50)
    settings = BakeSettings(frames=(4,), out_dir=str(tmp_path), resolution=8)
    with pytest.raises(CausticInputError, match=r"^Sun: the irradiance on Floor at frame 4 reaches 4\.2\d*e\+38"):
        bake_frame(state, settings, backend)
    assert not list(tmp_path.rglob("*.exr"))
    peak = bake_frame(_overlapping_state(1e36, copies=50), settings, backend)["receivers"]["Floor"]["max_irradiance"]
    assert peak == pytest.approx(50 * 1e36 * math.cos(SUN_TILT) * fresnel_angles(SUN_TILT, IOR)[0], rel=1e-6)


# --- memory: any accepted setting runs in bounded memory, or is refused up front ---

def test_settings_beyond_the_machines_memory_are_refused_up_front(tmp_path, monkeypatch):
    from addon.blender import settings as settings_module
    from addon.core.errors import CausticInputError

    big = settings_module.BakeSettings(frames=(1,), out_dir=str(tmp_path), resolution=16384)
    monkeypatch.setattr(settings_module, "available_memory", lambda: 2 * 2 ** 30)
    with pytest.raises(CausticInputError, match=r"--resolution 16384 needs about \d+\.\d GiB of memory and 2\.0 GiB "
                                                r"are available: lower --resolution"):
        settings_module.check_bake(big)
    monkeypatch.setattr(settings_module, "available_memory", lambda: 64 * 2 ** 30)
    settings_module.check_bake(big)  # fits: accepted
    assert settings_module.bake_memory(1024, 16) < 2 * 2 ** 30  # 12 GiB before banding


def test_banded_uv_bake_is_identical_and_its_memory_is_bounded():
    """The same texels whatever the band size (bit-identical); the peak traced by tracemalloc at
    256² × 4² samples in bands of 2¹⁶ stays within the image + a band at the bytes per sample the
    up-front check assumes (``BAND_BYTES_PER_SAMPLE``), and far below the unbanded peak."""
    import tracemalloc

    from addon.blender.settings import BAND_BYTES_PER_SAMPLE
    from addon.pipeline import draw_uv

    state = _overlapping_state(SUN_STRENGTH, copies=1)
    small = draw_uv(state, 0, 64, 3, integration="points", band_samples=1000)
    whole = draw_uv(state, 0, 64, 3, integration="points", band_samples=10 ** 9)
    assert np.array_equal(small.image, whole.image) and small.samples == whole.samples
    t, _ = fresnel_angles(SUN_TILT, IOR)
    assert np.allclose(whole.image, SUN_STRENGTH * math.cos(SUN_TILT) * t, rtol=1e-9)
    peaks = {}
    for band in (1 << 16, 10 ** 9):
        tracemalloc.start()
        draw_uv(state, 0, 256, 4, integration="points", band_samples=band)
        peaks[band] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peaks[1 << 16] < 256 * 256 * 24 + (1 << 16) * BAND_BYTES_PER_SAMPLE + 16e6
    assert peaks[1 << 16] < peaks[10 ** 9] / 5


# --- all-zero bakes always warn, naming the object at fault ---

ZERO = [
    ("water_degenerate", (), "1", "frame 1: Water: all 2 of its triangles are degenerate"),
    ("water_zero_scale", (), "1", "frame 1: Water: all 800 of its triangles are degenerate"),
    ("point_under_water", (), "1", "frame 1: Lamp: the point light is at or below the water's surface"),
    ("spot_away", (), "1", "frame 1: Lamp: the spot's cone (45°) misses the water"),
    ("spot_narrow", (), "1", "frame 1: Lamp: the spot's cone (1°) misses the water"),
    ("receiver_above", ("--receivers", "Floor,Lid", "--no-reflections"), "1",
     "frame 1: Lid: it lies wholly above the water"),
    ("receiver_above", ("--receivers", "Floor,Lid"), "1",  # facing up: the reflected light cannot reach it
     "frame 1: Lid: its bake is all zero: it lies wholly above the water and no light reflected by Water reaches it"),
    ("water_collapses_at_frame_2", (), "1-2", "frame 2: Water: all 800 of its triangles are degenerate"),
]


@pytest.mark.blender
@pytest.mark.parametrize("scene, extra, frames, warning", ZERO, ids=[z[0] + ("" if "--no-reflections" not in z[1] else
                                                                              "_no_reflections") for z in ZERO])
def test_all_zero_bakes_warn_naming_the_object(scenes, tmp_path, scene, extra, frames, warning):
    report = assert_baked(bake(scenes, scene, tmp_path, *extra, frames=frames), tmp_path)
    assert any(w.startswith(warning) for w in report["warnings"]), report["warnings"]
    assert not any("sun is at or below" in w for w in report["warnings"])


# --- warnings that name the right object ---

@pytest.mark.blender
def test_water_scaled_to_zero_on_an_axis_is_blamed_not_the_sun(scenes, tmp_path):
    report = assert_baked(bake(scenes, "water_flattened", tmp_path), tmp_path)
    assert any(w.startswith("frame 1: Water: all 800 of its triangles are degenerate") for w in report["warnings"])
    assert not any("Sun" in w for w in report["warnings"])


@pytest.mark.blender
def test_vertical_water_is_blamed_not_the_sun(scenes, tmp_path):
    report = assert_baked(bake(scenes, "water_vertical", tmp_path), tmp_path)
    assert any(w.startswith("frame 1: Water: the water is tilted 90° from horizontal") for w in report["warnings"])
    assert not any("Sun" in w for w in report["warnings"])


@pytest.mark.blender
def test_a_water_vertex_at_1e30_is_refused_naming_the_water(scenes, tmp_path):
    assert_refused(bake(scenes, "water_far_vertex", tmp_path / "out"), "frame 1: Water: the water spans 1e+30 m",
                   tmp_path / "out")


@pytest.mark.blender
@pytest.mark.parametrize("backend", ["cpu", pytest.param("gpu", marks=pytest.mark.gpu)])
def test_a_water_vertex_far_below_still_bakes(scenes, tmp_path, backend):
    """Fuzz find: a spike 3·10⁵ m deep made the float32-padded candidate box reach below the
    hierarchy's bottom (a ValueError traceback). Now it bakes, the floor lit where the flat part is."""
    assert_baked(bake(scenes, "water_deep_spike", tmp_path, backend=backend), tmp_path)
    assert read_exr(tmp_path / "Floor" / "0001.exr").max() > 0.0


# --- objects that are not part of the scene, cameras the renderer does not model ---

@pytest.mark.blender
@pytest.mark.parametrize("scene, extra, message", [
    ("water_excluded", ("--water", "Water"), "Water: the water is not in view layer 'ViewLayer'"),
    ("panel_light_elsewhere", (), "Stray: the Caustics panel's light is not in scene 'Scene'"),
])
def test_objects_outside_the_scene_are_refused(scenes, tmp_path, scene, extra, message):
    assert_refused(bake(scenes, scene, tmp_path / "out", *extra), message, tmp_path / "out")


@pytest.mark.blender
def test_a_receiver_disabled_for_rendering_is_baked_with_a_warning(scenes, tmp_path):
    report = assert_baked(bake(scenes, "receiver_hidden", tmp_path, "--receivers", "Floor,Wall"), tmp_path)
    assert "Wall: used as a receiver although it is disabled for rendering" in report["warnings"]
    auto = assert_baked(bake(scenes, "receiver_hidden", tmp_path / "auto"), tmp_path / "auto")
    assert auto["receivers"] == ["Floor"]  # auto-detection skips it


@pytest.mark.gpu
@pytest.mark.parametrize("camera, message", [
    ("Pano", "Pano: pano cameras are not supported; use a perspective or orthographic camera"),
    ("Flat", "Flat: its transform is singular (a scale of 0"),
])
def test_cameras_the_renderer_does_not_model_are_refused(scenes, tmp_path, camera, message):
    result = render(scenes, "cameras", tmp_path / "x.exr", camera)
    assert_refused(result, message)
    assert "Singular matrix" not in result.stderr and not (tmp_path / "x.exr").exists()


@pytest.mark.gpu
def test_orthographic_camera_renders_the_analytic_floor(scenes, tmp_path):
    """An orthographic camera 2 m wide over the 2 m floor: every pixel is S·cos θᵢ·T·colour."""
    result = render(scenes, "cameras", tmp_path / "o.exr", "Ortho")
    assert result.returncode == 0, result.stderr
    assert np.allclose(read_exr(tmp_path / "o.exr")[2:-2, 2:-2], flat_floor(), rtol=5e-3)


# --- output paths ---

@pytest.mark.blender
def test_an_empty_output_path_is_a_usage_error(scenes, tmp_path):
    result = run_blender("--command", "caustic_volumes", "bake", scenes / "flat.blend", "--frames", "1", "--out", "",
                         cwd=tmp_path)
    assert result.returncode == 2 and "argument --out: must name a path" in result.stderr
    assert not list(tmp_path.iterdir())
    result = run_blender("--command", "caustic_volumes", "render", scenes / "flat.blend", "--camera", "Cam",
                         "--frame", "1", "--out", "", cwd=tmp_path)
    assert result.returncode == 2 and not list(tmp_path.iterdir())


@pytest.mark.blender
def test_render_refuses_an_output_that_is_not_exr(scenes, tmp_path):
    result = render(scenes, "cameras", tmp_path / "x.png")
    assert_refused(result, "render writes OpenEXR: the output file must end in .exr")
    assert not (tmp_path / "x.png").exists()


@pytest.mark.blender
def test_object_names_with_newlines_stay_on_one_line(scenes, tmp_path):
    assert_refused(bake(scenes, "flat", tmp_path / "out", "--water", "Bad\nName"), "Bad\\nName: no object")


# --- what the bake loop relies on ---

@pytest.mark.blender
def test_bake_frame_records_each_file_as_soon_as_it_is_written(tmp_path, monkeypatch, extension):
    """A write failing at the second receiver: the ``written`` list passed in (what the bake loop
    records for a failed frame) names exactly the files in place."""
    from addon.blender.settings import BakeSettings
    from addon.commands import bake as bake_module

    state = _overlapping_state(2.0, copies=1, receivers=("Floor", "Wall"))
    writes = []
    original = bake_module.write_exr

    def failing_exr(path, image, **options):
        writes.append(path)
        if len(writes) == 2:
            raise OSError(28, "No space left on device", path)
        return original(path, image, **options)

    monkeypatch.setattr(bake_module, "write_exr", failing_exr)
    written = []
    with pytest.raises(OSError):
        bake_module.bake_frame(state, BakeSettings(frames=(4,), out_dir=str(tmp_path), resolution=8), "cpu",
                               written=written)
    assert [str(tmp_path / f) for f in ("Floor/0004.exr", "Floor/0004.png")] == written
    assert sorted(str(p) for p in tmp_path.rglob("*") if p.is_file()) == written


@pytest.mark.gpu
def test_banded_gpu_uv_bake_matches_the_whole_image(extension):
    """The GPU G-buffer drawn a band of rows at a time (a clip-space band matrix) gives the same
    texels and values as one whole-image pass (float32: within 1e-6), and the analytic floor."""
    from addon.pipeline import draw_uv

    state = _overlapping_state(SUN_STRENGTH, copies=1)
    small = draw_uv(state, 0, 48, 2, backend="gpu", integration="points", band_samples=700)
    whole = draw_uv(state, 0, 48, 2, backend="gpu", integration="points", band_samples=10 ** 9)
    assert small.samples == whole.samples == 96 * 96
    assert np.allclose(small.image, whole.image, rtol=1e-6)
    t, _ = fresnel_angles(SUN_TILT, IOR)
    assert np.allclose(whole.image, SUN_STRENGTH * math.cos(SUN_TILT) * t, rtol=1e-4)
