"""What one animation frame prepares once, for every view and UV target drawn from it.

``build_frame_state`` turns one frame's ``SceneData`` into a ``FrameState`` (numpy only):

1. the water's normals (``FrameOptions.normals``: Blender's, the mesh's custom split normals,
   or the cubic fit of ``core.normals``);
2. optional refinement of the water into K² sub-triangles over its PN patches
   (``core.refine``), everywhere or only where beams converge at the receivers;
3. the light's visibility at every water vertex past the occluders above the water
   (``core.shadows.vertex_light_visibility``; skipped where nothing overlaps the water in
   light space), as the beams' per-vertex light weights;
4. the beams, and the hierarchy of parent beams over the (refined) water mesh, updated;
5. hierarchical shadow culling (§3.4) of leaves shadowed beyond the tolerance S_min;
6. where an underwater object can shadow a receiver, each beam corner's refracted ray cast
   against the underwater objects (``core.shadows.refracted_reach``).

``passes`` records what ran and why the rest did not. ``addon.pipeline.prepare`` reads the
scene and calls it; tests and benchmarks build states from arrays (``FrameState.from_arrays``).
Drawing (camera views, the viewport, UV bakes) only reads a state; GPU passes keep its GPU
data (beam textures, receiver batches) in ``gpu``, created on first draw.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from .light.beams import BeamSet, build_beams
from .light.hierarchy import BeamHierarchy, CullResult
from .occlusion import shadows as shadow_casting
from .water import normals as water_normals_module
from .water import refine as refinement

SPAN_PAD = 1e-3  # m: receiver boxes grown so float32 height tests never clip a receiver


@dataclass
class FrameState:
    """One animation frame, ready to draw.

    frame: the animation frame number; scene: the ``SceneData`` (water space);
    beams: its ``BeamSet`` (q(z) = o + z·s stored once); hierarchy: the ``BeamHierarchy`` of
    the water mesh, updated for these beams down to ``z_bottom`` (m, the lowest receiver
    point less ``2·SPAN_PAD``); receiver_boxes: (B, 2, 3) the receivers' bounding boxes (m);
    warnings: what this frame found worth saying; reach: the underwater shadows
    (``shadows.RefractedReach`` of these beams against ``shadow_objects``: receivers first, in
    order, then occluders), None where no underwater object can shadow a receiver; passes:
    what each optional stage did (or why it did not run); mesh: the (refined) water mesh the
    beams came from (vertices, triangles, normals); gpu: GPU data of this state (set by
    ``gpu_backend.frame_gpu``); timing: seconds per stage of ``build_frame_state`` (``STAGES``,
    those that ran, in order).
    """

    frame: int
    scene: object
    beams: BeamSet
    hierarchy: BeamHierarchy
    receiver_boxes: np.ndarray
    z_bottom: float
    warnings: list = field(default_factory=list)
    reach: object = None
    passes: dict = field(default_factory=dict)
    mesh: object = None
    reflected: object = None  # the ``FrameState`` of the light the water reflects (``core.reflection``), or None
    medium: object = None  # ``core.medium.Medium`` the refracted light crosses (None: clear water)
    timing: dict = field(default_factory=dict)
    planner: object = field(default=None, repr=False, compare=False)
    gpu: object = field(default=None, repr=False, compare=False)
    # box-only queries the build answered: {boxes' bytes: (the BeamSet asked about, its CullResult)}
    answered: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def receivers(self):
        return self.scene.receivers if self.scene is not None else []

    @classmethod
    def from_arrays(cls, beams, receivers, frame=0, hierarchy=None, scene=None):
        """A state from a ``BeamSet`` and ``ReceiverMesh`` list, without Blender (tests, bench).

        hierarchy: a ``BeamHierarchy`` built for these beams (``for_beams``) to reuse, else one
        is built; either way it is updated here.
        """
        boxes = receiver_boxes(receivers)
        z_bottom = float(boxes[:, 0, 2].min()) - 2 * SPAN_PAD if len(boxes) else 0.0
        if hierarchy is None:
            hierarchy = BeamHierarchy.for_beams(beams)
        hierarchy.update(beams, z_bottom)
        if scene is None:
            scene = _ArraysScene(receivers)
        return cls(frame, scene, beams, hierarchy, boxes, z_bottom)

    @classmethod
    def for_beams(cls, beams):
        """A state holding only ``beams`` (no receivers, no hierarchy), e.g. for the gather alone."""
        return cls(0, _ArraysScene([]), beams, None, np.zeros((0, 2, 3)), 0.0)

    def cull(self, planes, hierarchical=None, boxes=None):
        """``CullResult`` of the beams that reach the receivers (or ``boxes``) inside the frustum
        ``planes`` (K, 4) (K = 0: no frustum), with the spans they are drawn over.

        hierarchical: True / False to choose; None (default): ``CullPlanner``'s cost model (the
        same beams and spans either way)."""
        boxes = self.receiver_boxes if boxes is None else boxes
        key = np.asarray(boxes, dtype=np.float64).tobytes() if not len(planes) else None
        if key in self.answered and self.answered[key][0] is self.beams:
            return self.answered[key][1]  # e.g. a bake of one receiver: the frame build's own query
        if hierarchical is None:
            if self.planner is None:
                self.planner = CullPlanner()
            hierarchical = self.planner.choose(self.hierarchy, len(self.beams), planes, boxes)
            self.passes["hierarchy"] = self.planner.record()
        return self.hierarchy.cull_and_clamp(planes, boxes, hierarchical=hierarchical, pad=SPAN_PAD)


# The hierarchy's cost model (µs; measured on the machine of docs/performance.md, 200² water):
# building a frame's parent beams (the levels) costs LEVELS_US_PER_BEAM a beam; a flat query
# tests every beam against every box (FLAT_US_PER_BEAM_BOX); a hierarchical one costs about
# HIERARCHICAL_SHARE of that (whole nodes decided at once; much less for small boxes and frusta).
LEVELS_US_PER_BEAM = 0.43
FLAT_US_PER_BEAM_BOX = 0.17
HIERARCHICAL_SHARE = 0.5


class CullPlanner:
    """Flat or hierarchical culling for each query of one frame (ski rental): a query with a
    frustum, or once the levels exist, goes through the hierarchy; a box-only query goes flat
    while the flat queries' predicted cost so far, this one included, stays below the levels'
    cost plus the hierarchical queries' (so a frame with a few box queries, e.g. a bake of one
    receiver, never builds the levels, and one with many pays at most about twice the best)."""

    def __init__(self):
        self.flat_us = 0.0
        self.counts = {"flat": 0, "hierarchical": 0}
        self.why = ""

    def choose(self, hierarchy, beams, planes, boxes):
        boxes = len(np.asarray(boxes).reshape(-1, 2, 3))
        flat = FLAT_US_PER_BEAM_BOX * beams * boxes
        levels = 0.0 if hierarchy.levels_built else LEVELS_US_PER_BEAM * beams
        if len(planes):
            use, self.why = True, "a frustum: hierarchical"
        elif hierarchy.levels_built:
            use, self.why = True, "the levels are built: hierarchical"
        else:
            use = self.flat_us + flat > levels + HIERARCHICAL_SHARE * flat
            self.why = (f"box queries: flat {1e-3 * (self.flat_us + flat):.1f} ms so far "
                        f"{'>' if use else '≤'} levels {1e-3 * levels:.1f} ms + hierarchical "
                        f"{1e-3 * HIERARCHICAL_SHARE * flat:.1f} ms")
        if not use:
            self.flat_us += flat
        self.counts["hierarchical" if use else "flat"] += 1
        return use

    def record(self):
        return {"queries": dict(self.counts), "last": self.why}


@dataclass
class _ArraysScene:
    receivers: list


@dataclass(frozen=True)
class FrameOptions:
    """What ``build_frame_state`` does beyond the beams (``addon.blender.settings.SceneSettings`` names).

    normals: ``mesh`` (Blender's vertex normals), ``split`` (the custom split normals where the
    mesh has them, else Blender's), ``cubic`` (the fit of ``core.normals``), ``auto`` (split
    where present, else cubic); refine: K ≥ 1 sub-beams a side; refine_adaptive: refine only
    where beams converge within the receivers' heights (K = 3 unless given); shadows: cast
    shadows; shadow_tolerance: S_min (1: no shadow culling); energy_cull: drop the dimmest beams
    holding together at most this fraction of the frame's flux (0: none; the light it takes is
    recorded in ``passes['energy_cull']`` and bounds the images' rel-L1 against keeping them).
    """

    normals: str = "auto"
    refine: int = 1
    refine_adaptive: bool = False
    shadows: bool = True
    shadow_tolerance: float = shadow_casting.S_MIN
    force: frozenset = frozenset()  # stages of ``core.plan.FORCEABLE`` run even where they change nothing
    energy_cull: float = 0.0

    @classmethod
    def from_settings(cls, settings):
        return cls(getattr(settings, "normals", "auto"), int(getattr(settings, "refine", 1)),
                   bool(getattr(settings, "refine_adaptive", False)), bool(getattr(settings, "shadows", True)),
                   float(getattr(settings, "shadow_tolerance", shadow_casting.S_MIN)),
                   frozenset(getattr(settings, "force", ())), float(getattr(settings, "energy_cull", 0.0)))


@dataclass
class BeamMesh:
    """The surface the beams are built from: vertices (V, 3) m, triangles (T, 3), unit normals (V, 3)."""

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray


def water_normals(water, method):
    """(V, 3) vertex normals of a ``WaterMesh`` by ``method`` (``FrameOptions.normals``) and the
    method that ran (``auto`` resolves to ``split`` or ``cubic``)."""
    if method == "auto":
        method = "split" if water.corner_normals is not None else "cubic"
    if method == "split" and water.corner_normals is not None:
        normals = water_normals_module.vertex_normals_from_corners(water.triangles, water.corner_normals,
                                                                   len(water.vertices))
        return normals, "split"
    if method == "cubic":
        return water_normals_module.estimate_normals(water.vertices, water.triangles, "cubic",
                                                     base_normals=water.normals,
                                                     cache=water_normals_module.TOPOLOGY_CACHE), "cubic"
    return water.normals, "mesh"


STAGES = ("normals", "refine", "visibility", "beams", "hierarchy", "shadow_cull", "unreached", "underwater")


class _Stopwatch:
    """Seconds per stage, each lap charged to the stage named (``FrameState.timing``)."""

    def __init__(self):
        self.timing = {}
        self.last = time.perf_counter()

    def lap(self, stage):
        now = time.perf_counter()
        self.timing[stage] = self.timing.get(stage, 0.0) + now - self.last
        self.last = now


def build_frame_state(data, options, frame, previous=None):
    """The ``FrameState`` of one frame's ``SceneData`` (see the module docstring).

    previous: the state of the frame before: its hierarchy is reused (and updated, so do not
    draw ``previous`` again) while the beam mesh keeps its topology and place. The state's
    ``timing`` holds the seconds of each stage (``STAGES``) that ran.
    """
    clock = _Stopwatch()
    water, light, passes = data.water, data.light, {}
    boxes = receiver_boxes(data.receivers)
    z_bottom = float(boxes[:, 0, 2].min()) - 2 * SPAN_PAD if len(boxes) else 0.0
    normals, passes["normals"] = water_normals(water, options.normals)
    mesh = BeamMesh(water.vertices, water.triangles, normals)
    clock.lap("normals")
    if options.refine > 1 or options.refine_adaptive:
        mesh, passes["refine"] = _refined(mesh, options, light, data.ior, boxes)
        clock.lap("refine")
    visibility = None
    if options.shadows:
        stats = {}
        casters = list(data.occluders) + [r for r in data.receivers if r.casts_shadows]
        forced = "light_visibility" in options.force
        visibility = shadow_casting.vertex_light_visibility(mesh.vertices, light, casters, stats, everywhere=forced)
        if not stats["overlapping"]:
            visibility = None
            passes["light_visibility"] = "skipped: no occluder overlaps the water in the light's view"
        else:
            passes["light_visibility"] = stats
        clock.lap("visibility")
    beams = build_beams(mesh.vertices, mesh.triangles, mesh.normals, light, data.ior, light_weights=visibility)
    if options.energy_cull > 0.0 and len(beams):
        beams, passes["energy_cull"] = energy_culled(beams, options.energy_cull)
    clock.lap("beams")
    hierarchy = _reusable_hierarchy(previous, mesh)
    if hierarchy is None:
        hierarchy = BeamHierarchy.build(mesh.vertices, mesh.triangles)
    hierarchy.update(beams, z_bottom, levels=False)  # the parent beams when a query needs them
    clock.lap("hierarchy")
    if visibility is not None and options.shadow_tolerance < 1.0 and len(beams):
        decision = shadow_cull_decision(beams, visibility, len(mesh.triangles), "shadow_cull" in options.force)
        if decision["run"]:
            cut = shadow_casting.shadow_cull(hierarchy, beams, visibility, options.shadow_tolerance, water=mesh)
            passes["shadow_cull"] = {**cut.stats, "cost_model": decision["why"]}
            if len(cut.culled):
                beams = beams.subset(cut.rows)
                hierarchy.update(beams, z_bottom, levels=False)
        else:
            passes["shadow_cull"] = "skipped: " + decision["why"]
        clock.lap("shadow_cull")
    elif options.shadows:
        passes["shadow_cull"] = "skipped: " + ("S_min = 1 culls nothing" if visibility is not None
                                               else "no occluder shadows the water")
    planner = CullPlanner()
    answered = {}
    if len(beams) and len(boxes):
        beams, passes["unreached"], every = _drop_unreached(beams, hierarchy, boxes, z_bottom,
                                                            "unreached" in options.force, planner)
        passes["hierarchy"] = planner.record()
        answered[boxes.tobytes()] = (beams, every)  # the query for these beams (one receiver: its own)
        clock.lap("unreached")
    reach = None
    if options.shadows:
        objects = list(data.receivers) + list(data.occluders)  # ids: receivers first (virtual ones block nothing)
        objects = [o if getattr(o, "casts_shadows", True) else np.zeros((0, 3, 3)) for o in objects]
        if "underwater" in options.force or underwater_shadows_possible(objects, beams.flat_direction,
                                                                         float(water.vertices[:, 2].max())):
            stats = {}
            reach = shadow_casting.refracted_reach(beams, objects, stats)
            passes["underwater_shadows"] = stats
        else:
            passes["underwater_shadows"] = "skipped: no underwater object lies between the water and another"
        clock.lap("underwater")
    return FrameState(frame, data, beams, hierarchy, boxes, z_bottom, warnings=list(data.warnings), reach=reach,
                      passes=passes, mesh=mesh, timing=clock.timing, planner=planner, answered=answered)


# The cost model of shadow culling (µs; measured on the 2-core machine of docs/performance.md with
# ``./dev bench shadows``, numpy, one frame state): culling walks every water triangle (its
# leaf's shadowed area) and, when it culls, updates the hierarchy for the beams kept; what it
# saves downstream is at most the work of the beams it drops, and it drops only partly lit
# beams (wholly shadowed ones are dropped when built) of leaves shadowed beyond S_min.
CULL_US_PER_TRIANGLE = 0.16
UPDATE_US_PER_BEAM = 0.25
DOWNSTREAM_US_PER_BEAM = 5.0  # a beam's share of the default bake (exact integration) or the GPU beam pass
CULLED_SHARE_OF_PARTLY_LIT = 0.25  # measured: culled beams / partly lit beams at S_min 0.65 (demo pool)


def shadow_cull_decision(beams, visibility, triangles, forced=False, downstream_us=DOWNSTREAM_US_PER_BEAM):
    """Whether hierarchical shadow culling is predicted to save more than it costs this frame.

    beams: the frame's ``BeamSet``; visibility (V,) the water vertices' light visibility;
    triangles: the water triangles culling walks. Predicted cost: CULL_US_PER_TRIANGLE per
    triangle + UPDATE_US_PER_BEAM per beam; predicted saving: downstream_us per beam it is
    expected to drop (CULLED_SHARE_OF_PARTLY_LIT of the partly lit beams, the only ones it can
    drop). Returns {"run", "why", "partly_lit", "predicted_cost_ms", "predicted_saving_ms"};
    ``forced`` runs it whatever the model says.
    """
    ids = beams.vertex_ids
    shaded = np.asarray(visibility) < 1.0  # per vertex; a beam is partly lit where any corner is shaded
    partly = 0
    if len(ids) and shaded.any():
        partly = int(np.count_nonzero(shaded[ids[:, 0]] | shaded[ids[:, 1]] | shaded[ids[:, 2]]))
    cost = 1e-3 * (CULL_US_PER_TRIANGLE * triangles + UPDATE_US_PER_BEAM * len(ids))
    saving = 1e-3 * downstream_us * CULLED_SHARE_OF_PARTLY_LIT * partly
    run = forced or saving > cost
    why = (f"cost model: {partly} partly lit beams, predicted saving {saving:.1f} ms "
           f"{'>' if saving > cost else '≤'} predicted cost {cost:.1f} ms" + (" (forced)" if forced else ""))
    return {"run": run, "why": why, "partly_lit": partly, "predicted_cost_ms": round(cost, 3),
            "predicted_saving_ms": round(saving, 3)}


def energy_culled(beams, fraction):
    """``beams`` without the dimmest ones that hold together at most ``fraction`` of their total
    flux (ties broken by row), and what was dropped: the count and the flux (W per unit colour;
    the light every receiver loses is at most this, so an image's rel-L1 against keeping them is
    at most ``flux_dropped`` over the flux that lands on it)."""
    power = np.asarray(beams.power, dtype=np.float64)
    order = np.argsort(power, kind="stable")
    dropped = int(np.searchsorted(np.cumsum(power[order]), fraction * power.sum(), side="right"))
    keep = np.ones(len(power), dtype=bool)
    keep[order[:dropped]] = False
    lost = float(power[order[:dropped]].sum())
    return beams.subset(np.flatnonzero(keep)), {
        "fraction": fraction, "beams_dropped": dropped, "beams_kept": len(power) - dropped, "flux_dropped": lost,
        "flux_dropped_fraction": lost / max(float(power.sum()), 1e-300)}


def _drop_unreached(beams, hierarchy, boxes, z_bottom, forced, planner=None):
    """Beams whose parent beams reach no receiver's box lit nothing any receiver shows: dropped
    (and the hierarchy updated for the rest) unless ``forced``. Returns (beams, what happened,
    the query's ``CullResult`` for the beams returned: every one of them, with its span)."""
    hierarchical = True if planner is None else planner.choose(hierarchy, len(beams), (), boxes)
    result = hierarchy.cull_and_clamp((), boxes, hierarchical=hierarchical, pad=SPAN_PAD)
    ordered = bool(np.all(result.rows[1:] > result.rows[:-1]))  # a flat query's rows come sorted
    order = slice(None) if ordered else np.argsort(result.rows, kind="stable")
    rows = result.rows[order]
    if forced:
        return beams, f"forced: {len(beams) - len(rows)} beams that reach no receiver kept", result
    if len(rows) == len(beams):
        return beams, "every beam reaches a receiver", result
    kept = beams.subset(rows)
    hierarchy.update(kept, z_bottom, levels=False)
    # kept beam i is beam rows[i]: the same box test and span
    again = CullResult(np.arange(len(rows)), result.z_lo[order], result.z_hi[order], dict(result.stats))
    return kept, {"dropped": len(beams) - len(rows), "kept": len(rows)}, again


def _refined(mesh, options, light, ior, boxes):
    k = options.refine if options.refine > 1 else 3
    select = None
    if options.refine_adaptive and len(boxes):
        select = refinement.refinement_selection(mesh.vertices, mesh.triangles, mesh.normals, light, ior,
                                                 float(boxes[:, 0, 2].min()), float(boxes[:, 1, 2].max()))
    vertices, triangles, normals, _ = refinement.refine_mesh(mesh.vertices, mesh.triangles, mesh.normals, k, select)
    chosen = len(mesh.triangles) if select is None else int(np.count_nonzero(select))
    return BeamMesh(vertices, triangles, normals), {"k": k, "adaptive": options.refine_adaptive,
                                                    "triangles_refined": chosen, "triangles": len(triangles)}


def underwater_shadows_possible(objects, flat_direction, z_top):
    """True when one of ``objects`` (receivers and occluders: ``positions`` (T, 3, 3) or
    ``vertices``/``triangles``) may stand between the water and another along the light: their
    boxes, sheared along the flat-water refraction direction, overlap, and the first reaches
    above the second's lowest point, below the water's top ``z_top`` (m)."""
    shear = np.asarray(flat_direction[:2], dtype=np.float64) / min(float(flat_direction[2]), -1e-6)
    boxes = []
    for obj in objects:
        p = shadow_casting.occluder_triangles([obj]).reshape(-1, 3)
        p = p[p[:, 2] <= z_top]
        if len(p):
            uv = p[:, :2] - p[:, 2:3] * shear
            boxes.append((uv.min(axis=0), uv.max(axis=0), p[:, 2].min(), p[:, 2].max()))
    for a, (lo_a, hi_a, _, top_a) in enumerate(boxes):
        for b, (lo_b, hi_b, bottom_b, _) in enumerate(boxes):  # a handful of objects
            if a != b and top_a > bottom_b and np.all(lo_a <= hi_b) and np.all(lo_b <= hi_a):
                return True
    return False


def _reusable_hierarchy(previous, mesh):
    """The previous frame's hierarchy when it still serves: the same beam mesh topology and xy
    bounds within a leaf of where it was built (its leaves are only a grouping: culling stays
    exact either way, only slower when stale)."""
    if previous is None or previous.hierarchy is None or previous.mesh is None:
        return None
    hierarchy, before = previous.hierarchy, previous.mesh
    if len(before.vertices) != len(mesh.vertices) or len(before.triangles) != len(mesh.triangles):
        return None
    xy = mesh.vertices[:, :2]
    leaf = (hierarchy.bounds[1] - hierarchy.bounds[0]) / (np.array(hierarchy.buckets) << hierarchy.depth)
    moved = np.abs(np.stack([xy.min(axis=0), xy.max(axis=0)]) - hierarchy.bounds)
    return hierarchy if np.all(moved <= leaf) else None


def receiver_boxes(receivers):
    """Axis-aligned bounding boxes (B, 2, 3) of the receivers in water space, m."""
    if not receivers:
        return np.zeros((0, 2, 3))
    return np.stack([np.stack([r.positions.reshape(-1, 3).min(axis=0), r.positions.reshape(-1, 3).max(axis=0)])
                     for r in receivers])
