"""Bakes in materials: each receiver's material gets its baked irradiance sequence added to its
lighting, and ``unlink_bakes`` takes exactly that out again.

Per receiver material, in a node frame labelled "Caustic Volumes" (every node, image and material
added is tagged with the custom property ``caustic_volumes``, so it is found again after a save):

    UV Map (the map baked) → Image Texture (DIR/<receiver>/####.exr as an image sequence, Non-Color)
        → × albedo R → Emission, strength k/π → Add Shader (original surface shader + emission) → Output

A diffuse surface of albedo R lit by irradiance E (W/m²) has radiance R·E/π (W·m⁻²·sr⁻¹).
Seen *through* a glass water surface in Cycles or EEVEE it needs k = 1/η² more: Cycles does
not scale radiance by η² when light refracts into water, so its own irradiance under water is
E/η², and a camera in air looking back through the interface sees the radiance unscaled
(PHYSICS.md); seen with no water in between, k = 1. ``through_water=None`` decides by the scene
camera: above the water's lowest point (or no camera) → through the water.

R is the albedo the material's surface shader uses (Principled BSDF *Base Color*, Diffuse BSDF
*Color*, else the first Principled BSDF's, else the viewport colour): a linked input (a texture)
is linked into the product too, a plain colour is copied (link again after changing it).

Receivers without a material get a new Principled material; a material that other objects use
too is copied for the receiver (each receiver has its own bake); materials without nodes
(Blender 4.5) get nodes. ``unlink_bakes`` undoes each of these. ``link_bakes`` unlinks first,
so linking twice adds nothing twice.

A bake with ``--volume`` (``blender.vdb``) also gets a Volume object, ``VOLUME_OBJECT``, loading
its ``volume/FFFF.vdb`` files as a sequence, with a material whose Principled Volume has density 0
(the water's own volume shader attenuates) and emits the grid ``scatter`` (σ_s·φ/(4π), the
isotropic single-scattered radiance per metre) times the same k (1/η² seen through the water,
else 1): Cycles and EEVEE render the light shafts from it (approximations: docs/medium.md).
"""

import json
import math
import os
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..core.errors import CausticInputError
from .scene import scene_ior

FRAME_LABEL = "Caustic Volumes"
TAG = "caustic_volumes"  # custom property on what link_bakes adds: nodes (1), images (1), materials (dict)
VOLUME_OBJECT = "Caustic Volume"  # the Volume object of a bake's --volume files


@dataclass
class LinkReport:
    """What ``link_bakes`` did."""

    bake_dir: str
    frames: tuple  # (first, last) scene frames of the sequence
    through_water: bool
    ior: float
    strength: float  # the Emission strength k/π, with k = 1/η² through the water, else 1
    materials: dict = field(default_factory=dict)  # receiver → [material names]
    uv_maps: dict = field(default_factory=dict)  # receiver → UV map sampled
    created: list = field(default_factory=list)  # materials made or copied for receivers
    warnings: list = field(default_factory=list)
    volume: str = ""  # the Volume object made for the bake's --volume files ("" without them)


def read_bake_record(bake_dir):
    """``DIR/bake.json`` as a dict; ``CausticInputError`` when it is missing or unreadable."""
    path = os.path.join(bake_dir, "bake.json")
    try:
        with open(path, encoding="utf-8") as handle:
            record = json.load(handle)
    except FileNotFoundError:
        raise CausticInputError(f"no bake in '{bake_dir}': bake.json is missing") from None
    except (OSError, ValueError) as error:
        raise CausticInputError(f"cannot read '{path}': {error}") from None
    if not record.get("frames"):
        raise CausticInputError(f"the bake in '{bake_dir}' has no finished frame")
    return record


