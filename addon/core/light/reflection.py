"""Reflected caustics: the light the water mirrors onto walls, hulls and ceilings above it.

PHYSICS.md, "Reflected beams". At a water vertex with unit normal n (air side) and light
travelling along v = −l, the reflected ray is r = v − 2(v·n)n = −l + 2(l·n)n and carries the
Fresnel reflectance R = 1 − T (the unpolarised formula of ``optics``). A water triangle's
reflected beam carries Φ_r = mean over corners of Eᵢ·Rᵢ·max(0, lᵢ·A) (W per unit light colour;
S·R̄·max(0, l·A) under a sun), upward; radiance stays in air, so there is no η². Transmitted plus
reflected flux is the flux the light brings to the triangle (``flux_split``).

**Mirror space.** Reflect water space about its mean plane z = 0: (x, y, z) → (x, y, −z). A
reflected ray going up from p along r becomes a ray going down from p' = (p.x, p.y, −p.z) along
r' = (r.x, r.y, −r.z), and a receiver above the water becomes one below it (positions and normals
mirrored, corner order reversed so that each triangle's area vector stays on the side of its
normals: a mirror flips handedness). The mirror is an isometry, so every distance, angle, area and
flux is kept, and the whole downward machinery (``BeamSet`` q(z) = o + z·s, the hierarchy, culling,
the exact footprint integration of ``footprints``, the point kernel, underwater shadows) applies
unchanged to the mirrored beams and receivers. The beams' xy footprint at the water is the same as
the refracted beams' (a mirror in z leaves xy alone), so no beam winding changes. The light itself
is unchanged in mirror space: a sun's reflected light through flat water travels along r'_flat = the
sun's own direction, and a lamp's reflection comes from its mirror image, which mirror space maps
back onto the lamp.

**What reaches what.** A footprint keeps only rays that meet a receiver plane from its front with the
water point in front of the plane, so every hit lies at t ≥ 0 along the ray from its water point:
a reflected ray lands only *above* the water point it left, a refracted ray only below it. A receiver
crossing the water line therefore gets reflected light above the water surface and refracted light
below it, each from its own state; on flat water the line is exact (z = 0), on waves the two
overlap only within the wave's height band. Receivers are kept whole and in their order in the
mirrored state (indices match the transmitted state's, and texel patch areas are the whole
receiver's), so a texel straddling the water line holds (reflected flux)/(its whole patch).

Not modelled: reflected light that would go back down into the water (r.z < ``MIN_UPWARD``: steep
waves under a low sun; dropped, as ``build_beams`` drops grazing refraction), light reflected from
the underside of the surface (total internal reflection under water), reflected rays re-hitting
the water (a wave shadowing its own reflection), and a second bounce.
"""

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..frame_state import SPAN_PAD, BeamMesh, FrameState, receiver_boxes, underwater_shadows_possible
from ..mesh import triangle_area_vectors
from ..occlusion import shadows as shadow_casting
from ..receivers.footprints import integrate_texels
from ..scene_data import OccluderMesh, ReceiverMesh, SceneData, WaterMesh
from .beams import MIN_DOWNWARD, BeamSet, canonical_vertex_ids
from .hierarchy import BeamHierarchy
from .optics import fresnel_transmittance

# Reflected directions shallower than this (r.z, real space) do not rise into the air in any useful
# distance, or go back into the water; their beams are dropped (as ``beams.MIN_DOWNWARD``).
MIN_UPWARD = MIN_DOWNWARD
_MIRROR = np.array([1.0, 1.0, -1.0])


class Reflection(NamedTuple):
    """Light reflected off the water: unit ``directions`` r (..., 3) in real water space (r.z > 0
    for light leaving the water upward), ``cos_incidence`` cos θᵢ in [0, 1] (...) and the unpolarised
    Fresnel ``reflectance`` R in [0, 1] (...): 1 − T where lit, 0 where the normal faces away."""

    directions: np.ndarray
    cos_incidence: np.ndarray
    reflectance: np.ndarray


