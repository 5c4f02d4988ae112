"""Image texture pixels for albedo maps: linear RGB, bounded memory.

How it works
------------
`image_pixels` reads an image's buffer with one `foreach_get` into float32 and decodes its
color space to linear. Images of more than MAX_TEXTURE_PIXELS are read smaller (surfels and
texel receivers are far coarser than the texels of a 16k texture, and a full-size float read
of one is 4 GiB plus the decoding's copies: issue 14 measured a 15.4 GB peak for a 1 GiB
image), box-filtered over the stored values:
- an image as its file or packed data hold it: from a copy that Blender scales down in its
  own buffer (fast; the copy is removed before returning, also on errors);
- an image with unsaved edits (`is_dirty`; a copy would reload the file and lose them): read
  whole (bpy has no partial read: slicing `image.pixels` copies all of it each time), then
  averaged down before decoding, with a message that saving the image avoids the full read.
The user's image is never changed.
"""

from __future__ import annotations

import math

import numpy as np

MAX_TEXTURE_PIXELS = 4096 * 4096
"""Pixels read at most per image (256 MiB of float32 RGBA); larger ones are scaled down,
keeping their aspect ratio."""

# Image color spaces whose stored values are already linear (or data, used as is).
_LINEAR_SPACES = ("Non-Color", "Linear Rec.709", "Linear Rec.2020", "Linear CIE-XYZ E",
                  "Linear CIE-XYZ D65", "Linear DCI-P3 D65", "ACEScg", "ACES2065-1", "Raw",
                  "Linear", "Generic Data", "scene_linear", "XYZ", "Utility - Linear - sRGB")


def read_size(width: int, height: int, limit: int | None = None) -> tuple[int, int]:
    """(width, height) an image is read at: itself, or scaled to at most `limit` pixels
    (default MAX_TEXTURE_PIXELS) with its aspect ratio."""
    limit = MAX_TEXTURE_PIXELS if limit is None else int(limit)
    if width * height <= limit:
        return width, height
    f = math.sqrt(limit / float(width * height))
    return max(1, int(width * f)), max(1, int(height * f))


def image_pixels(image) -> tuple[np.ndarray | None, list[str]]:
    """The pixels of `image` as linear RGB, float32 (H, W, 3), rows bottom-up, plus warnings;
    (None, [why]) when the image has no pixels (a missing file). At most MAX_TEXTURE_PIXELS
    pixels (see the module docstring)."""
    import bpy

    width, height = (int(v) for v in image.size)
    if width == 0 or height == 0 or not image.has_data and len(image.pixels) == 0:
        return None, [f"Image '{image.name}' has no pixels (is its file missing?)"]
    notes: list[str] = []
    w, h = read_size(width, height)
    channels = int(image.channels)
    if (w, h) == (width, height):
        px = _read_pixels(image)
    elif image.is_dirty:
        px = box_filter(_read_pixels(image), w, h)
        notes.append(f"Image '{image.name}' ({width} x {height}) has unsaved changes, so "
                     f"pbgi read all of it ({width * height * channels * 4 / 2**30:.1f} GiB) "
                     f"to use it at {w} x {h}; save the image to read it faster with less "
                     f"memory")
    else:
        copy = image.copy()  # scaled in Blender's own buffer; the user's image stays as is
        try:
            copy.scale(w, h)
            px = _read_pixels(copy)
        finally:
            bpy.data.images.remove(copy)
    channels = px.shape[2]
    rgb = px[..., :3] if channels >= 3 else np.repeat(px[..., :1], 3, axis=2)  # grey (+ alpha)
    space = image.colorspace_settings.name
    warnings = notes
    if image.source == "TILED":
        warnings.append(f"Image '{image.name}' is a UDIM tile set; only its first tile is read "
                        f"(UVs are wrapped into it)")
    if image.is_float or space in _LINEAR_SPACES or image.colorspace_settings.is_data:
        # Float buffers are stored scene-linear; data and linear spaces are used as stored.
        out = rgb
    else:
        if space != "sRGB":
            warnings.append(f"Image '{image.name}': color space '{space}' is read as sRGB")
        from ..core.textures import srgb_to_linear

        out = srgb_to_linear(rgb)
    return np.ascontiguousarray(out, np.float32), warnings


def _read_pixels(image) -> np.ndarray:
    """float32 (H, W, channels): `image`'s stored values, one `foreach_get`."""
    width, height = (int(v) for v in image.size)
    channels = int(image.channels)
    rgba = np.empty(width * height * channels, np.float32)
    image.pixels.foreach_get(rgba)
    return rgba.reshape(height, width, channels)


def box_filter(pixels: np.ndarray, w: int, h: int) -> np.ndarray:
    """float32 (h, w, C): the mean of the pixels (H, W, C) whose centers fall into each
    smaller pixel (every source pixel counts once)."""
    height, width = pixels.shape[:2]
    col_start = np.flatnonzero(np.diff((np.arange(width) * w) // width, prepend=-1))
    row_start = np.flatnonzero(np.diff((np.arange(height) * h) // height, prepend=-1))
    sums = np.add.reduceat(np.add.reduceat(pixels, row_start, axis=0, dtype=np.float64),
                           col_start, axis=1)
    rows = np.diff(np.append(row_start, height)).astype(np.float64)
    cols = np.diff(np.append(col_start, width)).astype(np.float64)
    return (sums / (rows[:, None, None] * cols[None, :, None])).astype(np.float32)
