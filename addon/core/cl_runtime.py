"""OpenCL devices, contexts and the one kernel loader.

Kernels live in `kernels/*.cl` next to the package and share headers, which the loader inlines
(`expand_includes`: PoCL takes no include path with spaces, and install folders have them);
they take their compile-time choices as `-D` options and are built once per (context, file,
options): `Runtime.kernel()` returns the same `cl.Kernel` object
every call, because fetching a kernel by attribute rebuilds it each time.

Devices are named by a stable id `"<platform>::<device>"` so a Blender enum can store them.
`AUTO` prefers a GPU and falls back to the CPU (PoCL) last.

Every buffer a `Runtime` allocates is counted (`device_bytes`, `device_bytes_peak`), and
`batch_items` / `check_fits` size batches and refuse data from the device's own limits
(`max_mem_alloc_size` per buffer, a share of `global_mem_size` in all), so big receiver sets run
in batches and data that must stay whole on the device fails clearly before it is allocated.
"""

from __future__ import annotations

import os
import re
import threading
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import DeviceError
from .records import record_defines

KERNEL_DIR = Path(__file__).resolve().parents[2] / "kernels"

try:  # pyopencl is optional at import time: the add-on must register without it.
    import pyopencl as cl
except Exception as exc:  # pragma: no cover - exercised only on machines without pyopencl
    cl = None
    _IMPORT_ERROR: Exception | None = exc
else:
    _IMPORT_ERROR = None

    class _TrackedBuffer(cl.Buffer):
        """A `cl.Buffer` that takes a weak reference (pyopencl's own type does not), so the
        runtime learns when its memory is released."""

GPU_MEMORY_SHARE = 0.5
CPU_MEMORY_SHARE = 0.125
"""Share of `global_mem_size` one bake may fill: half a GPU's memory; an eighth of a CPU
device's, which is the host's RAM and also holds Blender and the scene's host arrays."""


def format_bytes(nbytes: float) -> str:
    """`nbytes` as KiB / MiB / GiB with one decimal, for messages."""
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if abs(nbytes) >= scale:
            return f"{nbytes / scale:.1f} {unit}"
    return f"{int(nbytes)} bytes"


@dataclass(frozen=True)
class DeviceInfo:
    """One OpenCL device as the settings and panel show it."""

    id: str
    name: str
    platform: str
    global_mem_bytes: int
    max_alloc_bytes: int
    compute_units: int
    is_gpu: bool

    @property
    def label(self) -> str:
        return f"{self.name} ({self.platform}, {self.global_mem_bytes / 2**30:.1f} GiB)"


def _device_id(platform_name: str, device_name: str) -> str:
    slug = lambda s: re.sub(r"[^A-Za-z0-9]+", "_", s.strip()).strip("_")  # noqa: E731
    return f"{slug(platform_name)}::{slug(device_name)}"


def _all_devices() -> list[tuple[DeviceInfo, object]]:
    if cl is None:
        return []
    try:
        platforms = cl.get_platforms()
    except Exception:  # no ICD, or an ICD loader with no vendors
        return []
    found = []
    for platform in platforms:
        try:
            devices = platform.get_devices()
        except Exception:
            continue
        for dev in devices:
            info = DeviceInfo(
                id=_device_id(platform.name, dev.name),
                name=dev.name.strip(),
                platform=platform.name.strip(),
                global_mem_bytes=int(dev.global_mem_size),
                max_alloc_bytes=int(dev.max_mem_alloc_size),
                compute_units=int(dev.max_compute_units),
                is_gpu=bool(dev.type & cl.device_type.GPU),
            )
            found.append((info, dev))
    return found


def list_devices() -> list[DeviceInfo]:
    """Every OpenCL device found, GPUs first (the order `AUTO` tries them in)."""
    return [info for info, _ in sorted(_all_devices(), key=lambda p: not p[0].is_gpu)]


