"""Tone-map an EXR written by ``render --pass shaded`` (or a bake) into an 8-bit PNG to look at.

    blender -b --python tools/exr_to_png.py -- IN.exr OUT.png [--reference R]

x/(1+x) of each value over ``R``, then sRGB (``preview_rgb8``, the bake's own previews), so a
value equal to R is mid-grey. Without ``--reference`` R is the radiance of the demo pool's floor
under flat water in a shaded render with K_a = 0.5 W/m²: albedo 0.8 × (0.5 + 3 W/m² · cos 30° ·
T) / π, T = 0.98 the water's transmittance there. Blender reads the EXR (its loader: bottom row
first, as render and preview_rgb8 store them), so this runs in any Blender with the extension's source tree next to it.
"""

import argparse
import math
import os
import sys

import bpy
import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from addon.commands.bake import preview_rgb8  # noqa: E402
from addon.core.io.image_io import write_png  # noqa: E402

DEMO_FLOOR_RADIANCE = 0.8 * (0.5 + 3.0 * math.cos(math.radians(30)) * 0.98) / math.pi  # W·m⁻²·sr⁻¹


def read_exr(path):
    """Pixels (H, W, 3) in the EXR's row order, through Blender's loader; the image is removed after."""
    image = bpy.data.images.load(os.path.abspath(path))
    try:
        width, height = image.size
        pixels = np.empty(width * height * 4, np.float32)
        image.pixels.foreach_get(pixels)
    finally:
        bpy.data.images.remove(image)
    return pixels.reshape(height, width, 4)[:, :, :3].astype(np.float64)


def main(argv):
    parser = argparse.ArgumentParser(prog="exr_to_png.py")
    parser.add_argument("exr")
    parser.add_argument("png")
    parser.add_argument("--reference", type=float, default=DEMO_FLOOR_RADIANCE,
                        help="the value drawn mid-grey (default: the demo floor's flat-water radiance)")
    args = parser.parse_args(argv)
    image = read_exr(args.exr)
    write_png(args.png, preview_rgb8(image, args.reference))
    print(f"exr_to_png: wrote {os.path.abspath(args.png)} ({image.shape[1]}×{image.shape[0]}, "
          f"mid-grey = {args.reference:.3g}, brightest = {image.max() / args.reference:.2f}× that)")


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
