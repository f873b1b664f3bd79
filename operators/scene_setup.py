"""CAUSTICS_OT_auto_detect (assign the roles, list what was found) and CAUSTICS_OT_add_example_pool
(the demo pool with animated water, added to the open file)."""

import bpy

from .common import has_caustics_scene


def _detect(scene):
    from ..addon.ui.auto_detect import assign_roles, check_scene, store_findings

    check = check_scene(scene)
    changed = assign_roles(scene, check)
    check = check_scene(scene)  # the list as the roles now stand
    store_findings(scene, check)
    return check, changed


class CAUSTICS_OT_auto_detect(bpy.types.Operator):
    """Find the water, the light, the receivers and the occluders, set their Caustic Roles (and the
    IOR from the water's material), and list what is missing or wrong"""

    bl_idname = "caustics.auto_detect"
    bl_label = "Auto-detect"
    bl_options = frozenset({"REGISTER", "UNDO"})

    @classmethod
    def poll(cls, context):
        return has_caustics_scene(cls, context)

    def execute(self, context):
        check, changed = _detect(context.scene)
        errors = [f for f in check.findings if f.level == "ERROR"]
        if errors:
            self.report({"WARNING"}, f"{len(errors)} problem(s): {errors[0].reason}")
        else:
            counts = {role: sum(f.role == role and f.level == "OK" for f in check.findings)
                      for role in ("Receiver", "Occluder")}
            self.report({"INFO"}, f"Water {check.roles.water.name}, light {check.roles.light.name}, "
                                  f"{counts['Receiver']} receiver(s), {counts['Occluder']} occluder(s); "
                                  f"{changed} role(s) set")
        return {"FINISHED"}


class CAUSTICS_OT_add_example_pool(bpy.types.Operator):
    """Add the demo pool (animated water, floor, walls, a sphere, a box, a diving board, a sun and a
    camera) to this file, in its own collection, ready for the live preview"""

    bl_idname = "caustics.add_example_pool"
    bl_label = "Add Example Pool"
    bl_options = frozenset({"REGISTER", "UNDO"})

    grid: bpy.props.IntProperty(name="Water Grid", default=120, min=8, max=1000,
                                description="Water vertices per side (the paper's sizes: 120, 160, 200)")

    def execute(self, context):
        from ..examples import pool_scene

        if context.mode != "OBJECT":
            bpy.ops.object.mode_set(mode="OBJECT")
        objects = pool_scene.add_pool(context.scene, self.grid)
        context.scene.caustic_volumes.light = objects["Sun"]
        check, _ = _detect(context.scene)
        self.report({"INFO"} if check.ok else {"WARNING"},
                    f"Added the example pool ({self.grid}² water)" + ("" if check.ok else
                                                                     "; see the panel's status list"))
        return {"FINISHED"}


_classes = (CAUSTICS_OT_auto_detect, CAUSTICS_OT_add_example_pool)
register, unregister = bpy.utils.register_classes_factory(_classes)