def reflect_off_water(to_light, normals, ior):
    """Reflect light arriving from ``to_light`` (..., 3, unit vectors *to* the light) off surfaces
    with unit air-side ``normals`` (..., 3) of water of index ``ior`` (air 1): a ``Reflection``.

    r = −l + 2(l·n)n (unit: normalised again against rounding). R = 1 − T with T
    ``optics.fresnel_transmittance`` at cos θₜ from Snell's law, so R + T = 1 exactly where lit;
    grazing light (cos θᵢ → 0) gives R → 1 and r → −l (the light skims on), finite. Where cos θᵢ ≤ 0 (the
    vertex faces away from the light) R = 0 and r is meaningless (finite)."""
    to_light = np.asarray(to_light, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    eta = 1.0 / float(ior)
    cos_raw = np.sum(to_light * normals, axis=-1)
    cos_i = np.clip(cos_raw, 0.0, 1.0)
    directions = -to_light + (2.0 * cos_raw)[..., None] * normals
    length = np.linalg.norm(directions, axis=-1, keepdims=True)
    directions = directions / np.maximum(length, 1e-300)
    cos_t = np.sqrt(np.maximum(1.0 - eta * eta * (1.0 - cos_i * cos_i), 0.0))
    reflectance = 1.0 - fresnel_transmittance(cos_i, cos_t, ior)
    reflectance = np.where(cos_raw > 0.0, np.clip(reflectance, 0.0, 1.0), 0.0)
    return Reflection(directions, cos_i, reflectance)


def mirror_points(points):
    """Points (..., 3) reflected about the water's mean plane z = 0 (m)."""
    return np.asarray(points, dtype=np.float64) * _MIRROR


mirror_vectors = mirror_points  # directions and normals mirror the same way (z → −z)


@dataclass
class FluxSplit:
    """Per water triangle (as ``build_beams`` orients the mesh), per unit light colour, W:
    ``incident`` mean over corners of Eᵢ·[lit]·max(0, lᵢ·A) (the light reaching the triangle: a
    corner whose smooth normal faces away from the light, or a light at or below the horizon,
    brings nothing), ``transmitted`` the refracted beam's Φ (``build_beams`` before it drops
    grazing beams), ``reflected`` the reflected beam's Φ_r (``reflected_beams`` before dropping)."""

    incident: np.ndarray
    transmitted: np.ndarray
    reflected: np.ndarray


def _oriented(vertices, triangles, normals):
    """The mesh as ``build_beams`` sees it: faces turned up as a whole, normals up as a whole."""
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64)
    area_vectors = triangle_area_vectors(vertices, triangles)
    if area_vectors[:, 2].sum() < 0.0:
        triangles = triangles[:, ::-1]
        area_vectors = -area_vectors
    if len(normals) and normals[:, 2].mean() < 0.0:
        normals = -normals
    return vertices, triangles, normals, area_vectors


def _corner_flux(light, vertices, triangles, normals, area_vectors, ior, light_weights):
    """(the vertices' ``Reflection``, the light at each triangle corner (T, 3) Eᵢ·[lᵢ.z > 0]·wᵢ·max(0, lᵢ·A), W)."""
    to_light, irradiance = light.incident(vertices)
    irradiance = np.where(to_light[:, 2] > 0.0, irradiance, 0.0)  # at or below the horizon: nothing
    if light_weights is not None:
        irradiance = irradiance * np.asarray(light_weights, dtype=np.float64)
    reflection = reflect_off_water(to_light, normals, ior)
    corner = irradiance[triangles] * np.maximum(0.0, np.einsum("tcj,tj->tc", to_light[triangles], area_vectors))
    return reflection, corner


def flux_split(vertices, triangles, normals, light, ior, light_weights=None):
    """``FluxSplit`` of a water mesh (arguments as ``beams.build_beams``): per triangle the light it
    receives, the part refracted into the water and the part reflected; transmitted + reflected =
    incident to rounding (T + R = 1 at every lit corner)."""
    vertices, triangles, normals, area_vectors = _oriented(vertices, triangles, normals)
    reflection, corner = _corner_flux(light, vertices, triangles, normals, area_vectors, ior, light_weights)
    lit = reflection.cos_incidence > 0.0  # cos θᵢ > 0: the corner faces the light
    reflectance = reflection.reflectance[triangles]
    transmittance = np.where(lit, 1.0 - reflection.reflectance, 0.0)[triangles]
    return FluxSplit((corner * lit[triangles]).mean(axis=1), (corner * transmittance).mean(axis=1),
                     (corner * reflectance).mean(axis=1))


