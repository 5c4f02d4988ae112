"""A bake running on a worker thread, polled by the modal operator (no bpy in the thread).

The main thread prepares the job (`prepare_bake`, reads the scene) and finishes it
(`finish_bake`, writes the attributes); between the two, `run_bake` (numpy and OpenCL only)
runs here. The engine checks `cancel` between batches, so a cancel takes effect within one
batch; a cancelled or failed job is simply never finished, so the scene is left as it was.
"""

from __future__ import annotations

import threading
import time

from .bake_scene import BakeJob, run_bake


class BakeThread:
    """One job on one worker thread: start, progress, cancel, error, done."""

    def __init__(self, job: BakeJob):
        self.job = job
        self.stage = "starting"
        self.fraction = 0.0
        self.error: BaseException | None = None
        self._done = threading.Event()
        self._cancel = threading.Event()
        self._started = 0.0
        self._thread = threading.Thread(target=self._run, name="pbgi-bake", daemon=True)

    def start(self) -> BakeThread:
        self._started = time.perf_counter()
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            run_bake(self.job, progress=self._progress, cancel=self._cancel.is_set)
        except BaseException as exc:  # handed to the main thread, which reports it
            self.error = exc
        finally:
            self._done.set()

    def _progress(self, stage: str, fraction: float) -> None:
        self.stage, self.fraction = stage, max(self.fraction, float(fraction))

    @property
    def done(self) -> bool:
        return self._done.is_set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def cancel(self) -> None:
        """Ask the engine to stop at its next batch."""
        self._cancel.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the thread to end; True when it did."""
        return self._done.wait(timeout)

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self._started if self._started else 0.0

    def seconds_left(self) -> float | None:
        """Estimated from the progress so far; None until there is some."""
        if self.fraction <= 0.02:
            return None
        return self.elapsed * (1.0 - self.fraction) / self.fraction

    def status_text(self) -> str:
        """One line for the status bar."""
        left = self.seconds_left()
        eta = f", about {left:.0f} s left" if left is not None else ""
        return (f"pbgi: {self.stage} {100 * self.fraction:.0f}% ({self.elapsed:.0f} s{eta}) "
                f"- Esc to cancel")
