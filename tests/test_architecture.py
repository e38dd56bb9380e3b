"""The package's shape (issues 15 and 27): no import cycles, counting imports made inside functions; no module
but the method grammar that compares feedforward names as strings (the rest asks toolbox.core.registry); no
module over MAX_MODULE_LINES, few functions over MAX_FUNCTION_LINES, an import chain between the top-level
modules and subpackages of at most MAX_IMPORT_LEVELS, and no private name imported from another module."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "toolbox"
#: The one module allowed to read feedforward names (the grammar of method names, toolbox/assembly/methods.py).
GRAMMAR = "toolbox.assembly.methods"
_DISPATCH = re.compile(r"""feedforward\s*(==|!=|in\s*\(|not\s+in\s*\()\s*['"(]""")
#: A module longer than this is split along its concepts (issue 27).
MAX_MODULE_LINES = 600
#: Modules allowed over MAX_MODULE_LINES (path relative to the repository): none.
LONG_MODULES_ALLOWED: set[str] = set()
#: A function longer than this (``def`` to its last line) is one of at most MAX_LONG_FUNCTIONS.
MAX_FUNCTION_LINES = 80
MAX_LONG_FUNCTIONS = 2
#: Functions not counted among the long ones (path, qualified name): none.
LONG_FUNCTIONS_ALLOWED: set[tuple[str, str]] = set()
#: The longest chain of imports between top-level modules and subpackages (/work/shared/tools/import_levels.py).
MAX_IMPORT_LEVELS = 10
#: Private names still imported from another module (path, name): none is to be added.
PRIVATE_IMPORTS_ALLOWED = {
    # the estimator engineer's (estimator capabilities, parts/vpm.py and parts/estimators.py): gone when that lands
    ("toolbox/parts/vpm.py", "_state_layout"),
}


def _modules() -> dict[str, Path]:
    out = {}
    for f in PKG.rglob("*.py"):
        rel = f.relative_to(PKG.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.parts[-1] == "__init__" else rel.parts
        out[".".join(parts)] = f
    return out


def _edges(mods: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the package's modules it imports, anywhere in its body (functions included)."""
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".") if is_pkg else name.split(".")[:-1]
                    base = base[:len(base) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in mods else mod for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                # a package's __init__ is where its submodules are gathered: an edge into it is not a cycle
                if t and t != name and t.startswith("toolbox") and mods[t].name != "__init__.py":
                    edges[name].add(t)
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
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
                out.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    """The check can fail: a -> b -> a is found, a -> b -> c is not."""
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": set()}) == [["a", "b"]]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_no_import_cycles_counting_imports_inside_functions():
    mods = _modules()
    edges = _edges(mods)
    assert "toolbox.assembly.assemble" in edges["toolbox.run.simulate"]
    assert "toolbox.assembly.assemble" in edges["toolbox.analysis.frequency"]
    assert "toolbox.run.simulate" not in edges["toolbox.analysis.frequency"]  # analysis does not run simulate
    assert _cycles(edges) == []


def test_feedforward_names_are_compared_in_the_grammar_only():
    offenders = sorted(m for m, f in _modules().items() if m != GRAMMAR and _DISPATCH.search(f.read_text()))
    assert offenders == []


def test_an_old_module_path_gives_the_same_module_with_a_deprecation_warning():
    """toolbox.compat: ``toolbox.loop`` is ``toolbox.core.loop`` itself (a monkeypatch through either holds)."""
    import importlib
    import importlib.util
    import sys
    import warnings

    import toolbox.core.loop
    from toolbox.compat import MOVED, REMOVED_IN

    assert MOVED["toolbox.loop"] == "toolbox.core.loop"
    sys.modules.pop("toolbox.loop", None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        old = importlib.import_module("toolbox.loop")
    assert old is toolbox.core.loop
    assert [str(w.message) for w in caught if w.category is DeprecationWarning] == [
        f"toolbox.loop moved to toolbox.core.loop; the old path goes in {REMOVED_IN}"]
    for old_name, new_name in MOVED.items():   # every entry names a module that exists
        assert importlib.util.find_spec(new_name) is not None, (old_name, new_name)


def _rel(path: Path) -> str:
    return path.relative_to(PKG.parent).as_posix()


def test_no_module_is_longer_than_the_bound():
    long = {_rel(f): n for f in PKG.rglob("*.py") if (n := len(f.read_text().splitlines())) > MAX_MODULE_LINES}
    assert set(long) <= LONG_MODULES_ALLOWED, {m: n for m, n in long.items() if m not in LONG_MODULES_ALLOWED}


def _functions(tree: ast.AST, prefix: str = ""):
    """(qualified name, lines from ``def`` to its end) of every function, methods and nested ones included."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            name = f"{prefix}{node.name}"
            if not isinstance(node, ast.ClassDef):
                yield name, node.end_lineno - node.lineno + 1
            yield from _functions(node, name + ".")
        else:
            yield from _functions(node, prefix)


def test_functions_are_short_but_a_few():
    """At most MAX_LONG_FUNCTIONS functions over MAX_FUNCTION_LINES (those of LONG_FUNCTIONS_ALLOWED not counted)."""
    long = sorted((_rel(f), name, n) for f in PKG.rglob("*.py") for name, n in _functions(ast.parse(f.read_text()))
                  if n > MAX_FUNCTION_LINES)
    counted = [x for x in long if x[:2] not in LONG_FUNCTIONS_ALLOWED]
    assert len(counted) <= MAX_LONG_FUNCTIONS, counted


def test_the_function_lengths_are_measured_def_to_end():
    tree = ast.parse("class A:\n    def f(self):\n        def g():\n            pass\n        return g\n")
    assert dict(_functions(tree)) == {"A.f": 4, "A.f.g": 2}


def _top_level_edges(root: Path = PKG) -> dict[str, set[str]]:
    """Top-level module or subpackage -> those it imports, anywhere in its files (a subpackage is one node; the
    package's __init__ and __main__ are not nodes), as /work/shared/tools/import_levels.py counts them."""
    top = root.name

    def node_of(path: Path) -> str:
        rel = path.relative_to(root).parts
        return rel[0] if len(rel) > 1 else rel[0][:-3]

    files: dict[str, list[Path]] = {}
    for f in root.rglob("*.py"):
        if node_of(f) not in ("__init__", "__main__"):
            files.setdefault(node_of(f), []).append(f)
    edges: dict[str, set[str]] = {n: set() for n in files}
    for n, paths in files.items():
        for f in paths:
            pkg = list(f.relative_to(root).parts[:-1])
            for node in ast.walk(ast.parse(f.read_text())):
                mods: list[str] = []
                if isinstance(node, ast.ImportFrom):
                    if node.level:
                        base = pkg[:len(pkg) - (node.level - 1)] if node.level > 1 else pkg
                        m = base + (node.module.split(".") if node.module else [])
                    elif node.module and (node.module == top or node.module.startswith(top + ".")):
                        m = node.module.split(".")[1:]
                    else:
                        continue
                    mods = [".".join(m + [a.name]) for a in node.names] + [".".join(m)]
                elif isinstance(node, ast.Import):
                    mods = [a.name.split(".", 1)[1] for a in node.names if a.name.startswith(top + ".")]
                for m in mods:
                    first = m.split(".")[0] if m else ""
                    if first in files and first != n:
                        edges[n].add(first)
    return edges


def _longest_chain(edges: dict[str, set[str]]) -> int:
    """The number of nodes on the longest import chain (a chain stops where it would come back to a node)."""
    def depth(n: str, seen: tuple[str, ...]) -> int:
        if n in seen:
            return 0
        return 1 + max((depth(m, seen + (n,)) for m in edges[n]), default=0)

    return max((depth(n, ()) for n in edges), default=0)


def test_the_chain_measure_counts_nodes():
    assert _longest_chain({"a": {"b"}, "b": {"c"}, "c": set()}) == 3
    assert _longest_chain({"a": {"b"}, "b": {"a"}}) == 2


def test_the_longest_import_chain_is_bounded():
    edges = _top_level_edges()
    assert {"core", "parts", "assembly", "analysis", "run", "studies", "scenario"} <= set(edges)
    assert "core" in edges["run"]   # imports inside the subpackages are counted as the subpackage's
    assert _longest_chain(edges) <= MAX_IMPORT_LEVELS


def _private_imports(path: Path) -> list[str]:
    """The private names (a leading underscore) that ``path`` imports from the package's other modules."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").split(".")[0] == PKG.name):
            out += [a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]
    return out


def test_the_private_import_scan_finds_one(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("from .a import _b, c\nfrom toolbox.x import _d as d\nfrom os import _exit\nfrom . import _e\n")
    assert _private_imports(f) == ["_b", "_d", "_e"]


def test_no_private_name_is_imported_from_another_module():
    found = {(_rel(f), name) for f in PKG.rglob("*.py") for name in _private_imports(f)}
    assert found <= PRIVATE_IMPORTS_ALLOWED, sorted(found - PRIVATE_IMPORTS_ALLOWED)


#: The scenario parser (issue 27): a loop over the registered tables, at most this many lines.
MAX_PARSER_LINES = 60


def test_the_scenario_is_data_and_its_parser_a_loop_over_the_tables():
    """scenario.py imports none of the analysis, the method grammar or the multi-parameter VPM (their checks
    are the validation step's: toolbox/assembly/validate.py), and Scenario.from_dict is at most 60 lines."""
    path = PKG / "scenario.py"
    edges = _edges(_modules())["toolbox.scenario"]
    banned = [e for e in edges if e.startswith(("toolbox.analysis", "toolbox.assembly", "toolbox.parts.mvpm",
                                                 "toolbox.run"))]
    assert banned == [], banned
    assert dict(_functions(ast.parse(path.read_text())))["Scenario.from_dict"] <= MAX_PARSER_LINES
