"""Architecture rules checked on the source: no import cycles, rclpy only under ``gem_occ_ros/ros/``, no file
pointing outside the repo.

The import graph is built with ``ast`` from every ``import`` and ``from ... import`` of ``gem_occ_ros`` and
``msg_adapters``, wherever it stands: at module level, inside functions (a lazy import is still a dependency,
and hiding a cycle in a function body only moves the failure to run time) and under ``if TYPE_CHECKING:``
(a type-level dependency is a layering dependency too: a protocol or record that two modules share belongs
below both, not behind ``TYPE_CHECKING``). ``importlib.import_module("literal")`` counts as an import.

Importing ``a.b.c`` also runs ``a/__init__`` and ``a/b/__init__``: the importing module depends on those
packages as well, except the ones it lives in (they are already being imported when it runs). So
``gem_occ_ros/__init__``'s lazy exports (``__getattr__`` importing ``gem_occ_ros.config`` on first use) make no
cycle: every module that imports them lives inside ``gem_occ_ros``.
"""

from __future__ import annotations

import ast
import itertools
import re
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("gem_occ_ros", "msg_adapters")

ROS_HOME = "gem_occ_ros.ros"
"""The one package that may import rclpy and ROS message packages."""

ROS_PREFIXES = ("rclpy", "rosidl_runtime_py", "launch", "launch_ros", "ament_index_python", "tf2_ros")
"""Top-level names of the ROS 2 client library and its runtime tools."""

ROS_MESSAGE_PACKAGES = (
    "builtin_interfaces",
    "diagnostic_msgs",
    "gem_occ_interfaces",
    "geometry_msgs",
    "nav_msgs",
    "sensor_msgs",
    "std_msgs",
    "std_srvs",
    "tf2_msgs",
    "visualization_msgs",
)
"""ROS 2 message packages (their Python modules come from a ROS 2 installation, not from PyPI)."""

ROS_ALLOW: dict[str, str] = {
    "gem_occ_ros.demo": "`gem-occ demo` runs the live node and queries it over ROS 2 (lazy, inside the command)",
    "gem_occ_ros.bench.node": "`gem-occ bench node` measures the live node over ROS 2 (lazy, inside the command)",
    "gem_occ_ros.bag.play": "`gem-occ play` publishes a bag into the live ROS 2 graph (lazy, when a player starts)",
}
"""Modules outside ``gem_occ_ros/ros/`` allowed to import ROS 2, each with the reason. Each imports it inside a
function only, so that the module (and ``gem-occ --help``) imports without ROS 2; the test checks that too.
``msg_adapters`` names no ROS package in an import statement: its builders look message classes up by their ROS
name at call time (``msg_type=None``), which is what it is for."""


@dataclass(frozen=True)
class Import:
    """One import statement: the module names it loads, where it stands, and whether at module level."""

    targets: tuple[str, ...]
    line: int
    top_level: bool