def reflected_beams(vertices, triangles, normals, light, ior, light_weights=None):
    """The reflected beams of a water mesh lit by ``light``, as a ``BeamSet`` **in mirror space**.

    Arguments as ``beams.build_beams`` (water space, m; normals (V, 3) smooth unit normals;
    light_weights (V,) the light's visibility at each vertex). Each kept triangle's beam has top
    p' = mirrored pᵢ, directions r'ᵢ = mirrored rᵢ (r'.z < 0), power Φ_r = mean over corners of
    Eᵢ·Rᵢ·max(0, lᵢ·A) (W per unit colour) and the same vertex ids ``build_beams`` would give.
    Dropped: beams with no flux, zero area, or a corner whose reflected ray rises less than
    ``MIN_UPWARD`` (it stays near or goes back into the water). ``flat_direction``: the mirrored
    reflection through flat water at the origin (a sun: its own direction; (0, 0, −1) when the
    light is at or below the horizon, where no beam exists anyway).
    """
    vertices, triangles, normals, area_vectors = _oriented(vertices, triangles, normals)
    reflection, corner = _corner_flux(light, vertices, triangles, normals, area_vectors, ior, light_weights)
    power = (corner * reflection.reflectance[triangles]).mean(axis=1)
    directions = reflection.directions[triangles]
    area = np.linalg.norm(area_vectors, axis=1)
    keep = (power > 0.0) & (area > 0.0) & np.all(directions[:, :, 2] > MIN_UPWARD, axis=1)
    ids = canonical_vertex_ids(vertices, normals)[triangles[keep]]
    return BeamSet(mirror_points(vertices[triangles][keep]), mirror_vectors(directions[keep]), power[keep],
                   np.asarray(light.colour, dtype=np.float64), ids, flat_reflection(light))


def flat_reflection(light):
    """(3,) the mirror-space direction r' of ``light`` reflected by flat water (normal +z) at the
    origin; (0, 0, −1) when the light there is at or below the horizon."""
    to_light = light.incident(np.zeros((1, 3))).to_light[0]
    if not to_light[2] > MIN_UPWARD:
        return np.array([0.0, 0.0, -1.0])
    return mirror_vectors(-to_light + 2.0 * to_light[2] * np.array([0.0, 0.0, 1.0]))


def mirror_receiver(receiver):
    """A ``ReceiverMesh`` in mirror space: corners mirrored and their order reversed (uv, positions
    and normals together, so area vectors stay on the normals' side); name, albedo, casts_shadows kept."""
    return ReceiverMesh(receiver.name, np.asarray(receiver.uv, dtype=np.float64)[:, ::-1],
                        mirror_points(receiver.positions)[:, ::-1], mirror_vectors(receiver.normals)[:, ::-1],
                        receiver.albedo, receiver.casts_shadows)


def mirror_occluder(occluder):
    """An ``OccluderMesh`` in mirror space (vertices mirrored, triangles reversed)."""
    return OccluderMesh(occluder.name, mirror_points(occluder.vertices),
                        np.asarray(occluder.triangles, dtype=np.int64)[:, ::-1])


def receivers_above_water(data):
    """Indices of ``data.receivers`` (a ``SceneData``) that reflected light can reach: some corner
    above the water's lowest vertex (water space). None of them: the planner leaves reflections out."""
    if not len(data.water.vertices):
        return []
    low = float(np.min(np.asarray(data.water.vertices)[:, 2]))
    return [k for k, r in enumerate(data.receivers) if len(r.positions) and float(np.max(r.positions[..., 2])) > low]


def reflections_plan(data, enabled=True):
    """(run, why) for the frame's planner record: whether to build the reflected state of ``data``
    (a real-space ``SceneData``) and why. ``enabled``: the ``reflections`` setting. Skipped when off,
    when the light reaches the water from at or below the horizon everywhere, or when no receiver
    reaches above the water's lowest point (``receivers_above_water``)."""
    if not enabled:
        return False, "skipped: reflections are off"
    vertices = np.asarray(data.water.vertices, dtype=np.float64)
    if not len(vertices):
        return False, "skipped: the water has no vertices"
    if not np.any(data.light.incident(vertices).to_light[:, 2] > 0.0):
        return False, "skipped: the light reaches the water from at or below the horizon"
    above = receivers_above_water(data)
    if not above:
        return False, "skipped: no receiver reaches above the water"
    return True, "receivers above the water: " + ", ".join(data.receivers[k].name for k in above)


