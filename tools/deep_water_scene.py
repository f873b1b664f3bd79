"""A deep-water scene for light shafts (docs/medium.md, README): open sea 6 m deep.

    blender -b --python tools/deep_water_scene.py -- OUT.blend [GRID]

A 16 m × 16 m water surface (GRID vertices a side, default 100) displaced by an Ocean modifier
(wind 6 m/s), a sand floor 6 m down (UV-mapped receiver), two rocks on it (receivers), a sun 25°
from vertical, and the camera "Diver" 3.5 m under the surface near the south edge, looking north and a little up.
The water's material carries the medium (a Principled Volume: absorption and scattering), so
``render --pass shaded`` shows the shafts without extra options.
"""

import math
import os
import sys

import bpy

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples"))
import pool_scene

HALF, DEPTH = 8.0, 6.0  # m


def build(grid):
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    water = pool_scene.add_object("Water", pool_scene.grid_mesh("Water", HALF, grid), role="WATER")
    material = pool_scene.water_material()
    volume = material.node_tree.nodes.new("ShaderNodeVolumePrincipled")
    volume.inputs["Color"].default_value = (0.2, 0.8, 0.9, 1.0)  # scattering albedo
    volume.inputs["Density"].default_value = 0.12  # 1/m
    volume.inputs["Anisotropy"].default_value = 0.6
    volume.inputs["Absorption Color"].default_value = (0.35, 0.05, 0.02, 1.0)
    output = next(n for n in material.node_tree.nodes if n.type == "OUTPUT_MATERIAL")
    material.node_tree.links.new(volume.outputs["Volume"], output.inputs["Volume"])
    water.data.materials.append(material)
    ocean = water.modifiers.new("Ocean", "OCEAN")
    ocean.geometry_mode = "DISPLACE"
    ocean.spatial_size = int(2 * HALF)
    ocean.resolution = 10
    ocean.wind_velocity = 6.0
    ocean.wave_scale = 0.4
    ocean.choppiness = 0.0
    ocean.random_seed = 3
    pool_scene.add_primitive(bpy.ops.mesh.primitive_plane_add, "SeaFloor", "RECEIVER", size=2 * HALF,
                             location=(0, 0, -DEPTH))
    for name, location, size in (("Rock", (-1.5, 4.0, -DEPTH + 0.6), 1.6), ("Stone", (2.0, 7.0, -DEPTH + 0.4), 1.0)):
        pool_scene.add_primitive(bpy.ops.mesh.primitive_ico_sphere_add, name, "RECEIVER", radius=size / 2,
                                 location=location, subdivisions=3)
        bpy.ops.object.shade_smooth()
    sun = bpy.data.lights.new("Sun", "SUN")
    sun.energy = 3.0  # W/m²
    pool_scene.add_object("Sun", sun, rotation=(math.radians(25), 0.0, math.radians(160)))
    camera = pool_scene.add_object("Diver", bpy.data.cameras.new("Diver"), location=(0.0, -6.5, -3.5),
                                   rotation=(math.radians(100), 0.0, 0.0))
    camera.data.lens = 20.0
    scene.camera = camera
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 480, 270, 100
    return scene


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    build(int(args[1]) if len(args) > 1 else 100)
    bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(args[0]))
