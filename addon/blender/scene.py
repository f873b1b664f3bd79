"""The only place that reads Blender data: roles, evaluated meshes, the light.

Everything leaves here as numpy arrays in water space (``core.scene_data.SceneData``),
checked, with errors that name the object and the problem.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import CausticInputError
from ..core.light.lights import Light
from ..core.mesh import require_finite, triangle_area_vectors
from ..core.scene_data import OccluderMesh, ReceiverMesh, SceneData, WaterMesh
from ..core.water.medium import medium_from_material
from ..core.water.water_space import WaterSpace

LIGHT_KINDS = ("SUN", "POINT", "SPOT")
# m: every point of the water and the receivers lies within this of the water's centre
# (farther, float32 on the GPU loses the scene: 10⁶ m keeps 6 cm and squares far from overflow).
MAX_DISTANCE = 1e6


OK, WARNING, ERROR = "OK", "WARNING", "ERROR"
TRANSMISSIVE = 0.5  # a Principled BSDF with at least this Transmission Weight makes its object water


def object_role(obj):
    """The object's Caustic Role, ``AUTO`` when the extension's property is absent."""
    settings = getattr(obj, "caustic_volumes", None)
    return settings.role if settings is not None else "AUTO"


@dataclass
class Finding:
    """Why an object plays its part (or what is wrong): ``role`` (Water, Light, Receiver, Occluder,
    Scene), the object's name ('' for none), ``level`` (OK, WARNING, ERROR) and a one-line ``reason``."""

    role: str
    name: str
    level: str
    reason: str


@dataclass
class Roles:
    """Which Blender objects play which part, and why (``findings``, one per object considered).

    occluders: the other meshes that cast shadows (Caustic Role *Occluder*, or any other renderable
    mesh not set to *Ignore*: above the water, piercing it, or under it without a UV map);
    projected: receivers without UVs, lit by the projector map; ior: the water material's IOR
    (None where it has none); warnings: what auto-detection skipped or doubts.
    """

    water: object
    receivers: list
    light: object
    warnings: list = field(default_factory=list)
    occluders: list = field(default_factory=list)
    projected: list = field(default_factory=list)
    ior: float = None
    findings: list = field(default_factory=list)
    medium: object = None  # ``core.medium.Medium`` of the water material's volume (None: it has none)


@dataclass
class RolePick:
    """What ``pick_roles`` found: every ``finding``, the ``roles`` (None when an ``error`` stops it)
    and the first ``error`` (a ``CausticInputError``), if any."""

    findings: list
    roles: Roles = None
    error: CausticInputError = None


def resolve_roles(scene, water=None, receivers=None, light=None, projector=False):
    """The ``Roles`` of ``scene`` (``pick_roles``); raises its first error."""
    pick = pick_roles(scene, water, receivers, light, projector)
    if pick.error is not None:
        raise pick.error
    return pick.roles


def pick_roles(scene, water=None, receivers=None, light=None, projector=False):
    """Find the water, light, receivers and occluders of ``scene``, each with its reason.

    Explicit names win; then the objects' Caustic Role; then auto-detection among the objects the
    view layer renders: the water is the mesh with a refracting material (Glass or Refraction BSDF,
    or a Principled BSDF with Transmission Weight ≥ 0.5), else the one whose name contains "water";
    the light is the panel's Light or the scene's only sun/point/spot light; receivers are the other
    meshes with a UV map that reach below the water's highest point (one wholly above it is a receiver,
    of the light the water reflects, only when named or given the Receiver role); occluders the
    meshes left (not set to Ignore). With ``projector``, meshes without a UV map below the water are ``projected``
    (lit through the projector map) instead of occluders. Every problem is listed in the findings
    (what Auto-detect shows); ``error`` is the first one that stops a command.
    """
    layer, rendered = _rendered_objects(scene)
    objects = [obj for obj in scene.objects if obj.name in rendered]
    findings, errors = [], []

    def attempt(role, pick, *args):
        try:
            return pick(*args)
        except CausticInputError as error:
            findings.append(Finding(role, error.object_name or "", ERROR, error.message))
            errors.append(error)
            return None

    found = attempt("Water", _pick_water, scene, objects, water, findings)
    water_obj, ior = found if found is not None else (None, None)
    light_obj = attempt("Light", _pick_light, scene, objects, light, water_obj, findings)
    meshes = None if water_obj is None else attempt("Receiver", _pick_meshes, scene, objects, water_obj, receivers,
                                                    projector, findings)
    if errors:
        return RolePick(findings, None, errors[0])
    receiver_objs, occluders, projected, warnings = meshes
    for obj, what in [(water_obj, "the water"), (light_obj, "the light"), *((o, "a receiver") for o in receiver_objs)]:
        if obj.name not in layer:
            error = CausticInputError(f"{what} is not in view layer '{_view_layer(scene).name}' (its collection is "
                                      "excluded), so Blender does not evaluate it: include it or pick another",
                                      obj.name)
            findings.append(Finding("Scene", obj.name, ERROR, str(error)))
            return RolePick(findings, None, error)
        if obj.name not in rendered:
            warnings.append(f"{obj.name}: used as {what} although it is disabled for rendering")
    medium, note = water_medium(water_obj)
    if note:
        warnings.append(note)
    roles = Roles(water_obj, receiver_objs, light_obj, warnings, occluders, projected, ior, findings, medium)
    return RolePick(findings, roles)


