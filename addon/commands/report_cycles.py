"""Blender's own renderer beside the extension: Cycles bakes of the receivers' irradiance.

Each receiver is baked on its own (``bpy.ops.object.bake``, type DIFFUSE, direct + indirect,
colour off) into a float image of the report's resolution in its active UV map: the layout of
``bake`` (pixel (i, j) the texel centred at ((i+0.5)/W, (j+0.5)/H), bottom row first). With
colour off Cycles stores the light arriving at a diffuse surface as E/π; under the water it
also leaves out the η² by which radiance grows when light refracts into a denser medium
(PHYSICS.md), so the physical irradiance is E = π·η²·value (tested on flat water against
S·cos θᵢ·T(θᵢ)). The scene is changed in memory only (the report never saves it) so that
Cycles models what the extension models:

* the world is black and every other light is hidden: only the chosen light shines;
* the water gets a Glass BSDF (roughness 0) of the report's IOR: a dielectric with the
  Fresnel of PHYSICS.md (the Principled BSDF's transmission came out 10.6% lower on flat water);
* the receiver being baked gets a white diffuse material holding the bake image; every other
  receiver and occluder a black one, so no light reaches the receiver by a diffuse bounce
  off another object (the extension has no interreflection);
* no clamping, no glossy filter, no adaptive sampling: Cycles' estimate stays unbiased
  except for what its method itself leaves out.

Methods: ``mnee`` (shadow caustics: the water a caustic caster, receivers caustic receivers,
the light a caustic light, one diffuse bounce), with the light made a delta light (sun angle 0,
lamp radius 0) like the extension's; it needs a smooth-shaded water mesh. ``path`` (plain path
tracing) keeps the light's own size, which it needs: a path can only find a light of some size
through a specular surface, so a sun of angle 0 or a lamp of radius 0 gives no caustic at all.
"""

import math
import time

import numpy as np

METHODS = ("mnee", "path")


def available_methods(roles):
    """{method: None (it can run) or the reason it cannot} for the scene's water and light."""
    water_smooth = _smooth(roles.water)
    light = roles.light.data
    size = float(light.angle) if light.type == "SUN" else float(getattr(light, "shadow_soft_size", 0.0))
    what = "sun angle" if light.type == "SUN" else "lamp radius"
    reasons = {"mnee": None if water_smooth else (
                   f"the water '{roles.water.name}' is flat shaded: Cycles' shadow caustics (MNEE) need smooth normals "
                   "on the caster and give no caustic"),
               "path": None if size > 0.0 else (
                   f"the light '{roles.light.name}' has {what} 0: plain path tracing cannot reach a point-like light "
                   "through a specular water surface, so Cycles cannot produce this caustic without MNEE")}
    if not _cycles_present():
        reasons = {m: "Cycles is not available in this Blender" for m in METHODS}
    return reasons


def _smooth(obj):
    polygons = obj.data.polygons
    if not len(polygons):
        return False
    flags = np.zeros(len(polygons), dtype=bool)
    polygons.foreach_get("use_smooth", flags)
    return bool(flags.any())


def _cycles_present():
    import bpy

    return "cycles" in bpy.context.preferences.addons or hasattr(bpy.types.Scene, "cycles")