@dataclass
class MirroredScene(SceneData):
    """A ``SceneData`` in mirror space (the light unchanged; see the module docstring).
    ``source``: the real-space ``SceneData`` it mirrors."""

    source: object = field(default=None, repr=False)

    def light_flat_direction(self):
        """(3,) the mirrored flat-water reflection (``flat_reflection``)."""
        return flat_reflection(self.light)


def mirror_scene(data):
    """The ``MirroredScene`` of a real-space ``SceneData``: water, receivers (all, in order) and
    occluders mirrored; ``projected`` left empty (the projector map is a transmitted-light plane)."""
    water = data.water
    corner_normals = None if water.corner_normals is None else mirror_vectors(water.corner_normals)[:, ::-1]
    mirrored_water = WaterMesh(water.name, mirror_points(water.vertices),
                               np.asarray(water.triangles, dtype=np.int64)[:, ::-1],
                               mirror_vectors(water.normals), corner_normals)
    return MirroredScene(data.space, mirrored_water, [mirror_receiver(r) for r in data.receivers], data.light,
                         data.ior, list(data.warnings), [mirror_occluder(o) for o in data.occluders], [],
                         data.light_name, source=data)


def reflected_frame_state(data, normals=None, frame=0, mesh=None, light_weights=None, shadows=True, previous=None):
    """A drawable ``FrameState`` of the reflected light of one frame, in mirror space.

    data: the frame's real-space ``SceneData``. The beams come from ``mesh`` when given (the
    transmitted state's ``state.mesh``: the same normals and refinement, so the two agree per
    triangle), else from ``data.water`` with ``normals`` (V, 3) (default: the mesh's own).
    light_weights (V,): the light's visibility at the mesh's vertices; None with ``shadows``: cast
    here as ``build_frame_state`` does (``shadows.vertex_light_visibility`` past the occluders and
    the shadow-casting receivers). With ``shadows`` the reflected rays are also cast against the
    mirrored receivers and occluders (``shadows.refracted_reach``), so a hull or a post above the
    water shadows the reflected caustic behind it. No hierarchical shadow culling, no adaptive
    refinement (pass a refined ``mesh``).

    The state's ``scene`` is a ``MirroredScene``: ``state.receivers`` are ``data.receivers`` in the
    same order, mirrored, so ``pipeline.draw_uv(state, index, ...)`` bakes receiver ``index``'s
    reflected caustic straight into its own UV space (UVs are not mirrored). ``passes`` says what
    ran; beams that reach no receiver are dropped. previous: the reflected state of the frame
    before, whose hierarchy is reused (and updated: do not draw ``previous`` again) while the mesh
    keeps its topology and its xy bounds within a leaf.
    """
    passes = {}
    if mesh is None:
        water = data.water
        mesh = BeamMesh(water.vertices, water.triangles, water.normals if normals is None else normals)
    if light_weights is None and shadows:
        stats = {}
        casters = list(data.occluders) + [r for r in data.receivers if r.casts_shadows]
        light_weights = shadow_casting.vertex_light_visibility(mesh.vertices, data.light, casters, stats)
        if not stats["overlapping"]:
            light_weights = None
            passes["light_visibility"] = "skipped: no occluder overlaps the water in the light's view"
        else:
            passes["light_visibility"] = stats
    beams = reflected_beams(mesh.vertices, mesh.triangles, mesh.normals, data.light, data.ior, light_weights)
    scene = mirror_scene(data)
    mirrored_mesh = BeamMesh(mirror_points(mesh.vertices), np.asarray(mesh.triangles, dtype=np.int64)[:, ::-1],
                             mirror_vectors(mesh.normals))
    boxes = receiver_boxes(scene.receivers)
    z_bottom = float(boxes[:, 0, 2].min()) - 2 * SPAN_PAD if len(boxes) else 0.0
    hierarchy = _reusable_hierarchy(previous, mirrored_mesh)
    if hierarchy is None:
        hierarchy = BeamHierarchy.build(mirrored_mesh.vertices, mirrored_mesh.triangles)
    hierarchy.update(beams, z_bottom)
    if len(beams) and len(boxes):
        rows = np.sort(hierarchy.cull_and_clamp((), boxes, pad=SPAN_PAD).rows)
        if len(rows) < len(beams):
            passes["unreached"] = {"dropped": len(beams) - len(rows), "kept": len(rows)}
            beams = beams.subset(rows)
            hierarchy.update(beams, z_bottom)
        else:
            passes["unreached"] = "every beam reaches a receiver"
    reach = None
    if shadows and len(beams):
        objects = list(scene.receivers) + list(scene.occluders)
        objects = [o if getattr(o, "casts_shadows", True) else np.zeros((0, 3, 3)) for o in objects]
        top = float(mirrored_mesh.vertices[:, 2].max()) if len(mirrored_mesh.vertices) else 0.0
        if underwater_shadows_possible(objects, beams.flat_direction, top):
            stats = {}
            reach = shadow_casting.refracted_reach(beams, objects, stats)
            passes["reflected_shadows"] = stats
        else:
            passes["reflected_shadows"] = "skipped: no object above the water lies between the water and another"
    passes["reflections"] = {"beams": len(beams), "flux_w": float(beams.power.sum())}
    return FrameState(frame, scene, beams, hierarchy, boxes, z_bottom, warnings=[], reach=reach, passes=passes,
                      mesh=mirrored_mesh)


