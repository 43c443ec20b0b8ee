"""The tree is the architecture: every package is installed, every import (at any depth) and every
dotted entry point goes down the layers, and no module reaches itself through others."""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[1]
PKG = REPO / "oostraj_bench"
#: The folders installed as subpackages of ``oostraj_bench`` (``generators/`` -> ``oostraj_bench.generators``).
PLUGIN_FOLDERS = ("generators", "baselines")

#: The layers, lowest first; a module may import its own layer and those below it. The generators
#: and the baselines are layers of their own that the library reaches only by dotted names
#: resolved when used (never by an import statement, so that importing the library never
#: imports SUMO, highway-env or torch models).
LAYERS = ("infra", "geometry", "data", "datasets", "generators", "evaluation", "baselines", "board", "app")
#: The application layer: the package's top-level modules.
APP = {"cli", "cli_parser", "cli_checks", "migrate", "__init__"}
#: A dotted entry point in a string: ``package.module:attribute``.
ENTRY_POINT = re.compile(r"(?:oostraj_bench\.)?[a-z_][a-z0-9_]*(?:\.[a-z_][a-z0-9_]*)+:[A-Za-z_][A-Za-z0-9_]*")


def module_name(path: Path) -> str:
    """``oostraj_bench.x.y`` of a source file under the repository (plugin folders prefixed)."""
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[0] in PLUGIN_FOLDERS:
        parts.insert(0, "oostraj_bench")
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(module: str) -> str | None:
    """The layer of ``oostraj_bench.X...`` (None outside the package)."""
    parts = module.split(".")
    if parts[0] in PLUGIN_FOLDERS:
        parts.insert(0, "oostraj_bench")
    if parts[0] != "oostraj_bench":
        return None
    if len(parts) == 1 or parts[1] in APP:
        return "app"
    return parts[1] if parts[1] in LAYERS else None


def source_files() -> list[Path]:
    """Every module of the package and of the plugin folders."""
    return sorted([*PKG.rglob("*.py"), *(p for f in PLUGIN_FOLDERS for p in (REPO / f).rglob("*.py"))])


MODULES = {module_name(p): p for p in source_files()}


def _owner(dotted: str) -> str | None:
    """The package module that ``dotted`` (a module or ``module.attribute``) names, if any."""
    if dotted.split(".")[0] in PLUGIN_FOLDERS:
        dotted = "oostraj_bench." + dotted
    while dotted and dotted not in MODULES:
        dotted = dotted.rpartition(".")[0]
    return dotted or None


def references(path: Path) -> list[tuple[int, str, str, str]]:
    """Every import (module scope or inside a function) and every dotted entry point in a string of
    ``path``: (line, "import" or "entry point", as written, the package module it names)."""
    return scan(path.read_text(encoding="utf-8"), module_name(path), path.name == "__init__.py")


def scan(text: str, me: str, is_package: bool = False) -> list[tuple[int, str, str, str]]:
    """:func:`references` of source ``text`` read as module ``me``."""
    package = me if is_package else me.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([node.module] if node.module else []))
            for alias in node.names:
                target = _owner(f"{base}.{alias.name}") if f"{base}.{alias.name}" in MODULES else _owner(base)
                if target:
                    out.append((node.lineno, "import", base, target))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, "import", a.name, t) for a in node.names if (t := _owner(a.name))]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and ENTRY_POINT.fullmatch(node.value):
            mod = node.value.split(":")[0]
            if mod.split(".")[0] in ("oostraj_bench", *PLUGIN_FOLDERS):
                out.append((node.lineno, "entry point", node.value, _owner(mod) or ""))
    return [r for r in out if r[3] != me]


def _graph() -> dict[str, set[str]]:
    return {m: {t for *_, t in references(p) if t} for m, p in MODULES.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in graph:
                    continue
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    x = stack.pop()
                    on.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_every_package_is_installed() -> None:
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(REPO).parts) for p in PKG.rglob("__init__.py")}
    assert found - {"oostraj_bench"} <= listed and "oostraj_bench" in listed, sorted(found - listed)
    assert {"oostraj_bench.generators", "oostraj_bench.baselines"} <= listed


def test_imports_and_entry_points_only_go_down_the_layers() -> None:
    bad = []
    for mod, path in MODULES.items():
        own = layer(mod)
        for line, kind, written, target in references(path):
            rel = path.relative_to(REPO)
            if kind == "entry point" and not target:
                bad.append(f"{rel}:{line}: entry point {written!r} names no module of the package")
                continue
            theirs = layer(target)
            if own is None or theirs is None:
                continue
            if kind == "import" and theirs in PLUGIN_FOLDERS and own not in PLUGIN_FOLDERS:
                bad.append(f"{rel}:{line}: imports {written} (the library reaches the {theirs} by dotted name only)")
            elif LAYERS.index(theirs) > LAYERS.index(own):
                bad.append(f"{rel}:{line}: {own} {kind} {written} points up to {theirs}")
    assert not bad, "\n".join(bad)


def test_no_module_reaches_itself_through_others() -> None:
    found = cycles(_graph())
    assert not found, "import circles:\n" + "\n".join(" <-> ".join(c) for c in found)


@pytest.mark.parametrize("planted", ["function-scope import", "entry point"])
def test_the_scan_sees_circles_inside_functions_and_in_entry_points(planted: str) -> None:
    """The scan is not a module-level grep: a low module that reaches a higher one through an
    import inside a function, or through a dotted entry point in a string, is flagged and closes
    a circle."""
    low = "oostraj_bench.infra.errors"
    high, text = {"function-scope import": ("oostraj_bench.board.rows", "def f():\n    from oostraj_bench.board.rows import Row\n"),
                  "entry point": ("oostraj_bench.generators.pipeline", "PRODUCER = 'generators.pipeline:generate'\n")}[planted]
    refs = scan(MODULES[low].read_text(encoding="utf-8") + text, low)
    assert any(t == high for *_, t in refs)
    graph = _graph()
    graph[low] |= {t for *_, t in refs}
    assert any(low in c and high in c for c in cycles(graph))


def test_the_generators_and_baselines_use_the_library_by_its_layers() -> None:
    """They import ``oostraj_bench.<layer>...``, never a flat module path from before the layers."""
    flat = {"camera", "windows", "schema", "storage", "harness", "metrics", "protocol", "tasks", "noise", "config",
            "errors", "atomic", "scoring", "results", "reference", "leaderboard", "plan"}
    bad = []
    for folder in (*PLUGIN_FOLDERS, "benchmarks"):
        for path in sorted((REPO / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                mods = ([node.module] if isinstance(node, ast.ImportFrom) and node.module and not node.level
                        else [a.name for a in node.names] if isinstance(node, ast.Import) else [])
                for mod in mods:
                    parts = mod.split(".")
                    if parts[0] == "oostraj_bench" and len(parts) > 1 and parts[1] in flat:
                        bad.append(f"{path.relative_to(REPO)}:{node.lineno}: {mod}")
                    if parts[0] in PLUGIN_FOLDERS:
                        bad.append(f"{path.relative_to(REPO)}:{node.lineno}: {mod} (installed as oostraj_bench.{parts[0]})")
    assert not bad, "\n".join(bad)