def link_bakes(scene, bake_dir, through_water=None):
    """Add the bake in ``bake_dir`` to the materials of its receivers in ``scene``; returns a ``LinkReport``.

    Raises ``CausticInputError`` when the bake is missing or none of its receivers can take it.
    """
    bake_dir = os.path.abspath(bpy.path.abspath(bake_dir))
    record = read_bake_record(bake_dir)
    frames = sorted(f["frame"] for f in record["frames"])
    first, last = frames[0], frames[-1]
    ior = record.get("settings", {}).get("ior") or scene_ior(scene)
    if through_water is None:
        through_water = _camera_looks_through_water(scene, record.get("water"))
    k = 1.0 / ior**2 if through_water else 1.0
    report = LinkReport(bake_dir=bake_dir, frames=(first, last), through_water=through_water, ior=float(ior),
                        strength=k / math.pi)
    failed = record.get("failed") or []
    if isinstance(failed, dict):  # bake.json of version 0.1
        failed = [failed]
    if failed:
        report.warnings.append(f"the bake failed at frame {failed[0].get('frame')}; "
                               f"linking the frames it finished ({first}-{last})")
    if frames != list(range(first, last + 1)):
        report.warnings.append(f"the bake's frames {first}-{last} have gaps; those frames will show no caustics")
    baked_uv, guessed, chosen = record.get("uv_maps", {}), [], []
    for name in record.get("receivers", []):  # check everything before changing anything
        obj = scene.objects.get(name)
        if obj is None or obj.type != "MESH" or not obj.data.uv_layers:
            why = "is not in the scene" if obj is None else "is not a mesh with a UV map"
            report.warnings.append(f"{name}: {why}; its bake is not linked")
            continue
        uv_map = baked_uv.get(name)
        if uv_map is None or uv_map not in obj.data.uv_layers:
            uv_map = obj.data.uv_layers.active.name
            guessed.append(f"{name}: {uv_map}")
        chosen.append((obj, uv_map, _first_image_path(bake_dir, record, name, first)))
    if guessed:
        report.warnings.append(f"bake.json does not record the UV map baked; used the active one "
                               f"({', '.join(guessed)})")
    projected = _projected_receivers(scene, record, bake_dir, first, report)
    if not chosen and not projected:
        raise CausticInputError(f"none of the bake's receivers ({', '.join(record.get('receivers', []))}) "
                                f"can take it in scene '{scene.name}'")

    unlink_bakes(scene)
    for obj, uv_map, path in chosen:
        image = _sequence_image(path, obj.name)
        report.uv_maps[obj.name] = uv_map
        report.materials[obj.name] = []
        for material in _receiver_materials(obj, report):
            _add_nodes(material, image, uv_map, first, last, report.strength, through_water)
            report.materials[obj.name].append(material.name)
    for obj, projection, path in projected:
        image = _sequence_image(path, "projector")
        report.uv_maps[obj.name] = "projector"
        report.materials[obj.name] = []
        for material in _receiver_materials(obj, report):
            _add_nodes(material, image, None, first, last, report.strength, through_water, projection)
            report.materials[obj.name].append(material.name)
    report.volume = link_volume(scene, bake_dir, record, first, last, report.strength * math.pi)
    return report


def link_volume(scene, bake_dir, record, first, last, k=1.0):
    """Add the bake's ``--volume`` files (frames ``first``–``last``) to ``scene`` as the Volume
    object ``VOLUME_OBJECT`` emitting k·σ_s·φ/(4π) (module docstring); returns its name, or ""
    when the bake has no volume. ``CausticInputError`` when its first file is missing."""
    from .vdb import VOLUME_FOLDER

    if not any(f.get("volume") for f in record["frames"]):
        return ""
    path = os.path.join(bake_dir, VOLUME_FOLDER, f"{first:04d}.vdb")
    if not os.path.isfile(path):
        raise CausticInputError(f"the bake's volume file '{path}' is missing")
    volume = bpy.data.volumes.new(VOLUME_OBJECT)
    volume.filepath = path
    volume.is_sequence = last > first
    volume.frame_start, volume.frame_duration, volume.frame_offset = first, last - first + 1, first - 1
    volume[TAG] = 1
    material = bpy.data.materials.new(VOLUME_OBJECT)
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    material[TAG] = {"created": "volume"}
    tree = material.node_tree
    for node in list(tree.nodes):
        tree.nodes.remove(node)
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    shader = tree.nodes.new("ShaderNodeVolumePrincipled")
    attribute = tree.nodes.new("ShaderNodeAttribute")
    attribute.attribute_name = "scatter"
    shader.inputs["Density"].default_value = 0.0
    shader.inputs["Emission Strength"].default_value = float(k)
    tree.links.new(attribute.outputs["Color"], shader.inputs["Emission Color"])
    tree.links.new(shader.outputs["Volume"], output.inputs["Volume"])
    attribute.location, shader.location, output.location = (-400, 0), (-150, 0), (200, 0)
    volume.materials.append(material)
    obj = bpy.data.objects.new(VOLUME_OBJECT, volume)
    obj[TAG] = 1
    scene.collection.objects.link(obj)
    return obj.name


