"""Operators: `pbgi.bake` and `pbgi.clear` (docs/interface.md). Thin: checks in `poll`, the work in
`bake_scene`, and engine errors turned into `self.report` in one place (`_run`)."""

from __future__ import annotations

import traceback

import bpy

from ..core.errors import BakeCancelled, PbgiError
from ..core.settings import QUALITY_PRESETS
from . import preferences, preflight, preview, state, writeback
from .bake_scene import BakeReport, bake_scene, finish_bake, prepare_bake
from .bake_thread import BakeThread
from .progress import console_progress


def _report_messages(op: bpy.types.Operator, report: BakeReport) -> None:
    for msg in report.messages:
        op.report({"WARNING"}, msg)
    op.report({"INFO"}, report.summary())


def _finished(op: bpy.types.Operator, context, report: BakeReport) -> set[str]:
    """A bake's end: its report, the panel's last-bake box, and the preview when it is on."""
    _report_messages(op, report)
    state.set_last_report(report)
    settings = context.scene.pbgi
    if settings.show_preview:
        preview.apply(context, settings)  # the new result, as the user asked to see it
    return {"FINISHED"}


class PBGI_OT_bake(bpy.types.Operator):
    """Bake light (or ambient occlusion) with pbgi into each mesh's color attribute, or into
    each object's image with the Image Textures target"""

    bl_idname = "pbgi.bake"
    bl_label = "Bake PBGI"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context) -> bool:
        """Pre-flight checks (cheap: no depsgraph); the reason shows on the greyed button and
        in the error a script gets."""
        problem = preflight.bake_problem(context.scene, context.view_layer)
        if problem:
            cls.poll_message_set(problem)
            return False
        return True

    def _preflight(self, context) -> bool:
        """The checks of `poll()` again right before starting, and the preferences applied."""
        problem = preflight.bake_problem(context.scene, context.view_layer)
        if problem:
            self.report({"ERROR"}, f"pbgi: {problem}")
            return False
        preferences.apply_kernel_cache()
        return True

    def execute(self, context):
        if not self._preflight(context):
            return {"CANCELLED"}
        depsgraph = context.evaluated_depsgraph_get()
        progress = console_progress() if bpy.app.background else None
        try:
            report = bake_scene(context.scene, depsgraph, progress=progress)
        except Exception as exc:
            return self._failed(exc)
        if bpy.app.background:
            print(report.summary(), flush=True)
        return _finished(self, context, report)

    def _failed(self, exc: BaseException) -> set[str]:
        """Every failure ends here: a report that says what happened, and nothing changed."""
        if isinstance(exc, BakeCancelled):
            self.report({"WARNING"}, "pbgi: bake cancelled; nothing was changed")
        elif isinstance(exc, PbgiError):
            self.report({"ERROR"}, f"pbgi: {exc}")
        else:  # a bug: say so instead of failing silently
            traceback.print_exception(exc)
            self.report({"ERROR"}, f"pbgi: unexpected error ({type(exc).__name__}: {exc}); "
                                   f"nothing was changed")
        return {"CANCELLED"}

    def invoke(self, context, event):
        """The Bake button: the engine runs on a worker thread while Blender stays responsive;
        progress in the status bar and the cursor, Esc cancels (the scene is left as it was).
        Without a window (background mode, scripts) this is `execute()`."""
        if bpy.app.background or context.window is None:
            return self.execute(context)
        if not self._preflight(context):
            return {"CANCELLED"}
        try:
            job = prepare_bake(context.scene, context.evaluated_depsgraph_get())
        except Exception as exc:
            return self._failed(exc)
        self._thread = BakeThread(job).start()
        state.set_running(self._thread)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 100)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        thread: BakeThread = self._thread
        if event.type == "ESC":
            thread.cancel()
            thread.wait(2.0)  # a batch ends soon; the job is dropped either way
            self._end(context)
            return self._failed(BakeCancelled("cancelled"))
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if context.workspace is not None:
            context.workspace.status_text_set(thread.status_text())
        context.window_manager.progress_update(int(100 * thread.fraction))
        for area in getattr(context.screen, "areas", ()):
            if area.type == "PROPERTIES":
                area.tag_redraw()  # the panel's progress bar
        if not thread.done:
            return {"PASS_THROUGH"}
        self._end(context)
        if thread.error is not None:
            return self._failed(thread.error)
        try:
            report = finish_bake(thread.job)
        except Exception as exc:
            return self._failed(exc)
        return _finished(self, context, report)

    def _end(self, context) -> None:
        state.set_running(None)
        wm = context.window_manager
        if getattr(self, "_timer", None) is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)


def _clear_meshes(context) -> list:
    scene = context.scene
    selected_only = bool(scene.pbgi.selected_only)
    meshes = {}
    for obj in scene.objects:
        if obj.type != "MESH" or obj.data is None:
            continue
        if selected_only and not obj.select_get():
            continue
        meshes[obj.data.as_pointer()] = obj.data
    return list(meshes.values())


class PBGI_OT_clear(bpy.types.Operator):
    """Remove the color attributes and images pbgi baked (only those) from the scene's meshes"""

    bl_idname = "pbgi.clear"
    bl_label = "Clear PBGI"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context) -> bool:
        return context.scene is not None and hasattr(context.scene, "pbgi")

    def execute(self, context):
        removed = 0
        for mesh in _clear_meshes(context):
            if mesh.library is not None:
                continue
            removed += len(writeback.clear_attributes(mesh))
            removed += len(writeback.clear_uv_maps(mesh))
        scene = context.scene
        objects = None
        if scene.pbgi.selected_only:
            objects = {o.name for o in scene.objects if o.type == "MESH" and o.select_get()}
        images = writeback.clear_images(objects)
        self.report({"INFO"}, f"pbgi: removed {removed} baked attribute(s) or UV map(s) and "
                              f"{len(images)} baked image(s)")
        return {"FINISHED"}


class PBGI_OT_quality_preset(bpy.types.Operator):
    """Set the quality settings (max solid angle, surfel budget, raster resolution, light
    samples) to a preset"""

    bl_idname = "pbgi.quality_preset"
    bl_label = "Quality Preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: bpy.props.EnumProperty(
        name="Preset",
        items=[("DEFAULT", "Default", "The default quality: fast, a few percent from Cycles"),
               ("HIGH", "High", "Finer clusters, 3x the surfels, 16 x 16 raster faces, 64 "
                                "shadow rays per soft lamp: several times slower, closer")],
        default="DEFAULT")

    @classmethod
    def poll(cls, context) -> bool:
        return context.scene is not None and hasattr(context.scene, "pbgi")

    def execute(self, context):
        settings = context.scene.pbgi
        settings.surfel_size = 0.0  # the budget decides the density
        for name, value in QUALITY_PRESETS[self.preset].items():
            setattr(settings, name, value)
        return {"FINISHED"}


classes = (PBGI_OT_bake, PBGI_OT_clear, PBGI_OT_quality_preset)