def _reusable_hierarchy(previous, mesh):
    """``previous.hierarchy`` when it serves ``mesh`` (a ``BeamMesh``): the same vertex and triangle
    counts and xy bounds within a leaf of where it was built (leaves only group beams: culling stays
    exact either way), else None. The rule of ``frame_state.build_frame_state``."""
    hierarchy = None if previous is None else previous.hierarchy
    if hierarchy is None or not hierarchy.fits(mesh.vertices, mesh.triangles) or not len(mesh.vertices):
        return None
    xy = mesh.vertices[:, :2]
    leaf = (hierarchy.bounds[1] - hierarchy.bounds[0]) / (np.array(hierarchy.buckets) << hierarchy.depth)
    moved = np.abs(np.stack([xy.min(axis=0), xy.max(axis=0)]) - hierarchy.bounds)
    return hierarchy if np.all(moved <= leaf) else None


def reflected_texels(state, index, resolution):
    """The box-filtered reflected bake of receiver ``index`` of a ``reflected_frame_state``, on the
    CPU (what ``pipeline.draw_uv(state, index, resolution)`` computes with ``integration='exact'``,
    numpy only): a ``footprints.TexelIntegral`` per unit light colour (irradiance W/m², row v = 0
    first). Multiply ``irradiance`` by ``state.beams.colour`` for RGB."""
    receiver = state.receivers[index]
    rows = np.sort(state.cull((), boxes=state.receiver_boxes[index:index + 1]).rows)
    blocked = None if state.reach is None else state.reach.corner_heights(rows, index)
    return integrate_texels(state.beams.subset(rows), receiver.uv, receiver.positions, receiver.normals,
                            resolution, resolution, blocked_below=blocked)


def reflected_rgb(state, index, resolution):
    """(resolution, resolution, 3) RGB reflected irradiance (W/m²) of receiver ``index`` (CPU exact),
    ready to add to the transmitted image of the same receiver."""
    result = reflected_texels(state, index, resolution)
    return (result.irradiance[:, None] * np.asarray(state.beams.colour, dtype=np.float64)).reshape(
        resolution, resolution, 3)


def bake_reflected(state_or_data, index, resolution, **options):
    """(resolution, resolution, 3) RGB reflected irradiance (W/m², row v = 0 first) of receiver
    ``index``, CPU exact: from a ``reflected_frame_state`` or from a real-space ``SceneData`` (its
    reflected state built with ``options``, the keywords of ``reflected_frame_state``)."""
    state = state_or_data if isinstance(state_or_data, FrameState) else reflected_frame_state(state_or_data,
                                                                                                **options)
    return reflected_rgb(state, index, resolution)
