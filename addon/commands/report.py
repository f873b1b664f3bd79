"""The ``report`` command: error against run time for one frame of the user's own scene.

1. **Reference** (``core.photon_mesh``): photons through the frame's evaluated meshes, with the
   water normals the bake uses, until the noise of their mean falls to ``noise`` (rel-L1 at the
   texels) or the reference's share of the budget is spent; its noise is measured, printed and
   drawn, and no error below it is claimed (a point within ``RESOLVED``× of the noise is marked
   ``at noise floor``).
2. **Sweep** of the extension's settings through ``pipeline.prepare`` / ``pipeline.draw_uv``
   (water refinement K and adaptive, exact texel integration against point samples N×N in
   vector and intensity mode, shadow culling S_min, CPU and GPU backends), each point timed as
   one frame: reading the scene + the frame state + every receiver's texture, after one untimed
   warm-up per backend and integration (compiled shaders, first-call costs). The hierarchy is
   left out: it only changes the cost of camera renders, which the report does not time.
3. **LuxCore** (``report_luxcore``, where ``pyluxcore`` is importable): its light tracer on the
   exported frame, each planar receiver filmed into its UV layout, at doubling halt times on one
   thread; measured on the receivers it films, with the ratio at equal error against the
   extension's default on the same texels.
4. **Cycles** (``report_cycles``): bakes of the same receivers at 1, 2, 4, … samples, with MNEE
   shadow caustics where the scene allows and plain path tracing where only that can run.

Every method is measured against the reference on the same texels (``masks``: texels whose centre
lies on the receiver and below the water's lowest point, so light that never crossed the water,
which the extension does not bake and Cycles does, is out of every sum; with reflections on, the
extension also above the water's highest point, where its bakes and the reference hold the
reflected light, while the peers and the equal-error ratios keep to the texels under the water) with
``core.error_metrics`` at the bake's texels and through a 4× wider box filter. Output:
report.csv, report.json, report.md and error_vs_time.png in ``out_dir``, each written under a
temporary name and renamed. Shares of the budget: ``SHARES``; the run may pass ``budget`` by the
last unit of work started (one photon run, one sweep point, one Cycles bake), each started only
when the time left is expected to hold it.
"""

import csv
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from ..blender.settings import check_writable
from ..blender.settings_schema import ADAPTIVE_REFINE_K, check_fields, settings_class
from ..core.errors import CausticInputError
from ..core.frame_state import water_normals
from ..core.io.image_io import write_png, write_text_atomic
from ..core.io.plain_json import plain
from ..core.receivers.uv_raster import rasterize_uv
from ..core.reference.error_metrics import WIDE, compare
from ..core.reference.loglog_plot import draw_loglog
from ..core.reference.photon_mesh import MeshPhotonTracer, converge

SHARES = {"reference": 0.4, "sweep": 0.25, "luxcore": 0.2, "cycles": 0.15}  # LuxCore's goes to Cycles without it
RESOLVED = 2.0  # a point's error within this factor of the reference's noise is at the noise floor
PREVIEW_ERROR = 0.10  # preview: the fastest setting within this rel-L1 through the wide filter
FINAL_SLACK = 1.10  # final: the fastest setting within this factor of the least error at the texels
GPU_GUESS = 10.0  # first guess of a GPU point's cost over the CPU's (a software GPU is that much slower)
MIN_PHOTONS, MAX_PHOTONS = 20_000, 4_000_000  # per reference run
LIGHTSHEET = {"seconds": 11.0, "rel_l1": 0.049,
              "note": "Lightsheet (CPU tracing add-on): 11 s per animated frame at 4.9% rel-L1, 200² wave scene, "
                      "2-core machine (its published figure; another scene and machine)"}
OUTPUTS = ("report.csv", "report.json", "report.md", "error_vs_time.png")


ReportSettings = settings_class(
    "ReportSettings", "report",
    """What to report on: one ``frame`` (None: the scene's current frame) at ``resolution`` texels a
    side, within ``budget`` seconds, into ``out_dir``; ``noise``: the reference's target noise
    (rel-L1 at the texels); ``backend``: auto/gpu (CPU points, plus GPU points where the GPU draws)
    or cpu; ``cycles``: which Cycles methods (auto: MNEE where it can run, else path tracing);
    reference_surface: the water the reference traces (``core.photon_mesh``: ``flat`` triangles with
    interpolated normals, as Blender renders the mesh, or the ``smooth`` PN surface through them).
    The rows of ``settings_schema.FIELDS`` that ``report`` takes.""")


def check_report(settings):
    """Raise ``CausticInputError`` for report settings that cannot work."""
    check_fields(settings, skip=("budget", "noise"))
    if not (np.isfinite(settings.budget) and settings.budget > 0.0):
        raise CausticInputError(f"budget must be a positive number of seconds, got {settings.budget}")
    if not (np.isfinite(settings.noise) and 0.0 < settings.noise < 1.0):
        raise CausticInputError(f"the reference's noise target must be between 0 and 1, got {settings.noise}")
    check_writable(settings.out_dir)


@dataclass
class SweepPoint:
    """One setting of the extension: ``curve`` (the line it belongs to in the plot), ``label``,
    ``scene`` (``SceneSettings`` fields changed), ``draw`` (``draw_uv`` arguments) and ``cost``
    (a guess relative to the first point, to skip what the budget cannot hold)."""

    curve: str
    label: str
    scene: dict
    draw: dict
    cost: float


