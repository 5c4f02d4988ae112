"""The Render properties panel: settings plus Bake and Clear buttons (kept simple for now)."""

from __future__ import annotations

import bpy

from . import properties


class PBGI_PT_bake(bpy.types.Panel):
    """pbgi settings and buttons in Properties > Render, under every render engine."""

    bl_idname = "PBGI_PT_bake"
    bl_label = "PBGI Bake"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context) -> bool:
        return context.scene is not None and hasattr(context.scene, "pbgi")

    def draw(self, context) -> None:
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        settings = context.scene.pbgi

        problem = properties.opencl_problem()
        if problem:
            box = layout.box()
            box.label(text="No OpenCL device: pbgi cannot bake here", icon="ERROR")
            box.label(text=problem)

        row = layout.row(align=True)
        row.scale_y = 1.4
        row.enabled = problem is None
        row.operator("pbgi.bake", icon="RENDER_STILL")
        layout.operator("pbgi.clear", icon="TRASH")

        layout.prop(settings, "target")
        col = layout.column(heading="Passes", align=True)
        col.prop(settings, "use_pass_direct")
        col.prop(settings, "use_pass_indirect")
        col.prop(settings, "use_pass_color")
        sub = layout.column()
        sub.active = settings.use_pass_indirect
        sub.prop(settings, "bounces")

        col = layout.column()
        if settings.target == "VERTEX_COLORS":
            col.prop(settings, "attribute_name")
            col.prop(settings, "attribute_domain")
        else:
            col.prop(settings, "image_size")
            col.prop(settings, "margin")
            col.prop(settings, "uv_layer")
        col.prop(settings, "selected_only")
        col.prop(settings, "overwrite")

        col = layout.column()
        col.prop(settings, "max_solid_angle")
        col.prop(settings, "device")
        col.separator()
        col.label(text="Advanced")
        col.prop(settings, "surfel_budget")
        col.prop(settings, "surfel_size")
        col.prop(settings, "raster_resolution")
        col.prop(settings, "light_samples")
        col.prop(settings, "world_samples")
        col.prop(settings, "traversal")
        col.prop(settings, "use_reorder")
        sub = col.column()
        sub.active = settings.use_reorder
        sub.prop(settings, "reorder_method")


classes = (PBGI_PT_bake,)