def _view_layer(scene):
    """The view layer commands evaluate: the context's when it shows ``scene``, else the first."""
    import bpy

    if bpy.context.scene == scene and bpy.context.view_layer is not None:
        return bpy.context.view_layer
    return scene.view_layers[0]


def _rendered_objects(scene):
    """(names of the objects in the view layer, names of those it renders): collections that are
    excluded or disabled for rendering, and objects disabled for rendering, are left out."""
    layer_objects, rendered = set(), set()
    stack = [(_view_layer(scene).layer_collection, True)]
    while stack:  # one step per collection, not per object
        layer_collection, shown = stack.pop()
        if layer_collection.exclude:
            continue
        collection = layer_collection.collection
        shown = shown and not collection.hide_render
        names = {o.name for o in collection.objects}
        layer_objects |= names
        if shown:
            rendered |= {o.name for o in collection.objects if not o.hide_render}
        stack.extend((child, shown) for child in layer_collection.children)
    return layer_objects, rendered


def _named(scene, name, what):
    obj = scene.objects.get(name)
    if obj is None:
        raise CausticInputError(f"no object of that name in scene '{scene.name}' (given as {what})", name)
    return obj


def _the_one(candidates, what, hint, findings=None, role=""):
    """The only object of ``candidates`` (non-empty), else an error naming them all (and, with
    ``findings``, an ERROR finding of ``role`` for each, so Auto-detect lists every candidate)."""
    if len(candidates) > 1:
        names = ", ".join(sorted(o.name for o in candidates))
        for obj in (findings is not None and candidates) or ():
            findings.append(Finding(role, obj.name, ERROR, f"one of {len(candidates)} {what.split(' (')[0]} ({names}): "
                                                           f"pick one with {hint}"))
        raise CausticInputError(f"two or more {what} ({names}): pick one with {hint}")
    return candidates[0]


def _material_nodes(obj):
    """(the active material, its node tree, its nodes): (None or the material, None, ()) without nodes."""
    import bpy

    material = getattr(obj, "active_material", None)
    tree = getattr(material, "node_tree", None) if material is not None else None
    if tree is None or (bpy.app.version < (5, 0, 0) and not material.use_nodes):  # Blender 5: always nodes
        return material, None, ()
    return material, tree, tree.nodes


def _refracts(node):
    """True for a Glass or Refraction BSDF, or a Principled BSDF with Transmission Weight ≥ ``TRANSMISSIVE``."""
    if node.type in ("BSDF_GLASS", "BSDF_REFRACTION"):
        return True
    if node.type == "BSDF_PRINCIPLED":
        weight = node.inputs.get("Transmission Weight") or node.inputs.get("Transmission")
        return weight is not None and (weight.is_linked or float(weight.default_value) >= TRANSMISSIVE)
    return False


def refracting_node(obj):
    """The node that makes the object's active material refract (``_refracts``), else None."""
    _material, _tree, nodes = _material_nodes(obj)
    return next((node for node in nodes if _refracts(node)), None)


def material_ior(obj):
    """The IOR of the object's active material: the unlinked ``IOR`` input of the refracting BSDF
    (``_refracts``: Glass, Refraction, transmissive Principled) plugged into its active Material
    Output, else of the first refracting BSDF, else None (an opaque Principled's IOR is no water's)."""
    _material, _tree, nodes = _material_nodes(obj)
    candidates = [n for n in nodes if _refracts(n)]
    for output in (n for n in nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output):
        surface = output.inputs.get("Surface")
        links = surface.links if surface is not None else ()
        if links and _refracts(links[0].from_node):
            candidates.insert(0, links[0].from_node)
    for node in candidates:
        socket = node.inputs.get("IOR")
        if socket is not None and not socket.is_linked:
            return float(str(np.float32(socket.default_value)))  # float32 in Blender: 1.333, not 1.33299994
    return None


