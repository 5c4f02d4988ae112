"""pytest plugin: collect the repository root as a plain folder, not as a Python package.

Blender requires an ``__init__.py`` at the root of the extension, which makes the repository root
look like a package to pytest. pytest would then import that file (as a package named after the
checkout folder) before the first test, which imports ``addon`` a second time under another name
and pulls bpy into every test process, including the ones that check ``addon.core`` never imports
bpy. Loaded from ``pyproject.toml`` (``addopts = "-p tools.pytest_root_dir"``).

Test folders must not contain ``__init__.py`` files either: pytest would again walk up from them
into the root package. Without them, pytest's default import mode puts each test's folder on
``sys.path`` (so ``import scenes`` works from ``tests/blender``), and test file base names must be
unique across ``tests/``.
"""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.hookimpl(tryfirst=True)
def pytest_collect_directory(path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    if path == parent.config.rootpath:
        return pytest.Dir.from_parent(parent, path=path)
    return None