def sweep_points(gpu):
    """The extension's settings swept, cheapest first (``gpu``: add the GPU backend's points)."""
    exact = {"integration": "exact", "samples": 1, "mode": "vector", "backend": "cpu"}
    points = [SweepPoint("exact, CPU", "refine 1", {"refine": 1}, exact, 1.0)]
    for samples in (1, 2):
        points.append(SweepPoint("points vector, CPU", f"{samples}×{samples} samples", {"refine": 1},
                                 {**exact, "integration": "points", "samples": samples}, 0.5 * samples ** 2))
    points.append(SweepPoint("points intensity, CPU", "2×2 samples", {"refine": 1},
                             {**exact, "integration": "points", "samples": 2, "mode": "intensity"}, 2.0))
    points.append(SweepPoint("exact, CPU, no shadow culling", "S_min 1", {"refine": 1, "shadow_tolerance": 1.0},
                             exact, 1.0))
    points.append(SweepPoint("exact, CPU", "refine 2", {"refine": 2}, exact, 4.0))
    points.append(SweepPoint("exact, CPU, adaptive refine", f"refine auto ({ADAPTIVE_REFINE_K})",
                             {"refine": ADAPTIVE_REFINE_K, "refine_adaptive": True}, exact, 3.0))
    if gpu:
        gpu_exact = {**exact, "backend": "gpu"}
        points.append(SweepPoint("exact, GPU", "refine 1", {"refine": 1}, gpu_exact, 1.0))
        points.append(SweepPoint("exact, GPU", "refine 2", {"refine": 2}, gpu_exact, 4.0))
    points.append(SweepPoint("points vector, CPU", "4×4 samples", {"refine": 1},
                             {**exact, "integration": "points", "samples": 4}, 8.0))
    points.append(SweepPoint("exact, CPU", "refine 3", {"refine": 3}, exact, 9.0))
    if gpu:
        points.append(SweepPoint("exact, GPU", "refine 3", {"refine": 3}, {**exact, "backend": "gpu"}, 9.0))
    points.append(SweepPoint("exact, CPU", "refine 4", {"refine": 4}, exact, 16.0))
    return points


@dataclass
class Report:
    """What the report found (report.json): ``points`` one entry per measured setting (method,
    curve, label, settings, seconds per frame, errors), ``reference`` (its noise, photons,
    runs, seconds), ``recommended`` (preview and final), ``cycles`` (per method: ran or why not),
    ``luxcore`` (ran or why not, the receivers it filmed and left out, its halt times),
    ``ratios`` (seconds per frame at equal error), ``notes``, ``warnings``."""

    scene: str
    frame: int
    settings: dict
    water: str = ""
    light: str = ""
    receivers: list = field(default_factory=list)
    reference: dict = field(default_factory=dict)
    points: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    cycles: dict = field(default_factory=dict)
    luxcore: dict = field(default_factory=dict)
    recommended: dict = field(default_factory=dict)
    ratios: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    seconds: float = 0.0
    plot: str = ""


class Clock:
    """Seconds spent since the start and the time left of ``budget``."""

    def __init__(self, budget):
        self.started = time.perf_counter()
        self.budget = float(budget)

    def spent(self):
        return time.perf_counter() - self.started

    def left(self):
        return self.budget - self.spent()


def report(context, settings, log=print):
    """Run the report on ``context.scene`` (see the module docstring); returns the ``Report``.
    Raises ``CausticInputError`` before any file is written for input that cannot work."""
    from ..blender.scene import blend_filepath
    from ..gpu_backend import choose_backend
    from ..pipeline import frame_restored, read_frame, setup

    clock = Clock(settings.budget)
    check_report(settings)
    scene = context.scene
    scene_setup = setup(scene, settings)
    frame = scene.frame_current if settings.frame is None else int(settings.frame)
    roles = scene_setup.roles
    result = Report(scene=blend_filepath(), frame=frame, settings=asdict(settings), water=roles.water.name,
                    light=roles.light.name, receivers=[o.name for o in roles.receivers],
                    warnings=list(roles.warnings))
    with frame_restored(scene):
        scene.frame_set(frame)
        started = time.perf_counter()
        data = read_frame(context.evaluated_depsgraph_get(), scene_setup)
        read_seconds = time.perf_counter() - started
        result.warnings += [w for w in data.warnings if w not in result.warnings]
        under = receiver_masks(data, settings.resolution)  # the peers': light that crossed the water
        masks = receiver_masks(data, settings.resolution, above=settings.reflections)  # + the reflected
        reference = _reference(data, settings, masks, clock, log)
        reference.under = under
        result.reference = reference_summary(reference, data, settings)
        log(f"reference: {reference.runs} runs, {reference.photons:.3g} photons in {reference.seconds:.1f} s; noise "
            f"rel-L1 {reference.noise['texel']['rel_l1']:.4f} at the texels, "
            f"{reference.noise['wide']['rel_l1']:.4f} through the {WIDE}× filter")
        backend, note = choose_backend("gpu") if settings.backend != "cpu" else ("cpu", "")
        if note:
            result.notes.append(note)
        sweep_until = clock.spent() + SHARES["sweep"] * settings.budget + max(
            0.0, SHARES["reference"] * settings.budget - reference.seconds)
        _sweep(result, data, scene_setup, settings, reference, masks, read_seconds, backend == "gpu", clock,
               sweep_until, log)
        _luxcore(result, data, settings, reference, under, clock, clock.spent() + SHARES["luxcore"] * settings.budget,
                 log)
        _cycles(result, scene, roles, scene_setup.ior, settings, reference, under, clock, log)
    _conclude(result, reference)
    result.seconds = round(clock.spent(), 3)
    write_outputs(settings.out_dir, result)
    return result


