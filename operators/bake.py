"""CAUSTICS_OT_bake: bake the scene's frame range into the output folder.

From the panel (invoke) the bake is modal: one frame per timer tick, so Blender stays responsive
between frames; Esc cancels (the frames done are kept, bake.json's status says ``cancelled``); progress
shows in the status bar and the panel. From a script (``bpy.ops.caustics.bake()``, execute) it
bakes every frame before returning.
"""

import bpy

from ..addon.core.errors import CausticInputError
from .common import has_caustics_scene

TICK_SECONDS = 0.01  # timer between frames: just long enough to let Blender handle events


def _log(line):
    print(f"Caustic Volumes: {line}")


def bake_settings(operator, context):
    """``BakeSettings`` from the scene's Caustics panel, or None after reporting why not."""
    from ..addon.blender.settings import bake_settings_from_scene

    scene = context.scene
    props = scene.caustic_volumes
    frames = ((scene.frame_current,) if operator.current_frame_only
              else tuple(range(scene.frame_start, scene.frame_end + 1, max(scene.frame_step, 1))))
    if props.output_dir.startswith("//") and not bpy.data.filepath:
        operator.report({"ERROR"}, "Save the .blend file first, or choose an absolute output folder")
        return None
    return bake_settings_from_scene(scene, frames, bpy.path.abspath(props.output_dir))


class ModalBake:
    """The modal bake's work between events: one frame per ``tick``, ``cancel`` on Esc, with the
    progress in the window manager's ``caustic_volumes_bake`` and the status bar. ``outcome``:
    None while running, else ``FINISHED``, ``CANCELLED`` or ``FAILED``; ``message`` the result."""

    def __init__(self, context, settings):
        from ..addon.commands.bake import BakeJob

        self.job = BakeJob(context, settings, log=_log).start()  # raises CausticInputError
        self.outcome = None
        self.message = ""
        progress = context.window_manager.caustic_volumes_bake
        progress.running, progress.done, progress.total, progress.message = True, 0, self.job.total, ""
        context.window_manager.progress_begin(0, self.job.total)
        self._status(context)

    def tick(self, context):
        """Bake one frame; returns the outcome (None while frames remain)."""
        try:
            more = self.job.step(context)
        except CausticInputError as error:
            return self._end(context, "FAILED", str(error))
        except OSError as error:
            return self._end(context, "FAILED", f"Could not write the bake: {error}")
        except (FloatingPointError, RuntimeError) as error:  # a bug or a GPU failure
            return self._end(context, "FAILED", f"Caustic Volumes internal error: {error}")
        progress = context.window_manager.caustic_volumes_bake
        progress.done = self.job.done
        context.window_manager.progress_update(self.job.done)
        self._status(context)
        if not more:
            failed = self.job.report.failed
            message = f"Baked {self.job.done} frame(s) into {self.job.settings.out_dir}"
            if failed:
                message += (f"; {len(failed)} failed (frame {failed[0]['frame']}: {failed[0]['error']}; "
                            "see bake.json)")
            return self._end(context, "FAILED" if failed else "FINISHED", message)
        return None

    def cancel(self, context):
        try:
            self.job.cancel()
        except ReferenceError:  # the scene went away (another file loaded): the frames done stay
            pass
        return self._end(context, "CANCELLED", f"Bake cancelled after {self.job.done} of {self.job.total} frame(s); "
                                               f"the frames done are in {self.job.settings.out_dir}")

    def _status(self, context):
        job = self.job
        text = f"Baking caustics: frame {job.next_frame} ({job.done}/{job.total} done) — Esc to cancel"
        if context.workspace is not None:
            context.workspace.status_text_set(text)
        _redraw_panels(context)

    def _end(self, context, outcome, message):
        try:
            self.job.close()
        except ReferenceError:
            pass
        self.outcome, self.message = outcome, message
        progress = context.window_manager.caustic_volumes_bake
        progress.running, progress.message = False, message
        context.window_manager.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        _redraw_panels(context)
        return outcome


def _redraw_panels(context):
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


class CAUSTICS_OT_bake(bpy.types.Operator):
    """Bake caustic irradiance textures for the scene's frame range (Esc cancels)"""

    bl_idname = "caustics.bake"
    bl_label = "Bake Caustics"
    bl_options = frozenset({"REGISTER"})

    current_frame_only: bpy.props.BoolProperty(name="Current Frame Only", default=False)

    @classmethod
    def poll(cls, context):
        if not has_caustics_scene(cls, context):
            return False
        if context.window_manager.caustic_volumes_bake.running:
            cls.poll_message_set("A bake is running (Esc cancels it)")
            return False
        return True

    def execute(self, context):
        from ..addon.commands.bake import bake

        settings = bake_settings(self, context)
        if settings is None:
            return {"CANCELLED"}
        window_manager = context.window_manager
        window_manager.progress_begin(0, len(settings.frames))
        try:
            report = bake(context, settings, log=_log,
                          progress=lambda done, total, record: window_manager.progress_update(done))
        except CausticInputError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        except OSError as error:
            self.report({"ERROR"}, f"Could not write the bake: {error}")
            return {"CANCELLED"}
        except (FloatingPointError, RuntimeError) as error:  # a bug or a GPU failure
            self.report({"ERROR"}, f"Caustic Volumes internal error: {error}")
            return {"CANCELLED"}
        finally:
            window_manager.progress_end()
        for warning in report.warnings:
            self.report({"WARNING"}, warning)
        for failure in report.failed:
            self.report({"ERROR"}, f"Frame {failure['frame']} failed: {failure['error']}")
        self.report({"INFO"}, f"Baked {len(report.frames)} frame(s) into {settings.out_dir}"
                    + (f"; {len(report.failed)} failed (see bake.json)" if report.failed else ""))
        return {"FINISHED"}

    def invoke(self, context, event):
        settings = bake_settings(self, context)
        if settings is None:
            return {"CANCELLED"}
        try:
            self._bake = ModalBake(context, settings)
        except CausticInputError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        for warning in self._bake.job.report.warnings:
            self.report({"WARNING"}, warning)
        window_manager = context.window_manager
        self._timer = window_manager.event_timer_add(TICK_SECONDS, window=context.window)
        window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            outcome = self._bake.cancel(context)
        elif event.type == "TIMER":
            outcome = self._bake.tick(context)
            if outcome is None:
                return {"RUNNING_MODAL"}
        else:
            return {"PASS_THROUGH"}
        return self._finish(context, outcome)

    def cancel(self, context):  # Blender ends the operator (window closed, file loaded)
        if self._bake.outcome is None:
            self._bake.cancel(context)
        self._remove_timer(context)

    def _remove_timer(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None

    def _finish(self, context, outcome):
        self._remove_timer(context)
        level = {"FINISHED": "INFO", "CANCELLED": "WARNING"}.get(outcome, "ERROR")
        self.report({level}, self._bake.message)
        return {"FINISHED"} if outcome == "FINISHED" else {"CANCELLED"}


_classes = (CAUSTICS_OT_bake,)
register, unregister = bpy.utils.register_classes_factory(_classes)
