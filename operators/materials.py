"""CAUSTICS_OT_link_bakes / CAUSTICS_OT_unlink_bakes: add the bake in the scene's output folder to
its receivers' materials, or take it out again (``addon.blender.materials``)."""

import bpy

from ..addon.core.errors import CausticInputError
from .common import has_caustics_scene

THROUGH_WATER_ITEMS = (
    ("AUTO", "Auto", "Through the water when the scene camera is above the water's lowest point"),
    ("THROUGH", "Through Water", "The camera sees the receivers through the water surface: radiance × 1/η²"),
    ("DIRECT", "Direct", "The camera sees the receivers with no water surface in between"),
)


class CAUSTICS_OT_link_bakes(bpy.types.Operator):
    """Add the baked caustics in the output folder to the receivers' materials (again: replaced, not doubled)"""

    bl_idname = "caustics.link_bakes"
    bl_label = "Link Bakes to Materials"
    bl_options = frozenset({"REGISTER", "UNDO"})

    through_water: bpy.props.EnumProperty(name="Camera", items=THROUGH_WATER_ITEMS, default="AUTO")

    @classmethod
    def poll(cls, context):
        return has_caustics_scene(cls, context)

    def execute(self, context):
        from ..addon.blender.materials import link_bakes

        folder = context.scene.caustic_volumes.output_dir
        if folder.startswith("//") and not bpy.data.filepath:
            self.report({"ERROR"}, "Save the .blend file first, or choose an absolute output folder")
            return {"CANCELLED"}
        through = {"AUTO": None, "THROUGH": True, "DIRECT": False}[self.through_water]
        try:
            report = link_bakes(context.scene, bpy.path.abspath(folder), through_water=through)
        except CausticInputError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        for warning in report.warnings:
            self.report({"WARNING"}, warning)
        count = sum(len(names) for names in report.materials.values())
        self.report({"INFO"}, f"Linked frames {report.frames[0]}-{report.frames[1]} into {count} material(s)")
        return {"FINISHED"}


class CAUSTICS_OT_unlink_bakes(bpy.types.Operator):
    """Remove what Link Bakes added to the materials (nodes, materials, images)"""

    bl_idname = "caustics.unlink_bakes"
    bl_label = "Unlink Bakes"
    bl_options = frozenset({"REGISTER", "UNDO"})

    @classmethod
    def poll(cls, context):
        return has_caustics_scene(cls, context)

    def execute(self, context):
        from ..addon.blender.materials import unlink_bakes

        self.report({"INFO"}, f"Removed the bakes from {len(unlink_bakes(context.scene))} material(s)")
        return {"FINISHED"}


_classes = (CAUSTICS_OT_link_bakes, CAUSTICS_OT_unlink_bakes)
register, unregister = bpy.utils.register_classes_factory(_classes)
