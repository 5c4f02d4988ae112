"""The accuracy suite: scenes unlike the sample Cornell box, each with committed Cycles references.

Every builder starts from an empty factory session (`scenes.reset_session`), builds the scene
deterministically (same corners in the same order every time: the references are keyed by
object name and corner order) and returns the mesh objects to bake, sorted by name.

- `hard_surface()` (UV maps "UVMap" on the walls, SmoothBox and FlatBox for the image
  target): a closed 4 x 4 x 2.5 m room of thin walls (red left, green right, white
  otherwise) lit by a square area light under the ceiling, holding hard-surface objects a
  downloaded asset would have: a smooth-shaded box ("SmoothBox", every face `use_smooth`, the
  edges welded, so the edge vertices carry averaged normals), a flat-shaded tall box with a
  bottom resting on the floor ("FlatBox", contact), a bevelled box shaded smooth with sharp
  edges from a 30 degree angle ("BevelBox", auto smooth), a table of a 4 cm slab on four
  4 cm legs ("Table": thin legs, contact with the floor) and a smooth UV sphere on the floor.
- `interior()`: a two-room apartment of closed, thick boxes: 20 cm floor and ceiling slabs,
  20 cm outer walls, a 12 cm inner wall with a door opening; a window in the outer wall of the
  west room lets a sun in; the east room has a point light under its ceiling and the west room
  an emissive panel on its back wall; a table with thin legs, a shelf and a sphere. Rooms and
  corners far from the lights stay dim: light leaking through walls shows there.
- `two_rooms()`: two rooms sealed from each other by a 10 cm wall, a lamp in one (no
  reference: Cycles bakes the other one black).
- `enclosed_room()`: a closed 3 x 3 x 2.5 m room of albedo 0.8 (multi-bounce light dominates)
  lit by a small area light, with a smooth box and a thin shelf slab: the 8-bounce case.

- `outdoor()`: a yard under a blue sky (world color) and a sun: a one-sided ground plane of
  0.5 m quads, a house of 10 cm walls standing on the ground's grid lines with a door and a
  roof slab (its inside is lit only through the door), a bench of 6 cm legs with a corner on a
  ground vertex, a rotated crate, a low wall and a smooth ball. The open-sky case: the world
  lights most of it, and light must not leak into the house.

- `clutter()`: a closed 3 x 3 x 2.4 m room of thin walls with 72 small boxes (6-20 cm, some
  stacked, some overlapping; half of them smooth-shaded) and a ball on its floor, lit by a
  spot light whose cone reaches the floor only: the walls and the ceiling get bounced light
  alone, seen past many small objects at grazing angles.

- `lounge()`: a 4 x 3.5 x 2.6 m room of thin walls (a blue back wall, a wood floor) lit by a
  point light 30 cm from the back wall (a hot spot) and a disk panel under the ceiling, with
  shapes the others lack: a smooth torus lying on the floor (curved contact, a concave inside),
  an ellipsoid (a smooth sphere under a non-uniform object scale) resting on the floor, a
  cylinder with smooth sides and flat caps (sharp edges by angle), a rotated chair of 3 cm
  legs and a near-black plinth (albedo 0.05).

`SUITE` lists the references rendered from these scenes (render_cycles.py renders them).
"""

from __future__ import annotations

import math

import bpy
import bmesh
from mathutils import Vector

import scenes

WHITE = (0.73, 0.73, 0.73)
RED = (0.63, 0.065, 0.05)
GREEN = (0.14, 0.45, 0.091)
WOOD = (0.45, 0.25, 0.12)
HIGH = (0.8, 0.8, 0.8)
SKY = (0.30, 0.42, 0.62)


def _link(name, mesh, material, location=(0.0, 0.0, 0.0), rotation_z_deg=0.0):
    mesh.materials.append(material)
    mesh.validate()
    obj = bpy.data.objects.new(name, mesh)
    obj.location = location
    obj.rotation_euler = (0.0, 0.0, math.radians(rotation_z_deg))
    bpy.context.scene.collection.objects.link(obj)
    return obj