def _projected_receivers(scene, record, bake_dir, first, report):
    """[(object, the first frame's projector record, first image path)] of the receivers lit
    through the projector map (the map's mapping of the first frame serves every frame: stated)."""
    names = record.get("projected", [])
    if not names:
        return []
    projection = record["frames"][0].get("projector")
    path = os.path.join(bake_dir, projection["folder"] if projection else "_projector", f"{first:04d}.exr")
    if projection is None or not os.path.isfile(path):
        raise CausticInputError(f"the projector map '{path}' is missing")
    moved = [f["frame"] for f in record["frames"] if f.get("projector") and
             not np.allclose(f["projector"]["world_to_map"], projection["world_to_map"], atol=1e-3)]
    if moved:
        report.warnings.append(f"the projector map moves at frames {moved[:5]}: the material uses the first "
                               "frame's projection")
    chosen = []
    for name in names:
        obj = scene.objects.get(name)
        if obj is None or obj.type != "MESH":
            report.warnings.append(f"{name}: is not in the scene; its projected caustics are not linked")
            continue
        chosen.append((obj, projection, path))
    return chosen


def unlink_bakes(scene):
    """Remove what ``link_bakes`` added to the materials of ``scene``'s objects: nodes (the original
    surface link restored), materials made or copied (slots restored), images left unused.

    Returns the names of the materials restored or removed.
    """
    touched = []
    for obj in [o for o in scene.objects if o.type == "VOLUME" and o.get(TAG)]:  # link_volume's
        volume = obj.data
        bpy.data.objects.remove(obj)
        if volume.users == 0:
            materials = [m for m in volume.materials if m is not None and m.get(TAG)]
            bpy.data.volumes.remove(volume)
            for material in materials:
                touched.append(material.name)
                if material.users == 0:
                    bpy.data.materials.remove(material)
    for obj in scene.objects:
        for index in reversed(range(len(obj.material_slots))):
            material = obj.material_slots[index].material
            if material is None:
                continue
            tags = dict(material.get(TAG, {}))
            if not (_remove_nodes(material) or tags):
                continue
            touched.append(material.name)
            if "copy_of" in tags:
                obj.material_slots[index].material = tags["copy_of"]
            elif tags.get("created") == "appended":
                _remove_slot(obj, index)
            elif tags.get("created") == "filled":
                obj.material_slots[index].material = None
            else:  # the receiver's own material: only the nodes (and maybe use_nodes) were link's
                if tags.get("use_nodes") is False:
                    material.use_nodes = False
                if TAG in material:
                    del material[TAG]
                continue
            if material.users == 0:
                bpy.data.materials.remove(material)
    for image in list(bpy.data.images):
        if image.get(TAG) and image.users == 0:
            bpy.data.images.remove(image)
    return touched


def _remove_slot(obj, index):
    """Remove material slot ``index`` of ``obj``'s mesh. ``Mesh.materials.pop`` leaves the object's
    slot count behind; assigning the mesh again makes Blender sync it (no operator, so no context)."""
    mesh = obj.data
    mesh.materials.pop(index=index)
    obj.data = mesh


def _camera_looks_through_water(scene, water_name):
    """True unless the scene camera is below the water's lowest point (no camera or water: True)."""
    camera, water = scene.camera, scene.objects.get(water_name or "")
    if camera is None or water is None:
        return True
    lowest = min((water.matrix_world @ _vector(corner)).z for corner in water.bound_box)
    return camera.matrix_world.translation.z >= lowest


def _vector(values):
    from mathutils import Vector

    return Vector(values)


def _first_image_path(bake_dir, record, receiver, first):
    """DIR/<the receiver's folder>/<first:04d>.exr; ``CausticInputError`` when it is missing."""
    entry = record["frames"][0].get("receivers", {}).get(receiver, {})
    folder = os.path.basename(os.path.dirname(entry["exr"])) if entry.get("exr") else receiver
    path = os.path.join(bake_dir, folder, f"{first:04d}.exr")
    if not os.path.isfile(path):
        raise CausticInputError(f"its baked image '{path}' is missing", receiver)
    return path


