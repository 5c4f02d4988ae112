"""The scene settings `bpy.types.Scene.pbgi` (names and defaults: docs/interface.md).

`snapshot()` copies them into a plain dict so a bake (and a CLI override) never writes to the
user's settings; `to_bake_settings()` maps a snapshot onto the engine's `BakeSettings` and
`to_output_settings()` onto the edge's `OutputSettings`, each validated there once. Defaults
and ranges come from those dataclasses (`LIMITS`).
"""

from __future__ import annotations

from typing import Any

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..core.errors import PbgiError
from ..core.settings import LIMITS, BakeSettings, OutputSettings
from . import devices

# Property defaults and ranges come from the settings dataclasses (core/settings.py).
_DEFAULTS = BakeSettings()
_OUT = OutputSettings()


def _range(name: str) -> dict[str, Any]:
    lo, hi = LIMITS[name]
    return {"min": lo, "max": hi}

def _device_items(_self, _context):
    return devices.current_items()


def _keep_even(self, _context) -> None:
    # The raster cube needs an even face edge; round up instead of refusing (the UI steps by 2).
    if self.raster_resolution % 2:
        self.raster_resolution += 1



def _preview_update(settings, context) -> None:
    # Turning the preview on or off applies it to the viewports at once (preview.py).
    from . import preview

    preview.apply(context, settings)

