"""The numbers of issue 2, end to end through `bpy.ops.pbgi.bake()` (extraction, engine,
write-back), against the committed Cycles references (`tests/reference/data`) and closed forms.

Every bake starts from the default `scene.pbgi` settings; a test that changes one says so in its
docstring. The scenes are those the references were rendered from (`scenes.build`), so pbgi's
corners and the reference's corners are the same, in the same order. Print the table with

    .venv/bin/python -m pytest tests/blender/test_pipeline_vs_cycles.py -q -s
"""

from __future__ import annotations

import numpy as np
import pytest

import scenes
import suite_eval

refdata = suite_eval.refdata  # tests/reference, put on sys.path by suite_eval

CORNELL_RMSE = 0.05     # relative RMSE of the Cornell indirect pass (issue 2)
MEAN_TOLERANCE = 0.02   # relative, on means: direct per light, disks, furnace (issue 2)
CORNELL_DIRECT_RMSE = 0.03  # per corner: soft shadows of 16 light samples, receivers inset
COLOR_TOLERANCE = 0.005     # the COLOR pass is deterministic (no light involved)

# Principled planes of the principled_color reference and the COLOR pass issue 2 quotes.
PRINCIPLED = {
    "Default": (dict(base_color=0.6), 0.5776),
    "Metallic": (dict(base_color=0.6, metallic=0.5), 0.2888),
    "Transmission": (dict(base_color=0.6, transmission=0.5), 0.2888),
}

ROWS: list[tuple[str, str, str, str, str]] = []


