"""Bake settings as seen by the engine, validated again here (scripts call the core directly)."""

from __future__ import annotations

from dataclasses import dataclass

TRAVERSALS = ("auto", "stack", "chunked_local", "chunked_constant")
TARGETS = ("VERTEX_COLORS", "IMAGE_TEXTURES")
DOMAINS = ("CORNER", "POINT")
IMAGE_DEPTHS = ("16", "32")

LIMITS: dict[str, tuple[float, float]] = {
    "ao_distance": (1e-6, 1e12), "bounces": (1, 8), "max_solid_angle": (1e-4, 1.0),
    "surfel_budget": (16, 50_000_000), "surfel_size": (0.0, 1e9), "raster_resolution": (4, 32),
    "light_samples": (1, 1024), "world_samples": (1, 4096), "image_size": (8, 16384),
    "margin": (0, 256),
}
"""The one home of every numeric setting's range: the dataclasses below check it and the
Blender properties take their min and max from it (addon/blender/properties.py)."""
MAX_ATTRIBUTE_BYTES = 63  # Blender's attribute names hold at most 63 bytes (UTF-8)
REORDER_METHODS = ("none", "kdtree", "morton")
BAKE_TYPES = ("diffuse", "ao")


FLOAT32_SLACK = 1e-6
"""Relative slack of the float range checks: Blender stores float properties in float32, so a
slider at its minimum of 1e-4 hands over 9.9999997e-05 (issue 14: refused)."""