# The settings ---------------------------------------------------------------------------------
class PBGI_SceneSettings(bpy.types.PropertyGroup):
    """pbgi bake settings of one scene."""

    target: EnumProperty(
        name="Target",
        description="Where the baked light goes",
        items=[
            ("VERTEX_COLORS", "Color Attribute",
             "A color attribute on each baked mesh (per vertex or per face corner)"),
            ("IMAGE_TEXTURES", "Image Textures",
             "One float image per baked object, in its UV map"),
        ],
        default=_OUT.target,
    )
    bake_type: EnumProperty(
        name="Bake Type",
        description="What to bake",
        items=[
            ("DIFFUSE", "Diffuse", "Diffuse light with the passes below, as Cycles' Diffuse "
             "bake"),
            ("AO", "Ambient Occlusion", "The share of the hemisphere that no surface within "
             "the world's AO distance covers (World > Light Settings > Distance), as Cycles' "
             "AO bake"),
        ],
        default=_DEFAULTS.bake_type.upper(),
    )
    use_pass_direct: BoolProperty(
        name="Direct",
        description="Include light arriving straight from lamps, emissive surfaces and the "
                    "world (as in Cycles' Diffuse bake)",
        default=_DEFAULTS.use_direct,
    )
    use_pass_indirect: BoolProperty(
        name="Indirect",
        description="Include light that arrives after at least one diffuse bounce "
                    "(color bleeding)",
        default=_DEFAULTS.use_indirect,
    )
    use_pass_color: BoolProperty(
        name="Color",
        description="Multiply by the surface's diffuse albedo (alone: bake the albedo)",
        default=_DEFAULTS.use_color,
    )
    bounces: IntProperty(
        name="Bounces",
        description="Number of indirect diffuse bounces",
        default=_DEFAULTS.bounces, **_range("bounces"),
    )
    attribute_name: StringProperty(
        name="Attribute",
        description="Name of the color attribute written on each baked mesh; the Image "
                    "Textures target names each image <object>_<name>",
        default=_OUT.attribute_name, maxlen=64,  # Blender's names hold at most 63 bytes
    )
    attribute_domain: EnumProperty(
        name="Domain",
        description="Domain of the color attribute",
        items=[
            ("CORNER", "Face Corner", "One value per face corner: hard edges stay hard"),
            ("POINT", "Vertex", "One value per vertex: the mean of its corners"),
        ],
        default=_OUT.attribute_domain,
    )
    image_size: IntProperty(
        name="Image Size",
        description="Width and height in pixels of each baked image",
        default=_OUT.image_size, **_range("image_size"), soft_min=64, soft_max=8192,
    )
    margin: IntProperty(
        name="Margin",
        description="How many pixels baked texels are extended past UV island borders",
        default=_OUT.margin, **_range("margin"), soft_max=64, subtype="PIXEL",
    )
    image_depth: EnumProperty(
        name="Color Depth",
        description="Float depth of the saved OpenEXR files (scene-linear, ZIP-compressed)",
        items=[("16", "Float (Half)", "16-bit half float: half the size, 3 significant "
                "digits, values up to 65504"),
               ("32", "Float (Full)", "32-bit float")],
        default=_OUT.image_depth,
    )
    create_lightmap_uvs: BoolProperty(
        name="Create Lightmap UVs",
        description="Objects without the UV map to bake into get a new UV map "
                    "'PBGI_Lightmap' (each face its own island, packed with room for the "
                    "margin); the object's own UV maps are never changed, and Clear removes it",
        default=False,
    )
    uv_layer: StringProperty(
        name="UV Map",
        description="UV map to bake into; empty means each object's active UV map",
        default="",
    )
    selected_only: BoolProperty(
        name="Selected Only",
        description="Bake only the selected mesh objects; all visible objects still cast and "
                    "bounce light",
        default=False,
    )
    max_solid_angle: FloatProperty(
        name="Max Solid Angle",
        description="Cluster acceptance threshold in steradians: a cluster that looks smaller "
                    "than this is drawn as one; smaller is slower and more accurate",
        default=_DEFAULTS.max_solid_angle, **_range("max_solid_angle"), soft_min=0.003,
        soft_max=0.3, precision=4, step=0.1,
    )
    device: EnumProperty(
        name="Device",
        description="OpenCL device that runs the bake (name, platform, memory); Automatic "
                    "uses the default device of the pbgi preferences, or else prefers a GPU",
        items=_device_items,
        default=0,
    )
    # Advanced ---------------------------------------------------------------------------------
    surfel_budget: IntProperty(
        name="Surfel Budget",
        description="Target number of surface disks (surfels) when Surfel Size is 0; more is "
                    "slower and resolves finer detail",
        default=_DEFAULTS.surfel_budget, **_range("surfel_budget"), soft_min=1000,
        soft_max=2_000_000,
    )
    surfel_size: FloatProperty(
        name="Surfel Size",
        description="Surfel diameter in scene units; 0 derives it from the Surfel Budget",
        default=_DEFAULTS.surfel_size, **_range("surfel_size"), soft_max=1.0,
        subtype="DISTANCE", unit="LENGTH",
    )
    raster_resolution: IntProperty(
        name="Raster Resolution",
        description="Pixels along each face edge of the raster cube every receiver gathers "
                    "into (even); higher is slower and resolves finer occlusion",
        default=_DEFAULTS.raster_resolution, **_range("raster_resolution"), step=2,
        update=_keep_even,
    )
    light_samples: IntProperty(
        name="Light Samples",
        description="Shadow rays per lamp with an extent (area lights, soft point and spot "
                    "lights, sun with an angle)",
        default=_DEFAULTS.light_samples, **_range("light_samples"), soft_max=256,
    )
    world_samples: IntProperty(
        name="World Samples",
        description="Occlusion rays per surfel for the world color",
        default=_DEFAULTS.world_samples, **_range("world_samples"), soft_max=1024,
    )
    traversal: EnumProperty(
        name="Traversal",
        description="How the gather walks the cluster tree on the device",
        items=[("AUTO", "Automatic", "The stack traversal on every device: the same, most "
                "accurate result everywhere (the chunked ones are up to 2x faster on GPUs for "
                "big bakes, a little less accurate)"),
               ("STACK", "Stack", "A private stack per receiver over the whole tree"),
               ("CHUNKED_LOCAL", "Chunked (local memory)", "The tree cut into chunks of 64 "
                "nodes that each work-group loads into local memory in turn (the paper's "
                "chunking)"),
               ("CHUNKED_CONSTANT", "Chunked (constant memory)", "The paper's own variant: one "
                "launch per chunk, bound as constant memory, receivers' state kept in global "
                "memory between launches (slower than local memory)")],
        default="AUTO",
    )
    use_reorder: BoolProperty(
        name="Reorder Receivers",
        description="Sort receivers by position and normal before the gather so neighboring "
                    "work-items traverse alike (the results are the same)",
        default=True,
    )
    reorder_method: EnumProperty(
        name="Reorder Method",
        description="How receivers are sorted when Reorder Receivers is on",
        items=[("KDTREE", "Kd-Tree", "Kd-tree over position and normal (the paper's method)"),
               ("MORTON", "Morton Curve", "Morton curve over position, normal octant last")],
        default="MORTON",
    )
    adaptive_texels: BoolProperty(
        name="Adaptive Texels",
        description="Image target: gather the bounced light on a coarse lattice of texels "
                    "and interpolate it where the light and the surface are smooth, refining "
                    "to every texel at contact, creases and shadow edges (off: gather at every "
                    "texel; direct light is always traced at every texel)",
        default=True,
    )
    overwrite: BoolProperty(
        name="Overwrite",
        description="Replace an existing color attribute of the same name that pbgi did not "
                    "make (off: such a name is an error and nothing is written)",
        default=False,
    )
    # Viewport preview (issue 5): keep these together, after every other setting -----------
    show_preview: BoolProperty(
        name="Preview in Viewport",
        description="Show the baked result without changing any material: color attributes "
                    "in Solid shading (Attribute color), images in the open Image Editors; "
                    "off restores the previous viewport color setting",
        default=False,
        update=_preview_update,
    )

    def snapshot(self) -> dict[str, Any]:
        """Every setting as a plain value (see `snapshot`)."""
        return snapshot(self)

    def to_bake_settings(self) -> BakeSettings:
        """The engine's view of these settings."""
        return to_bake_settings(snapshot(self))


