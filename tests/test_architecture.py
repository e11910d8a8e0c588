"""The architecture, read from the source: layers that only look down, no cycles, no private
cross-module imports, short modules, and no file that points outside the repository.

Every ``.py`` under ``planner/`` (the library) and ``cli/`` (the command line, installed as the
package ``microbot``) is parsed with :mod:`ast`; imports inside functions count the same as
module-level ones, and relative imports are resolved against the importing module. The layer order is the one the
README's layout section states (bottom to top)::

    0  planner.errors, planner.util
    1  planner.config
    2  planner.geometry
    3  planner.sim
    4  planner.global_planner | planner.local      (never import each other)
    5  planner.hierarchy
    6  planner.survey | planner.train | planner.live | planner.horizon   (never import each other)
    7  planner.evaluation
    8  planner.io
    9  microbot (the Typer app)

A module may import from its own package or from a lower layer only.
"""

from __future__ import annotations

import ast
import subprocess
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Folder of the repository → the package it installs as (pyproject.toml's package-dir): modules
# are named as they are imported, so an import of ``microbot.common`` finds ``cli/common.py``.
SOURCE_ROOTS = {"planner": "planner", "cli": "microbot"}
MAX_LINES = 600

# The library's sub-packages by layer; ``microbot`` (if the library is ever renamed or wrapped)
# reads with the same table.
LAYER_OF_PACKAGE = {
    "errors": 0,
    "util": 0,
    "config": 1,
    "geometry": 2,
    "sim": 3,
    "global_planner": 4,
    "local": 4,
    "hierarchy": 5,
    "survey": 6,
    "train": 6,
    "live": 6,
    "horizon": 6,
    "evaluation": 7,
    "io": 8,
}
CLI_LAYER = 9

# Built by concatenation so this file does not match its own check.
OUTSIDE_POINTERS = ("SPEC" + " §", "SPEC" + ".md", ".." + "/shared")
POINTER_SCOPES = ("planner", "cli", "tests", "benchmarks", "docs", "README.md")


@dataclass(frozen=True)
class Import:
    """One imported target as the importer wrote it, resolved to an absolute dotted name."""

    importer: str
    target: str          # absolute module (or module.attribute) name
    names: tuple[str, ...]  # the names taken by ``from target import names`` (empty for ``import``)
    line: int


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    parts[0] = SOURCE_ROOTS[parts[0]]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@lru_cache(maxsize=1)
def source_files() -> dict[str, Path]:
    """Module name → file, for every ``.py`` of the project's own packages."""
    files = {}
    for root in SOURCE_ROOTS:
        base = ROOT / root
        if not base.is_dir():
            continue
        for path in sorted(base.rglob("*.py")):
            if ".venv" in path.parts or "__pycache__" in path.parts:
                continue
            files[_module_name(path)] = path
    return files


def _is_package(module: str) -> bool:
    return source_files()[module].name == "__init__.py"


def _resolve(importer: str, level: int, module: str | None) -> str:
    """The absolute name of ``from {'.' * level}{module} import …`` written in ``importer``."""
    if level == 0:
        return module or ""
    base = importer.split(".")
    if not _is_package(importer):
        base = base[:-1]  # a plain module's level 1 is its own package
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


@lru_cache(maxsize=1)
def all_imports() -> tuple[Import, ...]:
    found = []
    for module, path in source_files().items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):  # walks function bodies too
            if isinstance(node, ast.Import):
                for alias in node.names:
                    found.append(Import(module, alias.name, (), node.lineno))
            elif isinstance(node, ast.ImportFrom):
                target = _resolve(module, node.level, node.module)
                names = tuple(alias.name for alias in node.names)
                found.append(Import(module, target, names, node.lineno))
    return tuple(found)


def _own(name: str) -> str | None:
    """The project module a dotted name lives in (longest known prefix), or None if foreign."""
    modules = source_files()
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        candidate = ".".join(parts[:end])
        if candidate in modules:
            return candidate
    return None


def _imported_modules(imp: Import) -> list[str]:
    """The project modules one import statement loads (submodules named by ``from`` included)."""
    targets = []
    if imp.names:
        for name in imp.names:
            sub = f"{imp.target}.{name}"
            if sub in source_files():
                targets.append(sub)
            elif (own := _own(imp.target)) is not None:
                targets.append(own)
    elif (own := _own(imp.target)) is not None:
        targets.append(own)
    return list(dict.fromkeys(targets))


def _package_key(module: str) -> tuple[str, int] | None:
    """(package, layer) of a module: ``planner.global_planner.lattice`` → (``planner.global_planner``, 4)."""
    parts = module.split(".")
    if parts[0] == "microbot":
        return "microbot", CLI_LAYER
    if parts[0] == "planner" and len(parts) > 1 and parts[1] in LAYER_OF_PACKAGE:
        return ".".join(parts[:2]), LAYER_OF_PACKAGE[parts[1]]
    return None  # the bare top-level package (version string only)


def import_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {module: set() for module in source_files()}
    for imp in all_imports():
        for target in _imported_modules(imp):
            if target != imp.importer:
                graph[imp.importer].add(target)
    return graph


