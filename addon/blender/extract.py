"""The evaluated depsgraph as the engine's `SceneArrays`, plus what write-back needs.

How it works: we walk `depsgraph.object_instances`, so modifiers, geometry nodes, collection
instances and curves/text (which appear as mesh instances of themselves) all arrive as
evaluated meshes with their world matrix. Each mesh is read once with `foreach_get` (freed in
`finally`), transformed in float64 (normals by the inverse transpose, winding swapped for a
negative determinant), and only at the end shifted by the scene's center and rounded to float32,
so an object 1e6 units from the origin keeps its precision.

The parts live in their own modules: `mesh_read.py` (one mesh into arrays, the corner
projection), `material_table.py` (materials and their textures), `visibility.py` (which
objects count); this one walks the instances and assembles `SceneArrays` and the targets.

Mesh objects that may receive the bake become `BakeTarget`s: corners of the *original* mesh
(the one a color attribute is written to) with world positions and normals. When modifiers keep
the topology, the evaluated corners map one to one; when they change it (subdivision, array),
each original corner is placed at its nearest point on the evaluated surface.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..core.scene import SceneArrays
from . import lights as light_io
from .material_table import MaterialTable, slot_rows
from .mesh_read import (
    MeshArrays,
    face_centers,
    face_normals,
    fill_bad_normals,
    project_corners,
    read_mesh,
    same_topology,
    unit_rows,
)
from .visibility import GEOMETRY_TYPES, instance_name, render_visible_collections, renders

_RELATIVE_AREA_EPS = 1e-12  # a triangle below this fraction of the object's diagonal^2 is empty


@dataclass
class BakeTarget:
    """One mesh object whose original mesh data receives the bake.

    - `object_name`, `mesh_name`: for messages; `mesh` is the original `bpy.types.Mesh`.
    - `position`: float64 (K, 3), world position relative to `Extraction.origin`.
    - `corner_point`: int64 (C,), row of `position` for each corner of the original mesh.
    - `corner_normal`: float32 (C, 3), world unit normal of each corner.
    - `corner_albedo`: float32 (C, 3), diffuse albedo of each corner's material.
    - `corner_vertex`: int64 (C,), the original mesh's vertex of each corner (POINT domain).
    - `corner_face_center`: float64 (C, 3), center of each corner's face, relative to
      `Extraction.origin` (receivers move a little toward it: see `vertex_receivers`).
    - `corner_face_normal`: float64 (C, 3), unit geometric normal of each corner's face
      (receivers moving toward the face centers stay above these planes).
    - `vertex_count`: vertices of the original mesh.
    - `projected`: True when modifiers change the topology and corners were projected.
    - `triangle_start`, `triangle_stop`: the rows of `Extraction.scene`'s triangles that are
      this object's evaluated surface (the image target bakes those).
    - `triangle_corners`: int64 (T, 3), evaluated-mesh corners of those triangles.
    - `uv_layers`: evaluated mesh's UV maps, name -> float32 (corners, 2), read for the image
      target (`extract_scene(uv_maps=True)`) or textured materials; `uv_active`: the active
      map's name ("" when the mesh has none).
    """

    object_name: str
    mesh_name: str
    mesh: object
    position: np.ndarray
    corner_point: np.ndarray
    corner_normal: np.ndarray
    corner_albedo: np.ndarray
    corner_vertex: np.ndarray
    corner_face_center: np.ndarray
    corner_face_normal: np.ndarray
    vertex_count: int
    projected: bool = False
    triangle_start: int = 0
    triangle_stop: int = 0
    triangle_corners: np.ndarray | None = None
    uv_layers: dict = field(default_factory=dict)
    uv_active: str = ""

    def triangle_uv(self, name: str = "") -> tuple[np.ndarray, str] | None:
        """(float32 (T, 3, 2) UVs of the baked triangles in UV map `name` ("" = the active
        one), the map's name), or None when the mesh has no such map."""
        name = name or self.uv_active
        layer = self.uv_layers.get(name)
        if layer is None or self.triangle_corners is None:
            return None
        return layer[self.triangle_corners], name


@dataclass
class Extraction:
    """What `extract_scene` found: the engine's input, the write-back targets and messages.

    `origin` (float64 (3,)) was subtracted from every position in `scene` and `targets`.
    `messages` are user-facing lines (skipped objects, fallbacks), each naming the object.
    """

    scene: SceneArrays
    origin: np.ndarray
    targets: list[BakeTarget] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)