def receiver_masks(data, resolution, above=False):
    """(H·W,) bool per receiver: texels whose centre lies on the receiver below the water's lowest
    point, and with ``above`` also those above its highest point (where the reflected light lands;
    the texels in between, at the waterline, hold both and are left out)."""
    z_water = float(data.water.vertices[:, 2].min())
    z_top = float(data.water.vertices[:, 2].max())
    masks = []
    for receiver in data.receivers:
        samples = rasterize_uv(receiver.uv, receiver.positions, receiver.normals, resolution, resolution)
        mask = np.zeros(resolution * resolution, dtype=bool)
        mask[samples.texel[samples.positions[:, 2] < z_water]] = True
        if above:
            mask[samples.texel[samples.positions[:, 2] > z_top]] = True
        masks.append(mask)
    return masks


def _reference(data, settings, masks, clock, log):
    normals, method = water_normals(data.water, settings.normals)
    tracer = MeshPhotonTracer(data.water.vertices, data.water.triangles, normals, data.receivers,
                              data.occluders if settings.shadows else [], data.light, data.ior,
                              settings.resolution, shadows=settings.shadows, surface=settings.reference_surface,
                              reflections=settings.reflections)
    tracer.normals_method = method
    pilot = tracer.trace(MIN_PHOTONS, seed=10_000)
    rate = MIN_PHOTONS / max(pilot.seconds, 1e-6)
    seconds = SHARES["reference"] * settings.budget - clock.spent()
    per_run = int(np.clip(rate * seconds / 16.0, MIN_PHOTONS, MAX_PHOTONS))
    log(f"reference: {rate:.3g} photons/s; runs of {per_run} photons, target noise {settings.noise:g}")
    reference = converge(tracer, settings.noise, max(seconds, 0.0), per_run, masks=masks)
    colour = float(np.mean(data.light.colour))
    reference.irradiance = [image * colour for image in reference.irradiance]
    reference.noise["texel"]["rmse"] *= colour
    reference.noise["wide"]["rmse"] *= colour
    reference.tracer = tracer
    reference.masks = masks
    return reference


def reference_summary(reference, data, settings):
    """The reference's record for report.json: photons, runs, seconds, noise, flux balance (W)."""
    return {"photons": reference.photons, "runs": reference.runs, "seconds": round(reference.seconds, 3),
            "noise": reference.noise, "target": reference.target, "reached": reference.reached,
            "normals": reference.tracer.normals_method, "surface": reference.tracer.surface,
            "balance": reference.balance,
            "flux_on_texels": {r.name: float(np.sum(np.where(m, image, 0.0) * a)) for r, image, a, m in
                               zip(data.receivers, reference.irradiance, reference.areas, reference.under)},
            "reflections": reference.tracer.reflections,
            "flux_above": {r.name: float(np.sum(np.where(m & ~u, image, 0.0) * a)) for r, image, a, m, u in
                           zip(data.receivers, reference.irradiance, reference.areas, reference.masks,
                               reference.under)},
            "resolution": settings.resolution, "peak_texel": float(max((r.max(initial=0.0)
                                                                        for r in reference.irradiance), default=0.0))}


def _measure(result, method, curve, label, config, seconds, images, reference, masks, names):
    """Add one measured point to ``result`` (errors against the reference, noise-floor flags)."""
    size = reference.tracer.resolution
    metrics = compare(images, reference.irradiance, reference.areas, size, size, masks, names)
    flags = {level: metrics["all"][level]["rel_l1"] > RESOLVED * reference.noise[level]["rel_l1"]
             for level in ("texel", "wide")}
    flux = [(np.sum(np.where(m, image, 0.0) * a), np.sum(np.where(m, ref, 0.0) * a))
            for image, ref, a, m in zip(images, reference.irradiance, reference.areas, masks)]
    total = sum(f[1] for f in flux)
    point = {"method": method, "curve": curve, "label": label, "config": config, "seconds": round(seconds, 4),
             "errors": metrics, "resolved": flags,
             # on the texels the peers are measured on (under the water): the equal-error ratios use these
             "errors_under": metrics if masks is reference.under or method != "extension" else
             compare(images, reference.irradiance, reference.areas, size, size, reference.under, names),
             "flux_ratio": float(sum(f[0] for f in flux) / total) if total > 0 else None}
    result.points.append(point)
    return point


