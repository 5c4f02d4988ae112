"""Reading baked values back from Blender data, for tests, the reference renderer and benches.

One place for the `foreach_get` dance, so every reader agrees on dtype and layout.
"""

from __future__ import annotations

import numpy as np


def attribute_rgba(attr) -> np.ndarray:
    """The colors of a color attribute, float32 (n, 4) in its domain's order."""
    buf = np.empty(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color", buf)
    return buf.reshape(-1, 4)


def image_rgba(image) -> np.ndarray:
    """The pixels of an image, float32 (height, width, channels), rows bottom-up."""
    buf = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(buf)
    return buf.reshape(image.size[1], image.size[0], -1)