def _check_range(name: str, value, lo=None, hi=None, kind=float):
    if lo is None:
        lo, hi = LIMITS[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    if kind is int and int(value) != value:
        raise ValueError(f"{name}: expected an integer, got {value!r}")
    slack = FLOAT32_SLACK if kind is float else 0.0
    if not (lo - abs(lo) * slack <= value <= hi + abs(hi) * slack):
        raise ValueError(f"{name}: expected a value in [{lo}, {hi}], got {value!r}")


@dataclass(frozen=True)
class BakeSettings:
    """What to compute and how accurately.

    | field | meaning | default |
    |---|---|---|
    | `bake_type` | `diffuse` (light, the passes below) or `ao` (ambient occlusion) | `diffuse` |
    | `ao_distance` | the AO bake's reach: occluders farther away do not count | 10.0 |
    | `use_direct` | include direct light (lamps, emission seen directly, world) | True |
    | `use_indirect` | include light after 1..`bounces` diffuse bounces | True |
    | `use_color` | multiply by the receiver's diffuse albedo (alone: the albedo) | True |
    | `bounces` | indirect diffuse bounces, 1..8 | 1 |
    | `max_solid_angle` | cluster acceptance threshold in sr; smaller = slower, closer | 0.03 |
    | `surfel_budget` | target number of surfels when `surfel_size` is 0 | 100000 |
    | `surfel_size` | surfel diameter in world units; 0 = from `surfel_budget` | 0.0 |
    | `raster_resolution` | pixels per raster-cube face edge (even) | 8 |
    | `light_samples` | shadow rays per lamp with an extent (area, soft point/spot, sun) | 16 |
    | `world_samples` | occlusion rays for the world color | 64 |
    | `traversal` | `auto`, `stack`, `chunked_local`, `chunked_constant` (gather.py) | `auto` |
    | `reorder` | receiver dispatch order: `none`, `kdtree` or `morton` (reorder.py) | `morton` |
    | `adaptive_texels` | image bakes gather on a texel lattice, refined where not smooth | True |

    The passes default to Cycles' Diffuse bake (all three on); `bake_type` `ao` ignores them.
    `auto` is the stack traversal on every device (the chunked ones are faster on big GPU
    bakes but less accurate: gather.py); Morton reordering costs a tenth of the kd-tree's sort
    (BENCHMARKS.md).
    """

    bake_type: str = "diffuse"
    ao_distance: float = 10.0
    use_direct: bool = True
    use_indirect: bool = True
    use_color: bool = True
    bounces: int = 1
    max_solid_angle: float = 0.03
    surfel_budget: int = 100_000
    surfel_size: float = 0.0
    raster_resolution: int = 8
    light_samples: int = 16
    world_samples: int = 64
    traversal: str = "auto"
    reorder: str = "morton"
    adaptive_texels: bool = True

    def __post_init__(self) -> None:
        if self.bake_type not in BAKE_TYPES:
            raise ValueError(f"bake_type: expected one of {BAKE_TYPES}, got {self.bake_type!r}")
        _check_range("ao_distance", self.ao_distance)
        for name in ("use_direct", "use_indirect", "use_color", "adaptive_texels"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected True or False, got {getattr(self, name)!r}")
        if not (self.use_direct or self.use_indirect or self.use_color):
            raise ValueError("use_direct, use_indirect, use_color: enable at least one pass")
        _check_range("bounces", self.bounces, kind=int)
        _check_range("max_solid_angle", self.max_solid_angle)
        _check_range("surfel_budget", self.surfel_budget, kind=int)
        _check_range("surfel_size", self.surfel_size)
        _check_range("raster_resolution", self.raster_resolution, kind=int)
        if self.raster_resolution % 2:
            raise ValueError(f"raster_resolution: must be even, got {self.raster_resolution}")
        _check_range("light_samples", self.light_samples, kind=int)
        _check_range("world_samples", self.world_samples, kind=int)
        if self.traversal not in TRAVERSALS:
            raise ValueError(f"traversal: expected one of {TRAVERSALS}, got {self.traversal!r}")
        if self.reorder not in REORDER_METHODS:
            raise ValueError(f"reorder: expected one of {REORDER_METHODS}, got {self.reorder!r}")


_DEFAULTS = BakeSettings()
QUALITY_PRESETS: dict[str, dict[str, int | float]] = {
    "DEFAULT": {"max_solid_angle": _DEFAULTS.max_solid_angle,
                "surfel_budget": _DEFAULTS.surfel_budget,
                "raster_resolution": _DEFAULTS.raster_resolution,
                "light_samples": _DEFAULTS.light_samples},
    "HIGH": {"max_solid_angle": 0.01, "surfel_budget": 300_000, "raster_resolution": 16,
             "light_samples": 64},
}
"""Named sets of the quality settings (`BakeSettings` field names). DEFAULT is the defaults;
HIGH trades 4-15x the time for about a third less error on the accuracy suite (finer
clusters, three times the surfels, 16 x 16 raster faces, 64 shadow rays per soft lamp)."""


@dataclass(frozen=True)
class OutputSettings:
    """Where and how a bake is written (the Blender edge's half of the settings; the engine
    never sees it). Property names and meanings: docs/interface.md.

    | field | meaning | default |
    |---|---|---|
    | `target` | `VERTEX_COLORS` (color attribute) or `IMAGE_TEXTURES` | `VERTEX_COLORS` |
    | `attribute_name` | the color attribute's name, and the images' suffix | `PBGI` |
    | `attribute_domain` | `CORNER` or `POINT` | `CORNER` |
    | `image_size` | image width = height, pixels | 1024 |
    | `margin` | pixels extended past each UV island | 16 |
    | `image_depth` | `16` (half) or `32` (float) bit EXR channels | `16` |
    | `uv_layer` | UV map to bake into ("" = the active render one) | "" |
    | `create_lightmap_uvs` | make pbgi's own lightmap UV map for objects without one | False |
    | `selected_only` | bake only selected objects (all still cast light) | False |
    | `overwrite` | replace an attribute or image pbgi did not make | False |
    | `device` | an OpenCL device id, or `AUTO` (the preferences' default, else the best) | `AUTO` |
    """

    target: str = "VERTEX_COLORS"
    attribute_name: str = "PBGI"
    attribute_domain: str = "CORNER"
    image_size: int = 1024
    margin: int = 16
    image_depth: str = "16"
    uv_layer: str = ""
    create_lightmap_uvs: bool = False
    selected_only: bool = False
    overwrite: bool = False
    device: str = "AUTO"

    def __post_init__(self) -> None:
        for name, allowed in (("target", TARGETS), ("attribute_domain", DOMAINS),
                              ("image_depth", IMAGE_DEPTHS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}: expected one of {allowed}, got {getattr(self, name)!r}")
        name = self.attribute_name
        if not isinstance(name, str) or not name.strip():
            raise ValueError("attribute_name: enter a name for the baked attribute")
        if len(name.encode("utf-8")) > MAX_ATTRIBUTE_BYTES:
            raise ValueError(f"attribute_name: at most {MAX_ATTRIBUTE_BYTES} bytes, got "
                             f"{len(name.encode('utf-8'))}")
        _check_range("image_size", self.image_size, kind=int)
        _check_range("margin", self.margin, kind=int)
        for name in ("create_lightmap_uvs", "selected_only", "overwrite"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected True or False, got {getattr(self, name)!r}")
        if not isinstance(self.uv_layer, str) or not isinstance(self.device, str):
            raise ValueError("uv_layer and device: expected strings")
