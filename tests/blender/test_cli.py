"""The headless batch command: several files, one broken, exit status, --save and --preview."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import bpy  # noqa: I001
import numpy as np
import pytest

from addon import blender as addon_blender
from addon import cli
from addon.blender import writeback
from readback import attribute_rgba, image_rgba

REPO = Path(__file__).resolve().parents[2]


def _save_scene(path: Path, *, user_attribute: bool = False) -> None:
    """A floor, a cube and a light, fast settings, saved to `path`."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.pbgi.surfel_budget, scene.pbgi.light_samples, scene.pbgi.world_samples = 2000, 4, 4
    bpy.ops.mesh.primitive_plane_add(size=4.0)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 0.5))
    if user_attribute:  # the bake must refuse to overwrite it, so this file fails
        bpy.context.object.data.color_attributes.new("PBGI", "BYTE_COLOR", "CORNER")
    bpy.ops.object.light_add(type="POINT", location=(1.0, 1.0, 3.0))
    bpy.context.object.data.energy = 200.0
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)


@pytest.fixture(scope="module")
def batch(tmp_path_factory, pbgi_registered):
    """Run the CLI once, as users do, on a good, a garbage and a refusing file."""
    folder = tmp_path_factory.mktemp("cli")
    good, conflict = folder / "good.blend", folder / "conflict.blend"
    _save_scene(good)
    _save_scene(conflict, user_attribute=True)
    garbage = folder / "garbage.blend"
    garbage.write_bytes(b"this is not a blend file")
    out = folder / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "addon.cli", str(good), str(garbage), str(conflict),
         "--bounces", "2", "--save", "--preview", "--output-dir", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=300)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return proc, folder, out


def test_failing_files_give_nonzero_exit_and_a_summary(batch):
    proc, _, _ = batch
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "garbage.blend" in proc.stderr and "could not open" in proc.stderr
    assert "conflict.blend" in proc.stderr and "pbgi did not make" in proc.stderr
    summary = proc.stdout[proc.stdout.index("pbgi summary"):]
    assert "1 baked, 2 failed" in summary
    assert "good.blend" in summary and "FAILED" in summary


def test_good_file_is_baked_and_saved(batch):
    _, folder, out = batch
    assert sorted(p.name for p in out.iterdir()) == ["good_baked.blend", "good_preview.png"]
    bpy.ops.wm.open_mainfile(filepath=str(out / "good_baked.blend"))
    for name in ("Plane", "Cube"):
        mesh = bpy.data.objects[name].data
        values = attribute_rgba(mesh.color_attributes["PBGI"])
        assert np.all(np.isfinite(values)) and values[:, :3].max() > 0
        assert writeback.owned_attributes(mesh) == ["PBGI"]  # the mark survives a save
    assert bpy.context.scene.pbgi.bounces == 1  # --bounces applied to the bake, not saved
    # The inputs themselves were not touched.
    bpy.ops.wm.open_mainfile(filepath=str(folder / "good.blend"))
    assert "PBGI" not in bpy.data.objects["Plane"].data.color_attributes
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_preview_shows_the_bake(batch):
    _, _, out = batch
    image = bpy.data.images.load(str(out / "good_preview.png"))
    try:
        w, h = image.size
        pixels = np.array(image.pixels[:], np.float32).reshape(h, w, 4)
    finally:
        bpy.data.images.remove(image)
    covered = pixels[..., 3] > 0.5
    assert covered.mean() > 0.05  # the objects fill part of the frame
    assert pixels[covered, :3].max() > 0.2  # auto-exposed: the bake is visible


def test_a_failed_preview_keeps_the_previous_one(batch, monkeypatch, tmp_path):
    """The preview renders under a temporary name and is renamed into place: when that
    fails, the previous PNG is still there and no temporary file is left."""
    import os

    from addon.blender import preview_render as batch_module

    _, _, out = batch
    bpy.ops.wm.open_mainfile(filepath=str(out / "good_baked.blend"))
    target = tmp_path / "kept_preview.png"
    target.write_bytes(b"the previous preview")

    def no_room(src, dst):
        raise OSError(28, "No space left on device (simulated)")

    monkeypatch.setattr(os, "replace", no_room)
    with pytest.raises(OSError):
        batch_module.render_preview(bpy.context.scene, ["Plane", "Cube"], "PBGI", target,
                                    width=64)
    monkeypatch.undo()
    assert target.read_bytes() == b"the previous preview"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept_preview.png"]
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_arguments(fresh_scene, tmp_path):
    assert cli.main(["--no-such-option", "x.blend"]) == 2
    assert cli.main(["x.blend", "--bounces", "9"]) == 2
    assert cli.main(["x.blend", "--image-size", "4"]) == 2
    assert cli.main([str(tmp_path / "missing.blend")]) == 1
    assert addon_blender._cli_command(["--help"]) == 0  # what `blender -c pbgi_bake` calls


def test_default_outputs_go_next_to_the_input(fresh_scene, tmp_path):
    path = tmp_path / "scene.blend"
    _save_scene(path)
    before = path.read_bytes()
    assert cli.main([str(path), "--save"]) == 0
    assert (tmp_path / "scene_baked.blend").is_file()
    assert path.read_bytes() == before  # the input is never overwritten


