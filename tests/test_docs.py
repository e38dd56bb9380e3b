"""The documentation site (issue 32): every public module in the API reference, CI building it with warnings as
errors, and the getting-started page's Python example run (examples cannot go stale).  The Sphinx build itself is
not run here (about a minute): .ci/run runs it after the tests."""

from __future__ import annotations

import pkgutil
import re
import tomllib
from pathlib import Path

import toolbox

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
BUILD = "python -m sphinx -W --keep-going -b html docs docs/_build"
#: Modules the API reference leaves out on purpose: the deprecated module paths (each warns on import).
NOT_DOCUMENTED = {"toolbox.compat"}


def public_modules() -> set[str]:
    """Every module of the package but the private ones (a leading underscore anywhere in the path)."""
    names = {"toolbox"}
    for info in pkgutil.walk_packages(toolbox.__path__, "toolbox."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.add(info.name)
    return names - NOT_DOCUMENTED


def api_entries() -> set[str]:
    """The module names listed in docs/api.rst's autosummary tables."""
    text = (DOCS / "api.rst").read_text()
    entries = set()
    for block in re.findall(r"^\.\. autosummary::\n((?:   .*\n|\n)+)", text, flags=re.M):
        entries |= {line.strip() for line in block.splitlines() if line.strip() and not line.strip().startswith(":")}
    return entries


def test_every_public_module_is_in_the_api_reference():
    entries = api_entries()
    assert "toolbox.core.loop" in entries and "toolbox" in entries, "the parser found the tables"
    missing = public_modules() - entries
    assert not missing, f"public modules missing from docs/api.rst: {sorted(missing)}"
    stale = entries - public_modules()
    assert not stale, f"docs/api.rst lists modules that are not public modules: {sorted(stale)}"


def test_ci_builds_the_docs_with_warnings_as_errors_after_the_tests():
    lines = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert "set -euo pipefail" in lines
    tests = next(i for i, ln in enumerate(lines) if ln.endswith(".venv/bin/python -m pytest -q"))
    build = next(i for i, ln in enumerate(lines) if ln.endswith(f".venv/bin/{BUILD}"))
    install = next(i for i, ln in enumerate(lines) if "pip install" in ln and "docs]" in ln)
    assert tests < install < build
    conf = (DOCS / "conf.py").read_text()
    assert re.search(r"^nitpicky = True$", conf, flags=re.M)
    assert "intersphinx" not in conf.split("extensions = [")[1].split("]")[0], "no inventories can be fetched"


def test_docs_extra_installs_the_build():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    names = {re.split(r"[<>=\[ ]", req)[0] for req in extras["docs"]}
    assert {"sphinx", "numpydoc", "myst-parser", "myst-nb", "furo"} <= names


def test_getting_started_python_example_runs():
    text = (DOCS / "getting_started.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "the getting-started page has no Python example"
    for code in blocks:
        exec(compile(code, "docs/getting_started.md", "exec"), {})


def test_getting_started_commands_are_the_readmes():
    """The set-up commands are copied from README.md's "Set-up" section: they must not drift apart."""
    readme = (ROOT / "README.md").read_text()
    page = (DOCS / "getting_started.md").read_text()
    for command in ("python3 -m venv .venv && .venv/bin/pip install . && .venv/bin/python -m toolbox study paper"
                    " --out results/paper",
                    "python3 -m venv .venv && .venv/bin/pip install '.[test]' && .venv/bin/python -m pytest -q"):
        assert command in readme and command in page, command
    assert BUILD in page