@pytest.fixture(scope="module", autouse=True)
def table(pbgi_registered):
    """Collect one row per measured number; print them as a table after the module."""
    yield ROWS
    if ROWS:
        head = ("case", "pbgi", "limit", "seconds", "note")
        widths = [max(len(r[i]) for r in [head, *ROWS]) for i in range(5)]
        lines = ["", "pbgi vs Cycles / closed forms (bpy.ops.pbgi.bake(), default settings "
                 "unless noted)"]
        for row in [head, *ROWS]:
            lines.append("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())
        print("\n".join(lines))


def _row(case, measured, limit, seconds=None, note=""):
    ROWS.append((case, measured, limit, "" if seconds is None else f"{seconds:.1f}", note))


def bake(objects, **settings):
    """Defaults reset, the indirect pass alone unless `settings` names others (these numbers
    are per pass), `settings` applied; ({object: corners}, seconds)."""
    passes = {"use_pass_direct": False, "use_pass_indirect": True, "use_pass_color": False}
    return suite_eval.pbgi_bake(objects, **{**passes, **settings})


def _concat(values, ref):
    return np.concatenate([values[o] for o in ref.objects])


def _rel(x, y):
    return x / y - 1.0


# Cornell box -------------------------------------------------------------------------------


@pytest.mark.parametrize("bounces", [1, 4], ids=["b1", "b4"])
def test_cornell_indirect(bounces):
    """Indirect pass, default settings: relative RMSE <= 5% against Cycles (2 x 2048 samples,
    diffuse_bounces = n); the 2 x 8192 `_hq` reference and the noise floors are printed."""
    objects = scenes.cornell_box()
    values, seconds = bake(objects, bounces=bounces)
    name = f"cornell_indirect_b{bounces}"
    rmse = refdata.relative_rmse(values, name)
    rmse_hq = refdata.relative_rmse(values, f"{name}_hq")
    _row(f"cornell indirect b{bounces}: rel. RMSE", f"{rmse:.2%}", f"<= {CORNELL_RMSE:.0%}",
         seconds, f"vs _hq {rmse_hq:.2%}; noise floor {refdata.noise_floor(name):.2%} "
                  f"(_hq {refdata.noise_floor(f'{name}_hq'):.2%})")
    assert rmse <= CORNELL_RMSE


def test_cornell_direct():
    """Direct pass (direct on, indirect off): mean within 2% and relative RMSE within 3%."""
    objects = scenes.cornell_box()
    values, seconds = bake(objects, use_pass_direct=True, use_pass_indirect=False)
    ref = refdata.load("cornell_direct")
    mean, ref_mean = _concat(values, ref).mean(), ref.concatenated().mean()
    rmse = refdata.relative_rmse(values, ref)
    _row("cornell direct: mean", f"{mean:.4f}", f"{ref_mean:.4f} +- 2%", seconds,
         f"{_rel(mean, ref_mean):+.2%}")
    _row("cornell direct: rel. RMSE", f"{rmse:.2%}", f"<= {CORNELL_DIRECT_RMSE:.0%}", None,
         f"noise floor {refdata.noise_floor(ref):.2%}")
    assert abs(_rel(mean, ref_mean)) <= MEAN_TOLERANCE
    assert rmse <= CORNELL_DIRECT_RMSE


# Light calibration planes ------------------------------------------------------------------


@pytest.mark.parametrize("name", list(scenes.LIGHT_SCENES), ids=list(scenes.LIGHT_SCENES))
def test_light_direct_mean(name):
    """Direct pass of each calibration light: the plane's mean within 2% of Cycles'."""
    objects = scenes.build(name)
    values, seconds = bake(objects, use_pass_direct=True, use_pass_indirect=False)
    ref = refdata.load(name)
    mean, ref_mean = _concat(values, ref).mean(), ref.concatenated().mean()
    _row(f"{name}: direct mean", f"{mean:.4f}", f"{ref_mean:.4f} +- 2%", seconds,
         f"{_rel(mean, ref_mean):+.2%}")
    assert abs(_rel(mean, ref_mean)) <= MEAN_TOLERANCE


# Coaxial disks -----------------------------------------------------------------------------


def test_coaxial_disks_direct():
    """Direct pass: 0.5 at the receiver's center, the form factor 0.382 as its area-weighted
    mean (weights: the reference's corner areas), both within 2%."""
    objects = scenes.coaxial_disks()
    values, seconds = bake(objects, use_pass_direct=True, use_pass_indirect=False)
    ref = refdata.load("coaxial_disks_direct")
    center = np.linalg.norm(ref.positions("Receiver"), axis=1) < 1e-6
    area = ref.areas("Receiver")
    assert center.sum() > 0
    x = values["Receiver"].mean(axis=1)
    r = ref.mean("Receiver").mean(axis=1)
    at_center, weighted = x[center].mean(), (x * area).sum() / area.sum()
    _row("disks direct: center", f"{at_center:.4f}", "0.5 +- 2%", seconds,
         f"Cycles {r[center].mean():.4f}")
    _row("disks direct: area mean", f"{weighted:.4f}", "0.382 +- 2%", None,
         f"Cycles {(r * area).sum() / area.sum():.4f}")
    assert abs(_rel(at_center, 0.5)) <= MEAN_TOLERANCE
    assert abs(_rel(weighted, 0.382)) <= MEAN_TOLERANCE


_DISKS_INDIRECT: dict[str, tuple] = {}


def _disks_indirect():
    """One bake for both disk tests (values are copies, independent of the scene)."""
    if "bake" not in _DISKS_INDIRECT:
        _DISKS_INDIRECT["bake"] = bake(scenes.coaxial_disks(), bounces=4, surfel_budget=20_000)
    return _DISKS_INDIRECT["bake"]


def test_coaxial_disks_indirect_receiver():
    """Indirect pass, 4 bounces as the reference, surfel_budget 20000 (the issue asks no
    default settings here): the receiver sees only the emitter, whose light is direct, and
    the emitter reflects nothing, so Cycles bakes exactly 0."""
    values, seconds = _disks_indirect()
    peak = np.abs(values["Receiver"]).max()
    _row("disks indirect b4: receiver max", f"{peak:.2e}", "<= 1e-3", seconds,
         "Cycles 0; surfel_budget 20000")
    assert peak <= 1e-3


def test_coaxial_disks_indirect_emitter():
    """Indirect pass at the emission-only disk, as the receiver test: Cycles bakes 0 there."""
    values, seconds = _disks_indirect()
    peak = np.abs(values["Emitter"]).max()
    _row("disks indirect b4: emitter max", f"{peak:.2e}", "<= 1e-3", seconds,
         "Cycles 0 (no diffuse BSDF); surfel_budget 20000")
    assert peak <= 1e-3


# Furnace -----------------------------------------------------------------------------------


def _area_mean(values, ref, obj="Furnace"):
    area = ref.areas(obj)
    return float((values[obj].mean(axis=1) * area).sum() / area.sum())


def test_furnace_direct():
    """Direct pass inside the closed emitting box: 1 within 2%."""
    objects = scenes.furnace_box()
    values, seconds = bake(objects, use_pass_direct=True, use_pass_indirect=False)
    ref = refdata.load("furnace_direct")
    mean = _area_mean(values, ref)
    cycles = _area_mean({"Furnace": ref.mean("Furnace")}, ref)
    _row("furnace direct", f"{mean:.4f}", "1 +- 2%", seconds,
         f"{_rel(mean, 1.0):+.2%}; / Cycles {mean / cycles:.4f}")
    assert abs(_rel(mean, 1.0)) <= MEAN_TOLERANCE


# Measured at default settings: b1..b4 -1.7%, -1.9%, -2.05%, -2.15% at commit 539b059 (114k
# surfels); -2.03%, -2.25%, -2.41%, -2.51% at 9aa8d09 (52k surfels); -1.01%, -1.19%, -1.55%,
# -1.84% at 6958440, -0.84%, -0.99%, -1.32%, -1.58% with PLANE_JOINS (off by default, see
# docs/design.md section 4); -1.00%, -1.16%, -1.48%, -1.74% at 4363300: each gather lost
# about 1% of a uniform field and the losses added up over the bounces, until flat clusters'
# solid angles were corrected for their extent (SOLID_ANGLE_CORRECTION): -0.42%, -0.49%,
# -0.51%, -0.51%.
FURNACE_TOLERANCE = 0.01  # issue 10: the furnace within 1% at every bounce count


@pytest.mark.parametrize("bounces", [1, 2, 3, 4], ids=["b1", "b2", "b3", "b4"])
def test_furnace_indirect(bounces):
    """Indirect pass after n bounces: sum_{k=1..n} 0.5^k within 1% (area-weighted mean);
    the ratio to the Cycles reference is printed."""
    expected, mean = _furnace_indirect(bounces)
    assert abs(_rel(mean, expected)) <= FURNACE_TOLERANCE


_FURNACE: dict[int, tuple[float, float]] = {}


def _furnace_indirect(bounces):
    """(closed form, pbgi's area-weighted mean) of the furnace after `bounces`, baked once."""
    if bounces not in _FURNACE:
        expected = sum(0.5 ** k for k in range(1, bounces + 1))
        values, seconds = bake(scenes.furnace_box(), bounces=bounces)
        ref = refdata.load(f"furnace_b{bounces}")
        mean = _area_mean(values, ref)
        cycles = _area_mean({"Furnace": ref.mean("Furnace")}, ref)
        _row(f"furnace indirect b{bounces}", f"{mean:.4f}", f"{expected:g} +- 1%", seconds,
             f"{_rel(mean, expected):+.2%}; / Cycles {mean / cycles:.4f}; "
             f"min {values['Furnace'].min():.4f}")
        _FURNACE[bounces] = (expected, mean)
    return _FURNACE[bounces]


# COLOR pass --------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(PRINCIPLED), ids=list(PRINCIPLED))
def test_principled_color(name):
    """COLOR pass alone of the Principled planes: Cycles' per-plane value and the closed
    number of issue 2, both within 0.5%."""
    inputs, closed = PRINCIPLED[name]
    objects = scenes.principled_plane(name=name, **inputs)
    values, seconds = bake(objects, use_pass_direct=False, use_pass_indirect=False,
                           use_pass_color=True)
    ref = refdata.load("principled_color")
    assert ref.meta["cases"][name] == inputs
    mean, ref_mean = values[name].mean(), ref.mean(name).mean()
    _row(f"principled color {name}", f"{mean:.4f}", f"{ref_mean:.4f} +- 0.5%", seconds,
         f"closed {closed}")
    assert abs(_rel(mean, ref_mean)) <= COLOR_TOLERANCE
    assert abs(_rel(mean, closed)) <= COLOR_TOLERANCE
