"""Operators: `pbgi.bake` and `pbgi.clear` (INTERFACE.md). Thin: checks in `poll`, the work in
`bake_scene`, and engine errors turned into `self.report` in one place (`_run`)."""

from __future__ import annotations

import traceback

import bpy

from ..core.errors import BakeCancelled, PbgiError
from . import writeback
from .bake_scene import BakeReport, bake_scene, console_progress


def _report_messages(op: bpy.types.Operator, report: BakeReport) -> None:
    for msg in report.messages:
        op.report({"WARNING"}, msg)
    op.report({"INFO"}, report.summary())


class PBGI_OT_bake(bpy.types.Operator):
    """Bake indirect light (color bleeding) with pbgi into a color attribute on each mesh"""

    bl_idname = "pbgi.bake"
    bl_label = "Bake PBGI"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context) -> bool:
        return context.scene is not None and hasattr(context.scene, "pbgi")

    def execute(self, context):
        depsgraph = context.evaluated_depsgraph_get()
        progress = console_progress() if bpy.app.background else None
        try:
            report = bake_scene(context.scene, depsgraph, progress=progress)
        except BakeCancelled:
            self.report({"WARNING"}, "pbgi: bake cancelled; nothing was changed")
            return {"CANCELLED"}
        except PbgiError as exc:
            self.report({"ERROR"}, f"pbgi: {exc}")
            return {"CANCELLED"}
        except Exception as exc:  # a bug: say so instead of failing silently
            traceback.print_exc()
            self.report({"ERROR"}, f"pbgi: unexpected error ({type(exc).__name__}: {exc}); "
                                   f"nothing was changed")
            return {"CANCELLED"}
        _report_messages(self, report)
        if bpy.app.background:
            print(report.summary(), flush=True)
        return {"FINISHED"}

    def invoke(self, context, event):
        # Synchronous for now; the non-blocking modal bake comes with the panel work.
        return self.execute(context)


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
    """Remove the color attributes pbgi baked (only those) from the scene's meshes"""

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
        self.report({"INFO"}, f"pbgi: removed {removed} baked attribute(s)")
        return {"FINISHED"}


classes = (PBGI_OT_bake, PBGI_OT_clear)
