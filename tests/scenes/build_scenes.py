"""Build small test scenes inside Blender and save each as a .blend.

    blender -b --python tests/scenes/build_scenes.py -- OUT_DIR

Writes OUT_DIR/<name>.blend for every builder in ``SCENES``. The flat scene has
an analytic answer (PHYSICS.md): under flat water a horizontal floor receives
S·cos θᵢ·T(θᵢ) and a wall facing the refracted light H·|d_x|/|d_z|.
"""

import math
import os
import sys

import bpy

SUN_STRENGTH = 2.0  # W/m²
SUN_TILT = math.radians(30.0)  # from vertical, about world +Y: light travels toward −x
SUN_COLOUR = (1.0, 0.9, 0.8)
FLOOR_Z = -1.0
WALL_X = -1.5


def _reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def _plane(name, size, location=(0, 0, 0), rotation=(0, 0, 0), subdivisions=0):
    if subdivisions:
        bpy.ops.mesh.primitive_grid_add(x_subdivisions=subdivisions, y_subdivisions=subdivisions,
                                        size=size, location=location, rotation=rotation)
    else:
        bpy.ops.mesh.primitive_plane_add(size=size, location=location, rotation=rotation)
    obj = bpy.context.active_object
    obj.name = obj.data.name = name
    return obj


def _sun(name="Sun"):
    data = bpy.data.lights.new(name, "SUN")
    data.energy = SUN_STRENGTH
    data.color = SUN_COLOUR
    obj = bpy.data.objects.new(name, data)
    obj.rotation_euler = (0.0, SUN_TILT, 0.0)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def flat():
    """Flat water 4 m × 4 m at z = 0, floor at z = −1, a wall at x = −1.5 facing +x (the light)."""
    _reset()
    _plane("Water", 4.0, subdivisions=20)
    _plane("Floor", 2.0, location=(0, 0, FLOOR_Z))
    wall = _plane("Wall", 1.0, location=(WALL_X, 0, -0.5), rotation=(math.pi / 2, 0, math.pi / 2))
    wall.scale = (1.0, 0.8, 1.0)  # 1 m wide (y), 0.8 m tall (z: −0.9 … −0.1)
    _sun()


def no_water():
    flat()
    bpy.data.objects["Water"].name = "Pond"


def two_waters():
    flat()
    _plane("Water.Second", 1.0, location=(0, 0, 0.2))


def no_light():
    flat()
    bpy.data.objects.remove(bpy.data.objects["Sun"])


def two_lights():
    flat()
    _sun("Sun.Second")


def water_empty():
    """The water named on the command line is an Empty."""
    flat()
    empty = bpy.data.objects.new("WaterEmpty", None)
    bpy.context.scene.collection.objects.link(empty)


def water_no_faces():
    flat()
    water = bpy.data.objects["Water"]
    mesh = bpy.data.meshes.new("Edges")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1), (1, 2)], [])
    water.data = mesh


def receiver_no_faces():
    flat()
    mesh = bpy.data.meshes.new("Points")
    mesh.from_pydata([(0, 0, -1), (1, 0, -1)], [], [])
    bpy.data.objects["Floor"].data = mesh


def receiver_no_uv():
    flat()
    floor = bpy.data.objects["Floor"].data
    while floor.uv_layers:
        floor.uv_layers.remove(floor.uv_layers[0])


def nan_water():
    flat()
    bpy.data.objects["Water"].data.vertices[5].co.z = float("nan")


def area_light():
    flat()
    bpy.data.objects["Sun"].data.type = "AREA"


def nan_at_frame_2():
    """Frame 1 is fine; at frame 2 the water's keyed height is NaN."""
    flat()
    water = bpy.data.objects["Water"]
    water.keyframe_insert("location", index=2, frame=1)
    water.location.z = float("nan")
    water.keyframe_insert("location", index=2, frame=2)


SCENES = {f.__name__: f for f in (flat, no_water, two_waters, no_light, two_lights, water_empty,
                                  water_no_faces, receiver_no_faces, receiver_no_uv, nan_water, area_light, nan_at_frame_2)}


def main(out_dir):
    os.makedirs(out_dir, exist_ok=True)
    for name, builder in SCENES.items():
        builder()
        bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out_dir, f"{name}.blend"))


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1])
