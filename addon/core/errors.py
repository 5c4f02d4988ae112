"""Exceptions the engine raises; the Blender edge turns them into reports."""

from __future__ import annotations

from collections.abc import Callable


class PbgiError(RuntimeError):
    """A bake could not be done; the message says why and what to change."""


class BakeCancelled(PbgiError):
    """The caller's cancel callback asked to stop; nothing was produced."""


class DeviceError(PbgiError):
    """The OpenCL device failed (no platform, build failure, out of resources)."""


def raise_if_cancelled(cancel: Callable[[], bool] | None, message: str = "Bake cancelled"
                       ) -> None:
    """Raise `BakeCancelled(message)` when the caller's `cancel()` asks to stop (the check
    every batch loop makes)."""
    if cancel is not None and cancel():
        raise BakeCancelled(message)
