"""Sphinx helpers for the API reference (docs/api.md).

``.. toolbox-reexports:: PACKAGE`` renders a table of the names a package's ``__all__`` brings in from its
submodules, each linked to the one place it is documented: the module that defines it (``obj.__module__``,
or for a constant the module whose source assigns it).  Objects are described once, where they live, so a
cross-reference such as ``:class:`~toolbox.errors.ModelError``` has exactly one target; the package page
still lists its whole public namespace.
"""

from __future__ import annotations

import importlib
import inspect
import re
import sys

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective


def _role(obj) -> str:
    if inspect.isclass(obj):
        return "py:exc" if issubclass(obj, BaseException) else "py:class"
    if inspect.isroutine(obj):
        return "py:func"
    if inspect.ismodule(obj):
        return "py:mod"
    return "py:data"


def _first_line(obj) -> str:
    doc = inspect.getdoc(obj) if (inspect.isclass(obj) or inspect.isroutine(obj) or inspect.ismodule(obj)) else None
    line = (doc or "").strip().split("\n\n")[0].replace("\n", " ")
    return line.rstrip(".").strip()


def _home_of_constant(pkg: str, name: str, obj) -> str | None:
    """The ``toolbox`` module (not a package re-exporting it) whose source assigns ``name`` at top level."""
    pattern = re.compile(rf"^{re.escape(name)}\s*(:[^=]*)?=", re.M)
    for modname, mod in sorted(sys.modules.items()):
        if not modname.startswith("toolbox.") or modname == pkg or getattr(mod, name, None) is not obj:
            continue
        try:
            source = inspect.getsource(mod)
        except (OSError, TypeError):
            continue
        if pattern.search(source):
            return modname
    return None


def reexports(pkg: str) -> list[tuple[str, str, str]]:
    """(name, role, target) for each name of ``pkg.__all__`` defined in another module."""
    mod = importlib.import_module(pkg)
    rows = []
    for name in getattr(mod, "__all__", ()):
        obj = getattr(mod, name)
        role = _role(obj)
        if role == "py:mod":
            target = obj.__name__
        elif role == "py:data":
            home = _home_of_constant(pkg, name, obj)
            if home is None:  # defined in the package itself (``toolbox.__version__``): documented on its page
                continue
            target = f"{home}.{name}"
        else:
            if obj.__module__ == pkg:
                continue
            target = f"{obj.__module__}.{obj.__qualname__}"
        rows.append((name, role, target))
    return rows


class ReexportsDirective(SphinxDirective):
    """The table of a package's re-exported names (nothing if it has none)."""

    required_arguments = 1

    def run(self):
        pkg = self.arguments[0]
        rows = reexports(pkg)
        if not rows:
            return []
        lines = [
            ".. rubric:: Names re-exported here",
            "",
            f"``from {pkg} import NAME`` gives the object documented at its home module:",
            "",
            ".. list-table::",
            "   :header-rows: 1",
            "   :widths: 25 75",
            "",
            "   * - name",
            "     - documented at",
        ]
        for name, role, target in rows:
            obj = importlib.import_module(target) if role == "py:mod" else None
            summary = _first_line(obj) if obj is not None else ""
            lines += [f"   * - ``{name}``", f"     - :{role}:`{target}`" + (f": {summary}" if summary else "")]
        container = nodes.container()
        self.state.nested_parse(StringList(lines, source=f"<reexports of {pkg}>"), self.content_offset, container)
        return container.children


def setup(app):
    app.add_directive("toolbox-reexports", ReexportsDirective)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
