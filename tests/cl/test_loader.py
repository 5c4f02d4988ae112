"""The kernel loader: headers inlined (install paths with spaces), kernels built once."""

from __future__ import annotations

import shutil

import pytest

import addon.core.cl_runtime as cl_runtime
from addon.core.cl_runtime import Runtime, expand_includes
from addon.core.gather_rules import RULES, kernel_defines


def test_kernels_build_from_a_folder_with_spaces(tmp_path, monkeypatch, runtime):
    folder = tmp_path / "Application Support" / "pbgi kernels"
    shutil.copytree(cl_runtime.KERNEL_DIR, folder)
    monkeypatch.setattr(cl_runtime, "KERNEL_DIR", folder)
    rt = Runtime(runtime.info.id)
    rules = kernel_defines()
    kernel = rt.kernel("gather.cl", "gather", {"RES": 8, "STACK_SIZE": 32, **rules})
    assert kernel is rt.kernel("gather.cl", "gather", {"STACK_SIZE": 32, "RES": 8, **rules})
    assert all("-I" not in opt for opt in rt.build_options({"RES": 8}))


def test_headers_are_inlined_once():
    text = expand_includes('#include "records.h"\n#include "raster.h"\n#include "records.h"\n')
    assert "typedef struct" in text and "#include" not in text
    assert text.count("} pbgi_node;") == 1


def test_gather_rules_have_one_home(runtime):
    """gather.cl defines none of the rule constants itself: without `kernel_defines` it does
    not build, and the error names them (they live in gather_rules.py only)."""
    text = expand_includes((cl_runtime.KERNEL_DIR / "gather.cl").read_text())
    for name in RULES:
        assert f"#define {name} " not in text, name
    with pytest.raises(Exception, match="DEPTH_TOL"):
        runtime.kernel("gather.cl", "gather", {"RES": 8, "STACK_SIZE": 32})


def test_direct_constants_have_one_home():
    """direct.cl takes its integration constants from addon/core/direct.py's kernel_defines
    and defines none of them itself."""
    from addon.core import direct

    text = (cl_runtime.KERNEL_DIR / "direct.cl").read_text()
    for name in ("AREA_NGON", "SPOT_RINGS", "SPOT_SECTORS", "AREA_SMALL", "PBGI_RAY_FAR"):
        assert f"#define {name} " not in text, name
        assert name in direct.kernel_defines(), name
