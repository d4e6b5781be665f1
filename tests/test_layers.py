"""The package's layers import only downwards (every import in the source, lazy ones included).

    top        cli, the other commands, anything not named below
    runner     the run's orchestration (forks the loop and the writer, supervises), and view/: the
               live page and the control socket that the supervisor starts beside them
    loop       rt/ and the driver plugins | recorder  datalog/   (siblings: neither imports the other)
    base       config, errors, materials, models, uncertainty, experiment schema, references, metrics, design
    shm        the shared ring and its statistics (imports nothing of ieap_rt)

The test reads the import statements (ast), so it also sees imports inside functions and under
``TYPE_CHECKING``, which an import-time check would miss.

Besides the layers, no two modules may import each other, directly or around a circle (a strongly
connected component of the import graph of ieap_rt and its drivers, function-level imports and
imports under ``if TYPE_CHECKING:`` included: such an import never runs, but a circle it closes is
still two modules that each need the other's names; the type belongs in the lower one, or a
Protocol there says what it reads, as ``ieap_rt.design.controllers.ExperimentTerms`` does).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# group -> the groups it may import (besides itself)
MAY_IMPORT = {
    "shm": set(),
    "base": {"shm"},
    "loop": {"shm", "base"},
    "recorder": {"shm", "base"},
    "runner": {"loop", "recorder", "shm", "base"},
    "top": {"runner", "loop", "recorder", "shm", "base"},
}
BASE = (
    "ieap_rt",  # the package itself (__version__)
    "ieap_rt.errors",
    "ieap_rt.outputs",  # writing output files without destroying what is in their place
    "ieap_rt.config",
    "ieap_rt.registry",  # the kinds' registries (controller, estimator, reference)
    "ieap_rt.materials",
    "ieap_rt.inputcurve",  # the material's optional static input curve (materials.py reads it)
    "ieap_rt.models",
    "ieap_rt.uncertainty",  # the model-uncertainty set (beside models)
    "ieap_rt.experiment_config",
    "ieap_rt.rig",  # the rig file schema (experiment_config.py loads it)
    "ieap_rt.references",
    "ieap_rt.metrics",
    "ieap_rt.design",
)


def group(module: str) -> str:
    """The layer of a module of ieap_rt (dotted name)."""

    def under(prefix: str) -> bool:
        return module == prefix or module.startswith(prefix + ".")

    if under("ieap_rt.shm"):
        return "shm"
    if under("ieap_rt.rt") or under("ieap_rt.drivers"):
        return "loop"
    if under("ieap_rt.datalog"):
        return "recorder"
    if under("ieap_rt.runner") or under("ieap_rt.view"):
        return "runner"
    if module == "ieap_rt" or any(under(b) for b in BASE[1:]):
        return "base"
    return "top"


def modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the installed layout (drivers/ is ieap_rt.drivers)."""
    out = {}
    for pkg, where in (("ieap_rt", ROOT / "ieap_rt"), ("ieap_rt.drivers", ROOT / "drivers")):
        for path in sorted(where.rglob("*.py")):
            parts = list(path.relative_to(where).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([pkg, *parts])] = path
    return out


def imports_of(module: str, path: Path) -> set[str]:
    """The ieap_rt modules that ``module`` imports (absolute names, relative imports resolved);
    imports inside functions and under ``if TYPE_CHECKING:`` included."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            found.add(stem)
            # `from . import ring` imports a module, `from .ring import CH` a name: keep both guesses
            found.update(f"{stem}.{a.name}" for a in node.names)
    return {m for m in found if m == "ieap_rt" or m.startswith("ieap_rt.")}


def _known(name: str, mods: dict[str, Path]) -> str | None:
    """The module a dotted import target names (``ieap_rt.shm.ring.CH`` -> ``ieap_rt.shm.ring``)."""
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def test_the_layers_are_known():
    mods = modules()
    assert {"ieap_rt.shm.ring", "ieap_rt.rt.loop", "ieap_rt.datalog.writer", "ieap_rt.runner.run"} <= set(mods)
    assert group("ieap_rt.rt.loop") == "loop" and group("ieap_rt.datalog.writer") == "recorder"
    assert group("ieap_rt.drivers.sim") == "loop" and group("ieap_rt.cli") == "top"


@pytest.mark.parametrize("module", sorted(modules()))
def test_imports_point_only_downwards(module):
    mods = modules()
    mine = group(module)
    bad = []
    for target in sorted(imports_of(module, mods[module])):
        known = _known(target, mods)
        if known is None:
            continue
        theirs = group(known)
        if theirs != mine and theirs not in MAY_IMPORT[mine]:
            bad.append(f"{known} ({theirs})")
    assert not bad, f"{module} ({mine}) imports upwards or sideways: {', '.join(bad)}"


def test_the_checker_sees_a_sideways_import(tmp_path):
    """The rule itself can fail: a recorder module importing the loop is caught."""
    f = tmp_path / "writer.py"
    f.write_text("def f():\n    from ..rt.loop import build_loop\n")
    found = imports_of("ieap_rt.datalog.writer", f)
    assert "ieap_rt.rt.loop" in found
    assert group(_known("ieap_rt.rt.loop.build_loop", modules())) not in MAY_IMPORT["recorder"]


def import_graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the modules it imports, for types too (a package's ``__init__`` counts as a module)."""
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        targets = {_known(t, mods) for t in imports_of(name, path)}
        graph[name] = {t for t in targets if t is not None and t != name}
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    comp.append(top)
                    if top == node:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def _is_package_parent(a: str, b: str) -> bool:
    return b.startswith(a + ".")


def test_no_import_circle():
    """No module imports itself around a circle: an import order would then decide what works.

    A package's ``__init__`` that re-exports from its own submodules is the package, not a peer of
    them: its edges to its submodules are left out (a submodule importing the package's name and
    the package importing the submodule is Python's ordinary package structure).
    """
    mods = modules()
    graph = import_graph(mods)
    for a, targets in graph.items():
        graph[a] = {b for b in targets if not (_is_package_parent(a, b) or _is_package_parent(b, a))}
    found = circles(graph)
    assert not found, "import circles: " + "; ".join(" <-> ".join(c) for c in found)


def test_the_circle_check_catches_a_planted_circle(tmp_path):
    """The check can fail: two planted modules importing each other (one lazily) are one circle,
    and so are two closed by a TYPE_CHECKING import; an import that goes one way makes none."""
    (tmp_path / "a.py").write_text("from . import b\n")
    (tmp_path / "b.py").write_text("def f():\n    from .a import x\n")
    (tmp_path / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .d import y\n")
    (tmp_path / "d.py").write_text("from . import c\n")
    (tmp_path / "e.py").write_text("from . import a\n")
    planted = {f"ieap_rt.planted.{n}": tmp_path / f"{n}.py" for n in "abcde"}
    graph = import_graph(planted)
    assert circles(graph) == [["ieap_rt.planted.a", "ieap_rt.planted.b"], ["ieap_rt.planted.c", "ieap_rt.planted.d"]]
    # and a longer one through the real tree's names: x -> y -> z -> x
    assert circles({"x": {"y"}, "y": {"z"}, "z": {"x"}, "w": {"x"}}) == [["x", "y", "z"]]
