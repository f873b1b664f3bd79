"""The README's material picture: the demo pool rendered by Cycles with its bake linked, beside the same
render without it.

    .venv/bin/blender -b --python tools/materials_picture.py -- docs/materials_render.png \
        [--frame 12] [--size 480 360] [--samples 128] [--resolution 256]

Builds the demo pool (120² water), bakes the one frame on the CPU (``--resolution`` texels a side,
exact integration), links the bake into the receivers' materials (``addon.blender.materials.link_bakes``, as
``link`` does: seen through the water, so ×1/η²) and renders the scene camera with Cycles (CPU,
``--samples`` samples, no denoising), then unlinks and renders again. Writes both side by side as
an 8-bit PNG in Blender's own view transform (what a user sees): left linked, right plain Cycles,
whose floor gets no caustics through the specular water under a sun.
"""

import argparse
import os
import sys
import tempfile

import bpy
import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [REPO, os.path.join(REPO, "examples")]

from addon.blender.materials import link_bakes, unlink_bakes  # noqa: E402
from addon.blender.settings import BakeSettings  # noqa: E402
from addon.commands.bake import bake  # noqa: E402
from addon.core.io.image_io import write_png  # noqa: E402


def cycles_render(scene, path, samples):
    """Render the scene camera with Cycles into the PNG ``path``; returns its (H, W, 3) uint8, bottom row first."""
    scene.render.engine = "CYCLES"
    scene.cycles.device, scene.cycles.samples, scene.cycles.use_denoising = "CPU", samples, False
    scene.render.image_settings.file_format, scene.render.image_settings.color_depth = "PNG", "8"
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(path)
    width, height = image.size
    pixels = np.empty(width * height * 4, np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    return np.round(pixels.reshape(height, width, 4)[:, :, :3] * 255.0).astype(np.uint8)


def main(argv):
    parser = argparse.ArgumentParser(prog="materials_picture.py")
    parser.add_argument("out")
    parser.add_argument("--frame", type=int, default=12)
    parser.add_argument("--size", type=int, nargs=2, default=(480, 360))
    parser.add_argument("--samples", type=int, default=128)
    parser.add_argument("--resolution", type=int, default=256)
    args = parser.parse_args(argv)
    import pool_scene

    scene = pool_scene.build(120)
    work = tempfile.mkdtemp(prefix="cv-materials-")
    bake_dir = os.path.join(work, "bake")
    bake(bpy.context, BakeSettings(frames=(args.frame,), out_dir=bake_dir, resolution=args.resolution,
                                   backend="cpu", previews=False, ior=1.333), log=lambda line: None)
    report = link_bakes(scene, bake_dir)
    scene.frame_set(args.frame)
    scene.render.resolution_x, scene.render.resolution_y = args.size
    scene.render.resolution_percentage = 100
    linked = cycles_render(scene, os.path.join(work, "linked.png"), args.samples)
    unlink_bakes(scene)
    plain = cycles_render(scene, os.path.join(work, "plain.png"), args.samples)
    gap = np.full((args.size[1], 4, 3), 128, np.uint8)
    write_png(args.out, np.concatenate([linked, gap, plain], axis=1))
    print(f"materials_picture: wrote {args.out} (frame {args.frame}, Cycles {args.samples} samples, "
          f"linked ×{report.strength:.4g} | plain, {args.size[0]}×{args.size[1]} each)")


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