def canonical_mesh(name, bm):
    """A mesh from `bm` with its vertices sorted by position and its faces by their vertices
    (each face's loop starting at its lowest vertex, winding kept): bmesh operators do not give
    the same element order in every session, and the references are keyed by corner order."""
    verts = [tuple(round(c, 6) for c in v.co) for v in bm.verts]
    order = sorted(range(len(verts)), key=lambda i: verts[i])
    rank = {old: new for new, old in enumerate(order)}
    faces = []
    for f in bm.faces:
        loop = [rank[v.index] for v in f.verts]
        k = loop.index(min(loop))
        faces.append(tuple(loop[k:] + loop[:k]))
    faces.sort()
    bm.free()
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([verts[i] for i in order], [], faces)
    return mesh


def _divisions(length, cell):
    return max(1, int(math.ceil(length / cell - 1e-9)))


def add_box(bm, lo, hi, cell):
    """Add a closed axis-aligned box [lo, hi] to `bm`: six grids of about `cell` squares,
    outward normals, its own vertices welded along its edges."""
    lo, hi = Vector(lo), Vector(hi)
    size = hi - lo
    first = len(bm.verts)
    for axis in range(3):
        a, b = (axis + 1) % 3, (axis + 2) % 3
        na, nb = _divisions(size[a], cell), _divisions(size[b], cell)
        for side in (0, 1):
            grid = {}
            for j in range(nb + 1):
                for i in range(na + 1):
                    p = Vector(lo)
                    p[axis] = hi[axis] if side else lo[axis]
                    p[a] = lo[a] + size[a] * i / na
                    p[b] = lo[b] + size[b] * j / nb
                    grid[i, j] = bm.verts.new(p)
            for j in range(nb):
                for i in range(na):
                    quad = [grid[i, j], grid[i + 1, j], grid[i + 1, j + 1], grid[i, j + 1]]
                    if not side:  # a x b points along +axis: flip on the low side
                        quad.reverse()
                    bm.faces.new(quad)
    bm.verts.ensure_lookup_table()
    bmesh.ops.remove_doubles(bm, verts=bm.verts[first:], dist=1e-6)
    bm.verts.index_update()


def boxes_object(name, boxes, material, cell, smooth=False, location=(0.0, 0.0, 0.0),
                 rotation_z_deg=0.0):
    """One mesh object made of closed boxes ((lo, hi) pairs, local space)."""
    bm = bmesh.new()
    for lo, hi in boxes:
        add_box(bm, lo, hi, cell)
    mesh = canonical_mesh(name, bm)
    if smooth:
        mesh.shade_smooth()
    else:
        mesh.shade_flat()
    return _link(name, mesh, material, location, rotation_z_deg)


def thin_walls_room(size, materials, quads=16):
    """Six single-sided walls of a closed room [0, sx] x [0, sy] x [0, sz], normals inward.
    `materials`: dict wall name -> material. Returns the wall objects."""
    sx, sy, sz = size
    spec = {  # origin, u, v with u x v = inward normal
        "Floor": ((0, 0, 0), (sx, 0, 0), (0, sy, 0)),
        "Ceiling": ((0, 0, sz), (0, sy, 0), (sx, 0, 0)),
        "BackWall": ((0, sy, 0), (sx, 0, 0), (0, 0, sz)),
        "FrontWall": ((0, 0, 0), (0, 0, sz), (sx, 0, 0)),
        "LeftWall": ((0, 0, 0), (0, sy, 0), (0, 0, sz)),
        "RightWall": ((sx, 0, 0), (0, 0, sz), (0, sy, 0)),
    }
    walls = []
    for name, (origin, u, v) in spec.items():
        nu = _divisions(Vector(u).length, max(sx, sy, sz) / quads)
        nv = _divisions(Vector(v).length, max(sx, sy, sz) / quads)
        verts, faces = scenes.grid_verts_faces(origin, u, v, nu, nv)
        walls.append(scenes.mesh_object(name, verts, faces, materials[name],
                                        uvs=scenes.cornell_script.grid_face_uvs(nu, nv)))
    return walls


