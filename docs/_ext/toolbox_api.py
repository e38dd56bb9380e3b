"""Sphinx helpers for the API reference (docs/api.rst).

``.. toolbox-reexports:: PACKAGE`` renders a table of the names a package's ``__all__`` brings in from its
submodules, each linked to the one place it is documented: the module that defines it (``obj.__module__``,
or for a constant the module whose source assigns it).  Objects are described once, where they live, so a
cross-reference such as ``:class:`~toolbox.errors.ModelError``` has exactly one target; the package page
still lists its whole public namespace.

A reference to a public path that is not where the object is described (``:func:`toolbox.learn```, the
re-export of ``toolbox.learning.learn.learn``; or ``ModelError`` in a module that imports it from
:mod:`toolbox.errors`) is resolved by importing it and pointing at its home (``missing-reference``): the same
object, so the same page.  A name that does not import stays unresolved, and nitpicky reports it.

Also: ``.. toolbox-constants:: MODULE`` documents the public constants a module assigns without a doc comment
(autodoc's ``:members:`` skips undocumented module data), so that every public name is on its page; a module
that a package shadows with a function of the same name (``toolbox.sysid.fit``) is documented as the module;
and a dataclass default made by ``default_factory`` is shown as ``...`` so that its signature parses.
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
    """(name, role, target) for each name of ``pkg.__all__`` defined in another module; (name, "value", repr) for
    a constant the package defines itself (``__version__``), which autodoc does not list."""
    mod = importlib.import_module(pkg)
    rows = []
    for name in getattr(mod, "__all__", ()):
        obj = getattr(mod, name)
        role = _role(obj)
        if role == "py:mod":
            target = obj.__name__
        elif role == "py:data":
            home = _home_of_constant(pkg, name, obj)
            if home is None:  # defined in the package itself (``toolbox.__version__``): its value
                rows.append((name, "value", repr(obj)))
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
            if role == "value":
                lines += [f"   * - ``{name}``", f"     - defined here: ``{target}``"]
                continue
            obj = importlib.import_module(target) if role == "py:mod" else None
            summary = _first_line(obj) if obj is not None else ""
            lines += [f"   * - ``{name}``", f"     - :{role}:`{target}`" + (f": {summary}" if summary else "")]
        container = nodes.container()
        self.state.nested_parse(StringList(lines, source=f"<reexports of {pkg}>"), self.content_offset, container)
        return container.children


def _lookup(path: str):
    """The object at dotted ``path`` (a module prefix, then attributes) and its home's dotted name, or None."""
    parts = path.split(".")
    if parts[0] != "toolbox":
        return None
    for i in range(len(parts), 0, -1):
        modname = ".".join(parts[:i])
        try:
            obj = importlib.import_module(modname)
        except ImportError:
            continue
        break
    else:
        return None
    home = obj.__name__
    for name in parts[i:]:
        parent, obj = obj, getattr(obj, name, _MISSING)
        if obj is _MISSING:
            return None
        if inspect.ismodule(obj):
            home = obj.__name__
        elif inspect.isclass(obj) or inspect.isroutine(obj):
            mod, qual = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
            if not (mod and qual) or "<" in qual:
                return None
            # a method of a re-exported class: the class's home and the method's name
            home = f"{mod}.{qual}" if inspect.ismodule(parent) or inspect.isclass(obj) else f"{home}.{name}"
        elif inspect.ismodule(parent):
            const_home = _home_of_constant(parent.__name__, name, obj) or parent.__name__
            home = f"{const_home}.{name}"
        else:
            home = f"{home}.{name}"
    return obj, home


_MISSING = object()


def _resolve_reexport(app, env, node, contnode):
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"].lstrip(".~")
    modname, clsname = node.get("py:module"), node.get("py:class")
    candidates = [target]
    if modname:
        candidates += [f"{modname}.{clsname}.{target}"] if clsname else []
        candidates.append(f"{modname}.{target}")
    py = env.domains["py"] if hasattr(env, "domains") else env.get_domain("py")
    for cand in candidates:
        found = _lookup(cand)
        if found is None or found[1] == cand and cand == target:
            continue
        home = found[1]
        resolved = py.resolve_xref(env, node["refdoc"], app.builder, node["reftype"], home, node, contnode)
        if resolved is not None:
            return resolved
    return None


def _prefer_modules(original):
    """autosummary reads ``toolbox.sysid.fit`` as the function ``fit`` that ``toolbox.sysid`` re-exports under its
    module's name (``from .fit import fit``); a listed toolbox name that is a module is documented as the module."""

    def import_by_name(name, *args, **kwargs):
        if name.startswith("toolbox."):
            try:
                mod = importlib.import_module(name)
            except ImportError:
                pass
            else:
                return mod, None, name
        return original(name, *args, **kwargs)

    return import_by_name


def undocumented_constants(modname: str) -> list[tuple[str, bool]]:
    """(name, short repr) of the public constants ``modname`` assigns at top level without a ``#:`` comment or a
    docstring: autodoc's ``:members:`` leaves those out (it documents module data only with a doc), so the
    module page names them explicitly."""
    from sphinx.pycode import ModuleAnalyzer

    mod = importlib.import_module(modname)
    documented = {name for ns, name in ModuleAnalyzer.for_module(modname).find_attr_docs() if ns == ""}
    source = inspect.getsource(mod)
    out = []
    for name, obj in vars(mod).items():
        if (name.startswith("_") or name in documented or name == "annotations" or inspect.ismodule(obj)
                or inspect.isclass(obj) or inspect.isroutine(obj)):
            continue
        if re.search(rf"^{re.escape(name)}\s*(:[^=\n]*)?=", source, re.M):
            out.append((name, len(repr(obj)) <= 100))
    return out


class ConstantsDirective(SphinxDirective):
    """``.. autodata::`` for each undocumented public constant of a module (nothing if it has none)."""

    required_arguments = 1

    def run(self):
        modname = self.arguments[0]
        consts = undocumented_constants(modname)
        if not consts:
            return []
        lines = [".. rubric:: Other constants", "", f".. currentmodule:: {modname}", ""]
        for name, short in consts:
            lines += [f".. autodata:: {name}"] + ([] if short else ["   :no-value:"]) + [""]
        container = nodes.container()
        self.state.nested_parse(StringList(lines, source=f"<constants of {modname}>"), self.content_offset,
                                container)
        return container.children


def _factory_defaults(app, what, name, obj, options, signature, return_annotation):
    """A dataclass field with ``default_factory`` shows its default as ``<factory>``, which is no Python
    expression: Sphinx then cannot parse the signature and splits it at every comma (``dict[str`` as a type).
    Shown as ``...`` (a default computed at construction), the signature parses and its types link."""
    if signature and "<factory>" in signature:
        return signature.replace("<factory>", "..."), return_annotation
    return None


def setup(app):
    import sphinx.ext.autosummary as autosummary

    autosummary._import_by_name = _prefer_modules(autosummary._import_by_name)
    app.add_directive("toolbox-reexports", ReexportsDirective)
    app.add_directive("toolbox-constants", ConstantsDirective)
    app.connect("missing-reference", _resolve_reexport)
    app.connect("autodoc-process-signature", _factory_defaults)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
