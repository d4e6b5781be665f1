"""No code asks a config's kind by its name: a controller, estimator or reference kind is chosen by
its registry and asked for its flags (docs/kinds.md). The test reads the source (ast) and refuses a
comparison of ``<x>.controller.type``, ``<x>.estimator.kind`` (or ``kind_name``) or
``<x>.reference.kind`` with any string, and of any ``<x>.kind`` / ``<x>.type`` (an attribute, a
mapping's ``["kind"]`` or ``.get("kind")``, or a variable named as the section it picks:
``estimator``, ``reference``, ``controller``) with the name of a registered kind, in ieap_rt/, drivers/
and tools/ alike, outside the kind's own module."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the attribute chains that name a config's kind
CHAINS = {("controller", "type"), ("estimator", "kind"), ("estimator", "kind_name"), ("reference", "kind")}


def _chain(node: ast.AST) -> tuple[str, str] | None:
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute):
        pair = (node.value.attr, node.attr)
        return pair if pair in CHAINS else None
    return None


#: a variable that holds a kind's name (a tool's loop over kinds); a bare ``kind`` is left out: in
#: ieap_rt.metrics and the tables it is a run's analysis (named as the reference kinds it analyses)
KIND_VARIABLES = {"estimator", "reference", "controller"}


def _names_a_kind(node: ast.AST) -> bool:
    """``<x>.kind``, ``<x>["kind"]``, ``<x>.get("kind")`` (or ``type``), or a variable named as a kind."""
    if isinstance(node, ast.Attribute):
        return node.attr in ("kind", "type")
    if isinstance(node, ast.Subscript):
        key = node.slice
        return isinstance(key, ast.Constant) and key.value in ("kind", "type")
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get" and node.args:
        key = node.args[0]
        return isinstance(key, ast.Constant) and key.value in ("kind", "type")
    return isinstance(node, ast.Name) and node.id in KIND_VARIABLES


def _is_name_literal(node: ast.AST) -> bool:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return True
    return isinstance(node, (ast.Tuple, ast.List, ast.Set)) and any(_is_name_literal(e) for e in node.elts)


def _names() -> set[str]:
    from ieap_rt.design import controllers as kinds, estimators
    from ieap_rt.references import reference_kind_names

    return {*kinds.kind_names(), *estimators.estimator_kind_names(), *reference_kind_names()}


def _literals(node: ast.AST) -> set[str]:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return {node.value}
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return set().union(*(_literals(e) for e in node.elts))
    return set()


def matches(source: str, names: set[str] = frozenset({"sine", "step", "observer"})) -> list[str]:
    """``line: code`` of each comparison of a kind's name with a string literal."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            named = set().union(*(_literals(s) for s in sides))
            by_chain = any(_chain(s) for s in sides) and any(_is_name_literal(s) for s in sides)
            by_attr = any(_names_a_kind(s) for s in sides) and named & names
            if by_chain or by_attr:
                out.append(f"{node.lineno}: {ast.unparse(node)}")
    return out


#: modules that own a kind (they may name it), and what else may compare a ``.kind`` with such a name
OWN = ("ieap_rt/references/", "ieap_rt/design/estimators/", "ieap_rt/design/controllers/pi.py", "ieap_rt/design/controllers/hinf.py",
       "ieap_rt/design/controllers/openloop.py", "ieap_rt/design/controllers/robust_structured.py")
#: a report row's ``kind`` is its run's analysis (ieap_rt.metrics.run_kind: step, sine, random, long,
#: constant), the paper's table it is compared with, named as the kinds whose runs it analyses
ALLOWED = ("ieap_rt/report/figures.py",)


def test_the_check_sees_a_match():
    assert matches("if cfg.reference.kind == 'sine':\n    pass\n") == ["1: cfg.reference.kind == 'sine'"]
    assert matches("x = cfg.estimator.kind in ('inverse', 'observer')\n")
    assert matches("if ref.kind == 'sine':\n    pass\n")
    assert not matches("x = cfg.reference.of_kind.holds_level\ny = sc.signal == 'sine'\n")
    # the forms tools/ used: a run file's definition, a mapping's get, a variable holding the kind's name
    assert matches("if ref['kind'] == 'sine':\n    pass\n")
    assert matches("if d.get('kind') == 'sine':\n    pass\n")
    assert matches("x = {} if estimator == 'observer' else {}\n")
    assert not matches("if part == 'step':\n    pass\n")  # a tool's own words are not kinds' names


@pytest.mark.parametrize("path", sorted([*(ROOT / "ieap_rt").rglob("*.py"), *(ROOT / "drivers").rglob("*.py"),
                                         *(ROOT / "tools").rglob("*.py")]),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_no_kind_is_asked_by_its_name(path: Path):
    where = str(path.relative_to(ROOT))
    if where.startswith(OWN) or where in ALLOWED:
        return
    found = matches(path.read_text(), _names())
    assert not found, f"{path.relative_to(ROOT)} asks a kind by its name (ask its flags): {'; '.join(found)}"
