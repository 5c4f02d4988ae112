"""Test scenes built from scratch in the current bpy session.

Used by the Cycles reference renderer (`tests/reference/render_cycles.py`) and by the Blender-side
tests, so both bake exactly the same scene. Every builder starts from
`bpy.ops.wm.read_factory_settings(use_empty=True)` (so it throws away whatever the session held),
sets Cycles as the engine and a black world, and returns the list of mesh objects to bake, in a
fixed order. Object names are part of the contract: the reference data is keyed by them.

Builders
- `cornell_box()`: loads `sample_blends/cornell_box.blend` (built by
  `sample_blends/make_cornell_box.py`; built on the fly if the .blend is missing).
- `plane_with_light(kind, **params)`: a white (0.8) 2 x 2 m receiver plane "Plane" at z = 0 facing
  +z, and one light "Light". `LIGHT_SCENES` names the calibration variants the references use.
- `coaxial_disks()`: "Receiver" (white diffuse, z = 0, facing +z) and "Emitter" (Emission of
  radiance 1, z = 1, facing -z), both radius 1, 64 segments x 16 rings.
- `furnace_box()`: a closed 2 m cube "Furnace" with inward normals, Add(Diffuse 0.5, Emission 1).
- `principled_plane(**inputs)`: a plane "Plane" with one Principled BSDF.
- `cornell_checker()`: the Cornell box whose left wall's Diffuse color comes from an Image
  Texture of a packed 64 x 64 sRGB checker (`checker_image`), linear interpolation.
- `set_cycles(scene, samples, seed, bounces)`: the Cycles settings every reference bake uses.

Run this file directly to build one scene and save it for a look:
`.venv/bin/python tests/blender/scenes.py light_spot /tmp/spot.blend`.
"""

import importlib.util
import math
import sys
from pathlib import Path

import bpy  # first: with the bpy module, bmesh and mathutils exist only after it
from mathutils import Vector

REPO_ROOT = Path(__file__).resolve().parents[2]
CORNELL_BLEND = REPO_ROOT / "sample_blends" / "cornell_box.blend"
CORNELL_SCRIPT = REPO_ROOT / "sample_blends" / "make_cornell_box.py"

# The sample scene's script also provides the basic builders every scene here shares.
_spec = importlib.util.spec_from_file_location("make_cornell_box", CORNELL_SCRIPT)
cornell_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cornell_script)
use_nodes = cornell_script.use_nodes
black_world = cornell_script.black_world
diffuse_material = cornell_script.diffuse_material
grid_verts_faces = cornell_script.grid_verts_faces
grids_verts_faces = cornell_script.grids_verts_faces
mesh_object = cornell_script.mesh_object

CORNELL_OBJECTS = ("BackWall", "Ceiling", "Floor", "LeftWall", "RightWall", "ShortBox", "TallBox")

# Calibration scenes of the references: name -> (light kind, parameters of plane_with_light).
# Each light sits above the center of the plane, so the center vertex (0, 0, 0) is on its axis.
LIGHT_SCENES = {
    "light_sun": ("SUN", dict(strength=3.0, tilt_deg=30.0, angle_deg=1.0)),
    "light_point": ("POINT", dict(power=100.0, height=1.0, radius=0.0)),
    "light_point_soft": ("POINT", dict(power=100.0, height=1.0, radius=0.2)),
    # Blender's default soft falloff: E = P cos / (4 pi (r^2 + radius^2)), not the sphere's law
    "light_point_soft_nofalloff": ("POINT", dict(power=100.0, height=1.0, radius=0.2,
                                                 soft_falloff=False)),
    "light_spot": ("SPOT", dict(power=100.0, height=1.0, spot_size_deg=60.0, spot_blend=0.3,
                                radius=0.0)),
    "light_spot_soft": ("SPOT", dict(power=100.0, height=1.0, spot_size_deg=60.0, spot_blend=0.3,
                                     radius=0.2)),
    "light_area_square": ("AREA", dict(power=100.0, height=1.0, shape="SQUARE", size=0.5)),
    "light_area_rectangle": ("AREA", dict(power=100.0, height=1.0, shape="RECTANGLE", size=0.5,
                                          size_y=0.25)),
    "light_area_disk": ("AREA", dict(power=100.0, height=1.0, shape="DISK", size=0.5)),
    "light_area_ellipse": ("AREA", dict(power=100.0, height=1.0, shape="ELLIPSE", size=0.5,
                                        size_y=0.25)),
}


