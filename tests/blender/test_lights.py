"""Blender lights and world -> the engine's `Lights` table and world color."""

from __future__ import annotations

import math

import bpy  # noqa: I001
import numpy as np
import pytest

from addon.blender.extract import extract_scene
from addon.core.scene import (
    LIGHT_AREA_DISK,
    LIGHT_AREA_RECT,
    LIGHT_POINT,
    LIGHT_SPOT,
    LIGHT_SUN,
)


def _light(kind, name="Lamp", location=(0.0, 0.0, 0.0), rotation=(0.0, 0.0, 0.0),
           scale=(1.0, 1.0, 1.0), **props):
    data = bpy.data.lights.new(name, kind)
    for key, value in props.items():
        setattr(data, key, value)
    obj = bpy.data.objects.new(name, data)
    obj.location, obj.rotation_euler, obj.scale = location, rotation, scale
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _lights(scene):
    ex = extract_scene(scene, bpy.context.evaluated_depsgraph_get())
    return ex.scene.lights, ex.messages


def test_point_light(fresh_scene):
    _light("POINT", location=(1.0, 2.0, 3.0), energy=100.0, color=(1.0, 0.5, 0.25),
           shadow_soft_size=0.3)
    lights, _ = _lights(fresh_scene)
    assert lights.count == 1 and lights.name == ("Lamp",)
    assert lights.kind[0] == LIGHT_POINT
    assert lights.position[0] == pytest.approx((1.0, 2.0, 3.0))
    assert lights.power[0] == pytest.approx((100.0, 50.0, 25.0))
    assert lights.radius[0] == pytest.approx(0.3)


def test_spot_light(fresh_scene):
    _light("SPOT", rotation=(math.pi / 2, 0.0, 0.0), energy=50.0, spot_size=1.0,
           spot_blend=0.2, shadow_soft_size=0.1)
    lights, _ = _lights(fresh_scene)
    assert lights.kind[0] == LIGHT_SPOT
    # Rotating -Z by 90 degrees about X points it along +Y.
    assert lights.direction[0] == pytest.approx((0.0, 1.0, 0.0), abs=1e-6)
    cos_half = math.cos(0.5)
    assert lights.spot_cos_half[0] == pytest.approx(cos_half)
    assert lights.spot_smooth[0] == pytest.approx((1.0 - cos_half) * 0.2)
    assert lights.power[0] == pytest.approx((50.0,) * 3)
    assert lights.radius[0] == pytest.approx(0.1)


def test_sun_light(fresh_scene):
    _light("SUN", rotation=(0.0, math.radians(30.0), 0.0), energy=3.0, angle=0.1,
           color=(1.0, 1.0, 0.5))
    lights, _ = _lights(fresh_scene)
    assert lights.kind[0] == LIGHT_SUN
    assert lights.power[0] == pytest.approx((3.0, 3.0, 1.5))  # W/m^2, not watts
    assert lights.sun_half_angle[0] == pytest.approx(0.05)
    s = math.sin(math.radians(30.0))
    assert lights.direction[0] == pytest.approx((-s, 0.0, -math.cos(math.radians(30.0))),
                                                abs=1e-6)


@pytest.mark.parametrize("shape, kind, size_y_used", [
    ("SQUARE", LIGHT_AREA_RECT, False),
    ("RECTANGLE", LIGHT_AREA_RECT, True),
    ("DISK", LIGHT_AREA_DISK, False),
    ("ELLIPSE", LIGHT_AREA_DISK, True),
])
def test_area_light_shapes(fresh_scene, shape, kind, size_y_used):
    _light("AREA", location=(0.0, 0.0, 2.0), rotation=(0.0, 0.0, math.pi / 2),
           scale=(2.0, 3.0, 1.0), energy=80.0, shape=shape, size=1.0, size_y=0.5)
    lights, _ = _lights(fresh_scene)
    assert lights.kind[0] == kind
    assert lights.direction[0] == pytest.approx((0.0, 0.0, -1.0), abs=1e-6)
    half_y = 0.25 if size_y_used else 0.5
    # Local X (rotated 90 degrees about Z) is world +Y; local Y is world -X. Scale included.
    assert lights.axis_u[0] == pytest.approx((0.0, 0.5 * 2.0, 0.0), abs=1e-6)
    assert lights.axis_v[0] == pytest.approx((-half_y * 3.0, 0.0, 0.0), abs=1e-6)
    assert lights.power[0] == pytest.approx((80.0,) * 3)


