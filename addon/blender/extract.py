"""The evaluated depsgraph as the engine's `SceneArrays`, plus what write-back needs.

How it works: we walk `depsgraph.object_instances`, so modifiers, geometry nodes, collection
instances and curves/text (which appear as mesh instances of themselves) all arrive as
evaluated meshes with their world matrix. Each mesh is read once with `foreach_get` (freed in
`finally`), transformed in float64 (normals by the inverse transpose, winding swapped for a
negative determinant), and only at the end shifted by the scene's center and rounded to float32,
so an object 1e6 units from the origin keeps its precision.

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
from ..core.textures import SOURCE_COLOR_ATTRIBUTE, SOURCE_CONSTANT, AlbedoMaps, Texture
from . import lights as light_io
from .image_read import image_pixels
from .materials import material_props

GEOMETRY_TYPES = {"MESH", "CURVE", "SURFACE", "FONT", "META", "CURVES", "POINTCLOUD", "VOLUME"}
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
class _MeshArrays:
    """One evaluated mesh in its local space."""

    co: np.ndarray              # float64 (V, 3)
    corner_vertex: np.ndarray   # int64 (C,)
    corner_normal: np.ndarray   # float64 (C, 3)
    corner_slot: np.ndarray     # int64 (C,), material slot of the corner's face
    corner_polygon: np.ndarray  # int64 (C,), the corner's face
    tri_corners: np.ndarray     # int64 (T, 3)
    tri_slot: np.ndarray        # int64 (T,)
    polygon_count: int
    uv_layers: dict = field(default_factory=dict)  # name -> float32 (C, 2)
    uv_active: str = ""
    uv_render: str = ""
    colors: dict = field(default_factory=dict)     # color attribute name -> float32 (C, 3)
    color_render: str = ""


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


def _read_mesh(mesh, uv_maps: bool = False, colors: bool = False) -> _MeshArrays:
    """One evaluated mesh's arrays; its UV maps only when `uv_maps`, its color attributes only
    when `colors` (textured materials and the image target need them, nothing else does)."""
    nv, nc, npoly = len(mesh.vertices), len(mesh.loops), len(mesh.polygons)
    co = np.empty(nv * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    corner_vertex = np.empty(nc, np.int32)
    mesh.loops.foreach_get("vertex_index", corner_vertex)
    normals = np.empty(nc * 3, np.float32)
    if nc:
        mesh.corner_normals.foreach_get("vector", normals)
    loop_total = np.empty(npoly, np.int32)
    mesh.polygons.foreach_get("loop_total", loop_total)
    poly_slot = np.empty(npoly, np.int32)
    mesh.polygons.foreach_get("material_index", poly_slot)
    tris = mesh.loop_triangles
    nt = len(tris)
    tri_corners = np.empty(nt * 3, np.int32)
    tris.foreach_get("loops", tri_corners)
    tri_slot = np.empty(nt, np.int32)
    tris.foreach_get("material_index", tri_slot)
    uv_layers = {}
    for layer in mesh.uv_layers if uv_maps else ():
        uv = np.empty(nc * 2, np.float32)
        if nc:
            layer.data.foreach_get("uv", uv)
        uv_layers[layer.name] = uv.reshape(-1, 2)
    active = mesh.uv_layers.active
    render = next((la for la in mesh.uv_layers if la.active_render), active)
    corner_vertex64 = corner_vertex.astype(np.int64)
    return _MeshArrays(
        co=co.reshape(-1, 3).astype(np.float64),
        corner_vertex=corner_vertex64,
        corner_normal=normals.reshape(-1, 3).astype(np.float64),
        corner_slot=np.repeat(poly_slot, loop_total).astype(np.int64),
        corner_polygon=np.repeat(np.arange(npoly), loop_total).astype(np.int64),
        tri_corners=tri_corners.reshape(-1, 3).astype(np.int64),
        tri_slot=tri_slot.astype(np.int64),
        polygon_count=npoly,
        uv_layers=uv_layers,
        uv_active=active.name if active is not None else "",
        uv_render=render.name if render is not None else "",
        colors=_read_colors(mesh, corner_vertex64) if colors else {},
        color_render=_render_color_name(mesh),
    )


def _read_colors(mesh, corner_vertex: np.ndarray) -> dict:
    """The mesh's color attributes per corner (POINT ones spread to corners), linear RGB."""
    out = {}
    for attr in mesh.color_attributes:
        if attr.domain not in ("POINT", "CORNER"):
            continue
        rgba = np.empty(len(attr.data) * 4, np.float32)
        if len(attr.data):
            attr.data.foreach_get("color", rgba)  # linear, also for byte attributes
        rgb = rgba.reshape(-1, 4)[:, :3]
        out[attr.name] = rgb[corner_vertex] if attr.domain == "POINT" else rgb
    return out


