"""Features through the user's entry points (the CLI subcommands and the operators), on a file
built the way artists build theirs (tests/scenes/artist_scenes.py: several scenes, water found
by its Glass material and named anything, no Caustic Roles, an Ocean modifier).

References: the photon tracer (tests/reference: its own refraction on the analytic height field,
its own ray–box and ray–sphere code), run with and without the occluders so that each test also
shows the shadow it checks is there; the analytic flat-water value; for settings, the bytes of a
bake made through another entry point.
"""

import filecmp
import json

import numpy as np
import pytest
from fuzz.contract import read_exr
from test_optics import fresnel_angles

from conftest import REPO_ROOT, run_blender
from helpers import IOR, rel_l1, sun_to_light
from reference.height_fields import WaveField
from reference.occluders import Box, Sphere
from reference.photon_tracer import Plane, trace

pytestmark = pytest.mark.blender

FIELD = WaveField([0.012, 0.009, 0.006], [9.0, -4.0, 12.0], [3.0, 9.0, -6.0], [0.3, 1.1, 2.0])  # artist_scenes'
EXTENT = (-1.6, 2.0, -1.6, 1.9)
TO_LIGHT = sun_to_light(25.0, 30.0)
FLOOR = Plane.horizontal(-1.0, -1.5, 1.5, -1.5, 1.5, 128, 128)  # the Pool's floor, its UVs (x, y) → bins
OCCLUDERS = [Box((-0.3, -0.2, 0.5), (0.3, 0.3, 0.7)), Sphere((0.2, -0.1, -0.6), 0.2)]
PHOTONS = 8_000_000  # noise ≈ 1.3% rel-L1 at 128² bins, 0.4% at 32²


@pytest.fixture(scope="module")
def artist_blend(tmp_path_factory):
    path = tmp_path_factory.mktemp("artist") / "artist.blend"
    built = run_blender("-b", "--python", REPO_ROOT / "tests/scenes/artist_scenes.py", "--", path)
    assert built.returncode == 0, built.stdout + built.stderr
    return path


@pytest.fixture(scope="module")
def photons():
    """(floor irradiance with the box and the ball, without them), W/m², 128² bins; the same seed
    launches the same photons, so their difference is the light the occluders take."""
    shadowed = trace(FIELD, EXTENT, TO_LIGHT, 1.0, IOR, [FLOOR], PHOTONS, seed=1, occluders=OCCLUDERS)
    free = trace(FIELD, EXTENT, TO_LIGHT, 1.0, IOR, [FLOOR], PHOTONS, seed=1)
    return shadowed.irradiance[0], free.irradiance[0]


def cli(*args):
    return run_blender("--command", "caustic_volumes", *map(str, args), timeout=900)


def coarse(image, factor=4):
    n = image.shape[0] // factor
    return image.reshape(n, factor, n, factor).mean(axis=(1, 3))


@pytest.fixture(scope="module")
def pool_bake(artist_blend, tmp_path_factory):
    out = tmp_path_factory.mktemp("pool_bake")
    result = cli("bake", artist_blend, "--scene", "Pool", "--frames", "1", "--out", out, "--resolution", "128",
                 "--backend", "cpu", "--explain")
    assert result.returncode == 0, result.stdout + result.stderr
    return out, result.stdout


def test_cli_bake_casts_the_shadows_above_and_under_the_water(pool_bake, photons):
    """`bake --scene Pool` with no role flags: the floor's mean within 1% of the photons with the
    box above and the ball under the water (and 5% away from the unshadowed light, so the shadows
    are really there), rel-L1 ≤ 1.5% at 32² bins; --explain names both shadow passes as run."""
    out, stdout = pool_bake
    shadowed, free = photons
    floor = read_exr(out / "Floor" / "0001.exr")[..., 0]
    assert free.mean() > 1.05 * shadowed.mean()
    assert abs(floor.mean() / shadowed.mean() - 1.0) < 0.01
    assert rel_l1(coarse(floor), coarse(shadowed)) < 0.015
    plan = dict(line.split(": ", 4)[3:] for line in stdout.splitlines()
                if line.startswith("caustic_volumes: plan: frame 1: "))
    assert "'rays'" in plan["light_visibility"] and "'rays'" in plan["underwater_shadows"], plan
    assert "budget 200000 pairs" in plan["integration"] and "MiB" in plan["integration"]  # the memory it may use
    report = json.loads((out / "bake.json").read_text())
    assert (report["water"], report["light"], report["receivers"]) == ("Pool Surface", "Sun", ["Floor"])


