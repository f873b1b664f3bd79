"""CAUSTICS_OT_preview (live preview on/off) and CAUSTICS_OT_preview_snapshot (the preview drawn
offscreen from the scene camera into an EXR)."""

import os

import bpy

from ..addon.core.errors import CausticInputError
from .common import has_caustics_scene

ACTIONS = (("START", "Start", "Start the live preview"), ("STOP", "Stop", "Stop the live preview"),
           ("TOGGLE", "Toggle", "Start the live preview, or stop it when it runs"))


class CAUSTICS_OT_preview(bpy.types.Operator):
    """Draw the caustics on the receivers in every 3D viewport (Solid and Material Preview shading),
    following the animated water as the timeline plays"""

    bl_idname = "caustics.preview"
    bl_label = "Live Preview"
    bl_options = frozenset({"REGISTER"})

    action: bpy.props.EnumProperty(name="Action", items=ACTIONS, default="TOGGLE")

    @classmethod
    def poll(cls, context):
        return has_caustics_scene(cls, context)

    def execute(self, context):
        from ..addon.ui import viewport

        running = viewport.controller.active_for(context.scene)
        start = {"START": True, "STOP": False, "TOGGLE": not running}[self.action]
        if start:
            viewport.controller.start(context.scene)
            self.report({"INFO"}, "Live caustics preview on")
        elif viewport.controller.active:
            viewport.controller.stop("stopped")
            self.report({"INFO"}, "Live caustics preview off")
        return {"FINISHED"}


class CAUSTICS_OT_preview_snapshot(bpy.types.Operator):
    """Render the live preview from the scene camera into an EXR (radiance R·(K_a + strength·E)/π,
    W·m⁻²·sr⁻¹, float32 linear RGB); works headless too"""

    bl_idname = "caustics.preview_snapshot"
    bl_label = "Save Preview Snapshot"
    bl_options = frozenset({"REGISTER"})

    filepath: bpy.props.StringProperty(name="File", subtype="FILE_PATH", default="//caustics_preview.exr")
    filter_glob: bpy.props.StringProperty(default="*.exr", options={"HIDDEN"})
    width: bpy.props.IntProperty(name="Width", default=0, min=0, max=16384, subtype="PIXEL",
                                 description="Image width in pixels (0: the scene's render resolution)")
    height: bpy.props.IntProperty(name="Height", default=0, min=0, max=16384, subtype="PIXEL",
                                  description="Image height in pixels (0: the scene's render resolution)")

    @classmethod
    def poll(cls, context):
        if context.scene is None or context.scene.camera is None:
            cls.poll_message_set("The scene needs a camera")
            return False
        return True

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from ..addon.ui import viewport

        path = bpy.path.abspath(self.filepath)
        if self.filepath.startswith("//") and not bpy.data.filepath:
            self.report({"ERROR"}, "Save the .blend file first, or choose an absolute file path")
            return {"CANCELLED"}
        if not path.lower().endswith(".exr"):
            path += ".exr"
        renderer = viewport.controller.renderer if viewport.controller.active_for(context.scene) else None
        try:
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
            image, stats = viewport.snapshot(context, path, self.width or None, self.height or None, renderer)
        except CausticInputError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        except OSError as error:
            self.report({"ERROR"}, f"Could not write the snapshot: {error}")
            return {"CANCELLED"}
        except (FloatingPointError, RuntimeError) as error:  # a bug or a GPU failure
            self.report({"ERROR"}, f"Caustic Volumes internal error: {error}")
            return {"CANCELLED"}
        height, width = image.shape[:2]
        self.report({"INFO"}, f"Saved the preview ({width}×{height}, {stats.seconds * 1000:.0f} ms) to {path}")
        return {"FINISHED"}


_classes = (CAUSTICS_OT_preview, CAUSTICS_OT_preview_snapshot)
register, unregister = bpy.utils.register_classes_factory(_classes)