def _pick(device: str | None):
    devices = sorted(_all_devices(), key=lambda p: not p[0].is_gpu)
    if not devices:
        why = f" (pyopencl failed to import: {_IMPORT_ERROR})" if _IMPORT_ERROR else ""
        raise DeviceError("No OpenCL device found" + why + ". Install a GPU driver with OpenCL "
                          "support, or the pocl-binary-distribution package for the CPU.")
    if device in (None, "", "AUTO"):
        if _DEFAULT_DEVICE not in (None, "", "AUTO"):
            return _pick(_DEFAULT_DEVICE)
        return devices[0]
    for info, dev in devices:
        if device in (info.id, info.name) or device.lower() in info.id.lower():
            return info, dev
    names = ", ".join(info.id for info, _ in devices)
    raise DeviceError(f"OpenCL device {device!r} not found; available: {names}")


_KERNEL_CACHE_DIR: str | None = None
_DEFAULT_DEVICE: str | None = None


def set_default_device(device: str | None) -> None:
    """The device that None / "AUTO" means (an id or name part; None: the best device). The
    edges set it (the add-on from the PBGI_DEVICE environment variable, for development): the
    core reads no environment."""
    global _DEFAULT_DEVICE
    _DEFAULT_DEVICE = device or None


def set_kernel_cache_dir(path: str | os.PathLike | None) -> None:
    """Where pyopencl keeps built program binaries (None: pyopencl's default folder).

    The Blender add-on passes its preference here (core reads no Blender settings). Drivers
    that cache builds themselves (PoCL, NVIDIA) skip pyopencl's cache.
    """
    global _KERNEL_CACHE_DIR
    _KERNEL_CACHE_DIR = os.fspath(path) if path else None


def kernel_cache_dir() -> str | None:
    """The folder set by `set_kernel_cache_dir`, or None."""
    return _KERNEL_CACHE_DIR


_INCLUDE = re.compile(r'^[ \t]*#[ \t]*include[ \t]*"([^"]+)"[ \t]*$', re.MULTILINE)


def expand_includes(source: str, base: Path | None = None, seen: set[Path] | None = None) -> str:
    """`source` with its `#include "x.h"` lines replaced by the headers in `base` (default: the
    kernel folder), each once.

    Headers are inlined here rather than found through `-I`: PoCL rejects include paths with
    spaces, quoted or not, and install folders have them ("Application Support"). The program
    cache then also keys on the headers' text.
    """
    seen = set() if seen is None else seen
    base = KERNEL_DIR if base is None else base

    def inline(match: re.Match) -> str:
        header = (base / match.group(1)).resolve()
        if header in seen:
            return f"/* {match.group(1)}: already included */"
        seen.add(header)
        text = expand_includes(header.read_text(), header.parent, seen)
        return f"/* begin {match.group(1)} */\n{text}\n/* end {match.group(1)} */"

    return _INCLUDE.sub(inline, source)


FAULT_ENV = "PBGI_FAULT"
"""The environment variable the add-on reads into `set_fault_injection` at registration."""
_FAULTS = ""


def set_fault_injection(spec: str | None) -> None:
    """Fault injection for tests: "build", "alloc", "copy", "launch" or "launch-<kernel name>"
    (optionally "kind:device-id-part", several comma-separated) makes that step fail on
    matching devices the way a real device fault does; None or "" turns it off."""
    global _FAULTS
    _FAULTS = spec or ""


def injected_fault(kind: str, info: DeviceInfo) -> bool:
    """Whether the fault injection (`set_fault_injection`) asks `kind` to fail on `info`."""
    spec = _FAULTS
    for item in filter(None, (part.strip() for part in spec.split(","))):
        what, _, where = item.partition(":")
        if what == kind and (not where or where.lower() in info.id.lower()):
            return True
    return False


class _DeviceMemory:
    """Live and peak bytes of one runtime's buffers. Apart from the `Runtime` so that the
    buffers' finalizers do not keep it alive."""

    def __init__(self) -> None:
        self.live = 0
        self.peak = 0
        self._lock = threading.Lock()

    def add(self, nbytes: int) -> None:
        with self._lock:
            self.live += nbytes
            self.peak = max(self.peak, self.live)

    def release(self, nbytes: int) -> None:
        with self._lock:
            self.live -= nbytes

    def reset_peak(self) -> None:
        with self._lock:
            self.peak = self.live