def water_medium(water):
    """(``core.medium.Medium`` of the water material's volume or None without one, a warning or '').
    Volume Absorption and Principled Volume are read as Cycles defines them
    (``core.medium.medium_from_material``); another volume shader is not modelled (the warning)."""
    _material, _tree, nodes = _material_nodes(water)
    output = next((n for n in nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output), None)
    socket = None if output is None else output.inputs.get("Volume")
    if socket is None or not socket.is_linked:
        return None, ""
    node = socket.links[0].from_node
    inputs = {name: node.inputs[name].default_value for name in ("Color", "Density", "Absorption Color", "Anisotropy")
              if name in node.inputs}
    if node.bl_idname == "ShaderNodeVolumeAbsorption":
        return medium_from_material(node.bl_idname, inputs["Color"][:3], inputs["Density"]), ""
    if node.bl_idname == "ShaderNodeVolumePrincipled":
        return medium_from_material(node.bl_idname, inputs["Color"][:3], inputs["Density"],
                                    inputs["Absorption Color"][:3], inputs["Anisotropy"]), ""
    return None, (f"{water.name}: its material's volume shader ({node.name}) is not modelled; the water is clear "
                  "(use Volume Absorption or Principled Volume, or --absorption)")


def _pick_water(scene, objects, name, findings):
    """(the water object, its material's IOR or None)."""
    if name:
        obj, how = _named(scene, name, "the water"), "given by name"
    else:
        meshes = [o for o in objects if o.type == "MESH"]
        tagged = [o for o in objects if object_role(o) == "WATER"]
        auto = [o for o in meshes if object_role(o) == "AUTO"]
        refracting = [o for o in auto if refracting_node(o) is not None]
        named = [o for o in auto if "water" in o.name.lower()]
        if tagged:
            obj, how = _the_one(tagged, "water candidates (Caustic Role Water)", "--water or one Caustic Role",
                                findings, "Water"), "its Caustic Role is Water"
        elif refracting:
            both = [o for o in refracting if o in named]
            obj = _the_one(both if len(refracting) > 1 and both else refracting,
                           "water candidates (refracting materials)", "--water or a Caustic Role", findings, "Water")
            node = refracting_node(obj)
            how = f"its material '{obj.active_material.name}' refracts ({node.name})"
        elif named:
            obj, how = _the_one(named, "water candidates", "--water or a Caustic Role", findings, "Water"), \
                "named like water"
        else:
            raise CausticInputError("no water found: give the water a Glass (or transmissive Principled, or "
                                    "Refraction) material, set its Caustic Role to Water, name it 'Water', or "
                                    "pass --water")
    if obj.type != "MESH":
        raise CausticInputError(f"the water must be a mesh, not {obj.type.lower()}", obj.name)
    ior = material_ior(obj)
    if ior is not None and not (math.isfinite(ior) and ior >= 1.0):
        findings.append(Finding("Water", obj.name, WARNING, f"its material's IOR {ior:.3f} is below 1: not used"))
        ior = None
    note = f", IOR {ior:.3f} from its material" if ior is not None else ", no material IOR: the IOR setting is used"
    findings.append(Finding("Water", obj.name, OK, f"water surface ({how}), {len(obj.data.polygons)} faces{note}"))
    return obj, ior


