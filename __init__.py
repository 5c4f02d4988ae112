"""pbgi: GPU point-based global illumination baking for Blender.

Blender loads an extension from the ``__init__.py`` at the root of its zip; this file only
forwards to the ``addon`` package, where everything lives.
"""

from __future__ import annotations

from .addon import register, unregister

__all__ = ["register", "unregister"]
