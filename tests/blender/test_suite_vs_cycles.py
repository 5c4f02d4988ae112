"""The accuracy suite against its committed Cycles references, end to end through
`bpy.ops.pbgi.bake()` at default settings (the reference's passes and bounces), plus the
closed cases that need no reference: a lamp sealed in a box, a stray far object.

Each reference has a guard (`GUARD`): the error measured when it was last improved plus a
margin, so a change that makes a scene worse fails here; the issue's goal (5% relative RMSE)
is printed beside it. Print the table with

    .venv/bin/python -m pytest tests/blender/test_suite_vs_cycles.py -q -s
"""

from __future__ import annotations

import math

import bpy  # noqa: I001
import numpy as np
import pytest

import scenes
import suite
import suite_eval
from addon.blender.compare import corner_positions

refdata = suite_eval.refdata  # tests/reference, put on sys.path by suite_eval

GOAL = 0.05  # relative RMSE every suite scene should reach at default settings (issue 10)
# Guards: measured relative RMSE (corner domain) at the commit that set them, plus a margin.
GUARD = {
    "hard_indirect_b1": 0.030,      # 2.27% (3.26% before hovering vertices got feet;
                                    # 3.35% before separated clusters were opened
                                    # and the front plane hid from 0.05 of a pixel; 3.47%
                                    # before black was hidden by facing pieces drawn after it;
                                    # 3.54% before flat clusters' solid angle correction;
                                    # 3.59% with buried surfels; 4.06% before vertices
                                    # standing on a surface saw
                                    # its light at their foot; 4.07% before
                                    # OPEN_BEHIND and FRONT_FILLS; 3.98% with
                                    # PLANE_JOINS, off for its GPU cost: docs/design.md
                                    # section 4; 5.24% before a floor
                                    # piece reaching out beside a box was tested near its
                                    # corners; 5.71% before a facing surface hid back faces)
    "hard_direct": 0.025,           # 2.04% (1.91% before smooth edges got the mean
                                    # of the vertex's light and the inset's)
    "hard_combined_b8": 0.042,      # 3.64% (3.61% before the smooth edges' mean;
                                    # 3.64% before hovering vertices got feet;
                                    # 3.58% before separated clusters were opened;
                                    # 3.80% before black hidden; 3.99% before the solid
                                    # angle correction;
                                    # 3.79% with buried surfels; 3.90% before the feet;
                                    # 3.92% with square
                                    # splats; 3.86% before
                                    # OPEN_BEHIND and FRONT_FILLS;
                                    # 3.82% with the later bounces gathered per leaf;
                                    # 4.33%; 5.15%)
    "interior_direct": 0.004,       # 0.17% (0.37% with the direct light traced 0.05 radii
                                    # from the vertex; 0.75% with the direct light traced at the
                                    # gather's inset; 0.90% before receivers split at
                                    # contact; 0.97%
                                    # with the panel's light gathered, not traced)
    "interior_indirect_b1": 0.034,  # 2.81% (3.11% before coincident faces' ties went
                                    # to the back; 3.20% before separated clusters were opened;
                                    # 3.26% before black hidden; 3.28% before the solid
                                    # angle correction;
                                    # 3.35% with buried surfels; 3.43% before the feet;
                                    # 4.09% before receivers
                                    # split at contact;
                                    # 4.24% with square splats; 4.42% before
                                    # OPEN_BEHIND and FRONT_FILLS;
                                    # 4.47% with the panel's light gathered; 5.40%
                                    # before the wall behind the light panel was silenced;
                                    # 6.03%; 6.62%; 9.23% before slivers)
    "interior_indirect_b8": 0.048,  # 4.12% (4.84% before coincident faces' ties went
                                    # to the back; 5.32% before separated clusters were opened
                                    # and the front plane hid from 0.05 of a pixel;
                                    # 5.57% before black hidden; 6.48% before the solid
                                    # angle correction;
                                    # 7.66% with buried surfels in the tree;
                                    # 7.89% before the feet; 8.14% before receivers
                                    # split at contact;
                                    # 8.56% with square splats; 9.30% before
                                    # OPEN_BEHIND and FRONT_FILLS;
                                    # 9.25% with the later bounces gathered per leaf;
                                    # 10.29%; 12.05%; 12.70%; 15.91%)
    "interior_combined_b8": 0.024,  # 1.91% (2.28% before coincident faces' ties went
                                    # to the back; 2.51% before separated clusters were opened;
                                    # 2.62% before black hidden; 3.08% before the solid
                                    # angle correction;
                                    # 3.65% with buried surfels; 3.79% before the feet;
                                    # 3.85% before receivers
                                    # split at contact;
                                    # 4.05% with square splats; 4.42% before
                                    # OPEN_BEHIND and FRONT_FILLS;
                                    # 4.39%; 4.94%; 5.70%; 6.00%; 6.81%)
    "enclosed_indirect_b8": 0.038,  # 3.20% (4.38% before separated clusters were opened
                                    # and the front plane hid from 0.05 of a pixel; 3.74%
                                    # before black hidden), 1.03x of Cycles
                                    # everywhere: each gather's 1% loss
                                    # offset a gain in this room (a thin slab's double
                                    # coverage?); the furnace reads -0.2% (1.91% before
                                    # the solid angle correction; 2.17% with the shelf's foot lit
                                    # by the wall under it;
                                    # 1.92% with buried surfels; 2.03% with one surfel's later
                                    # bounces under each
                                    # foot; 2.48% before the feet; 2.49%; 3.02%; 3.45%;
                                    # 4.07%; 3.71%: pixels over-counted through merged
                                    # layers, now hidden, had offset a thin slab's double
                                    # coverage; docs/design.md section 9)
    "outdoor_direct": 0.018,        # 1.29% (1.93% before each open corner at a contact got
                                    # its own receiver; 14.78% before a face resting on the
                                    # one-sided ground stopped seeing the sky under it)
    "outdoor_indirect_b1": 0.050,   # 4.34% (4.47% before coincident faces' ties went
                                    # to the back; 4.29% before hovering vertices got feet;
                                    # 4.66% before separated clusters were opened;
                                    # 4.27% before black hidden; 4.30% before the solid
                                    # angle correction;
                                    # 4.36% with buried surfels; 5.17% before the ground at
                                    # the walls' feet saw
                                    # the walls' light there, 0.85-0.88x of Cycles; 5.65%
                                    # with one receiver for a contact's open corners)
    "outdoor_combined_b8": 0.027,   # 2.34% (2.67% before separated clusters were opened;
                                    # 2.37% before black hidden; 2.33% before the solid
                                    # angle correction;
                                    # 2.56% with the feet's surfels from either side;
                                    # 2.55%, 2.48% with the direct light at the gather's
                                    # inset; 2.33% before the feet; 2.49%; 14.66% before the
                                    # resting faces' fix)
    "clutter_direct": 0.065,        # 5.55% (9.36% with smooth edges traced at the
                                    # inset alone, 5.76% at the vertex alone;
                                    # 9.85% traced 0.05 radii from the vertex;
                                    # 10.86% with smooth edges traced inside the
                                    # boxes overlapping them; 11.52% with the direct light
                                    # traced at the gather's inset; 13.75% at 44d0a4b): the
                                    # smooth-shaded small
                                    # boxes' edge corners (Cycles lights a side corner at a
                                    # lit top edge or not as its float rounding goes)
    "clutter_indirect_b1": 0.086,   # 7.85% (8.50% before a buried inset moved back to
                                    # its open vertex; 8.77% before coincident faces' ties
                                    # went to the back; 8.59% before hovering vertices got feet;
                                    # 9.32% before separated clusters were opened;
                                    # 9.27% before black hidden; 9.20% before the solid
                                    # angle correction;
                                    # 9.10% with buried surfels; 21.21% before the boxes'
                                    # bottom corners saw the
                                    # floor's light at their foot); walls 1.25-1.33x, the
                                    # front layer adds the floor and the boxes seen past
                                    # each other at grazing angles
    "lounge_indirect_b1": 0.025,    # 1.65% (first measured 2026-12-24: a scene built
                                    # after the engine's rules, to check they generalize)
    "lounge_combined_b4": 0.020,    # 1.35% (the same day)
}
DARK_ROOM_GUARD = 0.01  # 0.55% measured (1.00% before OPEN_BEHIND and FRONT_FILLS; 0.99%;
#                          1.02% with PLANE_JOINS; 0.74% while the
#                          far faces of a wall hid what lies beyond it; 3.0% before the front
#                          layer's plane); goal 1%
ROWS: list[str] = []