def _pick_light(scene, objects, name, water, findings):
    setting = getattr(getattr(scene, "caustic_volumes", None), "light", None)
    if name:
        obj, how = _named(scene, name, "the light"), "given by name"
    elif setting is not None:
        obj, how = setting, "the Light setting"
        if scene.objects.get(obj.name) != obj:
            raise CausticInputError(f"the Caustics panel's light is not in scene '{scene.name}'", obj.name)
    else:
        lights = [o for o in objects if o.type == "LIGHT" and o.data.type in LIGHT_KINDS]
        if not lights:
            others = sorted(o.name for o in objects if o.type == "LIGHT")
            if others:
                raise CausticInputError("area lights are not supported; add a sun, point or spot light",
                                        ", ".join(others))
            raise CausticInputError("no light: add a sun, point or spot light, "
                                    "or pick one with --light or the Caustics panel")
        obj, how = _the_one(lights, "lights", "--light or the panel's Light setting", findings, "Light"), \
            "the scene's only sun, point or spot light"
    if obj.type != "LIGHT":
        raise CausticInputError(f"the light must be a light object, not {obj.type.lower()}", obj.name)
    if obj.data.type not in LIGHT_KINDS:
        raise CausticInputError(f"{obj.data.type.lower()} lights are not supported; use a sun, point or spot", obj.name)
    data = obj.data
    if data.type == "SUN":
        shine = -(obj.matrix_world.to_3x3() @ _vec((0.0, 0.0, 1.0))).normalized()
        if shine.z >= 0.0:
            findings.append(Finding("Light", obj.name, WARNING,
                                    "the sun is at or below the horizon (it shines upward): no light enters the water"))
        else:
            angle = math.degrees(math.acos(min(1.0, -shine.z)))
            findings.append(Finding("Light", obj.name, OK, f"sun, {data.energy:g} W/m², {angle:.0f}° from vertical "
                                                           f"({how})"))
    elif water is not None and obj.matrix_world.translation.z <= _z_range(water)[1]:
        findings.append(Finding("Light", obj.name, WARNING, "the lamp is below the water's highest point"))
    else:
        findings.append(Finding("Light", obj.name, OK, f"{data.type.lower()} light, {data.energy:g} W ({how})"))
    return obj


def _z_range(obj):
    """(lowest, highest) world height of the object's bounding box, m."""
    heights = [(obj.matrix_world @ _vec(c))[2] for c in obj.bound_box]
    return min(heights), max(heights)


def _pick_meshes(scene, objects, water, names, projector, findings):
    """(receivers, occluders, projected, warnings) among the meshes other than the water."""
    warnings = []
    explicit = [_named(scene, n, "a receiver") for n in names] if names else []
    for obj in explicit:
        if obj is water:
            raise CausticInputError("the water cannot also be a receiver", obj.name)
        if obj.type != "MESH":
            raise CausticInputError(f"a receiver must be a mesh, not {obj.type.lower()}", obj.name)
    tagged = explicit or [o for o in objects if o.type == "MESH" and object_role(o) == "RECEIVER"]
    water_top = _z_range(water)[1]
    receivers, occluders, projected = [], [], []

    def occlude(obj, why, level=OK):
        occluders.append(obj)
        findings.append(Finding("Occluder", obj.name, level, f"occluder ({why}): casts shadows, receives no bake"))

    def receive(obj, why):
        if obj.data.uv_layers or (obj in tagged and not obj.data.polygons):  # no faces: the reader says so
            receivers.append(obj)
            findings.append(Finding("Receiver", obj.name, OK, f"receiver ({why})"))
        elif projector:
            projected.append(obj)
            findings.append(Finding("Receiver", obj.name, OK, f"receiver without UVs ({why}): lit through the "
                                                              "projector map"))
        elif obj in tagged and len(obj.data.polygons):
            raise CausticInputError("receiver has no UV map to bake into (add one: UV > Unwrap, or bake with "
                                    "--projector)", obj.name)
        else:
            occlude(obj, "no UV map to bake into: UV › Unwrap, or bake with --projector", WARNING)
            warnings.append(f"{obj.name}: not a receiver, it has no UV map to bake into (--projector lights it); "
                            "it casts shadows")

    for obj in [*explicit, *(o for o in objects if o not in explicit)]:
        if obj is water or obj.type != "MESH":
            continue
        role = object_role(obj)
        if obj in tagged:
            receive(obj, "given by name" if explicit else "Caustic Role set")
        elif role in ("IGNORE", "WATER", "RECEIVER"):
            continue
        elif role == "OCCLUDER":
            occlude(obj, "Caustic Role set")
        elif _z_range(obj)[0] >= water_top:
            occlude(obj, "above the water; name it or give it the Receiver role for the light the water reflects")
        elif tagged and not obj.data.uv_layers and not projector:
            occlude(obj, "no UV map to bake into: UV › Unwrap, or bake with --projector", WARNING)
        elif tagged:
            occlude(obj, "other objects are the receivers")
        else:
            receive(obj, "reaches below the water")
    if not receivers and not projected:
        hint = "" if projector else " (meshes without UVs: bake with --projector)"
        raise CausticInputError(f"no receivers: no mesh with a UV map below the water; pass --receivers{hint}")
    return receivers, occluders, projected, warnings


