"""The pbgi engine: numpy + pyopencl only, no bpy (a test enforces it).

Stages, each a pure function of frozen dataclasses of arrays:
SceneArrays -> Surfels -> ClusterTree -> Receivers -> gather -> per-receiver RGB.
"""

from __future__ import annotations