@pytest.mark.gpu
def test_cli_render_casts_the_shadows(artist_blend, photons, tmp_path):
    """`render --scene Pool --camera Under` (orthographic, 128² pixels over the floor, just under the
    water; point samples at pixel centres against bins) against the photons with the box and ball."""
    shadowed, _ = photons
    out = tmp_path / "under.exr"
    result = cli("render", artist_blend, "--scene", "Pool", "--camera", "Under", "--frame", "1", "--out", out)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "underwater shadows: " in result.stdout and "rays" in result.stdout
    assert_matches_off_the_ball(read_exr(out)[..., 0], shadowed)


def assert_matches_off_the_ball(irradiance, shadowed):
    """A 128² view of the floor from the camera Under against the photons: the mean over pixels off
    the ball's silhouette (the camera sees the ball there) within 1%, rel-L1 ≤ 2.5% over the 32²
    blocks that miss it."""
    centres = -1.5 + (np.arange(128) + 0.5) * 3.0 / 128
    x, y = np.meshgrid(centres, centres)
    floor = np.hypot(x - 0.2, y + 0.1) > 0.25
    assert abs(irradiance[floor].mean() / shadowed[floor].mean() - 1.0) < 0.01
    whole = coarse(floor.astype(float)) == 1.0
    assert rel_l1(coarse(irradiance)[whole], coarse(shadowed)[whole]) < 0.025


def test_the_scene_flag_picks_the_scene_and_names_them_when_wrong(artist_blend, tmp_path):
    """Without --scene the file's active scene (Layout: no water) is used; a wrong name lists the
    file's scenes; --scene Ocean finds the Ocean-modified "Sea" by its transmissive material, and
    its floor under gentle waves gets the flat-water value on average (S·cos θᵢ·T(θᵢ), within 5%)."""
    active = cli("bake", artist_blend, "--frames", "1", "--out", tmp_path / "a", "--resolution", "8")
    assert active.returncode == 1 and "no water found" in active.stderr, active.stderr
    wrong = cli("bake", artist_blend, "--scene", "Nope", "--frames", "1", "--out", tmp_path / "b")
    assert wrong.returncode == 1 and "no scene 'Nope'" in wrong.stderr and "Layout, Ocean, Pool" in wrong.stderr
    out = tmp_path / "ocean"
    ocean = cli("bake", artist_blend, "--scene", "Ocean", "--frames", "1", "--out", out, "--resolution", "32",
                "--backend", "cpu")
    assert ocean.returncode == 0, ocean.stdout + ocean.stderr
    report = json.loads((out / "bake.json").read_text())
    assert (report["water"], report["receivers"]) == ("Sea", ["Seabed"])
    transmitted, _ = fresnel_angles(np.radians(25.0), 1.34)  # the Sea's material IOR
    expected = 3.0 * np.cos(np.radians(25.0)) * transmitted
    seabed = read_exr(out / "Seabed" / "0001.exr")[..., 0]
    assert abs(seabed.mean() / expected - 1.0) < 0.05


AUTO_DETECT = """
import bpy, json, sys
args = sys.argv[sys.argv.index('--') + 1:]
bpy.ops.wm.open_mainfile(filepath=args[0])
bpy.context.window.scene = bpy.data.scenes[args[1]]
print('RESULT', bpy.ops.caustics.auto_detect())
found = [(f.role, f.object_name, f.level) for f in bpy.context.scene.caustic_volumes.findings]
print('FINDINGS ' + json.dumps(found))
"""


@pytest.mark.parametrize("scene", ["Pool", "Ocean"])
def test_auto_detect_and_the_cli_find_the_same_roles(artist_blend, tmp_path, scene):
    """The Auto-detect operator lists the water, light and receivers the CLI bake used (bake.json),
    and the UV-less ball under the water as an occluder, as the bake treats it."""
    detected = run_blender("-b", "--python-expr", AUTO_DETECT, "--", artist_blend, scene)
    assert "RESULT {'FINISHED'}" in detected.stdout, detected.stdout + detected.stderr
    found = json.loads(detected.stdout.split("FINDINGS ", 1)[1].splitlines()[0])
    ok = {(role, name) for role, name, level in found if level == "OK"}
    out = tmp_path / "bake"
    baked = cli("bake", artist_blend, "--scene", scene, "--frames", "1", "--out", out, "--resolution", "8",
                "--backend", "cpu")
    assert baked.returncode == 0, baked.stderr
    report = json.loads((out / "bake.json").read_text())
    assert ("Water", report["water"]) in ok and ("Light", report["light"]) in ok
    assert {name for role, name in ok if role == "Receiver"} == set(report["receivers"])
    if scene == "Pool":  # the ball has no UV map: an occluder, flagged so that the artist can unwrap it
        assert {name for role, name, level in found if role == "Occluder"} == {"Diving Board", "Ball"}