def scene_ior(scene):
    """The scene's water IOR setting (1.333 without the extension's properties)."""
    settings = getattr(scene, "caustic_volumes", None)
    return float(str(np.float32(settings.ior))) if settings is not None else 1.333


def blend_filepath():
    """The open .blend file's path ('' when unsaved)."""
    import bpy

    return bpy.data.filepath


def _vec(corner):
    from mathutils import Vector

    return Vector(corner)


def read_scene(depsgraph, roles, ior, occluders=False):
    """Evaluate the roles' objects at the depsgraph's frame into a ``SceneData``;
    ``occluders``: also read the occluders' meshes (only what shadows need)."""
    water_world, water_tris, water_normals_world, corners_world = _read_water(depsgraph, roles.water)
    space = WaterSpace.from_water(water_world, triangle_area_vectors(water_world, water_tris))
    corners = None if corners_world is None else _unit(space.vectors_to_local(corners_world))
    water = WaterMesh(roles.water.name, space.points_to_local(water_world), water_tris,
                      _unit(space.vectors_to_local(water_normals_world)), corners)
    receivers = [_read_receiver(depsgraph, obj, space) for obj in roles.receivers]
    light = _read_light(roles.light.evaluated_get(depsgraph)).to_space(space)
    data = SceneData(space, water, receivers, light, float(ior), list(roles.warnings), light_name=roles.light.name)
    if occluders:
        data.occluders = [_read_occluder(depsgraph, obj, space) for obj in roles.occluders]
    data.projected = [_read_occluder(depsgraph, obj, space) for obj in roles.projected]
    return data


def _evaluated_mesh(depsgraph, obj):
    """(world matrix (4, 4), evaluated mesh, evaluated object); call ``to_mesh_clear`` after."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    mesh.calc_loop_triangles()
    matrix = np.array(evaluated.matrix_world, dtype=np.float64)
    require_finite(obj.name, "the object's transform", matrix)
    return matrix, mesh, evaluated


def _read_vectors(collection, attribute, count, width=3):
    out = np.empty(count * width, dtype=np.float32)
    collection.foreach_get(attribute, out)
    return out.reshape(count, width).astype(np.float64)


def _read_triangles(mesh, attribute="vertices"):
    """(T, 3) int64 of the mesh's loop triangles: their vertex (or loop) indices."""
    out = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get(attribute, out)
    return out.reshape(-1, 3).astype(np.int64)


def _read_water(depsgraph, obj):
    matrix, mesh, evaluated = _evaluated_mesh(depsgraph, obj)
    try:
        if len(mesh.loop_triangles) == 0:
            raise CausticInputError("the water mesh has no faces", obj.name)
        local = _read_vectors(mesh.vertices, "co", len(mesh.vertices))
        normals = _read_vectors(mesh.vertex_normals, "vector", len(mesh.vertices))
        tris = _read_triangles(mesh)
        corners = None
        if getattr(mesh, "has_custom_normals", False):
            loops = _read_triangles(mesh, "loops")
            corners = _read_vectors(mesh.corner_normals, "vector", len(mesh.corner_normals))[loops]
    finally:
        evaluated.to_mesh_clear()
    require_finite(obj.name, "the water's vertex coordinates", local)
    world, normals_world = _to_world(obj, "water", matrix, local, normals)
    if corners is not None:
        require_finite(obj.name, "the water's custom normals", corners)
        corners = _to_world(obj, "water", matrix, local[:1], corners.reshape(-1, 3))[1].reshape(-1, 3, 3)
    used = np.unique(tris)  # loose vertices play no part
    tris = np.searchsorted(used, tris).astype(np.int64)
    world = world[used]
    extent = float(np.max(world.max(axis=0) - world.min(axis=0)))
    if extent > 2 * MAX_DISTANCE:
        raise CausticInputError(f"the water spans {extent:.3g} m (a vertex far from the others?); at most "
                                f"{2 * MAX_DISTANCE:.0g} m is supported", obj.name)
    return world, tris, _unit(normals_world[used]), corners


def _to_world(obj, role, matrix, points, normals):
    """Points (N, 3) and normals (K, 3) from object to world space.

    Normals go through the cofactor matrix (the inverse transpose up to a positive scale),
    which exists even for a scale of zero on one axis, e.g. a receiver flattened to a plane.
    """
    world = points @ matrix[:3, :3].T + matrix[:3, 3]
    require_finite(obj.name, f"the {role}'s world coordinates", world)
    a, b, c = matrix[:3, 0], matrix[:3, 1], matrix[:3, 2]
    cofactor = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=1)
    sign = -1.0 if np.linalg.det(matrix[:3, :3]) < 0.0 else 1.0
    return world, normals @ cofactor.T * sign


