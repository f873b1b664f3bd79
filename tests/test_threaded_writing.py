"""The files of a frame written with the encoding pool (``image_io.worker_pool``): the same bytes
as with one thread, and an encoding error fails the write with its own message and leaves no
half-written file."""

import math

import numpy as np
import pytest

from addon.core.io import image_io

pytestmark = pytest.mark.skipif(image_io.thread_count() < 2, reason="one CPU: no pool")


def _image(height=100, width=77, seed=3):
    rng = np.random.default_rng(seed)
    rgb = np.abs(rng.normal(size=(height, width, 3))) * np.linspace(0.1, 3.0, width)[None, :, None] * 50.0
    rgb[5:9, 10:20] = 1e6  # beyond half floats: clipped, counted
    return rgb


@pytest.mark.parametrize("half", [False, True])
@pytest.mark.parametrize("height", [100, 16, 7, 512])
def test_pooled_exr_is_the_same_bytes(tmp_path, half, height):
    rgb = _image(height)
    one, pooled = tmp_path / "one.exr", tmp_path / "pooled.exr"
    clipped = image_io.write_exr(str(one), rgb, half=half)
    assert image_io.write_exr(str(pooled), rgb, half=half, pool=image_io.worker_pool()) == clipped
    assert clipped == (int(np.count_nonzero(rgb > image_io.HALF_MAX)) if half else 0) and (clipped or not half)
    assert one.read_bytes() == pooled.read_bytes()


@pytest.mark.parametrize("height", [100, 64, 300, 1])
def test_pooled_preview_is_the_same_bytes(tmp_path, height):
    from addon.commands.bake import PreviewPng, preview_rgb8

    rgb = _image(height)
    path = tmp_path / "one.png"
    image_io.write_png(str(path), preview_rgb8(rgb, 40.0))
    assert PreviewPng(rgb, 40.0, image_io.worker_pool()).result() == path.read_bytes()


def test_a_failing_block_fails_the_exr_and_leaves_nothing(tmp_path, monkeypatch):
    """A block whose encoding raises: write_exr raises that error; neither the file nor a
    temporary is left, and the previous file is kept."""
    path = tmp_path / "0001.exr"
    path.write_bytes(b"previous")
    calls = []
    predict = image_io._exr_predict

    def failing(raw):
        calls.append(1)
        if len(calls) == 3:
            raise MemoryError("block 3 could not be encoded")
        return predict(raw)

    monkeypatch.setattr(image_io, "_exr_predict", failing)
    with pytest.raises(MemoryError, match="block 3"):
        image_io.write_exr(str(path), _image(200), pool=image_io.worker_pool())
    assert [p.name for p in tmp_path.iterdir()] == ["0001.exr"] and path.read_bytes() == b"previous"


def _state(resolution_receivers=("Floor", "Wall")):
    """Flat water (2 triangles, a sun at 30°) over two 1 m² receivers 1 m down (UVs 0–1)."""
    from addon.core.frame_state import FrameState
    from addon.core.light.beams import build_beams
    from addon.core.light.lights import Light
    from addon.core.scene_data import ReceiverMesh, SceneData, WaterMesh
    from addon.core.water.water_space import WaterSpace

    tilt = math.radians(30.0)
    light = Light("SUN", np.ones(3), 2.0, direction=np.array([-math.sin(tilt), 0.0, -math.cos(tilt)]))
    vertices = np.array([[-3, -3, 0], [3, -3, 0], [3, 3, 0], [-3, 3, 0]], dtype=float)
    triangles = np.array([[0, 1, 2], [0, 2, 3]])
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    beams = build_beams(vertices, triangles, normals, light, 1.333)
    corners = np.array([[[-0.5, -0.5, -1], [0.5, -0.5, -1], [0.5, 0.5, -1]],
                        [[-0.5, -0.5, -1], [0.5, 0.5, -1], [-0.5, 0.5, -1]]])
    meshes = [ReceiverMesh(name, corners[:, :, :2] + 0.5, corners, np.tile([0.0, 0.0, 1.0], (2, 3, 1)))
              for name in resolution_receivers]
    data = SceneData(WaterSpace(np.zeros(3), np.eye(3)), WaterMesh("Water", vertices, triangles, normals),
                     meshes, light, 1.333, light_name="Sun")
    return FrameState.from_arrays(beams, meshes, frame=4, scene=data)


def _files(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.blender
@pytest.mark.parametrize("options", [{}, {"half": True}, {"png16": True}, {"previews": False}])
def test_a_frame_baked_with_the_pool_is_the_one_thread_bytes(tmp_path, monkeypatch, options):
    from addon.blender.settings import BakeSettings
    from addon.commands import bake as bake_module

    records = {}
    for name, threads in (("one", 1), ("pooled", image_io.MAX_THREADS)):
        monkeypatch.setattr(image_io, "MAX_THREADS", threads)
        assert (image_io.worker_pool() is None) == (threads == 1)
        settings = BakeSettings(frames=(4,), out_dir=str(tmp_path / name), resolution=100, **options)
        records[name] = bake_module.bake_frame(_state(), settings, "cpu")
    one, pooled = _files(tmp_path / "one"), _files(tmp_path / "pooled")
    assert one == pooled and len(one) == (2 if options.get("previews") is False else 4)
    for name in ("Floor", "Wall"):
        entries = [{k: v for k, v in records[t]["receivers"][name].items() if k != "exr"} for t in records]
        assert entries[0] == entries[1]


@pytest.mark.blender
def test_a_failing_preview_fails_the_frame_after_its_exr(tmp_path, monkeypatch):
    """The preview's tone map raising on the pool: bake_frame raises that error; the EXR (whole,
    in ``written``) is all the frame left: no PNG, no temporary."""
    from addon.blender.settings import BakeSettings
    from addon.commands import bake as bake_module

    tone = bake_module.preview_rgb8

    def failing(image, reference, band_rows=256):
        if len(image) < bake_module.PREVIEW_BAND:  # the last band
            raise ValueError("tone map failed in the last band")
        return tone(image, reference, band_rows)

    monkeypatch.setattr(bake_module, "preview_rgb8", failing)
    written = []
    with pytest.raises(ValueError, match="last band"):
        bake_module.bake_frame(_state(("Floor",)), BakeSettings(frames=(4,), out_dir=str(tmp_path), resolution=100),
                               "cpu", written=written)
    assert written == [str(tmp_path / "Floor" / "0004.exr")]
    assert sorted(str(p) for p in tmp_path.rglob("*") if p.is_file()) == written


@pytest.mark.blender
def test_a_failing_exr_block_fails_the_frame_and_leaves_no_file(tmp_path, monkeypatch):
    from addon.blender.settings import BakeSettings
    from addon.commands import bake as bake_module

    def failing(raw):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(image_io, "_exr_predict", failing)
    written = []
    with pytest.raises(OSError, match="No space left"):
        bake_module.bake_frame(_state(("Floor",)), BakeSettings(frames=(4,), out_dir=str(tmp_path), resolution=100),
                               "cpu", written=written)
    assert written == [] and not [p for p in tmp_path.rglob("*") if p.is_file()]
