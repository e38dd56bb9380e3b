"""The tables of a scenario file, each declared by the part that owns it (issue 27).

A :class:`Section` is one top-level table of a scenario (``[plant]``, ``[controller]``, ``[method]``,
``[bf]``, a plugin feedforward's own table...): how to read it into a frozen value, how to write that value back
(byte for byte what :meth:`toolbox.scenario.Scenario.to_dict` wrote before sections existed), and the docs of its
keys.  :meth:`toolbox.scenario.Scenario.from_dict` is a loop over :func:`sections`; ``python -m toolbox schema``
prints them, so the schema reference cannot drift from the code.

A section's keys are documented by the settings classes that hold them: frozen dataclasses whose fields carry a
one-line doc in their metadata (:func:`key`), read by :func:`key_rows`.  A section whose table a ``kind`` chooses
(the plant, the controller, the signal rules) documents each kind's keys (``kinds``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ScenarioTypeError, ToolboxError
from .schema import check_table

__all__ = ["KeyRow", "ReadContext", "Section", "WriteContext", "key", "key_rows", "read_settings",
           "register_section", "schema", "schema_markdown", "section", "sections", "settings_section",
           "unregister_section", "write_settings"]


def key(default: Any = dataclasses.MISSING, doc: str = "", *, default_factory: Any = dataclasses.MISSING,
        type_text: str | None = None) -> Any:
    """A settings field with its one-line doc (and, optionally, the type as the schema shows it)."""
    meta = {"doc": doc, **({"type": type_text} if type_text else {})}
    if default_factory is not dataclasses.MISSING:
        return field(default_factory=default_factory, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class KeyRow:
    """One documented key: its name, type, default (as TOML shows it; ``"required"`` if none) and doc."""

    name: str
    type: str
    default: str
    doc: str


def _type_text(f: dataclasses.Field) -> str:
    if "type" in f.metadata:
        return f.metadata["type"]
    t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    for python, toml in (("tuple[tuple[float, float], ...]", "list of [lo, hi]"), ("tuple[str, ...]", "list of str"),
                         ("tuple[float, ...]", "list of float"), ("FilterSpec", "filter"), (" | None", "")):
        t = t.replace(python, toml)
    return t


def _default_text(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        v = f.default
    elif f.default_factory is not dataclasses.MISSING:
        v = f.default_factory()
    else:
        return "required"
    if v is None:
        return "none"
    if hasattr(v, "to_table"):
        return "(table)"
    return repr(list(v) if isinstance(v, tuple) else v)


def key_rows(cls: type, skip: tuple[str, ...] = (), docs: Mapping[str, str] | None = None) -> list[KeyRow]:
    """The documented keys of a settings dataclass (every field but ``skip`` and those marked ``hidden``): each
    doc from the field's metadata (:func:`key`), else from ``docs`` or the class's ``KEY_DOCS`` mapping."""
    extra = {**getattr(cls, "KEY_DOCS", {}), **(docs or {})}
    return [KeyRow(f.name, _type_text(f), _default_text(f), f.metadata.get("doc") or extra.get(f.name, ""))
            for f in dataclasses.fields(cls) if f.name not in skip and not f.metadata.get("hidden")]


@dataclass(frozen=True)
class ReadContext:
    """What reading a section may use besides its table: the sampling time and the data file's folder."""

    Ts: float
    base_dir: Path | None = None


@dataclass(frozen=True)
class WriteContext:
    """How a section is written: ``file_hashes`` records each table file with its SHA-256 (outputs, hashes)."""

    file_hashes: bool = False


@dataclass(frozen=True)
class Section:
    """One top-level table of a scenario.

    Parameters
    ----------
    name : str
        The table's name in the file, and the attribute of the :class:`~toolbox.scenario.Scenario` that holds it.
    read : callable
        ``read(table, ctx) -> value``: the table as given (None where the file has none) checked into a frozen
        value; raises an error of :mod:`toolbox.errors` naming the key.
    write : callable
        ``write(value, wctx) -> table or None``: the table ``to_dict`` writes (None: none, e.g. a table at its
        defaults that earlier files did not have, so that their hashes hold); ``wctx`` a :class:`WriteContext`.
    doc : str
        One line for the schema reference.
    order : float
        Where the table stands in a written file (the built-in tables keep the order files always had).
    required : bool
        A scenario must have it.
    keys : callable or None
        ``keys() -> list of KeyRow``: the keys of a table of fixed keys.
    kinds : callable or None
        ``kinds() -> {kind: (summary, list of KeyRow)}``: the keys of each kind, for a table a ``kind`` chooses
        (a name with a space is a heading of its own, e.g. ``'[plant.theta] kind = "sine"'``).
    """

    name: str
    read: Callable[[Any, ReadContext], Any] = field(repr=False)
    write: Callable[[Any, WriteContext], Mapping[str, Any] | None] = field(repr=False)
    doc: str = ""
    order: float = 1000.0
    required: bool = False
    keys: Callable[[], list[KeyRow]] | None = field(default=None, repr=False)
    kinds: Callable[[], Mapping[str, tuple[str, list[KeyRow]]]] | None = field(default=None, repr=False)


_SECTIONS: dict[str, Section] = {}
#: Top-level keys that are not tables (the scenario's own fields).
TOP_LEVEL = ("name", "description", "Ts", "duration")


