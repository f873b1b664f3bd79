"""The ``report`` command (issue 10): metrics, plots and recommendations on known numbers; Cycles'
units on flat water and its error against samples; the command's contract on the demo pool."""

import json
import math
import os
import time

import numpy as np
import pytest

from addon.core.io.image_io import write_png
from addon.core.reference.error_metrics import box_filter, compare, errors
from addon.core.reference.loglog_plot import PALETTE, draw_loglog
from conftest import REPO_ROOT, run_blender

SUN_STRENGTH, SUN_TILT, IOR = 2.0, math.radians(30.0), 1.333
WAVE = [1.3, 1.7]  # m: the test waves' wavelengths along x and y


def flat_irradiance(tilt=SUN_TILT, strength=SUN_STRENGTH, ior=IOR):
    """S·cos θᵢ·T(θᵢ) under flat water (PHYSICS.md), W/m²."""
    cos_i = math.cos(tilt)
    cos_t = math.sqrt(1 - (math.sin(tilt) / ior) ** 2)
    rs = (cos_i - ior * cos_t) / (cos_i + ior * cos_t)
    rp = (cos_t - ior * cos_i) / (cos_t + ior * cos_i)
    return strength * cos_i * (1 - 0.5 * (rs * rs + rp * rp))


# ---------------------------------------------------------------------- metrics, plots, choices
def test_errors_are_area_weighted_over_receivers():
    """Two receivers, hand-computed: rel-L1 = Σ A|e − r| / Σ A·r, RMSE = √(Σ A(e − r)² / Σ A),
    PSNR = 20 log₁₀(peak / RMSE) with the reference's peak; a masked texel plays no part."""
    ref = [np.array([1.0, 2.0]), np.array([4.0, 0.0])]
    est = [np.array([2.0, 2.0]), np.array([3.0, 9.0])]
    area = [np.array([1.0, 3.0]), np.array([2.0, 0.0])]  # the last texel has no surface
    result = errors(est, ref, area)
    assert result["rel_l1"] == pytest.approx((1 * 1 + 0 + 2 * 1) / (1 + 6 + 8))
    rmse = math.sqrt((1 * 1 + 2 * 1) / 6.0)
    assert result["rmse"] == pytest.approx(rmse)
    assert result["psnr"] == pytest.approx(20 * math.log10(4.0 / rmse))
    masked = errors(est, ref, area, masks=[np.array([False, True]), np.array([True, True])])
    assert masked["rel_l1"] == pytest.approx(2.0 / 14.0)


def test_box_filter_conserves_flux_and_sees_through_noise():
    """The 4× box filter keeps Σ E·A; zero-mean noise at the texels mostly averages out in it
    (its rel-L1 falls by about the √16 of its 16 texels), a bias does not."""
    rng = np.random.default_rng(4)
    size = 32
    area = rng.uniform(0.5, 1.5, size * size)
    truth = 1.0 + np.sin(np.arange(size * size) / 50.0) ** 2
    image, block_area = box_filter(truth, area, size, size)
    assert np.sum(image * block_area) == pytest.approx(np.sum(truth * area))
    noisy = truth * (1.0 + 0.2 * rng.standard_normal(size * size))
    biased = truth * 1.1
    result = compare([noisy], [truth], [area], size, size)["all"]
    assert 2.5 < result["texel"]["rel_l1"] / result["wide"]["rel_l1"] < 6.0
    bias = compare([biased], [truth], [area], size, size)["all"]
    assert bias["texel"]["rel_l1"] == pytest.approx(0.1) and bias["wide"]["rel_l1"] == pytest.approx(0.1)


def test_numpy_plot_draws_each_curve_in_its_colour(tmp_path):
    """The plot without matplotlib: a PNG of the canvas, each curve's colour present, the dashed floor."""
    image = draw_loglog([("a", [0.1, 1.0, 10.0], [0.5, 0.1, 0.02]), ("b", [0.5, 5.0], [0.3, 0.3])],
                        [("noise", 0.01)], x_label="seconds", y_label="rel-L1", title="t")
    assert image.shape == (600, 900, 3) and image.dtype == np.uint8
    for colour in PALETTE[:2]:
        assert np.count_nonzero(np.all(image == colour, axis=2)) > 200
    assert np.count_nonzero(np.all(image == (110, 110, 110), axis=2)) > 100
    path = tmp_path / "plot.png"
    write_png(path, image)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _point(curve, seconds, rel, method="extension", wide=None):
    level = {"rel_l1": rel, "rmse": rel, "psnr": 1.0, "peak": 1.0}
    return {"method": method, "curve": curve, "label": f"{seconds}", "seconds": seconds, "config": {},
            "errors": {"all": {"texel": level, "wide": {**level, "rel_l1": wide if wide is not None else rel}},
                       "receivers": {}},
            "resolved": {"texel": True, "wide": True}}