@pytest.fixture(scope="module", autouse=True)
def table(pbgi_registered):
    yield
    if ROWS:
        print("\npbgi vs Cycles, accuracy suite (default settings)\n" + "\n".join(ROWS))


def test_guards_cover_the_suite():
    """Every suite reference has a guard and a committed reference."""
    assert set(GUARD) == set(suite.SUITE)
    assert set(suite.SUITE) <= set(refdata.available())


# interior_combined_b8 (50 s) is left to full runs: interior_indirect_b8 covers the interior's
# bounces, interior_direct its direct light and hard_combined_b8 the passes combined with color.
SLOW_REFERENCES = {"interior_combined_b8"}


@pytest.mark.parametrize("name", [
    pytest.param(name, marks=pytest.mark.slow) if name in SLOW_REFERENCES else name
    for name in suite.SUITE])
def test_suite_reference(name):
    """Relative RMSE over all corners within the guard; the per-object table (with the worst
    corners and where they are) is printed when it fails."""
    corner, point, floor, seconds = suite_eval.evaluate(name)
    ROWS.append(f"{name:24s} corner {corner.rel_rmse:7.2%}  point {point.rel_rmse:7.2%}  "
                f"guard {GUARD[name]:.1%}  goal {GOAL:.0%}  noise floor {floor:.2%}  "
                f"{seconds:.1f} s")
    assert corner.rel_rmse <= GUARD[name], f"{name}:\n{corner.table()}"
    assert point.rel_rmse <= GUARD[name], f"{name} (POINT domain):\n{point.table()}"