def register_section(sec: Section, replace: bool = False) -> Section:
    """Add a scenario table (a plugin feedforward's, or a built-in one); the same object twice is a no-op."""
    if not isinstance(sec, Section):
        raise TypeError(f"register_section: expected a Section, got {sec!r}")
    if sec.name in TOP_LEVEL or not sec.name.isidentifier() or sec.name.startswith("_"):
        raise ValueError(f"section name {sec.name!r}: expected an identifier other than {', '.join(TOP_LEVEL)}")
    if sec.name in _SECTIONS and not replace and _SECTIONS[sec.name] is not sec:
        raise ValueError(f"section {sec.name!r} is already registered (pass replace=True)")
    _SECTIONS[sec.name] = sec
    return sec


def unregister_section(sec: Section) -> None:
    """Remove a table (tests and interactive sessions)."""
    if _SECTIONS.get(sec.name) is sec:
        del _SECTIONS[sec.name]


def sections() -> tuple[Section, ...]:
    """Every registered table, in the order a file writes them."""
    return tuple(sorted(_SECTIONS.values(), key=lambda s: (s.order, s.name)))


def section(name: str) -> Section | None:
    return _SECTIONS.get(name)


def read_settings(cls: type, table: Any, where: str) -> Any:
    """A settings dataclass from its table: only its fields as keys (named errors otherwise), lists as tuples
    (the instance is frozen), validated by the class's ``__post_init__``."""
    names = tuple(f.name for f in dataclasses.fields(cls))
    t = check_table({} if table is None else table, where, names)
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in t.items()}
    try:
        return cls(**values)
    except ToolboxError:
        raise
    except (TypeError, ValueError) as exc:   # a plugin class that checks with a builtin error: named here
        raise ScenarioTypeError(f"{where}: {exc}") from None


def write_settings(value: Any) -> dict[str, Any]:
    """The table of a settings dataclass: every field that is not None, tuples as lists."""
    return {f.name: list(v) if isinstance(v, tuple) else v for f in dataclasses.fields(value)
            if (v := getattr(value, f.name)) is not None}


def settings_section(name: str, cls: type, doc: str = "", order: float = 1000.0) -> Section:
    """The section of a settings dataclass (a plugin kind's own table): read with :func:`read_settings` (or the
    class's ``from_table(table, where)``), written with ``to_table()`` (or :func:`write_settings`) only when it
    differs from the defaults, so a scenario without the table keeps its hash."""
    def read(table: Any, ctx: ReadContext) -> Any:
        if hasattr(cls, "from_table"):
            return cls.from_table({} if table is None else table, name)
        return read_settings(cls, table, name)

    def write(value: Any, wctx: WriteContext) -> Mapping[str, Any] | None:
        if value == cls():
            return None
        return value.to_table() if hasattr(value, "to_table") else write_settings(value)

    return Section(name, read, write, doc or (cls.__doc__ or "").strip().split("\n")[0], order,
                   keys=lambda: key_rows(cls))


# ---------------------------------------------------------------------------- the schema reference
#: The scenario's own keys (not tables), documented here as the sections document theirs.
TOP_LEVEL_ROWS = (
    KeyRow("name", "str", "the file's stem", "the scenario's name (results and manifests use it)"),
    KeyRow("description", "str", "''", "one line, shown by `python -m toolbox list`"),
    KeyRow("Ts", "float", "required", "sampling period [s], > 0 (in Python: taken from a plant tf if omitted)"),
    KeyRow("duration", "float", "required", "[s]; duration / Ts must be a whole number N <= 10^8"),
)


def _rows(rows: list[KeyRow]) -> list[dict[str, str]]:
    return [dataclasses.asdict(r) for r in rows]


def schema() -> dict[str, Any]:
    """Every table and key a scenario may hold, from the declarations (``python -m toolbox schema --format json``)."""
    out: dict[str, Any] = {"top_level": _rows(list(TOP_LEVEL_ROWS)), "tables": []}
    for sec in sections():
        entry: dict[str, Any] = {"name": sec.name, "doc": sec.doc, "required": sec.required}
        if sec.keys is not None:
            entry["keys"] = _rows(sec.keys())
        if sec.kinds is not None:
            entry["kinds"] = {k: {"summary": summary, "keys": _rows(rows)}
                              for k, (summary, rows) in sec.kinds().items()}
        out["tables"].append(entry)
    return out


def _table(rows: list[dict[str, str]]) -> list[str]:
    def cell(text: str) -> str:
        return str(text).replace("|", "\\|")

    lines = ["| key | type | default | doc |", "|---|---|---|---|"]
    return lines + [f"| `{r['name']}` | {cell(r['type'])} | {cell(r['default'])} | {cell(r['doc'])} |" for r in rows]


def schema_markdown() -> str:
    """:func:`schema` as the Markdown of the docs' schema reference (docs/schema.md)."""
    doc = schema()
    lines = ["# Scenario schema", "",
             "Every table and key of a scenario file, generated from the declarations of the toolbox's parts by "
             "`python -m toolbox schema --format md` (a test checks this page against it: do not edit by hand). "
             "A plugin's tables appear once its module is loaded (`--plugin MODULE`).", "",
             "## Top level", "", *_table(doc["top_level"])]
    for t in doc["tables"]:
        lines += ["", f"## [{t['name']}]" + (" (required)" if t["required"] else ""), "",
                  t["doc"][:1].upper() + t["doc"][1:] + "."]
        if "keys" in t:
            lines += ["", *_table(t["keys"])]
        for kind, entry in t.get("kinds", {}).items():
            title = kind if " " in kind else f"kind = \"{kind}\""   # a heading of its own, or a kind's name
            lines += ["", f"### {title}", "", entry["summary"] + ".", "", *_table(entry["keys"])]
    return "\n".join(lines) + "\n"
