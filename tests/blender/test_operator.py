"""`bpy.ops.pbgi.bake()` end to end on small scenes with the real engine, and its failures."""

from __future__ import annotations

import bpy  # noqa: I001
import numpy as np
import pytest

import ui_stand_ins
from addon.blender import devices, preferences, writeback
from addon.blender.bake_scene import bake_scene
from addon.core import bake as core_bake
from addon.core import selftest
from addon.core.errors import BakeCancelled, DeviceError, PbgiError
from readback import attribute_rgba
from scenes import diffuse_material


@pytest.fixture
def red_box_scene(fresh_scene):
    """A white floor (8x8 quads), a red cube standing on it, a point light above."""
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=8, y_subdivisions=8, size=4.0)
    floor = bpy.context.object
    floor.name = "Floor"
    floor.data.materials.append(diffuse_material("White", (0.8, 0.8, 0.8)))
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 0.5))
    cube = bpy.context.object
    cube.name = "RedCube"
    cube.data.materials.append(diffuse_material("Red", (0.9, 0.05, 0.05)))
    bpy.ops.object.light_add(type="POINT", location=(1.5, -1.0, 3.0))
    bpy.context.object.data.energy = 500.0
    return fresh_scene


def _values(obj, name="PBGI"):
    return attribute_rgba(obj.data.color_attributes[name])


def _attribute_names():
    return {o.name: sorted(a.name for a in o.data.attributes)
            for o in bpy.data.objects if o.type == "MESH"}


def test_bake_end_to_end(red_box_scene, capsys):
    red_box_scene.pbgi.use_pass_direct = False  # indirect alone shows the bleeding
    red_box_scene.pbgi.use_pass_color = False
    assert bpy.ops.pbgi.bake() == {"FINISHED"}
    floor, cube = bpy.data.objects["Floor"], bpy.data.objects["RedCube"]
    for obj in (floor, cube):
        values = _values(obj)
        assert values.shape == (len(obj.data.loops), 4)
        assert np.all(np.isfinite(values)) and np.all(values >= 0)
        assert np.all(values[:, 3] == 1.0)
        assert obj.data.color_attributes.active_color.name == "PBGI"
        assert values[:, :3].max() > 0
    # Color bleeding: the floor right around the red cube is lit by red light.
    cv = np.empty(len(floor.data.loops), np.int32)
    floor.data.loops.foreach_get("vertex_index", cv)
    co = np.array([v.co[:] for v in floor.data.vertices])[cv]
    near = np.linalg.norm(co[:, :2], axis=1) < 1.2
    rgb = _values(floor)[near, :3].mean(0)
    assert rgb[0] > 1.5 * rgb[1]
    assert "pbgi:" in capsys.readouterr().out  # progress lines in background mode


def test_point_domain(red_box_scene):
    red_box_scene.pbgi.attribute_domain = "POINT"
    assert bpy.ops.pbgi.bake() == {"FINISHED"}
    floor = bpy.data.objects["Floor"]
    assert _values(floor).shape == (len(floor.data.vertices), 4)
    assert floor.data.color_attributes["PBGI"].domain == "POINT"


def test_failure_leaves_every_mesh_unchanged(red_box_scene):
    cube = bpy.data.objects["RedCube"]
    cube.data.color_attributes.new("PBGI", "FLOAT_COLOR", "CORNER")  # the user's
    before = _attribute_names()
    with pytest.raises(RuntimeError, match="RedCube"):
        bpy.ops.pbgi.bake()
    assert _attribute_names() == before  # the floor did not get its attribute either


def test_engine_error_leaves_scene_unchanged(red_box_scene, monkeypatch):
    def broken(*args, **kwargs):
        raise DeviceError("simulated device failure")

    monkeypatch.setattr(core_bake, "bake", broken)
    before = _attribute_names()
    with pytest.raises(RuntimeError, match="simulated device failure"):
        bpy.ops.pbgi.bake()
    assert _attribute_names() == before


def test_cancel_leaves_scene_unchanged(red_box_scene):
    before = _attribute_names()
    with pytest.raises(BakeCancelled):
        bake_scene(red_box_scene, bpy.context.evaluated_depsgraph_get(), cancel=lambda: True)
    assert _attribute_names() == before


