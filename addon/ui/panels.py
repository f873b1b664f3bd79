"""The Caustics tab in the 3D viewport's sidebar: the live preview, setting a scene up (Auto-detect,
Add Example Pool, what was found), the settings, and the bake."""

import bpy

LEVEL_ICONS = {"OK": "CHECKMARK", "WARNING": "ERROR", "ERROR": "CANCEL"}


class _Caustics:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Caustics"

    @classmethod
    def poll(cls, context):
        return context.scene is not None and getattr(context.scene, "caustic_volumes", None) is not None


class CAUSTICS_PT_main(_Caustics, bpy.types.Panel):
    bl_label = "Caustic Volumes"
    bl_idname = "CAUSTICS_PT_main"

    def draw(self, context):
        from . import viewport

        layout = self.layout
        props = context.scene.caustic_volumes
        active = props.preview_active
        row = layout.row(align=True)
        row.scale_y = 1.4
        row.operator("caustics.preview", text="Live Preview", icon="PAUSE" if active else "PLAY",
                     depress=active).action = "TOGGLE"
        status = viewport.controller.status()
        last = viewport.controller.renderer.last if active else None
        column = layout.column(align=True)
        if last is not None and last.path != viewport.NOTHING:
            column.label(text=f"Frame time {last.seconds * 1000:.0f} ms ({last.path}, {last.quality})", icon="TIME")
        if status:
            column.label(text=status, icon="INFO")
        row = layout.row(align=True)
        row.operator("caustics.auto_detect", icon="VIEWZOOM")
        row.operator("caustics.add_example_pool", icon="MOD_OCEAN")
        if props.findings:
            box = layout.box().column(align=True)
            for item in props.findings:
                name = f" {item.object_name}" if item.object_name else ""
                box.label(text=f"{item.role}{name}: {item.reason}", icon=LEVEL_ICONS.get(item.level, "DOT"))
        obj = context.object
        if obj is not None:
            layout.use_property_split = True
            layout.prop(obj.caustic_volumes, "role", text=f"{obj.name} Role")


def _columns(layout, props, *groups):
    """Property-split columns of ``props``, one per group of names (a name or (name, label))."""
    layout.use_property_split = True
    for group in groups:
        column = layout.column()
        for item in group:
            name, label = item if isinstance(item, tuple) else (item, None)
            if label is None:
                column.prop(props, name)
            else:
                column.prop(props, name, text=label)
    return layout


class CAUSTICS_PT_settings(_Caustics, bpy.types.Panel):
    bl_label = "Settings"
    bl_idname = "CAUSTICS_PT_settings"
    bl_parent_id = "CAUSTICS_PT_main"

    def draw(self, context):
        props = context.scene.caustic_volumes
        layout = _columns(self.layout, props,
                          ("light", "light_scale", "ior", "mode", ("ambient", "Ambient K_a (W/m²)")),
                          ("normals", "refine", "refine_adaptive"), ("shadows", "shadow_tolerance", "reflections"),
                          ("preview_strength", "preview_scale"), ("preview_shafts", "shaft_strength"))
        layout.operator("caustics.preview_snapshot", icon="IMAGE_DATA")


class CAUSTICS_PT_bake(_Caustics, bpy.types.Panel):
    bl_label = "Bake"
    bl_idname = "CAUSTICS_PT_bake"
    bl_parent_id = "CAUSTICS_PT_main"

    def draw(self, context):
        props = context.scene.caustic_volumes
        texels = ("resolution", "integration") + (("samples",) if props.integration == "points" else ())
        layout = _columns(self.layout, props, texels, ("output_dir",))
        progress = context.window_manager.caustic_volumes_bake
        if progress.running:
            text = f"Frame {progress.done}/{progress.total} (Esc to cancel)"
            factor = progress.done / max(progress.total, 1)
            if hasattr(layout, "progress"):
                layout.progress(factor=factor, type="BAR", text=text)
            else:
                layout.label(text=text)
        else:
            layout.operator("caustics.bake", icon="RENDER_ANIMATION")
            if progress.message:
                layout.label(text=progress.message, icon="INFO")
        row = layout.row(align=True)
        row.operator("caustics.link_bakes", icon="NODE_MATERIAL")
        row.operator("caustics.unlink_bakes", icon="X")
        report = context.window_manager.caustic_volumes_report
        layout.operator("caustics.report", icon="GRAPH")
        if report.message:
            layout.label(text=report.message, icon="TIME" if report.running else "INFO")
        if len(report.lines):
            box = layout.box().column(align=True)
            for line in report.lines:
                box.label(text=line.text)


_classes = (CAUSTICS_PT_main, CAUSTICS_PT_settings, CAUSTICS_PT_bake)
register, unregister = bpy.utils.register_classes_factory(_classes)