EDGE_GOAL = 0.05  # issue 10: edge vertices of smooth-shaded boxes within 5% on average


@pytest.mark.parametrize("name,object_name", [
    ("hard_direct", "SmoothBox"), ("hard_indirect_b1", "SmoothBox"),
    ("clutter_direct", "SmoothClutter")])
def test_smooth_box_edge_vertices_match_cycles_on_average(name, object_name):
    """Over the vertices on a smooth-shaded box's edges that Cycles lights, pbgi's mean is
    within EDGE_GOAL of Cycles' (measured 2026-12-24: 1.033, 0.992, 0.961; the clutter room's
    indirect pass 1.025 and the hard-surface room's 8 bounces 1.008, left to suite_eval)."""
    ratio, count = suite_eval.edge_vertex_ratio(name, object_name)
    ROWS.append(f"{name}: {object_name}'s {count} edge vertices, mean ratio {ratio:.3f}")
    assert count > 20 and abs(ratio - 1.0) <= EDGE_GOAL, (name, ratio, count)


def _room_with_box(lamp_inside: bool):
    """A closed 4 x 4 x 2.5 m room of thin walls and a closed 0.6 m box on its floor; a point
    light inside the box (sealed) or beside it (open)."""
    scenes.reset_session()
    white = scenes.diffuse_material("White", (0.8, 0.8, 0.8))
    walls = suite.thin_walls_room((4.0, 4.0, 2.5), {name: white for name in (
        "Floor", "Ceiling", "BackWall", "FrontWall", "LeftWall", "RightWall")}, quads=8)
    suite.boxes_object("Box", [((1.7, 1.7, 0.0), (2.3, 2.3, 0.6))], white, 0.1)
    where = (2.0, 2.0, 0.3) if lamp_inside else (1.0, 2.0, 0.3)
    scenes.add_light("POINT", name="Lamp", location=where, energy=100.0, shadow_soft_size=0.0)
    return walls


HIGH_GUARD = 0.025  # hard_indirect_b1 with the High preset: 1.65% measured (3.11% before
# hovering vertices got feet; 3.43%; 3.49%; 3.75%)


def test_high_preset_is_closer(pbgi_registered):
    """`pbgi.quality_preset(preset='HIGH')` sets the preset's values, and bakes the
    hard-surface room closer to Cycles than the defaults (guarded at HIGH_GUARD)."""
    from addon.core.settings import QUALITY_PRESETS

    ref = refdata.load("hard_indirect_b1")
    objects = suite.hard_surface()
    assert bpy.ops.pbgi.quality_preset(preset="HIGH") == {"FINISHED"}
    high = {name: getattr(bpy.context.scene.pbgi, name) for name in QUALITY_PRESETS["HIGH"]}
    assert high == pytest.approx(QUALITY_PRESETS["HIGH"])
    values, seconds = suite_eval.pbgi_bake(objects, **suite_eval.reference_settings(ref),
                                           **high)
    rmse = refdata.relative_rmse(values, ref)
    ROWS.append(f"hard_indirect_b1, High preset: {rmse:.2%} (guard {HIGH_GUARD:.1%}) "
                f"{seconds:.1f} s")
    assert rmse <= HIGH_GUARD
    assert bpy.ops.pbgi.quality_preset(preset="DEFAULT") == {"FINISHED"}
    assert bpy.context.scene.pbgi.max_solid_angle == pytest.approx(0.03)


