"""Progress lines on the console, for bakes without a window (background mode, the CLI)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

ProgressFn = Callable[[str, float], None]


def console_progress(stream=None, min_interval: float = 0.5) -> ProgressFn:
    """A progress callback that prints 'pbgi: <stage> <percent>' lines, at most one per
    `min_interval` seconds except when the stage changes."""
    state = {"stage": None, "t": 0.0}

    def report(stage: str, fraction: float) -> None:
        now = time.perf_counter()
        if stage == state["stage"] and now - state["t"] < min_interval and fraction < 1.0:
            return
        state["stage"], state["t"] = stage, now
        print(f"pbgi: {stage} {100.0 * fraction:5.1f}%", file=stream or sys.stdout, flush=True)

    return report
