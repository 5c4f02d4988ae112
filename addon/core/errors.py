"""Exceptions the engine raises; the Blender edge turns them into reports."""

from __future__ import annotations


class PbgiError(RuntimeError):
    """A bake could not be done; the message says why and what to change."""


class BakeCancelled(PbgiError):
    """The caller's cancel callback asked to stop; nothing was produced."""


class DeviceError(PbgiError):
    """The OpenCL device failed (no platform, build failure, out of resources)."""