@pytest.mark.parametrize("matplotlib_path", [False, True])
def test_report_outputs_and_choices(tmp_path, matplotlib_path):
    """Recommendations, equal-error ratios and the four files from known points; the plot by either path."""
    if matplotlib_path:
        pytest.importorskip("matplotlib")
    from addon.commands import report as rep

    result = rep.Report(scene="/x/pool.blend", frame=1, settings={"budget": 10})
    result.reference = {"noise": {"texel": {"rel_l1": 0.005, "rmse": 0.1}, "wide": {"rel_l1": 0.001, "rmse": 0.01}},
                        "photons": 1e6, "runs": 4, "resolution": 64}
    result.points = [_point("exact", 0.5, 0.10, wide=0.08), _point("exact", 2.0, 0.05, wide=0.04),
                     _point("exact", 8.0, 0.048, wide=0.04), _point("points", 0.2, 0.4, wide=0.2),
                     _point("Cycles MNEE", 1.0, 0.5, "cycles-mnee"), _point("Cycles MNEE", 10.0, 0.2, "cycles-mnee"),
                     _point("Cycles MNEE", 100.0, 0.04, "cycles-mnee")]
    reference = type("R", (), {"noise": result.reference["noise"]})()
    rep._conclude(result, reference)
    assert result.recommended["preview"]["seconds"] == 0.5  # the fastest within 10% through the wide filter
    assert result.recommended["final"]["seconds"] == 2.0  # 0.05 ≤ 1.1 × 0.048
    ratio = result.ratios["cycles-mnee"]  # Cycles at 5%: log-log between (10 s, 20%) and (100 s, 4%)
    expected = math.exp(math.log(10) + (math.log(0.05) - math.log(0.2)) / (math.log(0.04) - math.log(0.2))
                        * math.log(10))
    assert not ratio["bound"] and ratio["other_seconds"] == pytest.approx(expected)
    assert result.ratios["lightsheet"]["ratio"] == pytest.approx(11.0 / 8.0)
    bound = rep.equal_error_ratio(_point("exact", 2.0, 0.01), [_point("c", 3.0, 0.1), _point("c", 30.0, 0.05)])
    assert bound["bound"] and bound["ratio"] == pytest.approx(15.0)
    plot = tmp_path / "plot.png"
    assert rep.write_plot(str(plot), result, use_matplotlib=matplotlib_path) == (
        "matplotlib" if matplotlib_path else "numpy")
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rep.write_outputs(str(tmp_path / "out"), result)
    assert sorted(os.listdir(tmp_path / "out")) == sorted(rep.OUTPUTS)
    rows = (tmp_path / "out" / "report.csv").read_text().splitlines()
    assert rows[0].split(",")[:4] == ["method", "curve", "label", "seconds"] and len(rows) == 1 + len(result.points)
    assert "| exact | 2.0 | 2.000 | 5.00% |" in (tmp_path / "out" / "report.md").read_text()


