"""The README's shadows picture: the demo pool rendered with its shadows and without, side by side.

    .venv/bin/blender -b --python tools/shadows_picture.py -- docs/shadows.png [--frame 12] [--size 640 480]

Builds the demo pool (120² water: the diving board above the water, a sphere and a box under it),
adds a camera above its north-east corner looking down at the floor (the sphere's and the box's
shadows fall on their north-west sides: the sun stands south-east), renders it with ``render
--pass shaded`` (K_a = 0.5 W/m², the GPU screen passes) once with shadows (the board's, through the
light's visibility at the water; the sphere's and the box's, through each beam corner's refracted
reach) and once with ``shadows`` off, and writes them side by side as an 8-bit PNG: x/(1+x) of the
radiance over the flat-water floor's, sRGB (flat water is mid-grey). Prints the shadow passes of the shadowed frame.
"""

import argparse
import math
import os
import sys
import tempfile

import bpy
import numpy as np
from mathutils import Vector

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [REPO, os.path.join(REPO, "examples")]

from addon.blender.settings import RenderSettings  # noqa: E402
from addon.commands.bake import preview_rgb8  # noqa: E402
from addon.commands.render import render  # noqa: E402
from addon.core.io.image_io import write_png  # noqa: E402


def main(argv):
    parser = argparse.ArgumentParser(prog="shadows_picture.py")
    parser.add_argument("out")
    parser.add_argument("--frame", type=int, default=12)
    parser.add_argument("--size", type=int, nargs=2, default=(640, 480))
    args = parser.parse_args(argv)
    import pool_scene

    scene = pool_scene.build(120)
    eye, target = Vector((1.2, 2.9, 3.3)), Vector((-0.5, -0.2, -1.5))
    camera = bpy.data.objects.new("ShadowCamera", bpy.data.cameras.new("ShadowCamera"))
    camera.location = eye
    camera.rotation_euler = (target - eye).to_track_quat("-Z", "Y").to_euler()
    camera.data.lens = 22.0
    scene.collection.objects.link(camera)
    images = []
    for shadows in (True, False):
        settings = RenderSettings(camera=camera.name, frame=args.frame, out=os.path.join(tempfile.mkdtemp(),
                                  "view.exr"), width=args.size[0], height=args.size[1], render_pass="shaded",
                                  ambient=0.5, ior=1.333, shadows=shadows)
        images.append(render(bpy.context, settings, log=print if shadows else (lambda line: None)).image)
    # Flat water under the demo sun (3 W/m², 30°): about 2.5 W/m² on the floor, albedo 0.8.
    reference = 0.8 * (0.5 + 3.0 * math.cos(math.radians(30)) * 0.98) / math.pi
    gap = np.ones((args.size[1], 4, 3)) * reference  # a mid-grey seam between the two
    write_png(args.out, preview_rgb8(np.concatenate([images[0], gap, images[1]], axis=1), reference))
    print(f"shadows_picture: wrote {args.out} (frame {args.frame}, with shadows | without, "
          f"{args.size[0]}×{args.size[1]} each)")


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
