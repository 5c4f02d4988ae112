"""The scene's material table: one row of albedo and emission per distinct material, and the
color sources (image textures, color attributes) of textured ones, for `SceneArrays`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..core.textures import SOURCE_COLOR_ATTRIBUTE, SOURCE_CONSTANT, AlbedoMaps, Texture
from .image_read import image_pixels
from .materials import material_props

if TYPE_CHECKING:
    from .mesh_read import MeshArrays


class MaterialTable:
    """Rows of material albedo/emission, one per distinct material (row 0: no material), and
    the color sources of textured ones (`maps`)."""

    def __init__(self, messages: list[str]):
        self.keys: dict[str, int] = {}
        self.names: list[str] = ["(no material)"]
        self.albedo: list[tuple[float, float, float]] = [material_props(None).albedo]
        self.emission: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)]
        self.source: list[int] = [SOURCE_CONSTANT]
        self.gain: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)]
        self.bias: list[tuple[float, float, float]] = [material_props(None).albedo]
        self.uv_map: list[str] = [""]      # "" = the mesh's default (active render) UV map
        self.attribute: list[str] = [""]   # "" = the mesh's active render color attribute
        self.textures: list[Texture] = []
        self.texture_keys: dict[tuple, int] = {}
        self.messages = messages

    def _texture(self, source) -> int:
        """Row of `source`'s image in `textures`, reading its pixels once; SOURCE_CONSTANT
        when it has none."""
        key = (source.image.name_full, source.interpolation, source.extension)
        if key not in self.texture_keys:
            pixels, warnings = image_pixels(source.image)
            self.messages.extend(warnings)
            if pixels is None:
                self.texture_keys[key] = SOURCE_CONSTANT
            else:
                self.texture_keys[key] = len(self.textures)
                self.textures.append(Texture(pixels, source.interpolation, source.extension,
                                             source.image.name))
        return self.texture_keys[key]

    def row(self, material) -> int:
        if material is None:
            return 0
        original = getattr(material, "original", None) or material
        key = original.name_full
        row = self.keys.get(key)
        if row is None:
            props = material_props(material)
            self.messages.extend(props.warnings)
            row = len(self.names)
            self.keys[key] = row
            self.names.append(original.name)
            self.albedo.append(props.albedo)
            self.emission.append(props.emission)
            src = props.source
            kind = SOURCE_CONSTANT
            if src is not None and src.kind == "IMAGE":
                kind = self._texture(src)
                if kind == SOURCE_CONSTANT:
                    self.messages.append(f"Material '{original.name}': its image texture has "
                                         f"no pixels; using a constant albedo")
            elif src is not None:
                kind = SOURCE_COLOR_ATTRIBUTE
            self.source.append(kind)
            self.gain.append(src.gain if src is not None else (0.0, 0.0, 0.0))
            self.bias.append(src.bias if src is not None else props.albedo)
            self.uv_map.append(src.uv_map if src is not None else "")
            self.attribute.append(src.attribute if src is not None else "")
        return row

    def sources(self, rows: np.ndarray) -> tuple[bool, bool]:
        """(any of `rows` reads a texture, any reads a color attribute)."""
        kinds = {self.source[int(r)] for r in rows}
        return (any(k >= 0 for k in kinds), SOURCE_COLOR_ATTRIBUTE in kinds)

    def maps(self, triangle_uv: np.ndarray, triangle_color: np.ndarray) -> AlbedoMaps | None:
        """The scene's `AlbedoMaps`, or None when every material is constant."""
        if all(s == SOURCE_CONSTANT for s in self.source):
            return None
        return AlbedoMaps(tuple(self.textures), np.array(self.source, np.int32),
                          np.array(self.gain, np.float32), np.array(self.bias, np.float32),
                          triangle_uv, triangle_color)

    def corner_inputs(self, arrays: MeshArrays, corner_material: np.ndarray, name: str,
                      messages: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """Per corner, the UV and color-attribute value its material's source reads
        (float32 (C, 2), (C, 3)); a missing UV map or attribute reads zeros, with a message."""
        nc = corner_material.shape[0]
        uv = np.zeros((nc, 2), np.float32)
        color = np.zeros((nc, 3), np.float32)
        for row in np.unique(corner_material):
            src = self.source[row]
            if src == SOURCE_CONSTANT:
                continue
            corners = corner_material == row
            if src == SOURCE_COLOR_ATTRIBUTE:
                want = self.attribute[row] or arrays.color_render
                layer = arrays.colors.get(want)
                if layer is None:
                    messages.append(f"Object '{name}': material '{self.names[row]}' reads "
                                    f"color attribute '{want}', which the mesh does not have; "
                                    f"it reads black")
                else:
                    color[corners] = layer[corners]
            else:
                want = self.uv_map[row] or arrays.uv_render
                layer = arrays.uv_layers.get(want)
                if layer is None:
                    messages.append(f"Object '{name}': material '{self.names[row]}' has an "
                                    f"image texture but the mesh has no UV map"
                                    + (f" '{want}'" if want else "")
                                    + "; the texture is read at UV (0, 0)")
                else:
                    uv[corners] = layer[corners]
        return uv, color

    def rows_for(self, obj, mesh) -> np.ndarray:
        slots = [s.material for s in obj.material_slots]
        if not slots:
            slots = list(mesh.materials)
        return np.array([self.row(m) for m in slots] or [0], np.int64)


def slot_rows(slot: np.ndarray, rows: np.ndarray) -> np.ndarray:
    # Blender clamps material indices to the last slot.
    return rows[np.clip(slot, 0, rows.shape[0] - 1)]
