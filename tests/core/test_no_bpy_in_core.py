"""`addon.core` is the engine: it must never import bpy (or Blender-only modules), so it runs
on machines without Blender and in worker threads. Checked twice: statically over the source,
and by importing every core module with bpy made unimportable."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CORE = REPO / "addon" / "core"
BLENDER_ONLY = {"bpy", "bmesh", "mathutils", "gpu", "bpy_extras", "bl_math", "idprop",
                "freestyle", "aud", "bgl", "blf", "imbuf"}


def _imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
        elif (isinstance(node, ast.Call) and getattr(node.func, "id", "") == "__import__"
              and node.args and isinstance(node.args[0], ast.Constant)):
            roots.add(str(node.args[0].value).split(".")[0])
    return roots


def test_core_sources_do_not_import_blender_modules():
    files = sorted(CORE.rglob("*.py"))
    assert files, f"no sources under {CORE}"
    offenders = {str(p.relative_to(REPO)): sorted(_imported_roots(p) & BLENDER_ONLY)
                 for p in files}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_core_sources_use_relative_imports_of_the_package():
    # `addon` is installed as bl_ext.user_default.pbgi.addon: absolute imports would break.
    bad = [str(p.relative_to(REPO)) for p in sorted(CORE.rglob("*.py"))
           if "addon" in _imported_roots(p)]
    assert bad == []


def test_core_imports_with_bpy_blocked():
    script = "\n".join([
        "import importlib, pkgutil, sys",
        f"for name in {sorted(BLENDER_ONLY)!r}:",
        "    sys.modules[name] = None  # any import of it raises ImportError",
        "import addon.core",
        "names = [m.name for m in pkgutil.walk_packages(addon.core.__path__, 'addon.core.')]",
        "for name in names:",
        "    importlib.import_module(name)",
        "print(len(names))",
    ])
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout.strip().splitlines()[-1]) >= 5
