"""The package's layers point one way.

- The analysis (``metrics``, ``stats``, ``attempt_log``, every ``report``
  module) imports neither pybullet, the simulator, the planner nor torch when
  it is imported: a lab analysing its own CSVs needs none of them.
- ``policies`` never import the simulator or the perception (the cache
  policy's matcher is injected), anywhere in their code.
- Nothing imports ``sfo_repro.cli`` (the command line sits on top).
- The package's imports have no cycle, lazy ones included.
- No import points up the layer stack (:data:`LAYERS`), lazy ones included:
  whatever runs the simulator to make a shipped input lives in
  ``sfo_repro.studies``, above the packages whose inputs it makes.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import sfo_repro

PKG = Path(sfo_repro.__file__).parent
HEAVY = ("pybullet", "sfo_repro.sim", "sfo_repro.planner", "torch")


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()

#: The layer stack, bottom first: a module may import its own layer and those
#: below, never one above. A package is one name (``sfo_repro.sim`` holds every
#: ``sfo_repro.sim.*``); a module not listed fails :func:`test_every_module_has_a_layer`.
LAYERS = (
    ("__init__", "errors", "rng", "paths", "progress", "records", "grippers", "workcell", "jit", "paper", "portable", "contact",
     "crops"),
    ("environments", "variants", "timing", "provenance"),
    ("objects", "policies", "metrics", "stats", "attempt_log"),
    ("sim", "planner"),
    ("perception",),
    ("episode", "agent"),
    ("run",),
    ("experiments", "studies"),
    ("report", "bench", "notebook_params"),
    ("reproduce",),
    ("cli", "__main__"),
)


def _layer(module: str) -> int | None:
    parts = module.split(".")
    top = parts[1] if len(parts) > 1 else "__init__"
    for i, names in enumerate(LAYERS):
        if top in names:
            return i
    return None
ANALYSIS = ["sfo_repro.metrics", "sfo_repro.stats", "sfo_repro.attempt_log"] + sorted(
    m for m in MODULES if m == "sfo_repro.report" or m.startswith("sfo_repro.report."))


def _runtime_nodes(tree: ast.Module):
    """Every node of a module except those under ``if TYPE_CHECKING:`` (which import nothing at run time)."""
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            todo.extend(node.orelse)
            continue
        yield node
        todo.extend(ast.iter_child_nodes(node))


def _imports(path: Path, *, top_level_only: bool) -> set[str]:
    """Absolute names of the sfo_repro (and heavy) modules a file imports
    (``top_level_only``: at import time; else anywhere, lazy imports included)."""
    tree = ast.parse(path.read_text())
    name = ".".join(path.relative_to(PKG.parent).with_suffix("").parts)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    nodes = [n for n in tree.body if not isinstance(n, ast.If)] if top_level_only else list(_runtime_nodes(tree))
    found = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            subs = {f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in MODULES}
            # `from pkg import submodule` depends on the submodule; on the package only for other names
            found |= subs if len(subs) == len(node.names) else subs | {mod}
    return found


@pytest.mark.parametrize("module", ANALYSIS)
def test_analysis_imports_no_simulator_planner_or_torch(module):
    code = (f"import sys, {module}; bad = [m for m in {HEAVY!r} if m in sys.modules]; "
            "print(','.join(bad)); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, f"importing {module} loads {res.stdout.strip()} {res.stderr[-500:]}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("sfo_repro.policies")))
def test_policies_import_no_simulator_and_no_perception(module):
    bad = {m for m in _imports(MODULES[module], top_level_only=False)
           if m.split(".")[:2] in (["sfo_repro", "sim"], ["sfo_repro", "perception"]) or m == "pybullet"}
    assert not bad, f"{module} imports {sorted(bad)}"


def test_nothing_imports_the_command_line():
    offenders = {}
    for name, path in MODULES.items():
        if name.startswith("sfo_repro.cli") or name == "sfo_repro.__main__":
            continue
        bad = {m for m in _imports(path, top_level_only=False) if m.startswith("sfo_repro.cli")}
        if bad:
            offenders[name] = sorted(bad)
    assert not offenders


def test_imports_have_no_cycle():
    """No cycle, lazy imports included: a cycle that works only because one
    side imports inside a function is still two modules that need each other."""
    graph = {name: {m for m in _imports(path, top_level_only=False) if m in MODULES and m != name}
             for name, path in MODULES.items()}
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_every_module_has_a_layer():
    assert not [m for m in MODULES if _layer(m) is None]


def test_no_import_points_up_the_layers():
    """A low package that needs a higher one (``objects`` running the
    simulator, ``planner`` running trials) makes every change to the higher
    one a change to the lower: lazy imports count, since they are the same need."""
    upward = sorted(f"{name} -> {m}" for name, path in MODULES.items()
                    for m in _imports(path, top_level_only=False)
                    if m in MODULES and _layer(m) > _layer(name))
    assert not upward, f"{len(upward)} imports point up: {upward}"
