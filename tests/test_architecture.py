"""The package's shape (issue 15): no import cycles, counting imports made inside functions, and no module
but the method grammar that compares feedforward names as strings (the rest asks toolbox.core.registry)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "toolbox"
#: The one module allowed to read feedforward names (the grammar of method names, toolbox/assembly/methods.py).
GRAMMAR = "toolbox.assembly.methods"
_DISPATCH = re.compile(r"""feedforward\s*(==|!=|in\s*\(|not\s+in\s*\()\s*['"(]""")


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
