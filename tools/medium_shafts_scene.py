"""The demo pool with a camera under its water, for docs/medium_shafts.png (docs/medium.md):

    blender -b --python tools/medium_shafts_scene.py -- OUT.blend [GRID]

Builds examples/pool_scene.py's pool (GRID water vertices a side, default 80) and adds the camera
"Under", 0.6 m under the water near the south wall, looking north and a little up.
"""

import math
import os
import sys

import bpy

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples"))
import pool_scene

args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
out, grid = args[0], int(args[1]) if len(args) > 1 else 80
scene = pool_scene.build(grid)
camera = bpy.data.objects.new("Under", bpy.data.cameras.new("Under"))
camera.data.lens = 16.0
camera.location = (0.3, -1.9, -0.75)
camera.rotation_euler = (math.radians(96.0), 0.0, math.radians(-8.0))
scene.collection.objects.link(camera)
scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 480, 270, 100
bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(out))