def box_projection_uvs(obj, padding=0.02):
    """UV map "UVMap" for a single axis-aligned box (local space): each face goes to the cell
    of its normal's direction (+x, -x, +y, -y, +z, -z) in a 3 x 2 atlas, projected along that
    axis and scaled to the cell, so no two faces overlap (the image target's test)."""
    import numpy as np

    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    lo, hi = co.min(axis=0), co.max(axis=0)
    cells = scenes.cornell_script.atlas_cells(6, padding=padding)
    layer = mesh.uv_layers.new(name="UVMap")
    uv = np.zeros((len(mesh.loops), 2))
    for poly in mesh.polygons:
        n = np.array(poly.normal)
        axis = int(np.argmax(np.abs(n)))
        cell = cells[2 * axis + (0 if n[axis] > 0 else 1)]
        a, b = (axis + 1) % 3, (axis + 2) % 3
        for loop in poly.loop_indices:
            p = co[mesh.loops[loop].vertex_index]
            s = (p[a] - lo[a]) / (hi[a] - lo[a])
            t = (p[b] - lo[b]) / (hi[b] - lo[b])
            uv[loop] = (cell[0] + (cell[2] - cell[0]) * s, cell[1] + (cell[3] - cell[1]) * t)
    layer.data.foreach_set("uv", uv.astype(np.float32).ravel())


def table_boxes(x, y, width, depth, height, top=0.04, leg=0.04):
    """A table's slab and four legs as boxes, standing on z = 0 with its corner at (x, y)."""
    boxes = [((x, y, height - top), (x + width, y + depth, height))]
    for lx in (x, x + width - leg):
        for ly in (y, y + depth - leg):
            boxes.append(((lx, ly, 0.0), (lx + leg, ly + leg, height - top)))
    return boxes


def bevel_box(name, size, location, material, width=0.05, segments=3, rotation_z_deg=0.0,
              cell=0.1):
    """A closed box with bevelled edges, smooth shaded with sharp edges above 30 degrees."""
    bm = bmesh.new()
    h = Vector(size) / 2
    add_box(bm, (-h.x, -h.y, 0.0), (h.x, h.y, 2 * h.z), max(size))
    bmesh.ops.bevel(bm, geom=list(bm.edges), offset=width, segments=segments,
                    affect="EDGES", profile=0.5)
    bmesh.ops.subdivide_edges(bm, edges=[e for e in bm.edges if e.calc_length() > 2 * cell],
                              cuts=int(max(size) / cell) - 1, use_grid_fill=True)
    bm.verts.index_update()
    mesh = canonical_mesh(name, bm)
    mesh.shade_smooth()
    mesh.set_sharp_from_angle(angle=math.radians(30.0))
    return _link(name, mesh, material, location, rotation_z_deg)