# ---------------------------------------------------------------------- Cycles
def _cycles_scene(light="SUN", waves=0.0, grid=24):
    """Smooth-shaded water at z = 0 (4 m, ``grid`` subdivisions, optional sine waves of amplitude
    ``waves`` m), a floor at z = −1 (2 m, UVs), and a sun 30° from vertical or a point lamp 3 m up."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=grid, y_subdivisions=grid, size=4.0)
    water = bpy.context.active_object
    water.name = "Water"
    if waves:
        co = np.empty(len(water.data.vertices) * 3, dtype=np.float32)
        water.data.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3)
        co[:, 2] = waves * np.sin(2 * np.pi * co[:, 0] / WAVE[0]) * np.cos(2 * np.pi * co[:, 1] / WAVE[1])
        water.data.vertices.foreach_set("co", co.ravel())
        water.data.update()
    bpy.ops.object.shade_smooth()
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0, 0, -1.0))
    bpy.context.active_object.name = "Floor"
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", light))
    if light == "SUN":
        lamp.data.energy = SUN_STRENGTH
        lamp.rotation_euler = (0.0, SUN_TILT, 0.0)
    else:
        lamp.data.energy = 2000.0
        lamp.location = (0.2, -0.1, 3.0)
    bpy.context.scene.collection.objects.link(lamp)
    return bpy.context.scene


@pytest.mark.blender
def test_cycles_bake_units_on_flat_water(extension):
    """Cycles' MNEE bake under a sun through flat water, converted by π·η²: S·cos θᵢ·T(θᵢ) within 0.5%."""
    from addon.blender.settings import SceneSettings
    from addon.commands.report_cycles import CyclesBaker, available_methods
    from addon.pipeline import setup

    scene = _cycles_scene()
    scene_setup = setup(scene, SceneSettings(ior=IOR))
    assert available_methods(scene_setup.roles)["mnee"] is None
    images, seconds = CyclesBaker(scene, scene_setup.roles, IOR, 16).bake("mnee", 4)
    assert seconds > 0.0
    assert np.mean(images[0]) == pytest.approx(flat_irradiance(), rel=5e-3)
    assert np.std(images[0]) < 1e-3 * np.mean(images[0])


@pytest.mark.blender
def test_cycles_error_falls_with_samples(extension):
    """A sun over 4 cm waves focusing near the floor (MNEE's good case: one refraction path per point):
    Cycles' rel-L1 against the mesh photon reference falls as its samples grow (1 → 16; measured
    2.9% → 0.9%, the reference's noise 0.4%), and both see the same total light within 2%."""
    from addon.blender.settings import SceneSettings
    from addon.commands.report_cycles import CyclesBaker
    from addon.core.frame_state import water_normals
    from addon.core.reference.error_metrics import compare
    from addon.core.reference.photon_mesh import MeshPhotonTracer, converge
    from addon.pipeline import read_frame, setup

    scene = _cycles_scene("SUN", waves=0.04, grid=48)
    scene_setup = setup(scene, SceneSettings(ior=IOR, normals="mesh"))
    data = read_frame(bpy_depsgraph(), scene_setup)
    normals, _ = water_normals(data.water, "mesh")
    tracer = MeshPhotonTracer(data.water.vertices, data.water.triangles, normals, data.receivers, [], data.light,
                              IOR, 16)
    reference = converge(tracer, 0.004, 20.0, 300_000)
    baker = CyclesBaker(scene, scene_setup.roles, IOR, 16)
    err = {}
    for samples in (1, 16):
        images, _ = baker.bake("mnee", samples)
        err[samples] = compare(images, reference.irradiance, reference.areas, 16, 16)["all"]["texel"]["rel_l1"]
        total = np.sum(images[0] * reference.areas[0])
        assert total == pytest.approx(np.sum(reference.irradiance[0] * reference.areas[0]), rel=0.02)
    assert err[16] < 0.5 * err[1], err


def bpy_depsgraph():
    import bpy

    return bpy.context.evaluated_depsgraph_get()


# ---------------------------------------------------------------------- the command
BUDGET = 45.0  # the report may pass its budget by the last unit of work it started


@pytest.fixture(scope="module")
def pool(tmp_path_factory):
    scene = tmp_path_factory.mktemp("pool") / "pool.blend"
    built = run_blender("-b", "--python", REPO_ROOT / "examples/pool_scene.py", "--", "--out", scene, "--grid", "40")
    assert built.returncode == 0, built.stderr[-2000:]
    return scene