def test_exposure_and_unnormalized_area(fresh_scene):
    lamp = _light("AREA", energy=10.0, size=2.0)
    lamp.data.exposure = 1.0
    lamp.data.normalize = False  # energy is per unit area: 4 m^2 here
    lights, _ = _lights(fresh_scene)
    assert lights.power[0] == pytest.approx((80.0,) * 3)


def test_hidden_light_is_skipped(fresh_scene):
    _light("POINT", name="Hidden").hide_render = True
    _light("POINT", name="Shown")
    lights, _ = _lights(fresh_scene)
    assert lights.name == ("Shown",)


def test_light_nodes_warn(fresh_scene):
    lamp = _light("POINT", name="Noded")
    lamp.data.use_nodes = True  # the default tree: white Emission of strength 1, no effect
    _, messages = _lights(fresh_scene)
    assert not any("'Noded'" in m for m in messages)
    lamp.data.node_tree.nodes["Emission"].inputs["Strength"].default_value = 2.0
    _, messages = _lights(fresh_scene)
    assert any("'Noded'" in m and "nodes" in m for m in messages)


def test_lights_are_relative_to_the_scene_origin(fresh_scene):
    bpy.ops.mesh.primitive_cube_add(location=(1.0e6, 0.0, 0.0))
    _light("POINT", location=(1.0e6 + 0.125, 0.0, 3.0))
    ex = extract_scene(fresh_scene, bpy.context.evaluated_depsgraph_get())
    assert np.all(np.abs(ex.origin - (1.0e6, 0.0, 0.0)) <= 1.0)  # inside the cube
    want = np.array([1.0e6 + 0.125, 0.0, 3.0]) - ex.origin
    assert ex.scene.lights.position[0] == pytest.approx(want, abs=1e-6)


def test_instanced_light(fresh_scene):
    coll = bpy.data.collections.new("Rig")
    data = bpy.data.lights.new("RigLamp", "POINT")
    coll.objects.link(bpy.data.objects.new("RigLamp", data))
    for x in (-2.0, 2.0):
        empty = bpy.data.objects.new(f"Rig{x}", None)
        empty.instance_type, empty.instance_collection = "COLLECTION", coll
        empty.location = (x, 0.0, 1.0)
        fresh_scene.collection.objects.link(empty)
    lights, _ = _lights(fresh_scene)
    assert sorted(lights.position[:, 0].tolist()) == pytest.approx([-2.0, 2.0])


def _world(scene, color=(0.2, 0.3, 0.4), strength=2.0):
    world = bpy.data.worlds.new("Sky")
    scene.world = world
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (*color, 1.0)
    bg.inputs["Strength"].default_value = strength
    return world


def test_world_background_color(fresh_scene):
    _world(fresh_scene)
    ex = extract_scene(fresh_scene, bpy.context.evaluated_depsgraph_get())
    assert ex.scene.world_color == pytest.approx((0.4, 0.6, 0.8))


def test_world_linked_falls_back(fresh_scene):
    world = _world(fresh_scene)
    world.color = (0.05, 0.05, 0.05)
    sky = world.node_tree.nodes.new("ShaderNodeTexSky")
    world.node_tree.links.new(sky.outputs[0], world.node_tree.nodes["Background"].inputs[0])
    ex = extract_scene(fresh_scene, bpy.context.evaluated_depsgraph_get())
    assert ex.scene.world_color == pytest.approx((0.05,) * 3)
    assert any("World 'Sky'" in m for m in ex.messages)


def test_no_world_is_black(fresh_scene):
    ex = extract_scene(fresh_scene, bpy.context.evaluated_depsgraph_get())
    assert np.all(ex.scene.world_color == 0)