@pytest.mark.parametrize("settings, message", [
    ({"target": "IMAGE_TEXTURES", "uv_layer": "Nope"}, "UV map named 'Nope'"),
    ({"use_pass_direct": False, "use_pass_indirect": False, "use_pass_color": False},
     "enable at least one pass"),
    ({"attribute_name": ""}, "(?i)attribute name is empty"),
])
def test_bad_settings_are_errors(red_box_scene, settings, message):
    for key, value in settings.items():
        setattr(red_box_scene.pbgi, key, value)
    before = _attribute_names()
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.pbgi.bake()
    assert _attribute_names() == before


def test_nothing_to_bake(fresh_scene):
    with pytest.raises(RuntimeError, match="Nothing to bake"):
        bpy.ops.pbgi.bake()


def test_selected_only_still_bounces_light_off_the_rest(red_box_scene):
    floor, cube = bpy.data.objects["Floor"], bpy.data.objects["RedCube"]
    assert bpy.ops.pbgi.bake() == {"FINISHED"}
    all_floor = _values(floor).copy()
    bpy.ops.pbgi.clear()
    red_box_scene.pbgi.selected_only = True
    cube.select_set(False)
    floor.select_set(True)
    assert bpy.ops.pbgi.bake() == {"FINISHED"}
    assert "PBGI" not in cube.data.color_attributes
    assert np.allclose(_values(floor), all_floor, rtol=1e-4, atol=1e-6)
    # Control: without the cube in the scene, the floor's light is different.
    cube.hide_render = True
    assert bpy.ops.pbgi.bake() == {"FINISHED"}
    assert not np.allclose(_values(floor), all_floor, rtol=1e-2, atol=1e-4)


def test_override_does_not_change_scene_settings(red_box_scene):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    report = bake_scene(red_box_scene, depsgraph, {"bounces": 2, "attribute_name": "Two"})
    assert sorted(report.baked) == ["Floor", "RedCube"]
    assert red_box_scene.pbgi.bounces == 1 and red_box_scene.pbgi.attribute_name == "PBGI"
    assert "Two" in bpy.data.objects["Floor"].data.color_attributes
    with pytest.raises(PbgiError, match="Unknown pbgi setting 'bounce'"):
        bake_scene(red_box_scene, depsgraph, {"bounce": 2})


def test_shared_mesh_gets_one_result(red_box_scene):
    cube = bpy.data.objects["RedCube"]
    twin = bpy.data.objects.new("RedCubeTwin", cube.data)
    twin.location = (1.5, 1.5, 0.5)
    red_box_scene.collection.objects.link(twin)
    report = bake_scene(red_box_scene, bpy.context.evaluated_depsgraph_get())
    assert "RedCubeTwin" not in report.baked and "RedCube" in report.baked
    assert any("shared by objects 'RedCube', 'RedCubeTwin'" in m for m in report.messages)


def test_topology_changing_modifier_bakes_original_mesh(red_box_scene):
    cube = bpy.data.objects["RedCube"]
    cube.modifiers.new("Subsurf", "SUBSURF").levels = 2
    report = bake_scene(red_box_scene, bpy.context.evaluated_depsgraph_get())
    assert "RedCube" in report.baked
    assert any("'RedCube'" in m and "topology" in m for m in report.messages)
    values = _values(cube)
    assert values.shape == (24, 4) and np.all(np.isfinite(values))


def test_owned_attribute_marked(red_box_scene):
    assert bpy.ops.pbgi.bake() == {"FINISHED"}
    assert writeback.owned_attributes(bpy.data.objects["Floor"].data) == ["PBGI"]


NO_OPENCL_SCRIPT = """
import sys
sys.modules["pyopencl"] = None  # pyopencl missing altogether
import bpy
import addon
addon.register()
from addon.blender import devices
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.mesh.primitive_cube_add()
print("PROBLEM", devices.opencl_problem())
print("ITEMS", [i[0] for i in devices._DEVICE_ITEMS])
try:
    bpy.ops.pbgi.bake()
except RuntimeError as exc:
    print("BAKE", exc)
addon.unregister()
print("UNREGISTERED", hasattr(bpy.types.Scene, "pbgi"))
"""