def _sweep(result, data, scene_setup, settings, reference, masks, read_seconds, gpu, clock, until, log):
    from ..pipeline import SceneSetup, draw_uv, prepare

    base_seconds, per_cost = None, {}
    names = [r.name for r in data.receivers]
    warmed = {}
    for point in sweep_points(gpu):
        backend = point.draw["backend"]
        unit = per_cost.get(backend, None if base_seconds is None else GPU_GUESS * base_seconds)
        expected = 0.0 if unit is None else point.cost * unit
        if base_seconds is not None and clock.spent() + expected > until:
            result.skipped.append({"method": "extension", "curve": point.curve, "label": point.label,
                                   "reason": f"budget: expected {expected:.1f} s, {until - clock.spent():.1f} s left"})
            continue
        options = replace(settings, **point.scene)
        variant = SceneSetup(scene_setup.roles, scene_setup.ior, options)
        draw = point.draw
        key = (backend, draw["integration"])
        if key not in warmed:  # first calls (shaders, caches, imports) outside the timings
            warm = prepare(None, variant, result.frame, data=data)
            draw_uv(warm, 0, settings.resolution, 1, "vector", backend, draw["integration"])
            warmed[key] = True
        started = time.perf_counter()
        state = prepare(None, variant, result.frame, data=data)
        images = [draw_uv(state, index, settings.resolution, draw["samples"], draw["mode"], draw["backend"],
                          draw["integration"]).image.reshape(-1, 3).mean(axis=1)
                  for index in range(len(data.receivers))]
        seconds = time.perf_counter() - started + read_seconds
        config = {**{k: getattr(options, k) for k in ("normals", "refine", "refine_adaptive", "shadows",
                                                        "shadow_tolerance")}, **draw}
        measured = _measure(result, "extension", point.curve, point.label, config, seconds, images, reference,
                            masks, names)
        if base_seconds is None:
            base_seconds = seconds
        per_cost[backend] = max(per_cost.get(backend, 0.0), seconds / point.cost)
        log(f"extension {point.curve}, {point.label}: {seconds:.3f} s/frame, rel-L1 "
            f"{measured['errors']['all']['texel']['rel_l1']:.4f} (texels), "
            f"{measured['errors']['all']['wide']['rel_l1']:.4f} ({WIDE}× filter)")


LUX_FIRST_SECONDS = (0.25, 1.0)  # LuxCore's first halt time per receiver, at least and at most; each next doubles


def _luxcore(result, data, settings, reference, masks, clock, until, log):
    """LuxCore's light tracer (``report_luxcore``) where ``pyluxcore`` is importable: every planar
    receiver filmed at halt times h, 2h, 4h, … s each (one thread; h ≤ 1 s), until ``until``; its points are
    measured on the texels of the receivers it films (``result.luxcore['receivers']``)."""
    from ..core.light.lights import SUN
    from . import report_luxcore

    if not report_luxcore.available():
        result.luxcore = {"ran": False, "reason": "pyluxcore is not importable (optional; ./dev setup installs it)"}
        return
    if data.light.kind != SUN:
        result.luxcore = {"ran": False, "reason": f"LuxCore is given a sun only; the light is a {data.light.kind}"}
        return
    z_water = float(data.water.vertices[:, 2].min())
    filmed, left_out = [], {}
    for k, receiver in enumerate(data.receivers):
        try:
            report_luxcore.planar_layout(receiver, settings.resolution, z_water)
        except ValueError as error:
            left_out[receiver.name] = str(error)
            continue
        if masks[k].any():
            filmed.append(k)
    record = {"ran": bool(filmed), "receivers": [data.receivers[k].name for k in filmed], "left_out": left_out,
              "threads": 1, "halt_seconds": []}
    result.luxcore = record
    if not filmed:
        record["reason"] = "no planar receiver under the water"
        return
    normals, _ = water_normals(data.water, settings.normals)
    water = (data.water.vertices, data.water.triangles, normals)
    lux_masks = [m if k in filmed else np.zeros_like(m) for k, m in enumerate(masks)]
    names = [r.name for r in data.receivers]
    # the first halt time lets three points (1 + 2 + 4 units a receiver) fit the share where it can
    halt = float(np.clip((until - clock.spent()) / (7.0 * len(filmed)), *LUX_FIRST_SECONDS))
    last = None
    while True:
        if last is not None and clock.spent() + 2.0 * last > until:
            record["stopped"] = f"budget: {halt:g} s a receiver expected to take {2.0 * last:.0f} s"
            break
        images, seconds = [], 0.0
        for k in range(len(data.receivers)):
            if k not in filmed:
                images.append(np.zeros(settings.resolution ** 2))
                continue
            try:
                image, taken = report_luxcore.receiver_irradiance(water, data.receivers, data.occluders, data.light,
                                                                  data.ior, k, settings.resolution, seconds=halt)
            except (ValueError, RuntimeError) as error:  # a receiver it cannot film, LuxCore's own errors
                record["stopped"] = f"LuxCore failed on {data.receivers[k].name}: {error}"
                return
            images.append(image.reshape(-1, 3).mean(axis=1))
            seconds += taken
        label = f"{halt:.3g} s a receiver"
        point = _measure(result, "luxcore", "LuxCore light tracer", label,
                         {"halt_seconds": halt, "threads": 1, "receivers": record["receivers"]}, seconds, images,
                         reference, lux_masks, names)
        record["halt_seconds"].append(halt)
        log(f"LuxCore light tracer, {label}: {seconds:.2f} s/frame, rel-L1 "
            f"{point['errors']['all']['texel']['rel_l1']:.4f} on {len(filmed)} receivers")
        last, halt = seconds, 2.0 * halt


