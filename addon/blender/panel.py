"""The Render properties panel: Bake and Clear buttons, the running bake's progress, what the
last bake did, and the settings in sub-panels (Output, Quality, Device, Advanced).

Sub-panels come from one mixin (`bl_parent_id`), every property is drawn with
`use_property_split`, and settings that do not apply are greyed out rather than hidden.
"""

from __future__ import annotations

import textwrap

import bpy

from . import devices, preferences, preflight, preview, properties, state

WRAP = 56  # characters per line of a long message (labels do not wrap by themselves)


def wrapped_label(layout, text: str, icon: str = "NONE") -> None:
    """`text` as labels of at most WRAP characters, the icon on the first."""
    col = layout.column(align=True)
    for i, line in enumerate(textwrap.wrap(text, WRAP) or [""]):
        col.label(text=line, icon=icon if i == 0 else "BLANK1")


def auto_device_text() -> str:
    """What Automatic stands for now: the preferences' default device, or the best one."""
    default = preferences.default_device()
    for item in devices.current_items()[1:]:
        if item[0] == default:
            return f"Automatic uses {item[1]} (preferences)"
    if len(devices.current_items()) > 1:
        return f"Automatic tries {devices.current_items()[1][1]} first"
    return "Automatic: no OpenCL device found"


class _PBGIPanel:
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"

    @classmethod
    def poll(cls, context) -> bool:
        return context.scene is not None and hasattr(context.scene, "pbgi")

    def _layout(self):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        return layout


class PBGI_PT_bake(_PBGIPanel, bpy.types.Panel):
    """pbgi in Properties > Render, under every render engine."""

    bl_idname = "PBGI_PT_bake"
    bl_label = "PBGI Bake"

    def draw(self, context) -> None:
        layout = self._layout()
        problem = devices.opencl_problem()
        if problem:
            box = layout.box()
            box.label(text="No OpenCL device: pbgi cannot bake here", icon="ERROR")
            wrapped_label(box, problem)

        running = state.running_bake()
        blocker = None if problem or running else preflight.bake_problem(context.scene,
                                                                          context.view_layer)
        if blocker:  # what the greyed Bake button's tooltip says, in plain sight
            wrapped_label(layout.box(), blocker, icon="ERROR")
        row = layout.row(align=True)
        row.scale_y = 1.4
        row.enabled = problem is None and running is None
        row.operator("pbgi.bake", icon="RENDER_STILL")
        row = layout.row()
        row.enabled = running is None
        row.operator("pbgi.clear", icon="TRASH")
        if running is not None:
            layout.progress(factor=running.fraction, type="BAR", text=running.status_text())

        settings = context.scene.pbgi
        layout.prop(settings, "show_preview", icon="HIDE_OFF")
        for note in preview.notes(context, settings):
            layout.label(text=note)

        report = state.last_report()
        if report is not None:
            draw_report(layout.box(), report)


def draw_report(layout, report) -> None:
    """The last bake: objects and time, device (and any that failed), counts, stage times."""
    col = layout.column(align=True)
    stats = report.stats
    col.label(text=f"Last bake: {len(report.baked)} object(s) in {report.seconds:.1f} s",
              icon="INFO")
    col.label(text=f"Device: {stats.get('device', '?')}")
    failed = stats.get("failed_devices", [])
    if failed:
        col.label(text=f"{len(failed)} device(s) failed first (see Device)", icon="ERROR")
    counts = f"{stats.get('surfels', 0)} surfels, {stats.get('receivers', 0)} receivers"
    if stats.get("nodes"):
        counts += f", {stats['nodes']} tree nodes"
    col.label(text=counts)
    for stage, seconds in stats.get("seconds", {}).items():
        col.label(text=f"{stage}: {seconds:.2f} s")
    if report.messages:
        col.label(text=f"{len(report.messages)} note(s), first:", icon="INFO")
        wrapped_label(col, report.messages[0])