def module_files() -> dict[str, Path]:
    """Dotted module name -> source file, for every module of ``PACKAGES``."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _is_package(name: str, files: dict[str, Path]) -> bool:
    path = files.get(name)
    return path is not None and path.name == "__init__.py"


def _resolve_relative(module: str, level: int, name: str | None, files: dict[str, Path]) -> str:
    base = module.split(".")
    if not _is_package(module, files):
        base = base[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join([*base, name] if name else base)


def _function_ranges(tree: ast.AST) -> list[tuple[int, int]]:
    return [
        (node.lineno, node.end_lineno or node.lineno)
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
    ]


def imports_of(module: str, files: dict[str, Path]) -> Iterator[Import]:
    """Every import of ``module``, anywhere in its file, with relative names resolved."""
    tree = ast.parse(files[module].read_text(), filename=str(files[module]))
    functions = _function_ranges(tree)

    def top_level(line: int) -> bool:
        return not any(a <= line <= b for a, b in functions)

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield Import(tuple(a.name for a in node.names), node.lineno, top_level(node.lineno))
        elif isinstance(node, ast.ImportFrom):
            base = _resolve_relative(module, node.level, node.module, files) if node.level else node.module or ""
            # `from pkg import submodule` loads the submodule; `from mod import name` loads mod only.
            subs = tuple(f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in files)
            yield Import((base, *subs), node.lineno, top_level(node.lineno))
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute | ast.Name)
            and (node.func.attr if isinstance(node.func, ast.Attribute) else node.func.id) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            yield Import((node.args[0].value,), node.lineno, top_level(node.lineno))


def _loaded(module: str, target: str, files: dict[str, Path]) -> set[str]:
    """Project modules that importing ``target`` from ``module`` runs: the target and its packages, less the
    packages ``module`` lives in."""
    parts = target.split(".")
    own = {".".join(module.split(".")[:i]) for i in range(1, module.count(".") + 1)}
    if _is_package(module, files):
        own.add(module)
    names = {".".join(parts[:i]) for i in range(1, len(parts) + 1)}
    return {n for n in names if n in files and n not in own and n != module}


def import_graph(files: dict[str, Path] | None = None) -> dict[str, dict[str, int]]:
    """module -> {imported project module: line of the first import that loads it}."""
    files = files or module_files()
    graph: dict[str, dict[str, int]] = {m: {} for m in files}
    for module in files:
        for imp in imports_of(module, files):
            for target in imp.targets:
                for dep in _loaded(module, target, files):
                    graph[module].setdefault(dep, imp.line)
    return graph


def find_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (Tarjan), each as a closed path."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph[v]:
                components.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [_cycle_in(comp, graph) for comp in components]


def _cycle_in(component: list[str], graph: dict[str, dict[str, int]]) -> list[str]:
    members = set(component)
    start = component[0]
    # Breadth-first from start back to start inside the component gives a shortest cycle through it.
    prev: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v]):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(prev[path[-1]])
                    return [*reversed(path), start]
                if w in members and w not in prev:
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    return [start, start]


def format_cycle(cycle: list[str], graph: dict[str, dict[str, int]], files: dict[str, Path]) -> str:
    steps = [f"  {a} -> {b}  ({files[a].relative_to(REPO)}:{graph[a][b]})" for a, b in itertools.pairwise(cycle)]
    return "\n".join(steps)


def test_no_import_cycles():
    files = module_files()
    graph = import_graph(files)
    cycles = find_cycles(graph)
    report = "\n\n".join(format_cycle(c, graph, files) for c in cycles)
    assert not cycles, f"{len(cycles)} import cycle(s) among the project's modules:\n{report}"


def _is_ros(name: str) -> bool:
    top = name.split(".")[0]
    return top in ROS_PREFIXES or top in ROS_MESSAGE_PACKAGES


def ros_imports(files: dict[str, Path]) -> dict[str, list[Import]]:
    """Module -> its imports of rclpy or ROS message packages, for modules outside ``ROS_HOME``."""
    out: dict[str, list[Import]] = {}
    for module in files:
        if module == ROS_HOME or module.startswith(f"{ROS_HOME}."):
            continue
        found = [i for i in imports_of(module, files) if any(_is_ros(t) for t in i.targets)]
        if found:
            out[module] = found
    return out


def test_ros_imported_only_under_ros_package():
    files = module_files()
    found = ros_imports(files)
    outside = {m: imps for m, imps in found.items() if m not in ROS_ALLOW}
    lines = [
        f"  {files[m].relative_to(REPO)}:{i.line} imports {', '.join(i.targets)}" for m, v in outside.items() for i in v
    ]
    assert not outside, "rclpy / ROS message imports outside gem_occ_ros/ros/ (move them, or allow them in " + (
        "ROS_ALLOW with the reason and in CONTRIBUTING.md):\n" + "\n".join(lines)
    )
    eager = [
        f"  {files[m].relative_to(REPO)}:{i.line} imports {', '.join(i.targets)} at module level"
        for m, v in found.items()
        for i in v
        if i.top_level
    ]
    assert not eager, "allowed ROS imports must stay inside functions (the module imports without ROS 2):\n" + (
        "\n".join(eager)
    )


def test_ros_allow_list_is_current():
    found = ros_imports(module_files())
    stale = sorted(set(ROS_ALLOW) - set(found))
    assert not stale, f"ROS_ALLOW names modules that no longer import ROS 2 (remove them here and in the docs): {stale}"


def test_ros_allow_list_matches_the_written_rule():
    text = (REPO / "CONTRIBUTING.md").read_text() + (REPO / "docs" / "DEVELOPING.md").read_text()
    missing = [m for m in ROS_ALLOW if f"`{files_path(m)}`" not in text]
    assert not missing, f"the rclpy rule in CONTRIBUTING.md / docs/DEVELOPING.md does not name: {missing}"


def files_path(module: str) -> str:
    return module_files()[module].relative_to(REPO).as_posix()


# --- references that point outside the repo ---------------------------------------------------------------

OUTSIDE = re.compile(r"\.\./shared|/work/shared|\bCONTRACT\.md")
"""What points outside the repo: the shared folder beside the checkout, and the contract kept there (the repo's
own copy is ``docs/interfaces.md``)."""

OUTSIDE_ALLOW: dict[str, str] = {
    "test/conftest.py": "the `realdata` fixture: the one place that finds the shared real data beside the checkout "
    "(too large for the repo), skipping where it is absent",
}
"""Files allowed to name a path outside the repo, each with the reason."""

_BACKTICKED_PATH = re.compile(r"`([A-Za-z0-9_.\-/]+/[A-Za-z0-9_.\-]+\.(?:md|py|yaml|yml|json|toml|msg|srv|txt|xml))`")
_TEXT_SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".txt", ".cfg", ".msg", ".srv", ".xml"}


def tracked_files() -> list[str]:
    """Paths (relative, posix) of the files git tracks."""
    out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    return [p for p in out.split("\0") if p and (REPO / p).is_file()]


def _exists(ref: str, source: str, tracked: list[str]) -> bool:
    ref = ref.removeprefix("./")
    if (REPO / ref).exists() or (REPO / source).parent.joinpath(ref).exists():
        return True
    # Paths inside a package are often written from the package (`core/config.py` for gem_occ_ros/core/config.py).
    return any(t.endswith(f"/{ref}") for t in tracked)


def _generated(ref: str) -> bool:
    # Paths the code writes (outputs) or that stand for a user's file rather than one of ours.
    return ref.startswith(("out/", "maps/", "DIR/", "/", "~", "path/to/")) or "{" in ref or "*" in ref


def dangling_references(root: Path = REPO, tracked: list[str] | None = None) -> list[str]:
    """``file:line: why`` for each reference to a path outside the repo or to a backticked path that is not in it."""
    tracked = tracked if tracked is not None else tracked_files()
    me = Path(__file__).resolve().relative_to(REPO).as_posix()
    found = []
    for rel in tracked:
        if rel == me or Path(rel).suffix not in _TEXT_SUFFIXES or (root / rel).stat().st_size > 1_000_000:
            continue
        for n, line in enumerate((root / rel).read_text(errors="replace").splitlines(), 1):
            if OUTSIDE.search(line) and rel not in OUTSIDE_ALLOW:
                found.append(f"{rel}:{n}: points outside the repo: {line.strip()[:100]}")
            for ref in _BACKTICKED_PATH.findall(line):
                if not _generated(ref) and not _exists(ref, rel, tracked):
                    found.append(f"{rel}:{n}: `{ref}` is not in the repo")
    return found


def test_no_file_points_outside_the_repo():
    found = dangling_references()
    assert not found, "references to files that are not in the repo:\n" + "\n".join(found)


def test_outside_allow_list_is_current():
    stale = [f for f in OUTSIDE_ALLOW if not OUTSIDE.search((REPO / f).read_text())]
    assert not stale, f"OUTSIDE_ALLOW names files that point nowhere outside any more: {stale}"


# --- the checks themselves catch what they should ----------------------------------------------------------


def test_cycle_finder_reports_a_cycle_with_its_lines():
    graph = {"a": {"b": 3}, "b": {"c": 5}, "c": {"a": 7}, "d": {"a": 1}}
    assert find_cycles(graph) == [["a", "b", "c", "a"]]
    assert find_cycles({"a": {"b": 1}, "b": {}}) == []


@pytest.mark.parametrize(
    ("module", "source", "expected"),
    [
        ("gem_occ_ros.bag.reader", "from . import typestore", {"gem_occ_ros.bag.typestore"}),
        ("gem_occ_ros.bag.reader", "from .typestore import BagTypes", {"gem_occ_ros.bag.typestore"}),
        ("gem_occ_ros.bag.reader", "from ..errors import DataError", {"gem_occ_ros.errors"}),
        (
            "gem_occ_ros.bag.reader",
            "from gem_occ_ros.core import config",
            {"gem_occ_ros.core", "gem_occ_ros.core.config"},
        ),
        ("gem_occ_ros.bag.reader", "def f():\n    import gem_occ_ros.units", {"gem_occ_ros.units"}),
        (
            "gem_occ_ros.bag.reader",
            "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from gem_occ_ros.labels import NUM_CLASSES",
            {"gem_occ_ros.labels"},
        ),
        ("gem_occ_ros.bag", "from .reader import BagReader", {"gem_occ_ros.bag.reader"}),
    ],
)
def test_imports_are_resolved(module, source, expected, tmp_path):
    files = dict(module_files())
    fake = tmp_path / ("__init__.py" if _is_package(module, files) else "m.py")
    fake.write_text(source)
    files[module] = fake
    deps = set()
    for imp in imports_of(module, files):
        for t in imp.targets:
            deps |= _loaded(module, t, files)
    assert deps == expected


def test_map_kernels_release_the_gil():
    """The node's queries and callbacks run Python beside the worker's kernels (docs/node-performance.md): every
    compiled kernel of the core and the hierarchy that is called on its own (not inlined) releases the GIL."""
    held = []
    for path in sorted((REPO / "gem_occ_ros" / "core").glob("*.py")) + sorted(
        (REPO / "gem_occ_ros" / "hierarchy").glob("*.py")
    ):
        for lineno, line in enumerate(path.read_text().splitlines(), 1):
            s = line.strip()
            if s.startswith(("@nb.njit", "@numba.njit")) and "inline=" not in s and "nogil=True" not in s:
                held.append(f"{path.relative_to(REPO)}:{lineno}: {s}")
    assert not held, "kernels holding the GIL:\n" + "\n".join(held)
