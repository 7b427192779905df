"""Dependencies point one way: the import graph of the installed package has no cycle and no upward import.

Every `import` and `from ... import` of every module counts, at module level or inside a function
(a lazy import is still a dependency), read from the installed package's source with `ast`; only
those under `if TYPE_CHECKING:` do not: they name a type for the checker and run nothing.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

# Lowest first: a module may import its own layer and those before it.
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    (
        "foundation",
        (
            "pickfsm",
            "pickfsm.types",
            "pickfsm.protocols",
            "pickfsm.params",
            "pickfsm.safeio",
            "pickfsm.depthpng",
            "pickfsm.yamlfile",
            "pickfsm.yamledit",
            "pickfsm.signals",
            "pickfsm.registry",
        ),
    ),
    ("engine", ("pickfsm.engine",)),
    (
        "components",
        (
            "pickfsm.config",
            "pickfsm.build",
            "pickfsm.perception",
            "pickfsm.proprioception",
            "pickfsm.fusion",
            "pickfsm.selection",
            "pickfsm.planning",
            "pickfsm.tracking",
            "pickfsm.detection",
            "pickfsm.calibration",
            "pickfsm.recording",
        ),
    ),
    ("states", ("pickfsm.states",)),
    ("backends", ("pickfsm.backends",)),
    # Workflows and commands (pickfsm.log is the CLI's console logger): a package's `cli` module
    # belongs here wherever it lives.
    (
        "application",
        ("pickfsm.mission", "pickfsm.campaign", "pickfsm.replay", "pickfsm.datasets", "pickfsm.cli", "pickfsm.cliutil"),
    ),
]
APPLICATION = ("pickfsm.entry", "pickfsm.__main__", "pickfsm.log")

# Edges that break a rule, each with why it stands; the test fails when one of them is gone too,
# so this list only shrinks.
KNOWN: dict[tuple[str, str], str] = {}


def _package_modules() -> dict[str, Path]:
    modules: dict[str, Path] = {}
    for package in ("pickfsm", "pickfsm.states", "pickfsm.backends"):
        root = Path(importlib.import_module(package).__path__[0])
        for path in root.rglob("*.py"):
            parts = path.relative_to(root).with_suffix("").parts
            parts = parts[:-1] if parts[-1] == "__init__" else parts
            name = ".".join((package, *parts))
            if package == "pickfsm" and parts[:1] in (("states",), ("backends",)):
                continue  # an editable install maps these two packages elsewhere
            modules[name] = path
    return modules


def _imported(module: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The package modules `module` imports (a `from p import name` counts `p.name` if it is a module)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    tree = ast.parse(path.read_text(), str(path))
    typing_only = {
        id(inner)
        for block in ast.walk(tree)
        if isinstance(block, ast.If) and ast.unparse(block.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")
        for stmt in block.body
        for inner in ast.walk(stmt)
    }
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            names = [base, *(f"{base}.{alias.name}" for alias in node.names)]
        else:
            continue
        found.update(n for n in names if n in known)
    found.discard(module)
    return found


def _layer(module: str) -> int:
    if module in APPLICATION or module.endswith(".cli"):
        return len(LAYERS) - 1
    best = None
    for index, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and (best is None or len(prefix) > best[1]):
                best = (index, len(prefix))
    if best is None:
        raise AssertionError(f"{module} is in no layer: add it to LAYERS")
    return best[0]


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = _package_modules()
    return {name: _imported(name, path, modules) for name, path in modules.items()}


def _violations(graph: dict[str, set[str]]) -> dict[tuple[str, str], str]:
    found: dict[tuple[str, str], str] = {}
    for module, deps in graph.items():
        for dep in deps:
            if _layer(dep) > _layer(module):
                found[(module, dep)] = f"{LAYERS[_layer(module)][0]} imports {LAYERS[_layer(dep)][0]}"
            elif dep.startswith("pickfsm.backends") and not module.startswith("pickfsm.backends"):
                found[(module, dep)] = "a backend reached without the registry"
    return found


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    cycles.append(sorted(component))
    return cycles


def test_the_graph_covers_the_whole_package(graph):
    assert {"pickfsm.engine.machine", "pickfsm.states.pick_place", "pickfsm.backends.fake.world"} <= set(graph)
    assert "pickfsm.registry" in graph["pickfsm.config"]
    assert "pickfsm.states" in graph["pickfsm.mission"]  # the mission is above the states it runs


def test_no_module_imports_a_higher_layer_or_a_backend_directly(graph):
    found = _violations(graph)
    new = {edge: why for edge, why in found.items() if edge not in KNOWN}
    assert new == {}, "\n".join(f"{a} -> {b}: {why}" for (a, b), why in sorted(new.items()))
    fixed = set(KNOWN) - set(found)
    assert not fixed, f"no longer violations, drop them from KNOWN: {sorted(fixed)}"


def test_no_import_cycle(graph):
    assert _cycles(graph) == []


def test_the_checks_find_what_they_look_for():
    toy = {
        "pickfsm.types": set(),
        "pickfsm.engine.machine": {"pickfsm.types", "pickfsm.states.pick_place"},
        "pickfsm.log": {"pickfsm.engine.machine"},
        "pickfsm.states.pick_place": {"pickfsm.engine.machine"},
        "pickfsm.mission": {"pickfsm.backends.fake"},
        "pickfsm.backends.fake": {"pickfsm.types"},
        "pickfsm.tracking.cli": {"pickfsm.mission"},
    }
    assert _violations(toy) == {
        ("pickfsm.engine.machine", "pickfsm.states.pick_place"): "engine imports states",
        ("pickfsm.mission", "pickfsm.backends.fake"): "a backend reached without the registry",
    }
    assert _cycles(toy) == [["pickfsm.engine.machine", "pickfsm.states.pick_place"]]


def test_lazy_imports_count_and_type_checking_imports_do_not(tmp_path):
    source = tmp_path / "mission.py"
    source.write_text(
        "from typing import TYPE_CHECKING\n"
        "from . import types\n"
        "if TYPE_CHECKING:\n"
        "    from pickfsm.states import pick_place\n"
        "def run():\n"
        "    from pickfsm.backends import fake\n"
    )
    known = dict.fromkeys(["pickfsm.types", "pickfsm.states.pick_place", "pickfsm.backends.fake"], source)
    assert _imported("pickfsm.mission", source, known) == {"pickfsm.types", "pickfsm.backends.fake"}