# ---------------------------------------------------------------------------------------------
# Session, materials, meshes


def reset_session():
    """Empty factory session with Cycles, a black world and modest default sampling."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    black_world(scene)
    set_cycles(scene, samples=64, seed=0, bounces=1)
    return scene


def _material(name, shader_builder):
    mat = bpy.data.materials.new(name)
    use_nodes(mat)
    tree = mat.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(shader_builder(tree), out.inputs["Surface"])
    return mat


def emission_material(name, color=(1.0, 1.0, 1.0), strength=1.0):
    """Emission of radiance strength * color -> Material Output."""
    def build(tree):
        em = tree.nodes.new("ShaderNodeEmission")
        em.inputs["Color"].default_value = (*color, 1.0)
        em.inputs["Strength"].default_value = strength
        return em.outputs["Emission"]
    return _material(name, build)


def diffuse_emission_material(name, albedo, emission_color=(1.0, 1.0, 1.0), strength=1.0):
    """Add Shader(Diffuse BSDF albedo, Emission strength * color) -> Material Output."""
    def build(tree):
        bsdf = tree.nodes.new("ShaderNodeBsdfDiffuse")
        bsdf.inputs["Color"].default_value = (*albedo, 1.0)
        bsdf.inputs["Roughness"].default_value = 0.0
        em = tree.nodes.new("ShaderNodeEmission")
        em.inputs["Color"].default_value = (*emission_color, 1.0)
        em.inputs["Strength"].default_value = strength
        add = tree.nodes.new("ShaderNodeAddShader")
        tree.links.new(bsdf.outputs["BSDF"], add.inputs[0])
        tree.links.new(em.outputs["Emission"], add.inputs[1])
        return add.outputs["Shader"]
    return _material(name, build)


# Friendly keyword -> Principled BSDF socket name (anything else: words title-cased).
_PRINCIPLED_ALIASES = {
    "ior": "IOR",
    "transmission": "Transmission Weight",
    "subsurface": "Subsurface Weight",
    "coat": "Coat Weight",
    "sheen": "Sheen Weight",
    "specular": "Specular IOR Level",
    "specular_ior_level": "Specular IOR Level",
    "alpha": "Alpha",
}


def principled_socket_name(key):
    """'base_color' -> 'Base Color', 'ior' -> 'IOR', 'transmission' -> 'Transmission Weight';
    a name that already contains a space or a capital is taken as the socket name."""
    if key in _PRINCIPLED_ALIASES:
        return _PRINCIPLED_ALIASES[key]
    if " " in key or key != key.lower():
        return key
    return " ".join(w.capitalize() for w in key.split("_"))


def principled_material(name, **inputs):
    """Principled BSDF with the given inputs (Blender defaults for the rest) -> Material Output.
    A scalar given for a color socket is broadcast to gray."""
    def build(tree):
        bsdf = tree.nodes.new("ShaderNodeBsdfPrincipled")
        for key, value in inputs.items():
            sock = bsdf.inputs[principled_socket_name(key)]
            if sock.type == "RGBA" and not hasattr(value, "__len__"):
                value = (value, value, value, 1.0)
            elif sock.type == "RGBA" and len(value) == 3:
                value = (*value, 1.0)
            sock.default_value = value
        return bsdf.outputs["BSDF"]
    return _material(name, build)


def disk_verts_faces(radius, segments, rings):
    """A disk in the local XY plane facing +z: a center vertex, `rings` equally spaced rings of
    `segments` vertices, a triangle fan around the center and quads outside."""
    verts = [Vector((0.0, 0.0, 0.0))]
    for r in range(1, rings + 1):
        rad = radius * r / rings
        for s in range(segments):
            a = 2.0 * math.pi * s / segments
            verts.append(Vector((rad * math.cos(a), rad * math.sin(a), 0.0)))

    def idx(r, s):  # ring r >= 1, segment s
        return 1 + (r - 1) * segments + (s % segments)

    faces = [(0, idx(1, s), idx(1, s + 1)) for s in range(segments)]
    for r in range(1, rings):
        for s in range(segments):
            faces.append((idx(r, s), idx(r + 1, s), idx(r + 1, s + 1), idx(r, s + 1)))
    return verts, faces


def receiver_plane(name="Plane", size=2.0, subdivisions=16, albedo=0.8, material=None):
    """A size x size plane at z = 0 facing +z, subdivisions x subdivisions quads, centered on the
    origin (so (0, 0, 0) is a vertex when subdivisions is even)."""
    h = size / 2.0
    verts, faces = grid_verts_faces((-h, -h, 0.0), (size, 0.0, 0.0), (0.0, size, 0.0),
                                    subdivisions, subdivisions)
    if material is None:
        material = diffuse_material("White", (albedo, albedo, albedo))
    return mesh_object(name, verts, faces, material)


# ---------------------------------------------------------------------------------------------
# Cycles


def set_cycles(scene, samples, seed=0, bounces=1):
    """Cycles settings for reference bakes: CPU, fixed seed, no denoising, no adaptive sampling,
    no clamping, only diffuse bounces (`diffuse_bounces = bounces`, total `max_bounces` no lower),
    no glossy/transmission/volume/transparent bounces, no caustics, default light tree."""
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.seed = seed
    c.use_animated_seed = False
    c.use_denoising = False
    c.use_adaptive_sampling = False
    c.sample_clamp_direct = 0.0   # 0 = off; Blender's default indirect clamp (10) would bias
    c.sample_clamp_indirect = 0.0
    c.max_bounces = max(bounces, 1)
    c.diffuse_bounces = bounces
    c.glossy_bounces = 0
    c.transmission_bounces = 0
    c.volume_bounces = 0
    c.transparent_max_bounces = 0
    c.min_light_bounces = 0
    c.min_transparent_bounces = 0
    c.caustics_reflective = False
    c.caustics_refractive = False
    scene.render.use_persistent_data = False
    return c


# ---------------------------------------------------------------------------------------------
# Builders


def mesh_objects(names=None):
    """Mesh objects of the scene, sorted by name (or in the order of `names`)."""
    objs = {o.name: o for o in bpy.context.scene.objects if o.type == "MESH"}
    if names is None:
        return [objs[n] for n in sorted(objs)]
    return [objs[n] for n in names]


def cornell_box():
    """Open sample_blends/cornell_box.blend (building it first if it is missing); returns its
    seven meshes sorted by name."""
    if CORNELL_BLEND.exists():
        bpy.ops.wm.open_mainfile(filepath=str(CORNELL_BLEND), load_ui=False)
    else:
        cornell_script.build()
    return mesh_objects(CORNELL_OBJECTS)


CHECKER_COLORS = ((0.85, 0.2, 0.1), (0.95, 0.9, 0.35))  # sRGB-encoded, as an artist paints


def checker_image(name="Checker", size=64, squares=8, colors=CHECKER_COLORS):
    """A packed byte image (sRGB color space) of `squares` x `squares` checker cells."""
    import numpy as np

    image = bpy.data.images.new(name, size, size, alpha=False, float_buffer=False)
    image.colorspace_settings.name = "sRGB"  # first: changing it later drops the pixels
    cell = (np.arange(size) * squares) // size
    parity = (cell[:, None] + cell[None, :]) % 2  # [row y, column x]
    rgba = np.ones((size, size, 4), np.float32)
    rgba[..., :3] = np.where(parity[..., None] == 0, colors[0], colors[1])
    image.pixels.foreach_set(rgba.ravel())
    image.update()  # without it, pack() has no pixels to pack and leaves the image generated
    image.pack()
    return image


def image_material(name, image, interpolation="Linear", extension="REPEAT"):
    """Diffuse BSDF whose Color is an Image Texture node of `image` (default UV map)."""

    def build(tree):
        tex = tree.nodes.new("ShaderNodeTexImage")
        tex.image = image
        tex.interpolation = interpolation
        tex.extension = extension
        bsdf = tree.nodes.new("ShaderNodeBsdfDiffuse")
        bsdf.inputs["Roughness"].default_value = 0.0
        tree.links.new(tex.outputs["Color"], bsdf.inputs["Color"])
        return bsdf.outputs["BSDF"]

    return _material(name, build)


def cornell_checker():
    """The Cornell box with a checker image texture on the left wall (see `checker_image`)."""
    objects = cornell_box()
    wall = bpy.data.objects["LeftWall"]
    wall.data.materials[0] = image_material("Checker", checker_image())
    return objects


def add_light(kind, name="Light", location=(0.0, 0.0, 1.0), rotation=(0.0, 0.0, 0.0),
              color=(1.0, 1.0, 1.0), **props):
    """Link a light object; `props` are set on the light datablock (energy, size, ...)."""
    data = bpy.data.lights.new(name, kind)
    data.color = color
    for key, value in props.items():
        setattr(data, key, value)
    obj = bpy.data.objects.new(name, data)
    obj.location = location
    obj.rotation_euler = rotation
    bpy.context.scene.collection.objects.link(obj)
    return obj


def plane_with_light(kind, *, strength=3.0, tilt_deg=30.0, angle_deg=1.0, power=100.0,
                     height=1.0, radius=0.0, spot_size_deg=60.0, spot_blend=0.3,
                     soft_falloff=True, shape="SQUARE", size=0.5, size_y=0.25,
                     color=(1.0, 1.0, 1.0),
                     plane_size=2.0, subdivisions=16, albedo=0.8):
    """Receiver plane "Plane" (plane_size x plane_size at z = 0, facing +z, subdivisions^2 quads,
    Diffuse `albedo`) and one light "Light" of `kind`:

    - 'SUN': `strength` W/m^2, disc `angle_deg`, direction tilted `tilt_deg` from the normal
      (rotated about +x).
    - 'POINT': `power` W at (0, 0, height), sphere radius `radius` (shadow_soft_size),
      `soft_falloff` (Blender's use_soft_falloff, default on).
    - 'SPOT': `power` W at (0, 0, height) pointing straight down, cone `spot_size_deg` (full
      angle), `spot_blend`, radius `radius`, `soft_falloff`. At height 1 the 60 deg cone's edge
      is a circle of radius tan(30 deg) = 0.577 m on the plane.
    - 'AREA': `power` W at (0, 0, height) pointing straight down, `shape` SQUARE / RECTANGLE /
      DISK / ELLIPSE, `size` (x) and `size_y` (y, for RECTANGLE and ELLIPSE).
    Returns [plane]."""
    reset_session()
    plane = receiver_plane(size=plane_size, subdivisions=subdivisions, albedo=albedo)
    kind = kind.upper()
    if kind == "SUN":
        add_light("SUN", location=(0.0, 0.0, 5.0), rotation=(math.radians(tilt_deg), 0.0, 0.0),
                  color=color, energy=strength, angle=math.radians(angle_deg))
    elif kind == "POINT":
        add_light("POINT", location=(0.0, 0.0, height), color=color, energy=power,
                  shadow_soft_size=radius, use_soft_falloff=soft_falloff)
    elif kind == "SPOT":
        add_light("SPOT", location=(0.0, 0.0, height), color=color, energy=power,
                  shadow_soft_size=radius, use_soft_falloff=soft_falloff,
                  spot_size=math.radians(spot_size_deg), spot_blend=spot_blend)
    elif kind == "AREA":
        props = dict(energy=power, shape=shape, size=size)
        if shape in ("RECTANGLE", "ELLIPSE"):
            props["size_y"] = size_y
        add_light("AREA", location=(0.0, 0.0, height), color=color, **props)
    else:
        raise ValueError(f"plane_with_light: kind must be SUN, POINT, SPOT or AREA, got {kind!r}")
    return [plane]


def light_scene(name):
    """Build the calibration scene `name` of LIGHT_SCENES (e.g. 'light_spot'); returns [plane]."""
    kind, params = LIGHT_SCENES[name]
    return plane_with_light(kind, **params)


def coaxial_disks(radius=1.0, distance=1.0, segments=64, rings=16):
    """Two coaxial disks facing each other: "Receiver" (white Diffuse 0.8) at z = 0 facing +z,
    and "Emitter" (Emission, radiance 1 white) at z = distance facing -z. No lights, black world.
    Returns [Receiver, Emitter]."""
    reset_session()
    verts, faces = disk_verts_faces(radius, segments, rings)
    receiver = mesh_object("Receiver", verts, faces, diffuse_material("White", (0.8, 0.8, 0.8)))
    emitter = mesh_object("Emitter", verts, faces, emission_material("Emission"),
                          location=(0.0, 0.0, distance), rotation=(math.pi, 0.0, 0.0))
    return [receiver, emitter]


def furnace_box(size=2.0, quads=8, albedo=0.5, emission=1.0):
    """A closed cube "Furnace" (edge `size`, centered on the origin, `quads` x `quads` per face,
    merged vertices, normals pointing inward) with Add(Diffuse `albedo`, Emission `emission`
    white). No lights, black world. Returns [Furnace]."""
    reset_session()
    h = size / 2.0
    s = size
    faces_spec = [  # origin, u, v with u x v = inward normal
        ((-h, -h, -h), (s, 0, 0), (0, s, 0)),   # z = -h, normal +z
        ((-h, -h, h), (0, s, 0), (s, 0, 0)),    # z = +h, normal -z
        ((-h, -h, -h), (0, 0, s), (s, 0, 0)),   # y = -h, normal +y
        ((-h, h, -h), (s, 0, 0), (0, 0, s)),    # y = +h, normal -y
        ((-h, -h, -h), (0, s, 0), (0, 0, s)),   # x = -h, normal +x
        ((h, -h, -h), (0, 0, s), (0, s, 0)),    # x = +h, normal -x
    ]
    verts, faces = grids_verts_faces(faces_spec, quads)
    mat = diffuse_emission_material("Furnace", (albedo, albedo, albedo), strength=emission)
    return [mesh_object("Furnace", verts, faces, mat, merge=True)]


def principled_plane(name="Plane", size=1.0, subdivisions=2, **inputs):
    """A size x size plane "Plane" at z = 0 facing +z with one Principled BSDF; `inputs` are
    socket values by name or friendly keyword (base_color=0.6, metallic=0.5, transmission=0.5,
    roughness=0.25, ior=1.5, ...), Blender defaults for the rest. No lights, black world.
    Returns [plane]."""
    reset_session()
    mat = principled_material("Principled", **inputs)
    return [receiver_plane(name=name, size=size, subdivisions=subdivisions, material=mat)]


BUILDERS = {
    "cornell_box": cornell_box,
    "coaxial_disks": coaxial_disks,
    "furnace_box": furnace_box,
    "principled_plane": principled_plane,
    "cornell_checker": cornell_checker,
}


def build(name):
    """Build a scene by builder name or LIGHT_SCENES name; returns its mesh objects."""
    if name in LIGHT_SCENES:
        return light_scene(name)
    return BUILDERS[name]()


if __name__ == "__main__":
    build(sys.argv[1])
    if len(sys.argv) > 2:
        bpy.ops.wm.save_as_mainfile(filepath=sys.argv[2], compress=True)