def test_sealed_lamp_lights_nothing_outside():
    """A lamp inside a closed box gives the room (outside the box: the floor under the box is
    inside it, and lit) less than 1% of what the same lamp gives it in the open, direct and
    2-bounce indirect light together (Cycles: exactly 0)."""
    both = {}
    for inside in (False, True):
        walls = _room_with_box(inside)
        values, _ = suite_eval.pbgi_bake(walls, use_pass_direct=True, use_pass_indirect=True,
                                         bounces=2)
        bpy.context.view_layer.update()
        outside = []
        for obj in walls:
            p = corner_positions(obj)
            under = np.all((p[:, :2] > 1.7 - 1e-3) & (p[:, :2] < 2.3 + 1e-3), axis=1)
            outside.append(values[obj.name][~under])
        both[inside] = np.concatenate(outside).mean()
    ROWS.append(f"sealed lamp: room {both[True]:.5f} vs open {both[False]:.4f} "
                f"({both[True] / both[False]:.3%}, limit 1%)")
    assert both[True] <= 0.01 * both[False]


def test_dark_room_behind_a_wall_stays_dark():
    """Two rooms sealed from each other by a 10 cm wall, a 600 W lamp in one: Cycles leaves the
    other room black. pbgi's indirect light there, relative to the lit room's, is the light
    that leaks through the wall (guarded at DARK_ROOM_GUARD)."""
    objects = suite.two_rooms()
    values, _ = suite_eval.pbgi_bake(objects)
    bpy.context.view_layer.update()
    dark, lit = [], []
    for obj in objects:
        p = corner_positions(obj)
        inside = ((p[:, 1] > 1e-3) & (p[:, 1] < 5 - 1e-3) & (p[:, 2] > -1e-3)
                  & (p[:, 2] < 2.8 + 1e-3) & (np.abs(p[:, 0]) < 4 + 1e-3))
        dark.append(values[obj.name][inside & (p[:, 0] < -0.051)])
        lit.append(values[obj.name][inside & (p[:, 0] > 0.051)])
    ratio = float(np.concatenate(dark).mean() / np.concatenate(lit).mean())
    ROWS.append(f"dark room behind a 10 cm wall: {ratio:.2%} of the lit room "
                f"(Cycles 0; guard {DARK_ROOM_GUARD:.1%})")
    assert ratio <= DARK_ROOM_GUARD


def test_stray_object_far_away_changes_nothing():
    """One triangle 10 km away (a forgotten object) bakes the hard-surface room as the same
    triangle 20 m away does, within 1% relative RMSE: distance alone (float precision, offsets
    and weights from the scene's extent) changes nothing. (Adding any object changes the
    surfel size a little, which moves pbgi's own result by about 2-3% per corner; that part
    is pbgi's discretization, measured by the suite, not the stray object's distance.)"""
    objects = suite.hard_surface()
    material = bpy.data.materials["White"]
    stray = scenes.mesh_object("Stray", [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)],
                               [(0, 1, 2)], material, location=(20.0, 0.0, 0.0))
    near, _ = suite_eval.pbgi_bake(objects)
    stray.location = (1e4, 0.0, 0.0)
    far, _ = suite_eval.pbgi_bake(objects)
    a = np.concatenate([near[o.name] for o in objects])
    b = np.concatenate([far[o.name] for o in objects])
    change = float(np.linalg.norm(b - a) / np.linalg.norm(a))
    ROWS.append(f"stray triangle 10 km away vs 20 m away: change {change:.3%} (limit 1%)")
    assert math.isfinite(change) and change <= 0.01


