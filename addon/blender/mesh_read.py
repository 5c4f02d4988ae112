"""Reading one evaluated mesh into numpy arrays, and the geometry helpers extraction needs.

`read_mesh` reads a mesh once with `foreach_get` (positions, corner normals, triangles and
their material slots, and on request UV maps and color attributes), in its local space.
`original_topology` and `project_corners` map the corners of an original mesh onto its
evaluated surface when modifiers change the topology (each corner at its nearest point).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class MeshArrays:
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


def read_mesh(mesh, uv_maps: bool = False, colors: bool = False) -> MeshArrays:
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
    return MeshArrays(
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


def unit_rows(v: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """Rows of `v` normalized; zero or non-finite rows become `fallback` (default +Z)."""
    length = np.linalg.norm(v, axis=1, keepdims=True)
    ok = np.isfinite(length) & (length > 1e-30)
    out = np.where(ok, v / np.where(ok, length, 1.0), 0.0)
    bad = ~ok[:, 0]
    if np.any(bad):
        out[bad] = (np.array([0.0, 0.0, 1.0]) if fallback is None else fallback[bad])
    return out


def fill_bad_normals(normal: np.ndarray, corner_vertex: np.ndarray) -> np.ndarray:
    """Corners with no usable normal take the mean normal of their vertex's other corners."""
    length = np.linalg.norm(normal, axis=1)
    bad = ~(np.isfinite(length) & (length > 0.5))
    if not np.any(bad):
        return normal
    good = ~bad
    nv = int(corner_vertex.max()) + 1
    mean = np.zeros((nv, 3))
    np.add.at(mean, corner_vertex[good], normal[good])
    return unit_rows(np.where(bad[:, None], mean[corner_vertex], normal))


def original_topology(mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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


def project_corners(original, arrays: MeshArrays) -> tuple[np.ndarray, np.ndarray,
                                                            np.ndarray]:
    """Original corners placed on the evaluated surface (all in local space).

    Each corner is queried slightly inside its own face (toward the face center), so at a hard
    edge every face's corners land on that face's side. Returns (position (C, 3), normal
    (C, 3), evaluated triangle (C,), the original face's center (C, 3)).
    """
    from mathutils import Vector
    from mathutils.bvhtree import BVHTree

    co, cv, corner_polygon, center = original_topology(original)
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


def same_topology(original, arrays: MeshArrays) -> bool:
    if (len(original.vertices) != arrays.co.shape[0]
            or len(original.loops) != arrays.corner_vertex.shape[0]
            or len(original.polygons) != arrays.polygon_count):
        return False
    cv = np.empty(len(original.loops), np.int32)
    original.loops.foreach_get("vertex_index", cv)
    return bool(np.array_equal(cv, arrays.corner_vertex))


def face_centers(points: np.ndarray, corner_polygon: np.ndarray) -> np.ndarray:
    """float64 (C, 3): mean of the corner `points` (C, 3) of each corner's face."""
    count = np.bincount(corner_polygon).astype(np.float64)
    total = np.zeros((count.shape[0], 3))
    np.add.at(total, corner_polygon, points)
    return (total / np.maximum(count, 1.0)[:, None])[corner_polygon]


def face_normals(points: np.ndarray, corner_polygon: np.ndarray) -> np.ndarray:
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