@dataclass
class _Part:
    name: str
    world_co: np.ndarray        # float64 (V, 3)
    corner_vertex: np.ndarray
    corner_normal: np.ndarray   # float64 (C, 3) world unit
    corner_material: np.ndarray  # int64 (C,), row of the scene's material table
    tri_corners: np.ndarray     # int64 (T, 3), winding fixed, degenerate ones removed
    tri_material: np.ndarray
    corner_uv: np.ndarray       # float32 (C, 2), UV each corner's material texture reads
    corner_color: np.ndarray    # float32 (C, 3), color attribute each corner's material reads
    uv_layers: dict = field(default_factory=dict)
    uv_active: str = ""
    tri_offset: int = 0         # first row of this part's triangles in the scene arrays


def _transform(arrays: MeshArrays, matrix: np.ndarray, name: str, rows: np.ndarray,
               messages: list[str], materials: MaterialTable) -> _Part | None:
    """World-space part of one instance, or None (with a message) when nothing is left."""
    lin, offset = matrix[:3, :3], matrix[:3, 3]
    det = float(np.linalg.det(lin))
    if not np.isfinite(det) or abs(det) < 1e-30:
        messages.append(f"Object '{name}' has a zero or invalid scale; skipped")
        return None
    world_co = arrays.co @ lin.T + offset
    normal = unit_rows(arrays.corner_normal @ np.linalg.inv(lin))
    tri = arrays.tri_corners
    if det < 0:  # mirrored: keep (v1 - v0) x (v2 - v0) pointing outward
        tri = tri[:, [0, 2, 1]]
    p = world_co[arrays.corner_vertex[tri]]  # (T, 3, 3)
    finite = np.all(np.isfinite(p), axis=(1, 2))
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    good_co = world_co[np.all(np.isfinite(world_co), axis=1)]
    diag = float(np.linalg.norm(good_co.max(0) - good_co.min(0))) if good_co.size else 0.0
    empty = finite & ~(area > _RELATIVE_AREA_EPS * diag * diag)
    keep = finite & ~empty
    if np.any(~finite):
        messages.append(f"Object '{name}': skipped {int(np.sum(~finite))} triangles with NaN "
                        f"or infinite coordinates")
    if np.any(empty):
        messages.append(f"Object '{name}': skipped {int(np.sum(empty))} zero-area triangles")
    if not np.any(keep):
        messages.append(f"Object '{name}' has no faces with area; skipped")
        return None
    corner_material = slot_rows(arrays.corner_slot, rows)
    corner_uv, corner_color = materials.corner_inputs(arrays, corner_material, name, messages)
    return _Part(name=name, world_co=world_co, corner_vertex=arrays.corner_vertex,
                 corner_normal=normal, corner_material=corner_material,
                 tri_corners=tri[keep], tri_material=slot_rows(arrays.tri_slot[keep], rows),
                 corner_uv=corner_uv, corner_color=corner_color, uv_layers=arrays.uv_layers,
                 uv_active=arrays.uv_active)


def _make_target(obj, arrays: MeshArrays, matrix: np.ndarray, part: _Part,
                 material_albedo: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
                 ) -> BakeTarget:
    """The write-back target of mesh object `obj` (original), positions in world float64.
    `material_albedo(rows, uv, color)` gives the albedo at corners."""
    mesh = obj.data
    lin, offset = matrix[:3, :3], matrix[:3, 3]
    surface = dict(triangle_start=part.tri_offset,
                   triangle_stop=part.tri_offset + part.tri_corners.shape[0],
                   triangle_corners=part.tri_corners, uv_layers=part.uv_layers,
                   uv_active=part.uv_active)
    if same_topology(mesh, arrays):
        normal = fill_bad_normals(part.corner_normal, part.corner_vertex)
        return BakeTarget(
            object_name=obj.name, mesh_name=mesh.name, mesh=mesh, position=part.world_co,
            corner_point=part.corner_vertex, corner_normal=normal.astype(np.float32),
            corner_albedo=material_albedo(part.corner_material, part.corner_uv,
                                          part.corner_color),
            corner_vertex=part.corner_vertex,
            corner_face_center=face_centers(part.world_co[part.corner_vertex],
                                             arrays.corner_polygon),
            corner_face_normal=face_normals(part.world_co[part.corner_vertex],
                                             arrays.corner_polygon),
            vertex_count=len(mesh.vertices), **surface)
    local_pos, local_normal, tri_index, local_center = project_corners(mesh, arrays)
    normal = unit_rows(local_normal @ np.linalg.inv(lin))
    cv = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", cv)
    nearest_corner = arrays.tri_corners[tri_index, 0]  # the albedo of the nearest triangle
    albedo = material_albedo(part.corner_material[nearest_corner], part.corner_uv[nearest_corner],
                             part.corner_color[nearest_corner])
    return BakeTarget(
        object_name=obj.name, mesh_name=mesh.name, mesh=mesh,
        position=local_pos @ lin.T + offset, corner_point=np.arange(cv.shape[0]),
        corner_normal=normal.astype(np.float32), corner_albedo=albedo,
        corner_vertex=cv.astype(np.int64), corner_face_center=local_center @ lin.T + offset,
        corner_face_normal=normal.astype(np.float64),
        vertex_count=len(mesh.vertices), projected=True, **surface)


