"""Fixtures for tests that run on the bpy module: the add-on registered once, empty scenes.

Bakes here use small settings (`FAST`) so the whole folder stays quick on PoCL.
"""

from __future__ import annotations

import bpy  # noqa: I001  (bpy first: mathutils and friends exist only after it)
import pytest

import addon

# Low-cost engine settings for bakes in tests (scene.pbgi property names).
FAST = {"surfel_budget": 2000, "light_samples": 4, "world_samples": 4}


@pytest.fixture(scope="session", autouse=True)
def pbgi_registered():
    """Register the add-on from the repository root for the whole session."""
    from addon import blender

    if not blender.is_registered():
        addon.register()
    yield
    # Left registered on purpose: other test modules of the session may still use bpy.


@pytest.fixture
def fresh_scene(pbgi_registered):
    """An empty factory scene (no objects, no world) with fast pbgi settings."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    for key, value in FAST.items():
        setattr(scene.pbgi, key, value)
    return scene
