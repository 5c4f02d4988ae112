"""The kernel loader: headers inlined (install paths with spaces), kernels built once."""

from __future__ import annotations

import shutil

import addon.core.cl_runtime as cl_runtime
from addon.core.cl_runtime import Runtime, expand_includes


def test_kernels_build_from_a_folder_with_spaces(tmp_path, monkeypatch, runtime):
    folder = tmp_path / "Application Support" / "pbgi kernels"
    shutil.copytree(cl_runtime.KERNEL_DIR, folder)
    monkeypatch.setattr(cl_runtime, "KERNEL_DIR", folder)
    rt = Runtime(runtime.info.id)
    kernel = rt.kernel("gather.cl", "gather", {"RES": 8, "STACK_SIZE": 32})
    assert kernel is rt.kernel("gather.cl", "gather", {"STACK_SIZE": 32, "RES": 8})
    assert all("-I" not in opt for opt in rt.build_options({"RES": 8}))


def test_headers_are_inlined_once():
    text = expand_includes('#include "records.h"\n#include "raster.h"\n#include "records.h"\n')
    assert "typedef struct" in text and "#include" not in text
    assert text.count("} pbgi_node;") == 1
