"""The codebase's shape (issue 13): no import circle inside `addon/`, no module above 500
lines, nothing in the engine or the tests pointing at files outside the repository."""

from __future__ import annotations

import ast
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ADDON = REPO / "addon"
MAX_LINES = 500


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Modules of `addon` that `path` imports, at any depth (lazy imports are edges too)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package
            for _ in range(max(node.level - 1, 0)):
                base = base.rpartition(".")[0]
            target = node.module or ""
            if node.level:
                target = f"{base}.{target}" if target else base
            found.add(target)
            found.update(f"{target}.{a.name}" for a in node.names)
    return {m for m in found if m.startswith("addon")}


def test_no_import_circle_inside_addon():
    modules = {_module_name(p): p for p in ADDON.rglob("*.py")}
    graph = {m: {i for i in _imports(p) if i in modules and i != m} for m, p in modules.items()}
    # A package's __init__ importing its own submodules is how packages work, not a circle.
    for m in graph:
        graph[m] = {i for i in graph[m] if not m.startswith(i + ".")}
    state: dict[str, int] = {}
    circles = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                circles.append(path[path.index(n):] + [n] if n in path else [m, n])
            elif n not in state:
                visit(n, path + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)


def test_no_module_above_500_lines():
    long = {str(p.relative_to(REPO)): n for p in ADDON.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules above {MAX_LINES} lines: {long}"


def test_nothing_points_outside_the_repository():
    """Code, kernels, scripts, tests and the repository's own documents cite docs/ of this
    repository, never ../shared or the design notes of another tree."""
    pattern = re.compile(r"\.\./shared|ALGORITHM\.md|INTERFACE\.md|/work/shared")
    hits = []
    files = [p for folder in ("addon", "kernels", "tests", "docs", "tools")
             for p in (REPO / folder).rglob("*")]
    files += [REPO / n for n in ("README.md", "DEVELOPERS.md", "BENCHMARKS.md", "Makefile")]
    for p in files:
        if p.suffix in {".py", ".cl", ".h", ".sh", ".md", ""} and p.is_file() \
                and p != Path(__file__):
            for k, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
                if pattern.search(line):
                    hits.append(f"{p.relative_to(REPO)}:{k}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_the_engine_reads_no_environment():
    """Process-wide settings reach addon/core through functions (set_default_device,
    set_fault_injection, set_kernel_cache_dir) that the edges call; the core itself never
    reads os.environ (issue 13)."""
    hits = [f"{p.relative_to(REPO)}:{k}" for p in (ADDON / "core").rglob("*.py")
            for k, line in enumerate(p.read_text().splitlines(), 1)
            if re.search(r"os\.environ|getenv\(", line)]
    assert not hits, hits