def _sequence_image(path, receiver):
    """The receiver's baked frames, from their first file, as one image sequence (linear data, Non-Color)."""
    image = bpy.data.images.load(path, check_existing=True)
    image.name = f"Caustics {receiver}"
    image.source = "SEQUENCE"
    image.colorspace_settings.name = "Non-Color"
    image[TAG] = 1
    return image


def _receiver_materials(obj, report):
    """The materials of ``obj`` to take its bake, each used by ``obj`` alone and with nodes."""
    if not obj.material_slots:
        material = _new_material(obj.name, "appended", report)
        obj.data.materials.append(material)
        return [material]
    chosen = []
    for slot in obj.material_slots:
        material = slot.material
        if material is None:
            material = _new_material(obj.name, "filled", report)
        elif _used_elsewhere(material, obj):
            copy = material.copy()
            copy.name = f"{material.name} ({obj.name})"
            copy[TAG] = {"copy_of": material}  # an ID reference: survives renaming and saving
            report.created.append(copy.name)
            material = copy
        if slot.material is not material:
            slot.material = material
        if material not in chosen:
            chosen.append(material)
    for material in chosen:
        if material.node_tree is None or (bpy.app.version < (5, 0, 0) and not material.use_nodes):
            material.use_nodes = True
            tags = dict(material.get(TAG, {}))
            tags["use_nodes"] = False
            material[TAG] = tags
    return chosen


def _new_material(name, how, report):
    material = bpy.data.materials.new(name)
    if material.node_tree is None:  # Blender 4.5; 5.x materials always have nodes
        material.use_nodes = True
    material[TAG] = {"created": how}
    report.created.append(material.name)
    return material


def _used_elsewhere(material, obj):
    return any(other is not obj and any(slot.material is material for slot in other.material_slots)
               for other in bpy.data.objects)


def _albedo_input(tree, shader):
    """The input socket holding the surface's diffuse albedo R, or ``None`` (use the viewport colour)."""
    if shader is not None and shader.bl_idname in ("ShaderNodeBsdfPrincipled", "ShaderNodeBsdfDiffuse"):
        return shader.inputs["Base Color" if shader.bl_idname == "ShaderNodeBsdfPrincipled" else "Color"]
    for node in tree.nodes:
        if node.bl_idname == "ShaderNodeBsdfPrincipled" and not node.get(TAG):
            return node.inputs["Base Color"]
    return None


def _add_nodes(material, image, uv_map, first, last, strength, through_water, projection=None):
    tree = material.node_tree
    nodes, links = tree.nodes, tree.links
    output = tree.get_output_node("ALL")
    if output is None:
        output = _tagged(nodes.new("ShaderNodeOutputMaterial"), None)
    surface = output.inputs["Surface"]
    original = surface.links[0].from_socket if surface.is_linked else None

    frame = nodes.new("NodeFrame")
    frame.name = frame.label = FRAME_LABEL
    frame[TAG] = 1
    x, y = output.location.x - 900, output.location.y - 360
    if projection is None:
        uv = _tagged(nodes.new("ShaderNodeUVMap"), frame, (x, y), "Baked UV map")
        uv.uv_map = uv_map
        lookup, factor = uv.outputs["UV"], None
    else:
        lookup, factor = _projector_nodes(tree, frame, projection, x - 720, y)
    texture = _tagged(nodes.new("ShaderNodeTexImage"), frame, (x + 180, y), "Irradiance E (W/m²)")
    texture.image, texture.interpolation, texture.extension = image, "Linear", "EXTEND"
    sequence = texture.image_user
    sequence.frame_start, sequence.frame_duration, sequence.frame_offset = first, last - first + 1, first - 1
    sequence.use_auto_refresh, sequence.use_cyclic = True, False
    product = _tagged(nodes.new("ShaderNodeVectorMath"), frame, (x + 460, y), "E × albedo R")
    product.operation = "MULTIPLY"
    emission = _tagged(nodes.new("ShaderNodeEmission"), frame, (x + 640, y),
                       "R·E/π/η² (through water)" if through_water else "R·E/π")
    emission.inputs["Strength"].default_value = strength
    add = _tagged(nodes.new("ShaderNodeAddShader"), frame, (x + 820, y), "Lighting + caustics")

    albedo = _albedo_input(tree, original.node if original is not None else None)
    if albedo is not None and albedo.is_linked:
        links.new(albedo.links[0].from_socket, product.inputs[1])
    else:
        colour = albedo.default_value[:3] if albedo is not None else material.diffuse_color[:3]
        product.inputs[1].default_value = colour
    links.new(lookup, texture.inputs["Vector"])
    if factor is None:
        links.new(texture.outputs["Color"], product.inputs[0])
    else:  # the map's flux density through the surface: × max(0, N·(−d))/|d.z|
        scaled = _tagged(nodes.new("ShaderNodeVectorMath"), frame, (x + 320, y - 160), "E × N·(−d)/|d.z|")
        scaled.operation = "SCALE"
        links.new(texture.outputs["Color"], scaled.inputs[0])
        links.new(factor, scaled.inputs["Scale"])
        links.new(scaled.outputs["Vector"], product.inputs[0])
    links.new(product.outputs["Vector"], emission.inputs["Color"])
    if original is not None:
        links.new(original, add.inputs[0])
    links.new(emission.outputs["Emission"], add.inputs[1])
    links.new(add.outputs["Shader"], surface)