def subset_error(point, names, reference_weights, level="texel", key="errors"):
    """``point``'s rel-L1 over the receivers ``names`` only (area-weighted, as the whole's):
    Σ rel_k·W_k / Σ W_k with W_k the reference's flux on receiver k's compared texels."""
    lit = [n for n in names if reference_weights.get(n, 0.0) > 0.0]
    total = sum(reference_weights[n] for n in lit)
    if total <= 0.0:
        return None
    errors = point.get(key, point["errors"])
    return sum(errors["receivers"][n][level]["rel_l1"] * reference_weights[n] for n in lit) / total


def cycles_methods(choice, reasons):
    """The Cycles methods to run for ``choice`` given ``report_cycles.available_methods``' reasons."""
    if choice == "none":
        return []
    if choice == "auto":
        return ["mnee"] if reasons["mnee"] is None else (["path"] if reasons["path"] is None else [])
    wanted = ["mnee", "path"] if choice == "both" else [choice]
    return [m for m in wanted if reasons[m] is None]


def _cycles(result, scene, roles, ior, settings, reference, masks, clock, log):
    from .report_cycles import CyclesBaker, available_methods

    reasons = available_methods(roles)
    methods = cycles_methods(settings.cycles, reasons)
    for method in ("mnee", "path"):
        if method not in methods:
            why = reasons[method] or f"not asked for (--cycles {settings.cycles})"
            result.cycles[method] = {"ran": False, "reason": why}
    if settings.cycles != "none" and not methods:
        result.notes.append("Cycles cannot produce this caustic here: " + "; ".join(r for r in reasons.values() if r))
    if not methods:
        return
    names = [r.name for r in roles.receivers]
    baker = CyclesBaker(scene, roles, ior, settings.resolution, settings.light_scale)
    for k, method in enumerate(methods):
        share_end = settings.budget if k == len(methods) - 1 else clock.spent() + 0.5 * max(clock.left(), 0.0)
        record = {"ran": True, "samples": []}
        result.cycles[method] = record
        try:
            baker.bake(method, 1)  # warm-up (scene sync, kernels): not timed
        except RuntimeError as error:
            result.cycles[method] = {"ran": False, "reason": f"Cycles bake failed: {error}"}
            continue
        samples, last = 1, None
        while True:
            expected = 0.0 if last is None else 2.0 * last
            if last is not None and clock.spent() + expected > share_end:
                record["stopped"] = f"budget: {samples} samples expected to take {expected:.1f} s"
                break
            images, seconds = baker.bake(method, samples)
            label = f"{samples} samples"
            curve = "Cycles MNEE" if method == "mnee" else "Cycles path tracing"
            point = _measure(result, f"cycles-{method}", curve, label, {"samples": samples, "method": method},
                             seconds, images, reference, masks, names)
            record["samples"].append(samples)
            log(f"{curve}, {label}: {seconds:.2f} s/frame, rel-L1 {point['errors']['all']['texel']['rel_l1']:.4f}")
            last, samples = seconds, samples * 2


def _conclude(result, reference):
    extension = [p for p in result.points if p["method"] == "extension"]
    if not extension:
        return

    def err(p, level="texel"):
        return p["errors"]["all"][level]["rel_l1"]

    best = min(err(p) for p in extension)
    floor = reference.noise["texel"]["rel_l1"]
    good = [p for p in extension if err(p) <= max(FINAL_SLACK * best, best + RESOLVED * floor)]
    final = min(good, key=lambda p: p["seconds"])
    # the final setting always qualifies as a preview, so a preview is never slower than it
    within = [p for p in extension if err(p, "wide") <= max(PREVIEW_ERROR, err(final, "wide"))]
    preview = min(within, key=lambda p: p["seconds"])
    result.recommended = {
        "preview": {"curve": preview["curve"], "label": preview["label"], "seconds": preview["seconds"],
                    "rel_l1_texel": err(preview), "rel_l1_wide": err(preview, "wide"),
                    "rule": f"fastest setting within {PREVIEW_ERROR:.0%} rel-L1 through the {WIDE}× filter "
                            "(or the final setting's error, if that is more)"},
        "final": {"curve": final["curve"], "label": final["label"], "seconds": final["seconds"],
                  "rel_l1_texel": err(final), "rel_l1_wide": err(final, "wide"),
                  "rule": f"fastest setting within {FINAL_SLACK:.2f}× (or {RESOLVED:g}× the reference's noise) of "
                          "the least rel-L1 at the texels"}}
    for method in ("mnee", "path"):
        curve = [p for p in result.points if p["method"] == f"cycles-{method}"]
        if curve:
            under = {**final, "errors": final.get("errors_under", final["errors"])}
            result.ratios[f"cycles-{method}"] = equal_error_ratio(under, curve)
    luxcore = [p for p in result.points if p["method"] == "luxcore"]
    if luxcore:
        names = result.luxcore["receivers"]
        default = extension[0]  # the sweep's first point: the extension's defaults (exact, refine 1, CPU)
        error = subset_error(default, names, result.reference["flux_on_texels"], key="errors_under")
    if luxcore and error is not None:
        pseudo = {"seconds": default["seconds"], "errors": {"all": {"texel": {"rel_l1": error}}}}
        ratio = equal_error_ratio(pseudo, luxcore)
        ratio.update({"setting": f"{default['curve']}, {default['label']}", "receivers": names})
        if ratio["bound"]:
            ratio.update(extrapolate(luxcore, error))
            if ratio.get("extrapolated_seconds"):
                ratio["extrapolated_ratio"] = ratio["extrapolated_seconds"] / default["seconds"]
        result.ratios["luxcore"] = ratio
    lightsheet = time_at_error(extension, LIGHTSHEET["rel_l1"])
    result.ratios["lightsheet"] = {**LIGHTSHEET, "extension_seconds": lightsheet,
                                   "ratio": None if lightsheet is None else LIGHTSHEET["seconds"] / lightsheet}


