"""A PNG of a baked color attribute: Workbench renders a copy of the scene, flat-shaded in the
attribute's colors, auto-exposed from the baked values (the CLI's --preview, the compare
command's error picture). The user's scene, settings and materials stay as they were.
"""

from __future__ import annotations

import math
import os
from pathlib import Path


def _baked_values(scene, object_names: list[str], attribute: str):
    import numpy as np

    from .writeback import read_colors

    chunks = []
    for name in object_names:
        obj = scene.objects.get(name)
        attr = obj.data.color_attributes.get(attribute) if obj is not None else None
        if attr is not None:
            chunks.append(read_colors(attr))
    return np.concatenate(chunks) if chunks else np.zeros((0, 3), np.float32)


def _framing_camera(scene, preview_scene):
    """A camera object linked only into `preview_scene`, looking at all of `scene`'s meshes."""
    import bpy
    import numpy as np
    from mathutils import Vector

    points = []
    for obj in scene.objects:
        if obj.type == "MESH" and not obj.hide_render:
            m = np.array(obj.matrix_world)
            corners = np.array([tuple(c) for c in obj.bound_box], np.float64)
            points.append(corners @ m[:3, :3].T + m[:3, 3])
    pts = np.concatenate(points) if points else np.zeros((1, 3))
    center = 0.5 * (pts.min(0) + pts.max(0))
    radius = max(float(np.linalg.norm(pts - center, axis=1).max()), 1e-3)
    data = bpy.data.cameras.new("pbgi_preview_camera")
    cam = bpy.data.objects.new("pbgi_preview_camera", data)
    direction = Vector((1.0, -1.2, 0.8)).normalized()
    distance = radius / math.sin(0.5 * data.angle) * 1.1
    cam.location = Vector(tuple(center)) + direction * distance
    cam.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
    data.clip_end = max(data.clip_end, distance + 2 * radius)
    preview_scene.collection.objects.link(cam)
    return cam


def render_preview(scene, object_names: list[str], attribute: str, out: Path,
                   width: int = 640, auto_exposure: bool = True) -> None:
    """Render the baked color attribute (the objects' active one) with Workbench (flat,
    'attribute' colors) to `out`, auto-exposed unless `auto_exposure` is False (colors
    already in 0..1, such as the compare command's error colors).

    Renders a copy of `scene` (objects shared, render settings its own), removed afterwards,
    so the user's scene settings and materials stay as they were.
    """
    import bpy
    import numpy as np

    values = _baked_values(scene, object_names, attribute)
    level = float(np.percentile(values.max(1), 99)) if values.size else 0.0
    exposure = math.log2(0.8 / level) if level > 1e-12 and auto_exposure else 0.0
    preview = scene.copy()
    preview.name = f"{scene.name}_pbgi_preview"
    camera = None
    try:
        if preview.camera is None:
            camera = _framing_camera(scene, preview)
            preview.camera = camera
        preview.render.engine = "BLENDER_WORKBENCH"
        shading = preview.display.shading
        shading.light = "FLAT"
        shading.color_type = "VERTEX"  # the active color attribute, which the bake set
        shading.show_shadows = False
        shading.show_cavity = False
        preview.render.film_transparent = True  # the world is the user's: leave it alone
        preview.render.image_settings.color_mode = "RGBA"
        preview.view_settings.view_transform = "Standard"
        preview.view_settings.look = "None"
        preview.view_settings.exposure = max(-10.0, min(20.0, exposure))
        preview.view_settings.gamma = 1.0
        aspect = preview.render.resolution_y / max(preview.render.resolution_x, 1)
        preview.render.resolution_x = width
        preview.render.resolution_y = max(1, round(width * aspect))
        preview.render.resolution_percentage = 100
        preview.render.image_settings.file_format = "PNG"
        # Rendered under a temporary name beside it and renamed into place: an interrupted or
        # failed render never leaves a truncated PNG, nor replaces the previous one.
        staged = out.resolve().with_name(f".{out.stem}.pbgi-new.png")
        preview.render.filepath = str(staged)
        out.parent.mkdir(parents=True, exist_ok=True)
        try:
            bpy.ops.render.render(write_still=True, scene=preview.name)
            if not staged.is_file():
                raise RuntimeError(f"the preview render did not write {staged}")
            os.replace(staged, out)
        finally:
            staged.unlink(missing_ok=True)
        print(f"pbgi: preview exposure {preview.view_settings.exposure:+.2f} EV "
              f"(99th percentile of the baked values: {level:.4g})")
    finally:
        bpy.data.scenes.remove(preview)
        if camera is not None:
            cam_data = camera.data
            bpy.data.objects.remove(camera)
            bpy.data.cameras.remove(cam_data)