@pytest.mark.blender
def test_report_command_on_the_demo_pool_within_its_budget(pool, tmp_path):
    """Exit 0; the four files written whole (no temporary names left); within the budget's slack;
    a reference noise, extension and Cycles points, and recommendations in report.json."""
    out = tmp_path / "report"
    started = time.perf_counter()
    done = run_blender("--command", "caustic_volumes", "report", pool, "--out", out, "--budget", BUDGET,
                       "--resolution", 32, "--frame", 2, "--backend", "cpu")
    wall = time.perf_counter() - started
    assert done.returncode == 0, done.stderr[-3000:]
    assert sorted(os.listdir(out)) == sorted(["report.csv", "report.json", "report.md", "error_vs_time.png"])
    data = json.loads((out / "report.json").read_text())
    # Within the budget but for the work started before it ran out: bounded by the report's own
    # longest units (a point, a peer's run, a reference batch), which a busy machine lengthens alike.
    units = [p["seconds"] for p in data["points"]] + [data["reference"]["seconds"] / max(data["reference"]["runs"], 1)]
    assert data["seconds"] <= BUDGET + 2.0 * max(units) + 5.0, (data["seconds"], sorted(units)[-3:])
    assert wall <= data["seconds"] + 60.0, wall  # + starting Blender and reading the file
    assert data["frame"] == 2 and data["reference"]["noise"]["texel"]["rel_l1"] > 0.0
    methods = {p["method"] for p in data["points"]}
    assert {"extension", "cycles-mnee"} <= methods, methods
    assert data["recommended"]["preview"]["seconds"] <= data["recommended"]["final"]["seconds"] + 1e-9
    balance = data["reference"]["balance"]
    assert balance["landed"] + balance["shadowed"] + balance["absorbed"] + balance["escaped"] + balance[
        "off_image"] == pytest.approx(balance["launched"], rel=1e-9)
    assert "Reference" in (out / "report.md").read_text()
    # issue #22: the reference traces the reflected light too, which the pool's walls above the water
    # get, and the extension's error over those texels as well stays small
    assert data["reference"]["reflections"] and sum(data["reference"]["flux_above"].values()) > 0.0
    default = data["points"][0]
    assert default["curve"] == "exact, CPU" and default["label"] == "refine 1"
    assert default["errors"]["all"]["texel"]["rel_l1"] < 0.2
    # issue #24: LuxCore's light tracer beside it, where pyluxcore is installed (./dev setup)
    from addon.commands import report_luxcore

    if report_luxcore.available():
        lux = data["luxcore"]
        assert lux["ran"] and lux["receivers"] == ["PoolFloor", "WallNorth", "WallSouth", "WallEast", "WallWest"]
        assert set(lux["left_out"]) == {"Sphere", "Box"}
        curve = sorted((p for p in data["points"] if p["method"] == "luxcore"), key=lambda p: p["seconds"])
        errors = [p["errors"]["all"]["texel"]["rel_l1"] for p in curve]
        assert len(curve) >= 2 and errors[-1] < 0.85 * errors[0] and errors[-1] < 0.2, errors  # falls with time
        assert data["ratios"]["luxcore"]["ratio"] > 0.0 and "## LuxCore" in (out / "report.md").read_text()


@pytest.mark.blender
def test_report_command_exit_codes(pool, tmp_path):
    """1: bad input (a missing scene, a negative budget; nothing written); 2: usage (no --out)."""
    missing = run_blender("--command", "caustic_volumes", "report", tmp_path / "nope.blend", "--out", tmp_path / "a")
    assert missing.returncode == 1 and "does not exist" in missing.stderr
    negative = run_blender("--command", "caustic_volumes", "report", pool, "--out", tmp_path / "b", "--budget", -1)
    assert negative.returncode == 1 and "budget" in negative.stderr
    assert not (tmp_path / "b").exists() or not os.listdir(tmp_path / "b")
    usage = run_blender("--command", "caustic_volumes", "report", pool)
    assert usage.returncode == 2


@pytest.mark.blender
def test_report_operator_runs_in_the_background_and_fills_the_panel(extension, pool, tmp_path, monkeypatch):
    """caustics.report saves a copy, runs the command in another Blender and, polled, puts the
    reference's noise, the recommendations and the points into the window manager's lines."""
    import bpy

    from conftest import BLENDER

    bpy.ops.wm.open_mainfile(filepath=str(pool))
    bpy.context.scene.caustic_volumes.output_dir = str(tmp_path)
    monkeypatch.setenv("CAUSTIC_VOLUMES_BLENDER", BLENDER)
    poll_report = extension.operators.report.poll_report
    assert bpy.ops.caustics.report(budget=20.0, resolution=16) == {"FINISHED"}
    state = bpy.context.window_manager.caustic_volumes_report
    assert state.running
    deadline = time.perf_counter() + 120.0
    while poll_report(bpy.context.window_manager) is not None:
        assert time.perf_counter() < deadline
        time.sleep(1.0)
    assert not state.running and "Report done" in state.message, state.message
    texts = [line.text for line in state.lines]
    assert texts[0].startswith("Reference noise") and any(t.startswith("Preview:") for t in texts)
    assert (tmp_path / "report" / "report.md").exists()