TEXTURE_GUARD = 0.035  # 2.68% measured (2.82%; 3.93% before a facing surface hid back faces)
AO_TEXTURE_GUARD = {"hard_ao_texture": 0.03, "cornell_ao_texture": 0.025}  # 2.36%, 1.95%
# measured (2.73%, 3.21% with every pixel's coverage capped, the front plane's excess too;
# 3.43%, 3.41% before a facing surface hid back faces)


def _texture_error(ref_name: str, tmp_path, settings: dict) -> tuple[float, float, list[str]]:
    """Bake the reference's scene into 128 x 128 images (margin 0) with `settings`; returns
    (relative RMSE over the texels Cycles baked, the reference's noise floor, per object)."""
    from addon.blender.bake_scene import bake_scene
    from readback import image_rgba

    ref = refdata.load(ref_name)
    suite_eval.build(ref)
    bake_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
               {"target": "IMAGE_TEXTURES", "image_size": 128, "margin": 0, **settings},
               image_folder=str(tmp_path))
    num = den = noise = 0.0
    per_object = []
    for name in ref.objects:
        a = ref.arrays[f"{name}/a"].astype(np.float64)
        b = ref.arrays[f"{name}/b"].astype(np.float64)
        mask = ref.arrays[f"{name}/mask"]
        cy = 0.5 * (a + b)
        ours = image_rgba(bpy.data.images[f"{name}_PBGI"])[..., :3].astype(np.float64)
        err = float(((ours[mask] - cy[mask]) ** 2).sum())
        num, den = num + err, den + float((cy[mask] ** 2).sum())
        noise += float(((a[mask] - b[mask]) ** 2).sum()) / 4
        per_object.append(f"{name} {np.sqrt(err / (cy[mask] ** 2).sum()):.2%}")
    return float(np.sqrt(num / den)), float(np.sqrt(noise / den)), per_object


def test_hard_surface_into_textures_matches_cycles(tmp_path):
    """Image target: the hard-surface room's UV-mapped walls and boxes baked into 128 x 128
    images (indirect, 1 bounce, margin 0) against Cycles' texture bake of the same texels
    (relative RMSE over the texels Cycles baked, within TEXTURE_GUARD)."""
    rel, floor, per_object = _texture_error(
        "hard_texture_b1", tmp_path,
        {"use_pass_direct": False, "use_pass_indirect": True, "use_pass_color": False})
    ROWS.append(f"hard_texture_b1 (image target 128^2): {rel:.2%} (noise floor {floor:.2%}, "
                f"guard {TEXTURE_GUARD:.0%}): " + ", ".join(per_object))
    assert rel <= TEXTURE_GUARD


@pytest.mark.parametrize("name", ["hard_ao_texture", "cornell_ao_texture"])
def test_ao_into_textures_matches_cycles(tmp_path, name):
    """The AO bake into images (the hard-surface room, the sample Cornell box; world AO
    distance 1 m) against Cycles' AO texture bake of the same texels."""
    rel, floor, per_object = _texture_error(name, tmp_path, {"bake_type": "AO"})
    ROWS.append(f"{name} (AO, image target 128^2): {rel:.2%} (noise floor "
                f"{floor:.2%}, guard {AO_TEXTURE_GUARD[name]:.1%}): " + ", ".join(per_object))
    assert rel <= AO_TEXTURE_GUARD[name]


AO_GUARD = {"interior_ao": 0.014, "cornell_ao": 0.014}  # 1.15%, 1.11% (1.22%, 1.67% before black
#   was hidden by facing pieces drawn after it); 1.25%, 1.66% (1.86% for the interior
# before receivers split at contact: four floor vertices under table legs; 1.87%, 2.27% with
# every pixel's coverage capped; 1.70%, 2.83% before a facing surface hid back faces)
AO_GOAL = 0.03


@pytest.mark.parametrize("name", list(AO_GUARD))
def test_ao_reference(name):
    """The AO bake (vertex target) against Cycles' AO bake: relative RMSE within the guard
    (the issue's goal, 3%, printed beside it)."""
    corner, point, floor, seconds = suite_eval.evaluate(name)
    ROWS.append(f"{name:24s} corner {corner.rel_rmse:7.2%}  point {point.rel_rmse:7.2%}  "
                f"guard {AO_GUARD[name]:.1%}  goal {AO_GOAL:.0%}  noise floor {floor:.2%}  "
                f"{seconds:.1f} s")
    assert corner.rel_rmse <= AO_GUARD[name], f"{name}:\n{corner.table()}"
