"""The projector map for receivers without UVs: the map's projection (numpy), its fit to the region
the refracted light reaches, the bake that writes it (flat water: the analytic irradiance on its
plane), and ``link`` that projects it in the receiver's material."""

import json
import math

import numpy as np
import pytest

from addon.core.light.lights import SUN, Light
from addon.core.receivers.projector import PROJECTOR, projector_receiver
from addon.core.scene_data import OccluderMesh, WaterMesh
from addon.core.water.water_space import WaterSpace
from conftest import REPO_ROOT, run_blender


def test_projection_maps_the_receivers_into_the_map_along_the_light():
    """Points of the projected receivers land inside [0, 1]²; two points on one refracted ray map to
    the same (u, v); the world rows give the same (u, v) as water space for a rotated, moved water."""
    rng = np.random.default_rng(4)
    cube = OccluderMesh("Rock", rng.uniform([-0.5, -0.2, -1.0], [0.3, 0.4, -0.6], (50, 3)), np.zeros((0, 3), int))
    d = np.array([-0.3, 0.1, -0.95])
    d /= np.linalg.norm(d)
    plane, projection = projector_receiver([cube], d)
    uv = projection.uv(cube.vertices)
    assert plane.name == PROJECTOR and not plane.casts_shadows
    assert np.all((uv > 0.0) & (uv < 1.0))
    start = np.array([[0.1, 0.1, -0.7]])
    assert np.allclose(projection.uv(start), projection.uv(start + 0.2 * d))
    angle = 0.3
    rotation = np.array([[np.cos(angle), np.sin(angle), 0.0], [-np.sin(angle), np.cos(angle), 0.0], [0, 0, 1]])
    space = WaterSpace(np.array([100.0, -50.0, 3.0]), rotation)
    world = space.origin + start @ rotation  # local = R (world − origin)
    rows = projection.world_rows(space)
    assert np.allclose(rows @ np.append(world[0], 1.0), projection.uv(start)[0])


def sea(n=41, half=2.0, amplitude=0.0):
    """A water grid 2·half on a side at z = 0, heights amplitude·sin·cos waves, with its analytic
    unit normals (the height field's gradient), and an OccluderMesh sea floor 40 m wide at z = −2."""
    t = np.linspace(-half, half, n)
    x, y = (a.ravel() for a in np.meshgrid(t, t))
    k = 2 * np.pi / 1.3
    z = amplitude * np.sin(k * x) * np.cos(0.7 * k * y)
    dzdx = amplitude * k * np.cos(k * x) * np.cos(0.7 * k * y)
    dzdy = -amplitude * 0.7 * k * np.sin(k * x) * np.sin(0.7 * k * y)
    normals = np.column_stack([-dzdx, -dzdy, np.ones_like(x)])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    triangles = np.concatenate([np.stack([a, a + 1, a + n + 1], 1), np.stack([a, a + n + 1, a + n], 1)])
    water = WaterMesh("Water", np.column_stack([x, y, z]), triangles, normals)
    floor = OccluderMesh("SeaFloor", np.array([[-20.0, -20, -2], [20, -20, -2], [20, 20, -2], [-20, 20, -2]]),
                         np.array([[0, 1, 2], [0, 2, 3]]))
    return water, floor


def sun_light(theta):
    """A 1 W/m² sun ``theta`` from vertical, shining toward −x (water space)."""
    return Light(SUN, np.ones(3), 1.0, direction=np.array([-np.sin(theta), 0.0, -np.cos(theta)]))


def snell_hits(points, normals, theta, ior, depth):
    """Where rays of the sun of ``sun_light(theta)`` refracted at ``points`` with ``normals`` cross
    z = depth: Snell's law in the plane of incidence, written here from the angles."""
    to_light = np.array([np.sin(theta), 0.0, np.cos(theta)])
    cos_i = normals @ to_light
    sin_t = np.sqrt(np.maximum(1.0 - cos_i**2, 0.0)) / ior
    tangent = to_light - cos_i[:, None] * normals  # in the plane of incidence, toward the light
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-300)
    d = -np.sqrt(1.0 - sin_t**2)[:, None] * normals - sin_t[:, None] * tangent
    return points[:, :2] + ((depth - points[:, 2]) / d[:, 2])[:, None] * d[:, :2]