def test_registers_without_pyopencl():
    import subprocess
    import sys
    from pathlib import Path

    proc = subprocess.run([sys.executable, "-c", NO_OPENCL_SCRIPT, "no-pyopencl"],
                          cwd=Path(__file__).resolve().parents[2], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = {line.split(" ", 1)[0]: line for line in proc.stdout.splitlines()}
    assert "No OpenCL device found" in lines["PROBLEM"]
    assert lines["ITEMS"] == "ITEMS ['AUTO']"
    assert "No OpenCL device found" in lines["BAKE"]
    assert lines["UNREGISTERED"] == "UNREGISTERED False"


def test_no_opencl_platform_is_reported(red_box_scene, monkeypatch):
    from addon.core import cl_runtime

    monkeypatch.setattr(cl_runtime, "_all_devices", lambda: [])
    try:
        devices.refresh_devices()
        assert "No OpenCL device found" in devices.opencl_problem()
        before = _attribute_names()
        with pytest.raises(RuntimeError, match="No OpenCL device found"):
            bpy.ops.pbgi.bake()
        assert _attribute_names() == before
    finally:
        monkeypatch.undo()
        devices.refresh_devices()
    assert devices.opencl_problem() is None


INTERFACE_DEFAULTS = {
    "target": "VERTEX_COLORS", "bake_type": "DIFFUSE", "use_pass_direct": True,
    "use_pass_indirect": True, "use_pass_color": True, "bounces": 1, "attribute_name": "PBGI",
    "attribute_domain": "CORNER", "image_size": 1024, "margin": 16, "uv_layer": "",
    "image_depth": "16", "create_lightmap_uvs": False, "adaptive_texels": True,
    "selected_only": False, "max_solid_angle": pytest.approx(0.03), "device": "AUTO",
    "surfel_budget": 100_000, "surfel_size": 0.0, "raster_resolution": 8, "overwrite": False,
}


def test_settings_names_defaults_and_descriptions(pbgi_registered):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    settings = bpy.context.scene.pbgi
    for name, default in INTERFACE_DEFAULTS.items():
        assert getattr(settings, name) == default, name
    for prop in settings.bl_rna.properties:
        if prop.identifier not in ("rna_type", "name"):
            assert prop.description.strip(), f"{prop.identifier} has no description"
    from addon.blender import properties

    items = [item[0] for item in properties._device_items(settings, bpy.context)]
    assert items[0] == "AUTO" and len(items) >= 2  # PoCL at least, on this machine
    settings.device = items[1]
    assert preferences.device_argument(settings.device) == items[1]
    baked = settings.to_bake_settings()
    assert (baked.use_indirect, baked.bounces, baked.surfel_budget) == (True, 1, 100_000)
    settings.raster_resolution = 9
    assert settings.raster_resolution == 10  # kept even


@pytest.mark.parametrize("target", ["VERTEX_COLORS", "IMAGE_TEXTURES"])
@pytest.mark.parametrize("indirect", [True, False])
@pytest.mark.parametrize("reorder", [True, False])
@pytest.mark.parametrize("running", [False, True])
@pytest.mark.parametrize("preview", [False, True])
@pytest.mark.parametrize("with_mesh", [False, True])
def test_panel_draws(pbgi_registered, target, indirect, reorder, running, preview, with_mesh):
    """Every panel and sub-panel draws for every combination of the settings that change what
    they show, with and without a bake running, a last report, a mesh to bake (else the
    pre-flight message shows), the preview on, and self-test results."""
    from addon.blender import panel, state
    from addon.blender.bake_scene import BakeReport

    bpy.ops.wm.read_factory_settings(use_empty=True)
    if with_mesh:
        bpy.ops.mesh.primitive_cube_add()
    settings = bpy.context.scene.pbgi
    settings.target = target
    settings.use_pass_indirect = indirect
    settings.use_pass_direct = not indirect
    settings.use_reorder = reorder
    settings.show_preview = preview
    fake_thread = type("Running", (), {"fraction": 0.4, "status_text": lambda self: "x"})()
    state.set_running(fake_thread if running else None)
    state.set_last_report(BakeReport(baked=["Floor"], messages=["a note"], seconds=1.0, stats={
        "device": "dev", "surfels": 10, "receivers": 5, "nodes": 7, "seconds": {"tree": 0.1},
        "failed_devices": ["gpu: gone"]}) if running else None)
    state.set_self_test([selftest.SelfTestResult("dev A", True, 0.25, 2.0)] if reorder
                        else [])
    log, labels = [], []
    try:
        for cls in panel.classes:
            assert cls.poll(bpy.context)
            ui_stand_ins.draw(cls, bpy.context, log, labels)
    finally:
        state.set_running(None)
        state.set_last_report(None)
        state.set_self_test([])
        settings.show_preview = False
    assert "pbgi.bake" in log and "pbgi.clear" in log
    assert "pbgi.self_test" in log and "pbgi.refresh_devices" in log
    assert log.count("pbgi.quality_preset") == 2  # the Default and High buttons
    assert "attribute_name" in log and "image_size" in log  # both shown, one greyed out
    assert ("progress" in log) == running
    drawn = set(log)
    from addon.blender.properties import SETTING_NAMES

    assert set(SETTING_NAMES) | {"show_preview"} <= drawn, set(SETTING_NAMES) - drawn
    text = "\n".join(labels)
    blocked = not with_mesh and not running
    assert ("Nothing to bake" in text) == blocked
    if with_mesh and target == "IMAGE_TEXTURES" and not running:
        assert "UV map" not in text  # the primitive cube has one
    assert ("Bake first" in text) == preview  # nothing baked in this scene
    from addon.blender.devices import _DEVICE_ITEMS

    assert f"Automatic tries {_DEVICE_ITEMS[1][1]} first" in text  # no preferences here
    assert ("dev A: 250 ms" in text) == reorder
    if running:
        for expected in ("Last bake: 1 object(s)", "Device: dev", "Last used: dev",
                         "10 surfels, 5 receivers, 7 tree nodes", "tree: 0.10 s",
                         "Failed, retried on the next: gpu: gone", "a note"):
            assert expected in text, expected


def test_panel_wraps_long_messages():
    from addon.blender import panel

    log, labels = [], []
    panel.wrapped_label(ui_stand_ins.RecordingLayout(log, labels), "word " * 40, icon="ERROR")
    assert len(labels) > 2 and all(len(t) <= panel.WRAP for t in labels)
    assert " ".join(labels).split() == ["word"] * 40


def test_nan_vertices_are_not_baked(red_box_scene):
    cube = bpy.data.objects["RedCube"]
    cube.data.vertices[0].co = (float("nan"), 0.0, 0.0)
    report = bake_scene(red_box_scene, bpy.context.evaluated_depsgraph_get())
    assert report.baked == ["Floor"]
    assert any("'RedCube'" in m and "NaN" in m for m in report.messages)
    assert "PBGI" not in cube.data.color_attributes


def test_render_menu_lists_the_operators(pbgi_registered):
    """The Render menu holds Bake and Clear, which also puts them in F3 search."""
    from addon.blender import _render_menu

    log = []
    stand_in = type("MenuStandIn", (), {"layout": ui_stand_ins.RecordingLayout(log)})()
    _render_menu(stand_in, bpy.context)
    assert log == ["pbgi.bake", "pbgi.clear"]
    assert _render_menu in bpy.types.TOPBAR_MT_render._dyn_ui_initialize()


def test_property_defaults_and_ranges_come_from_the_settings_dataclasses(pbgi_registered):
    """Issue 13: defaults and ranges had several homes (max_solid_angle 0.03 in four places);
    now every scene.pbgi property that mirrors a BakeSettings or OutputSettings field has its
    default, and numeric ones their min and max, from core/settings.py."""
    from addon.core.settings import LIMITS, BakeSettings, OutputSettings

    rna = bpy.types.Scene.bl_rna.properties["pbgi"].fixed_type.properties
    names = {"use_pass_direct": "use_direct", "use_pass_indirect": "use_indirect",
             "use_pass_color": "use_color"}
    checked = 0
    for defaults in (BakeSettings(), OutputSettings()):
        for field_name in defaults.__dataclass_fields__:
            prop_name = next((p for p, f in names.items() if f == field_name), field_name)
            if prop_name not in rna or prop_name == "device":  # device: items found at run time
                continue
            prop, want = rna[prop_name], getattr(defaults, field_name)
            got = prop.default
            if prop.type == "ENUM":
                got, want = got.upper(), str(want).upper()
            if prop.type == "FLOAT":
                assert got == pytest.approx(want, rel=1e-6), prop_name
            else:
                assert got == want, prop_name
            if field_name in LIMITS:
                lo, hi = LIMITS[field_name]
                assert (prop.hard_min, prop.hard_max) == pytest.approx((lo, hi), rel=1e-6), \
                    prop_name
            checked += 1
    assert checked >= 15
