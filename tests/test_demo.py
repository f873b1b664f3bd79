"""``./dev demo DIR``, as a newcomer runs it: it ends with a picture and a clean bake summary.

Runs the real script (setup is a no-op once ``./dev setup`` has run) into a temporary folder and
checks what it prints and writes: exit 0; no warning, no Mesa ``EGL Error`` line and no Blender
``Not freed memory blocks`` line; the bake summary naming the five receivers the sun reaches;
bake.json complete with no warnings; and ``DIR/view.png`` (its path printed last) showing caustics:
on the floor under the demo camera the brightest pixels are far brighter than the typical one.
"""

import json
import subprocess

import numpy as np
import pytest

from conftest import REPO_ROOT

pytestmark = [pytest.mark.blender, pytest.mark.gpu]  # the picture is a render: Blender 5.2's GPU module

RECEIVERS = ["PoolFloor", "WallNorth", "WallWest", "Sphere", "Box"]


def read_png(path):
    """(H, W, 3) 8-bit pixels of a PNG, top row first, through Blender's loader."""
    import bpy

    image = bpy.data.images.load(str(path))
    try:
        width, height = image.size
        pixels = np.empty(width * height * 4, np.float32)
        image.pixels.foreach_get(pixels)
    finally:
        bpy.data.images.remove(image)
    return np.round(pixels.reshape(height, width, 4)[::-1, :, :3] * 255.0)


def test_demo_ends_with_a_picture_and_no_warnings(tmp_path):
    out = tmp_path / "demo out"
    result = subprocess.run([str(REPO_ROOT / "dev"), "demo", str(out)], cwd=REPO_ROOT, capture_output=True,
                            text=True, timeout=600, check=False)
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    for noise in ("warning", "EGL Error", "Not freed memory blocks", "Traceback"):
        assert noise.lower() not in output.lower(), output
    summary = [line for line in result.stdout.splitlines() if line.startswith("caustic_volumes: baked")]
    assert len(summary) == 1 and f"3 frame(s) of 5 receiver(s) ({', '.join(RECEIVERS)})" in summary[0], output
    report = json.loads((out / "bake.json").read_text())
    assert report["status"] == "complete" and report["warnings"] == [] and report["receivers"] == RECEIVERS
    picture = out / "view.png"
    assert result.stdout.strip().splitlines()[-1].endswith(f"look at {picture}")
    pixels = read_png(picture).mean(axis=2)
    assert pixels.shape == (600, 800)
    floor = pixels[300:380, 280:520]  # the pool floor in front of the sphere, seen by the demo camera
    assert np.percentile(floor, 99) > 1.4 * np.median(floor) and np.median(floor) > 40
