"""Write baked values into color attributes, and remove them again.

pbgi only ever replaces what it made: every mesh it wrote to lists the attribute names in its
custom property `pbgi_attributes`. An existing attribute of the same name that is not listed is
the user's; it is left alone (an error) unless the `overwrite` setting is on, and even then only
a color attribute is replaced, never positions, UV maps or other data.

Writing is split in two so a bake changes nothing unless everything can be written:
`check_writable()` runs before the bake for every target, `write_color_attribute()` after it.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import PbgiError
from ..core.receivers import point_domain_mean

OWNED_PROPERTY = "pbgi_attributes"
_COLOR_TYPES = {"FLOAT_COLOR", "BYTE_COLOR"}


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


def check_writable(mesh, name: str, *, overwrite: bool, object_name: str = "") -> None:
    """Raise `PbgiError` if writing attribute `name` on `mesh` would replace data that is not
    pbgi's (or that is not a color attribute at all); the message names the object and the fix.
    """
    who = f"Object '{object_name}' (mesh '{mesh.name}')" if object_name else f"Mesh '{mesh.name}'"
    if not name or not name.strip():
        raise PbgiError("The attribute name is empty; set pbgi's Attribute to a name")
    if mesh.library is not None or not getattr(mesh, "is_editable", True):
        raise PbgiError(f"{who} is linked from a library and cannot be changed; make it local "
                        f"or leave it out (Selected Only)")
    if name.startswith("."):
        raise PbgiError(f"Attribute name '{name}' is reserved for Blender's internal data "
                        f"(names starting with '.'); choose another name")
    attr = mesh.attributes.get(name)
    if attr is None or name in owned_attributes(mesh):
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
    attr.data.foreach_set("color", rgba.ravel())
    mesh.color_attributes.active_color = attr
    _set_owned(mesh, owned_attributes(mesh) + [name])
    mesh.update()


def clear_attributes(mesh) -> list[str]:
    """Remove every attribute pbgi made on `mesh`; returns the names removed."""
    removed = []
    for name in owned_attributes(mesh):
        attr = mesh.attributes.get(name)
        if attr is not None:
            mesh.attributes.remove(attr)
            removed.append(name)
    _set_owned(mesh, [])
    if removed:
        mesh.update()
    return removed
