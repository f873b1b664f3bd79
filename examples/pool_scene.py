"""Build the demo pool scene (like the paper's Figure 1) and save it as a .blend.

    blender -b --python examples/pool_scene.py -- --out out/demo/pool.blend [--grid 120]

``add_pool(scene)`` adds the same pool to an open file (the *Add Example Pool* button).

A 4 m × 4 m pool, 1.5 m deep: floor and four walls (UV-mapped receivers), a
sphere and a box under the water, an animated wavy water surface (an Ocean
modifier whose time is driven by the frame, so the waves change every frame), a sun 30° from vertical, and a
diving board above the water that will cast shadows.
"""

import argparse
import math
import os
import sys

import bpy
import numpy as np

POOL_HALF = 2.0  # m
POOL_DEPTH = 1.5  # m
WALL_TOP = 0.3  # m above the water
WIND = 4.0  # m/s, the ocean spectrum's wind speed
WAVE_SCALE = 0.1  # the Ocean modifier's amplitude factor


def grid_mesh(name, half, n):
    """An n×n vertex grid, 2·half on a side, at z = 0 with a UV map (smooth shaded)."""
    t = np.linspace(-half, half, n)
    x, y = np.meshgrid(t, t)
    verts = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    quads = np.stack([a, a + 1, a + n + 1, a + n], axis=1)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    mesh.loops.add(quads.size)
    mesh.loops.foreach_set("vertex_index", quads.astype(np.int32).ravel())
    mesh.polygons.add(len(quads))
    mesh.polygons.foreach_set("loop_start", np.arange(0, quads.size, 4, dtype=np.int32))
    mesh.polygons.foreach_set("use_smooth", np.ones(len(quads), dtype=bool))
    uv = mesh.uv_layers.new(name="UVMap")
    uv.uv.foreach_set("vector", ((verts[quads.ravel(), :2] + half) / (2 * half)).astype(np.float32).ravel())
    mesh.update()
    return mesh


def add_object(name, mesh, location=(0, 0, 0), rotation=(0, 0, 0), role=None, collection=None):
    obj = bpy.data.objects.new(name, mesh)
    obj.location = location
    obj.rotation_euler = rotation
    (collection or bpy.context.scene.collection).objects.link(obj)
    if role and hasattr(obj, "caustic_volumes"):
        obj.caustic_volumes.role = role
    return obj


def add_primitive(op, name, role=None, **kwargs):
    op(**kwargs)
    obj = bpy.context.active_object
    obj.name = name
    obj.data.name = name
    if role and hasattr(obj, "caustic_volumes"):
        obj.caustic_volumes.role = role
    return obj


def water_material():
    """Clear water: a Principled BSDF, fully transmissive, IOR 1.333 (Auto-detect reads it), drawn
    see-through in Material Preview and Solid shading."""
    material = bpy.data.materials.new("Pool Water")
    material.diffuse_color = (0.55, 0.8, 1.0, 0.25)  # Solid shading: the viewport colour, mostly transparent
    if hasattr(material, "surface_render_method"):
        material.surface_render_method = "BLENDED"
    if bpy.app.version < (5, 0, 0):  # Blender 5 materials always use nodes
        material.use_nodes = True
    bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    for name, value in (("Base Color", (0.8, 0.95, 1.0, 1.0)), ("Roughness", 0.0), ("IOR", 1.333),
                        ("Transmission Weight", 1.0), ("Transmission", 1.0)):
        if name in bsdf.inputs:
            bsdf.inputs[name].default_value = value
    return material


def add_pool(scene, grid=120, collection_name="Example Pool"):
    """Add the demo pool to ``scene`` (its current file kept as it is) in a new collection, with
    every object's Caustic Role set; returns the objects by role name ('Water', 'Sun', 'Camera', …).
    The scene's camera is set only when it has none."""
    collection = bpy.data.collections.new(collection_name)
    scene.collection.children.link(collection)
    view_layer = bpy.context.view_layer
    active = view_layer.active_layer_collection
    view_layer.active_layer_collection = next(c for c in view_layer.layer_collection.children
                                              if c.collection == collection)
    try:
        objects = _add_pool_objects(scene, grid, collection)
    finally:
        view_layer.active_layer_collection = active
    return objects


