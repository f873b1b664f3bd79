"""Property groups: per-object caustic role, per-scene bake settings."""

import bpy

ROLE_ITEMS = (
    ("AUTO", "Auto", "Let auto-detection decide (see the README)"),
    ("WATER", "Water", "The refracting water surface"),
    ("RECEIVER", "Receiver", "An underwater surface that receives caustics"),
    ("OCCLUDER", "Occluder", "An object above the water (its shadows are not computed yet)"),
    ("IGNORE", "Ignore", "Never used by Caustic Volumes"),
)


class CAUSTICS_PG_object(bpy.types.PropertyGroup):
    role: bpy.props.EnumProperty(name="Caustic Role", items=ROLE_ITEMS, default="AUTO")


class CAUSTICS_PG_scene(bpy.types.PropertyGroup):
    ior: bpy.props.FloatProperty(name="Water IOR", default=1.333, min=1.0, max=3.0, precision=4)
    resolution: bpy.props.IntProperty(name="Resolution", default=512, min=8, max=16384,
                                      description="Baked texture size in pixels (square)")
    samples: bpy.props.IntProperty(name="Samples", default=1, min=1, max=16,
                                   description="Average N×N points per texel (anti-aliasing, steadier foci)")
    light: bpy.props.PointerProperty(
        name="Light", type=bpy.types.Object,
        poll=lambda self, obj: obj.type == "LIGHT",
        description="Light that makes the caustics (empty: the scene's only sun/point/spot)")
    output_dir: bpy.props.StringProperty(name="Output", subtype="DIR_PATH", default="//caustics/")


_classes = (CAUSTICS_PG_object, CAUSTICS_PG_scene)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(_classes)


def register():
    _register_classes()
    bpy.types.Object.caustic_volumes = bpy.props.PointerProperty(type=CAUSTICS_PG_object)
    bpy.types.Scene.caustic_volumes = bpy.props.PointerProperty(type=CAUSTICS_PG_scene)


def unregister():
    del bpy.types.Scene.caustic_volumes
    del bpy.types.Object.caustic_volumes
    _unregister_classes()


def object_role(obj):
    """The object's caustic role, ``AUTO`` when the extension's property is absent."""
    settings = getattr(obj, "caustic_volumes", None)
    return settings.role if settings is not None else "AUTO"
