"""OpenCL devices, contexts and the one kernel loader.

Kernels live in `kernels/*.cl` next to the package and share headers, which the loader inlines
(`expand_includes`: PoCL takes no include path with spaces, and install folders have them);
they take their compile-time choices as `-D` options and are built once per (context, file,
options): `Runtime.kernel()` returns the same `cl.Kernel` object
every call, because fetching a kernel by attribute rebuilds it each time.

Devices are named by a stable id `"<platform>::<device>"` so a Blender enum can store them.
`AUTO` prefers a GPU and falls back to the CPU (PoCL) last.
"""

from __future__ import annotations

import os
import re
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import DeviceError

KERNEL_DIR = Path(__file__).resolve().parents[2] / "kernels"

try:  # pyopencl is optional at import time: the add-on must register without it.
    import pyopencl as cl
except Exception as exc:  # pragma: no cover - exercised only on machines without pyopencl
    cl = None
    _IMPORT_ERROR: Exception | None = exc
else:
    _IMPORT_ERROR = None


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
        env = os.environ.get("PBGI_DEVICE", "")
        if env and env != "AUTO":
            return _pick(env)
        return devices[0]
    for info, dev in devices:
        if device in (info.id, info.name) or device.lower() in info.id.lower():
            return info, dev
    names = ", ".join(info.id for info, _ in devices)
    raise DeviceError(f"OpenCL device {device!r} not found; available: {names}")


_KERNEL_CACHE_DIR: str | None = None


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
"""Fault injection for tests: "build", "alloc" or "launch" (optionally "kind:device-id-part")
makes that step fail on matching devices the way a real device fault does."""


def injected_fault(kind: str, info: DeviceInfo) -> bool:
    """Whether `PBGI_FAULT` asks `kind` to fail on the device `info`."""
    spec = os.environ.get(FAULT_ENV, "")
    for item in filter(None, (part.strip() for part in spec.split(","))):
        what, _, where = item.partition(":")
        if what == kind and (not where or where.lower() in info.id.lower()):
            return True
    return False


class Runtime:
    """A context and queue on one device, with the program and kernel cache."""

    def __init__(self, device: str | None = None):
        self.info, self.device = _pick(device)
        try:
            self.context = cl.Context([self.device])
            self.queue = cl.CommandQueue(self.context)
        except Exception as exc:
            raise DeviceError(f"Could not open OpenCL device {self.info.label}: {exc}") from exc
        self._programs: dict[tuple[str, tuple[str, ...]], object] = {}
        self._kernels: dict[tuple[str, tuple[str, ...], str], object] = {}
        self._lock = threading.Lock()

    def build_options(self, defines: dict[str, object]) -> tuple[str, ...]:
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
                                           f"(injected by {FAULT_ENV})")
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
    def to_device(self, array: np.ndarray):
        """A read-only device buffer holding `array` (at least one byte, OpenCL forbids 0)."""
        mf = cl.mem_flags
        data = np.ascontiguousarray(array)
        if data.nbytes == 0:
            data = np.zeros(1, data.dtype if data.dtype.itemsize else np.uint8)
        try:
            if injected_fault("alloc", self.info):
                raise RuntimeError(f"MEM_OBJECT_ALLOCATION_FAILURE (injected by {FAULT_ENV})")
            return cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=data)
        except Exception as exc:
            raise DeviceError(f"Could not allocate {data.nbytes} bytes on "
                              f"{self.info.label}: {exc}") from exc

    def empty(self, nbytes: int):
        try:
            return cl.Buffer(self.context, cl.mem_flags.READ_WRITE, size=max(int(nbytes), 4))
        except Exception as exc:
            raise DeviceError(f"Could not allocate {nbytes} bytes on {self.info.label}: "
                              f"{exc}") from exc

    def read(self, buffer, dtype, shape) -> np.ndarray:
        out = np.empty(shape, dtype)
        if out.nbytes:
            cl.enqueue_copy(self.queue, out, buffer)
        return out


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