def _render_color_name(mesh) -> str:
    attrs = mesh.color_attributes
    index = getattr(attrs, "render_color_index", -1)
    if 0 <= index < len(attrs):
        return attrs[index].name
    return attrs.active_color.name if attrs.active_color is not None else ""


def _unit(v: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """Rows of `v` normalized; zero or non-finite rows become `fallback` (default +Z)."""
    length = np.linalg.norm(v, axis=1, keepdims=True)
    ok = np.isfinite(length) & (length > 1e-30)
    out = np.where(ok, v / np.where(ok, length, 1.0), 0.0)
    bad = ~ok[:, 0]
    if np.any(bad):
        out[bad] = (np.array([0.0, 0.0, 1.0]) if fallback is None else fallback[bad])
    return out


def render_visible_collections(view_layer) -> set[str]:
    """Names of the collections whose objects render in `view_layer` (not excluded, not
    hidden from render, nor under such a collection)."""
    visible: set[str] = set()

    def walk(layer_collection, hidden: bool) -> None:
        coll = layer_collection.collection
        hidden = hidden or layer_collection.exclude or coll.hide_render
        if not hidden:
            visible.add(coll.name_full)
        for child in layer_collection.children:
            walk(child, hidden)

    walk(view_layer.layer_collection, False)
    return visible


def _renders(obj, visible_collections: set[str] | None, is_instance: bool) -> bool:
    """False when `obj` (original) is hidden from render, itself or through its collections.

    An instance's object may sit in a collection that is not in the view layer at all (only
    instanced), so for instances only the object's own flag counts.
    """
    if obj.hide_render:
        return False
    if is_instance or visible_collections is None:
        return True
    return any(c.name_full in visible_collections for c in obj.users_collection)


class _MaterialTable:
    """Rows of material albedo/emission, one per distinct material (row 0: no material), and
    the color sources of textured ones (`maps`)."""

    def __init__(self, messages: list[str]):
        self.keys: dict[str, int] = {}
        self.names: list[str] = ["(no material)"]
        self.albedo: list[tuple[float, float, float]] = [material_props(None).albedo]
        self.emission: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)]
        self.source: list[int] = [SOURCE_CONSTANT]
        self.gain: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)]
        self.bias: list[tuple[float, float, float]] = [material_props(None).albedo]
        self.uv_map: list[str] = [""]      # "" = the mesh's default (active render) UV map
        self.attribute: list[str] = [""]   # "" = the mesh's active render color attribute
        self.textures: list[Texture] = []
        self.texture_keys: dict[tuple, int] = {}
        self.messages = messages

    def _texture(self, source) -> int:
        """Row of `source`'s image in `textures`, reading its pixels once; SOURCE_CONSTANT
        when it has none."""
        key = (source.image.name_full, source.interpolation, source.extension)
        if key not in self.texture_keys:
            pixels, warnings = image_pixels(source.image)
            self.messages.extend(warnings)
            if pixels is None:
                self.texture_keys[key] = SOURCE_CONSTANT
            else:
                self.texture_keys[key] = len(self.textures)
                self.textures.append(Texture(pixels, source.interpolation, source.extension,
                                             source.image.name))
        return self.texture_keys[key]

    def row(self, material) -> int:
        if material is None:
            return 0
        original = getattr(material, "original", None) or material
        key = original.name_full
        row = self.keys.get(key)
        if row is None:
            props = material_props(material)
            self.messages.extend(props.warnings)
            row = len(self.names)
            self.keys[key] = row
            self.names.append(original.name)
            self.albedo.append(props.albedo)
            self.emission.append(props.emission)
            src = props.source
            kind = SOURCE_CONSTANT
            if src is not None and src.kind == "IMAGE":
                kind = self._texture(src)
                if kind == SOURCE_CONSTANT:
                    self.messages.append(f"Material '{original.name}': its image texture has "
                                         f"no pixels; using a constant albedo")
            elif src is not None:
                kind = SOURCE_COLOR_ATTRIBUTE
            self.source.append(kind)
            self.gain.append(src.gain if src is not None else (0.0, 0.0, 0.0))
            self.bias.append(src.bias if src is not None else props.albedo)
            self.uv_map.append(src.uv_map if src is not None else "")
            self.attribute.append(src.attribute if src is not None else "")
        return row

    def sources(self, rows: np.ndarray) -> tuple[bool, bool]:
        """(any of `rows` reads a texture, any reads a color attribute)."""
        kinds = {self.source[int(r)] for r in rows}
        return (any(k >= 0 for k in kinds), SOURCE_COLOR_ATTRIBUTE in kinds)

    def maps(self, triangle_uv: np.ndarray, triangle_color: np.ndarray) -> AlbedoMaps | None:
        """The scene's `AlbedoMaps`, or None when every material is constant."""
        if all(s == SOURCE_CONSTANT for s in self.source):
            return None
        return AlbedoMaps(tuple(self.textures), np.array(self.source, np.int32),
                          np.array(self.gain, np.float32), np.array(self.bias, np.float32),
                          triangle_uv, triangle_color)

    def corner_inputs(self, arrays: _MeshArrays, corner_material: np.ndarray, name: str,
                      messages: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """Per corner, the UV and color-attribute value its material's source reads
        (float32 (C, 2), (C, 3)); a missing UV map or attribute reads zeros, with a message."""
        nc = corner_material.shape[0]
        uv = np.zeros((nc, 2), np.float32)
        color = np.zeros((nc, 3), np.float32)
        for row in np.unique(corner_material):
            src = self.source[row]
            if src == SOURCE_CONSTANT:
                continue
            corners = corner_material == row
            if src == SOURCE_COLOR_ATTRIBUTE:
                want = self.attribute[row] or arrays.color_render
                layer = arrays.colors.get(want)
                if layer is None:
                    messages.append(f"Object '{name}': material '{self.names[row]}' reads "
                                    f"color attribute '{want}', which the mesh does not have; "
                                    f"it reads black")
                else:
                    color[corners] = layer[corners]
            else:
                want = self.uv_map[row] or arrays.uv_render
                layer = arrays.uv_layers.get(want)
                if layer is None:
                    messages.append(f"Object '{name}': material '{self.names[row]}' has an "
                                    f"image texture but the mesh has no UV map"
                                    + (f" '{want}'" if want else "")
                                    + "; the texture is read at UV (0, 0)")
                else:
                    uv[corners] = layer[corners]
        return uv, color

    def rows_for(self, obj, mesh) -> np.ndarray:
        slots = [s.material for s in obj.material_slots]
        if not slots:
            slots = list(mesh.materials)
        return np.array([self.row(m) for m in slots] or [0], np.int64)


def _slot_rows(slot: np.ndarray, rows: np.ndarray) -> np.ndarray:
    # Blender clamps material indices to the last slot.
    return rows[np.clip(slot, 0, rows.shape[0] - 1)]


def _transform(arrays: _MeshArrays, matrix: np.ndarray, name: str, rows: np.ndarray,
               messages: list[str], materials: _MaterialTable) -> _Part | None:
    """World-space part of one instance, or None (with a message) when nothing is left."""
    lin, offset = matrix[:3, :3], matrix[:3, 3]
    det = float(np.linalg.det(lin))
    if not np.isfinite(det) or abs(det) < 1e-30:
        messages.append(f"Object '{name}' has a zero or invalid scale; skipped")
        return None
    world_co = arrays.co @ lin.T + offset
    normal = _unit(arrays.corner_normal @ np.linalg.inv(lin))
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
    corner_material = _slot_rows(arrays.corner_slot, rows)
    corner_uv, corner_color = materials.corner_inputs(arrays, corner_material, name, messages)
    return _Part(name=name, world_co=world_co, corner_vertex=arrays.corner_vertex,
                 corner_normal=normal, corner_material=corner_material,
                 tri_corners=tri[keep], tri_material=_slot_rows(arrays.tri_slot[keep], rows),
                 corner_uv=corner_uv, corner_color=corner_color, uv_layers=arrays.uv_layers,
                 uv_active=arrays.uv_active)


def _fill_bad_normals(normal: np.ndarray, corner_vertex: np.ndarray) -> np.ndarray:
    """Corners with no usable normal take the mean normal of their vertex's other corners."""
    length = np.linalg.norm(normal, axis=1)
    bad = ~(np.isfinite(length) & (length > 0.5))
    if not np.any(bad):
        return normal
    good = ~bad
    nv = int(corner_vertex.max()) + 1
    mean = np.zeros((nv, 3))
    np.add.at(mean, corner_vertex[good], normal[good])
    return _unit(np.where(bad[:, None], mean[corner_vertex], normal))


def _original_topology(mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(vertex co, corner vertex, corner polygon, polygon center) of an original mesh."""
    nv, nc, npoly = len(mesh.vertices), len(mesh.loops), len(mesh.polygons)
    co = np.empty(nv * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3).astype(np.float64)
    corner_vertex = np.empty(nc, np.int32)
    mesh.loops.foreach_get("vertex_index", corner_vertex)
    loop_total = np.empty(npoly, np.int32)
    mesh.polygons.foreach_get("loop_total", loop_total)
    corner_polygon = np.repeat(np.arange(npoly), loop_total)
    center = np.zeros((npoly, 3))
    cv = corner_vertex.astype(np.int64)
    np.add.at(center, corner_polygon, co[cv])
    center /= np.maximum(loop_total, 1)[:, None]
    return co, cv, corner_polygon, center


def _project_corners(original, arrays: _MeshArrays) -> tuple[np.ndarray, np.ndarray,
                                                            np.ndarray]:
    """Original corners placed on the evaluated surface (all in local space).

    Each corner is queried slightly inside its own face (toward the face center), so at a hard
    edge every face's corners land on that face's side. Returns (position (C, 3), normal
    (C, 3), evaluated triangle (C,), the original face's center (C, 3)).
    """
    from mathutils import Vector
    from mathutils.bvhtree import BVHTree

    co, cv, corner_polygon, center = _original_topology(original)
    tri_vertex = arrays.corner_vertex[arrays.tri_corners]
    tree = BVHTree.FromPolygons([tuple(v) for v in arrays.co], tri_vertex.tolist(),
                                all_triangles=True, epsilon=0.0)
    query = co[cv] + 1e-3 * (center[corner_polygon] - co[cv])
    position = np.empty_like(query)
    tri_index = np.zeros(query.shape[0], np.int64)
    for i, q in enumerate(query):
        loc, _normal, index, _dist = tree.find_nearest(Vector(q))
        if loc is None:
            position[i], tri_index[i] = q, 0
        else:
            position[i], tri_index[i] = tuple(loc), index
    # Interpolate the evaluated corner normals at the nearest points (barycentric).
    p = arrays.co[tri_vertex[tri_index]]  # (C, 3, 3)
    e1, e2, d = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], position - p[:, 0]
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    d1, d2 = (d * e1).sum(1), (d * e2).sum(1)
    den = d11 * d22 - d12 * d12
    den = np.where(np.abs(den) > 1e-300, den, 1.0)
    b1 = np.clip((d22 * d1 - d12 * d2) / den, 0.0, 1.0)
    b2 = np.clip((d11 * d2 - d12 * d1) / den, 0.0, 1.0)
    b0 = np.clip(1.0 - b1 - b2, 0.0, 1.0)
    n = arrays.corner_normal[arrays.tri_corners[tri_index]]  # (C, 3, 3)
    normal = b0[:, None] * n[:, 0] + b1[:, None] * n[:, 1] + b2[:, None] * n[:, 2]
    return position, normal, tri_index, center[corner_polygon]


def _same_topology(original, arrays: _MeshArrays) -> bool:
    if (len(original.vertices) != arrays.co.shape[0]
            or len(original.loops) != arrays.corner_vertex.shape[0]
            or len(original.polygons) != arrays.polygon_count):
        return False
    cv = np.empty(len(original.loops), np.int32)
    original.loops.foreach_get("vertex_index", cv)
    return bool(np.array_equal(cv, arrays.corner_vertex))


def _face_centers(points: np.ndarray, corner_polygon: np.ndarray) -> np.ndarray:
    """float64 (C, 3): mean of the corner `points` (C, 3) of each corner's face."""
    count = np.bincount(corner_polygon).astype(np.float64)
    total = np.zeros((count.shape[0], 3))
    np.add.at(total, corner_polygon, points)
    return (total / np.maximum(count, 1.0)[:, None])[corner_polygon]


def _face_normals(points: np.ndarray, corner_polygon: np.ndarray) -> np.ndarray:
    """float64 (C, 3): unit geometric normal (Newell's method) of each corner's face, from the
    corner `points` (C, 3) in face order (a face's corners are consecutive, as in Blender)."""
    start = np.flatnonzero(np.r_[True, corner_polygon[1:] != corner_polygon[:-1]])
    nxt = np.arange(1, corner_polygon.shape[0] + 1)
    last = np.r_[start[1:], corner_polygon.shape[0]] - 1
    nxt[last] = start
    total = np.zeros((int(corner_polygon.max()) + 1 if corner_polygon.size else 0, 3))
    np.add.at(total, corner_polygon, np.cross(points, points[nxt]))
    length = np.linalg.norm(total, axis=1, keepdims=True)
    return (total / np.maximum(length, 1e-300))[corner_polygon]


def _make_target(obj, arrays: _MeshArrays, matrix: np.ndarray, part: _Part,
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
    if _same_topology(mesh, arrays):
        normal = _fill_bad_normals(part.corner_normal, part.corner_vertex)
        return BakeTarget(
            object_name=obj.name, mesh_name=mesh.name, mesh=mesh, position=part.world_co,
            corner_point=part.corner_vertex, corner_normal=normal.astype(np.float32),
            corner_albedo=material_albedo(part.corner_material, part.corner_uv,
                                          part.corner_color),
            corner_vertex=part.corner_vertex,
            corner_face_center=_face_centers(part.world_co[part.corner_vertex],
                                             arrays.corner_polygon),
            corner_face_normal=_face_normals(part.world_co[part.corner_vertex],
                                             arrays.corner_polygon),
            vertex_count=len(mesh.vertices), **surface)
    local_pos, local_normal, tri_index, local_center = _project_corners(mesh, arrays)
    normal = _unit(local_normal @ np.linalg.inv(lin))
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


def _instance_name(instance, obj) -> str:
    parent = instance.parent
    if instance.is_instance and parent is not None and parent.original != obj.original:
        return f"{parent.original.name}/{obj.original.name}"
    return obj.original.name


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
    materials = _MaterialTable(messages)
    parts: list[_Part] = []
    light_parts: list[dict] = []
    target_specs: list[tuple[object, _MeshArrays, np.ndarray, _Part]] = []
    cache: dict[tuple[int, int], tuple[_MeshArrays, np.ndarray] | None] = {}
    mesh_owners: set[str] = set()
    other_geometry: dict[str, str] = {}
    hidden: set[str] = set()
    not_baked: set[str] = set()
    faceless: dict[str, None] = {}  # ordered set of parts without faces

    for instance in depsgraph.object_instances:
        obj = instance.object
        original = obj.original
        parent = instance.parent.original if instance.is_instance and instance.parent else None
        if (not _renders(original, visible, instance.is_instance)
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
        name = _instance_name(instance, obj)
        key = (obj.as_pointer(), obj.data.as_pointer() if obj.data else 0)
        if key not in cache:
            mesh = obj.to_mesh()
            try:
                if mesh is None or len(mesh.polygons) == 0:
                    cache[key] = None
                else:
                    rows = materials.rows_for(obj, mesh)
                    textured, colored = materials.sources(rows)
                    cache[key] = (_read_mesh(mesh, uv_maps or textured, colored), rows)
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
                    and _renders(obj, visible, False)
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


def _scene_arrays(parts: list[_Part], materials: _MaterialTable, light_parts: list[dict],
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

