"""Trust boundaries: what a data file (a scenario, sweep or design spec) may make the toolbox do.

A data file is treated as received from someone else.  Two rules follow, and docs/trust.md states them
for users:

**No code from data.**  A ``"package.module:function"`` value (``[plant.params] ode`` and ``output``, or any
later key of that shape) never causes an import by itself.  The module is imported only if it is already
trusted:

* loaded as a plugin (``--plugin``, ``VPMFF_PLUGINS``, an entry point: :func:`toolbox.core.registry.load_plugins`);
* allowed by ``--allow-import MODULE`` (repeatable), ``VPMFF_ALLOW_IMPORTS`` (comma-separated), or
  ``toolbox.config.use(allow_imports=[...])``;
* the module of a function passed directly in Python (``"ode": my_function``): the caller already holds it.

Allowing a module allows its submodules (``mypkg`` allows ``mypkg.odes``), never its parent.  Otherwise
:class:`~toolbox.errors.UntrustedImportError` says how to trust the module, and nothing is imported.  The rule
is about data, not the import path: the toolbox never edits ``sys.path`` (``--plugin mymod`` from the current
folder keeps working).  The value's shape is checked first, and the attribute must be a plain Python function
(``inspect.isfunction``: not a builtin such as ``os.system``, a class or a callable object) before it is called.
Validation (building a :class:`~toolbox.scenario.Scenario`, ``python -m toolbox show``) checks the shape only
and imports nothing; the import happens when the loop is built, through :func:`import_function`.

**Files where the user put them.**  A file a data file names (a table's ``file``, a sweep's ``base``, a design
spec's scenarios) is resolved against that data file's folder, and a path that leaves it (absolute, ``..``, or
a symbolic link pointing out) is refused with :class:`~toolbox.errors.UntrustedPathError` unless it lies under a
folder the user allowed: ``--allow-files DIR`` (repeatable), ``VPMFF_ALLOW_FILES`` (``os.pathsep``-separated),
or ``toolbox.config.use(allowed_dirs=[...])``.  Paths the toolbox builds itself are not data and are not
checked; a scenario built in Python from a dict (no file, so no folder) resolves its tables against the current
folder and is the caller's own (not checked).

Worker processes (a sweep's local pool, Dask) get the same settings through :func:`settings` / :func:`apply`,
as they get the plugins.
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from .. import config
from ..errors import ScenarioTypeError, UntrustedImportError, UntrustedPathError
from .registry import loaded_plugins

__all__ = ["FUNCTION_PATH", "allowed_dirs", "allowed_imports", "apply", "check_function_path", "check_path",
           "fragment", "import_function", "is_trusted", "require_scenario", "require_trusted", "settings",
           "trust_callable", "untrusted"]

#: The shape of a ``"package.module:function"`` value: dotted identifiers, one colon, one identifier.
FUNCTION_PATH = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*")
#: Modules of functions handed over in Python in this process (trusted: the caller holds the function).
_CALLER: list[str] = []


def _env_list(name: str, sep: str) -> list[str]:
    return [s.strip() for s in os.environ.get(name, "").split(sep) if s.strip()]


def allowed_imports() -> tuple[str, ...]:
    """Every trusted module: plugins, ``config.defaults["allow_imports"]``, ``VPMFF_ALLOW_IMPORTS`` and the
    modules of functions passed in Python (read now, so a ``config.use`` block or a worker's environment counts)."""
    return tuple(dict.fromkeys([*loaded_plugins(), *config.defaults["allow_imports"],
                                *_env_list("VPMFF_ALLOW_IMPORTS", ","), *_CALLER]))


def allowed_dirs() -> tuple[Path, ...]:
    """Folders outside a data file's own from which it may name files (``config.defaults["allowed_dirs"]`` and
    ``VPMFF_ALLOW_FILES``), resolved."""
    dirs = [*config.defaults["allowed_dirs"], *_env_list("VPMFF_ALLOW_FILES", os.pathsep)]
    return tuple(dict.fromkeys(Path(d).expanduser().resolve() for d in dirs))


def is_trusted(module: str) -> bool:
    """Whether ``module`` is trusted: it or a package above it is in :func:`allowed_imports`."""
    return any(module == m or module.startswith(m + ".") for m in allowed_imports())


def check_function_path(path: Any, where: str) -> tuple[str, str]:
    """``(module, name)`` of a ``"package.module:function"`` value, checked for shape only (nothing imported)."""
    if not isinstance(path, str) or not FUNCTION_PATH.fullmatch(path):
        raise ScenarioTypeError(f"{where} = {fragment(path)}: expected 'package.module:function' (dotted "
                                "identifiers, one colon, a function name)")
    module, name = path.split(":")
    return module, name


def require_trusted(path: str, where: str) -> tuple[str, str]:
    """:func:`check_function_path`, then refuse a module that is not trusted (nothing imported)."""
    module, name = check_function_path(path, where)
    if not is_trusted(module):
        top = module.split(".")[0]
        raise UntrustedImportError(
            f"{where} = {path!r}: the data file names code in module {module!r}, which is not trusted, so it was "
            f"not imported; if you trust it, pass --allow-import {top} (or set VPMFF_ALLOW_IMPORTS={top}, or "
            f"toolbox.config.use(allow_imports=[{top!r}]) in Python), or load it as a plugin (--plugin {module})")
    return module, name


def import_function(path: str, where: str) -> Callable:
    """The plain Python function that ``"package.module:function"`` names, imported only if its module is trusted.

    Raises
    ------
    ScenarioTypeError
        The value is not of that shape, or the attribute is not a plain Python function.
    UntrustedImportError
        The module is not trusted (nothing was imported).
    ScenarioKeyError
        The module or the attribute does not exist.
    """
    from ..errors import ScenarioKeyError

    module, name = require_trusted(path, where)
    try:
        fn = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ScenarioKeyError(f"{where} = {path!r}: cannot import it ({exc})") from None
    if not inspect.isfunction(fn):
        raise ScenarioTypeError(f"{where} = {path!r}: expected a plain Python function (def), got "
                                f"{type(fn).__name__}")
    return fn


def untrusted(scenario) -> list[tuple[str, str]]:
    """The (key, ``"module:function"``) pairs of a scenario whose modules are not trusted (nothing imported)."""
    out = []
    for where, path in scenario.imports():
        module, _ = check_function_path(path, where)
        if not is_trusted(module):
            out.append((where, path))
    return out


def require_scenario(scenario) -> None:
    """Refuse a scenario that names code in an untrusted module (:class:`UntrustedImportError`), before any run:
    a sweep or a design spec checks its scenarios with this up front."""
    for where, path in scenario.imports():
        require_trusted(path, where)


def trust_callable(fn: Callable) -> None:
    """Trust the module of a function the caller handed over in Python (and pass it on to workers)."""
    module = getattr(fn, "__module__", None)
    if isinstance(module, str) and module not in _CALLER:
        _CALLER.append(module)


def check_path(name: Any, folder: Path, where: str) -> Path:
    """The file ``name`` (as a data file in ``folder`` wrote it) resolved against ``folder``; refused if it
    leaves ``folder`` (absolute, ``..``, a link pointing out) and lies under no allowed folder."""
    if not isinstance(name, (str, os.PathLike)) or not str(name):
        raise ScenarioTypeError(f"{where}: expected a file name (string), got {fragment(name)}")
    folder = Path(folder).resolve()
    path = (folder / Path(name)).resolve()
    if Path(name).is_absolute() or not path.is_relative_to(folder):
        if not any(path.is_relative_to(d) for d in allowed_dirs()):
            raise UntrustedPathError(
                f"{where} = {fragment(str(name))}: the file lies outside the data file's folder {str(folder)!r}, "
                "so it was not read; expected a path inside that folder, or allow its folder with --allow-files "
                "DIR (VPMFF_ALLOW_FILES, or toolbox.config.use(allowed_dirs=[...]) in Python)")
    return path


def settings() -> dict[str, list[str]]:
    """What a worker process needs to trust what this process trusts (plain data, picklable)."""
    return {"allow_imports": list(allowed_imports()), "allowed_dirs": [str(d) for d in allowed_dirs()]}


def apply(values: Mapping[str, Sequence[str]] | None) -> None:
    """In a worker: trust what :func:`settings` recorded in the parent (the plugins are loaded separately)."""
    if not values:
        return
    config.defaults["allow_imports"] = tuple(dict.fromkeys([*config.defaults["allow_imports"],
                                                            *values.get("allow_imports", ())]))
    config.defaults["allowed_dirs"] = tuple(dict.fromkeys([*config.defaults["allowed_dirs"],
                                                           *values.get("allowed_dirs", ())]))


def fragment(value: Any, limit: int = 40) -> str:
    """At most ``limit`` characters of a value, escaped (a message never quotes a whole line of a file back)."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."