@pytest.mark.parametrize("amplitude", [0.0, 0.04])
def test_projector_map_is_fitted_to_the_refracted_light(amplitude):
    """A sea floor 40 m wide under a 4 m water tile: the map covers every point where light refracted
    at the water (at vertices and at triangle interiors, interpolated normals) reaches the floor's
    plane, and that lit region fills most of it (≥ 85% of its area for flat water, where it is
    the water's square shifted by 2 m · tan θₜ; ≥ 75% on waves). Unfitted it would be 1%."""
    theta, ior = math.radians(30.0), 1.333
    water, floor = sea(amplitude=amplitude)
    light = sun_light(theta)
    unfitted = projector_receiver([floor], light.direction)[1]
    plane, projection = projector_receiver([floor], light.direction, water=water, light=light, ior=ior)
    assert projection.depth == pytest.approx(-2.0)
    # Light through points inside the water's triangles (barycentric samples, normals interpolated).
    rng = np.random.default_rng(7)
    bary = rng.dirichlet(np.ones(3), size=(len(water.triangles), 4))
    corners = water.vertices[water.triangles]
    points = np.einsum("tsc,tcj->tsj", bary, corners).reshape(-1, 3)
    normals = np.einsum("tsc,tcj->tsj", bary, water.normals[water.triangles]).reshape(-1, 3)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    hits = np.concatenate([snell_hits(points, normals, theta, ior, -2.0),
                           snell_hits(water.vertices, water.normals, theta, ior, -2.0)])
    uv = projection.uv(np.column_stack([hits, np.full(len(hits), -2.0)]))
    assert np.all((uv > 0.0) & (uv < 1.0))
    lit_box = np.prod(hits.max(axis=0) - hits.min(axis=0))
    map_area = np.prod(projection.size)
    if amplitude == 0.0:
        shift = 2.0 * math.tan(math.asin(math.sin(theta) / ior))
        assert hits.min(axis=0) == pytest.approx([-2.0 - shift, -2.0], abs=1e-9)
        assert 16.0 / map_area >= 0.85
    assert lit_box / map_area >= 0.75
    assert lit_box / np.prod(unfitted.size) < 0.02
    assert np.allclose(plane.positions[:, :, 2], -2.0)


def test_projector_map_keeps_the_receivers_extent_when_the_light_covers_them():
    """A rock under the middle of a wide water sheet: the fit changes nothing (the rock's sheared
    extent lies inside the lit region)."""
    water, _ = sea(half=5.0)
    rock = OccluderMesh("Rock", np.array([[0.2, 0.1, -1.0], [0.6, 0.3, -0.6], [0.4, 0.5, -0.8]]),
                        np.array([[0, 1, 2]]))
    light = sun_light(math.radians(20.0))
    _, plain = projector_receiver([rock], light.direction)
    _, fitted = projector_receiver([rock], light.direction, water=water, light=light, ior=1.333)
    assert np.allclose(plain.origin, fitted.origin) and np.allclose(plain.size, fitted.size)


@pytest.mark.blender
def test_projector_bake_of_a_sea_floor_spends_its_texels_on_the_light(tmp_path):
    """Through the CLI: flat water 4 m wide over a 40 m sea floor without UVs, ``bake --projector``:
    at least 80% of the map's texels are lit (each holds S·cos θᵢ·T, closed-form Fresnel, within
    0.5%), and the map's plane receives exactly the flux through the water (S·cos θᵢ·T·16 m²,
    within 1%). Unfitted, 1% of its texels would be lit."""
    from test_bake_cli import read_exr
    from test_optics import fresnel_angles

    blend = tmp_path / "sea.blend"
    build = ("import bpy, math\n"
             "bpy.ops.wm.read_factory_settings(use_empty=True)\n"
             "bpy.ops.mesh.primitive_grid_add(x_subdivisions=20, y_subdivisions=20, size=4.0)\n"
             "bpy.context.active_object.name = 'Water'\n"
             "bpy.ops.mesh.primitive_plane_add(size=40.0, location=(0, 0, -2.0))\n"
             "floor = bpy.context.active_object\n"
             "floor.name = 'SeaFloor'\n"
             "floor.data.uv_layers.remove(floor.data.uv_layers[0])\n"
             "sun = bpy.data.objects.new('Sun', bpy.data.lights.new('Sun', 'SUN'))\n"
             "sun.data.energy = 2.0\n"
             "sun.rotation_euler = (0.0, math.radians(30.0), 0.0)\n"
             "bpy.context.scene.collection.objects.link(sun)\n"
             f"bpy.ops.wm.save_as_mainfile(filepath={str(blend)!r})\n")
    built = run_blender("-b", "--python-expr", build)
    assert built.returncode == 0, built.stdout + built.stderr
    out = tmp_path / "bake"
    result = run_blender("--command", "caustic_volumes", "bake", blend, "--frames", "1", "--out", out,
                         "--resolution", "64", "--backend", "cpu", "--projector", "--no-previews")
    assert result.returncode == 0, result.stdout + result.stderr
    image = read_exr(out / PROJECTOR / "0001.exr")[:, :, 0]
    t, _ = fresnel_angles(math.radians(30.0), 1.333)
    expected = 2.0 * math.cos(math.radians(30.0)) * t
    lit = image > 0.5 * expected
    assert lit.mean() >= 0.8
    interior = image[2:-2, 2:-2]
    assert np.allclose(interior[interior > 0.99 * expected], expected, rtol=5e-3)
    rows = np.array(json.loads((out / "bake.json").read_text())["frames"][0]["projector"]["world_to_map"])
    texel_area = (1.0 / rows[0, 0]) * (1.0 / rows[1, 1]) / image.size  # the water is unrotated at the origin
    assert image.sum() * texel_area == pytest.approx(expected * 16.0, rel=1e-2)


