"""Run-time defaults, in one documented table (python-control's ``config.defaults`` is the model).

``defaults["compiled"]``
    Whether :func:`toolbox.simulate` runs the loop as generated C when a call does not say.
    ``None`` (the default): compiled, unless ``VPMFF_COMPILED=0`` is in the environment at the call
    (read then, so that sweep worker processes, which inherit the environment, follow the parent).
    Each loop structure is compiled once and cached on disk (:func:`toolbox.core.loop.compile_loops`);
    without a C compiler the CasADi VM runs, with one :class:`toolbox.core.loop.CompilerWarning`.  The
    two give the same numbers (bit for bit on x86_64; tests/test_codegen.py bounds them at 1e-12).
``defaults["loop_cache_size"]``
    How many loop structures :mod:`toolbox.core.loop` keeps built (least recently used first out).
``defaults["allow_imports"]``
    Modules a data file may name code in (``"module:function"``), besides the plugins and
    ``VPMFF_ALLOW_IMPORTS`` (:mod:`toolbox.core.trust`; the CLI's ``--allow-import``).
``defaults["allowed_dirs"]``
    Folders outside a data file's own from which it may name files, besides ``VPMFF_ALLOW_FILES``
    (:mod:`toolbox.core.trust`; the CLI's ``--allow-files``).
``defaults["max_memory_mb"]``
    The most memory [MiB] one run may be estimated to need (:mod:`toolbox.core.memory`); ``None``: what the
    machine has available now, or ``VPMFF_MAX_MEMORY_MB`` (the CLI's ``--max-memory``).
``defaults["cache_max_mb"]``
    The bound on the compiled-loop folder on disk in MB (least recently loaded first out).  ``None``:
    ``VPMFF_CACHE_MAX_MB`` if set, else :data:`toolbox.core.cache.DEFAULT_MAX_MB`.

``defaults["progress"]``
    Whether work of more than about 2 s shows its progress on stderr (:mod:`toolbox.core.progress`).  ``None``
    (the default): yes, unless ``VPMFF_QUIET=1`` is in the environment (the CLI's ``--quiet`` sets both).

Change them for a block of code with :func:`use` (``with toolbox.config.use(compiled=True): ...``),
which is what the CLI's ``--compiled`` does, or set an entry for the session.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

__all__ = ["defaults", "use", "compiled_default"]

#: The run-time defaults, by key (module docstring: what each means).
defaults: dict[str, Any] = {"compiled": None, "loop_cache_size": 512, "allow_imports": (), "allowed_dirs": (),
                            "max_memory_mb": None, "cache_max_mb": None, "progress": None}
_KNOWN = tuple(defaults)


@contextlib.contextmanager
def use(**values: Any) -> Iterator[None]:
    """Set entries of :data:`defaults` inside a ``with`` block; restored after it."""
    unknown = [k for k in values if k not in _KNOWN]
    if unknown:
        raise KeyError(f"config: unknown default {unknown[0]!r}; expected one of {', '.join(_KNOWN)}")
    for k in ("allow_imports", "allowed_dirs"):
        if k in values:
            v = values[k]
            if isinstance(v, (str, bytes)) or not all(isinstance(x, (str, os.PathLike)) for x in v):
                raise TypeError(f"config: {k} = {v!r}; expected a list of names")
            values[k] = tuple(str(x) for x in v)
    if "progress" in values and values["progress"] not in (None, True, False):
        raise TypeError(f"config: progress = {values['progress']!r}; expected True, False or None")
    saved = {k: defaults[k] for k in values}
    defaults.update(values)
    try:
        yield
    finally:
        defaults.update(saved)


def compiled_default() -> bool:
    """``defaults["compiled"]``, or where that is None, True unless ``VPMFF_COMPILED=0`` in the environment now."""
    value = defaults["compiled"]
    if value is None:
        return os.environ.get("VPMFF_COMPILED", "") != "0"
    return bool(value)
