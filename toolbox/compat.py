"""Module paths from before the subpackages (issue 27): each keeps working until 1.0, with a DeprecationWarning.

``import toolbox.loop`` (or ``from toolbox.loop import ...``) gives the module now at ``toolbox.core.loop``
itself, not a copy: the same objects, so a monkeypatch or an ``isinstance`` check still holds.  A finder on
``sys.meta_path``, installed by ``toolbox/__init__.py``, answers for the old names only; nothing else is
looked up through it.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

__all__ = ["MOVED", "REMOVED_IN"]

#: The release in which the old paths go.
REMOVED_IN = "1.0"
_CORE = ("schema", "registry", "systems", "signals", "filters", "blocks", "loop", "cache", "procs", "trust",
         "memory", "metrics")
_PARTS = ("plant", "nonlinear", "feedforward", "basis", "vpm", "estimators", "dob", "ilc")
_MVPM = ("blocks", "diagnostics", "model", "qp", "settings")
#: old module path -> where it lives now
MOVED: dict[str, str] = {
    **{f"toolbox.{m}": f"toolbox.core.{m}" for m in _CORE},
    **{f"toolbox.{m}": f"toolbox.parts.{m}" for m in _PARTS},
    "toolbox.mvpm": "toolbox.parts.mvpm",
    **{f"toolbox.mvpm.{m}": f"toolbox.parts.mvpm.{m}" for m in _MVPM},
    **{f"toolbox.{m}": f"toolbox.assembly.{m}" for m in ("methods", "assemble")},
    **{f"toolbox.{m}": f"toolbox.run.{m}" for m in ("simulate", "trials", "basis_ilc", "sweep", "output",
                                                    "plotting")},
}


class _Alias(importlib.abc.Loader):
    def __init__(self, old: str, new: str) -> None:
        self.old, self.new = old, new

    def create_module(self, spec):
        warnings.warn(f"{self.old} moved to {self.new}; the old path goes in {REMOVED_IN}", DeprecationWarning,
                      stacklevel=2)
        return importlib.import_module(self.new)

    def exec_module(self, module) -> None:   # the module is the new one, already executed
        pass


class _MovedFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        new = MOVED.get(fullname)
        if new is None:
            return None
        return importlib.util.spec_from_loader(fullname, _Alias(fullname, new))


def install() -> None:
    """Put the finder first on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _MovedFinder())
