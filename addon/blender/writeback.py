"""Write baked values into color attributes, and remove them again.

pbgi only ever replaces what it made: every mesh it wrote to lists the attribute names in its
custom property `pbgi_attributes`, and `pbgi_attribute_stamps` records for each what pbgi wrote
(type, domain and a checksum of the values). An attribute of that name is pbgi's only while it
still is what pbgi wrote: one the user made under that name (after Clear, or after deleting
pbgi's), or painted over, is the user's. The user's attributes are left alone (an error)
unless the `overwrite` setting is on, and even then only a color attribute is replaced, never
positions, UV maps or other data.

Writing is split in two so a bake changes nothing unless everything can be written:
`check_writable()` runs before the bake for every target, `write_color_attribute()` after it.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import PbgiError
from ..core.receivers import point_domain_mean

OWNED_PROPERTY = "pbgi_attributes"
STAMP_PROPERTY = "pbgi_attribute_stamps"  # name -> "TYPE:DOMAIN:crc32 of the RGBA floats"
_COLOR_TYPES = {"FLOAT_COLOR", "BYTE_COLOR"}
BUILTIN_ATTRIBUTES = ("position", "material_index", "sharp_face", "sharp_edge")
"""Mesh attribute names Blender keeps for its own data even while a mesh lacks them: a color
attribute of such a name cannot be made (`attributes.new` returns None)."""


def owned_attributes(mesh) -> list[str]:
    """Names of the attributes pbgi made on `mesh` (that still exist or not)."""
    value = mesh.get(OWNED_PROPERTY)
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    try:
        return [str(v) for v in value]
    except TypeError:
        return []


def _set_owned(mesh, names: list[str]) -> None:
    if names:
        mesh[OWNED_PROPERTY] = sorted(set(names))
    elif OWNED_PROPERTY in mesh:
        del mesh[OWNED_PROPERTY]
    stamps = mesh.get(STAMP_PROPERTY)
    if stamps is not None:
        for name in [k for k in stamps if k not in names]:
            del stamps[name]
        if not stamps.keys():
            del mesh[STAMP_PROPERTY]


def _stamp(attr) -> str:
    """What identifies an attribute's contents: its type, domain and a checksum of them."""
    import zlib

    rgba = np.empty(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color", rgba)
    return f"{attr.data_type}:{attr.domain}:{zlib.crc32(rgba.tobytes()):08x}"


def is_owned(mesh, name: str) -> bool:
    """The attribute `name` on `mesh` is one pbgi made and nobody changed since (see the
    module docstring); a missing attribute is nobody's. Meshes baked before stamps existed
    count their listed FLOAT_COLOR attributes as pbgi's."""
    attr = mesh.attributes.get(name)
    if attr is None or name not in owned_attributes(mesh):
        return False
    if attr.data_type not in _COLOR_TYPES:
        return False
    stamps = mesh.get(STAMP_PROPERTY)
    if stamps is None or name not in stamps:
        return attr.data_type == "FLOAT_COLOR"
    return str(stamps[name]) == _stamp(mesh.color_attributes[name])


def linked_from(mesh) -> str:
    """"library '<file>'" when `mesh` comes from a linked library, "a library override" when
    it is otherwise not editable, else "" (pbgi cannot write to it)."""
    library = getattr(mesh, "library", None)
    if library is not None:
        return f"library '{library.filepath}'"
    return "" if getattr(mesh, "is_editable", True) else "a library override"


def check_writable(mesh, name: str, *, overwrite: bool, object_name: str = "") -> None:
    """Raise `PbgiError` if writing attribute `name` on `mesh` would replace data that is not
    pbgi's (or that is not a color attribute at all); the message names the object and the fix.
    """
    who = f"Object '{object_name}' (mesh '{mesh.name}')" if object_name else f"Mesh '{mesh.name}'"
    if not name or not name.strip():
        raise PbgiError("The attribute name is empty; set pbgi's Attribute to a name")
    if linked_from(mesh):
        raise PbgiError(f"{who} is linked from a library and cannot be changed; make it local "
                        f"or leave it out (Selected Only)")
    if name.startswith("."):
        raise PbgiError(f"Attribute name '{name}' is reserved for Blender's internal data "
                        f"(names starting with '.'); choose another name")
    if name in BUILTIN_ATTRIBUTES and mesh.attributes.get(name) is None:
        raise PbgiError(f"{who}: '{name}' is the name of one of Blender's own attributes "
                        f"(it is not on this mesh yet, but Blender keeps the name for it); "
                        f"choose another name")
    attr = mesh.attributes.get(name)
    if attr is None or is_owned(mesh, name):
        if attr is not None and getattr(attr, "is_required", False):
            raise PbgiError(f"{who}: '{name}' is a required attribute; choose another name")
        return
    if getattr(attr, "is_required", False) or getattr(attr, "is_internal", False):
        raise PbgiError(f"{who}: '{name}' is Blender's own attribute; choose another name")
    is_color = attr.data_type in _COLOR_TYPES and attr.domain in ("POINT", "CORNER")
    if not is_color:
        raise PbgiError(f"{who} already has a {attr.data_type} attribute '{name}' on the "
                        f"{attr.domain} domain that pbgi did not make; choose another attribute "
                        f"name (Overwrite only replaces color attributes)")
    if not overwrite:
        raise PbgiError(f"{who} already has a color attribute '{name}' that pbgi did not make; "
                        f"choose another attribute name, or enable Overwrite to replace it")


def write_color_attribute(mesh, name: str, domain: str, corner_rgb: np.ndarray,
                          corner_vertex: np.ndarray) -> None:
    """Store `corner_rgb` (float (C, 3), mesh corner order) as FLOAT_COLOR attribute `name`.

    `domain` is 'CORNER' or 'POINT' (the mean of each vertex's corners, as Cycles does);
    alpha is 1; the attribute becomes the active color attribute and is marked as pbgi's.
    Call `check_writable()` first; this replaces whatever attribute `name` is there.
    """
    if domain not in ("CORNER", "POINT"):
        raise PbgiError(f"attribute_domain: expected 'CORNER' or 'POINT', got {domain!r}")
    rgb = np.asarray(corner_rgb, np.float32).reshape(-1, 3)
    if rgb.shape[0] != len(mesh.loops):
        raise PbgiError(f"Mesh '{mesh.name}' changed during the bake ({len(mesh.loops)} corners "
                        f"now, {rgb.shape[0]} baked); bake again")
    if domain == "POINT":
        rgb = point_domain_mean(rgb, corner_vertex, len(mesh.vertices))
    rgba = np.ones((rgb.shape[0], 4), np.float32)
    rgba[:, :3] = np.nan_to_num(rgb, nan=0.0, posinf=0.0, neginf=0.0)
    existing = mesh.attributes.get(name)
    if existing is not None:
        mesh.attributes.remove(existing)
    attr = mesh.color_attributes.new(name, "FLOAT_COLOR", domain)
    if attr is None or attr.name != name:  # a name Blender keeps (checked before, normally)
        if attr is not None:
            mesh.color_attributes.remove(attr)
        raise PbgiError(f"Blender refused a color attribute named '{name}' on mesh "
                        f"'{mesh.name}'; choose another attribute name")
    attr.data.foreach_set("color", rgba.ravel())
    mesh.color_attributes.active_color = attr
    _set_owned(mesh, owned_attributes(mesh) + [name])
    if mesh.get(STAMP_PROPERTY) is None:
        mesh[STAMP_PROPERTY] = {}
    mesh[STAMP_PROPERTY][name] = _stamp(attr)
    mesh.update()


def read_colors(attr) -> np.ndarray:
    """The RGB of a color attribute, float32 (n, 3) in its domain's order (linear)."""
    buf = np.empty(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color", buf)
    return buf.reshape(-1, 4)[:, :3]


LIGHTMAP_UV = "PBGI_Lightmap"  # the UV map Create Lightmap UVs makes
UV_OWNED_PROPERTY = "pbgi_uv_maps"  # on a mesh: UV map name -> crc32 of the UVs pbgi wrote


def write_lightmap_uv(mesh, corner_uv: np.ndarray) -> None:
    """Add (or refill pbgi's own) UV map LIGHTMAP_UV on `mesh` with `corner_uv` (float (C, 2),
    mesh corner order), marked as pbgi's so Clear removes it; other UV maps are untouched."""
    layer = mesh.uv_layers.get(LIGHTMAP_UV)
    if layer is None:
        layer = mesh.uv_layers.new(name=LIGHTMAP_UV, do_init=False)
    layer.data.foreach_set("uv", np.asarray(corner_uv, np.float32).ravel())
    owned = dict(_uv_stamps(mesh))
    owned[LIGHTMAP_UV] = _uv_stamp(layer)
    mesh[UV_OWNED_PROPERTY] = owned
    mesh.update()


def _uv_stamp(layer) -> str:
    import zlib

    uv = np.empty(len(layer.data) * 2, np.float32)
    layer.data.foreach_get("uv", uv)
    return f"{zlib.crc32(uv.tobytes()):08x}"


def _uv_stamps(mesh) -> dict[str, str]:
    """UV map name -> stamp of what pbgi wrote (an older list of names: no stamps)."""
    value = mesh.get(UV_OWNED_PROPERTY)
    if value is None:
        return {}
    if hasattr(value, "keys"):
        return {str(k): str(v) for k, v in value.items()}
    return {str(name): "" for name in value}


def clear_uv_maps(mesh) -> list[str]:
    """Remove the UV maps pbgi made on `mesh` and nobody changed since (a map the user made
    under that name, or edited, is theirs); returns their names."""
    removed = []
    for name, stamp in _uv_stamps(mesh).items():
        layer = mesh.uv_layers.get(name)
        if layer is not None and (not stamp or _uv_stamp(layer) == stamp):
            mesh.uv_layers.remove(layer)
            removed.append(name)
    if UV_OWNED_PROPERTY in mesh:
        del mesh[UV_OWNED_PROPERTY]
    return removed


def clear_attributes(mesh) -> list[str]:
    """Remove every attribute pbgi made on `mesh` (and nobody changed since: `is_owned`);
    returns the names removed. The record of the others is dropped: they are the user's."""
    removed = []
    for name in owned_attributes(mesh):
        if is_owned(mesh, name):
            mesh.attributes.remove(mesh.attributes[name])
            removed.append(name)
    _set_owned(mesh, [])
    if removed:
        mesh.update()
    return removed


# ---------------------------------------------------------------------------------------------
# Images (the IMAGE_TEXTURES target)

IMAGE_OWNED_PROPERTY = "pbgi_baked"  # set on every image pbgi made
IMAGE_OBJECT_PROPERTY = "pbgi_object"  # the object whose bake it holds
IMAGE_FOLDER = "//pbgi/"


def image_name(object_name: str, attribute_name: str) -> str:
    """The baked image of an object: `<object>_<attribute_name>` (docs/interface.md)."""
    return f"{object_name}_{attribute_name}"


def is_pbgi_image(image) -> bool:
    return bool(image.get(IMAGE_OWNED_PROPERTY, False))


def check_image_writable(name: str, *, overwrite: bool, object_name: str = "") -> None:
    """Raise `PbgiError` if making image `name` would replace an image pbgi did not make."""
    import bpy

    image = bpy.data.images.get(name)
    if image is None or is_pbgi_image(image):
        return
    if image.library is not None:
        raise PbgiError(f"Image '{name}' (for object '{object_name}') is linked from a library; "
                        f"change the Attribute name (Output panel; it names the images too)")
    if not overwrite:
        raise PbgiError(f"An image '{name}' that pbgi did not make already exists (it would hold "
                        f"the bake of object '{object_name}'); rename that image, change the "
                        f"Attribute name (Output panel; it names the images too), or enable "
                        f"Overwrite to replace it")


def image_folder(override: str | None = None, *, create: bool = True) -> str | None:
    """Absolute folder the baked images are saved into: `override` when given, else
    `//pbgi/<blend name>/` beside the .blend, or None when the .blend was never saved (the
    images are packed into it instead). Raises `PbgiError` when the folder cannot be made or
    written. `create=False` (the check before a bake) creates nothing: a missing folder only
    needs a writable parent."""
    import os
    import tempfile

    import bpy

    if override is None and not bpy.data.filepath:
        return None
    folder = os.path.abspath(override) if override is not None else os.path.join(
        bpy.path.abspath(IMAGE_FOLDER), blend_folder_name(bpy.data.filepath))
    folder = os.path.normpath(folder)

    def fail(why: str) -> PbgiError:
        return PbgiError(f"Cannot write the baked images into '{folder}' ({why}); make the "
                         f"folder writable, or save the .blend somewhere writable")

    if not create and not os.path.exists(folder):
        parent = os.path.dirname(folder)
        while parent and not os.path.exists(parent) and os.path.dirname(parent) != parent:
            parent = os.path.dirname(parent)
        if not os.path.isdir(parent) or not os.access(parent, os.W_OK | os.X_OK):
            raise fail(f"'{parent}' is not a writable folder")
        return folder
    try:
        os.makedirs(folder, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".pbgi-write-test-"):
            pass
    except OSError as exc:
        raise fail(exc.strerror or str(exc)) from exc
    return folder


def image_file_name(name: str) -> str:
    """The .exr file name of baked image `name`: the name itself where it is safe in a file
    name, else its cleaned form plus a hash of the name, so `Box.001`, `Box_001` and `Box 001`
    never share a file."""
    import zlib

    import bpy

    clean = bpy.path.clean_name(name)
    if clean != name:
        clean += f"_{zlib.crc32(name.encode('utf-8')):08x}"
    return clean + ".exr"


def blend_folder_name(filepath: str) -> str:
    """The subfolder of `pbgi/` that a .blend's images go to: its file name without .blend,
    made safe (`kitchen.blend` and `garage.blend` beside each other never share a lightmap)."""
    import os

    stem = os.path.splitext(os.path.basename(filepath))[0] or "untitled"
    return image_file_name(stem)[:-len(".exr")]


def write_images(images: list[tuple[str, str, np.ndarray]], folder: str | None, *,
                 half: bool = True) -> list[str]:
    """Create or update one float image per (name, object name, rgb (size, size, 3), rows
    bottom-up), backed by a scene-linear, ZIP-compressed OpenEXR file (half float, or 32-bit
    with `half=False`) that pbgi writes itself (addon/core/exr.py): Blender's own EXR writer
    stores display-encoded values. The files go into `folder`; None (a .blend never saved):
    they are packed into the .blend instead.

    All or nothing: every file is written under a temporary name first; only when all are
    written do they replace the old files and the images load them, so a failed write leaves
    the old images and files as they were (`PbgiError`). Returns user-facing notes."""
    import os
    import shutil
    import tempfile

    import bpy

    from ..core import exr

    staging = tempfile.mkdtemp(prefix="pbgi-pack-") if folder is None else None
    target_folder = folder if folder is not None else staging
    staged: list[tuple[str, str]] = []  # (temporary file, final file)
    try:
        for name, _object_name, rgb in images:
            final = os.path.join(target_folder, image_file_name(name))
            temporary = os.path.join(target_folder, f".{os.path.basename(final)}.pbgi-new")
            try:
                exr.write_exr(temporary, np.asarray(rgb, np.float32), half=half)
            except OSError as exc:
                raise PbgiError(f"Cannot save image '{name}' to '{final}': "
                                f"{exc.strerror or exc}; free some disk space or make the "
                                f"folder writable") from exc
            staged.append((temporary, final))
        for temporary, final in staged:
            os.replace(temporary, final)
        staged_done = [final for _t, final in staged]
        for (name, object_name, _rgb), path in zip(images, staged_done):
            _load_image(bpy, name, object_name, path, pack=folder is None)
    except Exception:
        for temporary, _final in staged:
            if os.path.exists(temporary):
                os.unlink(temporary)
        raise
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
    notes = []
    if folder is None and images:
        notes.append(f"The .blend was never saved, so the {len(images)} baked image(s) are "
                     f"packed into it; save the .blend to keep them (after saving, a new bake "
                     f"writes them as OpenEXR into {IMAGE_FOLDER}<blend name>/)")
    return notes


def _load_image(bpy, name: str, object_name: str, path: str, *, pack: bool) -> None:
    """Point image `name` (made when missing) at the EXR file `path` and load it; `pack`
    packs the file's bytes into the .blend (the file itself is temporary then)."""
    image = bpy.data.images.get(name)
    if image is not None and image.source != "FILE":
        bpy.data.images.remove(image)  # a generated image of an older pbgi: replaced
        image = None
    if image is None:
        image = bpy.data.images.load(path, check_existing=False)
        image.name = name
    else:
        if image.packed_file is not None:
            image.unpack(method="REMOVE")
        image.filepath_raw = path
    if not pack and bpy.data.filepath:
        image.filepath_raw = bpy.path.relpath(path)
    image.colorspace_settings.name = "Linear Rec.709"
    image.alpha_mode = "NONE"
    image.reload()
    if pack:
        image.pack()
    image[IMAGE_OWNED_PROPERTY] = True
    image[IMAGE_OBJECT_PROPERTY] = object_name
    image.use_fake_user = True  # no material uses it: without this, saving drops it


def clear_images(object_names: set[str] | None = None) -> list[str]:
    """Remove the images pbgi made (for `object_names` only, when given); returns their names.
    The .exr files stay on disk: files are the user's to delete."""
    import bpy

    names = [image.name for image in bpy.data.images if is_pbgi_image(image)
             and (object_names is None or image.get(IMAGE_OBJECT_PROPERTY) in object_names)]
    for name in names:
        bpy.data.images.remove(bpy.data.images[name])
    return names
