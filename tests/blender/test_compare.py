"""The compare command (`python -m addon.cli compare`): pbgi against Cycles' own bake on the
user's scene, a per-object table, a false-color error attribute and a PNG of it."""

from __future__ import annotations

import bpy  # noqa: I001
import numpy as np

import scenes
from addon import cli
from addon.blender import compare
from readback import attribute_rgba


def _point_light_plane(path):
    scenes.light_scene("light_point")
    pbgi = bpy.context.scene.pbgi
    pbgi.use_pass_direct, pbgi.use_pass_indirect = True, False
    pbgi.surfel_budget = 2000
    bpy.ops.wm.save_as_mainfile(filepath=str(path))


def test_compare_scene_agrees_on_a_point_light(tmp_path, pbgi_registered):
    """Direct light of a hard point light on a plane: Cycles is exact at any sample count
    (one light sample, no occluder), so pbgi and Cycles agree within 1%; the three
    attributes exist, and the scene's render engine and active color attribute are back."""
    _point_light_plane(tmp_path / "plane.blend")
    scene = bpy.context.scene
    plane = scene.objects["Plane"]
    engine = scene.render.engine
    result, pbgi_s, cycles_s, names = compare.compare_scene(scene, samples=4)
    assert names == ["Plane"] and pbgi_s > 0 and cycles_s > 0
    assert result.rel_rmse < 0.01, result.table()
    assert abs(result.by_name("Plane").ratio - 1) < 0.01
    colors = plane.data.color_attributes
    for name in (compare.PBGI_ATTRIBUTE, compare.CYCLES_ATTRIBUTE, compare.ERROR_ATTRIBUTE):
        assert colors.get(name) is not None, name
    err = attribute_rgba(colors[compare.ERROR_ATTRIBUTE])[:, :3]
    assert np.all(err >= 0.9)  # within 1%: nearly white everywhere
    assert scene.render.engine == engine
    assert colors.active_color_name != compare.CYCLES_ATTRIBUTE


def test_compare_command_prints_table_and_writes_png(tmp_path, capsys, pbgi_registered):
    path = tmp_path / "plane.blend"
    _point_light_plane(path)
    out = tmp_path / "out"
    status = cli.main(["compare", str(path), "--samples", "4", "--output-dir", str(out),
                       "--save"])
    assert status == 0
    text = capsys.readouterr().out
    assert "Plane" in text and "rel RMSE" in text and "(all)" in text
    assert (out / "plane_compare_error.png").is_file()
    assert (out / "plane_compare.blend").is_file()


def test_compare_command_bad_arguments(tmp_path, capsys, pbgi_registered):
    assert cli.main(["compare", str(tmp_path / "missing.blend")]) == 1
    assert "file not found" in capsys.readouterr().err
    assert cli.main(["compare", str(tmp_path / "x.blend"), "--samples", "0"]) == 2