class PBGI_PT_output(_PBGIPanel, bpy.types.Panel):
    bl_idname = "PBGI_PT_output"
    bl_label = "Output"
    bl_parent_id = "PBGI_PT_bake"

    def draw(self, context) -> None:
        layout = self._layout()
        settings = context.scene.pbgi
        layout.prop(settings, "target")
        layout.prop(settings, "bake_type")
        if settings.bake_type == "AO":
            row = layout.row()
            row.alignment = "RIGHT"
            row.label(text=f"Distance {properties.world_ao_distance(context.scene):.3g} "
                           f"(World > Light Settings)", icon="WORLD")
        else:
            col = layout.column(heading="Passes", align=True)
            col.prop(settings, "use_pass_direct")
            col.prop(settings, "use_pass_indirect")
            col.prop(settings, "use_pass_color")
            sub = layout.column()
            sub.active = settings.use_pass_indirect
            sub.prop(settings, "bounces")

        vertex = settings.target == "VERTEX_COLORS"
        layout.prop(settings, "attribute_name")  # also names the images: <object>_<name>
        col = layout.column()
        col.active = vertex
        col.prop(settings, "attribute_domain")
        col = layout.column()
        col.active = not vertex
        col.prop(settings, "image_size")
        col.prop(settings, "margin")
        col.prop(settings, "image_depth")
        col.prop(settings, "uv_layer")
        col.prop(settings, "create_lightmap_uvs")
        col.prop(settings, "adaptive_texels")
        layout.prop(settings, "selected_only")


class PBGI_PT_quality(_PBGIPanel, bpy.types.Panel):
    bl_idname = "PBGI_PT_quality"
    bl_label = "Quality"
    bl_parent_id = "PBGI_PT_bake"

    def draw(self, context) -> None:
        layout = self._layout()
        settings = context.scene.pbgi
        row = layout.row(align=True)
        row.operator("pbgi.quality_preset", text="Default").preset = "DEFAULT"
        row.operator("pbgi.quality_preset", text="High").preset = "HIGH"
        layout.prop(settings, "max_solid_angle")
        layout.prop(settings, "surfel_size")
        sub = layout.column()
        sub.active = settings.surfel_size == 0.0
        sub.prop(settings, "surfel_budget")
        layout.prop(settings, "raster_resolution")
        col = layout.column()
        col.active = settings.bake_type == "DIFFUSE" and (settings.use_pass_direct
                                                         or settings.use_pass_indirect)
        col.prop(settings, "light_samples")
        col.prop(settings, "world_samples")


class PBGI_PT_device(_PBGIPanel, bpy.types.Panel):
    bl_idname = "PBGI_PT_device"
    bl_label = "Device"
    bl_parent_id = "PBGI_PT_bake"

    def draw(self, context) -> None:
        layout = self._layout()
        settings = context.scene.pbgi
        row = layout.row(align=True)
        row.prop(settings, "device")
        row.operator("pbgi.refresh_devices", text="", icon="FILE_REFRESH")
        if settings.device in ("AUTO", ""):
            layout.label(text=auto_device_text())
        report = state.last_report()
        if report is not None:
            layout.label(text=f"Last used: {report.stats.get('device', '?')}")
            for failure in report.stats.get("failed_devices", []):
                wrapped_label(layout, f"Failed, retried on the next: "
                                      f"{failure.splitlines()[0]}", icon="ERROR")
        row = layout.row()
        row.enabled = state.running_bake() is None
        row.operator("pbgi.self_test", icon="PLAY")
        prefs = preferences.get(context)
        results = list(prefs.self_test_results) if prefs is not None else state.self_test()
        preferences.draw_self_test(layout, results)


class PBGI_PT_advanced(_PBGIPanel, bpy.types.Panel):
    bl_idname = "PBGI_PT_advanced"
    bl_label = "Advanced"
    bl_parent_id = "PBGI_PT_bake"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context) -> None:
        layout = self._layout()
        settings = context.scene.pbgi
        layout.prop(settings, "overwrite")
        layout.prop(settings, "traversal")
        layout.prop(settings, "use_reorder")
        sub = layout.column()
        sub.active = settings.use_reorder
        sub.prop(settings, "reorder_method")


classes = (PBGI_PT_bake, PBGI_PT_output, PBGI_PT_quality, PBGI_PT_device, PBGI_PT_advanced)