def extract_scene(scene, depsgraph, *,
                  want_target: Callable[[object], bool] | None = None,
                  needs_light: bool = True, uv_maps: bool = False) -> Extraction:
    """Read `depsgraph` (evaluated for `scene`) into `SceneArrays` and bake targets.

    `want_target(obj)` (original object) says which mesh objects receive the bake (default:
    all); every visible object casts and bounces light either way. `needs_light`: the passes
    baked need light (not COLOR alone), so a scene without any is worth a warning.
    `uv_maps`: read every mesh's UV maps (the image target bakes into them).
    """
    messages: list[str] = []
    view_layer = depsgraph.view_layer
    visible = render_visible_collections(view_layer) if view_layer is not None else None
    materials = MaterialTable(messages)
    parts: list[_Part] = []
    light_parts: list[dict] = []
    target_specs: list[tuple[object, MeshArrays, np.ndarray, _Part]] = []
    cache: dict[tuple[int, int], tuple[MeshArrays, np.ndarray] | None] = {}
    mesh_owners: set[str] = set()
    other_geometry: dict[str, str] = {}
    hidden: set[str] = set()
    not_baked: set[str] = set()
    faceless: dict[str, None] = {}  # ordered set of parts without faces

    for instance in depsgraph.object_instances:
        obj = instance.object
        original = obj.original
        parent = instance.parent.original if instance.is_instance and instance.parent else None
        if (not renders(original, visible, instance.is_instance)
                or (parent is not None and parent.hide_render)):
            if original.name not in hidden and obj.type in GEOMETRY_TYPES:
                messages.append(f"Object '{original.name}' is hidden from render; it is not "
                                f"baked and casts no light (enable it in renders to include it)")
            hidden.add(original.name)
            continue
        matrix = np.array(instance.matrix_world, np.float64)
        if obj.type == "LIGHT":
            light = light_io.light_params(obj, matrix, messages)
            if light is not None:
                light_parts.append(light)
            continue
        if obj.type not in GEOMETRY_TYPES:
            continue
        if obj.type != "MESH":
            # Curves, text, surfaces and metaballs come back as mesh instances of themselves.
            other_geometry.setdefault(original.name, obj.type)
            continue
        mesh_owners.add(original.name)
        name = instance_name(instance, obj)
        key = (obj.as_pointer(), obj.data.as_pointer() if obj.data else 0)
        if key not in cache:
            mesh = obj.to_mesh()
            try:
                if mesh is None or len(mesh.polygons) == 0:
                    cache[key] = None
                else:
                    rows = materials.rows_for(obj, mesh)
                    textured, colored = materials.sources(rows)
                    cache[key] = (read_mesh(mesh, uv_maps or textured, colored), rows)
            finally:
                obj.to_mesh_clear()
        entry = cache[key]
        if entry is None:
            faceless.setdefault(name, None)
            continue
        arrays, rows = entry
        part = _transform(arrays, matrix, name, rows, messages, materials)
        if part is None:
            continue
        parts.append(part)
        is_target = (not instance.is_instance and original.type == "MESH"
                     and (want_target is None or want_target(original)))
        if is_target:
            target_specs.append((original, arrays, matrix, part))
        elif original.type != "MESH" and original.name not in not_baked:
            # Curves and text evaluate to mesh instances of themselves.
            not_baked.add(original.name)
            messages.append(f"Object '{original.name}' ({original.type.lower()}) casts and "
                            f"bounces light but is not baked: color attributes need a mesh "
                            f"(convert it to a mesh to bake it)")

    with_faces = {p.name for p in parts}
    for name in faceless:
        if name not in with_faces:  # a geometry-nodes object may have only instances
            messages.append(f"Object '{name}' has no faces; skipped")
    for name, kind in sorted(other_geometry.items()):
        if name not in mesh_owners:
            messages.append(f"Object '{name}' ({kind.lower()}) has no faces; skipped")
    if view_layer is not None:
        for obj in view_layer.objects:
            if (obj.type in GEOMETRY_TYPES and obj.name not in hidden
                    and obj.name not in mesh_owners and obj.name not in other_geometry
                    and renders(obj, visible, False)
                    and not obj.visible_get(view_layer=view_layer)):
                messages.append(f"Object '{obj.name}' is hidden in the viewport, so it is left "
                                f"out of the bake; unhide it to include it")

    offset = 0
    for part in parts:
        part.tri_offset = offset
        offset += part.tri_corners.shape[0]
    origin = _scene_origin(parts)
    scene_arrays = _scene_arrays(parts, materials, light_parts, origin, scene, messages)
    maps = scene_arrays.albedo_maps
    constant = scene_arrays.material_albedo

    def corner_albedo(rows, uv, color):
        if maps is None:
            return constant[rows]
        return maps.albedo(rows, uv, color, constant)

    targets = [_make_target(obj, arrays, matrix, part, corner_albedo)
               for obj, arrays, matrix, part in target_specs]
    for target in targets:
        target.position = target.position - origin
        target.corner_face_center = target.corner_face_center - origin
    if needs_light and (scene_arrays.lights.count == 0
                        and not np.any(scene_arrays.material_emission > 0)
                        and not np.any(scene_arrays.world_color > 0)):
        messages.append("The scene has no lights, no emissive materials and a black world: "
                        "the baked light will be black")
    return Extraction(scene=scene_arrays, origin=origin, targets=targets, messages=messages)


