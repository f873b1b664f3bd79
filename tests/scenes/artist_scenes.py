"""Scenes built the way artists build them, saved as one .blend with several scenes.

Run as ``blender -b --python tests/scenes/artist_scenes.py -- OUT.blend``. Scenes:
- ``Layout`` (the file's active scene): a camera and a cube only — nothing to bake;
- ``Pool``: an orthographic camera "Under" 0.1 m under the water looking down at the floor (128²
  pixels over its 3 m), wave water named "Pool Surface" with a Glass BSDF (IOR 1.333, no 'water' in its name,
  no Caustic Roles anywhere), a 3 m floor 1 m down with UVs, a box 0.5 m above the water and a
  sphere 0.6 m under it without UVs (so both only cast shadows), a sun 25° from vertical at
  azimuth 30°: the geometry of tests/test_shadows.py, whose height field gives the water;
- ``Ocean``: a plane with an Ocean modifier and a transmissive Principled BSDF named "Sea", a
  floor with UVs, a sun.
"""

import math
import sys
from pathlib import Path

import bpy

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from reference.height_fields import WaveField, grid_mesh

FIELD = WaveField([0.012, 0.009, 0.006], [9.0, -4.0, 12.0], [3.0, 9.0, -6.0], [0.3, 1.1, 2.0])
EXTENT = (-1.6, 2.0, -1.6, 1.9)
WATER_GRID = 120
TILT, AZIMUTH = 25.0, 30.0
BOX = ((-0.3, -0.2, 0.5), (0.3, 0.3, 0.7))
SPHERE = ((0.2, -0.1, -0.6), 0.2)


def _link(scene, obj):
    scene.collection.objects.link(obj)
    return obj


def _mesh_object(scene, name, vertices, faces):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(map(float, v)) for v in vertices], [], [tuple(map(int, f)) for f in faces])
    mesh.update()
    return _link(scene, bpy.data.objects.new(name, mesh))


def _material(name, node_type, **inputs):
    material = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    tree = material.node_tree
    for node in list(tree.nodes):
        if node.type != "OUTPUT_MATERIAL":
            tree.nodes.remove(node)
    shader = tree.nodes.new(node_type)
    for key, value in inputs.items():
        shader.inputs[key].default_value = value
    output = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    tree.links.new(shader.outputs[0], output.inputs["Surface"])
    return material


def _floor(scene, name="Floor", size=3.0, z=-1.0):
    half = size / 2
    floor = _mesh_object(scene, name, [(-half, -half, z), (half, -half, z), (half, half, z), (-half, half, z)],
                         [(0, 1, 2, 3)])
    uv = floor.data.uv_layers.new(name="UVMap")
    for loop, (u, v) in zip(floor.data.loops, ((0, 0), (1, 0), (1, 1), (0, 1))):
        uv.data[loop.index].uv = (u, v)
    return floor


def _sun(scene, strength=1.0):
    light = bpy.data.lights.new("Sun", "SUN")
    light.energy = strength
    sun = _link(scene, bpy.data.objects.new("Sun", light))
    sun.rotation_euler = (0.0, math.radians(TILT), math.radians(AZIMUTH))
    return sun


def pool(scene):
    vertices, triangles = grid_mesh(FIELD, EXTENT, WATER_GRID)
    water = _mesh_object(scene, "Pool Surface", vertices, triangles)
    for polygon in water.data.polygons:
        polygon.use_smooth = True
    water.data.materials.append(_material("Pool Water", "ShaderNodeBsdfGlass", IOR=1.333))
    _floor(scene)
    (lx, ly, lz), (hx, hy, hz) = BOX
    corners = [(x, y, z) for x in (lx, hx) for y in (ly, hy) for z in (lz, hz)]
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    _mesh_object(scene, "Diving Board", corners, faces)
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=4, radius=SPHERE[1], location=SPHERE[0])
    ball = bpy.context.active_object
    ball.name = "Ball"
    while ball.data.uv_layers:
        ball.data.uv_layers.remove(ball.data.uv_layers[0])
    for collection in ball.users_collection:
        collection.objects.unlink(ball)
    _link(scene, ball)
    _sun(scene)
    camera = bpy.data.cameras.new("Under")  # just under the water, looking straight down at the floor
    camera.type, camera.ortho_scale, camera.clip_start, camera.clip_end = "ORTHO", 3.0, 0.01, 10.0
    scene.camera = _link(scene, bpy.data.objects.new("Under", camera))
    scene.camera.location = (0.0, 0.0, -0.1)
    scene.render.resolution_x = scene.render.resolution_y = 128
    scene.render.resolution_percentage = 100


def ocean(scene):
    bpy.ops.mesh.primitive_plane_add(size=4.0)
    sea = bpy.context.active_object
    sea.name = "Sea"
    for collection in sea.users_collection:
        collection.objects.unlink(sea)
    _link(scene, sea)
    modifier = sea.modifiers.new("Ocean", "OCEAN")
    modifier.geometry_mode = "DISPLACE"
    modifier.resolution = 6
    modifier.size = 0.5
    modifier.spatial_size = 4
    modifier.wave_scale = 0.2
    bpy.ops.object.select_all(action="DESELECT")
    sea.data.materials.append(_material("Sea Glass", "ShaderNodeBsdfPrincipled", **{"Transmission Weight": 1.0,
                                                                                      "IOR": 1.34}))
    _floor(scene, "Seabed", size=2.0, z=-1.5)
    _sun(scene, strength=3.0)


def main():
    out = sys.argv[sys.argv.index("--") + 1]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    layout = bpy.context.scene
    layout.name = "Layout"
    _link(layout, bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera")))
    for name, build in (("Pool", pool), ("Ocean", ocean)):
        scene = bpy.data.scenes.new(name)
        bpy.context.window.scene = scene
        build(scene)
    bpy.context.window.scene = layout
    bpy.ops.wm.save_as_mainfile(filepath=out)


main()