def test_the_scan_sees_the_project():
    modules = source_files()
    assert "planner.hierarchy" in modules and "microbot.main" in modules
    unknown = sorted(m for m in modules if _package_key(m) is None and m not in SOURCE_ROOTS.values())
    assert not unknown, f"modules outside every layer (add them to the layer table): {unknown}"
    # A function-level import is seen: the scan must find more than the module-level ones.
    assert len(all_imports()) > len(modules)


def test_layers_only_look_down():
    wrong = []
    for imp in all_imports():
        here = _package_key(imp.importer)
        for target in _imported_modules(imp):
            there = _package_key(target)
            if here is None or there is None or here[0] == there[0]:
                continue
            if there[1] >= here[1]:
                how = "upward" if there[1] > here[1] else "sideways"
                wrong.append(
                    f"{imp.importer} (layer {here[1]}) → {target} (layer {there[1]}), "
                    f"{how}, {source_files()[imp.importer].relative_to(ROOT)}:{imp.line}"
                )
    assert not wrong, "imports against the layer order:\n  " + "\n  ".join(sorted(set(wrong)))


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (as a closed path) through every strongly connected component larger than one."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    counter = 0

    def connect(v: str) -> None:  # Tarjan; the graph is small enough for recursion
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(component)

    for v in sorted(graph):
        if v not in index:
            connect(v)

    cycles = []
    for component in components:
        members = set(component)
        start = min(component)
        # Breadth-first from start back to start inside the component: the shortest cycle.
        parent: dict[str, str] = {}
        frontier = [start]
        closing = None
        while frontier and closing is None:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v] & members):
                    if w == start:
                        closing = v
                        break
                    if w not in parent:
                        parent[w] = v
                        nxt.append(w)
                if closing is not None:
                    break
            frontier = nxt
        path = [start]
        v = closing
        while v is not None and v != start:
            path.append(v)
            v = parent.get(v)
        cycles.append([start] + path[:0:-1] + [start])
    return cycles


def test_no_import_cycles():
    cycles = _cycles(import_graph())
    assert not cycles, "import cycles:\n  " + "\n  ".join(" → ".join(c) for c in cycles)


def test_cycle_finder_finds_a_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_private_names_cross_modules():
    wrong = []
    for imp in all_imports():
        for name in imp.names:
            if _private(name) and f"{imp.target}.{name}" not in source_files():
                wrong.append(f"{imp.importer} imports {imp.target}.{name} (line {imp.line})")
        for part in imp.target.split(".")[1:]:
            if _private(part) and _own(imp.target) is not None:
                wrong.append(f"{imp.importer} imports private module {imp.target} (line {imp.line})")
    # ``module._name`` through a module bound by an import counts the same.
    for module, path in source_files().items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        bound: dict[str, str] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if _own(alias.name) == alias.name:
                        bound[alias.asname or alias.name] = alias.name
            elif isinstance(node, ast.ImportFrom):
                target = _resolve(module, node.level, node.module)
                for alias in node.names:
                    if f"{target}.{alias.name}" in source_files():
                        bound[alias.asname or alias.name] = f"{target}.{alias.name}"
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in bound and _private(node.attr)
                    and bound[node.value.id] != module):
                wrong.append(f"{module} uses {bound[node.value.id]}.{node.attr} (line {node.lineno})")
    assert not wrong, "private names used from another module:\n  " + "\n  ".join(sorted(set(wrong)))


def test_modules_are_short():
    long = []
    for module, path in source_files().items():
        lines = len(path.read_text(encoding="utf-8").splitlines())
        if lines > MAX_LINES:
            long.append(f"{path.relative_to(ROOT)}: {lines} lines")
    assert not long, f"modules over {MAX_LINES} lines (split them by concern):\n  " + "\n  ".join(long)


def _tracked_files() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z", "--", *POINTER_SCOPES],
            cwd=ROOT, capture_output=True, check=True, timeout=30,
        ).stdout
        files = [ROOT / p for p in out.decode().split("\0") if p]
    except (OSError, subprocess.SubprocessError):  # an unpacked copy without git
        files = []
        for scope in POINTER_SCOPES:
            path = ROOT / scope
            files += [path] if path.is_file() else [p for p in path.rglob("*") if p.is_file()]
    return [p for p in files if p.is_file() and "__pycache__" not in p.parts]


def test_no_file_points_outside_the_repository():
    wrong = []
    for path in _tracked_files():
        data = path.read_bytes()
        if b"\0" in data:
            continue  # binary (weights, pictures)
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            continue
        for number, line in enumerate(text.splitlines(), start=1):
            for pointer in OUTSIDE_POINTERS:
                if pointer in line:
                    wrong.append(f"{path.relative_to(ROOT)}:{number}: {pointer!r}")
    assert not wrong, (
        f"{len(wrong)} references to files outside the repository:\n  " + "\n  ".join(wrong[:60])
        + ("\n  …" if len(wrong) > 60 else "")
    )


def test_relative_imports_resolve_against_the_importer():
    # A plain module's "." is its own package; a package's "." is itself.
    assert _resolve("planner.geometry.world", 1, "rbc") == "planner.geometry.rbc"
    assert _resolve("planner.geometry.world", 2, "sim.flow") == "planner.sim.flow"
    assert _resolve("planner.geometry", 1, "rbc") == "planner.geometry.rbc"
    assert _resolve("planner.geometry.world", 1, None) == "planner.geometry"
    assert _resolve("planner.geometry.world", 0, "numpy") == "numpy"