def _scene_origin(parts: list[_Part]) -> np.ndarray:
    """The area-weighted median of the triangle centroids, per axis (float64); positions are
    stored relative to it. A median, not the center of the bounds: one stray object far away
    must not move the origin off the scene, where float32 would blur the scene's geometry."""
    if not parts:
        return np.zeros(3)
    tri = np.concatenate([part.world_co[part.corner_vertex[part.tri_corners]]
                          for part in parts])
    tri = tri[np.all(np.isfinite(tri), axis=(1, 2))]
    if tri.shape[0] == 0:
        return np.zeros(3)
    centroid = tri.mean(axis=1)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    weight = area + 1e-30  # zero-area triangles still count when nothing has area
    origin = np.empty(3)
    for axis in range(3):
        order = np.argsort(centroid[:, axis], kind="stable")
        cum = np.cumsum(weight[order])
        origin[axis] = centroid[order[np.searchsorted(cum, 0.5 * cum[-1])], axis]
    return origin


def _scene_arrays(parts: list[_Part], materials: MaterialTable, light_parts: list[dict],
                  origin: np.ndarray, scene, messages: list[str]) -> SceneArrays:
    lights = light_io.lights_table(light_parts, origin)
    if parts:
        vertices = np.concatenate([(p.world_co - origin)[p.corner_vertex[p.tri_corners]]
                                   for p in parts])
        normals = np.concatenate([p.corner_normal[p.tri_corners] for p in parts])
        material = np.concatenate([p.tri_material for p in parts])
        owner = np.concatenate([np.full(p.tri_corners.shape[0], i) for i, p in enumerate(parts)])
        tri_uv = np.concatenate([p.corner_uv[p.tri_corners] for p in parts])
        tri_color = np.concatenate([p.corner_color[p.tri_corners] for p in parts])
    else:
        vertices = np.zeros((0, 3, 3))
        normals = np.zeros((0, 3, 3))
        material = owner = np.zeros(0, np.int64)
        tri_uv = np.zeros((0, 3, 2), np.float32)
        tri_color = np.zeros((0, 3, 3), np.float32)
    return SceneArrays(
        triangle_vertices=vertices.astype(np.float32),
        triangle_normals=normals.astype(np.float32),
        triangle_material=material.astype(np.int32),
        material_albedo=np.asarray(materials.albedo, np.float32),
        material_emission=np.asarray(materials.emission, np.float32),
        lights=lights,
        world_color=light_io.world_color(scene, messages),
        triangle_object=owner.astype(np.int32),
        object_names=tuple(p.name for p in parts),
        material_names=tuple(materials.names),
        albedo_maps=materials.maps(tri_uv, tri_color),
    )
