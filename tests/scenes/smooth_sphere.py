"""A smooth-shaded UV sphere under flat water, saved as a .blend with its triangles for the test.

    blender -b --python tests/scenes/smooth_sphere.py -- OUT_DIR

Writes OUT_DIR/smooth_sphere.blend (flat water 4 m × 4 m at z = 0, a 64 × 32 UV sphere of
radius 0.5 m centred 1 m down, shade smooth, a sun of 2 W/m² 25° from vertical about +y) and
OUT_DIR/smooth_sphere.npz: the sphere's loop triangles as Blender evaluates them (world
positions, corner normals, UVs; (T, 3, ·) each), for an analytic reference built outside the
extension (tests/reference/smooth_receivers.py).
"""

import math
import os
import sys

import bpy
import numpy as np

SUN_STRENGTH = 2.0
SUN_TILT = math.radians(25.0)


def build(out):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=20, y_subdivisions=20, size=4.0)
    water = bpy.context.active_object
    water.name = water.data.name = "Water"
    bpy.ops.mesh.primitive_uv_sphere_add(segments=64, ring_count=32, radius=0.5, location=(0.1, -0.05, -1.0))
    sphere = bpy.context.active_object
    sphere.name = sphere.data.name = "Sphere"
    bpy.ops.object.shade_smooth()
    data = bpy.data.lights.new("Sun", "SUN")
    data.energy = SUN_STRENGTH
    sun = bpy.data.objects.new("Sun", data)
    sun.rotation_euler = (0.0, SUN_TILT, 0.0)
    bpy.context.scene.collection.objects.link(sun)
    bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "smooth_sphere.blend"))

    mesh = sphere.data
    mesh.calc_loop_triangles()
    count = len(mesh.loop_triangles)
    verts = np.empty(count * 3, np.int32)
    loops = np.empty(count * 3, np.int32)
    mesh.loop_triangles.foreach_get("vertices", verts)
    mesh.loop_triangles.foreach_get("loops", loops)
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    normals = np.empty(len(mesh.corner_normals) * 3)
    mesh.corner_normals.foreach_get("vector", normals)
    uv = np.empty(len(mesh.loops) * 2)
    mesh.uv_layers.active.uv.foreach_get("vector", uv)
    matrix = np.array(sphere.matrix_world)
    world = co.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]
    np.savez(os.path.join(out, "smooth_sphere.npz"), positions=world[verts].reshape(count, 3, 3),
             normals=normals.reshape(-1, 3)[loops].reshape(count, 3, 3),
             uv=uv.reshape(-1, 2)[loops].reshape(count, 3, 2),
             to_light=np.array([math.sin(SUN_TILT), 0.0, math.cos(SUN_TILT)]), strength=SUN_STRENGTH)


if __name__ == "__main__":
    build(sys.argv[sys.argv.index("--") + 1])
