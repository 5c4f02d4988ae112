"""pbgi: bake point-based global illumination (color bleeding) into color attributes.

`addon.core` is the engine (numpy + pyopencl, no bpy). `addon.blender` is the Blender edge.
Importing this package must not import bpy, so `import addon.core` works anywhere; the Blender
parts load only when `register()` is called.
"""

from __future__ import annotations


def register() -> None:
    """Register the add-on's classes, properties and CLI command (imports bpy lazily)."""
    from . import blender

    blender.register()


def unregister() -> None:
    """Undo `register()`."""
    from . import blender

    blender.unregister()