def test_image_target_writes_exr_files_beside_the_outputs(fresh_scene, tmp_path):
    """`--target IMAGE_TEXTURES --output-dir DIR --save`: the images go to DIR/pbgi/ and the
    saved copy reads them back; objects without a UV map are named and left out."""
    path = tmp_path / "scene.blend"
    _save_scene(path)  # primitives come with UV maps
    out = tmp_path / "out"
    code = cli.main([str(path), "--target", "IMAGE_TEXTURES", "--image-size", "64", "--save",
                     "--output-dir", str(out)])
    assert code == 0
    exr = sorted(p.name for p in (out / "pbgi" / "scene").iterdir())
    assert exr == ["Cube_PBGI.exr", "Plane_PBGI.exr"]
    assert not (tmp_path / "pbgi").exists()  # nothing written beside the input
    bpy.ops.wm.open_mainfile(filepath=str(out / "scene_baked.blend"))
    image = bpy.data.images["Plane_PBGI"]
    pixels = image_rgba(image)  # reading the pixels loads the .exr
    assert image.has_data and pixels[..., :3].max() > 0
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_bad_values_say_what_is_expected(capsys):
    assert cli.main(["x.blend", "--bounces", "x"]) == 2
    err = capsys.readouterr().err
    assert "expected an integer 1..8" in err and "_bounces" not in err
    assert cli.main(["x.blend", "--passes", "direct,glossy"]) == 2
    assert "direct,indirect,color" in capsys.readouterr().err


def test_passes_and_bake_type_override_the_scene(fresh_scene, tmp_path):
    """--passes picks exactly those passes; --bake-type AO bakes grey occlusion in 0..1; the
    saved scene's own settings are not changed."""
    path = tmp_path / "scene.blend"
    _save_scene(path)
    out = tmp_path / "out"
    values = {}
    for label, args in (("all", []), ("indirect", ["--passes", "indirect"]),
                        ("color", ["--passes", "color"]), ("ao", ["--bake-type", "ao"])):
        assert cli.main([str(path), "--save", "--output-dir", str(out / label), *args]) == 0
        bpy.ops.wm.open_mainfile(filepath=str(out / label / "scene_baked.blend"))
        values[label] = attribute_rgba(
            bpy.data.objects["Plane"].data.color_attributes["PBGI"])[:, :3]
        values[label + " cube"] = attribute_rgba(
            bpy.data.objects["Cube"].data.color_attributes["PBGI"])[:, :3]
        assert bpy.context.scene.pbgi.use_pass_direct  # the file's settings stay the defaults
        assert bpy.context.scene.pbgi.bake_type == "DIFFUSE"
    np.testing.assert_allclose(values["color"], 0.8, atol=1e-3)  # the default material's albedo
    assert values["all"].mean() > 3 * values["indirect"].mean() > 0
    ao = np.concatenate([values["ao"], values["ao cube"]])
    assert np.all(ao[:, 0] == ao[:, 1]) and ao.min() >= 0 and ao.max() <= 1
    assert values["ao"].min() > 0.95  # the plane's corners, 2 m from the cube
    assert values["ao cube"].mean() < 0.8  # the cube's sides see the plane below
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_inputs_that_would_write_one_output_are_refused_before_baking(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for folder in ("a", "b"):
        _save_scene(tmp_path / folder / "scene.blend")
    out = tmp_path / "out"
    code = cli.main([str(tmp_path / "a" / "scene.blend"), str(tmp_path / "b" / "scene.blend"),
                     "--save", "--output-dir", str(out)])
    assert code == 2
    assert "would both write" in capsys.readouterr().err
    assert not out.exists()  # nothing baked, nothing written
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_a_batch_stopped_midway_exits_with_the_summary_and_a_clean_disk(tmp_path):
    """SIGTERM while the second of three files bakes: exit 130, the summary so far, no
    traceback, the first file's output saved and readable, nothing half-written."""
    import signal
    import time

    first, slow, third = (tmp_path / f"{n}.blend" for n in ("first", "slow", "third"))
    _save_scene(first)
    _save_scene(slow)
    _save_scene(third)
    bpy.ops.wm.open_mainfile(filepath=str(slow))
    bpy.context.scene.pbgi.surfel_budget = 3_000_000  # several seconds of work on 2 cores
    bpy.ops.wm.save_mainfile()
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "addon.cli", str(first), str(slow), str(third), "--save",
         "--output-dir", str(out)], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    lines = []
    deadline = time.monotonic() + 120
    for line in proc.stdout:  # wait until the second file has started baking
        lines.append(line)
        if "slow.blend" in line and line.startswith("pbgi: ") and "saved" not in line:
            break
        assert time.monotonic() < deadline, "".join(lines)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    stdout = "".join(lines) + stdout
    assert proc.returncode == 130, stdout + stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    assert "pbgi summary" in stdout and "not baked: interrupted" in stdout
    assert sorted(p.name for p in out.iterdir()) == ["first_baked.blend"]
    bpy.ops.wm.open_mainfile(filepath=str(out / "first_baked.blend"))
    assert "PBGI" in bpy.data.objects["Plane"].data.color_attributes
    bpy.ops.wm.read_factory_settings(use_empty=True)