@pytest.mark.blender
def test_projector_bake_and_link(tmp_path):
    """A cube without UVs under flat water: without --projector it is skipped with a warning; with it the
    map _projector/0001.exr holds S·cos θᵢ·T on its plane (analytic) wherever the cube's outline lies,
    bake.json says which receivers it lights and how to project it, and link gives the cube's material
    the projection nodes with those rows."""
    from test_bake_cli import SUN_COLOUR, SUN_STRENGTH, SUN_TILT, read_exr
    from test_optics import fresnel_angles

    scenes = tmp_path / "scenes"
    assert run_blender("-b", "--python", REPO_ROOT / "tests/scenes/build_scenes.py", "--", scenes).returncode == 0
    blend = scenes / "projector_box.blend"
    plain = run_blender("--command", "caustic_volumes", "bake", blend, "--frames", "1", "--out", tmp_path / "plain",
                        "--resolution", "16", "--backend", "cpu")
    warning = "Rock: not a receiver, it has no UV map to bake into (--projector lights it); it casts shadows"
    assert plain.returncode == 0 and warning in plain.stdout
    out = tmp_path / "projected"
    result = run_blender("--command", "caustic_volumes", "bake", blend, "--frames", "1", "--out", out,
                         "--resolution", "32", "--backend", "cpu", "--projector", "--no-shadows")
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads((out / "bake.json").read_text())
    assert report["projected"] == ["Rock"]
    projector = report["frames"][0]["projector"]
    assert projector["receivers"] == ["Rock"] and projector["folder"] == PROJECTOR
    assert projector["depth"] == pytest.approx(-0.7, abs=1e-6)
    t, _ = fresnel_angles(SUN_TILT, 1.333)
    expected = SUN_STRENGTH * math.cos(SUN_TILT) * t * np.array(SUN_COLOUR)
    image = read_exr(out / PROJECTOR / "0001.exr")
    assert np.allclose(image, expected, rtol=1e-6)  # flat water: uniform over the whole map
    linked = tmp_path / "linked.blend"
    link = run_blender("--command", "caustic_volumes", "link", blend, "--bake", out, "--save-as", linked)
    assert link.returncode == 0, link.stdout + link.stderr
    check = ("import bpy, json, sys\n"
             "m = bpy.data.objects['Rock'].active_material\n"
             "dots = [n for n in m.node_tree.nodes if n.get('caustic_volumes')"
             " and n.bl_idname == 'ShaderNodeVectorMath' and n.operation == 'DOT_PRODUCT']\n"
             "print('ROWS', json.dumps(sorted([list(n.inputs[1].default_value) for n in dots])))\n")
    shown = run_blender("-b", linked, "--python-expr", check)
    rows = json.loads(shown.stdout.split("ROWS ", 1)[1].splitlines()[0])
    wanted = sorted([row[:3] for row in projector["world_to_map"]]
                    + [[-c for c in projector["direction_world"]]])
    assert np.allclose(rows, wanted, atol=1e-6)