def _projector_nodes(tree, frame, projection, x, y):
    """Nodes that look the projector map up at the shading point: (u, v) = rows · (P, 1) with P the
    world position; and the factor max(0, N·(−d))/|d.z|. Returns (map coordinates, factor) sockets."""
    nodes, links = tree.nodes, tree.links
    geometry = _tagged(nodes.new("ShaderNodeNewGeometry"), frame, (x, y), "Shading point")
    combine = _tagged(nodes.new("ShaderNodeCombineXYZ"), frame, (x + 540, y), "Projector map (u, v)")
    for k, (row, axis) in enumerate(zip(projection["world_to_map"], ("X", "Y"))):
        dot = _tagged(nodes.new("ShaderNodeVectorMath"), frame, (x + 180, y - 160 * k), f"{axis.lower()} · row")
        dot.operation = "DOT_PRODUCT"
        dot.inputs[1].default_value = row[:3]
        links.new(geometry.outputs["Position"], dot.inputs[0])
        offset = _tagged(nodes.new("ShaderNodeMath"), frame, (x + 360, y - 160 * k), f"+ {row[3]:.4g}")
        offset.operation = "ADD"
        offset.inputs[1].default_value = row[3]
        links.new(dot.outputs["Value"], offset.inputs[0])
        links.new(offset.outputs["Value"], combine.inputs[axis])
    d = projection["direction_world"]
    facing = _tagged(nodes.new("ShaderNodeVectorMath"), frame, (x + 180, y - 360), "N·(−d)")
    facing.operation = "DOT_PRODUCT"
    facing.inputs[1].default_value = [-c for c in d]
    links.new(geometry.outputs["Normal"], facing.inputs[0])
    factor = _tagged(nodes.new("ShaderNodeMath"), frame, (x + 360, y - 360), "max(0, ·)/|d.z|")
    factor.operation = "MULTIPLY"
    factor.use_clamp = False
    factor.inputs[1].default_value = 1.0 / max(abs(d[2]), 1e-6)
    clamp = _tagged(nodes.new("ShaderNodeMath"), frame, (x + 540, y - 360), "≥ 0")
    clamp.operation = "MAXIMUM"
    clamp.inputs[1].default_value = 0.0
    links.new(facing.outputs["Value"], factor.inputs[0])
    links.new(factor.outputs["Value"], clamp.inputs[0])
    return combine.outputs["Vector"], clamp.outputs["Value"]


def _tagged(node, frame, location=None, label=None):
    node[TAG] = 1
    if frame is not None:
        node.parent = frame
    if location is not None:
        node.location = location
    if label:
        node.label = label
    return node


def _remove_nodes(material):
    """Remove the tagged nodes of ``material``, relinking what fed our Add Shader's first input (the
    original surface shader) to where the Add Shader went. Returns whether there were any."""
    tree = material.node_tree
    ours = [node for node in tree.nodes if node.get(TAG)] if tree is not None else []
    if not ours:
        return False
    for add in (node for node in ours if node.bl_idname == "ShaderNodeAddShader"):
        original = add.inputs[0].links[0].from_socket if add.inputs[0].is_linked else None
        targets = [link.to_socket for link in add.outputs[0].links if not link.to_node.get(TAG)]
        for link in list(add.outputs[0].links):
            tree.links.remove(link)
        if original is not None:
            for target in targets:
                tree.links.new(original, target)
    for node in ours:
        tree.nodes.remove(node)
    return True
