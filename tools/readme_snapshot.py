"""The README's picture: the demo pool's live preview, made by the snapshot path, as a PNG.

    .venv/bin/blender -b --python tools/readme_snapshot.py -- docs/preview_snapshot.png [--frame 12]

Builds the demo pool (120² water), sets K_a = 0.5 W/m² so the receivers' unlit parts show, runs
``caustics.preview_snapshot`` from the scene camera into an EXR (W·m⁻²·sr⁻¹), and writes it as an
8-bit PNG: x/(1+x) of the radiance over the flat-water floor's, sRGB (flat water is mid-grey).
"""

import argparse
import math
import os
import sys
import tempfile

import bpy
import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [REPO, os.path.join(REPO, "examples")]

from addon.commands.bake import preview_rgb8  # noqa: E402
from addon.core.io.image_io import write_png  # noqa: E402


def main(argv):
    parser = argparse.ArgumentParser(prog="readme_snapshot.py")
    parser.add_argument("out")
    parser.add_argument("--frame", type=int, default=12)
    parser.add_argument("--size", type=int, nargs=2, default=(640, 480))
    args = parser.parse_args(argv)
    import pool_scene

    scene = pool_scene.build(120)
    if not hasattr(scene, "caustic_volumes"):  # factory settings disable add-ons: enable the extension again
        import addon_utils

        addon_utils.enable("bl_ext.user_default.caustic_volumes", default_set=True)
    scene.frame_set(args.frame)
    scene.caustic_volumes.ambient = 0.5
    exr = os.path.join(tempfile.mkdtemp(), "snapshot.exr")
    result = bpy.ops.caustics.preview_snapshot(filepath=exr, width=args.size[0], height=args.size[1])
    assert result == {"FINISHED"}, result
    image = bpy.data.images.load(exr)
    pixels = np.empty(args.size[0] * args.size[1] * 4, np.float32)
    image.pixels.foreach_get(pixels)
    radiance = pixels.reshape(args.size[1], args.size[0], 4)[:, :, :3]
    # Flat water under the demo sun (3 W/m², 30°): about 2.5 W/m² on the floor, albedo 0.8.
    reference = 0.8 * (0.5 + 3.0 * math.cos(math.radians(30)) * 0.98) / math.pi
    write_png(args.out, preview_rgb8(radiance, reference))
    print(f"readme_snapshot: wrote {args.out} (frame {args.frame}, {args.size[0]}×{args.size[1]})")


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