class CyclesBaker:
    """Cycles bakes of ``roles``' receivers (see the module docstring); ``bake(method, samples)``
    returns one flat (H·W,) irradiance image (W/m², the mean of R, G, B) per receiver and the
    seconds it took (all receivers: one frame)."""

    def __init__(self, scene, roles, ior, resolution, light_scale=1.0):
        import bpy

        self.bpy = bpy
        self.scene, self.roles, self.ior, self.resolution = scene, roles, float(ior), int(resolution)
        self.light_scale = float(light_scale)
        self._prepared = None
        light = roles.light.data
        self.light_size = (float(light.angle) if light.type == "SUN" else float(light.shadow_soft_size))

    def _prepare(self, method):
        bpy, scene, roles = self.bpy, self.scene, self.roles
        scene.render.engine = "CYCLES"
        c = scene.cycles
        c.device = "CPU"
        c.use_adaptive_sampling = False
        c.use_denoising = False
        c.sample_clamp_direct = 0.0
        c.sample_clamp_indirect = 0.0
        c.blur_glossy = 0.0
        c.caustics_refractive = True
        c.diffuse_bounces = 1
        c.glossy_bounces = 0
        c.transmission_bounces = 8
        c.transparent_max_bounces = 8
        c.max_bounces = 10
        c.min_light_bounces = 0
        world = bpy.data.worlds.new("caustic_report_black")
        world.color = (0.0, 0.0, 0.0)
        if world.node_tree is not None:
            for node in world.node_tree.nodes:
                if node.type == "BACKGROUND":
                    node.inputs["Strength"].default_value = 0.0
        scene.world = world
        for obj in scene.objects:
            if obj.type == "LIGHT" and obj is not roles.light:
                obj.hide_render = True
        light = roles.light.data
        light.cycles.is_caustics_light = method == "mnee"
        size = 0.0 if method == "mnee" else self.light_size  # MNEE: a delta light, like the extension's
        if light.type == "SUN":
            light.angle = size
        else:
            light.shadow_soft_size = size
        glass = bpy.data.materials.new("caustic_report_glass")
        if bpy.app.version < (5, 0, 0):
            glass.use_nodes = True
        tree = glass.node_tree
        output = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
        bsdf = tree.nodes.new("ShaderNodeBsdfGlass")
        bsdf.inputs["Roughness"].default_value = 0.0
        bsdf.inputs["IOR"].default_value = self.ior
        tree.links.new(bsdf.outputs[0], output.inputs["Surface"])
        _assign(roles.water, glass)
        roles.water.cycles.is_caustics_caster = method == "mnee"
        self.black = _diffuse_material("caustic_report_black", (0.0, 0.0, 0.0))
        self.targets = []
        for obj in roles.receivers:
            material = _diffuse_material(f"caustic_report_{obj.name}", (0.8, 0.8, 0.8))
            image = bpy.data.images.new(f"caustic_report_{obj.name}", self.resolution, self.resolution,
                                        float_buffer=True)
            node = material.node_tree.nodes.new("ShaderNodeTexImage")
            node.image = image
            material.node_tree.nodes.active = node
            self.targets.append((obj, material, image))
        self._prepared = method

    def bake(self, method, samples):
        """(images, seconds): a bake of every receiver at ``samples`` samples per texel."""
        bpy = self.bpy
        if self._prepared != method:
            self._prepare(method)
        self.scene.cycles.samples = int(samples)
        others = [o for o in self.scene.objects if o.type == "MESH" and o is not self.roles.water]
        images, seconds = [], 0.0
        scale = math.pi * self.ior ** 2 * self.light_scale
        for obj, material, image in self.targets:
            for other in others:
                _assign(other, self.black)
                other.cycles.is_caustics_receiver = False
            _assign(obj, material)
            obj.cycles.is_caustics_receiver = method == "mnee"
            for item in bpy.context.view_layer.objects:
                item.select_set(False)
            obj.select_set(True)
            bpy.context.view_layer.objects.active = obj
            started = time.perf_counter()
            bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT", "INDIRECT"}, use_clear=True, margin=0)
            seconds += time.perf_counter() - started
            pixels = np.empty(self.resolution * self.resolution * 4, dtype=np.float32)
            image.pixels.foreach_get(pixels)
            rgb = pixels.reshape(-1, 4)[:, :3].astype(np.float64)
            images.append(np.where(np.isfinite(rgb), rgb, 0.0).mean(axis=1) * scale)
        return images, seconds


def _diffuse_material(name, colour):
    import bpy

    material = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    tree = material.node_tree
    for node in [n for n in tree.nodes if n.type != "OUTPUT_MATERIAL"]:
        tree.nodes.remove(node)
    output = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    bsdf = tree.nodes.new("ShaderNodeBsdfDiffuse")
    bsdf.inputs["Color"].default_value = (*colour, 1.0)
    tree.links.new(bsdf.outputs[0], output.inputs["Surface"])
    return material


def _assign(obj, material):
    """Give every material slot of ``obj`` (one added if it has none) ``material``, linked to the
    object so that meshes shared with other objects keep theirs."""
    if not obj.material_slots:
        obj.data.materials.append(None)
    for slot in obj.material_slots:
        slot.link = "OBJECT"
        slot.material = material