def _read_occluder(depsgraph, obj, space):
    matrix, mesh, evaluated = _evaluated_mesh(depsgraph, obj)
    try:
        local = _read_vectors(mesh.vertices, "co", len(mesh.vertices))
        tris = _read_triangles(mesh)
    finally:
        evaluated.to_mesh_clear()
    require_finite(obj.name, "the occluder's vertex coordinates", local)
    world = local @ matrix[:3, :3].T + matrix[:3, 3]
    require_finite(obj.name, "the occluder's world coordinates", world)
    local = space.points_to_local(world)
    _require_near(obj.name, "occluder", local)
    return OccluderMesh(obj.name, local, tris)


def _read_receiver(depsgraph, obj, space):
    matrix, mesh, evaluated = _evaluated_mesh(depsgraph, obj)
    try:
        count = len(mesh.loop_triangles)
        if count == 0:
            raise CausticInputError("the receiver mesh has no faces", obj.name)
        if mesh.uv_layers.active is None:
            raise CausticInputError("receiver has no UV map to bake into (add one: UV > Unwrap)", obj.name)
        local = _read_vectors(mesh.vertices, "co", len(mesh.vertices))
        corner_normals = _read_vectors(mesh.corner_normals, "vector", len(mesh.corner_normals))
        uv = _read_vectors(mesh.uv_layers.active.uv, "vector", len(mesh.loops), width=2)
        verts = _read_triangles(mesh).ravel()
        loops = _read_triangles(mesh, "loops").ravel()
    finally:
        evaluated.to_mesh_clear()
    require_finite(obj.name, "the receiver's vertex coordinates", local)
    require_finite(obj.name, "the receiver's UV coordinates", uv)
    world, normals_world = _to_world(obj, "receiver", matrix, local, corner_normals)
    positions = space.points_to_local(world[verts]).reshape(count, 3, 3)
    _require_near(obj.name, "receiver", positions)
    normals = _unit(space.vectors_to_local(normals_world[loops])).reshape(count, 3, 3)
    return ReceiverMesh(obj.name, uv[loops].reshape(count, 3, 2), positions, normals, _albedo(obj))


def _require_near(name, role, local):
    """Raise ``CausticInputError`` when points (water space) lie farther than ``MAX_DISTANCE``."""
    if local.size:
        far = float(np.abs(local).max())
        if far > MAX_DISTANCE:
            raise CausticInputError(f"the {role} reaches {far:.3g} m from the water's centre; at most "
                                    f"{MAX_DISTANCE:.0g} m is supported", name)


def _albedo(obj):
    """The first material's base colour (Principled BSDF input, else viewport colour), linear RGB."""
    material, _tree, nodes = _material_nodes(obj)
    if material is None:
        return np.full(3, 0.8)
    for node in nodes:
        if node.type == "BSDF_PRINCIPLED":
            return np.array(node.inputs["Base Color"].default_value[:3], dtype=np.float64)
    return np.array(material.diffuse_color[:3], dtype=np.float64)


def _read_light(obj):
    """The light (its evaluated object: the transform of this frame, drivers and constraints
    included) in world coordinates, converted as documented in ``core.lights``."""
    data = obj.data
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    require_finite(obj.name, "the light's transform", matrix)
    colour = np.array(data.color, dtype=np.float64)
    if getattr(data, "use_temperature", False):
        colour = colour * np.array(data.temperature_color, dtype=np.float64)
    require_finite(obj.name, "the light's colour", colour)
    strength = float(data.energy) * 2.0 ** float(getattr(data, "exposure", 0.0))
    if not np.isfinite(strength) or strength < 0.0:
        raise CausticInputError(f"the light's strength must be a finite number ≥ 0, got {strength}", obj.name)
    direction = -_unit(matrix[:3, 2])
    position = matrix[:3, 3]
    if data.type == "SUN":
        return Light("SUN", colour, strength, direction=direction)
    if data.type == "POINT":
        return Light("POINT", colour, strength, position=position)
    return Light("SPOT", colour, strength, direction=direction, position=position,
                 spot_size=float(data.spot_size), spot_blend=float(data.spot_blend))


def _unit(vectors):
    vectors = np.asarray(vectors, dtype=np.float64)
    length = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return np.divide(vectors, length, out=np.zeros_like(vectors), where=length > 0)