SETTING_NAMES: tuple[str, ...] = (
    "target", "bake_type", "use_pass_direct", "use_pass_indirect", "use_pass_color", "bounces",
    "attribute_name", "attribute_domain", "image_size", "margin", "image_depth", "uv_layer",
    "create_lightmap_uvs",
    "selected_only", "max_solid_angle", "device", "surfel_budget", "surfel_size",
    "raster_resolution", "light_samples", "world_samples", "traversal", "use_reorder",
    "reorder_method", "adaptive_texels", "overwrite",
)


def snapshot(settings: PBGI_SceneSettings, override: dict[str, Any] | None = None
             ) -> dict[str, Any]:
    """A dict of every setting, with `override` applied; unknown override names are an error.

    The bake reads this copy, so a CLI override (`--bounces 4`) never changes the saved scene.
    """
    values = {name: getattr(settings, name) for name in SETTING_NAMES}
    for key, value in (override or {}).items():
        if key not in values:
            raise PbgiError(f"Unknown pbgi setting {key!r}; known: {', '.join(SETTING_NAMES)}")
        values[key] = value
    return values


def to_bake_settings(values: dict[str, Any]) -> BakeSettings:
    """Map a settings snapshot onto `BakeSettings`; invalid values become a `PbgiError`."""
    try:
        return BakeSettings(
            bake_type=str(values["bake_type"]).lower(),
            use_direct=bool(values["use_pass_direct"]),
            use_indirect=bool(values["use_pass_indirect"]),
            use_color=bool(values["use_pass_color"]),
            bounces=int(values["bounces"]),
            max_solid_angle=float(values["max_solid_angle"]),
            surfel_budget=int(values["surfel_budget"]),
            surfel_size=float(values["surfel_size"]),
            raster_resolution=int(values["raster_resolution"]),
            light_samples=int(values["light_samples"]),
            world_samples=int(values["world_samples"]),
            traversal=str(values["traversal"]).lower(),
            reorder=str(values["reorder_method"]).lower() if values["use_reorder"] else "none",
            adaptive_texels=bool(values["adaptive_texels"]),
        )
    except ValueError as exc:
        raise PbgiError(f"Invalid pbgi setting: {exc}") from exc


def to_output_settings(values: dict[str, Any]) -> OutputSettings:
    """Map a settings snapshot onto `OutputSettings`; invalid values become a `PbgiError`."""
    try:
        return OutputSettings(
            target=str(values["target"]), attribute_name=str(values["attribute_name"]),
            attribute_domain=str(values["attribute_domain"]),
            image_size=int(values["image_size"]), margin=int(values["margin"]),
            image_depth=str(values["image_depth"]), uv_layer=str(values["uv_layer"]),
            create_lightmap_uvs=bool(values["create_lightmap_uvs"]),
            selected_only=bool(values["selected_only"]), overwrite=bool(values["overwrite"]),
            device=str(values["device"] or "AUTO"))
    except ValueError as exc:
        raise PbgiError(f"Invalid pbgi setting: {exc}") from exc


def world_ao_distance(scene) -> float:
    """The AO bake's distance: the world's World > Light Settings > Distance, as Cycles reads
    it; a scene without a world uses a new world's default (10 m)."""
    world = scene.world
    if world is None:
        return BakeSettings.ao_distance
    return float(world.light_settings.distance)


classes = (PBGI_SceneSettings,)


def register() -> None:
    devices.refresh_devices()
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.pbgi = bpy.props.PointerProperty(
        type=PBGI_SceneSettings, name="pbgi", description="pbgi bake settings")


def unregister() -> None:
    if hasattr(bpy.types.Scene, "pbgi"):
        del bpy.types.Scene.pbgi
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