class Runtime:
    """A context and queue on one device, with the program and kernel cache and an account of
    the device memory its buffers hold."""

    def __init__(self, device: str | None = None, *, profile: bool = False):
        self.info, self.device = _pick(device)
        props = cl.command_queue_properties.PROFILING_ENABLE if profile else 0
        try:
            self.context = cl.Context([self.device])
            self.queue = cl.CommandQueue(self.context, properties=props)
        except Exception as exc:
            raise DeviceError(f"Could not open OpenCL device {self.info.label}: {exc}") from exc
        self.profile = profile
        self._events: list[tuple[str, object, int]] = []
        self._programs: dict[tuple[str, tuple[str, ...]], object] = {}
        self._kernels: dict[tuple[str, tuple[str, ...], str], object] = {}
        self._lock = threading.Lock()
        self._memory = _DeviceMemory()

    def build_options(self, defines: dict[str, object]) -> tuple[str, ...]:
        """-D options: the record flags every kernel may see (records.py), then `defines`."""
        defines = {**record_defines(), **defines}
        opts = []
        for key in sorted(defines):
            value = defines[key]
            if isinstance(value, bool):
                value = int(value)
            if isinstance(value, float):
                value = repr(float(value)) + "f"
            opts.append(f"-D{key}={value}")
        return tuple(opts)

    def program(self, filename: str, defines: dict[str, object] | None = None):
        options = self.build_options(defines or {})
        key = (filename, options)
        with self._lock:
            prg = self._programs.get(key)
            if prg is None:
                source = expand_includes((KERNEL_DIR / filename).read_text())
                try:
                    if injected_fault("build", self.info):
                        raise RuntimeError("clBuildProgram failed: BUILD_PROGRAM_FAILURE "
                                           "(injected by PBGI_FAULT)")
                    prg = cl.Program(self.context, source).build(
                        options=list(options), cache_dir=_KERNEL_CACHE_DIR)
                except Exception as exc:
                    raise DeviceError(
                        f"Building kernels/{filename} for {self.info.label} failed with options "
                        f"{' '.join(options)}:\n{exc}") from exc
                self._programs[key] = prg
            return prg

    def kernel(self, filename: str, name: str, defines: dict[str, object] | None = None):
        """The `cl.Kernel` `name` of `kernels/filename` built with `defines`, built once."""
        options = self.build_options(defines or {})
        key = (filename, options, name)
        kern = self._kernels.get(key)
        if kern is None:
            kern = cl.Kernel(self.program(filename, defines), name)
            with self._lock:
                self._kernels[key] = kern
        return kern

    # Buffers ---------------------------------------------------------------------------------
    @property
    def device_bytes(self) -> int:
        """Bytes held now by the buffers `to_device` and `empty` made (until they are freed)."""
        return self._memory.live

    @property
    def device_bytes_peak(self) -> int:
        """Most bytes held at once since the runtime was made or `reset_peak()`."""
        return self._memory.peak

    def reset_peak(self) -> None:
        """Start a new peak from the bytes held now (e.g. before one bake)."""
        self._memory.reset_peak()

    def _buffer(self, nbytes: int, flags, hostbuf: np.ndarray | None = None):
        """A counted buffer of `nbytes`; one over `max_mem_alloc_size` is refused up front,
        since drivers may accept it and fail later, or crash."""
        limit = self.info.max_alloc_bytes
        try:
            if nbytes > limit:
                raise RuntimeError(f"more than its max_mem_alloc_size of {limit} bytes "
                                   f"({format_bytes(limit)})")
            if injected_fault("alloc", self.info):
                raise RuntimeError("MEM_OBJECT_ALLOCATION_FAILURE (injected by PBGI_FAULT)")
            if hostbuf is None:
                buf = _TrackedBuffer(self.context, flags, size=nbytes)
            else:
                buf = _TrackedBuffer(self.context, flags, hostbuf=hostbuf)
        except Exception as exc:
            raise DeviceError(f"Could not allocate {nbytes} bytes on "
                              f"{self.info.label}: {exc}") from exc
        self._memory.add(nbytes)
        weakref.finalize(buf, self._memory.release, nbytes).atexit = False
        return buf

    def to_device(self, array: np.ndarray):
        """A read-only device buffer holding `array` (at least one byte, OpenCL forbids 0)."""
        data = np.ascontiguousarray(array)
        if data.nbytes == 0:
            data = np.zeros(1, data.dtype if data.dtype.itemsize else np.uint8)
        buf = self._buffer(data.nbytes, cl.mem_flags.READ_ONLY)
        self.write(buf, data)
        return buf

    def empty(self, nbytes: int):
        """An uninitialized read-write device buffer of `nbytes` (at least 4)."""
        return self._buffer(max(int(nbytes), 4), cl.mem_flags.READ_WRITE)

    # Memory limits ---------------------------------------------------------------------------
    @property
    def memory_budget(self) -> int:
        """Bytes one bake may hold on this device: a share of its global memory
        (GPU_MEMORY_SHARE, CPU_MEMORY_SHARE)."""
        return self._budget_words(None)[0]

    def _budget_words(self, fraction: float | None) -> tuple[int, str]:
        """The budget for `fraction` (None: `memory_budget`) and how a message says it."""
        if fraction is None:
            fraction = GPU_MEMORY_SHARE if self.info.is_gpu else CPU_MEMORY_SHARE
        total = self.info.global_mem_bytes
        return int(total * fraction), f"{fraction:g} of its {format_bytes(total)}"

    def batch_items(self, bytes_per_item: int | Sequence[int], fraction: float | None = None,
                    *, reserved: int = 0, multiple: int = 1, cap: int | None = None) -> int:
        """How many items one batch may hold: `bytes_per_item` (one entry per buffer the batch
        allocates) times the count keeps every buffer within `max_mem_alloc_size`, and all of
        them within `fraction` of global memory (default `memory_budget`) less what is held
        now and `reserved` bytes still to come. Rounded down to `multiple`, at most `cap`;
        raises DeviceError when not even `multiple` items fit."""
        sizes = [int(b) for b in ((bytes_per_item,) if isinstance(bytes_per_item, int)
                                  else bytes_per_item) if b > 0]
        budget, words = self._budget_words(fraction)
        free = budget - self.device_bytes - int(reserved)
        fit = free // max(sum(sizes), 1)
        for size in sizes:
            fit = min(fit, self.info.max_alloc_bytes // size)
        if cap is not None:
            fit = min(fit, int(cap))
        fit = fit // multiple * multiple
        if fit < multiple:
            raise DeviceError(
                f"Not even {multiple} items of {sum(sizes)} bytes fit on {self.info.label}: "
                f"{format_bytes(max(free, 0))} free of the {format_bytes(budget)} a bake may "
                f"use ({words}), max_mem_alloc_size {format_bytes(self.info.max_alloc_bytes)}. "
                "Lower the surfel budget, or use a device with more memory.")
        return int(fit)

    def check_fits(self, what: str, buffers: dict[str, int], fix: str, *,
                   fraction: float | None = None, headroom: int = 0) -> None:
        """Raise DeviceError, before anything is allocated, when data that must stay whole on
        the device does not fit: a buffer over `max_mem_alloc_size`, or all of them plus
        `headroom` (e.g. one smallest batch) over the budget less what is held now.
        The message names `what`, the sizes, the limit and `fix`."""
        limit = self.info.max_alloc_bytes
        total = sum(int(v) for v in buffers.values())
        parts = ", ".join(f"{k} {format_bytes(v)}" for k, v in buffers.items())
        big = {k: v for k, v in buffers.items() if v > limit}
        if big:
            name, size = max(big.items(), key=lambda kv: kv[1])
            raise DeviceError(
                f"{what} does not fit on {self.info.label}: its {name} need "
                f"{format_bytes(size)} in one buffer, more than the device's "
                f"max_mem_alloc_size of {format_bytes(limit)} ({parts}). {fix}")
        budget, words = self._budget_words(fraction)
        free = budget - self.device_bytes
        if total + int(headroom) > free:
            raise DeviceError(
                f"{what} does not fit on {self.info.label}: it needs {format_bytes(total)} "
                f"({parts}) plus {format_bytes(headroom)} for the smallest batch, more than "
                f"the {format_bytes(max(free, 0))} free of the {format_bytes(budget)} a bake "
                f"may use ({words}). {fix}")

    def launch(self, kernel, global_size: tuple, local_size: tuple | None, *args,
               set_args: bool = True) -> None:
        """Enqueue `kernel` over `global_size`: the one place every kernel launch goes through,
        so a failing launch (an OpenCL error, or `PBGI_FAULT` naming `launch` or
        `launch-<kernel name>`) is a `DeviceError` naming the kernel and the device, which
        AUTO answers by trying the next device. `set_args=False`: the arguments are set."""
        name = getattr(kernel, "function_name", "?")
        try:
            if injected_fault("launch", self.info) or injected_fault(f"launch-{name}", self.info):
                raise cl.Error("OUT_OF_RESOURCES (injected by PBGI_FAULT)")
            if set_args:
                event = kernel(self.queue, global_size, local_size, *args)
            else:
                event = cl.enqueue_nd_range_kernel(self.queue, kernel, global_size, local_size)
        except cl.Error as exc:
            raise DeviceError(f"The {name} kernel failed on {self.info.label}: {exc}") from exc
        self._note(name, event, 0)

    # Transfers: every copy between host and device goes through these, so a profiling
    # runtime can account for them (`profile_report`) and a failing copy (an OpenCL error, or
    # `PBGI_FAULT` naming `copy`) is a `DeviceError` naming it and the device, as a failing
    # launch is. All block until the copy is done.
    def _copy(self, what: str, nbytes: int, enqueue) -> None:
        try:
            if injected_fault("copy", self.info):
                raise cl.Error("OUT_OF_RESOURCES (injected by PBGI_FAULT)")
            self._note(what, enqueue(), nbytes)
        except cl.Error as exc:
            raise DeviceError(f"Copying {format_bytes(nbytes)} {what} failed on "
                              f"{self.info.label}: {exc}") from exc

    def write(self, buffer, array: np.ndarray, **kwargs) -> None:
        """Copy the host `array` into the device `buffer` (`dst_offset=` bytes allowed)."""
        self._copy("host->device", array.nbytes,
                   lambda: cl.enqueue_copy(self.queue, buffer, array, **kwargs))

    def read_into(self, out: np.ndarray, buffer, **kwargs) -> np.ndarray:
        """Copy the device `buffer` (from `src_offset=` bytes) into the host array `out`."""
        if out.nbytes:
            self._copy("device->host", out.nbytes,
                       lambda: cl.enqueue_copy(self.queue, out, buffer, **kwargs))
        return out

    def read(self, buffer, dtype, shape) -> np.ndarray:
        """A new host array of `dtype` and `shape` read from the start of `buffer`."""
        return self.read_into(np.empty(shape, dtype), buffer)

    def fill(self, buffer, pattern: np.ndarray, nbytes: int | None = None) -> None:
        """Repeat the one-element `pattern` over the first `nbytes` (default all) of `buffer`."""
        size = buffer.size if nbytes is None else int(nbytes)
        self._copy("fill", 0, lambda: cl.enqueue_fill_buffer(self.queue, buffer, pattern, 0,
                                                             size))

    def finish(self) -> None:
        """Wait until everything enqueued is done; an OpenCL error (a kernel that faulted
        after its launch returned) is a `DeviceError`."""
        try:
            self.queue.finish()
        except cl.Error as exc:
            raise DeviceError(f"The device {self.info.label} failed: {exc}") from exc

    # Profiling -------------------------------------------------------------------------------
    def _note(self, what: str, event, nbytes: int) -> None:
        if self.profile and event is not None:
            self._events.append((what, event, int(nbytes)))

    def profile_report(self) -> dict[str, dict[str, float]]:
        """Device time of what ran since the last report, per kernel name and transfer kind:
        {name: {"calls", "seconds", "bytes"}} from OpenCL profiling events (a runtime made
        with `profile=True`; empty otherwise). Waits for the queue; forgets the events."""
        self.finish()
        report: dict[str, dict[str, float]] = {}
        for what, event, nbytes in self._events:
            row = report.setdefault(what, {"calls": 0, "seconds": 0.0, "bytes": 0})
            row["calls"] += 1
            row["seconds"] += (event.profile.end - event.profile.start) * 1e-9
            row["bytes"] += nbytes
        self._events.clear()
        return report


_RUNTIMES: dict[str, Runtime] = {}
_RUNTIMES_LOCK = threading.Lock()


def get_runtime(device: str | None = None) -> Runtime:
    """A shared `Runtime` for `device` (None/`AUTO` = best device), created once."""
    info, _ = _pick(device)
    with _RUNTIMES_LOCK:
        rt = _RUNTIMES.get(info.id)
        if rt is None:
            rt = Runtime(info.id)
            _RUNTIMES[info.id] = rt
        return rt