PANEL_BAKE = """
import bpy, sys
args = sys.argv[sys.argv.index('--') + 1:]
bpy.ops.wm.open_mainfile(filepath=args[0])
scene = bpy.data.scenes['Pool']
bpy.context.window.scene = scene
scene.frame_start, scene.frame_end = 1, 2
props = scene.caustic_volumes
props.output_dir, props.resolution, props.integration, props.samples = args[1], 24, 'points', 2
props.normals, props.refine, props.refine_adaptive = 'mesh', 2, True
props.shadow_tolerance, props.light_scale, props.mode = 0.8, 1.5, 'intensity'
print('RESULT', bpy.ops.caustics.bake())
bpy.ops.wm.save_as_mainfile(filepath=args[2])
"""
CLI_EQUIVALENT = ("--scene", "Pool", "--frames", "1-2", "--resolution", "24", "--integration", "points",
                  "--samples", "2", "--normals", "mesh", "--refine", "2", "--refine-adaptive",
                  "--shadow-tolerance", "0.8", "--light-scale", "1.5", "--mode", "intensity")


def test_panel_settings_round_trip_through_bake_json_resume_and_workers(artist_blend, tmp_path):
    """Settings set in the panel and baked by the operator: bake.json records them; the CLI with the
    same flags resumes every frame (equal fingerprints, so equal settings); two workers with those
    flags give the operator's bytes (adaptive refinement with K = 2 reaches them as K = 2)."""
    panel_out, saved = tmp_path / "panel", tmp_path / "saved.blend"
    made = run_blender("-b", "--python-expr", PANEL_BAKE, "--", artist_blend, f"{panel_out}/", saved)
    assert "RESULT {'FINISHED'}" in made.stdout, made.stdout + made.stderr
    recorded = json.loads((panel_out / "bake.json").read_text())["settings"]
    assert (recorded["refine"], recorded["refine_adaptive"], recorded["shadow_tolerance"]) == (2, True, 0.8)
    assert (recorded["integration"], recorded["mode"], recorded["scene"]) == ("points", "intensity", "Pool")
    resumed = cli("bake", saved, *CLI_EQUIVALENT, "--out", panel_out, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads((panel_out / "bake.json").read_text())["reused"] == [1, 2]
    workers_out = tmp_path / "workers"
    parallel = cli("bake", saved, *CLI_EQUIVALENT, "--out", workers_out, "--workers", "2")
    assert parallel.returncode == 0, parallel.stdout + parallel.stderr
    names = [f"Floor/{frame:04d}.{ext}" for frame in (1, 2) for ext in ("exr", "png")]
    _, mismatch, errors = filecmp.cmpfiles(panel_out, workers_out, names, shallow=False)
    assert mismatch == [] and errors == []


SNAPSHOT = """
import bpy, sys
args = sys.argv[sys.argv.index('--') + 1:]
bpy.ops.wm.open_mainfile(filepath=args[0])
bpy.context.window.scene = bpy.data.scenes['Pool']
print('RESULT', bpy.ops.caustics.preview_snapshot(filepath=args[1]))
"""


@pytest.mark.gpu
def test_preview_snapshot_casts_the_shadows(artist_blend, photons, tmp_path):
    """The preview's snapshot operator from the Pool's camera (radiance R·(K_a + E)/π, R = 0.8 for a
    floor without a material, K_a = 0): E as the render's, against the photons with the box and ball."""
    shadowed, _ = photons
    out = tmp_path / "snapshot.exr"
    taken = run_blender("-b", "--python-expr", SNAPSHOT, "--", artist_blend, out)
    assert "RESULT {'FINISHED'}" in taken.stdout, taken.stdout + taken.stderr
    assert_matches_off_the_ball(read_exr(out)[..., 0] * np.pi / 0.8, shadowed)
