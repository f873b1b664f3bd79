"""The picture of reflected caustics on the demo pool's walls (docs/reflections_pool.png).

    blender -b --python examples/reflections_picture.py -- --out docs/reflections_pool.png [--grid 120]

Builds the demo pool (``pool_scene.build``), adds a camera over the south-east corner looking at
the north-west corner (both walls there cross the water line), and renders frame 1 with the
extension's ``render`` three times: the shaded pass (K_a 0.5 W/m², as ``./dev demo``), and the
irradiance with and without reflections. Left: the shaded render, tone-mapped as ``./dev demo``'s
picture; right: the reflected light alone (irradiance with reflections minus without: the pixels
under the water are the same bits, so it is exactly the reflected part), x/(1+x) over its own mean
on the walls above the water, which flat water would make S·R(30°)·(n·(−r)) ≈ 0.03 W/m² there.
"""

import argparse
import os
import sys
import tempfile

import bpy
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [HERE, os.path.dirname(HERE)]

import pool_scene  # noqa: E402

from addon.blender.settings import RenderSettings  # noqa: E402
from addon.commands.bake import preview_rgb8  # noqa: E402
from addon.commands.render import render  # noqa: E402
from addon.core.io.image_io import write_png  # noqa: E402

WIDTH, HEIGHT = 480, 360
DEMO_FLOOR_RADIANCE = 0.8 * (0.5 + 3.0 * np.cos(np.radians(30)) * 0.98) / np.pi  # tools/exr_to_png.py's


def add_camera(scene):
    """A camera 0.9 m above the water over the south-east corner, looking at the north-west corner."""
    camera = bpy.data.objects.new("WallCamera", bpy.data.cameras.new("WallCamera"))
    camera.location = (0.2, 0.5, 0.55)
    target = np.array([-1.6, 2.0, -0.15])
    forward = target - np.array(camera.location)
    camera.rotation_euler = (np.arctan2(np.hypot(forward[0], forward[1]), -forward[2]), 0.0,
                             np.arctan2(forward[1], forward[0]) - np.pi / 2)
    camera.data.lens = 22.0
    scene.collection.objects.link(camera)
    return camera


def main(argv):
    parser = argparse.ArgumentParser(prog="reflections_picture.py")
    parser.add_argument("--out", required=True, help="the PNG to write")
    parser.add_argument("--grid", type=int, default=120, help="water vertices per side")
    args = parser.parse_args(argv)
    scene = pool_scene.build(args.grid)
    add_camera(scene)
    images = {}
    with tempfile.TemporaryDirectory() as folder:
        for name, extra in (("shaded", {"render_pass": "shaded", "ambient": 0.5}), ("with", {}),
                            ("without", {"reflections": False})):
            settings = RenderSettings(camera="WallCamera", frame=1, out=os.path.join(folder, f"{name}.exr"),
                                      width=WIDTH, height=HEIGHT, **extra)
            images[name] = render(bpy.context, settings).image.astype(np.float64)
    reflected = np.maximum(images["with"] - images["without"], 0.0)
    lit = reflected[..., 0] > 0.0
    reference = float(reflected[lit].mean()) if lit.any() else 1.0
    gap = np.full((HEIGHT, 8, 3), 255, np.uint8)
    picture = np.concatenate([preview_rgb8(images["shaded"], DEMO_FLOOR_RADIANCE), gap,
                              preview_rgb8(reflected, reference)], axis=1)
    write_png(os.path.abspath(args.out), picture)
    print(f"reflections_picture: wrote {os.path.abspath(args.out)}; the reflected light's mean where it lands "
          f"{reference:.4f} W/m² on {int(lit.sum())} pixels, brightest {reflected.max() / reference:.1f}× that")


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