def _add_pool_objects(scene, grid, collection):
    objects = {}
    water = add_object("Water", grid_mesh("Water", POOL_HALF, grid), role="WATER", collection=collection)
    water.data.materials.append(water_material())
    ocean = water.modifiers.new("Ocean", "OCEAN")  # displaces the grid; waves change every frame
    ocean.geometry_mode = "DISPLACE"
    ocean.spatial_size = int(2 * POOL_HALF)
    ocean.resolution = 10
    ocean.wind_velocity = WIND
    ocean.wave_scale = WAVE_SCALE
    ocean.choppiness = 0.0
    ocean.random_seed = 7
    # Seconds of wave motion at 24 fps, by a driver (a simple expression: no Python needed).
    ocean.driver_add("time").driver.expression = "(frame - 1) / 24"
    objects["Water"] = water

    objects["PoolFloor"] = add_primitive(bpy.ops.mesh.primitive_plane_add, "PoolFloor", "RECEIVER",
                                         size=2 * POOL_HALF, location=(0, 0, -POOL_DEPTH))
    wall_height = POOL_DEPTH + WALL_TOP
    centre_z = -POOL_DEPTH + wall_height / 2
    for name, location, rotation in (
        ("WallNorth", (0, POOL_HALF, centre_z), (math.pi / 2, 0, 0)),
        ("WallSouth", (0, -POOL_HALF, centre_z), (math.pi / 2, 0, math.pi)),
        ("WallEast", (POOL_HALF, 0, centre_z), (math.pi / 2, 0, -math.pi / 2)),
        ("WallWest", (-POOL_HALF, 0, centre_z), (math.pi / 2, 0, math.pi / 2)),
    ):
        wall = add_primitive(bpy.ops.mesh.primitive_plane_add, name, "RECEIVER",
                             size=1.0, location=location, rotation=rotation)
        wall.scale = (2 * POOL_HALF, wall_height, 1.0)  # normals point into the pool
        objects[name] = wall
    objects["Sphere"] = add_primitive(bpy.ops.mesh.primitive_uv_sphere_add, "Sphere", "RECEIVER",
                                      radius=0.4, location=(-0.6, 0.4, -1.0), segments=48, ring_count=24)
    bpy.ops.object.shade_smooth()
    objects["Box"] = add_primitive(bpy.ops.mesh.primitive_cube_add, "Box", "RECEIVER",
                                   size=0.6, location=(0.8, -0.6, -1.2), rotation=(0, 0, 0.5))
    board = add_primitive(bpy.ops.mesh.primitive_cube_add, "DivingBoard", "OCCLUDER",
                          size=1.0, location=(-1.2, -1.2, 0.9))
    board.scale = (1.6, 0.5, 0.06)
    objects["DivingBoard"] = board

    sun_data = bpy.data.lights.new("Sun", "SUN")
    sun_data.energy = 3.0  # W/m²
    sun = add_object("Sun", sun_data, rotation=(math.radians(30), 0.0, math.radians(20)), collection=collection)
    objects["Sun"] = sun

    camera = add_object("Camera", bpy.data.cameras.new("Camera"), location=(0.0, -3.6, 3.4),
                        rotation=(math.radians(40), 0.0, 0.0), collection=collection)
    camera.data.lens = 20.0  # mm: wide enough to see the floor, three walls, the sphere and the box
    objects["Camera"] = camera
    if scene.camera is None:
        scene.camera = camera
    return objects


def build(grid=120):
    """A new empty file holding only the demo pool (frames 1–48); returns its scene."""
    # read_homefile, not read_factory_settings: that would disable the extension and its Caustic Roles.
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 48
    add_pool(scene, grid)
    return scene


def main(argv):
    parser = argparse.ArgumentParser(prog="pool_scene.py")
    parser.add_argument("--out", required=True, help="where to save the .blend")
    parser.add_argument("--grid", type=int, default=120, help="water vertices per side")
    args = parser.parse_args(argv)
    build(args.grid)
    out = os.path.abspath(args.out)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=out)
    print(f"pool_scene: saved {out}")


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
