"""The named stages of one bake: wall time per stage, progress over the whole, cancel checks.

bake.py starts and finishes a stage around each step (surfels, tree, direct light, bounces,
the final gather, ...); the gathers report their fraction of a stage through `report`.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from .errors import raise_if_cancelled

ProgressFn = Callable[[str, float], None]
CancelFn = Callable[[], bool]


class Stages:
    """Timing and progress of the named stages of one bake: `weights` (stage name -> its
    share of the whole) turn each stage's own fraction into the bake's for `progress(stage,
    fraction)`; `seconds` sums each stage's wall time; `cancel()` is asked at each start."""

    def __init__(self, progress: ProgressFn | None, cancel: CancelFn | None, weights: dict):
        self.progress = progress
        self.cancel = cancel
        self.weights = weights
        self.total = sum(weights.values())
        self.done = 0.0
        self.seconds: dict[str, float] = {}
        self._name = ""
        self._t0 = 0.0

    def start(self, name: str) -> None:
        self.check_cancel()
        self._name, self._t0 = name, time.perf_counter()
        self.report(0.0)

    def finish(self) -> None:
        self.seconds[self._name] = self.seconds.get(self._name, 0.0) + (
            time.perf_counter() - self._t0)
        self.done += self.weights.get(self._name, 0.0)
        self.report(0.0)

    def report(self, fraction: float) -> None:
        if self.progress is not None:
            part = self.weights.get(self._name, 0.0) * fraction
            self.progress(self._name, min(1.0, (self.done + part) / max(self.total, 1e-9)))

    def check_cancel(self) -> None:
        raise_if_cancelled(self.cancel)
