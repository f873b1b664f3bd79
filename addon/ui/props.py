"""Property groups: per-object caustic role, per-scene settings (bake, preview, what Auto-detect
found), and the window manager's bake progress (not saved with the file)."""

import bpy

from ..blender.settings_schema import FIELDS

ROLE_ITEMS = (
    ("AUTO", "Auto", "Let auto-detection decide (see the README)"),
    ("WATER", "Water", "The refracting water surface"),
    ("RECEIVER", "Receiver", "An underwater surface that receives caustics"),
    ("OCCLUDER", "Occluder", "An object that casts shadows on the caustics (above or under the water) "
                             "and receives no bake"),
    ("IGNORE", "Ignore", "Never used by Caustic Volumes"),
)
MODE_DESCRIPTIONS = {
    "vector": "Sum the beams' light vectors, then the receiver's cosine: exact on walls and floors",
    "intensity": "Sum the beams' flux densities with the flat water's cosine: exact on horizontal floors only",
}
LEVEL_ITEMS = (("OK", "OK", ""), ("WARNING", "Warning", ""), ("ERROR", "Error", ""))


def _preview_changed(_self, _context):
    """A setting the frame state depends on changed: the preview prepares a new one."""
    from . import viewport

    if viewport.controller.renderer is not None:
        viewport.controller.renderer.invalidate()
    viewport.tag_redraw()


def _redraw(_self, _context):
    from . import viewport

    viewport.tag_redraw()


def _preview_active(self):
    from . import viewport

    return viewport.controller.active_for(self.id_data)


class CAUSTICS_PG_object(bpy.types.PropertyGroup):
    role: bpy.props.EnumProperty(name="Caustic Role", items=ROLE_ITEMS, default="AUTO", update=_preview_changed)


class CAUSTICS_PG_finding(bpy.types.PropertyGroup):
    """One line of Auto-detect's status list."""

    role: bpy.props.StringProperty(name="Role")
    object_name: bpy.props.StringProperty(name="Object")
    level: bpy.props.EnumProperty(name="Level", items=LEVEL_ITEMS, default="OK")
    reason: bpy.props.StringProperty(name="Reason")


def _panel_property(row):
    """The Blender property of a settings row (``settings_schema.Field.panel``)."""
    panel = row.panel
    update = _redraw if panel.get("redraw") else None if panel.get("update") is False else _preview_changed
    options = {"name": panel["name"], "description": panel.get("description", row.help)}
    if update is not None:
        options["update"] = update
    default = panel.get("default", row.default)
    if row.kind == "bool":
        return bpy.props.BoolProperty(default=default, **options)
    if row.kind == "choice":
        labels, notes = panel.get("labels", {}), panel.get("item_descriptions", {})
        choices = panel.get("items", row.choices)
        items = tuple((c, labels.get(c, c.capitalize()), notes.get(c, MODE_DESCRIPTIONS.get(c, ""))) for c in choices)
        return bpy.props.EnumProperty(items=items, default=default if default in choices else choices[0], **options)
    for key in ("soft_max", "precision", "subtype"):
        if key in panel:
            options[key] = panel[key]
    low, high = panel.get("min", row.low), panel.get("max", row.high)
    if low is not None:
        options["min"] = low
    if high is not None:
        options["max"] = high
    if row.kind == "float":
        return bpy.props.FloatProperty(default=default, **options)
    return bpy.props.IntProperty(default=default, **options)


def _panel_annotations():
    """{name: property} of every settings row the panel shows (each name once)."""
    annotations = {}
    for row in FIELDS:
        if row.panel is not None and row.name not in annotations:
            annotations[row.name] = _panel_property(row)
    return annotations


class CAUSTICS_PG_scene(bpy.types.PropertyGroup):
    """The Caustics panel: the rows of ``settings_schema.FIELDS`` with a ``panel`` entry, then what
    only the panel has (the light pointer, the output folder, the preview's display settings)."""

    light: bpy.props.PointerProperty(
        name="Light", type=bpy.types.Object, update=_preview_changed,
        poll=lambda self, obj: obj.type == "LIGHT",
        description="Light that makes the caustics (empty: the scene's only sun/point/spot)")
    output_dir: bpy.props.StringProperty(name="Output", subtype="DIR_PATH", default="//caustics/",
                                         description="Folder the bake writes into")
    preview_active: bpy.props.BoolProperty(
        name="Live Preview", get=_preview_active,
        description="True while this scene's caustics are drawn in the 3D viewports")
    preview_strength: bpy.props.FloatProperty(
        name="Strength", default=1.0, min=0.0, soft_max=10.0, precision=2, update=_redraw,
        description="Multiplies the caustic light added in the viewport (1: physical, albedo·E/π)")
    preview_scale: bpy.props.FloatProperty(
        name="Preview Scale", default=0.25, min=0.05, max=1.0, subtype="FACTOR", update=_redraw,
        description="Fraction of the viewport's resolution per side drawn while the view moves or the "
                    "timeline plays (receiver textures get 512 × this texels a side); full once it rests")
    findings: bpy.props.CollectionProperty(type=CAUSTICS_PG_finding)


CAUSTICS_PG_scene.__annotations__.update(_panel_annotations())


class CAUSTICS_PG_progress(bpy.types.PropertyGroup):
    """The running bake, shown in the panel (window manager: not saved in the file)."""

    running: bpy.props.BoolProperty(name="Baking")
    done: bpy.props.IntProperty(name="Frames Done")
    total: bpy.props.IntProperty(name="Frames")
    message: bpy.props.StringProperty(name="Last Bake")


_classes = (CAUSTICS_PG_object, CAUSTICS_PG_finding, CAUSTICS_PG_scene, CAUSTICS_PG_progress)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(_classes)


def register():
    _register_classes()
    bpy.types.Object.caustic_volumes = bpy.props.PointerProperty(type=CAUSTICS_PG_object)
    bpy.types.Scene.caustic_volumes = bpy.props.PointerProperty(type=CAUSTICS_PG_scene)
    bpy.types.WindowManager.caustic_volumes_bake = bpy.props.PointerProperty(type=CAUSTICS_PG_progress)


def unregister():
    del bpy.types.WindowManager.caustic_volumes_bake
    del bpy.types.Scene.caustic_volumes
    del bpy.types.Object.caustic_volumes
    _unregister_classes()
