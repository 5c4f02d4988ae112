"""Write-back into color attributes: domains, active color, ownership, overwrite, clear."""

from __future__ import annotations

import bpy  # noqa: I001
import numpy as np
import pytest

from addon.blender import writeback
from addon.core.errors import PbgiError
from readback import attribute_rgba


@pytest.fixture
def cube(fresh_scene):
    bpy.ops.mesh.primitive_cube_add()
    return bpy.context.object


def _corner_values(mesh):
    return np.random.default_rng(1).random((len(mesh.loops), 3)).astype(np.float32)


def _corner_vertex(mesh):
    cv = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", cv)
    return cv


def _read(attr):
    return attribute_rgba(attr)


def test_corner_domain(cube):
    mesh = cube.data
    rgb = _corner_values(mesh)
    writeback.write_color_attribute(mesh, "PBGI", "CORNER", rgb, _corner_vertex(mesh))
    attr = mesh.color_attributes["PBGI"]
    assert (attr.domain, attr.data_type) == ("CORNER", "FLOAT_COLOR")
    values = _read(attr)
    assert np.allclose(values[:, :3], rgb)
    assert np.all(values[:, 3] == 1.0)
    assert mesh.color_attributes.active_color.name == "PBGI"
    assert writeback.owned_attributes(mesh) == ["PBGI"]


def test_point_domain_is_the_corner_mean(cube):
    mesh = cube.data
    rgb = _corner_values(mesh)
    cv = _corner_vertex(mesh)
    writeback.write_color_attribute(mesh, "Bleed", "POINT", rgb, cv)
    attr = mesh.color_attributes["Bleed"]
    assert attr.domain == "POINT"
    values = _read(attr)[:, :3]
    for v in range(len(mesh.vertices)):
        assert np.allclose(values[v], rgb[cv == v].mean(0), atol=1e-6)


def test_rebake_replaces_own_attribute_and_domain(cube):
    mesh = cube.data
    cv = _corner_vertex(mesh)
    writeback.write_color_attribute(mesh, "PBGI", "CORNER", _corner_values(mesh), cv)
    writeback.check_writable(mesh, "PBGI", overwrite=False)  # ours: fine
    writeback.write_color_attribute(mesh, "PBGI", "POINT", np.zeros((len(cv), 3)), cv)
    attr = mesh.color_attributes["PBGI"]
    assert attr.domain == "POINT" and np.all(_read(attr)[:, :3] == 0)
    assert len([a for a in mesh.attributes if a.name == "PBGI"]) == 1


def test_user_attribute_is_not_overwritten(cube):
    mesh = cube.data
    mesh.color_attributes.new("PBGI", "BYTE_COLOR", "CORNER")
    with pytest.raises(PbgiError, match="'Cube'.*'PBGI'.*Overwrite"):
        writeback.check_writable(mesh, "PBGI", overwrite=False, object_name="Cube")
    writeback.check_writable(mesh, "PBGI", overwrite=True, object_name="Cube")


def test_non_color_attribute_is_never_overwritten(cube):
    mesh = cube.data
    mesh.attributes.new("Weight", "FLOAT", "POINT")
    for overwrite in (False, True):
        with pytest.raises(PbgiError, match="FLOAT attribute 'Weight'"):
            writeback.check_writable(mesh, "Weight", overwrite=overwrite, object_name="Cube")
    for name in ("position", "UVMap"):
        with pytest.raises(PbgiError, match=name):
            writeback.check_writable(mesh, name, overwrite=True, object_name="Cube")


def test_bake_refuses_user_attribute_and_leaves_it(cube):
    mesh = cube.data
    bpy.ops.object.light_add(type="POINT", location=(0.0, 0.0, 4.0))
    user = mesh.color_attributes.new("PBGI", "FLOAT_COLOR", "POINT")
    user.data.foreach_set("color", np.full(len(user.data) * 4, 0.25, np.float32))
    with pytest.raises(RuntimeError, match="pbgi did not make"):
        bpy.ops.pbgi.bake()
    attr = mesh.color_attributes["PBGI"]
    assert attr.domain == "POINT" and np.all(_read(attr) == 0.25)
    assert writeback.owned_attributes(mesh) == []


def test_clear_removes_exactly_pbgi_attributes(cube):
    mesh = cube.data
    bpy.context.scene.pbgi.attribute_name = "Ours"
    mesh.color_attributes.new("Theirs", "FLOAT_COLOR", "CORNER")
    writeback.write_color_attribute(mesh, "Ours", "CORNER", _corner_values(mesh),
                                    _corner_vertex(mesh))
    writeback.write_color_attribute(mesh, "Ours2", "POINT", _corner_values(mesh),
                                    _corner_vertex(mesh))
    before = {a.name for a in mesh.attributes}
    assert bpy.ops.pbgi.clear() == {"FINISHED"}
    after = {a.name for a in mesh.attributes}
    assert before - after == {"Ours", "Ours2"}
    assert "Theirs" in after
    assert writeback.OWNED_PROPERTY not in mesh


def test_saved_and_reopened_bake_keeps_its_values(tmp_path, pbgi_registered):
    """Data safety: the baked attribute is saved with the .blend and reads back bit for bit,
    still marked as pbgi's (so a later bake may replace it and `pbgi.clear` removes it)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_plane_add(size=4.0)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 0.5))
    bpy.ops.object.light_add(type="POINT", location=(1.0, -1.0, 3.0))
    bpy.context.scene.pbgi.surfel_budget = 2000
    assert bpy.ops.pbgi.bake() == {"FINISHED"}

    def values():
        out = {}
        for obj in bpy.context.scene.objects:
            if obj.type == "MESH":
                out[obj.name] = attribute_rgba(obj.data.color_attributes["PBGI"]).ravel()
        return out

    before = values()
    path = str(tmp_path / "baked.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    after = values()
    assert before.keys() == after.keys()
    for name in before:
        np.testing.assert_array_equal(after[name], before[name])
    assert bpy.ops.pbgi.clear() == {"FINISHED"}
    assert all("PBGI" not in o.data.color_attributes
               for o in bpy.context.scene.objects if o.type == "MESH")