def uv_sphere(name, radius, location, material, segments=32, rings=16):
    """A smooth UV sphere from explicit vertices and faces (bmesh's sphere operator does not
    give the same vertex order in every session, and references are keyed by corner order):
    poles on the z axis, triangle fans at the poles, quads between."""
    verts = [(0.0, 0.0, -radius)]
    for ring in range(1, rings):
        theta = math.pi * ring / rings
        z, r = -radius * math.cos(theta), radius * math.sin(theta)
        verts += [(r * math.cos(2 * math.pi * s / segments),
                   r * math.sin(2 * math.pi * s / segments), z) for s in range(segments)]
    verts.append((0.0, 0.0, radius))
    top = len(verts) - 1

    def idx(ring, s):  # ring 1 .. rings - 1
        return 1 + (ring - 1) * segments + s % segments

    faces = [(0, idx(1, s + 1), idx(1, s)) for s in range(segments)]
    for ring in range(1, rings - 1):
        faces += [(idx(ring, s), idx(ring, s + 1), idx(ring + 1, s + 1), idx(ring + 1, s))
                  for s in range(segments)]
    faces += [(idx(rings - 1, s), idx(rings - 1, s + 1), top) for s in range(segments)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.shade_smooth()
    return _link(name, mesh, material, location)


def hard_surface():
    """See the module docstring. Returns the mesh objects, sorted by name."""
    scenes.reset_session()
    white = scenes.diffuse_material("White", WHITE)
    red = scenes.diffuse_material("Red", RED)
    green = scenes.diffuse_material("Green", GREEN)
    wood = scenes.diffuse_material("Wood", WOOD)
    mats = dict(Floor=white, Ceiling=white, BackWall=white, FrontWall=white, LeftWall=red,
                RightWall=green)
    thin_walls_room((4.0, 4.0, 2.5), mats, quads=16)
    box_projection_uvs(boxes_object("SmoothBox", [((-0.3, -0.3, 0.0), (0.3, 0.3, 0.6))], white,
                                    0.05, smooth=True, location=(2.6, 1.2, 0.0),
                                    rotation_z_deg=-20.0))
    box_projection_uvs(boxes_object("FlatBox", [((-0.25, -0.25, 0.0), (0.25, 0.25, 1.1))],
                                    white, 0.1, location=(1.0, 2.9, 0.0), rotation_z_deg=15.0))
    bevel_box("BevelBox", (0.5, 0.5, 0.5), (3.1, 2.9, 0.0), white, rotation_z_deg=30.0)
    boxes_object("Table", table_boxes(-0.5, -0.3, 1.0, 0.6, 0.75), wood, 0.1,
                 location=(1.3, 1.2, 0.0))
    uv_sphere("Sphere", 0.3, (2.2, 3.1, 0.3), white)
    scenes.add_light("AREA", name="Lamp", location=(2.0, 2.0, 2.49), energy=150.0,
                     shape="SQUARE", size=0.6)
    return scenes.mesh_objects()


def interior():
    """See the module docstring. Returns the mesh objects, sorted by name.

    Plan (metres): inside x in [-4, 4], y in [0, 5], z in [0, 2.8]; the inner wall at
    x in [-0.06, 0.06] with a door y in [1.0, 1.9], z < 2.1; the window in the west room's
    south wall (y in [-0.2, 0]) at x in [-3.0, -1.8], z in [0.9, 2.1]."""
    scenes.reset_session()
    white = scenes.diffuse_material("Plaster", WHITE)
    floor_mat = scenes.diffuse_material("FloorWood", WOOD)
    blue = scenes.diffuse_material("Blue", (0.1, 0.2, 0.5))
    cell = 0.3
    t, z1 = 0.2, 2.8
    boxes_object("FloorSlab", [((-4 - t, -t, -t), (4 + t, 5 + t, 0.0))], floor_mat, cell)
    boxes_object("CeilingSlab", [((-4 - t, -t, z1), (4 + t, 5 + t, z1 + t))], white, cell)
    outer = [
        ((-4 - t, 5.0, 0.0), (4 + t, 5 + t, z1)),            # north
        ((-4 - t, 0.0, 0.0), (-4.0, 5.0, z1)),               # west
        ((4.0, 0.0, 0.0), (4 + t, 5.0, z1)),                 # east
        ((-1.8, -t, 0.0), (4 + t, 0.0, z1)),                 # south, east of the window
        ((-4 - t, -t, 0.0), (-3.0, 0.0, z1)),                # south, west of the window
        ((-3.0, -t, 0.0), (-1.8, 0.0, 0.9)),                 # under the window
        ((-3.0, -t, 2.1), (-1.8, 0.0, z1)),                  # above the window
    ]
    boxes_object("OuterWalls", outer, white, cell)
    inner = [
        ((-0.06, 0.0, 0.0), (0.06, 1.0, z1)),
        ((-0.06, 1.9, 0.0), (0.06, 5.0, z1)),
        ((-0.06, 1.0, 2.1), (0.06, 1.9, z1)),
    ]
    boxes_object("InnerWall", inner, white, cell)
    boxes_object("Table", table_boxes(1.5, 2.5, 1.2, 0.8, 0.75), floor_mat, 0.1)
    boxes_object("Shelf", [((-3.9, 3.0, 0.0), (-3.5, 4.6, 1.8))], blue, 0.15)
    uv_sphere("Sphere", 0.35, (-1.5, 3.5, 0.35), white)
    panel = scenes.emission_material("Panel", color=(1.0, 0.9, 0.7), strength=8.0)
    scenes.mesh_object("Panel", *scenes.grid_verts_faces((-2.5, 4.99, 1.6), (1.2, 0, 0),
                                                         (0, 0, 0.3), 4, 1), panel)
    scenes.add_light("POINT", name="Lamp", location=(2.0, 2.5, 2.4), energy=600.0,
                     shadow_soft_size=0.05)
    scenes.add_light("SUN", name="Sun", location=(0.0, 0.0, 10.0),
                     rotation=(math.radians(55.0), 0.0, math.radians(-20.0)),
                     energy=4.0, angle=math.radians(1.0))
    objects = scenes.mesh_objects()
    return [o for o in objects if o.name != "Panel"]


def enclosed_room():
    """See the module docstring. Returns the mesh objects, sorted by name."""
    scenes.reset_session()
    high = scenes.diffuse_material("High", HIGH)
    mats = {name: high for name in ("Floor", "Ceiling", "BackWall", "FrontWall", "LeftWall",
                                    "RightWall")}
    thin_walls_room((3.0, 3.0, 2.5), mats, quads=12)
    boxes_object("SmoothBox", [((-0.35, -0.35, 0.0), (0.35, 0.35, 0.7))], high, 0.07,
                 smooth=True, location=(0.9, 1.0, 0.0), rotation_z_deg=25.0)
    boxes_object("ShelfSlab", [((0.0, 2.6, 1.2), (1.6, 3.0, 1.24))], high, 0.1,
                 location=(1.0, 0.0, 0.0))
    scenes.add_light("AREA", name="Lamp", location=(1.5, 1.5, 2.49), energy=60.0,
                     shape="SQUARE", size=0.4)
    return scenes.mesh_objects()


def two_rooms():
    """Two 4 x 5 x 2.8 m rooms of thick boxes (20 cm slabs and outer walls) sealed from each
    other by a 10 cm wall, a 600 W point light under the ceiling of the east one (x > 0): no
    light can reach the west one. No reference needed: Cycles bakes it black."""
    scenes.reset_session()
    white = scenes.diffuse_material("Plaster", WHITE)
    t, z1, cell = 0.2, 2.8, 0.3
    boxes_object("FloorSlab", [((-4 - t, -t, -t), (4 + t, 5 + t, 0.0))], white, cell)
    boxes_object("CeilingSlab", [((-4 - t, -t, z1), (4 + t, 5 + t, z1 + t))], white, cell)
    boxes_object("OuterWalls", [((-4 - t, 5.0, 0.0), (4 + t, 5 + t, z1)),
                                ((-4 - t, 0.0, 0.0), (-4.0, 5.0, z1)),
                                ((4.0, 0.0, 0.0), (4 + t, 5.0, z1)),
                                ((-4 - t, -t, 0.0), (4 + t, 0.0, z1))], white, cell)
    boxes_object("InnerWall", [((-0.05, 0.0, 0.0), (0.05, 5.0, z1))], white, cell)
    scenes.add_light("POINT", name="Lamp", location=(2.0, 2.5, 2.4), energy=600.0,
                     shadow_soft_size=0.05)
    return scenes.mesh_objects()


def outdoor():
    """See the module docstring. Returns the mesh objects, sorted by name.

    Plan (metres): the ground z = 0, x and y in [-7, 7], 0.5 m quads; the house's walls stand
    on grid lines (outer faces at x = 1, x = 4, y = 1, y = 5), its door in the south wall at
    x in [2.2, 3.1], z < 2.0; the bench's corner on the grid vertex (-3, -1)."""
    scene = scenes.reset_session()
    scenes.black_world(scene, color=SKY, strength=1.0)
    ground = scenes.diffuse_material("Ground", (0.35, 0.33, 0.26))
    white = scenes.diffuse_material("Plaster", WHITE)
    wood = scenes.diffuse_material("Wood", WOOD)
    red = scenes.diffuse_material("Red", RED)
    scenes.mesh_object("Ground", *scenes.grid_verts_faces((-7.0, -7.0, 0.0), (14.0, 0, 0),
                                                          (0, 14.0, 0), 28, 28), ground)
    t, h = 0.1, 2.5
    x0, x1, y0, y1 = 1.0, 4.0, 1.0, 5.0
    walls = [
        ((x0, y1 - t, 0.0), (x1, y1, h)),              # north
        ((x0, y0, 0.0), (x0 + t, y1 - t, h)),          # west
        ((x1 - t, y0, 0.0), (x1, y1 - t, h)),          # east
        ((x0 + t, y0, 0.0), (2.2, y0 + t, h)),         # south, west of the door
        ((3.1, y0, 0.0), (x1 - t, y0 + t, h)),         # south, east of the door
        ((2.2, y0, 2.0), (3.1, y0 + t, h)),            # over the door
    ]
    boxes_object("HouseWalls", walls, white, 0.25)
    boxes_object("Roof", [((x0 - 0.3, y0 - 0.3, h), (x1 + 0.3, y1 + 0.3, h + 0.15))], white,
                 0.3)
    boxes_object("Bench", table_boxes(-3.0, -1.0, 1.5, 0.5, 0.45, top=0.05, leg=0.06), wood,
                 0.1)
    boxes_object("Crate", [((-0.4, -0.4, 0.0), (0.4, 0.4, 0.8))], wood, 0.1,
                 location=(-2.0, -3.5, 0.0), rotation_z_deg=30.0)
    boxes_object("LowWall", [((-5.0, -5.2, 0.0), (0.0, -5.0, 1.0))], white, 0.25)
    uv_sphere("Ball", 0.4, (-1.5, 2.5, 0.4), red)
    scenes.add_light("SUN", name="Sun", location=(0.0, 0.0, 10.0),
                     rotation=(math.radians(50.0), 0.0, math.radians(30.0)),
                     energy=3.0, angle=math.radians(2.0))
    return scenes.mesh_objects()


def clutter():
    """See the module docstring. Returns the mesh objects, sorted by name."""
    import random

    scenes.reset_session()
    white = scenes.diffuse_material("White", (0.75, 0.75, 0.75))
    red = scenes.diffuse_material("Red", (0.7, 0.1, 0.08))
    blue = scenes.diffuse_material("Blue", (0.1, 0.2, 0.6))
    thin_walls_room((3.0, 3.0, 2.4), {name: white for name in (
        "Floor", "Ceiling", "BackWall", "FrontWall", "LeftWall", "RightWall")}, quads=12)
    rng = random.Random(3)
    boxes = []
    for k in range(60):
        size = rng.uniform(0.06, 0.2)
        x, y = rng.uniform(0.3, 2.7), rng.uniform(0.3, 2.7)
        boxes.append(((x - size / 2, y - size / 2, 0.0), (x + size / 2, y + size / 2, size)))
        if k % 5 == 0:  # a smaller box on top
            top = size / 2
            boxes.append(((x - top / 2, y - top / 2, size),
                          (x + top / 2, y + top / 2, size + top)))
    boxes_object("Clutter", boxes[:len(boxes) // 2], red, 0.05)
    boxes_object("SmoothClutter", boxes[len(boxes) // 2:], blue, 0.05, smooth=True)
    uv_sphere("Ball", 0.25, (1.5, 1.5, 0.25), white)
    scenes.add_light("SPOT", name="Spot", location=(1.5, 1.5, 2.3), energy=300.0,
                     spot_size=math.radians(60.0), shadow_soft_size=0.05)
    return scenes.mesh_objects()


def torus(name, major, minor, location, material, segments=40, sides=16):
    """A smooth torus about the z axis from explicit vertices and faces (deterministic order)."""
    verts = []
    for i in range(segments):
        a = 2 * math.pi * i / segments
        for j in range(sides):
            b = 2 * math.pi * j / sides
            r = major + minor * math.cos(b)
            verts.append((r * math.cos(a), r * math.sin(a), minor * math.sin(b)))
    faces = [(i * sides + j, ((i + 1) % segments) * sides + j,
              ((i + 1) % segments) * sides + (j + 1) % sides, i * sides + (j + 1) % sides)
             for i in range(segments) for j in range(sides)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.shade_smooth()
    return _link(name, mesh, material, location)


def cylinder(name, radius, height, location, material, segments=32, rings=4):
    """A closed cylinder standing on z = 0: smooth sides, flat caps (sharp edges from 30
    degrees, as auto smooth gives), caps as triangle fans around a center vertex."""
    verts = [(radius * math.cos(2 * math.pi * s / segments),
              radius * math.sin(2 * math.pi * s / segments), height * k / rings)
             for k in range(rings + 1) for s in range(segments)]
    bottom, top = len(verts), len(verts) + 1
    verts += [(0.0, 0.0, 0.0), (0.0, 0.0, height)]

    def idx(k, s):
        return k * segments + s % segments

    faces = [(idx(k, s), idx(k, s + 1), idx(k + 1, s + 1), idx(k + 1, s))
             for k in range(rings) for s in range(segments)]
    faces += [(bottom, idx(0, s + 1), idx(0, s)) for s in range(segments)]
    faces += [(top, idx(rings, s), idx(rings, s + 1)) for s in range(segments)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.shade_smooth()
    mesh.set_sharp_from_angle(angle=math.radians(30.0))
    return _link(name, mesh, material, location)


def lounge():
    """See the module docstring. Returns the mesh objects, sorted by name."""
    scenes.reset_session()
    white = scenes.diffuse_material("White", WHITE)
    blue = scenes.diffuse_material("Blue", (0.15, 0.25, 0.55))
    floor = scenes.diffuse_material("FloorWood", (0.42, 0.28, 0.16))
    red = scenes.diffuse_material("Red", RED)
    wood = scenes.diffuse_material("Wood", WOOD)
    dark = scenes.diffuse_material("Dark", (0.05, 0.05, 0.05))
    thin_walls_room((4.0, 3.5, 2.6), dict(Floor=floor, Ceiling=white, BackWall=blue,
                                          FrontWall=white, LeftWall=white, RightWall=white),
                    quads=16)
    torus("Torus", 0.35, 0.1, (1.0, 1.0, 0.1), red)
    blob = uv_sphere("Blob", 0.3, (2.9, 0.9, 0.18), white)
    blob.scale = (1.6, 1.0, 0.6)  # non-uniform: an ellipsoid resting on the floor
    cylinder("Cylinder", 0.25, 0.7, (3.2, 2.7, 0.0), white)
    chair = [((0.0, 0.0, 0.41), (0.45, 0.45, 0.45)), ((0.0, 0.41, 0.45), (0.45, 0.45, 0.95))]
    chair += [((x, y, 0.0), (x + 0.03, y + 0.03, 0.41)) for x in (0.0, 0.42) for y in (0.0, 0.42)]
    boxes_object("Chair", chair, wood, 0.05, location=(1.4, 2.3, 0.0), rotation_z_deg=25.0)
    boxes_object("Plinth", [((-0.2, -0.2, 0.0), (0.2, 0.2, 0.3))], dark, 0.1,
                 location=(2.1, 1.9, 0.0))
    scenes.add_light("POINT", name="Lamp", location=(0.45, 3.2, 1.5), energy=150.0,
                     shadow_soft_size=0.05)
    scenes.add_light("AREA", name="Panel", location=(2.2, 1.5, 2.59), energy=120.0,
                     shape="DISK", size=0.5)
    return scenes.mesh_objects()


BUILDERS = {"hard_surface": hard_surface, "interior": interior, "enclosed_room": enclosed_room,
            "outdoor": outdoor, "clutter": clutter, "lounge": lounge}

# Suite references: name -> (builder, pass filter, bounces, samples per half).
COMBINED = ("DIRECT", "INDIRECT", "COLOR")
SUITE = {
    "hard_indirect_b1": ("hard_surface", ("INDIRECT",), 1, 2048),
    "hard_direct": ("hard_surface", ("DIRECT",), 1, 1024),
    "hard_combined_b8": ("hard_surface", COMBINED, 8, 2048),
    "interior_direct": ("interior", ("DIRECT",), 1, 1024),
    "interior_indirect_b1": ("interior", ("INDIRECT",), 1, 2048),
    "interior_indirect_b8": ("interior", ("INDIRECT",), 8, 4096),
    "interior_combined_b8": ("interior", COMBINED, 8, 4096),
    "enclosed_indirect_b8": ("enclosed_room", ("INDIRECT",), 8, 2048),
    "outdoor_direct": ("outdoor", ("DIRECT",), 1, 1024),
    "outdoor_indirect_b1": ("outdoor", ("INDIRECT",), 1, 2048),
    "outdoor_combined_b8": ("outdoor", COMBINED, 8, 2048),
    "clutter_direct": ("clutter", ("DIRECT",), 1, 1024),
    "clutter_indirect_b1": ("clutter", ("INDIRECT",), 1, 2048),
    "lounge_indirect_b1": ("lounge", ("INDIRECT",), 1, 2048),
    "lounge_combined_b4": ("lounge", COMBINED, 4, 2048),
}
