"""Which objects take part in a bake: geometry types, render visibility, instance names.

`preflight.py` (the Bake button's `poll()`) and `extract.py` share these rules.
"""

from __future__ import annotations

GEOMETRY_TYPES = {"MESH", "CURVE", "SURFACE", "FONT", "META", "CURVES", "POINTCLOUD", "VOLUME"}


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


def renders(obj, visible_collections: set[str] | None, is_instance: bool) -> bool:
    """False when `obj` (original) is hidden from render, itself or through its collections.

    An instance's object may sit in a collection that is not in the view layer at all (only
    instanced), so for instances only the object's own flag counts.
    """
    if obj.hide_render:
        return False
    if is_instance or visible_collections is None:
        return True
    return any(c.name_full in visible_collections for c in obj.users_collection)


def instance_name(instance, obj) -> str:
    parent = instance.parent
    if instance.is_instance and parent is not None and parent.original != obj.original:
        return f"{parent.original.name}/{obj.original.name}"
    return obj.original.name
