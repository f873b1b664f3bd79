"""The demo pool's live preview with light shafts (docs/medium_preview.png), by the snapshot path:

    .venv/bin/blender -b POOL.blend --python tools/medium_preview_snapshot.py -- OUT.png [DENSITY]

POOL.blend from ``tools/medium_shafts_scene.py`` (its camera "Under" 0.6 m under the water) or
``tools/deep_water_scene.py`` (its camera "Diver", its water's own volume). A water material without
a volume gets a Principled Volume (colour (0.7, 0.95, 1), density DENSITY, default 0.25 /m:
σ_s = ρ·colour, σ_a = ρ·(1 − colour)), which the preview reads as the commands do; then
``caustics.preview_snapshot`` from "Under" (else the scene's camera; Light Shafts on, strength 1)
and x/(1+x) of the radiance over 0.4 W·m⁻²·sr⁻¹, sRGB.
"""

import os
import sys
import tempfile

import bpy
import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from addon.commands.bake import preview_rgb8  # noqa: E402
from addon.core.io.image_io import write_png  # noqa: E402

args = sys.argv[sys.argv.index("--") + 1:]
out, density = args[0], float(args[1]) if len(args) > 1 else 0.25
scene = bpy.context.scene
material = bpy.data.objects["Water"].active_material
tree = material.node_tree
output = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output)
if not output.inputs["Volume"].is_linked:
    volume = tree.nodes.new("ShaderNodeVolumePrincipled")
    volume.inputs["Color"].default_value = (0.7, 0.95, 1.0, 1.0)
    volume.inputs["Density"].default_value = density
    volume.inputs["Anisotropy"].default_value = 0.6
    tree.links.new(volume.outputs[0], output.inputs["Volume"])
scene.camera = bpy.data.objects.get("Under") or scene.camera
scene.caustic_volumes.ambient = 0.3
width, height = scene.render.resolution_x, scene.render.resolution_y
exr = os.path.join(tempfile.mkdtemp(), "snapshot.exr")
assert bpy.ops.caustics.preview_snapshot(filepath=exr, width=width, height=height) == {"FINISHED"}
image = bpy.data.images.load(exr)
pixels = np.empty(width * height * 4, np.float32)
image.pixels.foreach_get(pixels)
write_png(out, preview_rgb8(pixels.reshape(height, width, 4)[:, :, :3], 0.4))
print(f"medium_preview_snapshot: wrote {out} ({width}×{height})")