def time_at_error(points, error, level="texel"):
    """Least seconds per frame among ``points`` whose rel-L1 is at most ``error`` (None: none is)."""
    ok = [p["seconds"] for p in points if p["errors"]["all"][level]["rel_l1"] <= error]
    return min(ok) if ok else None


def equal_error_ratio(point, curve, level="texel"):
    """Seconds per frame of ``curve`` (one method's points) at ``point``'s error over ``point``'s:
    interpolated log–log along the curve's lower envelope; where the curve never gets that low,
    a lower bound: its longest run's seconds (``bound`` true; ``other_best_error`` its least error)."""
    error, seconds = point["errors"]["all"][level]["rel_l1"], point["seconds"]
    ordered = sorted(curve, key=lambda p: p["seconds"])
    times = np.array([p["seconds"] for p in ordered])
    errors = np.minimum.accumulate(np.array([p["errors"]["all"][level]["rel_l1"] for p in ordered]))
    best = float(errors[-1])
    if best > error:
        return {"error": error, "extension_seconds": seconds, "other_seconds": float(times[-1]),
                "other_best_error": best, "ratio": float(times[-1]) / seconds, "bound": True}
    k = int(np.argmax(errors <= error))
    if k == 0:  # already at its first point: at most that long
        return {"error": error, "extension_seconds": seconds, "other_seconds": float(times[0]),
                "other_best_error": best, "ratio": float(times[0]) / seconds, "bound": False, "at_most": True}
    if errors[k] == errors[k - 1]:
        other = float(times[k])
    else:
        f = (math.log(error) - math.log(errors[k - 1])) / (math.log(errors[k]) - math.log(errors[k - 1]))
        other = float(math.exp(math.log(times[k - 1]) + f * (math.log(times[k]) - math.log(times[k - 1]))))
    return {"error": error, "extension_seconds": seconds, "other_seconds": other, "other_best_error": best,
            "ratio": other / seconds, "bound": False}


def extrapolate(curve, error, level="texel", last=3):
    """Where ``curve`` never reaches ``error``: the seconds its own trend would need, from a
    least-squares line through its last ``last`` points in log error against log seconds
    (``slope``; noise-limited light tracing falls as seconds^−½). Nothing when the curve does not
    fall (slope ≥ −0.05)."""
    ordered = sorted(curve, key=lambda p: p["seconds"])[-last:]
    if len(ordered) < 2:
        return {}
    x = np.log([p["seconds"] for p in ordered])
    y = np.log([max(p["errors"]["all"][level]["rel_l1"], 1e-12) for p in ordered])
    slope, intercept = np.polyfit(x, y, 1)
    if not slope < -0.05:
        return {"slope": float(slope)}
    return {"slope": float(slope), "extrapolated_seconds": float(math.exp((math.log(error) - intercept) / slope))}


# ---------------------------------------------------------------------- outputs
CSV_COLUMNS = ("method", "curve", "label", "seconds", "rel_l1_texel", "rmse_texel", "psnr_texel", "rel_l1_wide",
               "rmse_wide", "psnr_wide", "at_noise_floor_texel", "at_noise_floor_wide", "config")


def csv_text(result):
    """report.csv: one row per point (errors of all receivers together; RMSE in W/m², PSNR in dB)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for p in result.points:
        e = p["errors"]["all"]
        writer.writerow([p["method"], p["curve"], p["label"], f"{p['seconds']:.4f}",
                         *(f"{e[level][m]:.6g}" for level in ("texel", "wide") for m in ("rel_l1", "rmse", "psnr")),
                         int(not p["resolved"]["texel"]), int(not p["resolved"]["wide"]),
                         json.dumps(p["config"], sort_keys=True)])
    return buffer.getvalue()


def _error_cell(p, level, noise):
    value = p["errors"]["all"][level]["rel_l1"]
    return f"{value:.2%}" if p["resolved"][level] else f"≤ {RESOLVED * noise:.2%} (noise floor; {value:.2%})"


def _ratio_cell(value):
    return "" if value is None else f"{value:.3f}"


def markdown_text(result):
    """report.md: the table, the reference's noise, the recommendations and what Cycles could do."""
    ref = result.reference
    noise = ref.get("noise", {})
    n_texel, n_wide = noise.get("texel", {}).get("rel_l1", 0.0), noise.get("wide", {}).get("rel_l1", 0.0)
    size = ref.get("resolution", 0)
    lines = [f"# Error against run time: {os.path.basename(result.scene) or 'scene'}, frame {result.frame}", "",
             f"Water {result.water}, light {result.light}, receivers {', '.join(result.receivers)}; "
             f"{size}² texels per receiver; report ran {result.seconds:.0f} s of a "
             f"{result.settings.get('budget', 0):g} s budget.", "",
             f"**Reference**: {ref.get('photons', 0):.3g} photons in {ref.get('runs', 0)} independent runs "
             f"({ref.get('seconds', 0):.0f} s) through the scene's meshes ({ref.get('surface', '')} water, "
             f"{ref.get('normals', '')} normals); "
             f"its noise (expected rel-L1 of the mean): **{n_texel:.2%}** at the texels, **{n_wide:.2%}** through the "
             f"{WIDE}× box filter; RMSE {noise.get('texel', {}).get('rmse', 0):.3g} W/m² "
             f"(target {ref.get('target', 0):.2%}: "
             f"{'reached' if ref.get('reached') else 'not reached in the budget'}). "
             f"Errors within {RESOLVED:g}× of that are marked as at the noise floor. PSNR peak = the reference's "
             f"largest texel, {ref.get('peak_texel', 0):.3g} W/m².", "",
             f"Errors: all receivers together, area-weighted (the fraction of flux misplaced), at the texels and "
             f"through the {WIDE}×{WIDE}-texel box filter, on texels below the water's lowest point"
             + (" and, for the extension (transmitted + reflected light, as its bakes hold), above its highest "
                "point (the reference traces the reflected photons too; the peers, which add direct light there, "
                "and the equal-error ratios use the texels under the water only)"
                if ref.get("reflections") else "") + "; "
             "*flux / reference*: the light the method puts on those texels over the reference's.", "",
             "| method | setting | s/frame | rel-L1 texels | RMSE texels (W/m²) | PSNR texels (dB) | rel-L1 "
             f"{WIDE}× | PSNR {WIDE}× (dB) | flux / reference |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for p in sorted(result.points, key=lambda q: (q["curve"], q["seconds"])):
        e = p["errors"]["all"]
        lines.append(f"| {p['curve']} | {p['label']} | {p['seconds']:.3f} | {_error_cell(p, 'texel', n_texel)} | "
                     f"{e['texel']['rmse']:.3g} | {e['texel']['psnr']:.1f} | {_error_cell(p, 'wide', n_wide)} | "
                     f"{e['wide']['psnr']:.1f} | {_ratio_cell(p.get('flux_ratio'))} |")
    if result.skipped:
        lines += ["", "Skipped for the budget: " + "; ".join(f"{s['curve']} {s['label']}" for s in result.skipped)]
    rec = result.recommended
    if rec:
        lines += ["", "## Recommended"]
        for key in ("preview", "final"):
            r = rec[key]
            lines.append(f"- **{key}**: {r['curve']}, {r['label']}: {r['seconds']:.3f} s/frame, rel-L1 "
                         f"{r['rel_l1_texel']:.2%} at the texels, {r['rel_l1_wide']:.2%} through the {WIDE}× filter "
                         f"({r['rule']}).")
    lines += ["", "## Cycles"]
    for method, info in result.cycles.items():
        name = "MNEE shadow caustics" if method == "mnee" else "plain path tracing"
        lines.append(f"- {name}: " + (f"baked at {', '.join(map(str, info['samples']))} samples"
                                      + (f" ({info['stopped']})" if info.get("stopped") else "")
                                      if info.get("ran") else f"not run: {info['reason']}"))
    lux = result.luxcore
    if lux:
        lines += ["", "## LuxCore"]
        if lux.get("ran"):
            lines.append(f"- LuxCoreRender's light tracer (LIGHTCPU, pyluxcore, {lux['threads']} thread) on the "
                         f"exported scene, filmed onto {', '.join(lux['receivers'])} at "
                         f"{', '.join(f'{h:.3g}' for h in lux['halt_seconds'])} s a receiver"
                         + (f" ({lux['stopped']})" if lux.get("stopped") else "")
                         + "; its errors are over those receivers' texels only (docs/report.md says how the scene "
                           "is exported and where it differs from the extension's physics)")
            for name, why in lux.get("left_out", {}).items():
                lines.append(f"- left out: {name}: {why}")
        else:
            lines.append(f"- not run: {lux.get('reason', '')}")
    if result.ratios:
        lines += ["", "## Seconds per frame at equal error (recommended final setting)"]
        for key, r in result.ratios.items():
            if key == "luxcore":
                lines.append(_luxcore_ratio_line(r))
            elif key == "lightsheet":
                lines.append(f"- {r['note']}: " + (f"the extension reaches {r['rel_l1']:.1%} in "
                                                  f"{r['extension_seconds']:.3f} s: {r['ratio']:.0f}× less time"
                                                  if r["ratio"] else f"the extension does not reach {r['rel_l1']:.1%} "
                                                                     "here"))
            else:
                bound = "≥ " if r["bound"] else ""
                lines.append(f"- {key}: {bound}{r['ratio']:.1f}× the extension's {r['extension_seconds']:.3f} s at "
                             f"rel-L1 {r['error']:.2%}" + (f" (it got no lower than {r['other_best_error']:.2%} "
                                                           f"in up to {r['other_seconds']:.1f} s per frame)"
                                                           if r["bound"] else ""))
    for title, items in (("Notes", result.notes), ("Warnings", result.warnings)):
        if items:
            lines += ["", f"## {title}"] + [f"- {item}" for item in items]
    lines += ["", f"![error against run time]({result.plot or 'error_vs_time.png'})", ""]
    return "\n".join(lines)


def _luxcore_ratio_line(r):
    head = (f"- luxcore: at the extension's default ({r['setting']}: {r['extension_seconds']:.3f} s, rel-L1 "
            f"{r['error']:.2%} on {', '.join(r['receivers'])}) ")
    if r.get("at_most"):
        return head + (f"LuxCore is there at its first point already: at most {r['other_seconds']:.1f} s, "
                       f"**≤ {r['ratio']:.1f}×**")
    if not r["bound"]:
        return head + (f"LuxCore needs {r['other_seconds']:.1f} s: **{r['ratio']:.0f}×** (interpolated log–log between "
                       "the two halt times on its own curve that bracket that error)")
    text = head + (f"LuxCore got no lower than {r['other_best_error']:.2%} in {r['other_seconds']:.1f} s: "
                   f"**≥ {r['ratio']:.0f}×**")
    if r.get("extrapolated_seconds"):
        text += (f"; its own trend (error ∝ seconds^{r['slope']:.2f} through its last points) reaches it in "
                 f"~{r['extrapolated_seconds']:.0f} s: ~{r['extrapolated_ratio']:.0f}× (extrapolated)")
    return text


def plot_series(result):
    """(series, floors) for the plot: one (label, seconds, rel-L1 at the texels, point labels) per
    curve, its points in the order measured (the order of the swept setting: refinement, samples)."""
    curves = {}
    for p in result.points:
        curves.setdefault(p["curve"], []).append((p["seconds"], p["errors"]["all"]["texel"]["rel_l1"], p["label"]))
    series = [(name, [s for s, _, _ in pts], [e for _, e, _ in pts], [t for _, _, t in pts])
              for name, pts in curves.items()]
    noise = result.reference.get("noise", {}).get("texel", {}).get("rel_l1", 0.0)
    return series, [("reference noise", noise)] if noise > 0 else []


def write_plot(path, result, use_matplotlib=True):
    """error_vs_time.png: matplotlib where it is installed, else ``core.loglog_plot``; returns which."""
    series, floors = plot_series(result)
    title = f"{os.path.basename(result.scene) or 'scene'} frame {result.frame}: rel-L1 at the texels"
    if use_matplotlib:
        try:
            import matplotlib

            matplotlib.use("Agg")
            from matplotlib import pyplot
        except ImportError:
            use_matplotlib = False
    if not use_matplotlib:
        image = draw_loglog([s[:3] for s in series], floors, x_label="seconds per frame", y_label="rel-L1",
                            title=title)
        write_png(path, image)
        return "numpy"
    figure, axes = pyplot.subplots(figsize=(8, 5.5), dpi=110)
    for label, xs, ys, names in series:  # each curve in the order of its setting
        axes.loglog(xs, ys, marker="o", label=label)
        for x, y, name in zip(xs, ys, names):
            short = (name.replace(" samples", "").replace(" s a receiver", " s")
                     .replace(f"refine auto ({ADAPTIVE_REFINE_K})", "auto")
                     .replace("refine ", "K"))
            axes.annotate(short, (x, y), textcoords="offset points", xytext=(3, 3), fontsize=6, alpha=0.8)
    for label, y in floors:
        axes.axhline(y, color="grey", linestyle="--", label=label)
    axes.set_xlabel("seconds per frame")
    axes.set_ylabel(f"rel-L1 against the reference ({result.reference.get('resolution', '')}² texels)")
    axes.set_title(title)
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    folder = os.path.dirname(os.path.abspath(path))
    temporary = os.path.join(folder, f".tmp-{os.getpid()}-{os.path.basename(path)}")
    try:
        figure.savefig(temporary, format="png")
        os.replace(temporary, path)
    finally:
        pyplot.close(figure)
        if os.path.exists(temporary):
            os.unlink(temporary)
    return "matplotlib"


def write_outputs(out_dir, result):
    """Write report.csv, report.json, report.md and error_vs_time.png (each atomically)."""
    os.makedirs(out_dir, exist_ok=True)
    result.plot = "error_vs_time.png"
    drawn = write_plot(os.path.join(out_dir, result.plot), result)
    result.notes.append(f"plot drawn with {drawn}")
    write_text_atomic(os.path.join(out_dir, "report.csv"), csv_text(result))
    write_text_atomic(os.path.join(out_dir, "report.json"), json.dumps(plain(asdict(result), finite=True), indent=2))
    write_text_atomic(os.path.join(out_dir, "report.md"), markdown_text(result))


def summary_lines(data, limit=24):
    """Short lines of a report.json (a dict) for the panel: the reference's noise, the
    recommendations, then each point's seconds per frame and rel-L1 at the texels."""
    ref = data.get("reference", {})
    noise = ref.get("noise", {}).get("texel", {}).get("rel_l1", 0.0)
    lines = [f"Reference noise {noise:.2%} ({ref.get('photons', 0):.2g} photons, {ref.get('runs', 0)} runs)"]
    for key, r in data.get("recommended", {}).items():
        lines.append(f"{key.capitalize()}: {r['curve']}, {r['label']}: {r['seconds']:.2f} s, {r['rel_l1_texel']:.1%}")
    for p in sorted(data.get("points", []), key=lambda q: q["seconds"])[:limit]:
        rel = p["errors"]["all"]["texel"]["rel_l1"]
        floor = "" if p["resolved"]["texel"] else " (noise floor)"
        lines.append(f"{p['curve']}, {p['label']}: {p['seconds']:.2f} s, {rel:.1%}{floor}")
    return lines
